"""What reads run folders, runs controllers on the held-out set and reports on them.

``runs`` (run folders and the controllers they hold, what each learned from), ``episodes``
(the held-out set, episodes, summaries), ``evaluate`` (``EvalConfig``, the run and image modes
behind ``eval.py``), ``reporting`` (markdown, JSON, figures, videos), ``capacity`` (the oracle
restricted to m x m force modes, ``python -m agents.evaluation.capacity``), ``vision_sweep``
(the vision pipeline's generalisation figures, ``python -m agents.evaluation.vision_sweep``).
Uses ``agents.controllers`` and, to load what training wrote, ``agents.training``.
"""
