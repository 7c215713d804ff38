"""What a learnt value's greedy law reads for the steering: the slope of `V`
along the steering's input direction `b = B(x_e)[:, delta]`, `s = b' dV/dx`,
against the prior's `c b' 2 P (x - x_e)` (docs/results.md, "Why the learnt
steering breaks on the vehicle"). The greedy steering is `clip(-s / (2 R))`,
saturated wherever `|s| > 2 R bound`, so its sign is the law.

    python3 steering_slope.py VALUE.onnx [VALUE.onnx ...]

VALUE.onnx: a value exported with `tpi export --what value --out VALUE.onnx`
from a run of the vehicle or a plant with its `B(x_e)` (the floor twins);
`P`, `c` and `x_e` are read from the file's metadata. Over 400 states drawn
uniformly (seed 0) from the vehicle's initial box, by central differences,
prints per file: the median `|s| / |s of c q|`, the share where the signs
agree, the median cosine between `dV/dx` and `b`, and the median `|dV/dx| /
|c dq/dx|`."""
import json
import sys

import numpy as np
import onnxruntime as ort

from vehicle import B_E, INITIAL_HIGH, INITIAL_LOW

STEP = 1e-3

b = B_E[:, 0]
states = INITIAL_LOW + (INITIAL_HIGH - INITIAL_LOW) * np.random.default_rng(0).random((400, 5))
for path in sys.argv[1:]:
    session = ort.InferenceSession(path)
    prior = json.loads(session.get_modelmeta().custom_metadata_map["law"])["prior"]
    P, c, x_e = np.array(prior["P"]), prior["scale"], np.array(prior["state"])

    def value(x):
        return session.run(None, {"x": x.astype(np.float32)})[0][:, 0].astype(np.float64)

    gradient = np.stack(
        [(value(states + STEP * e) - value(states - STEP * e)) / (2 * STEP) for e in np.eye(5)], 1
    )
    h = STEP / np.linalg.norm(b)
    slope = (value(states + h * b) - value(states - h * b)) / (2 * h)
    prior_gradient = c * 2 * (states - x_e) @ P
    prior_slope = prior_gradient @ b
    cosine = np.abs(gradient @ b) / (np.linalg.norm(gradient, axis=1) * np.linalg.norm(b))
    print(
        f"{path}: |s| / |s of c q| {np.median(np.abs(slope / prior_slope)):.2f} (median), "
        f"signs agree {100 * np.mean(np.sign(slope) == np.sign(prior_slope)):.0f}%, "
        f"cos(dV/dx, b) {np.median(cosine):.4f}, "
        f"|dV/dx| / |c dq/dx| {np.median(np.linalg.norm(gradient, axis=1) / np.linalg.norm(prior_gradient, axis=1)):.2f}"
    )
