"""Does more training, or a changed setting, move a trained APG policy? Continue a run's APG
policy for --episodes batch episodes with changed APGConfig fields at a constant step size, then
score eval.py's held-out set.

    python docs/study/continue_apg.py --run RUN --episodes 70 --lr 1e-4 [--set window=32 ...]

RUN: a run folder with apg/policy.pt (the package's shipped folder included). The policy goes on
learning with the run's APGConfig, --set's fields changed (KEY=VALUE, the value as JSON), the
learning rate constant at --lr, on targets no training episode of the run met (episodes 20,000
on); the optimiser starts fresh. Prints one JSON line: the changes, the training seconds and the
held-out mean final IoU with its per-class means (40 episodes, 8 per class, as eval.py;
velocity_finetune.held_out).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

from swarm_env.agents.controllers.apg import load_apg_policy
from swarm_env.agents.training import apg
from swarm_env.agents.training.config import read_run_config

from velocity_finetune import held_out  # docs/study/velocity_finetune.py, beside this script

FIRST_EPISODE = 20_000
"""The continuation's first training episode index (its targets: apg.episode_seed)."""


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--episodes", type=int, default=70, help="batch episodes of further training")
    parser.add_argument("--lr", type=float, default=1e-4, help="constant Adam step size")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an APGConfig field")
    args = parser.parse_args(argv)
    changes = {}
    for item in args.set:
        key, _, value = item.partition("=")
        changes[key] = json.loads(value)
    torch.set_num_threads(1)
    run_cfg = read_run_config(Path(args.run))
    cfg = dataclasses.replace(run_cfg, apg=dataclasses.replace(run_cfg.apg, lr_schedule="constant",
                                                                learning_rate=args.lr, **changes))
    policy, _ = load_apg_policy(Path(args.run) / apg.POLICY_PATH)
    learner = apg.Learner(cfg)
    learner.policy = policy.train()
    learner.optimizer = torch.optim.Adam(policy.parameters(), lr=args.lr)
    learner.episodes = FIRST_EPISODE
    env = apg.make_env(cfg)
    seconds = {"forward": 0.0, "backward": 0.0, "critic": 0.0}
    start = time.perf_counter()
    for _ in range(args.episodes):
        apg.run_episode(learner, env, cfg, seconds, torch.Generator())
    result = {"run": args.run, "changes": changes, "lr": args.lr, "episodes": args.episodes,
              "train_s": round(time.perf_counter() - start), "held_out": held_out(policy, cfg)}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
