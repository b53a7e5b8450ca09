"""Gymnasium environments on the cvip_sim plant (registered on import).

``import envs`` registers ``cvip/Isolation-v0`` (:class:`envs.isolation.IsolationEnv`);
``gym.make("envs:cvip/Isolation-v0")`` imports this package itself. The vectorised
version (:class:`envs.vector.IsolationVectorEnv`) is the ``vector_entry_point``, so
``gym.make_vec("cvip/Isolation-v0", n, vectorization_mode="vector_entry_point")`` steps all
copies in one ``mujoco.rollout`` call.
"""

import gymnasium as gym

ENV_ID = "cvip/Isolation-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="envs.isolation:IsolationEnv",
        vector_entry_point="envs.vector:IsolationVectorEnv",
        max_episode_steps=None,
    )
