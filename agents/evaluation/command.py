"""The ``swarm-eval`` command (``python eval.py``): the engine's threading layer
(``swarm_env.threads.prefer_openmp``), then the command line (``cli``), which loads numba and torch."""

from __future__ import annotations

from swarm_env.threads import prefer_openmp


def run(argv: list[str] | None = None) -> None:
    """``cli.run`` (flags argv, default sys.argv[1:]) in a process that prefers numba's OpenMP layer."""
    prefer_openmp()
    from swarm_env.agents.evaluation.cli import run as run_cli

    run_cli(argv)
