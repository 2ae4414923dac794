"""How settled each controller leaves the swarm: eval.py's held-out episodes (40, 8 per class),
and per class at the episode's end the IoU's two halves, the forces still applied and the
particles' speed.

    python docs/study/settling.py --run RUN [--controllers apg,oracle] [--json]
    python docs/study/settling.py --run RUN --controllers apg --scale-from 150 --scale 0.5

Per class, means over its episodes after the last step: coverage |S and T| / |T| (the share of
the target the swarm covers) and precision |S and T| / |S| (the share of the swarm on the
target), with S the swarm's cells at half the rest density or more (the benchmark IoU's raster)
and T the target's; the mean |action| entry; the particles' mean speed [m/s]; the final IoU. With --scale-from T, every controller's forces
are multiplied by --scale from env step T on (0: switched off): does the swarm hold its shape
without them?
A run folder as eval.py reads it (``--run`` of ``python eval.py``; the package's shipped
policies: ``python -c "from swarm_env.agents.evaluation.pretrained import pretrained_dir;
print(pretrained_dir())"``).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from swarm_env import raster
from swarm_env.agents.evaluation.episodes import held_out_set, run_episode
from swarm_env.agents.evaluation.evaluate import EvalConfig
from swarm_env.agents.evaluation.runs import build_controller, load_run, observed_env_config
from swarm_env.env import SwarmHandEnv


class Scaled:
    """A controller whose actions are multiplied by scale from env step start on."""

    def __init__(self, inner, start: int, scale: float):
        self.inner, self.start, self.scale, self.name = inner, start, scale, inner.name

    def act(self, env):
        action = self.inner.act(env)
        return action * self.scale if env.elapsed_steps >= self.start else action


def settling(run: str, controllers: list[str], scale_from: int | None = None, scale: float = 1.0) -> dict:
    folder = load_run(run)
    cfg = folder.env_config
    defaults = EvalConfig(run=run)
    specs = held_out_set(cfg.preshapes, defaults.episodes, defaults.apertures, defaults.seed)
    phys = cfg.physics
    result = {}
    for name in controllers:
        controller = build_controller(name, folder, defaults.seed)
        env = SwarmHandEnv(config=observed_env_config(controller, cfg))
        if scale_from is not None:
            controller = Scaled(controller, scale_from, scale)
        rows: dict[str, list] = {}
        for spec in specs:
            episode = run_episode(env, controller, spec, record=True)
            pos, vel, actions = episode.states
            mask = episode.target.mask
            density = np.zeros(mask.shape)
            raster.number_density_raster(pos[-1], phys.dx, phys.h, cfg.box_size, cfg.box_size, density)
            swarm = density >= 0.5
            both = np.sum(swarm & mask)
            rows.setdefault(spec.kind, []).append(
                [both / mask.sum(), both / max(swarm.sum(), 1), np.abs(actions[-1]).mean(),
                 np.linalg.norm(vel[-1], axis=1).mean(), episode.final_iou])
        result[name] = {kind: dict(zip(("coverage", "precision", "mean_abs_action", "mean_speed", "final_iou"),
                                       np.mean(values, axis=0).round(4).tolist()))
                        for kind, values in rows.items()}
    return result


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True, help="run folder (train.py's, or the shipped policies' folder)")
    parser.add_argument("--controllers", default="apg,oracle", help="comma-separated controller names")
    parser.add_argument("--scale-from", type=int, default=None, help="env step from which the forces are scaled")
    parser.add_argument("--scale", type=float, default=0.0, help="their factor from then on (default 0: off)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    result = settling(args.run, [c.strip() for c in args.controllers.split(",")], args.scale_from, args.scale)
    if args.scale_from is not None:
        means = {name: float(np.mean([row["final_iou"] for row in kinds.values()])) for name, kinds in result.items()}
        print(f"forces x {args.scale:g} from env step {args.scale_from}: mean final IoU "
              + ", ".join(f"{name} {mean:.3f}" for name, mean in means.items()))
    if args.json:
        print(json.dumps(result))
        return
    for name, kinds in result.items():
        for kind, row in kinds.items():
            print(f"{name:8s} {kind:11s} " + "  ".join(f"{k} {v:.3f}" for k, v in row.items()))


if __name__ == "__main__":
    main()
