"""How much the force-mode action basis gives up: the closed-loop oracle with its forces
restricted to m x m modes (``swarm_env.agents.controllers.actions.mode_fields``) on a held-out set,
mean final IoU overall and per class for each m (0: every region free).

``python -m swarm_env.agents.evaluation.capacity --modes 0,3,4,6 --episodes 2 [--env '{"n_particles": 576}']``

``--env`` takes SwarmHand-v0 options (EnvConfig fields) as a JSON object; default the benchmark's env.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from swarm_env.agents.controllers.actions import mode_fields
from swarm_env.agents.controllers.oracle import OracleController
from swarm_env.agents.evaluation.episodes import held_out_set, run_episode
from swarm_env.env import SwarmHandEnv
from swarm_env.task import EnvConfig

HELD_OUT_SEED = 20_000
"""Reset seed of the first held-out episode (away from eval.py's)."""
APERTURES = (0.2, 0.7)
"""Apertures of the held-out episodes, alternating within each class (eval.py's default)."""


def parse_modes(text: str, region_grid: tuple[int, int]) -> tuple[int, ...]:
    """--modes: comma-separated distinct m, each 0 (every region free) or 1 to the region grid's
    smaller side. ValueError saying what is wrong."""
    largest = min(region_grid)
    modes = []
    for value in text.split(","):
        try:
            m = int(value)
        except ValueError:
            raise ValueError(f"{value.strip()!r} is not an integer (give comma-separated m, e.g. 0,3,4,6)") from None
        if not 0 <= m <= largest:
            raise ValueError(f"m must be 0 (every region free) or 1 to {largest} (m <= {largest}, the region "
                             f"grid's smaller side), got {m}")
        if m in modes:
            raise ValueError(f"m {m} is given twice")
        modes.append(m)
    return tuple(modes)


def capacity(cfg: EnvConfig, modes: tuple[int, ...], episodes: int = 2) -> dict[int, dict[str, float]]:
    """Mean final IoU of the oracle restricted to m x m force modes for each m of modes (0:
    unrestricted), overall ("all") and per class, over ``episodes`` held-out episodes per class
    (``held_out_set(cfg.preshapes, episodes, APERTURES, HELD_OUT_SEED)``); prints a line per m."""
    env = SwarmHandEnv(config=cfg)
    specs = held_out_set(cfg.preshapes, episodes, APERTURES, HELD_OUT_SEED)
    table = {}
    for m in modes:
        fields = mode_fields(*cfg.region_grid, m).astype(np.float64) if m else None
        controller = OracleController(fields=fields)
        finals = {kind: [] for kind in cfg.preshapes}
        for spec in specs:
            finals[spec.kind].append(run_episode(env, controller, spec).final_iou)
        table[m] = {"all": float(np.mean([v for f in finals.values() for v in f])),
                    **{k: float(np.mean(v)) for k, v in finals.items()}}
        print(f"modes {m}: " + " ".join(f"{k} {v:.3f}" for k, v in table[m].items()), flush=True)
    return table


def main(argv: list[str] | None = None) -> dict[int, dict[str, float]]:
    """Mean final IoU of the oracle restricted to m x m force modes (0: unrestricted), overall
    and per class, on eval.py's held-out set layout (seed 20000 on: away from eval.py's).
    Bad arguments exit with a usage error (status 2) naming the option."""
    parser = argparse.ArgumentParser(prog="python -m swarm_env.agents.evaluation.capacity",
                                     description=main.__doc__.split(",")[0])
    parser.add_argument("--modes", default="0,3,4,6", help="comma-separated m (0: every region free)")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per class")
    parser.add_argument("--env", default="{}",
                        help="SwarmHand-v0 options (EnvConfig fields) as a JSON object (default: the benchmark's env)")
    args = parser.parse_args(argv)
    try:
        options = json.loads(args.env)
    except ValueError:
        options = None
    if not isinstance(options, dict):
        parser.error(f"--env: not a JSON object of EnvConfig options: {args.env!r}")
    try:
        cfg = EnvConfig(**options)
    except (TypeError, ValueError) as err:
        parser.error(f"--env: {err}")
    if args.episodes < 1:
        parser.error(f"--episodes: must be >= 1, got {args.episodes}")
    try:
        modes = parse_modes(args.modes, cfg.region_grid)
    except ValueError as err:
        parser.error(f"--modes: {err}")
    return capacity(cfg, modes, args.episodes)


if __name__ == "__main__":
    main()
