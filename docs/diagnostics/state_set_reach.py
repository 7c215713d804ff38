"""Where a run's state set sits: the share of its agents near the operating
point, by the prior's `q = (x - x_e)' P (x - x_e)` against the median `q`
of the vehicle's initial box (docs/results.md, "Why the learnt steering
breaks on the vehicle").

    python3 state_set_reach.py VALUE.onnx CHECKPOINT [CHECKPOINT ...]

VALUE.onnx: any value export of the run (`tpi export --what value`), read
for `P` and `x_e`; CHECKPOINT: a checkpoint folder, whose `state.json`
holds the agents' states. Prints per checkpoint the median `q` and the
shares of agents with `q` below 1% and 10% of the initial box's median."""
import json
import sys

import numpy as np
import onnxruntime as ort

from vehicle import INITIAL_HIGH, INITIAL_LOW

law = ort.InferenceSession(sys.argv[1]).get_modelmeta().custom_metadata_map["law"]
prior = json.loads(law)["prior"]
P, x_e = np.array(prior["P"]), np.array(prior["state"])


def q(x):
    e = x - x_e
    return np.einsum("ij,jk,ik->i", e, P, e)


box = np.median(q(INITIAL_LOW + (INITIAL_HIGH - INITIAL_LOW) * np.random.default_rng(0).random((4000, 5))))
for path in sys.argv[2:]:
    agents = json.load(open(f"{path}/state.json"))["agents"]["states"]
    reach = q(np.array(agents).reshape(-1, len(x_e)))
    print(
        f"{path}: median q {np.median(reach):.4f} (initial box {box:.3f}); "
        f"below 1% of it {100 * np.mean(reach < 0.01 * box):.0f}%, below 10% {100 * np.mean(reach < 0.1 * box):.0f}%"
    )
