"""The gradient learner: a short-horizon analytic policy gradient (APG) through the SPH engine's
exact adjoint, and with ``APGConfig.critic`` SHAC (Xu et al. 2022), on ``swarm_env.diff``.

Each batch of ``num_envs`` swarms runs whole episodes on new targets. Every ``window`` env steps
the policy takes one Adam step on

    loss = mean over envs of [ -(sum_t gamma^t r~_t) + w_d (D_H - D_0) + w_t (T_H - T_0) - gamma^H V(s_H) ]

r~ the env's reward with the soft IoU (swarm_env.diff: overlap + progress + force + shaping);
D the particles' mean distance to the target (DiffSwarmEnv.target_distance, bilinear, so a
swarm beyond the soft IoU's reach gets a gradient too); T (with transport_weight) the swarm's
optimal-transport distance to the target, the particles' root-mean-square distance to the target
cells a minimum-cost assignment matches them to at the window's start (DiffSwarmEnv.transport_goals,
that matching held over the window); V the target critic (SHAC only, and not
at an episode's end; without a critic gamma is 1 in the sum). The gradient flows from the loss
through the observations, the held actions and the engine's states (engine_step's adjoint)
back to the policy's weights; the graph is cut between windows (DiffSwarmEnv.detach). The
critic, when on, is fitted after each window to TD(lambda) targets of the target critic.

``train_apg(cfg, run_dir, previous)`` writes into the run folder (training.cli's docstring):
``apg/policy.pt`` (swarm_env.agents.controllers.apg.save_apg_policy), ``checkpoints/apg_<env steps>_steps.pt``
(everything resume needs), TensorBoard scalars in ``tb/apg_1`` and metrics (eval_history in env
steps and wall time, the time split). ``load_apg_controller(run_dir)`` reads the policy back as
an eval controller for the benchmark env. Same seed and config: the same bits (torch on the
CPU, one thread; the engine's sums in a fixed order; episode k's targets from
SeedSequence([seed, k])); resumed from a checkpoint, a run ends with the uninterrupted run's
bits. Ctrl-C saves the state at the last episode boundary and returns; ``--resume`` goes on
from there.
"""

from __future__ import annotations

import copy
import math
import re
import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from swarm_env.agents.controllers.apg import APGController, APGPolicy, load_apg_policy, mlp_layers, save_apg_policy
from swarm_env.agents.training.callbacks import evaluate_batch_policy
from swarm_env.agents.training.config import EVAL_SEED_OFFSET, TrainConfig, read_run_config
from swarm_env import diff

POLICY_PATH = Path("apg") / "policy.pt"
"""The final policy inside a run folder."""
CHECKPOINT_FORMAT = "agents.training.apg.checkpoint/1"
"""The format tag of a checkpoint file; a tag, not an import path (it kept its name when the
package became swarm_env.agents)."""
_CHECKPOINT = re.compile(r"apg_(\d+)_steps\.pt")


def episode_seed(seed: int, episode: int) -> int:
    """The reset seed of training episode ``episode`` (sub-env i gets it + i): spread over 2^32 by
    SeedSequence, so no two episodes, and (but by a 1e-5 chance) no eval seed, share targets."""
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def make_critic(observation_dim: int, hidden: tuple[int, ...], activation: str) -> torch.nn.Module:
    """V(obs): an MLP of the policy's widths to one value (float32)."""
    layers, width = mlp_layers(observation_dim, hidden, activation)
    return torch.nn.Sequential(*layers, torch.nn.Linear(width, 1))


