"""Smooth, low-dimensional action parameterisation for policies on SwarmHand-v0.

The env's action is one (x, y) force per region (8 x 8 regions: 128 entries). A Gaussian
policy that explores all 128 entries independently mostly scatters the swarm: neighbouring
regions push apart. ``force_modes`` gives a basis of the smoothest force fields instead, the
products of low-order cosines over the region grid (the 2D DCT-II basis, unnormalised so that
mode coefficient 1 is force 1 at the field's peak); a policy acts with ``modes^2`` coefficients
per force component, and ``ModeActionVecEnv`` maps them to the env's region forces (clipped
to [-1, 1] by the env). The map is linear and fixed: the policy learns nothing more than it
would on the raw entries, it only searches a smaller, smoother space.

``ActionRepeatVecEnv`` lets a policy decide every k env steps instead (a learner-side decision
interval: the benchmark's env and its step are unchanged, as with Atari's frame skip);
``HeldDecisions``, the base of the learned policies' controllers, holds their actions the same
way when they are evaluated.

How much the basis gives up: ``python -m swarm_env.agents.evaluation.capacity`` runs the closed-loop
oracle with its forces restricted to m x m modes on a held-out set (mean final IoU per m).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper


def force_modes(rows: int, cols: int, modes: int) -> np.ndarray:
    """Basis of smooth region-force fields: float32 (2 rows cols, 2 modes^2).

    Column (2 k + comp) is the field of mode k = (u, v) (u < modes vertical, v < modes
    horizontal order) on force component comp (0: x, 1: y): cos(pi u (r + 1/2) / rows)
    cos(pi v (c + 1/2) / cols) at region (r, c), laid out as the env's action (row-major from
    the bottom-left region, x then y per region).
    """
    if isinstance(modes, bool) or not isinstance(modes, (int, np.integer)) or modes < 1:
        raise ValueError(f"modes must be an integer >= 1, got {modes!r}")
    if modes > min(rows, cols):
        raise ValueError(f"modes must be <= the region grid's smaller side {min(rows, cols)}, got {modes}")
    vertical = np.cos(np.pi * np.outer(np.arange(rows) + 0.5, np.arange(modes)) / rows)   # (rows, modes)
    horizontal = np.cos(np.pi * np.outer(np.arange(cols) + 0.5, np.arange(modes)) / cols)  # (cols, modes)
    fields = np.einsum("ru,cv->rcuv", vertical, horizontal).reshape(rows * cols, modes * modes)
    basis = np.zeros((rows * cols, 2, modes * modes, 2))
    for comp in range(2):
        basis[:, comp, :, comp] = fields
    return basis.reshape(2 * rows * cols, 2 * modes * modes).astype(np.float32)


def region_forces(coefficients: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Mode coefficients (..., 2 modes^2) -> the env's action (..., 2 rows cols), clipped to [-1, 1]."""
    return np.clip(np.asarray(coefficients, np.float32) @ basis.T, -1.0, 1.0)


class ModeActionVecEnv(VecEnvWrapper):
    """An SB3 VecEnv whose actions are force-mode coefficients in [-1, 1]^(2 modes^2)."""

    def __init__(self, venv: VecEnv, rows: int, cols: int, modes: int):
        self.basis = force_modes(rows, cols, modes)
        space = spaces.Box(-1.0, 1.0, (self.basis.shape[1],), np.float32)
        super().__init__(venv, action_space=space)

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(region_forces(actions, self.basis))

    def step_wait(self):
        return self.venv.step_wait()


class ActionRepeatVecEnv(VecEnvWrapper):
    """An SB3 VecEnv whose every step holds the action for ``repeat`` steps of the wrapped one.

    The step's reward is the undiscounted sum of the held steps' rewards (so a potential-based
    shaping term still telescopes), its observation the last one. A hold ends early at the step
    where any env's episode ends: that step's dones and infos (``terminal_observation``,
    ``"TimeLimit.truncated"``) come back as they are, and no env is stepped on into a new
    episode with the action chosen in the old one. SwarmHand's envs all end together, at
    max_episode_steps, so a hold is only cut short when max_episode_steps is not a multiple of
    repeat (the last decision of an episode is then shorter), for every env at once: decisions
    fall on env steps 0, repeat, 2 repeat, ... of each episode, where PolicyController
    decides too.
    """

    def __init__(self, venv: VecEnv, repeat: int):
        if isinstance(repeat, bool) or not isinstance(repeat, (int, np.integer)) or repeat < 1:
            raise ValueError(f"repeat must be an integer >= 1, got {repeat!r}")
        super().__init__(venv)
        self.repeat = int(repeat)
        self._actions = None

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        total = np.zeros(self.num_envs, np.float32)
        for _ in range(self.repeat):
            obs, rewards, dones, infos = self.venv.step(self._actions)
            total += rewards
            if dones.any():
                break
        return obs, total, dones, infos


class HeldDecisions:
    """Base of a controller that decides every ``action_repeat`` env steps: ``act(env)`` calls
    ``self._decide(env)`` at env steps 0, k, 2k, ... of each episode (the env's
    ``elapsed_steps``, as ActionRepeatVecEnv and the gradient learner hold actions in training)
    and returns the held action in between, so a new episode, or another env, always starts
    with a fresh decision."""

    def __init__(self, action_repeat: int = 1):
        if isinstance(action_repeat, bool) or not isinstance(action_repeat, (int, np.integer)) or action_repeat < 1:
            raise ValueError(f"action_repeat must be an integer >= 1, got {action_repeat!r}")
        self.action_repeat = int(action_repeat)
        self._held = None
        """(env, env step decided at, action) of the decision being held."""

    def act(self, env) -> np.ndarray:
        env = env.unwrapped
        t = env.elapsed_steps
        if t % self.action_repeat and self._held is not None:
            held_env, decided, action = self._held
            if held_env is env and decided < t < decided + self.action_repeat:
                return action.copy()
        action = self._decide(env)
        self._held = (env, t, action)
        return action.copy()

    def _decide(self, env) -> np.ndarray:
        raise NotImplementedError


def mode_fields(rows: int, cols: int, modes: int) -> np.ndarray:
    """The force_modes fields of one component: float32 (rows cols, modes^2)."""
    return force_modes(rows, cols, modes)[0::2, 0::2]
