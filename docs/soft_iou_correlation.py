"""How the differentiable env's soft IoU relates to the benchmark's IoU, on oracle and random rollouts.

    python docs/soft_iou_correlation.py --episodes 5 --sharpness 10,20,50

Rollouts run in the benchmark's own env (SwarmHand-v0, default config, numba engine): the
oracle (swarm_env.agents.controllers.oracle.OracleController), uniform random actions, and a random walk of actions
(a_t = clip(0.9 a_{t-1} + 0.3 N(0, 1)), which moves the swarm about). At every state the
benchmark's IoU (info["iou"]) and swarm_env.diff.soft_iou of the same particles are recorded.
One JSON object: per policy and pooled, for each sharpness, the Pearson and Spearman
correlations of the levels and of the per-step changes (what the progress term pays), the mean
soft - hard gap, and the counts. Episode e of every policy resets with seed e (one target per
seed, drawn at random from the five preshapes).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from swarm_env.agents.controllers.oracle import OracleController
from swarm_env import diff
from swarm_env.env import SwarmHandEnv


def rollout(env, policy, seed, rng, sharpnesses, oracle):
    """(hard IoU (T + 1,), {sharpness: soft IoU (T + 1,)}) of one episode."""
    _, info = env.reset(seed=seed)
    cfg = env.config
    mask = torch.as_tensor(env.target.mask[None])
    hard, soft = [info["iou"]], {s: [] for s in sharpnesses}
    action = np.zeros(cfg.action_dim)

    def record():
        pos = torch.as_tensor(env.particles[0][None])
        for s in sharpnesses:
            soft[s].append(float(diff.soft_iou(pos, mask, cfg, s)[0]))

    record()
    for _ in range(cfg.max_episode_steps):
        if policy == "oracle":
            action = oracle.act(env)
        elif policy == "random":
            action = rng.uniform(-1.0, 1.0, cfg.action_dim)
        else:
            action = np.clip(0.9 * action + 0.3 * rng.normal(size=cfg.action_dim), -1.0, 1.0)
        _, _, _, _, info = env.step(action)
        hard.append(info["iou"])
        record()
    return np.array(hard), {s: np.array(v) for s, v in soft.items()}


def _spearman(a, b):
    rank = lambda x: np.argsort(np.argsort(x)).astype(float)
    return float(np.corrcoef(rank(a), rank(b))[0, 1])


def stats(hard, soft):
    levels = (np.concatenate(hard), np.concatenate(soft))
    changes = (np.concatenate([np.diff(h) for h in hard]), np.concatenate([np.diff(s) for s in soft]))
    return {"states": int(levels[0].size),
            "pearson_level": float(np.corrcoef(*levels)[0, 1]), "spearman_level": _spearman(*levels),
            "pearson_change": float(np.corrcoef(*changes)[0, 1]), "spearman_change": _spearman(*changes),
            "mean_soft_minus_hard": float(np.mean(levels[1] - levels[0])),
            "mean_hard": float(levels[0].mean())}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=5, help="episodes per policy")
    parser.add_argument("--sharpness", default="10,20,50", help="comma-separated soft-threshold slopes")
    args = parser.parse_args(argv)
    sharpnesses = [float(s) for s in args.sharpness.split(",")]
    env = SwarmHandEnv()
    oracle = OracleController()
    start = time.perf_counter()
    runs = {}
    for policy in ("oracle", "random", "random_walk"):
        rng = np.random.default_rng(0)
        runs[policy] = [rollout(env, policy, e, rng, sharpnesses, oracle) for e in range(args.episodes)]
    result = {"episodes_per_policy": args.episodes, "steps": env.config.max_episode_steps,
              "default_sharpness": diff.DEFAULT_SHARPNESS}
    for s in sharpnesses:
        per = {}
        for policy, episodes in runs.items():
            per[policy] = stats([h for h, _ in episodes], [soft[s] for _, soft in episodes])
        pooled = [ep for episodes in runs.values() for ep in episodes]
        per["pooled"] = stats([h for h, _ in pooled], [soft[s] for _, soft in pooled])
        result[f"sharpness_{s:g}"] = per
    result["seconds"] = time.perf_counter() - start
    print(json.dumps(result))


if __name__ == "__main__":
    main()
