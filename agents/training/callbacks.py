"""Held-out IoU while SB3 trains: ``FinalIoU`` records the final IoU of finished episodes
(an ``evaluate_policy`` callback; the RLlib backend uses it too), ``IoUEvalCallback`` evaluates
on a re-seeded env every ``eval_every`` steps into an evaluation history, ``IoULogCallback``
logs the training episodes' IoU, ``final_evaluation`` scores the final policy,
``evaluate_batch_policy`` any deterministic batch policy (the RLlib and gradient learners');
``RolloutCheckpoints`` writes checkpoints with their resume state at rollout boundaries.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import sync_envs_normalization

from swarm_env.agents.training.config import EVAL_SEED_OFFSET, TrainConfig
from swarm_env.agents.training.ppo import restore_resume_state, resume_state, save_checkpoint
from swarm_env.task import EnvConfig
from swarm_env.vector import SwarmHandVectorEnv


class FinalIoU:
    """evaluate_policy callback: collects (preshape, final IoU) of every finished episode."""

    def __init__(self):
        self.episodes: list[tuple[str, float]] = []

    def __call__(self, locals_, globals_):
        if locals_["done"]:
            info = locals_["info"]
            self.episodes.append((info["preshape"], float(info["iou"])))

    def summary(self) -> dict:
        ious = np.array([iou for _, iou in self.episodes])
        kinds = sorted({kind for kind, _ in self.episodes})
        return {"episodes": len(self.episodes), "mean_final_iou": float(ious.mean()),
                "per_class": {k: float(np.mean([i for kind, i in self.episodes if kind == k])) for k in kinds}}


class IoUEvalCallback(EvalCallback):
    """SB3's EvalCallback that re-seeds its env before each evaluation (the same held-out
    targets every time), logs the mean final IoU as ``eval/mean_final_iou`` and keeps each
    evaluation's summary with SB3's step count (policy decisions), the env steps (decisions x
    ``action_repeat``) and the training wall time (seconds since
    ``wall_start`` plus ``wall_offset``, the earlier sessions' time) in ``history``."""

    def __init__(self, eval_env, eval_seed: int, wall_start: float, wall_offset: float = 0.0,
                 action_repeat: int = 1, **kwargs):
        super().__init__(eval_env, **kwargs)
        self.action_repeat = action_repeat
        self.eval_seed = eval_seed
        self.wall_start = wall_start
        self.wall_offset = wall_offset
        self.history: list[dict] = []
        self.seconds = 0.0
        """Wall seconds spent in the evaluations."""
        self._recorder = FinalIoU()

    def _log_success_callback(self, locals_, globals_):
        super()._log_success_callback(locals_, globals_)
        before = len(self._recorder.episodes)
        self._recorder(locals_, globals_)
        if len(self._recorder.episodes) > before:
            self.logger.record_mean("eval/mean_final_iou", self._recorder.episodes[-1][1])

    def _on_step(self) -> bool:
        due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if due:
            start = time.perf_counter()
            self.eval_env.seed(self.eval_seed)
            self._recorder = FinalIoU()
        keep_going = super()._on_step()
        if due:
            self.history.append({"timesteps": int(self.num_timesteps),
                                 "env_steps": int(self.num_timesteps) * self.action_repeat,
                                 "wall_s": self.wall_offset + time.perf_counter() - self.wall_start,
                                 **self._recorder.summary()})
            self.seconds += time.perf_counter() - start
        return keep_going


class IoULogCallback(BaseCallback):
    """Logs the training episodes' mean final IoU (VecMonitor's info keyword) per rollout."""

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        ious = [ep["iou"] for ep in self.model.ep_info_buffer if "iou" in ep]
        if ious:
            self.logger.record("rollout/ep_final_iou_mean", float(np.mean(ious)))


def final_evaluation(model, venv, eval_env, cfg: TrainConfig) -> dict:
    """Mean final IoU of the deterministic policy over cfg.eval_episodes held-out episodes."""
    sync_envs_normalization(venv, eval_env)
    eval_env.seed(cfg.seed + EVAL_SEED_OFFSET)
    recorder = FinalIoU()
    evaluate_policy(model, eval_env, n_eval_episodes=cfg.eval_episodes, deterministic=True,
                    callback=recorder)
    return recorder.summary()


def evaluate_batch_policy(decide, cfg: TrainConfig, seed: int, action_repeat: int = 1,
                          env_config: EnvConfig | None = None) -> dict:
    """Mean final IoU (overall and per class, as FinalIoU.summary) of a deterministic batch policy,
    ``decide(obs float32 (E, dim)) -> actions (E, action_dim)``, on cfg.eval_episodes held-out
    envs of the native vector env (sub-env i seeded seed + i, one episode each), deciding at
    env steps 0, action_repeat, 2 action_repeat, ... and holding each action in between.
    env_config: the env as the policy observes it (default: the run's, cfg.env_config)."""
    env = SwarmHandVectorEnv(num_envs=cfg.eval_episodes, config=env_config or cfg.env_config)
    obs, _ = env.reset(seed=seed)
    for t in range(env.max_episode_steps):
        if t % action_repeat == 0:
            actions = decide(obs)
        obs, _, _, _, info = env.step(actions)
    recorder = FinalIoU()
    recorder.episodes = [(kind, float(iou)) for kind, iou in zip(info["preshape"], info["iou"])]
    return recorder.summary()


class RolloutCheckpoints(BaseCallback):
    """Checkpoints with their resume state at the first rollout start at or after every multiple
    of ``every`` env steps (0: none), where nothing of a rollout or an update is half done; given
    a resume state (``restore``), puts it back at the first rollout start, before any env step."""

    def __init__(self, venv, checkpoint_dir: Path, every: int, restore: dict | None = None):
        super().__init__()
        self.venv = venv
        self.checkpoint_dir = checkpoint_dir
        self.every = every
        self.restore = restore
        self._saved = 0

    def _on_training_start(self) -> None:
        self._saved = self.model.num_timesteps // self.every if self.every else 0

    def _on_rollout_start(self) -> None:
        if self.restore is not None:
            restore_resume_state(self.model, self.venv, self.restore)
            self.restore = None
        elif self.every and self.model.num_timesteps // self.every > self._saved:
            self._saved = self.model.num_timesteps // self.every
            save_checkpoint(self.model, self.venv, self.checkpoint_dir,
                            resume_state(self.model, self.venv, noise_drawn=True))

    def _on_step(self) -> bool:
        return True
