"""SB3 PPO on SwarmHand-v0: the training vector env, the model, checkpoints, and the policies
a run folder keeps.

``swarm_env.agents.training.pipeline`` trains with these pieces; ``load_policy_controller(run_dir, algo)``
reads a trained policy back as a controller (``swarm_env.agents.controllers.policy.PolicyController``).
A run folder (see ``train.py``) holds ``config.json`` and, per policy, ``<algo>/model.zip`` and
``<algo>/vecnormalize.pkl``: ``ppo/`` (PPO from reward alone, with ``checkpoints/``) and
``dagger/`` (the DAgger imitation of the oracle, an SB3 PPO model of the same kind).
"""

from __future__ import annotations

import json
import pickle
import random
import re
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor, VecNormalize

from swarm_env.agents.controllers.actions import ActionRepeatVecEnv, ModeActionVecEnv, force_modes
from swarm_env.agents.controllers.policy import PolicyController, load_ppo_model, load_vecnormalize
from swarm_env.agents.training.config import TrainConfig, read_run_config
from swarm_env.agents.training.throughput import EnvTimer
from swarm_env.sb3 import SwarmHandSB3VecEnv

ACTIVATION_MODULES = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}
"""torch modules of swarm_env.agents.training.config.ACTIVATIONS."""
_CHECKPOINT_PREFIX = "ppo"


def make_vec_env(cfg: TrainConfig, *, num_envs: int | None = None, seed: int | None = None,
                 training: bool = True, stats: VecNormalize | None = None) -> VecNormalize:
    """SwarmHandSB3VecEnv -> EnvTimer (swarm_env.agents.training.throughput: the env's own time) [-> ActionRepeatVecEnv
    when cfg.action_repeat > 1] [-> ModeActionVecEnv
    when cfg.action_modes] -> VecMonitor (episode IoU in ``info["episode"]["iou"]``) -> VecNormalize.

    num_envs, seed default to cfg's; training=False gives the eval flavour (statistics frozen,
    rewards left raw), whose statistics EvalCallback copies from the training env. stats:
    saved statistics (``load_vecnormalize``) to continue from instead of fresh ones.
    """
    n = cfg.num_envs if num_envs is None else num_envs
    venv = SwarmHandSB3VecEnv(num_envs=n, **cfg.env)
    venv.seed(cfg.seed if seed is None else seed)
    venv = EnvTimer(venv)
    if cfg.action_repeat > 1:
        venv = ActionRepeatVecEnv(venv, cfg.action_repeat)
    if cfg.action_modes:
        venv = ModeActionVecEnv(venv, *cfg.env_config.region_grid, cfg.action_modes)
    venv = VecMonitor(venv, info_keywords=("iou",))
    if stats is None:
        return VecNormalize(venv, training=training, norm_obs=cfg.norm_obs,
                            norm_reward=cfg.norm_reward and training, clip_obs=cfg.clip_obs,
                            gamma=cfg.gamma)
    stats.set_venv(venv)
    stats.training = training
    stats.norm_reward = cfg.norm_reward and training
    return stats


def ppo_learning_rate(cfg: TrainConfig):
    """SB3's learning_rate for cfg.lr_schedule: the constant, or a LinearSchedule of the progress
    remaining (1 at the start of total_timesteps, 0 at its end)."""
    if cfg.lr_schedule == "constant":
        return cfg.learning_rate
    return LinearSchedule(cfg.learning_rate, cfg.final_learning_rate, 1.0)


def make_ppo(cfg: TrainConfig, venv: VecNormalize, tensorboard_log: str | None = None) -> PPO:
    """A fresh SB3 PPO (MlpPolicy, CPU) with cfg's hyperparameters, seeded with cfg.seed."""
    arch = list(cfg.net_arch)
    return PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
               n_epochs=cfg.n_epochs, learning_rate=ppo_learning_rate(cfg), gamma=cfg.gamma,
               gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, target_kl=cfg.target_kl,
               ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm,
               use_sde=cfg.use_sde, sde_sample_freq=cfg.sde_sample_freq,
               policy_kwargs=dict(net_arch=dict(pi=arch, vf=arch),
                                  activation_fn=ACTIVATION_MODULES[cfg.activation],
                                  log_std_init=cfg.log_std_init),
               tensorboard_log=tensorboard_log, seed=cfg.seed, device="cpu", verbose=0)


def checkpoint_paths(checkpoint_dir: Path, steps: int) -> tuple[Path, Path]:
    """(model .zip, VecNormalize .pkl) of the checkpoint at ``steps``, named as SB3's
    CheckpointCallback(name_prefix="ppo", save_vecnormalize=True) named them (the run folders
    written with it resume too)."""
    return (checkpoint_dir / f"{_CHECKPOINT_PREFIX}_{steps}_steps.zip",
            checkpoint_dir / f"{_CHECKPOINT_PREFIX}_vecnormalize_{steps}_steps.pkl")


