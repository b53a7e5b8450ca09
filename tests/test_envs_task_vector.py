"""``gym.make_vec(id, vectorization_mode="vector_entry_point")`` for every v1 task id.

The batched task env (:class:`envs.task_vector.IsolationTaskVectorEnv`) must give copy
``i`` exactly the episodes of ``gym.make(id)`` reset with ``seed + i``: observations,
rewards, episode ends and info, bit for bit, through an autoreset.
"""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the family)
from envs.task_vector import IsolationTaskVectorEnv
from envs.tasks import TASKS

STEPS = 12  # episode length here: 12 control steps
KW = {"duration": STEPS / 1000}


def _compare(env_id: str, num_envs: int = 2, seed: int = 5, options=None, steps=STEPS + 3):
    vec = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **KW)
    assert isinstance(vec.unwrapped, IsolationTaskVectorEnv)
    singles = [gym.make(env_id, **KW).unwrapped for _ in range(num_envs)]
    obs, info = vec.reset(seed=seed, options=options)
    for i, env in enumerate(singles):
        o, single_info = env.reset(seed=seed + i, options=options)
        np.testing.assert_array_equal(obs[i], o)
        for key, value in single_info.items():
            if key != "time":
                assert info[key][i] == value, key
    rng = np.random.default_rng(1)
    shape = vec.single_action_space.shape
    for k in range(steps):
        actions = rng.uniform(-1, 1, (num_envs, *shape)).astype(np.float32)
        obs, rew, term, trunc, info = vec.step(actions)
        for i, env in enumerate(singles):
            if k == STEPS:  # the step after truncation: the batched env resets the copy
                np.testing.assert_array_equal(obs[i], env.reset()[0])
                assert rew[i] == 0.0 and not (term[i] or trunc[i])
                continue
            o, r, te, tr, single_info = env.step(actions[i])
            np.testing.assert_array_equal(obs[i], o)
            assert (rew[i], term[i], trunc[i]) == (r, te, tr)
            for key, value in single_info.items():
                np.testing.assert_array_equal(info[key][i], value, err_msg=key)
        assert trunc.all() == (k == STEPS - 1)
    return vec


@pytest.mark.parametrize("env_id", [i for i in TASKS if "Randomised" not in i])
def test_vector_entry_point_equals_single_task_envs(env_id):
    vec = _compare(env_id)
    if "Feedforward" in env_id:
        assert vec.action_space.shape == (2, 6)
    vec.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", [i for i in TASKS if "Randomised" in i])
def test_vector_entry_point_equals_single_randomised_task_envs(env_id):
    _compare(env_id).close()


def test_randomised_copies_draw_their_own_plants_and_take_per_copy_options():
    env_id = "cvip/IsolationRandomised-v1"
    vec = _compare(env_id, num_envs=2, steps=4)
    copies = vec.unwrapped.core.physics.copies
    assert copies[0].model is not copies[1].model  # two variants, two plants
    first, info = vec.reset(seed=3, options={"payload_scale": [0.8, 1.2], "table": "loose"})
    np.testing.assert_array_equal(info["payload_scale"], [0.8, 1.2])
    assert list(info["table"]) == ["loose", "loose"]
    single = gym.make(env_id, **KW).unwrapped
    o, _ = single.reset(seed=4, options={"payload_scale": 1.2, "table": "loose"})
    np.testing.assert_array_equal(first[1], o)
    obs, *_ = vec.step(np.zeros((2, 3), dtype=np.float32))
    np.testing.assert_array_equal(obs[1], single.step(np.zeros(3, dtype=np.float32))[0])
    with pytest.raises(ValueError, match="payload_scale"):
        vec.reset(options={"payload_scale": [1.0, 1.0, 1.0]})
    with pytest.raises(ValueError, match="known options"):
        vec.reset(options={"payload": 1.0})
    nominal = gym.make_vec("cvip/Isolation-v1", 2, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="randomised task"):
        nominal.reset(options={"payload_scale": 1.0})


def test_batched_feedforward_task_pickles():
    vec = gym.make_vec(
        "cvip/IsolationFeedforward-v1", 2, vectorization_mode="vector_entry_point", **KW
    )
    vec.reset(seed=2)
    copy = pickle.loads(pickle.dumps(vec.unwrapped))
    assert copy.coil_action and copy.single_action_space.shape == (6,)
    a = np.full((2, 6), 0.5, dtype=np.float32)
    for g, w in zip(copy.step(a)[:4], vec.step(a)[:4], strict=True):
        np.testing.assert_array_equal(g, w)
