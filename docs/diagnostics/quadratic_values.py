"""What shape the cost-to-go of the vehicle's greedy law has, and what
policy iteration over quadratic values does with it.

    python3 quadratic_values.py VALUE.json STATE.json AGENTS [DT]

STATE.json: the state.json of a checkpoint whose value targets were made
under the greedy law of `V = c q` (experiments/study/greedy-targets-c.toml,
trained for 2 iterations); VALUE.json: that checkpoint's value exported with
`--format json` (for P and c). The first AGENTS of the targets' starts are
the state set's agents (the fit), the rest the value check's (held out).
Prints how much of log(J / (c q)) the distance q explains and how much the
direction does, then runs policy iteration in the class V = e'Me: M fitted
to the costs of the current law by least squares in relative error, the
next law the greedy law of e'Me (B(x_e), clip), costs by Euler steps of
DT (default 0.01 s, the training's) over 10 s with V as the tail at w = 0,
a path stopped where it leaves the state set. Then the greedy law of the
last fit, and a blend of it with the greedy law of `c q`, as formula
controllers for `tpi audit -c "$(cat law.formula)"`; last, the same
iteration in the classes `k q` (one level) and `c_lon q_lon + c_lat q_lat`
(two levels) (docs/results.md, "What the mechanisms bought")."""
import sys

import numpy as np

from vehicle import ERRORS, LOWER, UPPER, X_E, clipped_law, dynamics, gain, greedy, prior, quadratic, targets, utility

DT = float(sys.argv[4]) if len(sys.argv) > 4 else 0.01
P, c = prior(sys.argv[1])
starts, y = targets(sys.argv[2])
agents = int(sys.argv[3])
e = starts - X_E
q = quadratic(P, starts)
log_ratio = np.log(y / (c * q))
explained = lambda features: 1 - np.var(log_ratio - features @ np.linalg.lstsq(features, log_ratio, rcond=None)[0]) / np.var(log_ratio)
d = e / np.sqrt(q)[:, None]
pairs = [(i, j) for i in range(5) for j in range(i, 5)]
ones = np.ones((len(q), 1))
bins = np.clip(np.digitize(np.log(q), np.quantile(np.log(q), np.linspace(0, 1, 11))) - 1, 0, 9)
by_q = np.array([[bins[n] == k for k in range(10)] for n in range(len(q))], dtype=float)
by_direction = np.column_stack([ones, d, np.array([d[:, i] * d[:, j] for i, j in pairs]).T])
print(f"median J / (c q) {np.median(y / (c * q)):.3f}; of the variance of log(J / (c q)):")
print(f"  q in ten bins explains {explained(by_q):.1%}, a quadratic in the direction e / sqrt(q) {explained(by_direction):.1%}")


def cost(M, x0):
    x, J, alive = x0.copy(), np.zeros(len(x0)), np.ones(len(x0), bool)
    for _ in range(round(10 / DT)):
        u = greedy(2 * (x - X_E) @ M)
        J += np.where(alive, utility(x, u) * DT, 0.0)
        step = x + dynamics(x, u) * DT
        alive &= ~((step < LOWER) | (step > UPPER)).any(1)
        x = np.where(alive[:, None], step, x)
    return J + quadratic(M, x)


# The plant's mirror (v_y, omega_r, phi, y to minus themselves) keeps V even:
# no product of v_x with a lateral state.
even = [(i, j) for i, j in pairs if (i == 0) == (j == 0)]


def fit(x0, J):
    e = x0 - X_E
    features = np.array([e[:, i] * e[:, j] * (1 if i == j else 2) for i, j in even]).T
    weight = 1 / np.maximum(J, 1e-3)
    coefficients = np.linalg.lstsq(features * weight[:, None], J * weight, rcond=None)[0]
    M = np.zeros((5, 5))
    for k, (i, j) in enumerate(even):
        M[i, j] = M[j, i] = coefficients[k]
    return M


fitted, held_out = starts[:agents], starts[agents:]
q_held_out = q[agents:]
M = c * P
for k in range(5):
    J = cost(M, held_out)
    K = gain(M)
    fit_to_law = fit(fitted, cost(M, fitted))
    V = quadratic(fit_to_law, held_out)
    name = "the greedy law of c q" if k == 0 else f"the greedy law of the fit to law {k - 1}"
    print(
        f"law {k}, {name}: held-out J mean {J.mean():.2f}; "
        f"steering gain on phi {K[0, 3]:.0f}, y {K[0, 4]:.0f}, v_y {K[0, 1]:.0f}, omega_r {K[0, 2]:.0f}; "
        f"the quadratic fitted to its costs: held-out median V/J {np.median(V / J):.3f} "
        f"(quartiles {np.percentile(V / J, 25):.3f}-{np.percentile(V / J, 75):.3f})"
    )
    M = fit_to_law

K = gain(M)


def formula(rows):
    """`tpi audit -c` text of the law clip(row_j) per control, each row a
    list of (coefficient text, error) terms."""
    return clipped_law(" + ".join(f"{k}*{x}" for k, x in row) for row in rows)


# The greedy law of the last fit (law 5), and a blend: the greedy law of c q
# near x_e and the last fit's away from it, gains (1 - s) K_cq + s K_fit with
# s = q / (q + 1) (the greedy law of e'((1 - s) c P + s M)e without the terms
# from the slope of s). Written as formula controllers to law.formula and
# blend.formula in the working folder.
K_cq = gain(c * P)
q_text = " + ".join(f"{float(P[i, j])!r}*{ERRORS[i]}*{ERRORS[j]}" for i in range(5) for j in range(5) if P[i, j] != 0)
s = f"(({q_text})/(({q_text}) + 1))"
with open("law.formula", "w") as f:
    f.write(formula([[(repr(float(K[j, i])), ERRORS[i]) for i in range(5) if K[j, i] != 0] for j in range(2)]))
with open("blend.formula", "w") as f:
    f.write(
        formula(
            [
                [(f"((1 - {s})*{float(K_cq[j, i])!r} + {s}*{float(K[j, i])!r})", ERRORS[i]) for i in range(5) if K[j, i] != 0]
                for j in range(2)
            ]
        )
    )
print("wrote law.formula and blend.formula")

# The one-level class k q, iterated as the calibration makes its level: k
# the sum of the current law's costs over the sum of q.
k = c
for r in range(5):
    J = cost(k * P, held_out)
    print(f"one level, round {r}: k {k / c:.3f} c; J mean {J.mean():.2f}, median V/J {np.median(k * q_held_out / J):.3f}")
    k = J.sum() / q_held_out.sum()

# The two-level class c_lon q_lon + c_lat q_lat (P is block-diagonal: v_x
# alone, the four lateral states), iterated the same way from the check's
# starts: the levels fitted to the current law's costs by least squares in
# relative error.
q_lon = P[0, 0] * (held_out[:, 0] - X_E[0]) ** 2
levels = np.column_stack([q_lon, q_held_out - q_lon])
c_lon, c_lat = c, c
for k in range(8):
    M = P.copy()
    M[0, :] *= c_lon
    M[1:, :] *= c_lat
    J = cost(M, held_out)
    V = levels @ np.array([c_lon, c_lat])
    print(f"two levels, round {k}: c_lon {c_lon / c:.3f} c, c_lat {c_lat / c:.3f} c; J mean {J.mean():.2f}, median V/J {np.median(V / J):.3f}")
    weight = 1 / np.maximum(J, 1e-3)
    c_lon, c_lat = np.linalg.lstsq(levels * weight[:, None], J * weight, rcond=None)[0]