class Learner:
    """The trained state: policy, optimiser, and with a critic its network, target and optimiser;
    ``episodes`` done so far. ``state_dict`` / ``load_state_dict`` are what a checkpoint holds."""

    def __init__(self, cfg: TrainConfig):
        a = cfg.apg
        env_cfg = cfg.apg_env_config
        torch.manual_seed(cfg.seed)
        self.policy = APGPolicy(env_cfg.observation_dim, env_cfg.region_grid, a.net_arch, a.activation,
                                a.action_modes, a.policy, env_cfg.obs_grid, a.conv_channels,
                                env_cfg.velocity_in_obs)
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=a.learning_rate)
        self.critic = self.target_critic = self.critic_optimizer = None
        if a.critic:
            self.critic = make_critic(env_cfg.observation_dim, a.net_arch, a.activation)
            self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
            self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=a.critic_learning_rate)
        self.episodes = 0

    def _parts(self) -> dict:
        parts = {"policy": self.policy, "optimizer": self.optimizer}
        if self.critic is not None:
            parts.update(critic=self.critic, target_critic=self.target_critic,
                         critic_optimizer=self.critic_optimizer)
        return parts

    def state_dict(self) -> dict:
        return {"episodes": self.episodes, **{k: v.state_dict() for k, v in self._parts().items()}}

    def load_state_dict(self, state: dict) -> None:
        for key, part in self._parts().items():
            part.load_state_dict(state[key])
        self.episodes = int(state["episodes"])


def checkpoint_path(checkpoint_dir: Path, env_steps: int) -> Path:
    return Path(checkpoint_dir) / f"apg_{env_steps}_steps.pt"


def latest_checkpoint(checkpoint_dir: Path) -> tuple[int, Path] | None:
    """(env steps, path) of the APG checkpoint with the most steps, or None."""
    found = [(int(m.group(1)), p) for p in Path(checkpoint_dir).glob("apg_*_steps.pt")
             if (m := _CHECKPOINT.fullmatch(p.name))]
    return max(found) if found else None


def save_checkpoint(checkpoint_dir: Path, env_steps: int, state: dict, history: list[dict]) -> Path:
    """The learner's state at an episode boundary and the eval history up to it."""
    path = checkpoint_path(checkpoint_dir, env_steps)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": CHECKPOINT_FORMAT, "env_steps": env_steps, "learner": state, "eval_history": history},
               path)
    return path


def load_checkpoint(path: Path) -> dict:
    """A save_checkpoint file; ValueError naming it when it is damaged or of another format."""
    try:
        saved = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # zipfile, pickle or runtime errors on a damaged file
        raise ValueError(f"corrupt APG checkpoint {path}: {err}") from err
    if not isinstance(saved, dict) or saved.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not an APG checkpoint of this version (expected format {CHECKPOINT_FORMAT!r})")
    return saved


def make_env(cfg: TrainConfig) -> diff.DiffSwarmEnv:
    """The differentiable env the learner trains on: cfg.apg.num_envs swarms of the run's env, as
    APG observes it, its kinds drawn from apg.train_preshapes where set
    (TrainConfig.apg_train_env_config). Without the benchmark IoU in each step's info: the
    learner reads it once an episode (run_episode)."""
    a = cfg.apg
    return diff.make(a.num_envs, config=cfg.apg_train_env_config, sharpness=a.sharpness,
                     occupancy_gradient=a.occupancy_gradient, iou_in_info=False)


def evaluate_apg(policy: APGPolicy, cfg: TrainConfig) -> dict:
    """Mean final IoU (and per class) of the policy on the benchmark's held-out eval envs (the
    numba vector env, hard IoU; cfg.eval_episodes envs seeded seed + EVAL_SEED_OFFSET + i)."""

    return evaluate_batch_policy(policy.act, cfg, cfg.seed + EVAL_SEED_OFFSET, cfg.apg.action_repeat,
                                 cfg.apg_env_config)


