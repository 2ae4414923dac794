"""PPO on Ray RLlib (``TrainConfig.backend="rllib"``): RLlib's current API stack (RLModule,
Learner, EnvRunner) on a local or existing Ray cluster, with the SB3 ``ppo``'s env, reward,
observation, network and hyperparameters. Needs the ``ray`` extra (``pip install -e ".[ray]"``);
nothing outside this module imports ray.

Network (``SB3MlpPPOModule``): RLlib's DefaultPPOTorchRLModule built from the model config
``fcnet_hiddens=net_arch, fcnet_activation=activation, vf_share_layers=False,
head_fcnet_hiddens=[], free_log_std=True`` is SB3's MlpPolicy layer for layer: separate pi and
vf MLPs (net_arch, activation), a linear action-mean layer, a linear value layer and a
state-independent log std parameter. The subclass only initialises it as SB3 does (orthogonal,
gain sqrt(2) hidden, 0.01 action mean, 1 value, zero biases, log std = log_std_init).

Sampling: each env runner builds SwarmHand-v0 through ``gym.make_vec`` with
``gym_env_vectorize_mode=VECTOR_ENTRY_POINT``, i.e. one native ``SwarmHandVectorEnv`` of
``cfg.runner_envs`` swarms stepped by one batched kernel call. Runner k's sub-env i is seeded
``seed + (k - 1) * runner_envs + i`` (the driver's runner, k = 0, as k = 1), so the training envs
are the SB3 run's envs seed + 0 .. seed + num_envs - 1. Rewards are scaled as by SB3's
VecNormalize (norm_reward: divide by the running std of the discounted return, clip at 10),
each runner keeping its own statistics; gymnasium's NormalizeReward resets the return on
termination only, and SwarmHand episodes only truncate, so the return runs on over episodes.

Hyperparameters (TrainConfig -> RLlib PPOConfig): n_steps -> rollout_fragment_length,
num_envs * n_steps -> train_batch_size_per_learner, batch_size -> minibatch_size, n_epochs ->
num_epochs, learning_rate -> lr (constant), gamma, gae_lambda -> lambda_, clip_range ->
clip_param, ent_coef -> entropy_coeff, vf_coef -> vf_loss_coeff, max_grad_norm -> grad_clip
(global norm); value clipping off (vf_clip_param inf), as in SB3. target_kl: RLlib has no epoch
early stop, so it is RLlib's adaptive KL penalty target (use_kl_loss, kl_target; None: off).
RLlib standardises advantages over the train batch, SB3 per minibatch.

Run folder (as SB3's, see train.py): config.json, metrics.json, tb/rllib_1 (TensorBoard),
checkpoints/rllib_<steps>_steps/ (Algorithm checkpoints, restorable with --resume) and rllib/
(the final Algorithm checkpoint). ``load_rllib_controller`` gives eval the policy's mean action.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import socket
import sys
import time
import types
from pathlib import Path

import gymnasium as gym
import numpy as np
import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.rl_module.rl_module import RLModule, RLModuleSpec
from ray.rllib.utils.metrics import (ENV_RUNNER_RESULTS, ENV_RUNNER_SAMPLING_TIMER, LEARNER_RESULTS,
                                    LEARNER_UPDATE_TIMER, NUM_ENV_STEPS_SAMPLED,
                                    SYNCH_WORKER_WEIGHTS_TIMER, TIMERS)
from ray.tune.registry import register_env

from swarm_env.agents.controllers.policy import PolicyController
from swarm_env.agents.training.callbacks import evaluate_batch_policy
from swarm_env.agents.training.config import EVAL_SEED_OFFSET, TrainConfig, read_run_config
from swarm_env.env import SwarmHandEnv
from swarm_env.task import EnvConfig
from swarm_env.vector import SwarmHandVectorEnv

BACKEND = "rllib"
ENV_NAME = "swarm_hand_rllib"
"""RLlib's name of the env creator (make_env) registered in every process that builds the PPO."""
LOCAL_OBJECT_STORE_BYTES = 200 * 1024 ** 2
"""Object store of a local cluster: a rollout of 2,048 268-float observations is ~2 MB."""
CONNECT_TIMEOUT_S = 5.0
"""How long a --ray-address gets to accept a TCP connection before it is reported unreachable."""
FINAL_DIR = "rllib"
CHECKPOINT_DIR = "checkpoints"
_CHECKPOINT = re.compile(r"rllib_(\d+)_steps")
_MODULE_PATH = ("learner_group", "learner", "rl_module", DEFAULT_MODULE_ID)
"""Where an Algorithm checkpoint keeps the trained RLModule."""
REWARD_CLIP = 10.0
"""SB3 VecNormalize's clip_reward."""


