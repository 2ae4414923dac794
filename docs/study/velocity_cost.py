"""What the velocity map (EnvConfig.velocity_in_obs) costs the native vector env: process CPU
time per env step with and without it, the target map observed in both, the same 200-step
random-action rollout (5 warm-up steps left out), the best of three repeats.

    python docs/study/velocity_cost.py
"""

import time

import numpy as np

from swarm_env.vector import SwarmHandVectorEnv


def cpu_us_per_env_step(num_envs: int, velocity: bool, steps: int = 200, warmup: int = 5) -> float:
    env = SwarmHandVectorEnv(num_envs, target_in_obs=True, velocity_in_obs=velocity)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, num_envs, 128)).astype(np.float32)
    for t in range(warmup):
        env.step(actions[t])
    start = time.process_time()
    for t in range(warmup, steps):
        env.step(actions[t])
    return (time.process_time() - start) / (steps - warmup) / num_envs * 1e6


if __name__ == "__main__":
    for num_envs in (16, 64):
        best = {v: min(cpu_us_per_env_step(num_envs, v) for _ in range(3)) for v in (False, True)}
        print(f"{num_envs} envs: {best[False]:.1f} -> {best[True]:.1f} CPU-us per env step with the velocity "
              f"map ({best[True] / best[False]:.3f}x)")
