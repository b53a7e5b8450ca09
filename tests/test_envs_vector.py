"""Vector envs: Gymnasium's Sync/Async wrappers and the batched IsolationVectorEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers cvip/Isolation-v0)
from cvip_sim.sim.plant import Plant
from envs.isolation import IsolationEnv
from envs.physics import ROLLOUT_MIN_COPIES
from envs.vector import IsolationVectorEnv

KW = {"duration": 0.01, "reward_scale": 0.1}  # 10-step episodes


def run_autoreset(vec, steps: int = 12):
    obs, _ = vec.reset(seed=3)
    assert obs.shape == (vec.num_envs, 3)
    seen_done, after_done = False, False
    prev_done = np.zeros(vec.num_envs, dtype=bool)
    for _ in range(steps):
        obs, rew, term, trunc, _info = vec.step(np.zeros((vec.num_envs, 3)))
        assert obs.shape == (vec.num_envs, 3) and rew.shape == (vec.num_envs,)
        if prev_done.any():
            # NEXT_STEP autoreset: the step after the end returns a first observation.
            assert np.all(rew[prev_done] == 0.0) and not np.any(term[prev_done] | trunc[prev_done])
            after_done = True
        prev_done = term | trunc
        seen_done |= bool(prev_done.any())
    assert seen_done and after_done
    vec.close()


def test_sync_vector_env_steps_autoresets_and_closes():
    vec = gym.make_vec("cvip/Isolation-v0", num_envs=2, vectorization_mode="sync", **KW)
    assert isinstance(vec, gym.vector.SyncVectorEnv)
    run_autoreset(vec)


@pytest.mark.slow
def test_async_vector_env_steps_autoresets_and_closes():
    vec = gym.make_vec("cvip/Isolation-v0", num_envs=2, vectorization_mode="async", **KW)
    assert isinstance(vec, gym.vector.AsyncVectorEnv)
    run_autoreset(vec)


def test_vector_entry_point_is_the_batched_env():
    vec = gym.make_vec(
        "cvip/Isolation-v0", num_envs=2, vectorization_mode="vector_entry_point", **KW
    )
    assert isinstance(vec.unwrapped, IsolationVectorEnv)
    run_autoreset(vec)


@pytest.mark.parametrize("num_envs", [3, 4])  # below and at ROLLOUT_MIN_COPIES
def test_batched_env_equals_single_envs_bit_for_bit(num_envs):
    assert (num_envs >= ROLLOUT_MIN_COPIES) == (num_envs == 4)
    plant = Plant()
    vec = IsolationVectorEnv(num_envs, plant=plant, **KW)
    # One rollout call either way: in the caller's thread below ROLLOUT_MIN_COPIES.
    assert (vec.core.physics._nthread > 0) == (num_envs >= ROLLOUT_MIN_COPIES)
    singles = [IsolationEnv(plant=plant, **KW) for _ in range(num_envs)]
    obs, _ = vec.reset(seed=10)
    first = [env.reset(seed=10 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.array(first))
    rng = np.random.default_rng(0)
    for k in range(14):  # through one autoreset
        actions = rng.uniform(-1, 1, (num_envs, 3))
        obs, rew, _term, trunc, info = vec.step(actions)
        for i, env in enumerate(singles):
            if k == 10:  # the step after truncation: the batched env resets this copy
                o, r = env.reset()[0], 0.0
            else:
                o, r, *_ = env.step(actions[i])
            np.testing.assert_array_equal(obs[i], o)
            assert rew[i] == r
        assert trunc.all() == (k == 9)
    assert info["poi_acc"].shape == (num_envs, 6) and info["_poi_acc"].all()


def test_batched_env_charges_the_control_cost_like_the_single_env():
    # reward_ctrl = -w ||a||^2 per copy (a cost: never positive), the same bits as the
    # single env's own step, and it is part of the reward.
    w, plant = 0.5, Plant()
    vec = IsolationVectorEnv(2, plant=plant, ctrl_cost_weight=w, **KW)
    singles = [IsolationEnv(plant=plant, ctrl_cost_weight=w, **KW) for _ in range(2)]
    vec.reset(seed=4)
    for i, env in enumerate(singles):
        env.reset(seed=4 + i)
    actions = np.array([[0.5, -0.25, 1.0], [-1.0, 0.0, 0.75]])
    _, rew, _, _, info = vec.step(actions)
    np.testing.assert_allclose(info["reward_ctrl"], -w * np.sum(actions**2, axis=1), rtol=1e-15)
    assert np.all(info["reward_ctrl"] < 0)
    np.testing.assert_array_equal(rew, info["reward_poi"] + info["reward_ctrl"])
    for i, env in enumerate(singles):
        _, r, _, _, single = env.step(actions[i])
        assert info["reward_ctrl"][i] == single["reward_ctrl"] and rew[i] == r


def test_batched_env_checks_actions():
    vec = IsolationVectorEnv(2, **KW)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 3)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        vec.step(np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="render"):
        IsolationVectorEnv(2, render_mode="rgb_array", **KW)
