"""PPO on SwarmHand-v0: training configuration, vector env, model, and the trained controller.

``train.py`` trains with these pieces; ``load_ppo_controller(run_dir)`` gives eval the trained
policy as a controller. A run folder (see ``train.py``) holds ``config.json``,
``ppo/model.zip`` and ``ppo/vecnormalize.pkl`` (and ``checkpoints/``); the controller
normalises observations with the saved VecNormalize statistics, frozen, and acts with the
policy's mean action.

Why the DAgger warm start (measured on this 2-core machine, seed 0, held-out eval env of 20-25
episodes): PPO from scratch (16 envs, lr 3e-4, gamma 0.98, log std -1, no observation
normalisation) went from 0.14 (zero action) to 0.21 mean final IoU in 100k steps, with gamma
0.95, 32 envs or log std -1.6 no better; VecNormalize on the observations gave the same IoU
at 25k steps with an approx KL of 0.3-1 per update (0.08 without). The oracle-labelled
DAgger warm start reaches 0.757 after 8 rounds and 0.811 after the default 24 (about 10
minutes); PPO fine-tuning at lr 1e-5..3e-4 then held or lowered that IoU in every run
(default: 0.811 -> 0.782 over 200k steps).
"""

from __future__ import annotations

import json
import math
import pickle
import re
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from agents.oracle import OracleController
from swarm_env.env import SwarmHandEnv
from swarm_env.sb3 import SwarmHandSB3VecEnv
from swarm_env.task import EnvConfig

ALGOS = ("mlp", "ppo", "all")
ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}
# The eval env's seeds are offset from the training seed so its targets are held out
# from the training episodes' first draws.
EVAL_SEED_OFFSET = 10_000
# DAgger's episodes are seeded far from both the training envs' and the eval env's seeds.
DAGGER_SEED_OFFSET = 1_000_000
_CHECKPOINT_PREFIX = "ppo"


