"""Controllers for SwarmHand-v0 and the pipelines that train and evaluate them.

One module per controller family: ``baselines`` (zero, random), ``mlp`` (the paper's supervised
MLP), ``oracle`` (privileged closed loop), ``ppo`` (SB3 PPO from reward alone, and the saved
policies of ``ppo`` and ``dagger``), ``rllib`` (the same PPO on Ray RLlib; needs the ray extra),
``dagger`` (imitation of the oracle); ``actions`` (the force-mode action basis PPO acts with).
``config`` + ``training`` train them (``train.main``); ``runs`` reads run folders into
controllers; ``evaluation`` runs them on the held-out set and ``reporting`` writes the report
(``eval.main``); ``curves`` draws the training runs' learning curves. ``vision_sweep`` measures the vision pipeline on the independent hand renderer
(``python -m agents.vision_sweep --json``).
"""