def td_lambda_targets(rewards: torch.Tensor, next_values: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """TD(lambda) returns of a window: rewards, next_values (H, B) (V of the state after each
    step, 0 past an episode's end) -> (H, B), G_t = r_t + gamma ((1 - lam) V_{t+1} + lam G_{t+1}),
    G_{H-1} = r_{H-1} + gamma V_H."""
    targets = torch.empty_like(rewards)
    following = next_values[-1]
    for t in range(rewards.shape[0] - 1, -1, -1):
        following = rewards[t] + gamma * following
        targets[t] = following
        if t:
            following = (1 - lam) * next_values[t - 1] + lam * following
    return targets


def fit_critic(learner: Learner, states: torch.Tensor, targets: torch.Tensor, a, generator: torch.Generator) -> float:
    """critic_iterations passes of minibatch MSE regression of V(states) on targets; then the
    target critic moves to alpha target + (1 - alpha) critic. Returns the last pass's mean loss."""
    states, targets = states.reshape(-1, states.shape[-1]).float(), targets.reshape(-1).float()
    size = math.ceil(states.shape[0] / a.critic_minibatches)
    for _ in range(a.critic_iterations):
        order = torch.randperm(states.shape[0], generator=generator)
        losses = []
        for batch in order.split(size):
            loss = ((learner.critic(states[batch])[:, 0] - targets[batch]) ** 2).mean()
            learner.critic_optimizer.zero_grad()
            loss.backward()
            learner.critic_optimizer.step()
            losses.append(loss.item())
    with torch.no_grad():
        for target, source in zip(learner.target_critic.parameters(), learner.critic.parameters()):
            target.mul_(a.target_critic_alpha).add_(source, alpha=1 - a.target_critic_alpha)
    return float(np.mean(losses))


def window_loss(learner: Learner, env, obs, horizon: int, a, episode_ends: bool) -> dict:
    """Run ``horizon`` env steps from obs (deciding every a.action_repeat) and build the window's
    loss (the module docstring) with its graph back to the policy. Returns the loss (scalar),
    the last obs, the discounted reward sum and distance change per env, the states before each
    step and the rewards (detached, for the critic) and the last step's info."""
    start_distance = env.target_distance()
    if a.transport_weight:  # one matching per window, at its start (the assignment is the costly part)
        goals = env.transport_goals()
        start_transport = diff.goal_distance(env.pos, goals, env.config)
    total = torch.zeros(env.num_envs, dtype=torch.float64)
    discount = 1.0
    states, rewards = [], []
    for j in range(horizon):
        if j % a.action_repeat == 0:
            action = learner.policy(obs)
        states.append(obs.detach())
        obs, reward, _, _, info = env.step(action)
        rewards.append(reward.detach())
        total = total + discount * reward
        if a.critic:
            discount *= a.gamma
    distance_change = env.target_distance() - start_distance
    per_env = -total + a.distance_weight * distance_change
    if a.transport_weight:
        per_env = per_env + a.transport_weight * (diff.goal_distance(env.pos, goals, env.config) - start_transport)
    if a.critic and not episode_ends:
        per_env = per_env - discount * learner.target_critic(obs.float())[:, 0].double()
    return {"loss": per_env.mean(), "obs": obs, "total": total, "distance_change": distance_change,
            "states": states, "rewards": rewards, "info": info}


def run_episode(learner: Learner, env, cfg: TrainConfig, seconds: dict, generator: torch.Generator) -> dict:
    """One batch episode on new targets, a policy step every window; returns its figures (means
    over the windows and the envs) and adds the time of each part to seconds."""
    a = cfg.apg
    steps = cfg.env_config.max_episode_steps
    clock = time.perf_counter()
    obs = env.reset(seed=episode_seed(cfg.seed, learner.episodes))
    seconds["forward"] += time.perf_counter() - clock
    figures = {"loss": [], "return": [], "distance_change": [], "grad_norm": [], "critic_loss": []}
    t = 0
    while t < steps:
        horizon = min(a.window, steps - t)
        episode_ends = t + horizon >= steps
        clock = time.perf_counter()
        window = window_loss(learner, env, obs, horizon, a, episode_ends)
        seconds["forward"] += time.perf_counter() - clock
        clock = time.perf_counter()
        learner.optimizer.zero_grad()
        window["loss"].backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(learner.policy.parameters(), a.max_grad_norm)
        learner.optimizer.step()
        seconds["backward"] += time.perf_counter() - clock
        if a.critic:
            clock = time.perf_counter()
            states, last = window["states"], window["obs"].detach()
            with torch.no_grad():
                next_values = learner.target_critic(torch.stack(states[1:] + [last]).float())[..., 0].double()
                if episode_ends:
                    next_values[-1] = 0.0
                targets = td_lambda_targets(torch.stack(window["rewards"]), next_values, a.gamma, a.td_lambda)
            figures["critic_loss"].append(fit_critic(learner, torch.stack(states), targets, a, generator))
            seconds["critic"] += time.perf_counter() - clock
        env.detach()
        obs = env.observation()
        figures["loss"].append(window["loss"].item())
        figures["return"].append(window["total"].detach().mean().item())
        figures["distance_change"].append(window["distance_change"].detach().mean().item())
        figures["grad_norm"].append(grad_norm.item())
        t += horizon
    learner.episodes += 1
    info = window["info"]
    summary = {k: float(np.mean(v)) for k, v in figures.items() if v}
    summary["final_soft_iou"] = info["soft_iou"].detach().mean().item()
    summary["final_iou"] = float(np.mean(env.iou()))
    return summary


def train_apg(cfg: TrainConfig, run_dir: Path, previous: dict | None) -> dict:
    """Train (or, with cfg.resume, continue from the latest checkpoint) the gradient learner for
    cfg.apg.env_steps env steps; returns its metrics entry. A fresh run evaluates the initial
    policy first (eval_history's entry at 0 env steps)."""
    from torch.utils.tensorboard import SummaryWriter

    a = cfg.apg
    checkpoint_dir = run_dir / "checkpoints"
    per_episode = a.num_envs * cfg.env_config.max_episode_steps
    episodes_total = math.ceil(a.env_steps / per_episode)
    learner = Learner(cfg)
    result = dict(previous or {})
    sessions = list(result.get("sessions", []))
    history = []
    latest = latest_checkpoint(checkpoint_dir) if cfg.resume else None
    if latest is not None:
        saved = load_checkpoint(latest[1])
        learner.load_state_dict(saved["learner"])
        history = saved["eval_history"]
        print(f"APG: resuming from {latest[1]} at {latest[0]} env steps")
    elif cfg.resume and (cfg.algo == "apg" or result):  # in "all", APG may not have begun yet
        raise FileNotFoundError(f"--resume: no APG checkpoint (apg_<steps>_steps.pt) in {checkpoint_dir}")
    start_episodes = learner.episodes
    if cfg.resume and start_episodes >= episodes_total:
        print(f"APG: done already ({start_episodes * per_episode} env steps of {a.env_steps})")
        return result
    wall_before = sum(s["wall_s"] for s in sessions)
    start = time.perf_counter()
    seconds = {"forward": 0.0, "backward": 0.0, "critic": 0.0, "evaluation": 0.0}

    def evaluate():
        clock = time.perf_counter()
        summary = evaluate_apg(learner.policy, cfg)
        seconds["evaluation"] += time.perf_counter() - clock
        env_steps = learner.episodes * per_episode
        history.append({"env_steps": env_steps, "timesteps": env_steps // a.action_repeat,
                        "wall_s": wall_before + time.perf_counter() - start, **summary})
        writer.add_scalar("eval/mean_final_iou", summary["mean_final_iou"], env_steps)

    writer = SummaryWriter(str(run_dir / "tb" / "apg_1"))
    env = make_env(cfg)
    generator = torch.Generator()
    if not history:
        evaluate()
    boundary = (learner.episodes, copy.deepcopy(learner.state_dict()), list(history))
    interrupted = False
    bar = tqdm(total=episodes_total * per_episode, initial=learner.episodes * per_episode, unit="env-step",
               disable=not cfg.progress_bar, desc="APG")
    try:
        while learner.episodes < episodes_total:
            generator.manual_seed(episode_seed(cfg.seed, learner.episodes))
            done_before = learner.episodes * per_episode
            for group in learner.optimizer.param_groups:
                group["lr"] = a.learning_rate_at(done_before)
            figures = run_episode(learner, env, cfg, seconds, generator)
            env_steps = learner.episodes * per_episode
            bar.update(per_episode)
            for key, value in figures.items():
                writer.add_scalar(f"train/{key}", value, env_steps)
            writer.add_scalar("train/learning_rate", a.learning_rate_at(done_before), env_steps)
            last = learner.episodes == episodes_total
            if last or (a.eval_every and env_steps // a.eval_every > done_before // a.eval_every):
                evaluate()
            if not last and a.checkpoint_every and env_steps // a.checkpoint_every > done_before // a.checkpoint_every:
                save_checkpoint(checkpoint_dir, env_steps, learner.state_dict(), history)
            boundary = (learner.episodes, copy.deepcopy(learner.state_dict()), list(history))
    except KeyboardInterrupt:
        interrupted = True
    bar.close()
    writer.close()
    wall = time.perf_counter() - start
    episodes_kept, state, history = boundary  # an unfinished episode is dropped
    path = save_checkpoint(checkpoint_dir, episodes_kept * per_episode, state, history)
    done = (episodes_kept - start_episodes) * per_episode
    session = {"from_env_steps": start_episodes * per_episode, "to_env_steps": episodes_kept * per_episode,
               "wall_s": wall, "env_steps_per_s": done / wall if wall > 0 else None, "interrupted": interrupted,
               "seconds": seconds,
               "share": {k: v / wall for k, v in {**seconds, "other": wall - sum(seconds.values())}.items()}
               if wall > 0 else None}
    result.update(sessions=sessions + [session], env_steps=episodes_kept * per_episode, eval_history=history,
                  interrupted=interrupted, learned_via="simulator gradients", algorithm="shac" if a.critic else "apg")
    if interrupted:
        print(f"\nAPG interrupted: the state at {episodes_kept * per_episode} env steps (the last whole batch "
              f"episode) is saved to {path}; continue with --resume")
        return result
    learner.load_state_dict(state)
    save_apg_policy(run_dir / POLICY_PATH, learner.policy,
                    {"env_steps": episodes_kept * per_episode, "action_repeat": a.action_repeat,
                     "trained_from": "reward", "learned_via": "simulator gradients"})
    result["final_eval"] = history[-1]
    share = ", ".join(f"{k} {100 * v:.0f} %" for k, v in session["share"].items())
    print(f"APG: {episodes_kept * per_episode} env steps, {session['env_steps_per_s'] or 0:.0f} env-steps/s this "
          f"session (evaluations included; {share}); final eval mean IoU "
          f"{history[-1]['mean_final_iou']:.3f} over {history[-1]['episodes']} episodes")
    return result


def load_apg_controller(run_dir) -> APGController:
    """The APG policy of a train.py run folder (apg/policy.pt, or for a run stopped before the end
    its latest checkpoint) as an eval controller, acting on the run's env config with its
    decision interval. A missing folder or file raises FileNotFoundError, a corrupt one
    ValueError, naming the path."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"no run folder at {run_dir}")
    cfg = read_run_config(run_dir)
    path = run_dir / POLICY_PATH
    if path.exists():
        policy, _ = load_apg_policy(path)
    else:
        latest = latest_checkpoint(run_dir / "checkpoints")
        if latest is None:
            raise FileNotFoundError(f"no APG policy at {path} and no APG checkpoint in {run_dir / 'checkpoints'} "
                                    f"(was APG trained in this run? `python train.py --algo apg`)")
        learner = Learner(cfg)
        learner.load_state_dict(load_checkpoint(latest[1])["learner"])
        policy = learner.policy
    return APGController(policy, cfg.apg_env_config, cfg.apg.action_repeat)
