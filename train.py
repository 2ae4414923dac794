"""``python train.py`` in a checkout: the ``swarm-train`` command (flags, run folder layout, resume:
swarm_env/agents/training/cli.py, or ``python train.py --help``). ``main(cfg)`` runs a TrainConfig."""

if __name__ == "__main__":
    # through the command's module, which picks the engine's threading layer before numba and
    # torch load (swarm_env.threads)
    from swarm_env.agents.training.command import run

    run()
else:
    from swarm_env.agents.training.cli import main, parse_args, run

    __all__ = ["main", "parse_args", "run"]
