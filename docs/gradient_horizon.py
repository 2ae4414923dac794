"""Gradient norm against horizon through the differentiable twin: do gradients through SPH
pressure stay usable over long windows?

    python docs/gradient_horizon.py --envs 4 --horizons 1,4,16,64,200

For each horizon H, the default SwarmHand (swarm_env.diff, CPU, float64) is reset with seeds
0 .. envs-1 and driven for H env steps by a fixed random walk of actions (a_t = clip(0.9 a_{t-1}
+ 0.3 N(0, 1)), the same sequence for every H); then one backward pass of the return
J_H = sum_t r_t (the smooth reward) and one of the final soft IoU give, per env, the norms of
d J_H / d a_0 (the first action), d J_H / d a_{1..H} (all actions, averaged per step) and
d IoU~_H / d a_0. One JSON object: per horizon, the median and max over envs of each norm, the
share of non-finite gradients, and the seconds the forward and backward took.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from swarm_env import diff


def measure(envs: int, horizon: int, seed: int) -> dict:
    env = diff.make(envs)
    env.reset(seed=0)
    rng = np.random.default_rng(seed)
    dim = env.config.action_dim
    walk = np.zeros((envs, dim))
    actions = []
    for _ in range(horizon):
        walk = np.clip(0.9 * walk + 0.3 * rng.normal(size=walk.shape), -1.0, 1.0)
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

    def summary(values):
        return {"median": float(np.median(values)), "max": float(np.max(values))}

    return {"d_return_d_first_action": summary(first), "d_return_d_action_mean_over_steps": summary(mean_all),
            "d_final_soft_iou_d_first_action": summary(iou_first), "finite_share": float(finite),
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