class SB3MlpPPOModule(DefaultPPOTorchRLModule):
    """RLlib's default PPO module with SB3's MlpPolicy initialisation (see the module notes);
    ``model_config["log_std_init"]`` is the initial log std."""

    def setup(self):
        super().setup()
        hidden = [self.encoder.actor_encoder]
        if not self.inference_only:
            hidden.append(self.encoder.critic_encoder)
        for encoder in hidden:
            for layer in encoder.modules():
                if isinstance(layer, torch.nn.Linear):
                    _orthogonal(layer, math.sqrt(2))
        _orthogonal(_only_linear(self.pi), 0.01)
        if not self.inference_only:
            _orthogonal(_only_linear(self.vf), 1.0)
        with torch.no_grad():
            self.pi.log_std.fill_(float(self.model_config["log_std_init"]))


def _orthogonal(layer: torch.nn.Linear, gain: float) -> None:
    torch.nn.init.orthogonal_(layer.weight, gain=gain)
    torch.nn.init.zeros_(layer.bias)


def _only_linear(head) -> torch.nn.Linear:
    layers = [m for m in head.modules() if isinstance(m, torch.nn.Linear)]
    if len(layers) != 1:
        raise ValueError(f"expected a single linear output layer in {head}, found {len(layers)}")
    return layers[0]


def model_config(cfg: TrainConfig) -> dict:
    """RLlib's DefaultModelConfig keys that give SB3's MlpPolicy (plus SB3's log_std_init)."""
    return {"fcnet_hiddens": list(cfg.net_arch), "fcnet_activation": cfg.activation,
            "vf_share_layers": False, "head_fcnet_hiddens": [], "free_log_std": True,
            "log_std_init": cfg.log_std_init}


class _RunnerSeeds(gym.vector.VectorWrapper):
    """Seeds this runner's sub-envs after the envs of the runners before it (module notes).

    RLlib resets runner k's env with ``seed = base_seed + k`` (k = 0: the driver's runner)."""

    def __init__(self, env, base_seed: int):
        super().__init__(env)
        self.base_seed = base_seed

    def reset(self, *, seed=None, options=None):
        if isinstance(seed, (int, np.integer)):
            runner = int(seed) - self.base_seed
            seed = self.base_seed + (max(runner, 1) - 1) * self.num_envs
        return self.env.reset(seed=seed, options=options)


def make_env(ctx):
    """RLlib env creator: ``ctx`` is the env_config ppo_config sets, with ``num_envs`` added by
    RLlib for the vector entry point (without it: a single env)."""
    options = dict(ctx["env"])
    if "num_envs" not in ctx:
        return SwarmHandEnv(**options)
    env = _RunnerSeeds(SwarmHandVectorEnv(num_envs=ctx["num_envs"], **options), ctx["seed"])
    if ctx["norm_reward"]:
        env = gym.wrappers.vector.NormalizeReward(env, gamma=ctx["gamma"], epsilon=1e-8)
        env = gym.wrappers.vector.ClipReward(env, -REWARD_CLIP, REWARD_CLIP)
    return env


