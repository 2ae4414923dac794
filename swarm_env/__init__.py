"""swarm_env: an SPH fluid swarm steered by body forces into human hand preshapes.

Importing the package registers ``SwarmHand-v0`` with Gymnasium.
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "SwarmHand-v0"

if ENV_ID not in registry:
    from swarm_env.task import EnvConfig

    register(
        id=ENV_ID,
        entry_point="swarm_env.env:SwarmHandEnv",
        vector_entry_point="swarm_env.vector:SwarmHandVectorEnv",
        max_episode_steps=EnvConfig().max_episode_steps,
    )
