"""Controllers for SwarmHand-v0 and the pipelines that train and evaluate them, in three rooms,
each knowing only the rooms listed before it:

- ``swarm_env.agents.controllers``: what acts in an env (``act(env) -> action``) and nothing else.
- ``swarm_env.agents.training``: what learns and writes run folders (``train.main``).
- ``swarm_env.agents.evaluation``: what reads run folders, runs controllers on the held-out set and
  writes reports (``eval.main``).

Its import name is ``swarm_env.agents``: in a checkout the link swarm_env/agents -> ../agents reaches
this folder, and a wheel installs it inside swarm_env/ (README, "Layout": a top-level ``agents``
would clash with other projects').
"""

if __name__ != "swarm_env.agents":  # e.g. ``import agents`` from the repository's root folder
    raise ImportError(f"this package is swarm_env.agents; import it by that name, not as {__name__!r} "
                      "(the repository's agents/ folder installs as swarm_env.agents: README, \"Layout\")")
