"""Controllers for SwarmHand-v0: the paper's supervised MLP (``agents.mlp``)."""
