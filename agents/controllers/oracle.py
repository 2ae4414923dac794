"""Closed-loop oracle: sees the target and the particles, pushes the swarm into the target.

It is the calibration of SwarmHand-v0's action design (how well region forces can form a
preshape at all) and the upper reference in evaluation reports. Each step it

1. matches particles to the target's raster cells (``task.Target.mask``, one cell per rest
   spacing, so about one cell per particle) by a minimum-cost assignment of squared
   distances (``task.assign_goals``): every particle gets a distinct goal where the target is
   under-filled;
2. asks each particle for the PD acceleration ``gain * (goal - x) - damping * v``;
3. finds the region forces whose bilinear interpolation (the env's own,
   ``swarm_env.physics.sph.sample_body_accel``) best delivers those accelerations, by ridge-
   regularised least squares over all particles, and returns them as the action.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from swarm_env.physics.sph import sample_body_accel
from swarm_env.task import EnvConfig, Target, assign_goals, goal_sites


@njit(cache=True)
def region_weights(pos, rows, cols, width, height):
    """Interpolation weight of every region on every particle: float64 (N, rows * cols).

    Column r is the acceleration a unit force in region r (row-major from the bottom-left)
    gives each particle, by the env's bilinear interpolation. pos: float64 (N, 2) [m].
    """
    n = pos.shape[0]
    weights = np.zeros((n, rows * cols))
    unit = np.zeros((rows, cols, 2))
    for r in range(rows * cols):
        unit[r // cols, r % cols, 0] = 1.0
        for p in range(n):
            weights[p, r] = sample_body_accel(unit, pos[p, 0], pos[p, 1], width, height)[0]
        unit[r // cols, r % cols, 0] = 0.0
    return weights


@dataclass(frozen=True)
class OracleConfig:
    """Gains of the oracle controller (SI units, per unit max_force where noted)."""

    gain: float = 60.0
    """Spring gain towards the assigned goal [1/s^2]."""
    damping: float = 8.0
    """Velocity damping on top of the medium's drag [1/s]."""
    ridge: float = 1e-2
    """Ridge weight of the least-squares fit, relative to the mean squared region weight."""
    reassign_every: int = 1
    """Env steps between assignments of particles to goal cells (1: every step). The
    assignment is O(N^3): at 2,304 particles it takes seconds, and reassigning every 10
    steps keeps an episode to minutes."""

    def __post_init__(self):
        for name in ("gain", "damping", "ridge"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        every = self.reassign_every
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ValueError(f"reassign_every must be an integer >= 1, got {every!r}")


def action_towards(goals: np.ndarray, pos: np.ndarray, vel: np.ndarray, cfg: EnvConfig,
                   oracle: OracleConfig = OracleConfig(), fields: np.ndarray | None = None) -> np.ndarray:
    """The region forces (float32 (action_dim,) in [-1, 1]) that best deliver each particle's
    PD acceleration towards its goal (see the module docstring). fields: (rows * cols, K)
    region-force fields (e.g. swarm_env.agents.controllers.actions.mode_fields) the forces are restricted to, both
    components alike; None: every region free."""
    desired = oracle.gain * (goals - pos) - oracle.damping * vel
    weights = region_weights(pos, cfg.region_rows, cfg.region_cols, cfg.box_size, cfg.box_size)
    if fields is not None:
        weights = weights @ fields
    gram = weights.T @ weights
    ridge = oracle.ridge * np.trace(gram) / gram.shape[0]
    forces = np.linalg.solve(gram + ridge * np.eye(gram.shape[0]), weights.T @ desired)
    if fields is not None:
        forces = fields @ forces
    return np.clip(forces / cfg.max_force, -1.0, 1.0).astype(np.float32).ravel()


class OracleController:
    """Controller interface used by eval: ``act(env) -> action`` for a single SwarmHandEnv."""

    name = "oracle"
    trained_from = "none"
    learned_via = "nothing"

    def __init__(self, oracle: OracleConfig = OracleConfig(), fields: np.ndarray | None = None):
        self.oracle = oracle
        self.fields = fields
        self._sites: np.ndarray | None = None
        self._target: Target | None = None
        self._goals: np.ndarray | None = None
        self._since_assignment = 0

    def act(self, env) -> np.ndarray:
        base = env.unwrapped
        pos, vel = base.particles
        if base.target is not self._target:
            self._target = base.target
            self._sites = goal_sites(base.target, base.config)
            self._goals = None
        if self._goals is None or self._since_assignment >= self.oracle.reassign_every:
            self._goals = assign_goals(pos, self._sites)
            self._since_assignment = 0
        self._since_assignment += 1
        return action_towards(self._goals, pos, vel, base.config, self.oracle, self.fields)
