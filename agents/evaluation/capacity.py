"""How much the force-mode action basis gives up: the closed-loop oracle with its forces
restricted to m x m modes (``agents.controllers.actions.mode_fields``) on a held-out set,
mean final IoU overall and per class for each m (0: every region free).

``python -m agents.evaluation.capacity --modes 0,3,4,6 --episodes 2``
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.controllers.actions import mode_fields
from agents.controllers.oracle import OracleController
from agents.evaluation.episodes import held_out_set, run_episode
from swarm_env.env import SwarmHandEnv
from swarm_env.task import EnvConfig


def main(argv: list[str] | None = None) -> dict[int, dict[str, float]]:
    """Mean final IoU of the oracle restricted to m x m force modes (0: unrestricted), overall
    and per class, on eval.py's held-out set layout (seed 20000 on: away from eval.py's)."""
    parser = argparse.ArgumentParser(description=main.__doc__.split(",")[0])
    parser.add_argument("--modes", default="0,3,4,6", help="comma-separated m (0: every region free)")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per class")
    args = parser.parse_args(argv)
    cfg = EnvConfig()
    env = SwarmHandEnv(config=cfg)
    specs = held_out_set(cfg.preshapes, args.episodes, (0.2, 0.7), 20_000)
    table = {}
    for m in (int(v) for v in args.modes.split(",")):
        fields = mode_fields(*cfg.region_grid, m).astype(np.float64) if m else None
        controller = OracleController(fields=fields)
        finals = {kind: [] for kind in cfg.preshapes}
        for spec in specs:
            finals[spec.kind].append(run_episode(env, controller, spec).final_iou)
        table[m] = {"all": float(np.mean([v for f in finals.values() for v in f])),
                    **{k: float(np.mean(v)) for k, v in finals.items()}}
        print(f"modes {m}: " + " ".join(f"{k} {v:.3f}" for k, v in table[m].items()), flush=True)
    return table


if __name__ == "__main__":
    main()
