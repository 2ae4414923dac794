"""Stable-Baselines3 ``VecEnv`` over the native vector env (SB3 rejects gymnasium VectorEnvs)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from swarm_env.vector import SwarmHandVectorEnv


class SwarmHandSB3VecEnv(VecEnv):
    """SB3's VecEnv API over ``SwarmHandVectorEnv`` run in SAME_STEP autoreset mode.

    ``reset()`` returns observations only and uses the seeds given to ``seed()`` (sub-env i
    gets seed + i, as in the native env); ``step_wait`` returns (obs, rewards float32,
    dones, infos) with ``infos[i]["terminal_observation"]`` and ``"TimeLimit.truncated"`` at
    an episode's end and the new episode's first observation in obs.
    """

    def __init__(self, num_envs: int = 16, max_episode_steps: int | None = None, **options):
        self.venv = SwarmHandVectorEnv(num_envs, max_episode_steps=max_episode_steps,
                                       autoreset_mode=AutoresetMode.SAME_STEP, **options)
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions: np.ndarray | None = None

    @property
    def config(self):
        return self.venv.config

    def reset(self):
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        options = self._options[0] if self._options[0] else None
        obs, infos = self.venv.reset(seed=seeds, options=options)
        self.reset_infos = self._split(infos)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        per_env = self._split(infos)
        ended = np.flatnonzero(dones)
        final = self._split(infos["final_info"]) if ended.size else None
        for i in ended:
            per_env[i] = final[i]
            per_env[i]["terminal_observation"] = infos["final_obs"][i]
            per_env[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, per_env

    def close(self) -> None:
        self.venv.close()

    def get_images(self):
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError("SwarmHandSB3VecEnv shares one batched env; set attributes on it directly")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError("SwarmHandSB3VecEnv has no per-env objects to call methods on")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def _split(self, infos: dict) -> list[dict]:
        """Gymnasium's dict of arrays -> SB3's list of per-env dicts (masks dropped)."""
        out = [{} for _ in range(self.num_envs)]
        for key, values in infos.items():
            if key.startswith("_") or key in ("final_obs", "final_info"):
                continue
            if isinstance(values, np.ndarray) and values.ndim == 1 and values.dtype != object:
                # one conversion per key: tolist() gives each entry as item() does
                values = values.tolist()
            for i in range(self.num_envs):
                value = values[i]
                out[i][key] = value.item() if isinstance(value, np.generic) else value
        return out