@dataclass(frozen=True)
class TrainConfig:
    """Everything ``train.py`` needs; ``python train.py`` runs ``TrainConfig()``.

    Step counts are env steps summed over all parallel envs (SB3's ``num_timesteps``).
    """

    name: str | None = None
    """Run folder name under ``out``; None: ``"<algo>_seed<seed>"``."""
    out: str = "runs"
    """Folder that holds the run folders."""
    algo: str = "all"
    """What to train: "mlp" (the paper's MLP), "ppo", or "all" (the MLP first, then PPO)."""
    seed: int = 0
    """Seeds the MLP's initialisation, PPO's torch/numpy state and the training envs (env i
    gets seed + i); the eval env gets seed + EVAL_SEED_OFFSET."""
    resume: bool = False
    """Continue the run folder's PPO from its latest checkpoint (its saved config is used;
    only total_timesteps is taken from this config)."""
    total_timesteps: int = 200_000
    """PPO's budget in env steps (with resume: the total, counting the steps already done).
    Short by default: PPO fine-tuning has not improved on the DAgger warm start here (500k
    steps at learning_rate 3e-5 took the held-out IoU from 0.776 to 0.711)."""
    num_envs: int = 16
    """Parallel training envs (one batched SPH kernel call steps them all)."""
    n_steps: int = 128
    """Steps per env per rollout; a rollout is num_envs * n_steps transitions."""
    batch_size: int = 512
    """Minibatch size of each gradient step."""
    n_epochs: int = 5
    """Passes over each rollout."""
    learning_rate: float = 1e-5
    """Adam step size (constant); small, so PPO refines the warm-started policy rather than
    overwriting it (3e-4 and 1e-4 lost IoU within 50k steps after the warm start, 3e-5 within
    500k). From scratch 3e-4 is the usual choice."""
    gamma: float = 0.98
    """Discount: an effective horizon of about 50 of the 200 steps of an episode."""
    gae_lambda: float = 0.95
    """GAE's bias/variance trade-off."""
    clip_range: float = 0.2
    """PPO's ratio clip."""
    target_kl: float | None = 0.02
    """Stop an update's epochs early once the approximate KL exceeds 1.5 x this (None: never)."""
    ent_coef: float = 0.0
    """Entropy bonus (the state-independent log std already keeps exploring)."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layers of the policy and (separately) of the value network."""
    activation: str = "tanh"
    """Hidden activation: "tanh" or "relu"."""
    log_std_init: float = -2.0
    """Initial log std of the Gaussian policy (std 0.14 of the [-1, 1] force range per entry:
    enough to explore around the warm-started mean without wrecking its formations; from
    scratch -1, std 0.37, is the better start)."""
    norm_obs: bool = False
    """VecNormalize observations (running mean/std). Off: the observation is already in
    [-1, 1], and standardising the rarely occupied grid cells blows them up to the clip."""
    norm_reward: bool = True
    """VecNormalize rewards by the running std of the discounted return (training only)."""
    clip_obs: float = 10.0
    """Clip of the normalised observations."""
    dagger_rounds: int = 24
    """Rounds of the DAgger warm start before PPO (0: PPO from scratch; see the module notes).
    Round 0 follows the oracle (agents.oracle), later rounds the current policy; every visited
    observation is labelled with the oracle's action and the policy mean is fitted to all
    labels so far."""
    dagger_episodes: int = 20
    """Episodes per DAgger round (seeded from seed + DAGGER_SEED_OFFSET)."""
    dagger_epochs: int = 20
    """Passes over the labelled data after each round (mean squared action error, Adam)."""
    dagger_lr: float = 1e-3
    """Adam step size of the DAgger fit."""
    checkpoint_every: int = 100_000
    """Save model + VecNormalize to checkpoints/ every this many env steps (0: only at the
    end and on Ctrl-C)."""
    eval_every: int = 100_000
    """Evaluate the deterministic policy every this many env steps (0: only at the end)."""
    eval_episodes: int = 25
    """Episodes of each evaluation (run in parallel on as many eval envs)."""
    torch_threads: int = 1
    """torch.set_num_threads during training: the env kernel uses the other core."""
    progress_bar: bool = True
    """Show SB3's progress bar (tqdm + rich)."""
    env: dict = field(default_factory=dict)
    """SwarmHand-v0 options (EnvConfig fields); {} is the benchmark's default env."""

    def __post_init__(self):
        if self.name is not None and (not isinstance(self.name, str) or not self.name
                                      or self.name in (".", "..") or re.search(r"[/\\]", self.name)):
            raise ValueError(f"name must be a plain folder name (no '/' or '\\'), got {self.name!r}")
        if not isinstance(self.out, str) or not self.out:
            raise ValueError(f"out must be a non-empty path, got {self.out!r}")
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {tuple(ACTIVATIONS)}, got {self.activation!r}")
        for name, low in (("seed", 0), ("total_timesteps", 1), ("num_envs", 1), ("n_steps", 2),
                          ("batch_size", 2), ("n_epochs", 1), ("checkpoint_every", 0),
                          ("eval_every", 0), ("eval_episodes", 1), ("torch_threads", 1),
                          ("dagger_rounds", 0), ("dagger_episodes", 1), ("dagger_epochs", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.batch_size > self.num_envs * self.n_steps:
            raise ValueError(f"batch_size must be <= num_envs * n_steps = {self.num_envs * self.n_steps}, "
                             f"got {self.batch_size}")
        for name, low, high in (("learning_rate", 0.0, math.inf), ("dagger_lr", 0.0, math.inf),
                                ("gamma", 0.0, 1.0),
                                ("gae_lambda", 0.0, 1.0), ("clip_range", 0.0, math.inf),
                                ("max_grad_norm", 0.0, math.inf), ("clip_obs", 0.0, math.inf)):
            value = getattr(self, name)
            if not _is_real(value) or not low < value <= high:
                raise ValueError(f"{name} must be a number in ({low}, {high}], got {value!r}")
        if self.target_kl is not None and (not _is_real(self.target_kl) or self.target_kl <= 0):
            raise ValueError(f"target_kl must be None or a number > 0, got {self.target_kl!r}")
        for name in ("ent_coef", "vf_coef"):
            value = getattr(self, name)
            if not _is_real(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not _is_real(self.log_std_init):
            raise ValueError(f"log_std_init must be a finite number, got {self.log_std_init!r}")
        arch = tuple(self.net_arch)
        if not arch or any(isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 1 for w in arch):
            raise ValueError(f"net_arch must be a non-empty sequence of integers >= 1, got {self.net_arch!r}")
        object.__setattr__(self, "net_arch", tuple(int(w) for w in arch))
        for name in ("resume", "norm_obs", "norm_reward", "progress_bar"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if not isinstance(self.env, dict):
            raise ValueError(f"env must be a dict of EnvConfig options, got {type(self.env).__name__}")
        try:
            EnvConfig.from_kwargs(**self.env)
        except (TypeError, ValueError) as err:
            raise ValueError(f"env: {err}") from err

    @property
    def run_name(self) -> str:
        return self.name if self.name is not None else f"{self.algo}_seed{self.seed}"

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.run_name

    @property
    def env_config(self) -> EnvConfig:
        return EnvConfig.from_kwargs(**self.env)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        """Inverse of to_dict (lists back to tuples, as JSON stores them); unknown keys raise."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown TrainConfig field(s) {unknown}")
        data = dict(data)
        if "net_arch" in data:
            data["net_arch"] = tuple(data["net_arch"])
        if "env" in data:
            data["env"] = {k: tuple(v) if isinstance(v, list) else v for k, v in data["env"].items()}
        return cls(**data)


def _is_real(value) -> bool:
    return (not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
            and math.isfinite(value))


def make_vec_env(cfg: TrainConfig, *, num_envs: int | None = None, seed: int | None = None,
                 training: bool = True, stats: VecNormalize | None = None) -> VecNormalize:
    """SwarmHandSB3VecEnv -> VecMonitor (episode IoU in ``info["episode"]["iou"]``) -> VecNormalize.

    num_envs, seed default to cfg's; training=False gives the eval flavour (statistics frozen,
    rewards left raw), whose statistics EvalCallback copies from the training env. stats:
    saved statistics (``load_vecnormalize``) to continue from instead of fresh ones.
    """
    n = cfg.num_envs if num_envs is None else num_envs
    venv = SwarmHandSB3VecEnv(num_envs=n, **cfg.env)
    venv.seed(cfg.seed if seed is None else seed)
    venv = VecMonitor(venv, info_keywords=("iou",))
    if stats is None:
        return VecNormalize(venv, training=training, norm_obs=cfg.norm_obs,
                            norm_reward=cfg.norm_reward and training, clip_obs=cfg.clip_obs,
                            gamma=cfg.gamma)
    stats.set_venv(venv)
    stats.training = training
    stats.norm_reward = cfg.norm_reward and training
    return stats


def make_ppo(cfg: TrainConfig, venv: VecNormalize, tensorboard_log: str | None = None) -> PPO:
    """A fresh SB3 PPO (MlpPolicy, CPU) with cfg's hyperparameters, seeded with cfg.seed."""
    arch = list(cfg.net_arch)
    return PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
               n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
               gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, target_kl=cfg.target_kl,
               ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm,
               policy_kwargs=dict(net_arch=dict(pi=arch, vf=arch),
                                  activation_fn=ACTIVATIONS[cfg.activation],
                                  log_std_init=cfg.log_std_init),
               tensorboard_log=tensorboard_log, seed=cfg.seed, device="cpu", verbose=0)


def dagger_warm_start(model: PPO, venv: VecNormalize, cfg: TrainConfig) -> dict:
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


def checkpoint_paths(checkpoint_dir: Path, steps: int) -> tuple[Path, Path]:
    """(model .zip, VecNormalize .pkl) of the checkpoint at ``steps``, named as SB3's
    CheckpointCallback(name_prefix="ppo", save_vecnormalize=True) names them."""
    return (checkpoint_dir / f"{_CHECKPOINT_PREFIX}_{steps}_steps.zip",
            checkpoint_dir / f"{_CHECKPOINT_PREFIX}_vecnormalize_{steps}_steps.pkl")


def latest_checkpoint(checkpoint_dir: Path) -> tuple[int, Path, Path] | None:
    """(steps, model, vecnormalize) of the checkpoint with the most steps that has both
    files, or None when there is none."""
    pattern = re.compile(rf"{_CHECKPOINT_PREFIX}_(\d+)_steps\.zip")
    found = []
    for path in Path(checkpoint_dir).glob(f"{_CHECKPOINT_PREFIX}_*_steps.zip"):
        match = pattern.fullmatch(path.name)
        if match:
            steps = int(match.group(1))
            model, stats = checkpoint_paths(Path(checkpoint_dir), steps)
            if stats.is_file():
                found.append((steps, model, stats))
    return max(found) if found else None


def read_run_config(run_dir) -> TrainConfig:
    """The TrainConfig saved in ``run_dir/config.json``; missing or invalid raises naming it."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no run config at {path} (is {run_dir} a train.py run folder?)")
    try:
        return TrainConfig.from_dict(json.loads(path.read_text())["train"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"corrupt run config {path}: {err}") from err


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


class PPOController:
    """A trained PPO policy as an eval controller: ``act(env) -> action`` (deterministic).

    ``env_config`` is the EnvConfig the policy was trained on; eval should run it there.
    """

    name = "ppo"

    def __init__(self, model: PPO, stats: VecNormalize, env_config: EnvConfig):
        self.model = model
        self.stats = stats
        self.env_config = env_config
        if model.observation_space.shape != (env_config.observation_dim,):
            raise ValueError(f"the model observes {model.observation_space.shape}, its env config "
                             f"{env_config.observation_dim} entries")

    def act(self, env) -> np.ndarray:
        obs = env.unwrapped.observation()
        if obs.shape != self.model.observation_space.shape:
            raise ValueError(f"this PPO policy was trained on {self.model.observation_space.shape[0]}-entry "
                             f"observations, the env gives {obs.shape[0]}; use the run's env config")
        action, _ = self.model.predict(self.stats.normalize_obs(obs[None]), deterministic=True)
        return action[0].astype(np.float32)


def load_ppo_controller(run_dir) -> PPOController:
    """The PPO policy of a train.py run folder: ``ppo/model.zip`` + ``ppo/vecnormalize.pkl``,
    or, for a run stopped before the end, its latest checkpoint.

    A missing folder or file raises FileNotFoundError, a corrupt one ValueError, naming the path.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"no run folder at {run_dir}")
    cfg = read_run_config(run_dir)
    model_path, stats_path = run_dir / "ppo" / "model.zip", run_dir / "ppo" / "vecnormalize.pkl"
    if not model_path.exists():
        latest = latest_checkpoint(run_dir / "checkpoints")
        if latest is None:
            raise FileNotFoundError(f"no PPO model at {model_path} and no checkpoint in "
                                    f"{run_dir / 'checkpoints'} (was PPO trained in this run?)")
        _, model_path, stats_path = latest
    return PPOController(load_ppo_model(model_path), load_vecnormalize(stats_path), cfg.env_config)
