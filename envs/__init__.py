"""Gymnasium environments on the cvip_sim plant (registered on import).

``import envs`` registers ``cvip/Isolation-v0`` (:class:`envs.isolation.IsolationEnv`);
``gym.make("envs:cvip/Isolation-v0")`` imports this package itself. The vectorised
version (:class:`envs.vector.IsolationVectorEnv`) is the ``vector_entry_point``, so
``gym.make_vec("cvip/Isolation-v0", n, vectorization_mode="vector_entry_point")`` steps all
copies in one ``mujoco.rollout`` call (any ``n``, 1 included).

The registration carries the episode length, :data:`MAX_EPISODE_STEPS`: the env's own
truncation at its default ``duration`` (10 s at 1 kHz), so ``TimeLimit`` and the env end
an episode on the same step and ``spec.max_episode_steps`` tells the truth. With another
``duration`` pass ``max_episode_steps=round(duration * 1000)`` (or ``-1``) to ``gym.make``
as well: a longer ``duration`` alone is cut at 10 000 steps by ``TimeLimit``.

The task family (``cvip/Isolation-v1``, ``cvip/IsolationColdPlate-v1``,
``cvip/IsolationIdealSensors-v1``, ``cvip/IsolationFeedforward-v1`` and each
``...Randomised-v1``) is registered from the table :data:`envs.tasks.TASKS`; see
:class:`envs.tasks.IsolationTaskEnv`.

Baselines to beat: ``envs.baselines.iff(env)``, ``.wiener(env)`` and
``.cautious_wiener(env)`` return policies (observation -> action, ``reset()``) designed
for the env's nominal plant (:mod:`envs.baselines`; imported on use, designs take seconds).
"""

import gymnasium as gym

ENV_ID = "cvip/Isolation-v0"
#: Steps of a default episode: ``IsolationEnv(duration=10.0)`` at the 1 kHz control rate.
MAX_EPISODE_STEPS = 10_000

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="envs.isolation:IsolationEnv",
        vector_entry_point="envs.vector:IsolationVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )

from envs.tasks import register_tasks  # noqa: E402  (after v0: v0 stays first)

register_tasks()
