"""Where the greedy law of a trained value takes the small-angle vehicle.

    python3 greedy_rollout.py VALUE.json STATE.json AGENTS

VALUE.json: `tpi export --checkpoint CKPT --what value --format json --out
VALUE.json` (a 3 x 256 SELU value on the `unit` prior, with the mirror);
STATE.json: CKPT/state.json, whose value targets' starts after the first
AGENTS (the targets' `starts`) are the value check's. Rolls the greedy law
(B(x_e), clip, w = 0) out by Euler steps of 0.01 s for 10 s from those
starts, dV/dx by central differences, and prints the costliest paths' ends
(docs/results.md, "What the mechanisms bought": GoUM)."""
import json
import sys

import numpy as np

from vehicle import B_E, LOWER, NAMES, UPPER, dynamics, greedy, quadratic, targets, utility

value = json.load(open(sys.argv[1]))
net, tensors = value["networks"]["value"], value["tensors"]


def tensor(name):
    t = tensors[name]
    return np.array(t["values"], dtype=np.float64).reshape(t["shape"])


layers = [(tensor(l["weight"]), tensor(l["bias"])) for l in net["layers"]]
selu = lambda z: 1.0507009873554805 * np.where(z > 0, z, 1.6732632423543772 * np.expm1(np.minimum(z, 0)))
mirror_in = np.array(net["mirror"]["inputs"])
mirror_out = np.array(net["mirror"]["outputs"])
p = net["prior"]
P, c, floor = np.array(p["P"]), p["scale"], p["floor"]
assert p["form"] == "unit" and net["head"] == "softplus", "this reader is the unit prior's: V = q (floor + c s)"


def last(x):
    h = x
    for w, b in layers[:-1]:
        h = selu(h @ w + b)
    w, b = layers[-1]
    return h @ w + b


def value_of(x):
    z = (last(x) + mirror_out * last(x * mirror_in)) / 2
    s = np.array(net["scale"]) * np.logaddexp(0, z)  # the network's output
    return quadratic(P, x) * (floor + c * s[:, 0])


def gradient(x, h=1e-4):
    g = np.zeros_like(x)
    for i in range(5):
        step = np.zeros(5)
        step[i] = h
        g[:, i] = (value_of(x + step) - value_of(x - step)) / (2 * h)
    return g


starts, _ = targets(sys.argv[2])
x = starts[int(sys.argv[3]):].copy()
cost, exit_time = np.zeros(len(x)), np.full(len(x), np.nan)
for k in range(1000):
    u = greedy(gradient(x))
    cost += utility(x, u) * 0.01
    x = x + dynamics(x, u) * 0.01
    left = ((x < LOWER) | (x > UPPER)).any(1) & np.isnan(exit_time)
    exit_time[left] = (k + 1) * 0.01
g = gradient(x)
u = greedy(g)
np.set_printoptions(precision=3, suppress=True, linewidth=150)
print(f"starts {len(x)}: cost over 10 s median {np.median(cost):.2f}, more than 100 from {np.sum(cost > 100)}")
print(f"left the state set: {np.sum(~np.isnan(exit_time))}, median time {np.nanmedian(exit_time):.2f} s")
print("the costliest paths' ends (" + ", ".join(NAMES) + "), the law there, dV/dx . B(x_e):")
for i in np.argsort(-cost)[:8]:
    print(f"  J {cost[i]:9.1f}  x {x[i]}  u {u[i]}  dV/dx B {g[i] @ B_E}")
