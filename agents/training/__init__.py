"""What learns, and the run folders it writes (layout in ``cli``'s docstring: ``swarm-train``, ``train.py``).

``config`` (``TrainConfig``, ``read_run_config``), ``pipeline`` (``main``, behind ``train.py``:
the stages, checkpoints, resume), ``paper_mlp`` (the paper's data set and Levenberg-Marquardt
fit, ``python -m swarm_env.agents.training.paper_mlp``), ``apg`` (the analytic policy gradient through the
simulator's adjoint, and SHAC with its critic: ``load_apg_controller``), ``ppo`` (SB3 PPO: vec env, model, checkpoints,
``load_policy_controller``), ``dagger`` (imitation of the oracle), ``rllib`` (PPO on Ray RLlib;
the only module that imports ray), ``callbacks`` (held-out IoU while training), ``throughput``
(where the time goes), ``curves`` (learning curves, ``python -m swarm_env.agents.training.curves``),
``cli`` (the command line ``swarm-train``, ``python train.py`` in a checkout).
Uses ``swarm_env.agents.controllers``; knows nothing of ``swarm_env.agents.evaluation``.
"""
