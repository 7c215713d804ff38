"""The greedy law of a blended value (docs/design.md, "The blended value") as a
formula controller for `tpi audit -c`, with its learnt quadratic's shape
bounded relative to `c P`: the test of where the blend's gain comes from
(docs/results.md, "Where the gain above the Riccati controller's comes
from").

    python3 blend_formula.py VALUE.json [FLOOR] [CEILING]

VALUE.json: a blend run's value exported with `tpi export --what value
--format json`. With `c P = L L'`, the eigenvalues of `L^-1 M L^-T` (the
learnt quadratic's level along each direction, relative to `c q`) are
raised to FLOOR (default 0: none) and lowered to CEILING (default
infinite: none); FLOOR = CEILING = 1 gives `M = c P`, the `c q` law. The
law is `u = clip(u_e - R^-1 B(x_e)' dV/dx / 2)`, exact for the small-angle
vehicle, whose `B` is constant. Prints the relative eigenvalues to stderr
and the controller, `formula:...`, to stdout."""
import json
import sys

import numpy as np

from vehicle import B_E, ERRORS, R, clipped_law

FLOOR = float(sys.argv[2]) if len(sys.argv) > 2 else 0.0
CEILING = float(sys.argv[3]) if len(sys.argv) > 3 else np.inf
export = json.load(open(sys.argv[1]))
value = export["networks"]["value"]
P, c, q0 = np.array(value["P"]), value["scale"], value["width"]
M = np.array(export["tensors"]["value.M"]["values"]).reshape(P.shape)

L = np.linalg.cholesky(c * P)
inverse = np.linalg.inv(L)
levels, directions = np.linalg.eigh(inverse @ M @ inverse.T)
print("levels of M relative to c P:", np.round(levels, 3), file=sys.stderr)
bounded = np.clip(levels, FLOOR, CEILING)
M = L @ ((directions * bounded) @ directions.T) @ L.T


def quadratic(A):
    terms = [
        f"{float(A[i, j] * (1 if i == j else 2))!r}*{ERRORS[i]}*{ERRORS[j]}"
        for i in range(5)
        for j in range(i, 5)
        if A[i, j] != 0
    ]
    return "(" + " + ".join(terms) + ")"


def linear(v):
    return "(" + " + ".join(f"{float(v[i])!r}*{ERRORS[i]}" for i in range(5) if v[i] != 0) + ")"


# dV/dx . b = (1 - s) c b'Pe 2 + s b'Me 2 + (m - c q) ds/dx . b, with
# ds/dx = 2 q0 P e / (q + q0)^2; the factor 2 cancels R's 1/2.
q, m = quadratic(P), quadratic(M)
s = f"({q}/({q} + {q0!r}))"
slope = f"{q0!r}/(({q} + {q0!r})*({q} + {q0!r}))"
rows = []
for j in range(B_E.shape[1]):
    cp, mp, pb = linear(c * P @ B_E[:, j]), linear(M @ B_E[:, j]), linear(P @ B_E[:, j])
    derivative = f"((1 - {s})*{cp} + {s}*{mp} + ({m} - {c!r}*{q})*{slope}*{pb})"
    rows.append(f"-{derivative}/{float(R[j])!r}")
print(clipped_law(rows))
