"""DAgger imitation of the privileged oracle (swarm_env.agents.controllers.oracle): the ``dagger`` controller.

Round 0 follows the oracle, later rounds the current policy; every visited observation is
labelled with the oracle's action and the policy's mean is fitted to all labels so far. The
policy then imitates a controller that sees the target and the particles: what it learned is
the oracle's, not the reward's, and reports say so (``trained_from: "oracle"``). The policy is
an SB3 PPO model's, so that it is saved, loaded and evaluated as PPO's is.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from swarm_env.agents.controllers.oracle import OracleController
from swarm_env.agents.training.config import DAGGER_SEED_OFFSET, TrainConfig
from swarm_env.env import SwarmHandEnv


def dagger_imitation(model: PPO, venv: VecNormalize, cfg: TrainConfig) -> dict:
    """Fit the policy mean of ``model`` to the oracle by DAgger (cfg.dagger_*), in place.

    Episodes run on a single SwarmHandEnv of cfg's env config; observations are normalised as
    PPO will see them (venv's statistics, updated with the visited observations when
    cfg.norm_obs). Returns per-round figures: samples so far, final fit loss, and the mean
    final IoU of the episodes the round ran (the oracle's in round 0, the policy's after).
    """
    env = SwarmHandEnv(config=cfg.env_config)
    oracle = OracleController()
    policy = model.policy
    optimiser = torch.optim.Adam(policy.parameters(), lr=cfg.dagger_lr)
    generator = torch.Generator().manual_seed(cfg.seed)
    observations, labels, rounds = [], [], []
    steps = cfg.env_config.max_episode_steps
    for round_ in range(cfg.dagger_rounds):
        finals = []
        for episode in range(cfg.dagger_episodes):
            obs, _ = env.reset(seed=cfg.seed + DAGGER_SEED_OFFSET + round_ * cfg.dagger_episodes + episode)
            for _ in range(steps):
                expert = oracle.act(env)
                observations.append(obs)
                labels.append(expert)
                if round_ == 0:
                    action = expert
                else:
                    action, _ = model.predict(venv.normalize_obs(obs[None]), deterministic=True)
                    action = action[0]
                obs, _, _, _, info = env.step(action)
            finals.append(info["iou"])
        x = np.array(observations, dtype=np.float32)
        if cfg.norm_obs:
            venv.obs_rms.update(x[-steps * cfg.dagger_episodes:])
        loss = _fit_policy_mean(policy, optimiser, venv.normalize_obs(x), np.array(labels),
                                cfg.dagger_epochs, cfg.batch_size, generator)
        rounds.append({"round": round_, "samples": len(x), "fit_loss": loss,
                       "episode_final_iou": float(np.mean(finals))})
        print(f"DAgger round {round_}: {len(x)} labelled steps, fit loss {loss:.4f}, "
              f"{'oracle' if round_ == 0 else 'policy'} final IoU {np.mean(finals):.3f}")
    return {"rounds": rounds}


def _fit_policy_mean(policy, optimiser, x, y, epochs, batch_size, generator) -> float:
    """Minibatch Adam on the mean squared error of the Gaussian policy's mean; the last loss."""
    x, y = torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)
    policy.set_training_mode(True)
    for _ in range(epochs):
        order = torch.randperm(len(x), generator=generator)
        for start in range(0, len(x), batch_size):
            batch = order[start:start + batch_size]
            features = policy.extract_features(x[batch], policy.pi_features_extractor)
            latent = policy.mlp_extractor.forward_actor(features)
            loss = ((policy.action_net(latent) - y[batch]) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    policy.set_training_mode(False)
    return loss.item()
