"""The SPH engine: numba kernels (``sph``), their configuration and validated entry points
(``solver``), and the validation against experiment (``validate``).

It knows nothing of the RL task: ``swarm_env.task`` builds on it. The public entry points
are re-exported here (``swarm_env.physics.step_swarms`` and so on). The differentiable forms,
``twin`` (PyTorch, and the engine as an autograd node) and ``adjoint`` (the engine's reverse-mode
kernels), are imported on demand only, so that importing this package does not load torch.
"""

from swarm_env.physics.solver import PhysicsConfig, lattice_block, step_swarms, summation_density

__all__ = ["PhysicsConfig", "lattice_block", "step_swarms", "summation_density"]