def _log_final_iou(*, episode, metrics_logger=None, **kwargs):
    metrics_logger.log_value("ep_final_iou", float(episode.get_infos(-1)["iou"]), reduce="mean",
                             window=100)


def ppo_config(cfg: TrainConfig, seed: int | None = None) -> PPOConfig:
    """RLlib PPOConfig of cfg (mapping in the module notes); seed defaults to cfg.seed."""
    register_env(ENV_NAME, make_env)
    seed = cfg.seed if seed is None else seed
    env_config = {"env": dict(cfg.env), "seed": seed, "norm_reward": cfg.norm_reward, "gamma": cfg.gamma}
    return (
        PPOConfig()
        .framework("torch")
        .environment(ENV_NAME, env_config=env_config, normalize_actions=False, clip_actions=True)
        .env_runners(num_env_runners=cfg.num_env_runners, num_envs_per_env_runner=cfg.runner_envs,
                     gym_env_vectorize_mode=gym.VectorizeMode.VECTOR_ENTRY_POINT,
                     rollout_fragment_length=cfg.n_steps, num_cpus_per_env_runner=1,
                     create_local_env_runner=cfg.num_env_runners == 0)
        .learners(num_learners=0)
        .rl_module(rl_module_spec=RLModuleSpec(module_class=SB3MlpPPOModule, model_config=model_config(cfg)))
        .training(lr=cfg.learning_rate, gamma=cfg.gamma, lambda_=cfg.gae_lambda,
                  clip_param=cfg.clip_range, vf_clip_param=float("inf"),
                  entropy_coeff=cfg.ent_coef, vf_loss_coeff=cfg.vf_coef,
                  grad_clip=cfg.max_grad_norm, grad_clip_by="global_norm",
                  use_kl_loss=cfg.target_kl is not None,
                  **({} if cfg.target_kl is None else {"kl_target": cfg.target_kl}),
                  train_batch_size_per_learner=cfg.num_envs * cfg.n_steps,
                  minibatch_size=cfg.batch_size, num_epochs=cfg.n_epochs)
        .callbacks(on_episode_end=_log_final_iou)
        .debugging(seed=seed, log_level="WARN")
    )


# ---------------------------------------------------------------------------------------
# The Ray cluster

def check_ray_address(address: str | None) -> None:
    """ValueError within CONNECT_TIMEOUT_S when nobody listens at a host:port address (ray.init
    itself retries for a long time). None (a local cluster) and "auto" pass."""
    if address is None or address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"ray_address must be 'auto', HOST:PORT or ray://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise ValueError(f"no Ray cluster at ray_address {address!r} ({err}); start its head with "
                         "`ray start --head`, or leave ray_address out to start a local cluster") from None


@contextlib.contextmanager
def ray_cluster(cfg: TrainConfig):
    """Connect to cfg.ray_address, or start a local cluster (enough CPUs for the env runners,
    a small object store, no dashboard); disconnect at the end. An already connected
    ray (e.g. a notebook's ray.init) is used as it is and left connected."""
    if ray.is_initialized():
        yield
        return
    if cfg.ray_address is None:
        ray.init(address="local", num_cpus=max(os.cpu_count() or 1, cfg.num_env_runners),
                 object_store_memory=LOCAL_OBJECT_STORE_BYTES, include_dashboard=False,
                 logging_level="warning", log_to_driver=False)
    else:
        check_ray_address(cfg.ray_address)
        try:
            ray.init(address=cfg.ray_address, logging_level="warning", log_to_driver=False)
        except ConnectionError as err:
            raise ValueError(f"cannot join the Ray cluster at {cfg.ray_address!r}: {err}") from None
    try:
        yield
    finally:
        ray.shutdown()


def env_runner_nodes(algo) -> list[str]:
    """Node id of every remote env runner (the driver's, when it samples, is not listed)."""
    return sorted(algo.env_runner_group.foreach_env_runner(
        lambda runner: ray.get_runtime_context().get_node_id(), local_env_runner=False))


