"""``python eval.py`` in a checkout: the ``swarm-eval`` command (the run and photo modes, the files
written: swarm_env/agents/evaluation/cli.py, or ``python eval.py --help``). ``main(cfg)`` runs an EvalConfig."""

if __name__ == "__main__":
    # through the command's module, which picks the engine's threading layer before numba and
    # torch load (swarm_env.threads)
    from swarm_env.agents.evaluation.command import run

    run()
else:
    from swarm_env.agents.evaluation.cli import main, parse_args, run

    __all__ = ["main", "parse_args", "run"]
