"""Bench sections of the env: "env" and "distance_map".

Section "env": SwarmHand-v0 env-steps/s as a single env, as the native vector env and
  gymnasium's SyncVectorEnv at 16 and 64 envs, against SB3's SubprocVecEnv over 16 single
  envs (bench_env).

Section "distance_map": the shaping potential's distance transform per reset (bench_distance_map).
"""

import numpy as np

from swarm_env.bench.timing import call_seconds, env_steps_per_s


def bench_env(min_seconds=3.0, counts=(16, 64), subproc_envs=16):
    """Section "env": env-steps/s of SwarmHand-v0 at its default config, as a single env, as
    the native vector env and gymnasium's SyncVectorEnv over the single env at each count,
    and SB3's SubprocVecEnv over subproc_envs single envs (fork start method, one process
    per env, as SB3 users run it; more processes than that only slow a 2-core machine
    down). native_over_sb3_subproc is each native figure over that one SB3 figure."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import SubprocVecEnv

    import swarm_env
    from swarm_env.vector import SwarmHandVectorEnv

    rng = np.random.default_rng(0)
    single = gym.make(swarm_env.ENV_ID)
    single.reset(seed=0)
    width = max(max(counts), subproc_envs)
    actions = rng.uniform(-1.0, 1.0, (width, single.action_space.shape[0])).astype(np.float32)

    def step_single():
        single.step(actions[0])

    result = {"config": single.unwrapped.config.to_dict(), "single": env_steps_per_s(step_single, 1, min_seconds)}
    subproc = SubprocVecEnv([lambda: gym.make(swarm_env.ENV_ID) for _ in range(subproc_envs)], start_method="fork")
    subproc.seed(0)
    subproc.reset()
    batch = actions[:subproc_envs]
    reference = env_steps_per_s(lambda: subproc.step(batch), subproc_envs, min_seconds)
    subproc.close()
    result[f"sb3_subproc_{subproc_envs}_envs"] = reference
    for n in counts:
        batch = actions[:n]
        native = SwarmHandVectorEnv(n)
        native.reset(seed=0)
        sync = gym.vector.SyncVectorEnv([lambda: gym.make(swarm_env.ENV_ID) for _ in range(n)])
        sync.reset(seed=0)
        figures = {
            "native": env_steps_per_s(lambda: native.step(batch), n, min_seconds),
            "gymnasium_sync": env_steps_per_s(lambda: sync.step(batch), n, min_seconds),
        }
        figures["native_over_sb3_subproc"] = figures["native"]["env_steps_per_s"] / reference["env_steps_per_s"]
        figures["native_over_gymnasium_sync"] = (figures["native"]["env_steps_per_s"]
                                                 / figures["gymnasium_sync"]["env_steps_per_s"])
        result[f"{n}_envs"] = figures
    return result


def bench_distance_map(repeats=200):
    """Section "distance_map": task.distance_to_mask (scipy's exact transform, reproducible) per
    call in microseconds against cv2's precise transform (the reference it replaced, whose bits
    depended on the output's address: issue 19) on 8 drawn targets' masks, and both beside a
    whole task.draw_target (what an episode reset spends); per_env_step_us spreads the added
    cost over a default-length episode."""
    import cv2

    from swarm_env import task

    cfg = task.EnvConfig()
    masks = [task.draw_target(cfg, np.random.default_rng(seed)).mask for seed in range(8)]

    def per_call_us(fn, inputs, repeats):
        return 1e6 * float(np.mean(call_seconds(fn, inputs, repeats, warm=False)))

    scipy_us = per_call_us(lambda mask: task.distance_to_mask(mask, cfg), masks, repeats)
    cv2_us = per_call_us(lambda mask: cv2.distanceTransform(np.ascontiguousarray(~mask, dtype=np.uint8),
                                                            cv2.DIST_L2, cv2.DIST_MASK_PRECISE), masks, repeats)
    draw_us = per_call_us(lambda seed: task.draw_target(cfg, np.random.default_rng(seed)), range(20), 1)
    return {"cells": list(masks[0].shape), "distance_to_mask_us": scipy_us, "cv2_precise_us": cv2_us,
            "ratio_to_cv2": scipy_us / cv2_us, "draw_target_us": draw_us,
            "per_env_step_us": (scipy_us - cv2_us) / cfg.max_episode_steps}