# ---------------------------------------------------------------------------------------
# Checkpoints, evaluation and the controller

def checkpoint_path(checkpoint_dir: Path, steps: int) -> Path:
    return Path(checkpoint_dir) / f"rllib_{steps}_steps"


def latest_checkpoint(checkpoint_dir: Path) -> tuple[int, Path] | None:
    """(steps, folder) of the Algorithm checkpoint with the most steps, or None."""
    found = [(int(m.group(1)), p) for p in Path(checkpoint_dir).glob("rllib_*_steps")
             if (m := _CHECKPOINT.fullmatch(p.name)) and (p / _MODULE_PATH[0]).is_dir()]
    return max(found) if found else None


def mean_actions(module: RLModule, obs: np.ndarray) -> np.ndarray:
    """The Gaussian policy's mean for a batch of observations, clipped to [-1, 1] (float32)."""
    with torch.no_grad():
        out = module.forward_inference({"obs": torch.as_tensor(obs, dtype=torch.float32)})
    inputs = out["action_dist_inputs"].numpy()
    return np.clip(inputs[:, : inputs.shape[1] // 2], -1.0, 1.0).astype(np.float32)


def evaluate_module(module: RLModule, cfg: TrainConfig) -> dict:
    """Mean final IoU of the policy's mean action on the held-out eval envs of the SB3 run
    (cfg.eval_episodes envs seeded seed + EVAL_SEED_OFFSET + i, one episode each)."""
    return evaluate_batch_policy(lambda obs: mean_actions(module, obs), cfg, cfg.seed + EVAL_SEED_OFFSET)


class _MeanActionPolicy:
    """An RLModule behind SB3's ``predict`` as PolicyController calls it (the mean action)."""

    def __init__(self, module: RLModule):
        self.module = module
        self.observation_space = module.observation_space
        self.action_space = module.action_space

    def predict(self, obs: np.ndarray, deterministic: bool = True):
        assert deterministic, "eval controllers act with the mean action"
        return mean_actions(self.module, obs), None


class _RawObservations:
    """PolicyController's observation normaliser for RLlib policies, which observe raw (norm_obs is
    refused on the rllib backend)."""

    @staticmethod
    def normalize_obs(obs: np.ndarray) -> np.ndarray:
        return obs


class RLlibPPOController(PolicyController):
    """A trained RLlib PPO policy as an eval controller: ``act(env) -> mean action`` (on the
    raw region entries, from reward alone)."""

    backend = BACKEND

    def __init__(self, module: RLModule, env_config: EnvConfig):
        super().__init__("ppo", _MeanActionPolicy(module), _RawObservations(), env_config, None, "reward",
                         learned_via="model-free RL")


FORMER_MODULE_NAMES = ("agents.rllib", "agents.training.rllib")
"""Where this module lived before: checkpoints pickle their module class by its module's name,
``agents.rllib.SB3MlpPPOModule`` before agents/ had rooms, ``agents.training.rllib.SB3MlpPPOModule``
before the package was installed as ``swarm_env.agents`` (README, "Layout")."""


@contextlib.contextmanager
def _former_module_names():
    """While a checkpoint loads, the former names resolve to this module, so that run folders
    trained before a move still load (the names are not importable otherwise). Their parent
    packages (``agents``, ``agents.training``) get bare stand-ins where no module of that name is
    loaded, since unpickling imports a name's parents first."""
    stand_ins = {}
    for name in FORMER_MODULE_NAMES:
        parts = name.split(".")
        stand_ins.update({".".join(parts[:i]): types.ModuleType(".".join(parts[:i])) for i in range(1, len(parts))})
    aliases = {**stand_ins, **dict.fromkeys(FORMER_MODULE_NAMES, sys.modules[__name__])}
    added = [name for name in aliases if name not in sys.modules]
    for name in added:
        sys.modules[name] = aliases[name]
    try:
        yield
    finally:
        for name in added:
            del sys.modules[name]


def load_module(checkpoint: Path) -> RLModule:
    path = Path(checkpoint).joinpath(*_MODULE_PATH)
    if not path.is_dir():
        raise FileNotFoundError(f"no RLlib module at {path}")
    try:
        with _former_module_names():
            module = RLModule.from_checkpoint(path)
    except Exception as err:  # pickle, torch or msgpack errors on a damaged checkpoint
        raise ValueError(f"corrupt RLlib checkpoint {checkpoint}: {err}") from err
    module.eval()
    return module


def load_rllib_controller(run_dir) -> RLlibPPOController:
    """The RLlib PPO policy of a train.py run folder: ``rllib/`` or, for a run stopped before
    the end, its latest checkpoint. Missing files raise FileNotFoundError, corrupt ones ValueError."""
    run_dir = Path(run_dir)
    cfg = read_run_config(run_dir)
    checkpoint = run_dir / FINAL_DIR
    if not checkpoint.is_dir():
        latest = latest_checkpoint(run_dir / CHECKPOINT_DIR)
        if latest is None:
            raise FileNotFoundError(f"no RLlib checkpoint at {checkpoint} nor in {run_dir / CHECKPOINT_DIR} "
                                    "(was PPO trained in this run?)")
        checkpoint = latest[1]
    return RLlibPPOController(load_module(checkpoint), cfg.env_config)


# ---------------------------------------------------------------------------------------
# Training

def _due(before: int, after: int, every: int) -> bool:
    return every > 0 and after // every > before // every


def train_rllib_ppo(cfg: TrainConfig, run_dir: Path, previous: dict | None) -> dict:
    """Train (or, with cfg.resume, continue) PPO on RLlib; returns its metrics entry (the SB3
    entry's keys, plus the env runners' node ids per session)."""
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    checkpoint_dir = run_dir / CHECKPOINT_DIR
    start_steps = 0
    if cfg.resume:
        latest = latest_checkpoint(checkpoint_dir)
        if latest is None:
            raise FileNotFoundError(f"--resume: no RLlib checkpoint (rllib_<steps>_steps/) in {checkpoint_dir}")
        start_steps, resume_from = latest
    result = dict(previous or {})
    history = list(result.get("eval_history", []))
    with ray_cluster(cfg):
        started = time.perf_counter()
        # Fresh episodes after a resume, not a replay of the first session's draws.
        algo = ppo_config(cfg, seed=cfg.seed + start_steps).build_algo()
        if cfg.resume:
            algo.restore_from_path(resume_from)
            print(f"resuming from {resume_from} at {start_steps} steps")
        nodes = env_runner_nodes(algo)
        where = f"{len(set(nodes))} node(s)" if nodes else "the driver"
        print(f"RLlib PPO: {max(cfg.num_env_runners, 1)} env runner(s) x {cfg.runner_envs} envs on "
              f"{where}; set up in {time.perf_counter() - started:.1f} s", flush=True)
        eval_module = RLModuleSpec(module_class=SB3MlpPPOModule, model_config=model_config(cfg),
                                   observation_space=algo.env_runner_group.get_spaces()[DEFAULT_MODULE_ID][0],
                                   action_space=algo.env_runner_group.get_spaces()[DEFAULT_MODULE_ID][1],
                                   inference_only=True).build()

        def evaluate(steps: int) -> dict:
            weights = algo.learner_group.get_weights([DEFAULT_MODULE_ID])[DEFAULT_MODULE_ID]
            eval_module.set_state(weights)
            summary = {"timesteps": steps, **evaluate_module(eval_module, cfg)}
            writer.add_scalar("eval/mean_final_iou", summary["mean_final_iou"], steps)
            return summary

        writer = SummaryWriter(str(run_dir / "tb" / "rllib_1"))
        steps, interrupted, iteration = start_steps, False, {}
        bar = tqdm(total=cfg.total_timesteps, initial=steps, unit="step", disable=not cfg.progress_bar)
        start = time.perf_counter()
        try:
            while steps < cfg.total_timesteps:
                iteration = algo.train()
                before, steps = steps, steps + int(iteration[ENV_RUNNER_RESULTS][NUM_ENV_STEPS_SAMPLED])
                bar.update(steps - before)
                _log_iteration(writer, iteration, steps, steps - before, bar)
                if _due(before, steps, cfg.checkpoint_every):
                    algo.save_to_path(checkpoint_path(checkpoint_dir, steps))
                if _due(before, steps, cfg.eval_every):
                    history.append(evaluate(steps))
                    bar.write(f"[rllib] {steps} steps: eval mean final IoU {history[-1]['mean_final_iou']:.3f}")
        except KeyboardInterrupt:
            interrupted = True
        wall = time.perf_counter() - start
        bar.close()
        path = checkpoint_path(checkpoint_dir, steps)
        if not path.exists():
            algo.save_to_path(path)
        done = steps - start_steps
        session = {"from_timesteps": start_steps, "to_timesteps": steps, "wall_s": wall,
                   "steps_per_s": done / wall if wall > 0 else None, "interrupted": interrupted,
                   "env_runners": cfg.num_env_runners, "envs_per_runner": cfg.runner_envs,
                   "env_runner_nodes": nodes, "iteration_s": _iteration_timers(iteration)}
        result["backend"] = BACKEND
        result["sessions"] = list(result.get("sessions", [])) + [session]
        result["timesteps"] = steps
        result["eval_history"] = history
        result["interrupted"] = interrupted
        if interrupted:
            print(f"\ninterrupted at {steps} steps: checkpoint saved to {path}; continue with --resume")
        else:
            algo.save_to_path(run_dir / FINAL_DIR)
            result["final_eval"] = evaluate(steps)
            result["final_eval"].pop("timesteps")
            print(f"PPO (RLlib): {steps} steps, {done / wall:.0f} steps/s this session; final eval mean "
                  f"IoU {result['final_eval']['mean_final_iou']:.3f} over {cfg.eval_episodes} episodes")
        writer.close()
        algo.stop()
    return result


def _iteration_timers(iteration: dict) -> dict:
    """RLlib's smoothed (EMA) seconds per iteration: sampling (env runners, incl. moving the
    episodes to the driver), the learner update, and the weight sync back to the runners."""
    timers = iteration.get(TIMERS, {})
    return {name: timers.get(key) for name, key in (("sample", ENV_RUNNER_SAMPLING_TIMER),
                                                    ("learn", LEARNER_UPDATE_TIMER),
                                                    ("sync_weights", SYNCH_WORKER_WEIGHTS_TIMER))}


def _log_iteration(writer, iteration: dict, steps: int, sampled: int, bar) -> None:
    runners = iteration.get(ENV_RUNNER_RESULTS, {})
    learner = iteration.get(LEARNER_RESULTS, {}).get(DEFAULT_MODULE_ID, {})
    seconds = iteration.get("time_this_iter_s")
    scalars = {"rollout/ep_final_iou_mean": runners.get("ep_final_iou"),
               "rollout/ep_rew_mean": runners.get("episode_return_mean"),
               "train/policy_loss": learner.get("policy_loss"), "train/value_loss": learner.get("vf_loss"),
               "train/entropy": learner.get("entropy"), "train/approx_kl": learner.get("mean_kl_loss"),
               "time/fps": sampled / seconds if seconds else None,
               **{f"time/{name}_s": value for name, value in _iteration_timers(iteration).items()}}
    for name, value in scalars.items():
        if value is not None and np.isfinite(value):
            writer.add_scalar(name, float(value), steps)
    if scalars["rollout/ep_final_iou_mean"] is not None:
        bar.set_postfix(ep_final_iou=f"{scalars['rollout/ep_final_iou_mean']:.3f}",
                        fps=f"{scalars['time/fps']:.0f}" if scalars["time/fps"] else "-")
