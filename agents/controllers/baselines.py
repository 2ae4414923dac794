"""The controllers that learn nothing: the floor of the benchmark.

A controller has a ``name``, a ``trained_from`` (what it learned from: "none", "paper", "oracle"
or "reward"), a ``learned_via`` (how: "nothing", "supervised fit", "supervised imitation",
"model-free RL" or "simulator gradients") and ``act(env) -> action`` (float32 (action_dim,) in [-1, 1]).
"""

from __future__ import annotations

import numpy as np


class ZeroController:
    """No force anywhere: the swarm stays a settling block (the floor of the benchmark)."""

    name = "zero"
    trained_from = "none"
    learned_via = "nothing"

    def act(self, env) -> np.ndarray:
        return np.zeros(env.unwrapped.config.action_dim, np.float32)


class RandomController:
    """Uniform random region forces in [-1, 1], drawn from its own seeded Generator."""

    name = "random"
    trained_from = "none"
    learned_via = "nothing"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def act(self, env) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, env.unwrapped.config.action_dim).astype(np.float32)
