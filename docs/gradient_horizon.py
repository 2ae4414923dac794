"""Gradient norm against horizon through the differentiable twin: do gradients through SPH
pressure stay usable over long windows?

    python docs/gradient_horizon.py --envs 4 --horizons 1,4,16,64,200

For each horizon H, the default SwarmHand (swarm_env.diff, CPU, float64) is reset with seeds
0 .. envs-1 and driven for H env steps by a fixed random walk of actions (a_t = clip(0.9 a_{t-1}
+ 0.3 N(0, 1), -0.95, 0.95), the same sequence for every H); then one backward pass of the return
J_H = sum_t r_t (the smooth reward) and one of the final soft IoU give, per env, the norms of
d J_H / d a_0 (the first action), d J_H / d a_{1..H} (all actions, averaged per step) and
d IoU~_H / d a_0. Whether the gradient predicts J_H: along a random unit direction d over all
H actions of each env, the directional derivative against the central difference
(J_H(a + eps d) - J_H(a - eps d)) / (2 eps) at eps = 1e-4 and 1e-2 (action units; a whole
action vector has norm about 6), as the relative error per env. One JSON object: per horizon,
the median and max over envs of each norm and error, the share of non-finite gradients, and the
seconds the forward and backward took. The env is swarm_env.diff's default on the CPU (the numba
engine and its adjoint).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from swarm_env import diff


def returns(env, actions):
    """J_H per env (numpy (B,)) of the action sequence from the reset state, without a graph."""
    env.reset(seed=0)
    with torch.no_grad():
        return sum(env.step(a)[1] for a in actions).numpy()


def measure(envs: int, horizon: int, seed: int) -> dict:
    env = diff.make(envs)
    env.reset(seed=0)
    rng = np.random.default_rng(seed)
    dim = env.config.action_dim
    walk = np.zeros((envs, dim))
    actions = []
    for _ in range(horizon):
        # clipped inside the env's [-1, 1]: at the clip itself the map has a kink, and a
        # difference there would measure half the slope
        walk = np.clip(0.9 * walk + 0.3 * rng.normal(size=walk.shape), -0.95, 0.95)
        actions.append(torch.tensor(walk, requires_grad=True))
    start = time.perf_counter()
    total = 0.0
    for a in actions:
        _, reward, _, _, info = env.step(a)
        total = total + reward
    forward = time.perf_counter() - start
    start = time.perf_counter()
    grads = torch.autograd.grad(total.sum(), actions, retain_graph=True)
    (first_iou,) = torch.autograd.grad(info["soft_iou"].sum(), actions[0], allow_unused=True)
    backward = time.perf_counter() - start
    first = grads[0].norm(dim=1).numpy()
    mean_all = torch.stack([g.norm(dim=1) for g in grads]).mean(dim=0).numpy()
    iou_first = (first_iou if first_iou is not None else torch.zeros_like(grads[0])).norm(dim=1).numpy()
    finite = np.mean([bool(torch.isfinite(g).all()) for g in grads])
    directions = [torch.tensor(rng.normal(size=(envs, dim))) for _ in range(horizon)]
    scale = torch.sqrt(sum((d ** 2).sum(dim=1) for d in directions))
    directions = [d / scale[:, None] for d in directions]
    analytic = sum((g * d).sum(dim=1) for g, d in zip(grads, directions)).numpy()
    base = [a.detach() for a in actions]
    errors = {}
    for eps in (1e-4, 1e-2):
        plus = returns(env, [a + eps * d for a, d in zip(base, directions)])
        minus = returns(env, [a - eps * d for a, d in zip(base, directions)])
        fd = (plus - minus) / (2.0 * eps)
        errors[f"directional_error_eps_{eps:g}"] = np.abs(analytic - fd) / np.abs(fd)

    def summary(values):
        return {"median": float(np.median(values)), "max": float(np.max(values))}

    return {"d_return_d_first_action": summary(first), "d_return_d_action_mean_over_steps": summary(mean_all),
            "d_final_soft_iou_d_first_action": summary(iou_first), "finite_share": float(finite),
            **{name: summary(values) for name, values in errors.items()},
            "final_soft_iou_mean": float(info["soft_iou"].detach().mean()), "final_iou_mean": float(info["iou"].mean()),
            "forward_seconds": forward, "backward_seconds": backward}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, default=4)
    parser.add_argument("--horizons", default="1,4,16,64,200")
    parser.add_argument("--seed", type=int, default=0, help="seed of the action random walk")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    result = {"envs": args.envs, "threads": args.threads}
    for h in (int(v) for v in args.horizons.split(",")):
        result[f"H_{h}"] = measure(args.envs, h, args.seed)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