def resume_state_path(checkpoint_dir: Path, steps: int) -> Path:
    """The resume state (``resume_state``) that goes with the checkpoint at ``steps``."""
    return checkpoint_dir / f"{_CHECKPOINT_PREFIX}_resume_{steps}_steps.pkl"


def save_policy(model, venv, run_dir: Path, algo: str) -> None:
    """The final policy and its VecNormalize statistics into run_dir/<algo>/ (policy_paths)."""
    model_path, stats_path = policy_paths(run_dir, algo)
    model_path.parent.mkdir(exist_ok=True)
    model.save(model_path)
    venv.save(str(stats_path))


def save_checkpoint(model, venv, checkpoint_dir: Path, resume: dict | None = None) -> Path:
    """Model and VecNormalize at model.num_timesteps, with the resume state when given (only at a
    rollout boundary: resume_state)."""
    model_path, stats_path = checkpoint_paths(checkpoint_dir, model.num_timesteps)
    checkpoint_dir.mkdir(parents=True, exist_ok=True)
    model.save(model_path)
    venv.save(stats_path)
    if resume is not None:
        with resume_state_path(checkpoint_dir, model.num_timesteps).open("wb") as f:
            pickle.dump(resume, f)
    return model_path


def _env_layers(venv) -> list:
    """The vector env and every env it wraps, outermost first."""
    layers = [venv]
    while isinstance(layers[-1], VecEnvWrapper):
        layers.append(layers[-1].venv)
    return layers


def resume_state(model: PPO, venv: VecNormalize, noise_drawn: bool) -> dict:
    """What, besides the model and VecNormalize's statistics, PPO needs to go on from a rollout
    boundary bit for bit: the RNG states (torch: action sampling; numpy: minibatches; random),
    the running envs (the native envs' particles, targets, step counts and generators; VecMonitor's
    episode sums; VecNormalize's discounted returns), the next rollout's first observation and,
    with gSDE, the exploration matrix when this rollout's is drawn (noise_drawn: at a rollout's
    start, not after an update). It refers to the live objects: pickle it at once."""
    layers = _env_layers(venv)
    monitor = next(layer for layer in layers if isinstance(layer, VecMonitor))
    state = {"rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "random": random.getstate()},
             "model": {k: getattr(model, k) for k in ("_last_obs", "_last_episode_starts", "_last_original_obs")},
             "vecnormalize": {k: getattr(venv, k) for k in ("returns", "old_obs", "old_reward")},
             "monitor": {k: getattr(monitor, k) for k in ("episode_returns", "episode_lengths", "episode_count")},
             "env": vars(layers[-1])}
    if model.use_sde and noise_drawn:
        dist = model.policy.action_dist
        state["sde"] = {k: getattr(dist, k).detach().clone() for k in ("exploration_mat", "exploration_matrices")}
    return state


def restore_resume_state(model: PPO, venv: VecNormalize, state: dict) -> None:
    """Put a ``resume_state`` back, at a rollout's start (after SB3 drew its gSDE noise: without
    saved noise, the noise is drawn again from the restored torch state, as the first run did)."""
    torch.set_rng_state(state["rng"]["torch"])
    np.random.set_state(state["rng"]["numpy"])
    random.setstate(state["rng"]["random"])
    layers = _env_layers(venv)
    monitor = next(layer for layer in layers if isinstance(layer, VecMonitor))
    for target, values in ((model, state["model"]), (venv, state["vecnormalize"]), (monitor, state["monitor"]),
                           (layers[-1], state["env"])):
        vars(target).update(values)
    if model.use_sde:
        if "sde" in state:
            vars(model.policy.action_dist).update(state["sde"])
        else:
            model.policy.reset_noise(venv.num_envs)


def load_resume_state(path: Path) -> dict | None:
    """The resume state at path, or None when there is none (a checkpoint taken mid-rollout)."""
    if not path.is_file():
        return None
    try:
        with path.open("rb") as f:
            return pickle.load(f)
    except Exception as err:  # pickle raises many types on a damaged file
        raise ValueError(f"corrupt resume state {path}: {err}") from err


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


POLICY_ALGOS = ("ppo", "dagger")
"""The algos whose policy a run folder keeps in ``<algo>/``."""
TRAINED_FROM = {"ppo": "reward", "dagger": "oracle"}
"""What each policy learned from (swarm_env.agents.evaluation.evaluate reports it as ``trained_from``)."""
LEARNED_VIA = {"ppo": "model-free RL", "dagger": "supervised imitation"}
"""How each policy learned (``learned_via``): PPO's policy gradient from sampled returns, or a
regression on the oracle's actions."""


