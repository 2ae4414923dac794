"""Does the velocity map help a trained policy? Fine-tune a conv APG policy trained without it,
with it (arm "velocity") or without it (arm "control"), and score eval.py's held-out set.

    python docs/study/velocity_finetune.py --run RUN --arm velocity --episodes 4
    python docs/study/velocity_finetune.py --run RUN --arm control --episodes 4

RUN: a run folder whose conv APG policy (apg/policy.pt) did not observe the velocity map (the
release before's long run, or its shipped folder). Arm "velocity" widens the policy's first
convolution by the map's two channels with zero weights, so it starts as the same function, and
trains observing the velocity map (APGConfig.observe_velocity); arm "control" trains the policy
as it is, without it. Both: the run's APGConfig but a constant learning rate (--lr), --episodes batch
episodes on targets no training episode of the run met (episodes 10,000 on), then the held-out
mean final IoU (40 episodes, 8 per class, as eval.py). Prints one JSON line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from swarm_env.agents.controllers.apg import APGController, APGPolicy, load_apg_policy
from swarm_env.agents.evaluation.episodes import held_out_set, run_episode
from swarm_env.agents.evaluation.evaluate import EvalConfig
from swarm_env.agents.training import apg
from swarm_env.agents.training.config import read_run_config
from swarm_env.env import SwarmHandEnv

FIRST_EPISODE = 10_000
"""The fine-tuning's first training episode index (its targets: apg.episode_seed)."""


def widened(policy: APGPolicy, observation_dim: int) -> APGPolicy:
    """The conv policy reading the velocity map too, its two new input channels at zero weight."""
    arch = policy.arch
    wide = APGPolicy(observation_dim, tuple(arch["region_grid"]), tuple(arch["hidden"]), arch["activation"],
                     arch["action_modes"], "conv", arch["obs_grid"], arch["channels"], velocity=True)
    state = policy.state_dict()
    first = "net.0.body.0.weight"
    weight = torch.zeros_like(wide.state_dict()[first])
    weight[:, :state[first].shape[1]] = state[first]
    wide.load_state_dict({**state, first: weight})
    return wide


def held_out(policy: APGPolicy, cfg) -> dict:
    env = SwarmHandEnv(config=cfg.apg_env_config)
    defaults = EvalConfig(run="unused")
    specs = held_out_set(cfg.env_config.preshapes, defaults.episodes, defaults.apertures, defaults.seed)
    controller = APGController(policy, cfg.apg_env_config, cfg.apg.action_repeat)
    episodes = [run_episode(env, controller, spec) for spec in specs]
    policy.train()
    per_class = {k: float(np.mean([e.final_iou for e in episodes if e.spec.kind == k])) for k in cfg.env_config.preshapes}
    return {"mean": float(np.mean([e.final_iou for e in episodes])), "per_class": per_class}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--arm", choices=("velocity", "control"), required=True)
    parser.add_argument("--episodes", type=int, default=4, help="batch episodes of fine-tuning")
    parser.add_argument("--lr", type=float, default=2e-4, help="constant Adam step size")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    run_cfg = read_run_config(Path(args.run))
    policy, _ = load_apg_policy(Path(args.run) / "apg" / "policy.pt")
    if run_cfg.apg_env_config.velocity_in_obs or policy.arch.get("kind") != "conv":
        raise SystemExit(f"{args.run}: needs a conv APG policy trained without the velocity map")
    cfg = dataclasses.replace(run_cfg, apg=dataclasses.replace(
        run_cfg.apg, lr_schedule="constant", learning_rate=args.lr, observe_velocity=args.arm == "velocity"))
    if args.arm == "velocity":
        policy = widened(policy, cfg.apg_env_config.observation_dim)
    learner = apg.Learner(cfg)
    learner.policy = policy.train()
    learner.optimizer = torch.optim.Adam(policy.parameters(), lr=args.lr)
    learner.episodes = FIRST_EPISODE
    result = {"run": args.run, "arm": args.arm, "lr": args.lr, "episodes": args.episodes,
              "env_steps": args.episodes * cfg.apg.num_envs * cfg.env_config.max_episode_steps,
              "before": held_out(policy, cfg)}
    train_env = apg.make_env(cfg)
    seconds = {"forward": 0.0, "backward": 0.0, "critic": 0.0}
    start = time.perf_counter()
    for _ in range(args.episodes):
        apg.run_episode(learner, train_env, cfg, seconds, torch.Generator())
    result["train_s"] = time.perf_counter() - start
    result["after"] = held_out(policy, cfg)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
