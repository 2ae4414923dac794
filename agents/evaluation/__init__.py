"""What reads run folders, runs controllers on the held-out set and reports on them.

``runs`` (run folders and the controllers they hold, what each learned from), ``episodes``
(the held-out set, episodes, summaries), ``evaluate`` (``EvalConfig``, the run and image modes
behind ``eval.py``), ``reporting`` (markdown, JSON, figures, videos), ``capacity`` (the oracle
restricted to m x m force modes, ``python -m swarm_env.agents.evaluation.capacity``), ``vision_sweep``
(the vision pipeline's generalisation figures, ``python -m swarm_env.agents.evaluation.vision_sweep``),
``cli`` (the command line ``swarm-eval``, ``python eval.py`` in a checkout).
Uses ``swarm_env.agents.controllers`` and, to load what training wrote, ``swarm_env.agents.training``.
"""
