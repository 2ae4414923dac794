"""``python train.py`` in a checkout: the ``swarm-train`` command (flags, run folder layout, resume:
swarm_env/agents/training/cli.py, or ``python train.py --help``). ``main(cfg)`` runs a TrainConfig."""

from swarm_env.agents.training.cli import main, parse_args, run

__all__ = ["main", "parse_args", "run"]

if __name__ == "__main__":
    run()