def policy_paths(run_dir, algo: str) -> tuple[Path, Path]:
    """(model .zip, VecNormalize .pkl) of the final ``algo`` policy in a run folder."""
    return Path(run_dir) / algo / "model.zip", Path(run_dir) / algo / "vecnormalize.pkl"


def load_policy_controller(run_dir, algo: str = "ppo") -> PolicyController:
    """The ``algo`` policy ("ppo" or "dagger") of a train.py run folder: ``<algo>/model.zip`` +
    ``<algo>/vecnormalize.pkl``, or, for a PPO run stopped before the end, its latest checkpoint.

    A missing folder or file raises FileNotFoundError, a corrupt one ValueError, naming the path;
    so does a PPO policy whose provenance its run folder cannot tell (``_ppo_trained_from``).
    """
    if algo not in POLICY_ALGOS:
        raise ValueError(f"no policy for algo {algo!r}; choose from {POLICY_ALGOS}")
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"no run folder at {run_dir}")
    cfg = read_run_config(run_dir).policy_config(algo)
    model_path, stats_path = policy_paths(run_dir, algo)
    trained_from = TRAINED_FROM[algo]
    if algo == "dagger" and not model_path.exists():
        raise FileNotFoundError(f"no dagger policy at {model_path} (train one with "
                                f"`python train.py --algo dagger`)")
    if algo == "ppo":
        if not model_path.exists():
            latest = latest_checkpoint(run_dir / "checkpoints")
            if latest is None:
                raise FileNotFoundError(f"no PPO model at {model_path} and no checkpoint in "
                                        f"{run_dir / 'checkpoints'} (was PPO trained in this run?)")
            _, model_path, stats_path = latest
        trained_from = _ppo_trained_from(run_dir)
    basis = force_modes(*cfg.env_config.region_grid, cfg.action_modes) if cfg.action_modes else None
    return PolicyController(algo, load_ppo_model(model_path), load_vecnormalize(stats_path), cfg.env_config,
                            basis, trained_from, cfg.action_repeat, learned_via=LEARNED_VIA[algo])


RECORDS_REWARD_ONLY_PPO = "action_modes"
"""A field of config.json's "train" that train.py writes since PPO learns from reward alone
(it came in with that change; before it, PPO started from a DAgger warm start whenever
dagger_rounds was set, and only metrics.json's "ppo" entry records that it did)."""


def _ppo_trained_from(run_dir: Path) -> str:
    """What the run's PPO policy learned from: "oracle" where it started from a DAgger warm start
    (run folders written before PPO and DAgger were separated record that under metrics.json's
    "ppo": "dagger"), else "reward".

    metrics.json decides when it has a "ppo" entry. A run killed before train.py wrote it (or
    one whose metrics.json has no PPO entry) is decided by config.json when that was written by
    a train.py whose PPO learns from reward alone. Never guessed: a corrupt or unreadable
    metrics.json raises ValueError, and a run older than that whose metrics.json is missing
    FileNotFoundError, naming the file."""
    metrics_path, config_path = run_dir / "metrics.json", run_dir / "config.json"
    entry = None
    if metrics_path.exists():
        try:
            metrics = json.loads(metrics_path.read_text())
        except OSError as err:
            raise ValueError(f"unreadable metrics.json {metrics_path}: {err}") from err
        except ValueError as err:
            raise ValueError(f"corrupt metrics.json {metrics_path}: {err}; it records what the run's "
                             f"PPO learned from: restore it, or delete it to decide from {config_path}") from err
        if not isinstance(metrics, dict) or not isinstance(metrics.get("ppo", {}), dict):
            raise ValueError(f"corrupt metrics.json {metrics_path}: not a JSON object with a \"ppo\" object "
                             f"(as train.py writes it); restore it, or delete it to decide from {config_path}")
        entry = metrics.get("ppo")
    if entry is not None:
        return "oracle" if "dagger" in entry else "reward"
    # read_run_config has checked config.json; its raw "train" says which train.py wrote it
    if RECORDS_REWARD_ONLY_PPO in json.loads(config_path.read_text())["train"]:
        return "reward"
    older = (f"{config_path} was written before PPO learned from reward alone (it has no "
             f"{RECORDS_REWARD_ONLY_PPO!r}), when PPO could start from a DAgger warm start that only "
             f"metrics.json's \"ppo\" entry records")
    if metrics_path.exists():
        raise ValueError(f"cannot tell what the PPO policy of {run_dir} learned from: {metrics_path} has "
                         f"no \"ppo\" entry and {older}; restore the run's metrics.json")
    raise FileNotFoundError(f"cannot tell what the PPO policy of {run_dir} learned from: no {metrics_path} "
                            f"(train.py writes it when a run ends; a killed run has none) and {older}; "
                            f"restore the run's metrics.json")
