"""Run folders and the controllers they hold: which controllers eval knows, what each learned
from, and how a run folder written by train.py is read and turned into controllers.

``swarm_env.agents.evaluation.evaluate`` builds its held-out evaluation on these; nothing here runs an env.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_env.agents.controllers.baselines import RandomController, ZeroController
from swarm_env import task

CONTROLLERS = ("zero", "random", "mlp", "ppo", "apg", "dagger", "oracle")
"""Controller names eval knows, in report order."""
LEARNED = ("mlp", "ppo", "apg", "dagger")
"""The controllers loaded from a run folder."""
TRAINED_FROM = ("reward", "oracle", "paper", "none")
"""What a controller learned from (``trained_from`` in report.json): the env's reward (ppo, apg),
the privileged oracle's actions (dagger), the paper's training set (mlp), nothing (zero,
random, and the oracle itself)."""
LEARNED_VIA = ("simulator gradients", "model-free RL", "supervised imitation", "supervised fit", "nothing")
"""How a controller learned (``learned_via`` in report.json): backpropagation through the
simulator's exact adjoint (apg), a model-free policy gradient from sampled returns (ppo),
regression on the oracle's actions (dagger) or on the paper's data set (mlp), or not at all."""

MLP_FILE = "mlp.pt"
"""The paper MLP in a run folder (swarm_env.agents.controllers.mlp.PaperMLP.save); PPO and DAgger policies
are found by swarm_env.agents.training.ppo, the APG policy by swarm_env.agents.training.apg."""
RUN_CONFIG = "config.json"

@dataclass(frozen=True)
class RunFolder:
    """A validated run folder: its path, its config.json ({"train": TrainConfig fields, "env":
    EnvConfig fields}, as train.py writes it) and the env configuration in it."""

    path: Path
    config: dict
    env_config: task.EnvConfig


def load_run(run) -> RunFolder:
    """Read and validate a run folder (read-only). Raises ValueError naming what is wrong."""
    path = Path(run)
    if not path.exists():
        raise ValueError(f"run folder {str(path)!r} does not exist")
    if not path.is_dir():
        raise ValueError(f"run folder {str(path)!r} is not a folder")
    config_path = path / RUN_CONFIG
    if not config_path.is_file():
        raise ValueError(f"run folder {str(path)!r} has no {RUN_CONFIG} (not a train.py run?)")
    try:
        config = json.loads(config_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{config_path} is corrupt: not readable JSON ({err})") from None
    if not isinstance(config, dict) or not all(isinstance(config.get(k), dict) for k in ("train", "env")):
        raise ValueError(f"{config_path} is corrupt: expected train.py's JSON object with the "
                         "TrainConfig under \"train\" and the env options under \"env\"")
    try:
        env_config = task.EnvConfig.from_kwargs(**config["env"])
    except (TypeError, ValueError) as err:
        raise ValueError(f"{config_path} has invalid env options: {err}") from None
    return RunFolder(path, config, env_config)


def load_paper_mlp(run: RunFolder):
    """The run's paper MLP (swarm_env.agents.controllers.mlp.PaperMLP from mlp.pt); FileNotFoundError if it has none,
    ValueError if the file is corrupt."""
    from swarm_env.agents.controllers.mlp import PaperMLP

    return PaperMLP.load(run.path / MLP_FILE)


def load_runs(paths) -> list[RunFolder]:
    """load_run of each path; they must share the env options (the held-out set is one)."""
    runs = [load_run(p) for p in paths]
    for other in runs[1:]:
        if other.env_config != runs[0].env_config:
            changed = sorted(k for k, v in other.env_config.to_dict().items()
                             if runs[0].env_config.to_dict()[k] != v)
            raise ValueError(f"run folders {str(runs[0].path)!r} and {str(other.path)!r} have different "
                             f"env options ({changed}); controllers in one report meet the same env")
    return runs


def observed_env_config(controller, run_env: task.EnvConfig) -> task.EnvConfig:
    """The env a controller meets the run's task in: its own config where it observes the task
    otherwise (APG on the velocity map, task.same_task), else the run's."""
    return getattr(controller, "env_config", None) or run_env


def build_controller(name: str, run: RunFolder, seed: int):
    """The controller called ``name``, loaded from the run where it is learned.

    A learned controller whose artefacts the run lacks raises FileNotFoundError, a corrupt
    one ValueError (both naming the file)."""
    if name == "zero":
        return ZeroController()
    if name == "random":
        return RandomController(np.random.default_rng(seed))
    if name == "oracle":
        from swarm_env.agents.controllers.oracle import OracleController

        return OracleController()
    if name == "mlp":
        from swarm_env.agents.controllers.mlp import PaperMLPController

        return PaperMLPController(load_paper_mlp(run))
    if name == "ppo" and run.config["train"].get("backend") == "rllib":
        try:
            from swarm_env.agents.training.rllib import load_rllib_controller
        except ModuleNotFoundError as err:
            raise ValueError(f"{run.path} was trained on Ray RLlib; its policy needs the ray extra "
                             f"({err}): pip install -e \".[ray]\"") from None
        return load_rllib_controller(run.path)
    if name == "apg":
        from swarm_env.agents.training.apg import load_apg_controller

        return load_apg_controller(run.path)
    if name in ("ppo", "dagger"):
        from swarm_env.agents.training.ppo import load_policy_controller

        return load_policy_controller(run.path, name)
    raise ValueError(f"unknown controller {name!r}; choose from {list(CONTROLLERS)}")
