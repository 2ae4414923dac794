"""The oracle on larger swarms: per-class final IoU on the held-out set, and the formation picture.

    python docs/make_oracle_formations.py --particles 576 --episodes 2
    python docs/make_oracle_formations.py --particles 576,2304 --episodes 1 --reassign-every 1,10 \
        --png docs/oracle_formations_576_2304.png

For each swarm size the single env is built with ``n_particles`` only, so its substeps are
derived (EnvConfig.step_duration) and every episode lasts the same 1.06 s of physical time.
Episodes are swarm_env.agents.evaluation.episodes' held-out set (its default apertures and seeds, the first
``episodes`` per class); one JSON line per size gives the per-class mean final IoU, and the
picture shows the final state of each class's first episode, one row per size. The oracle's
assignment is O(N^3) (seconds per step at 2,304 particles): --reassign-every 10 there keeps an
episode to a few minutes (OracleConfig.reassign_every).
"""

from __future__ import annotations

import argparse
import json
import time

from swarm_env.agents.controllers.oracle import OracleConfig, OracleController
from swarm_env.agents.evaluation.episodes import held_out_set, run_episode, summarise
from swarm_env.agents.evaluation.evaluate import EvalConfig
from swarm_env.env import SwarmHandEnv


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",")]


def evaluate_size(particles: int, episodes: int, reassign_every: int) -> tuple[dict, dict]:
    """Per-class final IoU of the oracle at this swarm size, and each class's first episode."""
    env = SwarmHandEnv(render_mode="rgb_array", n_particles=particles)
    cfg = env.config
    defaults = EvalConfig(run="unused")
    specs = held_out_set(cfg.preshapes, episodes, defaults.apertures, defaults.seed)
    controller = OracleController(OracleConfig(reassign_every=reassign_every))
    start = time.perf_counter()
    done, first = [], {}
    for spec in specs:
        done.append(run_episode(env, controller, spec, record=spec.kind not in first))
        first.setdefault(spec.kind, done[-1])
    stats = summarise(done, cfg.preshapes, defaults.success_iou)
    return {"n_particles": particles, "substeps": cfg.substeps, "episode_seconds": cfg.step_seconds * cfg.max_episode_steps,
            "reassign_every": reassign_every, "episodes_per_class": episodes, "mean_iou": stats["mean_iou"],
            "per_class": stats["per_class"], "wall_s": time.perf_counter() - start}, first


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--particles", type=_ints, default=[576], help="comma-separated swarm sizes")
    parser.add_argument("--episodes", type=int, default=1, help="held-out episodes per class")
    parser.add_argument("--reassign-every", type=_ints, default=None,
                        help="comma-separated, one per size (default 1 each)")
    parser.add_argument("--png", help="write the formation picture here")
    args = parser.parse_args(argv)
    every = args.reassign_every or [1] * len(args.particles)
    if len(every) != len(args.particles):
        parser.error("--reassign-every needs one value per --particles entry")
    rows = []
    for particles, k in zip(args.particles, every):
        result, first = evaluate_size(particles, args.episodes, k)
        print(json.dumps(result), flush=True)
        rows.append((result, first))
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        cols = len(rows[0][1])
        fig, axes = plt.subplots(len(rows), cols, figsize=(2.0 * cols, 2.3 * len(rows)), squeeze=False)
        for r, (result, first) in enumerate(rows):
            for ax, (kind, episode) in zip(axes[r], first.items()):
                ax.imshow(episode.final_frame)
                ax.set_axis_off()
                ax.set_title(f"N = {result['n_particles']}, {kind}: IoU {episode.final_iou:.2f}", fontsize=7)
        fig.suptitle(f"oracle after {rows[0][0]['episode_seconds']:.2f} s (200 env steps) at every swarm size",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(args.png, dpi=72)
        plt.close(fig)


if __name__ == "__main__":
    main()
