"""A policy saved by stable-baselines3 as a controller: ``PolicyController`` acts with a PPO
model's mean action on observations normalised by its frozen VecNormalize statistics, mapped
to region forces when the policy acts with force modes (``swarm_env.agents.controllers.actions``), and
held for ``action_repeat`` env steps when it was trained to decide that seldom
(``ActionRepeatVecEnv``).

``load_ppo_model`` and ``load_vecnormalize`` read the two files, naming a missing or corrupt
one; where a run folder keeps them is ``swarm_env.agents.training.ppo``'s business
(``load_policy_controller``).
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from swarm_env.agents.controllers.actions import HeldDecisions, region_forces
from swarm_env.task import EnvConfig


def load_vecnormalize(path) -> VecNormalize:
    """Saved VecNormalize statistics, frozen (training=False) and without reward scaling; the
    returned object has no venv and serves ``normalize_obs``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no VecNormalize statistics at {path}")
    try:
        with path.open("rb") as f:
            stats = pickle.load(f)
    except Exception as err:  # pickle raises many types on a damaged file
        raise ValueError(f"corrupt VecNormalize statistics {path}: {err}") from err
    if not isinstance(stats, VecNormalize):
        raise ValueError(f"{path} does not hold VecNormalize statistics")
    stats.training = False
    stats.norm_reward = False
    return stats


def load_ppo_model(path, env=None) -> PPO:
    """PPO.load on CPU, naming ``path`` when it is missing or not a model."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no PPO model at {path}")
    try:
        return PPO.load(path, env=env, device="cpu")
    except Exception as err:  # SB3 raises zipfile, pickle, torch or key errors on a bad file
        raise ValueError(f"corrupt PPO model {path}: {err}") from err



class PolicyController(HeldDecisions):
    """A trained SB3 policy as an eval controller: ``act(env) -> action`` (deterministic).

    ``name`` is the algo ("ppo", "dagger"); ``trained_from`` what it learned from and
    ``learned_via`` how (swarm_env.agents.training.ppo names both);
    ``env_config`` the EnvConfig it was trained on, where eval should run it; ``basis`` the
    force-mode basis its actions are coefficients of (None: raw region entries);
    ``action_repeat`` the env steps each decision is held for (HeldDecisions).
    """

    backend = "sb3"

    def __init__(self, name: str, model: PPO, stats: VecNormalize, env_config: EnvConfig,
                 basis: np.ndarray | None, trained_from: str, action_repeat: int = 1, *, learned_via: str):
        super().__init__(action_repeat)
        self.name = name
        self.model = model
        self.stats = stats
        self.env_config = env_config
        self.basis = basis
        self.trained_from = trained_from
        self.learned_via = learned_via
        if model.observation_space.shape != (env_config.observation_dim,):
            raise ValueError(f"the model observes {model.observation_space.shape}, its env config "
                             f"{env_config.observation_dim} entries")
        actions = env_config.action_dim if basis is None else basis.shape[1]
        if model.action_space.shape != (actions,):
            raise ValueError(f"the {name} model acts with {model.action_space.shape[0]} entries, its run "
                             f"config implies {actions} (action_modes)")

    def _decide(self, env) -> np.ndarray:
        obs = env.observation()
        if obs.shape != self.model.observation_space.shape:
            raise ValueError(f"this {self.name} policy was trained on {self.model.observation_space.shape[0]}-"
                             f"entry observations, the env gives {obs.shape[0]}; use the run's env config")
        action, _ = self.model.predict(self.stats.normalize_obs(obs[None]), deterministic=True)
        if self.basis is not None:
            return region_forces(action[0], self.basis)
        return action[0].astype(np.float32)
