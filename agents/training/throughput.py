"""Where PPO training's time goes: the env alone against PPO as a whole.

``EnvTimer`` wraps the SB3 vector env (innermost, under VecMonitor and VecNormalize) and
adds up the wall time of its resets and steps; ``ThroughputCallback`` splits ``learn`` into
its rollout phases (env steps, the policy's forward pass, VecNormalize, the rollout buffer,
callbacks) and its update phases (PPO's epochs over the rollout, logging). ``summary`` turns
both into env-steps/s of the env alone and of PPO as a whole, and seconds per part.
"""

from __future__ import annotations

import time

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from swarm_env.threads import threading_layer


class EnvTimer(VecEnvWrapper):
    """Pass-through VecEnvWrapper that counts env-steps and the wall seconds spent in the env."""

    def __init__(self, venv):
        super().__init__(venv)
        self.seconds = 0.0
        self.env_steps = 0

    def reset(self):
        start = time.perf_counter()
        obs = self.venv.reset()
        self.seconds += time.perf_counter() - start
        return obs

    def step_async(self, actions):
        start = time.perf_counter()
        self.venv.step_async(actions)
        self.seconds += time.perf_counter() - start

    def step_wait(self):
        start = time.perf_counter()
        result = self.venv.step_wait()
        self.seconds += time.perf_counter() - start
        self.env_steps += self.num_envs
        return result


def find_env_timer(venv) -> EnvTimer:
    """The EnvTimer inside a chain of VecEnvWrappers (ValueError when there is none)."""
    while not isinstance(venv, EnvTimer):
        if not isinstance(venv, VecEnvWrapper):
            raise ValueError("the vector env has no EnvTimer inside")
        venv = venv.venv
    return venv


class ThroughputCallback(BaseCallback):
    """Times ``learn``'s rollout phases (on_rollout_start to on_rollout_end) and update phases
    (on_rollout_end to the next rollout or the end of training) against the env's EnvTimer."""

    def __init__(self, timer: EnvTimer):
        super().__init__()
        self.timer = timer
        self.rollout_s = 0.0
        self.update_s = 0.0
        self.wall_s = 0.0
        self._marks = {}

    def _on_training_start(self) -> None:
        now = time.perf_counter()
        self._marks = {"start": now, "env_s": self.timer.seconds, "env_steps": self.timer.env_steps,
                       "update": None}

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if self._marks["update"] is not None:
            self.update_s += now - self._marks["update"]
            self._marks["update"] = None
        self._marks["rollout"] = now

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        now = time.perf_counter()
        self.rollout_s += now - self._marks["rollout"]
        self._marks["update"] = now

    def _on_training_end(self) -> None:
        now = time.perf_counter()
        if self._marks["update"] is not None:
            self.update_s += now - self._marks["update"]
            self._marks["update"] = None
        self.wall_s = now - self._marks["start"]

    def summary(self, evaluation_s: float = 0.0) -> dict:
        """env-steps/s of the env alone and of PPO as a whole, and the seconds of each part:
        env (resets and steps), policy_forward_and_buffer (the rest of the rollouts: forward
        pass, VecNormalize, buffer, callbacks but evaluation), evaluation (the periodic
        held-out evaluations, given by the caller), ppo_update (epochs of minibatch updates
        and logging), other (learn's own bookkeeping); and numba's threading layer, which
        moves the env's speed (swarm_env.threads)."""
        env_s = self.timer.seconds - self._marks["env_s"]
        steps = self.timer.env_steps - self._marks["env_steps"]
        parts = {"env": env_s, "policy_forward_and_buffer": self.rollout_s - env_s - evaluation_s,
                 "evaluation": evaluation_s, "ppo_update": self.update_s,
                 "other": self.wall_s - self.rollout_s - self.update_s}
        return {"env_steps": int(steps), "wall_s": self.wall_s, "threading_layer": threading_layer(),
                "ppo_env_steps_per_s": steps / self.wall_s if self.wall_s > 0 else None,
                "env_alone_env_steps_per_s": steps / env_s if env_s > 0 else None,
                "seconds": parts,
                "share": {k: v / self.wall_s for k, v in parts.items()} if self.wall_s > 0 else None}
