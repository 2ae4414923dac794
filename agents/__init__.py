"""Controllers for SwarmHand-v0 and the pipelines that train and evaluate them, in three rooms,
each knowing only the rooms listed before it:

- ``agents.controllers``: what acts in an env (``act(env) -> action``) and nothing else.
- ``agents.training``: what learns and writes run folders (``train.main``).
- ``agents.evaluation``: what reads run folders, runs controllers on the held-out set and
  writes reports (``eval.main``).
"""
