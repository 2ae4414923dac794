"""What acts in SwarmHand-v0 and nothing else: each controller has ``name``, ``trained_from``
(what it learned from), ``learned_via`` (how) and ``act(env) -> action``.

``baselines`` (zero, random), ``mlp`` (the paper's 6-5-1 network and its class force
patterns), ``oracle`` (the privileged closed loop), ``policy`` (a saved SB3 policy with its
VecNormalize statistics), ``apg`` (the gradient learner's policy network and its controller),
``actions`` (the force-mode action basis policies act with, and the decision interval).
Nothing here trains, reads run folders or writes reports.
"""
