"""The registered task family (issue 18, item 2): every id is a Gymnasium env, each task does
what its name says, randomisation is reproducible per seed and fixed by reset options, and
cvip/Isolation-v0 is unchanged."""

from __future__ import annotations

import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs
from envs.disturbances import ShakerFeedforward, VoiceCoilNoise
from envs.isolation import IsolationEnv
from envs.randomisation import RANDOMISATION_OPTIONS, PlantVariant, Randomisation
from envs.tasks import TASKS, IsolationTaskEnv

KW = {"duration": 0.02, "reward_scale": 0.1}  # 20-step episodes, no calibration


def make(env_id: str, **kw) -> IsolationTaskEnv:
    return gym.make(env_id, **{**KW, **kw}).unwrapped


def rollout(env, seed: int, actions, options=None) -> tuple[list, list]:
    obs, _ = env.reset(seed=seed, options=options)
    out, infos = [obs], []
    for a in actions:
        obs, _, _, _, info = env.step(a)
        out.append(obs)
        infos.append(info)
    return out, infos


def payload_mass(env) -> float:
    model = env.plant.model
    return float(model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "payload")])


@pytest.fixture(scope="module")
def cold() -> IsolationTaskEnv:
    return make("cvip/IsolationColdPlate-v1")


@pytest.fixture(scope="module")
def randomised() -> IsolationTaskEnv:
    return make("cvip/IsolationRandomised-v1")


def test_the_family_is_registered_from_one_table():
    names = {"Isolation", "IsolationColdPlate", "IsolationIdealSensors", "IsolationFeedforward"}
    want = {f"cvip/{n}-v1" for n in names} | {f"cvip/{n}Randomised-v1" for n in names}
    assert set(TASKS) == want
    for env_id in want:
        spec = gym.spec(env_id)
        assert spec.entry_point == "envs.tasks:IsolationTaskEnv"
        assert spec.max_episode_steps == envs.MAX_EPISODE_STEPS
        assert spec.kwargs == TASKS[env_id]


@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_every_registered_id_passes_check_env(env_id, cold):
    env = gym.make(env_id, **KW)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_v0_is_unchanged_and_v1_is_its_task():
    spec = gym.spec(envs.ENV_ID)
    assert spec.entry_point == "envs.isolation:IsolationEnv"
    assert spec.vector_entry_point == "envs.vector:IsolationVectorEnv"
    v0, v1 = gym.make(envs.ENV_ID, **KW).unwrapped, make("cvip/Isolation-v1")
    assert type(v0) is IsolationEnv and v0.action_space == v1.action_space
    actions = [np.full(3, 0.1 * k % 1, dtype=np.float32) for k in range(10)]
    obs0, info0 = rollout(v0, 4, actions)
    obs1, info1 = rollout(v1, 4, actions)
    np.testing.assert_array_equal(obs0, obs1)
    np.testing.assert_array_equal([i["poi_acc"] for i in info0], [i["poi_acc"] for i in info1])


def test_cold_plate_task_replays_the_cold_plate_model(cold):
    noise = make("cvip/Isolation-v1")
    assert isinstance(noise.core.disturbance, VoiceCoilNoise)
    dist = cold.core.disturbance
    assert isinstance(dist, ShakerFeedforward) and dist.envelope_model is not None
    assert dist.limit == cold.core.coil_limit
    cold.reset(seed=3, options={"disturbance_seed": 11})
    noise.reset(seed=3, options={"disturbance_seed": 11})
    want = dist(np.random.default_rng(11), cold.core.max_steps, cold.core.rate)
    np.testing.assert_array_equal(cold.disturbance_record, want)
    assert not np.allclose(cold.disturbance_record, noise.disturbance_record)


def test_ideal_sensors_read_without_noise():
    zero = [np.zeros(3, dtype=np.float32)] * 15
    for env_id, noisy in [("cvip/IsolationIdealSensors-v1", False), ("cvip/Isolation-v1", True)]:
        env = make(env_id)
        fixed = {"disturbance_seed": 5}
        a, _ = rollout(env, 0, zero, {**fixed, "noise_seed": 1})
        b, _ = rollout(env, 0, zero, {**fixed, "noise_seed": 2})
        assert (not np.array_equal(a, b)) is noisy, env_id
    ideal = make("cvip/IsolationIdealSensors-v1")
    assert not ideal.plant.chain.noise and not ideal.plant.chain.quantisation


