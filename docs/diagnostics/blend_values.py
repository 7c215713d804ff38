"""Policy iteration in the class of the blended value (docs/design.md
docs/design.md, "The blended value"), V = c q + s (m - c q), q = e'Pe, m = e'Me, s = q / (q + q0):
the test that preceded `[value] kind = "blend"`.

    python3 blend_values.py VALUE.json STATE.json AGENTS [DT] [Q0] [FLOOR]

VALUE.json and STATE.json as for quadratic_values.py (the greedy-targets-c
checkpoint: P, c and the starts; the first AGENTS starts are fitted, the
rest held out). Each round rolls the greedy pair of the current V out from
every start, by Euler steps of DT (default 0.0025 s) over 10 s with V as
the tail: u = clip(-R^-1 B(x_e)' dV/dx / 2), w = clip(D(x)' dV/dx / (2
gamma^2)) to |w| <= 1, the cost l - gamma^2 w^2. Then M is fitted to the
costs by least squares in relative error (V is linear in M), its
eigenvalues raised to FLOOR (default 0.05; FLOOR 0: no projection), and
the next round takes the greedy pair of the new V. Prints the held-out
cost, the median V/J of the round's own value and of the fit, and M's
least eigenvalue before the projection (docs/results.md, "The blended
value")."""
import sys

import numpy as np

from vehicle import LOWER, UPPER, X_E, dynamics, greedy, prior, quadratic, targets, utility

GRAVITY, GAMMA = 9.81, 5.0
DT = float(sys.argv[4]) if len(sys.argv) > 4 else 0.0025
Q0 = float(sys.argv[5]) if len(sys.argv) > 5 else 0.1
FLOOR = float(sys.argv[6]) if len(sys.argv) > 6 else 0.05
P, c = prior(sys.argv[1])
starts, _ = targets(sys.argv[2])
agents = int(sys.argv[3])
fitted, held_out = starts[:agents], starts[agents:]


def value(M, x):
    q, m = quadratic(P, x), quadratic(M, x)
    return c * q + q / (q + Q0) * (m - c * q)


def gradient(M, x):
    e = x - X_E
    q, m = quadratic(P, x), quadratic(M, x)
    s = q / (q + Q0)
    slope = Q0 / (q + Q0) ** 2
    return (c * (1 - s) + (m - c * q) * slope)[:, None] * 2 * e @ P + s[:, None] * 2 * e @ M


def cost(M, x0):
    """The cost paid over 10 s with V as the tail (a path stopped where it
    leaves the state set), and whether each path stayed in."""
    x, J, alive = x0.copy(), np.zeros(len(x0)), np.ones(len(x0), bool)
    for _ in range(round(10 / DT)):
        g = gradient(M, x)
        u = greedy(g)
        sin, cos = np.sin(x[:, 3]), np.cos(x[:, 3])
        w = np.clip((g[:, 0] * sin + g[:, 1] * cos) * GRAVITY / (2 * GAMMA**2), -1, 1)
        J += np.where(alive, (utility(x, u) - GAMMA**2 * w**2) * DT, 0.0)
        f = dynamics(x, u)
        f[:, 0] += sin * GRAVITY * w
        f[:, 1] += cos * GRAVITY * w
        step = x + f * DT
        alive &= ~((step < LOWER) | (step > UPPER)).any(1)
        x = np.where(alive[:, None], step, x)
    return J + value(M, x), alive


# The plant's mirror keeps V even: no product of v_x with a lateral state.
even = [(i, j) for i in range(5) for j in range(i, 5) if (i == 0) == (j == 0)]


def fit(x0, J):
    e = x0 - X_E
    q = quadratic(P, x0)
    s = q / (q + Q0)
    features = np.array([e[:, i] * e[:, j] * (1 if i == j else 2) for i, j in even]).T * s[:, None]
    weight = 1 / np.maximum(J, 1e-3)
    coefficients = np.linalg.lstsq(features * weight[:, None], (J - (1 - s) * c * q) * weight, rcond=None)[0]
    M = np.zeros((5, 5))
    for k, (i, j) in enumerate(even):
        M[i, j] = M[j, i] = coefficients[k]
    least = np.linalg.eigvalsh(M).min()
    if FLOOR > 0:
        eigenvalues, vectors = np.linalg.eigh(M)
        M = (vectors * np.maximum(eigenvalues, FLOOR)) @ vectors.T
    return M, least


M = c * P
for k in range(6):
    J, alive = cost(M, held_out)
    M_next, least = fit(fitted, cost(M, fitted)[0])
    own, fitted_v = value(M, held_out) / J, value(M_next, held_out) / J
    print(
        f"round {k}: held-out J mean {J.mean():.2f}, max {J.max():.1f}, {alive.mean():.0%} stayed in; "
        f"median V/J of this round's value {np.median(own):.3f}, of the fit {np.median(fitted_v):.3f} "
        f"(quartiles {np.percentile(fitted_v, 25):.3f}-{np.percentile(fitted_v, 75):.3f}); "
        f"least eigenvalue of the fit {least:.3g}"
    )
    M = M_next
print("M / (c P) on the diagonal:", np.round(np.diag(M) / np.diag(c * P), 3))
