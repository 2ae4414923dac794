"""``TrainConfig``: everything a training run needs, and the run folder's saved config.

``python train.py`` runs ``TrainConfig()``; ``swarm_env.agents.training.pipeline.main(cfg)`` runs any other. A run
folder holds ``config.json`` = {"train": TrainConfig fields, "env": EnvConfig fields}, which
``read_run_config`` reads back.

The defaults are SwarmHand-v0's tuned hyperparameters (this project's only env id, so they
live here, in one place, as rl-zoo3 keeps one entry per env id). PPO ("ppo") learns from the
reward alone; the DAgger baseline ("dagger") imitates the privileged oracle and is trained
and reported separately.

What the PPO defaults rest on (seed 0, 16 envs, n_steps 128, batch 512, 5 epochs, lr 3e-4,
gamma 0.98, target_kl 0.02 (0.05 since issue 23: the last paragraph), reward VecNormalize; mean
final IoU of the deterministic policy on train.py's held-out eval env, 25 episodes, at 300k env
steps; env-steps/s of the whole training loop, evaluations included, on the shared 2-core
machine, +-30 %):

| variant | IoU at 0 / 100k / 300k steps | env-steps/s |
|---|---|---|
| action_modes=0 (the raw 128 region entries), env={} | 0.171 / 0.218 / 0.231 | 747 |
| action_modes=4 (32 force-mode coefficients), env={} | 0.171 / 0.256 / 0.311 | 584 |
| action_modes=4, env={"reward_shaping": 2.0} (the defaults) | 0.171 / 0.316 / 0.339 | 523 |
| the same, log_std_init=-1.6 (stopped at 150k: 0.256 against 0.336) | 0.171 / 0.256 / - | 629 |

The decision interval (issue 16; the default since): PPO deciding every 4 env steps of the
unchanged env (action_repeat 4: ActionRepeatVecEnv, rewards summed) with 6 x 6 force modes
against the default before (every step, 4 x 4 modes), at equal env steps (401,408 per run,
seeds 0-2, everything else default; eval.py's held-out set, 8 episodes per class; IQM over
the (seeds x classes) per-class means with a 95 % stratified-bootstrap CI,
``python -m swarm_env.agents.evaluation.study RUN ...``):

| arm | mean final IoU per seed | IQM [95 % CI] | wall per run, 2 side by side |
|---|---|---|---|
| action_repeat 1, 4 x 4 modes (the default before) | 0.387 / 0.384 / 0.370 | 0.339 [0.324, 0.352] | 739 / 718 s |
| action_repeat 4, 4 x 4 modes | 0.417 / 0.436 / 0.426 | 0.359 [0.349, 0.368] | 416 / 401 s |
| action_repeat 4, 6 x 6 modes (the default) | 0.446 / 0.482 / 0.440 | 0.441 [0.428, 0.452] | 405 / 416 s |

(Walls of seeds 0 and 1, run side by side on the shared machine at a load of about 12; seed 2
ran later on a quieter one.) A decision costs the policy forward and update that a step did,
so at equal env steps the repeat nearly halves the wall time: PPO as a whole ran 1,041 and
1,002 env-steps/s against 550 and 567. The default ``python train.py`` (seed 0; MLP, then PPO
375k decisions = 1.5M env steps) took 16.8 min on that loaded machine (PPO 1,525 env-steps/s)
and reaches 0.553 on eval.py's held-out set (line 0.73, u 0.55, v 0.49, two_curves 0.51,
line_curve 0.49), against 0.497-0.527 for the default before at the same 1.5M env steps (the
lead's runs, 9.5-14.0 min on the idle machine; below).

Budget of the default before (action_repeat 1, 4 x 4 modes), on the final engine (Verlet list;
the lead's runs on the otherwise idle 2-core machine, seed 0): 500k steps (``python train.py --timesteps 500000``, 5.1 min, 1,664 env-steps/s) reach
0.371 mean final IoU on eval.py's held-out set (line 0.52, u 0.37, v 0.24, two_curves 0.41,
line_curve 0.32; the paper MLP 0.428); the default 1.5M steps (``python train.py``, 14.0 min,
1,799 env-steps/s) reach 0.497 (line 0.81, u 0.45, v 0.38, two_curves 0.45, line_curve 0.40),
the eval env's curve flattening near 0.48-0.50 from 1M steps. On the engine before, 500k steps
over seeds 0, 1, 2 gave 0.436 +- 0.019 (seed 0: 0.463): run-to-run variance is larger than that.
The speeds differ mostly with the machine's load (the mode map adds one 32 x 128 matrix
product per step). Each row is ``swarm_env.agents.training.pipeline.main(TrainConfig(algo="ppo",
total_timesteps=300_000, eval_every=50_000, checkpoint_every=0, <the row's fields>))``.

The KL stop (issue 23): at the long preset's 1.5M decisions with target_kl 0.02, PPO levelled off
at about 0.69 (held-out 0.682, seed 0; 0.670 and 0.688 resumed to 2M and 2.5M decisions) with the
approximate KL's median at 0.031 and 56 % of the updates stopped early at 1.5 x 0.02. With 0.05,
everything else the same (``pipeline.main(TrainConfig(algo="ppo", total_timesteps=1_500_000,
target_kl=0.05, seed=k))``, then ``python eval.py --run RUN --controllers ppo``): 0.725 on train.py's
eval env and 0.715 held-out for seed 0, 0.686 and 0.698 for seed 1 (0.02: 0.689 / 0.682 and
0.650 / 0.656); the KL's median 0.074, 44 % of the updates still stopped early. 0.1 (seed 0):
0.737 and 0.713, level with 0.05. At the default job's 300k decisions (seed 0) 0.608 held-out
against 0.605: level.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from swarm_env.task import PRESHAPES, EnvConfig

ALGOS = ("mlp", "apg", "ppo", "dagger", "all")
"""What train.py can train: the paper MLP, the analytic policy gradient through the simulator
(APG, from reward: swarm_env.agents.training.apg), PPO from reward alone, DAgger imitation of the oracle,
or "all" (the MLP, then APG, then PPO)."""
LR_SCHEDULES = ("linear", "constant")
"""APGConfig.lr_schedule: decayed linearly from learning_rate to final_learning_rate over the
budget, or constant at learning_rate."""
BACKENDS = ("sb3", "rllib")
DEFAULT_ACTION_MODES = 6
"""TrainConfig.action_modes on backend "sb3" (the notes above)."""
DEFAULT_ACTION_REPEAT = 4
"""TrainConfig.action_repeat of sb3 PPO (the notes above)."""
"""Where PPO runs: stable-baselines3 in this process, or Ray RLlib (swarm_env.agents.training.rllib) on a Ray cluster."""
ACTIVATIONS = ("tanh", "relu")
"""Hidden activations of the PPO networks (swarm_env.agents.training.ppo maps them to torch modules)."""
POLICY_KINDS = ("mlp", "conv")
"""APGConfig.policy's networks (swarm_env.agents.controllers.apg.POLICY_KINDS, named here without
importing torch)."""
POLICY_BEFORE_CONV = "mlp"
"""APGConfig.policy of a config saved before the field existed (the conv policy's release): the
MLP, whatever today's default is."""
# The eval env's seeds are offset from the training seed so its targets are held out
# from the training episodes' first draws.
EVAL_SEED_OFFSET = 10_000
# DAgger's episodes are seeded far from both the training envs' and the eval env's seeds.
DAGGER_SEED_OFFSET = 1_000_000


@dataclass(frozen=True)
class APGConfig:
    """The gradient learner (swarm_env.agents.training.apg): a deterministic policy trained by
    backpropagating the smooth reward of ``swarm_env.diff`` through the SPH engine's exact
    adjoint over short windows of env steps (short-horizon analytic policy gradient; with
    ``critic``, SHAC: a learned value closes each window). It learns from the env's reward
    (the soft IoU in place of the IoU) plus the distance and transport terms below, through the simulator's
    gradients; it sees neither the oracle nor demonstrations.

    Step counts are env steps summed over the envs. Training episodes are whole: every batch of
    ``num_envs`` swarms runs a full episode (max_episode_steps) on new targets.
    """

    env_steps: int = 896_000
    """Budget in env steps summed over the envs (rounded up to whole batch episodes); with
    resume: the total, counting the steps already done. The linear learning-rate schedule spans
    it: a run resumed with a larger budget goes on with the schedule stretched, so it is not the
    run that budget would have given from the start. APG's share of the default job's 20
    minutes, beside PPO's (total_timesteps; README)."""
    num_envs: int = 32
    """Swarms per batch: each gradient step averages over them."""
    window: int = 16
    """Env steps per gradient step: the graph through the engine is cut (DiffSwarmEnv.detach)
    between windows. Gradients through SPH stay close to finite differences up to about 64 env
    steps (README, docs/gradient_horizon.py). A multiple of action_repeat."""
    action_repeat: int = 4
    """Env steps each decision is held for (the controller holds it the same in eval.py)."""
    action_modes: int = 0
    """0: the policy acts on the raw region entries (the conv policy's force per region); m: with
    the coefficients of m x m force modes per component (swarm_env.agents.controllers.actions.
    force_modes; the conv policy's forces projected onto their span). The MLP default before the
    conv policy was 6."""
    policy: str = "conv"
    """The policy's network (swarm_env.agents.controllers.apg.APGPolicy): "conv", fully
    convolutional on the occupancy and target maps (the env must observe the target:
    target_in_obs or randomize_pose) and, when the env observes it (velocity_in_obs), the velocity
    map, a force per region, which follows a target wherever it lies;
    "mlp" on the flat observation (the default before: level on the canonical preshapes, but it
    forms the features' class, not the shape shown, so it fails on hands; README)."""
    conv_channels: int = 32
    """Channels of the conv policy's layers (policy "conv"). 64 at equal wall time (20 minutes,
    seeds 0-2, eval.py's held-out set): IQM 0.817 [0.812, 0.822] against 32's 0.809 [0.802, 0.818],
    overlapping; each step costs about 1.2-1.3x (README's 20-minute table). At the long preset's
    3.6M env steps 64 pay (seed 0, held-out 0.906 against 0.896), so that preset sets 64 (README)."""
    occupancy_gradient: bool = False
    """Pass a gradient through the observation's occupancy grid (swarm_env.diff.observation:
    its values stay the benchmark's histogram, its gradient is the bilinear counts'); False: the
    grid is a constant of each step, as a histogram is, and only the swarm summary carries the
    policy's feedback through its observations."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layers of the MLP policy (and of the critic)."""
    activation: str = "tanh"
    """Hidden activation of the policy (and of the critic): "tanh" or "relu"."""
    learning_rate: float = 1e-3
    """Adam step size of the policy at the start."""
    final_learning_rate: float = 1e-4
    """The policy's step size at the end of the budget with lr_schedule "linear"."""
    lr_schedule: str = "linear"
    """"linear" (learning_rate -> final_learning_rate over env_steps) or "constant"."""
    max_grad_norm: float = 1.0
    """Clip of the policy gradient's norm per window (SHAC's choice)."""
    distance_weight: float = 1.0
    """Weight of the distance term added to the window's loss: distance_weight x the change of
    the particles' mean distance to the target over the window (DiffSwarmEnv.target_distance,
    in rest spacings, bilinear, so particles beyond the soft IoU's 4h reach get a gradient
    too); 0: the reward alone."""
    transport_weight: float = 1.0
    """Weight of the transport term added to the window's loss: transport_weight x the change of
    the swarm's optimal-transport distance to the target over the window (DiffSwarmEnv.
    transport_distance: the particles' root-mean-square distance in rest spacings to the target
    cells a minimum-cost assignment matches them to, the oracle's matching, made at the window's
    start and held over it), which spreads the swarm over the whole target where the distance
    term pulls each particle to its nearest cell; 0: off. At 320k env steps, seeds 0-2, eval.py's
    held-out set: 0.785 / 0.761 / 0.761 with it, 0.742 / 0.739 / 0.745 without (README)."""
    sharpness: float = 20.0
    """The soft IoU's threshold slope (swarm_env.diff.DEFAULT_SHARPNESS)."""
    train_preshapes: tuple[str, ...] | None = None
    """The kinds APG's training resets draw from, uniformly, so a kind named twice is drawn
    twice as often (each must be one of the env's preshapes); None: the env's preshapes. Only
    training changes: the evaluations, and the task the policy is measured on, stay the env's.
    One seed of the long preset with line_curve drawn 3x, u, v and two_curves 2x as often as
    line ended level on train.py's eval (0.920 against 0.919), so the preset keeps None (README)."""
    observe_velocity: bool = True
    """APG observes the velocity map (EnvConfig.velocity_in_obs) whatever the run's env says: its
    env is TrainConfig.apg_env_config, and its controller acts on that observation in eval.py.
    A policy that sees only positions cannot brake a flowing swarm: at the long preset's budget,
    0.896 held-out with it against 0.835 without (README). PPO's MLP on the same map did worse,
    0.660 against 0.715, so the run's other learners keep the run's env. A config saved before
    this field loads with False, which is how it trained."""
    critic: bool = False
    """SHAC: add gamma^H V(s_H) of a learned value to each window's return (not at an episode's
    end, where nothing follows), V fitted to TD(lambda) targets of its target network."""
    gamma: float = 0.99
    """Discount of the window's rewards and of the critic's targets (with critic; without,
    the window's rewards are summed undiscounted)."""
    td_lambda: float = 0.95
    """lambda of the critic's TD(lambda) targets."""
    critic_learning_rate: float = 1e-3
    """Adam step size of the critic."""
    critic_iterations: int = 16
    """Passes of the critic over each window's states."""
    critic_minibatches: int = 4
    """Minibatches per pass."""
    target_critic_alpha: float = 0.2
    """The target critic after each window: alpha target + (1 - alpha) critic."""
    eval_every: int = 100_000
    """Evaluate the policy on the held-out eval envs every this many env steps (at the first
    episode boundary at or after each multiple; 0: at the start and the end only)."""
    checkpoint_every: int = 100_000
    """Checkpoint (policy, critic, optimisers, the episode count) at the first episode boundary
    at or after every multiple of this many env steps (0: only at the end and on Ctrl-C);
    resumed from one, a run goes on bit-identically."""

    def __post_init__(self):
        for name, low in (("env_steps", 1), ("num_envs", 1), ("window", 1), ("action_repeat", 1),
                          ("action_modes", 0), ("conv_channels", 1), ("critic_iterations", 1), ("critic_minibatches", 1),
                          ("eval_every", 0), ("checkpoint_every", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"apg.{name} must be an integer >= {low}, got {value!r}")
        if self.window % self.action_repeat:
            raise ValueError(f"apg.window ({self.window}) must be a multiple of apg.action_repeat "
                             f"({self.action_repeat}): windows start with a decision")
        for name, low, high in (("learning_rate", 0.0, math.inf), ("final_learning_rate", 0.0, math.inf),
                                ("max_grad_norm", 0.0, math.inf), ("sharpness", 0.0, math.inf),
                                ("gamma", 0.0, 1.0), ("td_lambda", 0.0, 1.0),
                                ("critic_learning_rate", 0.0, math.inf)):
            value = getattr(self, name)
            if not _is_real(value) or not low < value <= high:
                raise ValueError(f"apg.{name} must be a number in ({low}, {high}], got {value!r}")
        for name in ("distance_weight", "transport_weight", "target_critic_alpha"):
            value = getattr(self, name)
            if not _is_real(value) or value < 0 or (name == "target_critic_alpha" and value >= 1):
                raise ValueError(f"apg.{name} must be a finite number >= 0{' and < 1' * (name == 'target_critic_alpha')}, "
                                 f"got {value!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"apg.lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"apg.activation must be one of {ACTIVATIONS}, got {self.activation!r}")
        if self.policy not in POLICY_KINDS:
            raise ValueError(f"apg.policy must be one of {POLICY_KINDS}, got {self.policy!r}")
        for name in ("critic", "occupancy_gradient", "observe_velocity"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"apg.{name} must be True or False, got {getattr(self, name)!r}")
        if self.train_preshapes is not None:
            kinds = self.train_preshapes
            if isinstance(kinds, str) or not isinstance(kinds, (tuple, list)) or not kinds \
                    or any(kind not in PRESHAPES for kind in kinds):
                raise ValueError(f"apg.train_preshapes must be None or a non-empty sequence of preshapes "
                                 f"from {PRESHAPES}, got {kinds!r}")
            object.__setattr__(self, "train_preshapes", tuple(kinds))
        arch = tuple(self.net_arch)
        if not arch or any(isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 1 for w in arch):
            raise ValueError(f"apg.net_arch must be a non-empty sequence of integers >= 1, got {self.net_arch!r}")
        object.__setattr__(self, "net_arch", tuple(int(w) for w in arch))

    def learning_rate_at(self, env_steps: int) -> float:
        """The policy's step size after env_steps of the budget (lr_schedule)."""
        if self.lr_schedule == "constant":
            return self.learning_rate
        done = min(env_steps / self.env_steps, 1.0)
        return self.learning_rate + (self.final_learning_rate - self.learning_rate) * done

    @classmethod
    def from_dict(cls, data: dict) -> "APGConfig":
        """Inverse of asdict (lists back to tuples, as JSON stores them); unknown keys raise. A
        config saved before the conv policy has no "policy": its policy was the MLP (today's
        default is the conv one, so the missing field must not take it); one saved before the
        velocity map has no "observe_velocity": it observed none."""
        return cls(**_known_fields(cls, {"policy": POLICY_BEFORE_CONV, "observe_velocity": False, **data}))


@dataclass(frozen=True)
class TrainConfig:
    """Everything ``train.py`` needs; ``python train.py`` runs ``TrainConfig()``.

    Step counts are SB3's ``num_timesteps``: policy decisions summed over all parallel envs,
    each held for ``action_repeat`` env steps (env steps themselves at action_repeat 1).
    """

    name: str | None = None
    """Run folder name under ``out``; None: ``"<algo>_seed<seed>"``."""
    out: str = "runs"
    """Folder that holds the run folders."""
    algo: str = "all"
    """What to train: "mlp" (the paper's MLP), "apg" (the analytic policy gradient through the
    simulator, from reward: ``apg``), "ppo" (PPO from reward alone), "dagger" (DAgger imitation
    of the oracle: a policy of the same architecture fitted to the oracle's actions), or "all"
    (the MLP, then APG, then PPO, the model-free baseline). "dagger" is kept out of "all": it
    learns from the privileged oracle, not from reward."""
    backend: str = "sb3"
    """PPO's backend: "sb3" (stable-baselines3 in this process) or "rllib" (Ray RLlib's PPO,
    sampled by env runners on a Ray cluster: swarm_env.agents.training.rllib). rllib trains PPO from reward only
    (algo "dagger" is sb3's), on the raw region entries (action_modes 0, no gSDE) and does not
    normalise observations (norm_obs must be False)."""
    ray_address: str | None = None
    """rllib: the Ray cluster to join ("auto", "<host>:<port>" of a head started with
    ``ray start --head``, or "ray://<host>:<port>"); None starts a local one in this process."""
    num_env_runners: int = 2
    """rllib: env runner actors sampling in parallel (0: sample in the driver process)."""
    envs_per_runner: int | None = None
    """rllib: SwarmHand envs in each env runner's native vector env; None: num_envs split evenly
    over the runners. num_envs is the total either way (= max(num_env_runners, 1) * envs_per_runner)."""
    seed: int = 0
    """Seeds the MLP's initialisation, PPO's torch/numpy state and the training envs (env i
    gets seed + i); the eval env gets seed + EVAL_SEED_OFFSET."""
    mlp_input_noise: float = 0.1
    """The paper MLP's MLPConfig.input_noise (its default there too): the amplitude of the noisy
    copies of its 13 training preshapes' features; 0 fits the 13 points alone, as the paper did
    (swarm_env.agents.controllers.mlp.MLPConfig)."""
    resume: bool = False
    """Continue the run folder's PPO from its latest checkpoint (its saved config is used;
    only total_timesteps is taken from this config). PPO only: DAgger has no checkpoints."""
    total_timesteps: int = 300_000
    """PPO's budget in SB3 steps, policy decisions summed over the envs (with resume: the total,
    counting the steps already done): 1.2M env steps at the default action_repeat 4 (on
    backend "rllib", which decides every step, 300k env steps). PPO's share of the default job's
    20 minutes, beside APG's (APGConfig.env_steps; README)."""
    num_envs: int = 16
    """Parallel training envs (one batched SPH kernel call steps them all; rllib: all env runners
    together, each stepping its share in one call)."""
    n_steps: int = 128
    """Steps per env per rollout; a rollout is num_envs * n_steps transitions."""
    batch_size: int = 512
    """Minibatch size of each gradient step."""
    n_epochs: int = 5
    """Passes over each rollout."""
    learning_rate: float = 3e-4
    """Adam step size at the start."""
    lr_schedule: str = "constant"
    """"constant" (learning_rate throughout) or "linear" (learning_rate -> final_learning_rate
    over total_timesteps: SB3's LinearSchedule of the progress remaining; a run resumed with a
    larger budget goes on with the schedule stretched). At the long preset's 1.5M decisions (seed
    0), "linear" to 0 ended where "constant" did: 0.685 against 0.689 on train.py's eval env,
    0.678 against 0.682 held-out (README). A saved config without the field, written before it
    existed, reads back as "constant"."""
    final_learning_rate: float = 0.0
    """The step size at the end of the budget with lr_schedule "linear"."""
    gamma: float = 0.98
    """Discount: an effective horizon of about 50 of the 200 steps of an episode."""
    gae_lambda: float = 0.95
    """GAE's bias/variance trade-off."""
    clip_range: float = 0.2
    """PPO's ratio clip."""
    target_kl: float | None = 0.05
    """Stop an update's epochs early once the approximate KL exceeds 1.5 x this (None: never).
    0.05 since issue 23, 0.02 before: the module docstring's last paragraph has the figures."""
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
    log_std_init: float = -1.0
    """Initial log std of the Gaussian policy (std 0.37 of the [-1, 1] action range per entry; it
    stays near it, 0.36 after the long preset's 1.5M decisions). At that budget (seed 0) -0.5 gave
    0.630 held-out against -1's 0.682, and a log std set from -1 down to -2 over the budget 0.607
    (README)."""
    action_modes: int | None = None
    """None: 6 on backend "sb3", 0 on "rllib" (resolved at construction). PPO acts with the
    coefficients of the action_modes x action_modes smoothest force fields
    per force component (swarm_env.agents.controllers.actions.force_modes: 2 * 6^2 = 72 actions instead of the env's
    128 region entries); 0: on the raw region entries. The oracle restricted to 4 x 4 modes
    still reaches 0.84 mean final IoU (3 x 3: 0.51, 6 x 6: 0.92, unrestricted: 0.93;
    ``python -m swarm_env.agents.evaluation.capacity --modes 0,3,4,6``, 10 episodes): the basis can form the shapes."""
    action_repeat: int | None = None
    """None: 4 for sb3 PPO, 1 for DAgger and on backend "rllib" (resolved at construction; a
    saved config without the field, written before it existed, reads back as 1). The policy's
    decision interval in env steps: each PPO action is held for this many steps
    of the benchmark's unchanged env, their rewards summed (swarm_env.agents.controllers.actions.
    ActionRepeatVecEnv, training and eval envs alike; PolicyController holds its actions the
    same way in eval.py). SB3's step counts (total_timesteps, eval_every, checkpoint_every,
    checkpoint names, eval_history's "timesteps") then count decisions: the env runs
    action_repeat times as many steps (eval_history's "env_steps"). gamma discounts per
    decision. sb3 PPO only: DAgger imitates the oracle's per-step actions, and the rllib
    backend steps its own env runners."""
    use_sde: bool = False
    """Generalised state-dependent exploration (SB3's gSDE) instead of independent Gaussian
    noise per step."""
    sde_sample_freq: int = -1
    """With use_sde: resample the exploration matrix every this many steps (-1: per rollout)."""
    norm_obs: bool = False
    """VecNormalize observations (running mean/std). Off: the observation is already in
    [-1, 1], and standardising the rarely occupied grid cells blows them up to the clip."""
    norm_reward: bool = True
    """VecNormalize rewards by the running std of the discounted return (training only)."""
    clip_obs: float = 10.0
    """Clip of the normalised observations."""
    dagger_rounds: int = 24
    """Rounds of DAgger (algo "dagger"). Round 0 follows the oracle (swarm_env.agents.controllers.oracle), later
    rounds the current policy; every visited observation is labelled with the oracle's action
    and the policy mean (net_arch, activation; on the raw region entries, the oracle's action
    space, whatever action_modes says) is fitted to all labels so far. 8 rounds reached 0.757
    held-out mean final IoU, 24 rounds 0.811 (about 10 minutes); PPO fine-tuning of that
    policy then held or lowered it (0.811 -> 0.782 over 200k steps), so it is not done."""
    dagger_episodes: int = 20
    """Episodes per DAgger round (seeded from seed + DAGGER_SEED_OFFSET)."""
    dagger_epochs: int = 20
    """Passes over the labelled data after each round (mean squared action error, Adam)."""
    dagger_lr: float = 1e-3
    """Adam step size of the DAgger fit."""
    checkpoint_every: int = 25_000
    """Save model + VecNormalize + the resume state to checkpoints/ at the first rollout boundary
    at or after every multiple of this many SB3 steps (decisions; 100k env steps at action_repeat
    4; 0: only at the end and on Ctrl-C); resumed from such a checkpoint, a run goes on
    bit-identically (swarm_env.agents.training.pipeline)."""
    eval_every: int = 12_500
    """Evaluate the deterministic policy every this many SB3 steps (decisions; 50k env steps at
    action_repeat 4; 0: only at the end)."""
    eval_episodes: int = 25
    """Episodes of each evaluation (run in parallel on as many eval envs)."""
    torch_threads: int = 1
    """torch.set_num_threads during training: the env kernel uses the other core."""
    progress_bar: bool = True
    """Show SB3's progress bar (tqdm + rich)."""
    apg: APGConfig = field(default_factory=APGConfig)
    """The gradient learner's settings (algo "apg" and "all"); seed, eval_episodes,
    torch_threads, progress_bar and env are this config's."""
    env: dict = field(default_factory=lambda: {"reward_shaping": 2.0, "target_in_obs": True})
    """SwarmHand-v0 options (EnvConfig fields) of every learner of the run; {} is the benchmark's
    default env. The default adds the distance shaping term to the reward (EnvConfig.
    reward_shaping): PPO still learns from the reward alone, a denser one (see the table above);
    the IoU the reports score is the same. It also observes the target map (target_in_obs), which
    APG's conv policy reads; PPO's MLP gets the same observation. APG adds the velocity map to its
    own (APGConfig.observe_velocity; apg_env_config)."""

    def __post_init__(self):
        if self.name is not None and (not isinstance(self.name, str) or not self.name
                                      or self.name in (".", "..") or re.search(r"[/\\]", self.name)):
            raise ValueError(f"name must be a plain folder name (no '/' or '\\'), got {self.name!r}")
        if not isinstance(self.out, str) or not self.out:
            raise ValueError(f"out must be a non-empty path, got {self.out!r}")
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
        if self.action_repeat is None:
            every_step = self.backend == "rllib" or self.algo == "dagger"
            object.__setattr__(self, "action_repeat", 1 if every_step else DEFAULT_ACTION_REPEAT)
        if self.action_modes is None:
            object.__setattr__(self, "action_modes", 0 if self.backend == "rllib" else DEFAULT_ACTION_MODES)
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {tuple(ACTIVATIONS)}, got {self.activation!r}")
        for name, low in (("seed", 0), ("total_timesteps", 1), ("num_envs", 1), ("n_steps", 2),
                          ("batch_size", 2), ("n_epochs", 1), ("checkpoint_every", 0),
                          ("eval_every", 0), ("eval_episodes", 1), ("torch_threads", 1),
                          ("dagger_rounds", 0), ("dagger_episodes", 1), ("dagger_epochs", 1),
                          ("num_env_runners", 0), ("action_modes", 0), ("action_repeat", 1)):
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
        if not _is_real(self.mlp_input_noise) or not 0.0 <= self.mlp_input_noise < 0.5:
            raise ValueError(f"mlp_input_noise must be a number in [0, 0.5), got {self.mlp_input_noise!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if not _is_real(self.final_learning_rate) or self.final_learning_rate < 0:
            raise ValueError(f"final_learning_rate must be a finite number >= 0, got {self.final_learning_rate!r}")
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
        if isinstance(self.sde_sample_freq, bool) or not isinstance(self.sde_sample_freq, (int, np.integer)) \
                or self.sde_sample_freq == 0 or self.sde_sample_freq < -1:
            raise ValueError(f"sde_sample_freq must be -1 or an integer >= 1, got {self.sde_sample_freq!r}")
        if self.algo == "dagger" and self.action_repeat != 1:
            raise ValueError(f"action_repeat applies to PPO; DAgger fits the oracle's every-step actions "
                             f"(algo 'dagger' needs action_repeat 1, got {self.action_repeat})")
        if self.algo == "dagger" and self.dagger_rounds < 1:
            raise ValueError(f"dagger_rounds must be >= 1 for algo 'dagger', got {self.dagger_rounds}")
        if self.resume and self.algo in ("mlp", "dagger"):
            raise ValueError(f"resume continues APG or PPO from a checkpoint; algo {self.algo!r} has none")
        if isinstance(self.apg, dict):
            object.__setattr__(self, "apg", APGConfig.from_dict(self.apg))
        if not isinstance(self.apg, APGConfig):
            raise ValueError(f"apg must be an APGConfig, got {type(self.apg).__name__}")
        if self.backend == "rllib" and self.algo == "apg":
            raise ValueError("backend 'rllib' trains PPO; algo 'apg' trains in this process on swarm_env.diff")
        for name in ("resume", "norm_obs", "norm_reward", "progress_bar", "use_sde"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        self._check_rllib_options()
        if not isinstance(self.env, dict):
            raise ValueError(f"env must be a dict of EnvConfig options, got {type(self.env).__name__}")
        try:
            env = EnvConfig.from_kwargs(**self.env)
        except (TypeError, ValueError) as err:
            raise ValueError(f"env: {err}") from err
        missing = sorted(set(self.apg.train_preshapes or ()) - set(env.preshapes))
        if missing:
            raise ValueError(f"apg.train_preshapes names {missing}, which the env's preshapes {env.preshapes} "
                             "leave out: APG would train on kinds it is never measured on")
        if self.action_modes > min(env.region_grid):
            raise ValueError(f"action_modes must be <= the env's smaller region grid side "
                             f"{min(env.region_grid)}, got {self.action_modes}")
        if self.apg.action_modes > min(env.region_grid):
            raise ValueError(f"apg.action_modes must be <= the env's smaller region grid side "
                             f"{min(env.region_grid)}, got {self.apg.action_modes}")
        if self.apg.policy == "conv" and self.algo in ("apg", "all"):
            rows, cols = env.region_grid
            if not env.observes_target:
                raise ValueError("apg.policy 'conv' (the default) reads the target map: set the env's "
                                 "target_in_obs (or randomize_pose) to true (train.py: --env "
                                 "target_in_obs=true), or train APG's MLP (apg.policy 'mlp', "
                                 "train.py: --apg-policy mlp)")
            if rows != cols or env.obs_grid % rows:
                raise ValueError(f"apg.policy 'conv' needs a square region grid whose side divides obs_grid "
                                 f"(got region_grid {tuple(env.region_grid)}, obs_grid {env.obs_grid})")

    def _check_rllib_options(self) -> None:
        if self.ray_address is not None and (not isinstance(self.ray_address, str) or not self.ray_address.strip()):
            raise ValueError(f"ray_address must be None or a non-empty address, got {self.ray_address!r}")
        value = self.envs_per_runner
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1):
            raise ValueError(f"envs_per_runner must be None or an integer >= 1, got {value!r}")
        if self.backend != "rllib":
            given = [name for name in ("ray_address", "envs_per_runner") if getattr(self, name) is not None]
            if given:
                raise ValueError(f"{given} apply to backend 'rllib' only (backend is {self.backend!r})")
            return
        runners = max(self.num_env_runners, 1)
        if value is None and self.num_envs % runners:
            raise ValueError(f"num_envs ({self.num_envs}) must split evenly over num_env_runners "
                             f"({self.num_env_runners}); or give envs_per_runner")
        if value is not None and runners * value != self.num_envs:
            raise ValueError(f"num_envs ({self.num_envs}) must equal max(num_env_runners, 1) * "
                             f"envs_per_runner ({runners} * {value})")
        if self.algo == "dagger":
            raise ValueError("backend 'rllib' trains PPO from reward only; train algo 'dagger' on backend 'sb3'")
        if self.action_modes or self.use_sde:
            raise ValueError("backend 'rllib' acts on the raw region entries with Gaussian noise: "
                             f"action_modes must be 0 and use_sde False, got {self.action_modes}, {self.use_sde}")
        if self.norm_obs:
            raise ValueError("backend 'rllib' does not normalise observations: norm_obs must be False")
        if self.lr_schedule != "constant":
            raise ValueError(f"backend 'rllib' trains at a constant step size: lr_schedule must be 'constant', "
                             f"got {self.lr_schedule!r}")
        if self.action_repeat != 1:
            raise ValueError("backend 'rllib' decides every env step (its env runners step the env "
                             f"directly): action_repeat must be 1, got {self.action_repeat}")

    @property
    def runner_envs(self) -> int:
        """rllib: envs in each env runner's vector env."""
        return self.num_envs // max(self.num_env_runners, 1)

    @property
    def run_name(self) -> str:
        return self.name if self.name is not None else f"{self.algo}_seed{self.seed}"

    @property
    def run_dir(self) -> Path:
        return Path(self.out) / self.run_name

    @property
    def env_config(self) -> EnvConfig:
        return EnvConfig.from_kwargs(**self.env)

    @property
    def apg_env_config(self) -> EnvConfig:
        """The env APG trains and acts on: the run's, with the velocity map observed when
        apg.observe_velocity (the same task, targets and bits; a longer observation)."""
        env = self.env_config
        return replace(env, velocity_in_obs=True) if self.apg.observe_velocity else env

    @property
    def apg_train_env_config(self) -> EnvConfig:
        """The env APG's training resets draw from: apg_env_config, its kinds drawn from
        apg.train_preshapes where set."""
        env = self.apg_env_config
        return env if self.apg.train_preshapes is None else replace(env, preshapes=self.apg.train_preshapes)

    def policy_config(self, algo: str) -> "TrainConfig":
        """The config the policy of ``algo`` ("ppo" or "dagger") is built with: DAgger's acts on
        the raw region entries, the oracle's labels, every env step, with plain Gaussian noise."""
        if algo == "dagger":
            return replace(self, action_modes=0, action_repeat=1, use_sde=False)
        if algo == "ppo":
            return self
        raise ValueError(f"no policy for algo {algo!r}; choose 'ppo' or 'dagger'")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        """Inverse of to_dict (lists back to tuples, as JSON stores them); unknown keys raise."""
        data = _known_fields(cls, data)
        data.setdefault("action_repeat", 1)
        data.setdefault("lr_schedule", "constant")
        data.setdefault("mlp_input_noise", 0.0)  # a run from before the noisy copies fitted none
        data["apg"] = APGConfig.from_dict(data.get("apg", {}))  # none before APG: it trained none (the MLP loads)
        if "env" in data:
            data["env"] = {k: tuple(v) if isinstance(v, list) else v for k, v in data["env"].items()}
        return cls(**data)


@dataclass(frozen=True)
class Preset:
    """A named job size, ``python train.py --preset NAME``: the learners' budgets and the APG
    policy's width and training mix at that size. An explicit --apg-env-steps, --timesteps,
    --apg-conv-channels or --apg-train-preshapes overrides its entry; every other option is the
    defaults'. The run folder's default name is
    ``<algo>_<NAME>_seed<seed>`` (``<algo>_seed<seed>`` for "default")."""

    apg_env_steps: int
    """APGConfig.env_steps: APG's budget in env steps."""
    total_timesteps: int
    """TrainConfig.total_timesteps: PPO's budget in decisions (4 env steps each by default)."""
    apg_conv_channels: int = APGConfig.conv_channels
    """APGConfig.conv_channels: the conv policy's width (64 paid at the long budget, seed 0; README)."""
    apg_train_preshapes: tuple[str, ...] | None = APGConfig.train_preshapes
    """APGConfig.train_preshapes: the mix of kinds APG trains on (None: the env's, uniformly)."""


PRESETS = {
    "default": Preset(APGConfig.env_steps, TrainConfig.total_timesteps),
    "long": Preset(apg_env_steps=3_600_000, total_timesteps=1_500_000, apg_conv_channels=64),
}
"""The presets. "default" is ``python train.py``'s job (11-18 minutes here: APG 896k env
steps, PPO 300k decisions = 1.2M env steps; 11.4 and 16.4 min in two runs on numba's OpenMP
layer, which the command line takes, 15.3 in one on workqueue). "long" is 4x APG's and 5x PPO's budget (3.6M env
steps, 1.5M decisions = 6M env steps) with APG's conv policy 64 channels wide; it made the
policies shipped in the package (README). Measured here (seed 0, the target map observed): APG
51.8 min at 64 channels on the velocity map (1,160 env-steps/s, light jobs beside it; 42.3 min at
1,418 with 32 channels, 37.9 min at 1,584 without the map), and PPO with target_kl 0.05
23.8-27.9 min (1,052 and 899 decisions/s, seeds 1 and 0, light jobs beside them), evaluations
included: 76-80 minutes. At default5_seed0's slower rates (1,277 env-steps/s for the 32-channel
APG, so about 1,040 at 64, and about 780 decisions/s for PPO at 0.05) 58 + 32 = 90 minutes, the
limit on this 2-core machine. APG's training evaluation was still rising at the end (0.906 at
3.0M env steps, 0.919 at 3.6M); PPO at 0.02 levelled off (resumed to 2M and 2.5M decisions,
held-out 0.670 and 0.688 against 0.682 at 1.5M)."""


def _known_fields(cls, data: dict) -> dict:
    """A copy of data for cls(**...): unknown keys raise ValueError, net_arch back to a tuple."""
    unknown = sorted(set(data) - {f.name for f in fields(cls)})
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s) {unknown}")
    data = dict(data)
    if "net_arch" in data:
        data["net_arch"] = tuple(data["net_arch"])
    return data


def _is_real(value) -> bool:
    return (not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
            and math.isfinite(value))



def read_run_config(run_dir) -> TrainConfig:
    """The TrainConfig saved in ``run_dir/config.json``; missing or invalid raises naming it."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no run config at {path} (is {run_dir} a train.py run folder?)")
    try:
        return TrainConfig.from_dict(json.loads(path.read_text())["train"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"corrupt run config {path}: {err}") from err


