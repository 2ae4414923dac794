"""The config fuzz (not a speed figure): `python -m swarm_env.bench.fuzz --steps 1000000 --json`
prints one JSON object, {"cpu_threads": ..., "fuzz": {...}}.

Random valid EnvConfigs (16-576 particles, region grids 1-12 per side, forces, drags, step
durations, obs grids, both target styles, both poses, target map on or off) in the native vector
env under extreme actions; counts env steps, configs, non-finite values, particles outside the
box and exceptions (bench_fuzz). The target is a million env steps with zero of each.
"""

import argparse
import json
import time
import traceback

import numba
import numpy as np

DEFAULT_STEPS = 20_000

FUZZ_ACTIONS = ("uniform", "saturated", "huge", "all_one_way", "shaking", "zero")
"""Action patterns of the fuzz: uniform in [-1, 1]; every entry +-1; entries of magnitude up to
1e6 (clipped by the env); one direction everywhere; the sign flipped every step; no force."""


def _fuzz_config(rng: np.random.Generator):
    """A random valid EnvConfig and the vector env's size for it."""
    from swarm_env.task import PRESHAPES, EnvConfig

    kinds = tuple(k for k in PRESHAPES if rng.random() < 0.6) or (PRESHAPES[rng.integers(len(PRESHAPES))],)
    low = float(rng.uniform(0.0, 1.0))
    cfg = EnvConfig(
        n_particles=int(np.exp(rng.uniform(np.log(16), np.log(576)))),
        region_grid=(int(rng.integers(1, 13)), int(rng.integers(1, 13))),
        max_force=float(np.exp(rng.uniform(np.log(0.1), np.log(50.0)))),
        drag=float(rng.uniform(0.0, 20.0)),
        step_duration=float(rng.uniform(0.002, 0.03)),
        max_episode_steps=int(rng.integers(20, 201)),
        obs_grid=int(rng.integers(4, 33)),
        preshapes=kinds,
        aperture_range=(low, float(rng.uniform(low, 1.0))),
        target_style=str(rng.choice(["mask", "photo"])),
        randomize_pose=bool(rng.random() < 0.5),
        target_in_obs=bool(rng.random() < 0.5),
        velocity_in_obs=bool(rng.random() < 0.5),
    )
    return cfg, int(rng.integers(1, 33))


def _fuzz_actions(pattern: str, t: int, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    if pattern == "uniform":
        return rng.uniform(-1.0, 1.0, shape)
    if pattern == "saturated":
        return rng.choice([-1.0, 1.0], shape)
    if pattern == "huge":
        return rng.uniform(-1.0, 1.0, shape) * 10.0 ** rng.uniform(0.0, 6.0, shape)
    if pattern == "all_one_way":
        angle = rng.uniform(0.0, 2.0 * np.pi)
        return np.tile([np.cos(angle), np.sin(angle)], (shape[0], shape[1] // 2))
    if pattern == "shaking":
        return np.where(np.arange(shape[1]) % 2, 1.0, -1.0)[None, :].repeat(shape[0], 0) * (1 if t % 2 else -1)
    return np.zeros(shape)


def bench_fuzz(steps: int = DEFAULT_STEPS, seed: int = 0) -> dict:
    """Random valid configs and extreme actions in the native vector env until ``steps`` env
    steps (sub-env steps, autoresets included) have run. Each config runs 1-3 episodes' worth
    of vector steps under one action pattern; the swarm, observations, rewards and every
    reward term are checked after every step. An exception ends its config and is recorded
    (type, message, config); the run goes on with the next config."""
    from swarm_env.vector import SwarmHandVectorEnv

    rng = np.random.default_rng(seed)
    counts = {"env_steps": 0, "configs": 0, "resets": 0, "non_finite": 0, "outside_box": 0,
              "outside_observation_space": 0, "exceptions": 0}
    per_pattern = {p: 0 for p in FUZZ_ACTIONS}
    failures = []
    start = time.perf_counter()
    while counts["env_steps"] < steps:
        cfg, num_envs = _fuzz_config(rng)
        pattern = FUZZ_ACTIONS[rng.integers(len(FUZZ_ACTIONS))]
        vector_steps = int(min(rng.integers(1, 4) * cfg.max_episode_steps,
                               -(-(steps - counts["env_steps"]) // num_envs)))
        counts["configs"] += 1
        per_pattern[pattern] += 1
        try:
            venv = SwarmHandVectorEnv(num_envs, config=cfg)
            obs, _ = venv.reset(seed=int(rng.integers(2 ** 31)))
            counts["resets"] += num_envs
            for t in range(vector_steps):
                obs, rewards, terminated, truncated, infos = venv.step(
                    _fuzz_actions(pattern, t, venv.action_space.shape, rng))
                counts["env_steps"] += num_envs
                counts["resets"] += int(np.sum(terminated | truncated))
                terms = [np.asarray(v, dtype=np.float64) for k, v in infos.items()
                         if k.startswith("reward_") or k == "iou"]
                finite = (np.isfinite(obs).all() and np.isfinite(rewards).all()
                          and np.isfinite(venv._pos).all() and np.isfinite(venv._vel).all()
                          and all(np.isfinite(v).all() for v in terms))
                counts["non_finite"] += int(not finite)
                counts["outside_box"] += int(np.sum((venv._pos < 0.0) | (venv._pos > cfg.box_size)))
                counts["outside_observation_space"] += int(obs not in venv.observation_space)
            venv.close()
        except Exception as err:  # the fuzz records every failure and goes on
            counts["exceptions"] += 1
            if len(failures) < 20:
                failures.append({"error": f"{type(err).__name__}: {err}", "config": cfg.to_dict(),
                                 "num_envs": num_envs, "pattern": pattern,
                                 "where": traceback.format_exc(limit=-3)})
    return {**counts, "seed": seed, "seconds": time.perf_counter() - start,
            "env_steps_per_s": counts["env_steps"] / (time.perf_counter() - start),
            "configs_per_action_pattern": per_pattern, "failures": failures}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m swarm_env.bench.fuzz",
                                     description="swarm_env config fuzz: random valid configs under extreme actions")
    parser.add_argument("--json", action="store_true", help="print one JSON object on one line")
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help=f"env steps to run (default {DEFAULT_STEPS})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the configs and actions (default 0)")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    result = {"cpu_threads": numba.get_num_threads(), "fuzz": bench_fuzz(steps=args.steps, seed=args.seed)}
    print(json.dumps(result, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
