"""What acts in SwarmHand-v0 and nothing else: each controller has ``name``, ``trained_from``
and ``act(env) -> action``.

``baselines`` (zero, random), ``mlp`` (the paper's 6-5-1 network and its class force
patterns), ``oracle`` (the privileged closed loop), ``policy`` (a saved SB3 policy with its
VecNormalize statistics), ``actions`` (the force-mode action basis policies act with).
Nothing here trains, reads run folders or writes reports.
"""