def test_feedforward_action_drives_the_voice_coils():
    env = make("cvip/IsolationFeedforward-v1")
    assert env.action_space.shape == (6,)
    lim = env.core.coil_limit
    coil = np.array([0.0, 0.0, 0.0, 0.3, -0.2, 0.1], dtype=np.float32)
    _, push = rollout(env, 7, [coil] * 10)
    drawn = env.disturbance_record[:10]
    np.testing.assert_allclose(
        [i["coil_current"] for i in push], drawn + coil[3:].astype(float) * lim, rtol=1e-12
    )
    np.testing.assert_array_equal([i["disturbance"] for i in push], drawn)
    _, idle = rollout(env, 7, [np.zeros(6, dtype=np.float32)] * 10)
    np.testing.assert_array_equal([i["coil_current"] for i in idle], drawn)
    table = np.array([i["table_acc"] for i in push]) - np.array([i["table_acc"] for i in idle])
    assert np.max(np.abs(table)) > 1e-3  # the coils moved the table
    full = np.array([0, 0, 0, 1, 1, 1], dtype=np.float32)
    _, sat = rollout(env, 7, [full] * 3)
    assert all(np.all(np.abs(i["coil_current"]) <= lim) for i in sat)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        env.step(np.zeros(3))


def test_randomisation_is_reproducible_per_seed_and_varies_across_seeds(randomised):
    env = randomised
    variants = []
    for seed in range(12):
        _, info = env.reset(seed=seed)
        variants.append(env.variant)
        assert info["payload_scale"] == env.variant.payload_scale
        assert 0.8 <= env.variant.payload_scale <= 1.2
        assert 0.0 <= env.variant.roving_mass <= 0.133
        assert env.variant.table in ("tightened", "loose")
        np.testing.assert_allclose(payload_mass(env), 2.4 * env.variant.payload_scale)
    assert len({v.payload_scale for v in variants}) == 12
    assert {v.table for v in variants} == {"tightened", "loose"}
    zero = [np.zeros(3, dtype=np.float32)] * 5
    a, _ = rollout(env, 5, zero)
    assert env.variant == variants[5]
    builds = env._plants.builds
    b, _ = rollout(env, 5, zero)
    np.testing.assert_array_equal(a, b)
    assert env._plants.builds == builds  # the cached variant, not a rebuild
    # The same seed gives the nominal task's disturbance record.
    nominal = make("cvip/Isolation-v1")
    nominal.reset(seed=5)
    np.testing.assert_array_equal(nominal.disturbance_record, env.disturbance_record)


def test_reset_options_fix_the_variant_and_unknown_keys_raise(randomised):
    env = randomised
    fixed = {"payload_scale": 1.15, "roving_mass": 0.05, "table": "loose"}
    _, info = env.reset(seed=2, options=fixed)
    assert env.variant == PlantVariant(1.15, 0.05, "loose")
    assert {k: info[k] for k in fixed} == fixed
    np.testing.assert_allclose(payload_mass(env), 2.4 * 1.15)
    assert set(fixed) == set(RANDOMISATION_OPTIONS)
    # Fixing one value leaves the others as drawn for that seed.
    env.reset(seed=2)
    drawn = env.variant
    env.reset(seed=2, options={"table": "tightened"})
    assert env.variant.payload_scale == drawn.payload_scale and env.variant.table == "tightened"
    with pytest.raises(ValueError, match="unknown reset option 'payload'"):
        env.reset(options={"payload": 1.0})
    with pytest.raises(ValueError, match="rigid table cannot be shaken"):
        env.reset(options={"table": "rigid"})
    with pytest.raises(ValueError, match="payload_scale must be finite and > 0"):
        env.reset(options={"payload_scale": -1.0})
    with pytest.raises(ValueError, match="need a randomised task"):
        make("cvip/Isolation-v1").reset(options={"payload_scale": 1.0})
    with pytest.raises(ValueError, match="low <= high"):
        Randomisation(payload_scale=(1.2, 0.8))


def test_randomised_env_pickles_into_the_episode_it_was_in(randomised):
    env = randomised
    env.reset(seed=9, options={"payload_scale": 0.85})
    zero = np.zeros(3, dtype=np.float32)
    first = env.step(zero)[0]
    copy = pickle.loads(pickle.dumps(env))
    assert copy.variant == env.variant and copy.variant.payload_scale == 0.85
    np.testing.assert_allclose(payload_mass(copy), 2.4 * 0.85)
    np.testing.assert_array_equal(copy.step(zero)[0], first)
    assert copy._nominal.roving_position is None  # rebuilt from the nominal plant
