"""swarm_env: an SPH fluid swarm steered by body forces into human hand preshapes.

Importing the package registers ``SwarmHand-v0`` with Gymnasium.
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "SwarmHand-v0"
DEFAULT_MAX_EPISODE_STEPS = 200
"""Episode length of the registered env and EnvConfig's default (kept here so that
``import swarm_env`` registers the env without loading the numba and OpenCV modules)."""

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="swarm_env.env:SwarmHandEnv",
        vector_entry_point="swarm_env.vector:SwarmHandVectorEnv",
        max_episode_steps=DEFAULT_MAX_EPISODE_STEPS,
    )
