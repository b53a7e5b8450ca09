"""cvip/Isolation-v0's Gymnasium edges: make_vec, pickling, float32, episode length,
render_fps, named and Dict observations, reset options."""

from __future__ import annotations

import copy
import multiprocessing
import pickle
import warnings

import control
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AsyncVectorEnv

import envs
from cvip_sim.sim.plant import Plant
from envs.disturbances import ShakerFeedforward
from envs.edges import RESET_OPTIONS
from envs.isolation import IsolationEnv
from envs.vector import IsolationVectorEnv

KW = {"duration": 0.01, "reward_scale": 0.1}  # 10-step episodes


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant()


def steps(env, actions) -> list:
    return [env.step(a)[:2] for a in actions]


def assert_same_steps(a: list, b: list) -> None:
    for (obs_a, r_a), (obs_b, r_b) in zip(a, b, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(r_a, r_b)


@pytest.mark.parametrize("num_envs", [1, 3])
@pytest.mark.parametrize("mode", ["sync", "async", "vector_entry_point"])
def test_make_vec_runs_in_every_mode(mode, num_envs):
    vec = gym.make_vec("cvip/Isolation-v0", num_envs=num_envs, vectorization_mode=mode, **KW)
    assert vec.action_space == gym.spaces.Box(-1.0, 1.0, (num_envs, 3), np.float32)
    vec.action_space.seed(0)
    obs, _ = vec.reset(seed=0)
    for _ in range(12):  # through the autoreset after the 10th step
        obs, rew, term, trunc, _ = vec.step(vec.action_space.sample())
        assert obs.shape == (num_envs, 3) and obs.dtype == np.float32
        assert rew.shape == (num_envs,) and term.shape == trunc.shape == (num_envs,)
        assert vec.observation_space.contains(obs)
    vec.close()


def test_pickle_and_deepcopy_restart_the_current_episode(plant):
    env = IsolationEnv(plant=plant, **KW)
    env.reset(seed=3, options={"noise_seed": 11})
    actions = np.random.default_rng(0).uniform(-1, 1, (6, 3)).astype(np.float32)
    steps(env, actions[:4])  # mid-episode
    fresh = IsolationEnv(plant=plant, **KW)
    fresh.reset(seed=3, options={"noise_seed": 11})
    expected = steps(fresh, actions)
    for clone in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        assert clone.plant is not plant and clone.noise_seed == 11
        np.testing.assert_array_equal(clone.plant.model.body_mass, plant.model.body_mass)
        assert_same_steps(steps(clone, actions), expected)
        # The generator went on from the original's: the next episodes agree too.
        np.testing.assert_array_equal(clone.reset()[0], copy.deepcopy(env).reset()[0])
    # A copy of an env whose episode is over (or never began) waits for reset.
    with pytest.raises(RuntimeError, match="reset"):
        pickle.loads(pickle.dumps(IsolationEnv(plant=plant, **KW))).step(actions[0])


def test_gym_make_env_and_vector_env_pickle(plant):
    env = gym.make("cvip/Isolation-v0", plant=plant, **KW)  # wrappers, spec with a Plant
    env.reset(seed=1)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.spec.id == "cvip/Isolation-v0" and clone.spec.max_episode_steps == 10_000
    assert_same_steps(steps(clone, [np.zeros(3, np.float32)] * 3), steps(env, [np.zeros(3)] * 3))
    vec = IsolationVectorEnv(2, plant=plant, **KW)
    vec.reset(seed=5)
    vec.step(np.ones((2, 3)))
    fresh = IsolationVectorEnv(2, plant=plant, **KW)
    fresh.reset(seed=5)
    actions = np.full((4, 2, 3), 0.25)
    for clone in (pickle.loads(pickle.dumps(vec)), copy.deepcopy(vec)):
        assert_same_steps(steps(clone, actions), steps(fresh, actions))
        fresh.reset(seed=5)


def test_async_vector_env_pickles_its_envs(plant):
    # forkserver pickles the env functions (and with them the built envs) into the
    # workers, as spawn does; the preload imports the package once for all workers.
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["envs.isolation"])
    built = [IsolationEnv(plant=plant, duration=0.005, reward_scale=0.1) for _ in range(2)]
    vec = AsyncVectorEnv([lambda e=e: e for e in built], context="forkserver")
    vec.reset(seed=0)
    first = vec.step(np.zeros((2, 3), np.float32))[0]
    for _ in range(6):  # through the autoreset after 5 steps
        obs, _rew, _term, trunc, _ = vec.step(np.zeros((2, 3), np.float32))
    vec.close()
    assert obs.dtype == np.float32 and obs.shape == (2, 3) and not trunc.any()
    single = IsolationEnv(plant=plant, duration=0.005, reward_scale=0.1)
    single.reset(seed=1)  # the worker of copy 1 was seeded 0 + 1
    np.testing.assert_array_equal(first[1], steps(single, [np.zeros(3)])[0][0])


@pytest.mark.parametrize("dict_observation", [False, True])
def test_check_env_passes_on_the_made_env(dict_observation):
    env = gym.make("cvip/Isolation-v0", dict_observation=dict_observation, **KW)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert not [str(w.message) for w in caught]
    assert env.action_space.dtype == np.float32


