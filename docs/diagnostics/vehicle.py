"""The small-angle vehicle of `experiments/vehicle.toml` in numpy, for the
diagnostics beside this file (docs/results.md, "What the mechanisms bought"):
the plant's F and l with the file's parameters, its operating point, the
state set's box, and the greedy law's B(x_e), R and bound."""
import json

import numpy as np

MASS, I_ZZ, A, B, K_F, K_R = 1412.0, 1536.7, 1.06, 1.85, -67104.0, -48431.0
X_E = np.array([10.0, 0.0, 0.0, 0.0, 0.0])
LOWER = np.array([5.0, -3.0, -2.0, -1.0471975511965976, -4.0])
UPPER = np.array([15.0, 3.0, 2.0, 1.0471975511965976, 4.0])
# The state set's initial box, where the agents start and the value check draws.
INITIAL_LOW = np.array([8.0, -0.5, -0.5, -0.3, -2.0])
INITIAL_HIGH = np.array([12.0, 0.5, 0.5, 0.3, 2.0])
R = np.array([0.1, 0.3])
BOUND = np.array([0.3490658503988659, 5.0])
NAMES = ["v_x", "v_y", "omega_r", "phi", "y"]
# e = x - x_e in the state names, as a formula controller writes it.
ERRORS = ["(v_x - 10)", "v_y", "omega_r", "phi", "y"]

# dF/du at (x_e, u_e): the steering acts on v_y and omega_r, the acceleration on v_x.
B_E = np.zeros((5, 2))
B_E[0, 1] = 1.0
B_E[1, 0] = -K_F / MASS
B_E[2, 0] = -K_F * A / I_ZZ


def dynamics(x, u):
    """F(x, u, w = 0) of the small-angle model, rows of states."""
    vx, vy, om, phi, _ = x.T
    delta, ax = u.T
    slip_f = (vy + om * A) / vx
    f_yr = (vy - om * B) / vx * K_R
    f_yf = (slip_f - delta) * K_F
    return np.stack(
        [
            ax - slip_f * delta * K_F / MASS + vy * om,
            (f_yf + f_yr) / MASS - vx * om,
            (f_yf * A - f_yr * B) / I_ZZ,
            om,
            vx * np.sin(phi) + vy * np.cos(phi),
        ],
        1,
    )


def utility(x, u):
    """l(x, u, w = 0)."""
    return (
        0.5 * (x[:, 0] - 10) ** 2
        + 0.1 * x[:, 2] ** 2
        + 36 * x[:, 3] ** 2
        + 20 * x[:, 4] ** 2
        + 0.1 * u[:, 0] ** 2
        + 0.3 * u[:, 1] ** 2
    )


def greedy(gradient):
    """The greedy law with B(x_e), clipped: u = clip(-R^-1 B(x_e)' dV/dx / 2)."""
    return np.clip(-(gradient @ B_E) / R / 2, -BOUND, BOUND)


def clipped_law(expressions):
    """`tpi audit -c` text of the law clip(expression_j) per control."""
    return "formula:" + "; ".join(
        f"min(max({e}, {-float(BOUND[j])!r}), {float(BOUND[j])!r})" for j, e in enumerate(expressions)
    )


def quadratic(M, x):
    """e'Me per row, e = x - x_e."""
    e = x - X_E
    return np.einsum("ni,ij,nj->n", e, M, e)


def gain(M):
    """K of the greedy law of V = e'Me before the clip, u = K e: -R^-1 B(x_e)' M."""
    return -(M @ B_E).T / R[:, None]


def targets(state_json):
    """The value targets a checkpoint holds: starts [S, 5] and costs y [S]."""
    t = json.load(open(state_json))["targets"]
    return np.array(t["starts"]).reshape(-1, 5), np.array(t["values"])


def prior(export_json):
    """P and the calibrated scale c of a value exported with `--format json`."""
    p = json.load(open(export_json))["networks"]["value"]["prior"]
    return np.array(p["P"]), p["scale"]