def test_registered_episode_length_is_the_envs_truncation(plant):
    # No plant argument: TimeLimit's spec deep-copies the make arguments, a Plant does not.
    env = gym.make("cvip/Isolation-v0", reward_scale=0.1)
    assert env.spec.max_episode_steps == env.unwrapped.core.max_steps == 10_000
    assert gym.spec("cvip/Isolation-v0").max_episode_steps == envs.MAX_EPISODE_STEPS
    # TimeLimit and the env end the episode on the same step, once.
    short = gym.make("cvip/Isolation-v0", plant=plant, max_episode_steps=10, **KW)
    short.reset(seed=0)
    ends = [short.step(np.zeros(3, np.float32))[3] for _ in range(10)]
    assert ends == [False] * 9 + [True]
    # make_vec hands the vector env the registered length; the earlier limit wins.
    vec = IsolationVectorEnv(2, plant=plant, max_episode_steps=4, **KW)
    vec.reset(seed=0)
    ends = [vec.step(np.zeros((2, 3)))[3].tolist() for _ in range(4)]
    assert ends == [[False, False]] * 3 + [[True, True]]
    with pytest.raises(ValueError, match="max_episode_steps"):
        IsolationVectorEnv(2, plant=plant, max_episode_steps=0, **KW)


def test_render_fps_is_one_frame_per_control_step(plant):
    env = IsolationEnv(plant=plant, **KW)
    assert env.metadata["render_fps"] == round(1.0 / env.dt) == 1000
    assert gym.make("cvip/Isolation-v0", plant=plant, **KW).metadata["render_fps"] == 1000


@pytest.mark.parametrize(("observation", "size"), [("piezo", 3), ("piezo_triad", 6), ("full", 36)])
def test_observation_names_and_dict_observation(plant, observation, size):
    flat = IsolationEnv(plant=plant, observation=observation, **KW)
    names = flat.unwrapped.observation_names
    assert len(names) == size == flat.observation_space.shape[0] and len(set(names)) == size
    assert names[:3] == ("piezo_1", "piezo_2", "piezo_3")
    if observation == "full":
        assert names[5] == "acc_1_z" and names[6] == "qpos_table_x"
        assert names[-1] == "qvel_payload_rz"
    named = IsolationEnv(plant=plant, observation=observation, dict_observation=True, **KW)
    groups = {"piezo": 3, "piezo_triad": 6, "full": 36}
    assert isinstance(named.observation_space, gym.spaces.Dict)
    assert sum(s.shape[0] for s in named.observation_space.values()) == groups[observation]
    a = np.array([0.5, -0.5, 0.2], np.float32)
    for o_flat, o_dict in [
        (flat.reset(seed=4)[0], named.reset(seed=4)[0]),
        (flat.step(a)[0], named.step(a)[0]),
    ]:
        assert named.observation_space.contains(o_dict)
        np.testing.assert_array_equal(np.concatenate(list(o_dict.values())), o_flat)
    vec = IsolationVectorEnv(2, plant=plant, observation=observation, dict_observation=True, **KW)
    obs, _ = vec.reset(seed=4)
    assert vec.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["piezo"][0], flat.reset(seed=4)[0][:3])


def test_reset_options_are_documented_used_and_checked(plant):
    for key in RESET_OPTIONS:
        assert f'``"{key}"``' in IsolationEnv.__doc__
    env = IsolationEnv(plant=plant, **KW)
    env.reset(seed=1, options={"disturbance_seed": 7})
    fixed = env.disturbance_record.copy()
    noise = env.noise_seed
    env.reset(seed=2, options={"disturbance_seed": 7})
    np.testing.assert_array_equal(env.disturbance_record, fixed)  # the option fixes it
    assert env.noise_seed != noise  # the rest still follows the episode seed
    env.reset(seed=2)
    assert not np.array_equal(env.disturbance_record, fixed)
    env.reset(seed=1, options={"noise_seed": 5})
    assert env.noise_seed == 5
    replay = np.full((10, 3), 0.01)
    env.reset(seed=0, options={"disturbance": replay})
    np.testing.assert_array_equal(env.disturbance_record, replay)
    _, _, _, _, info = env.step(np.zeros(3, np.float32))
    np.testing.assert_array_equal(info["disturbance"], replay[0])
    with pytest.raises(ValueError, match=r"'disturbnce_seed'.*'disturbance_seed'"):
        env.reset(options={"disturbnce_seed": 1})
    with pytest.raises(ValueError, match="int >= 0"):
        env.reset(options={"noise_seed": -1})
    with pytest.raises(ValueError, match=r"shape \(10, 3\)"):
        env.reset(options={"disturbance": np.zeros((9, 3))})
    vec = IsolationVectorEnv(2, plant=plant, **KW)
    vec.reset(seed=0, options={"noise_seed": [3, 4], "disturbance": replay})
    assert vec.core.noise_seed.tolist() == [3, 4]
    np.testing.assert_array_equal(vec.core.disturbance_record, [replay, replay])
    with pytest.raises(ValueError, match="known options"):
        vec.reset(options={"seed": 1})


def test_shaker_feedforward_disturbance_pickles():
    # control.StateSpace holds lambdas that do not pickle; the disturbance keeps matrices.
    c_vc = control.ss(0.5 * np.eye(3), np.eye(3), 0.01 * np.eye(3), np.zeros((3, 3)), 1e-3)
    dist = ShakerFeedforward(c_vc, limit=1.0, burn_in=0.01)
    clone = pickle.loads(pickle.dumps(dist))
    np.testing.assert_array_equal(clone.feedforward.A, c_vc.A)
    assert clone.feedforward.dt == c_vc.dt
    draw = [d(np.random.default_rng(3), 50, 1000.0) for d in (dist, clone)]
    np.testing.assert_array_equal(*draw)
