"""envs.policy.StateSpacePolicy: the same controller in the env loop and in a Plant.step loop."""

from __future__ import annotations

import control
import numpy as np
import pytest

from cvip_sim.sim.plant import Plant
from envs.isolation import IsolationEnv
from envs.policy import StateSpacePolicy


def leaky_force_feedback(gain: float = -50.0) -> control.StateSpace:
    """Integral force feedback with a leak, one loop per stack (piezo_i -> pz_i)."""
    eye = np.eye(3)
    return control.ss(0.99 * eye, eye, gain * eye, np.zeros((3, 3)), 1e-3)


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant()


def test_env_loop_and_plant_step_loop_give_the_same_poi_rms(plant):
    # float64 observations: the plant loop reads the physics' own bits (float32 rounds
    # the readings by 6e-8 relative, which the closed loop carries to 1.5e-8 in the RMS).
    env = IsolationEnv(plant=plant, duration=0.2, reward_scale=0.1, dtype=np.float64)
    scale = env.core.voltage_scale
    steps = 200
    policy = StateSpacePolicy(leaky_force_feedback(), voltage_scale=scale, dt=env.dt)
    obs, _ = env.reset(seed=5)
    policy.reset()
    poi_env, volts = [], []
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(policy(obs))
        poi_env.append(info["poi_acc"])
        volts.append(info["piezo_voltage"])
    assert trunc and not term

    # The same controller closed directly around Plant.step, same disturbance and seed.
    direct = StateSpacePolicy(leaky_force_feedback(), voltage_scale=scale, dt=env.dt)
    sample = plant.reset(seed=env.noise_seed)
    poi_eq = sample.poi_acc.copy()
    poi_plant = []
    for k in range(steps):
        u = np.concatenate([env.disturbance_record[k], direct.voltage(sample.y_ref)])
        sample = plant.step(u)
        poi_plant.append(sample.poi_acc - poi_eq)
    rms_env = np.sqrt(np.mean(np.square(poi_env), axis=0))
    rms_plant = np.sqrt(np.mean(np.square(poi_plant), axis=0))
    np.testing.assert_allclose(rms_env, rms_plant, rtol=1e-9)
    assert np.sqrt(np.mean(np.square(volts))) > 0.1  # the controller does act


def test_feedback_changes_the_payload_motion(plant):
    env = IsolationEnv(plant=plant, duration=0.2, reward_scale=0.1)
    results = []
    for gain in (0.0, -50.0):
        policy = StateSpacePolicy(leaky_force_feedback(gain), voltage_scale=env.core.voltage_scale)
        obs, _ = env.reset(seed=1)
        policy.reset()
        total = 0.0
        for _ in range(200):
            obs, r, *_ = env.step(policy(obs))
            total += r
        results.append(total)
    assert results[0] != results[1]


def test_rejects_bad_controllers():
    eye = np.eye(3)
    with pytest.raises(TypeError, match="StateSpace"):
        StateSpacePolicy(eye, voltage_scale=40.0)
    with pytest.raises(ValueError, match="discrete"):
        StateSpacePolicy(control.ss(-eye, eye, eye, 0 * eye), voltage_scale=40.0)
    with pytest.raises(ValueError, match="dt"):
        StateSpacePolicy(control.ss(0.5 * eye, eye, eye, 0 * eye, 1e-4), voltage_scale=40.0)
    with pytest.raises(ValueError, match="3 piezo"):
        StateSpacePolicy(control.ss(0.5, 1.0, 1.0, 0.0, 1e-3), voltage_scale=40.0)
    with pytest.raises(ValueError, match="voltage_scale"):
        StateSpacePolicy(control.ss(0.5 * eye, eye, eye, 0 * eye, 1e-3), voltage_scale=0.0)


def test_saturation_raises_or_clips():
    eye = np.eye(3)
    k = control.ss(np.zeros((1, 1)), np.zeros((1, 3)), np.zeros((3, 1)), 1e3 * eye, 1e-3)
    policy = StateSpacePolicy(k, voltage_scale=40.0)
    with pytest.raises(ValueError, match="beyond"):
        policy(np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="finite"):
        policy(np.array([np.nan, 0.0, 0.0]))
    clipped = StateSpacePolicy(k, voltage_scale=40.0, clip=True)
    np.testing.assert_array_equal(clipped(np.array([1.0, -1.0, 0.0])), [1.0, -1.0, 0.0])


def test_env_loop_and_closed_loop_runner_agree(plant):
    from cvip_sim.control import closed_loop

    eye = np.eye(3)
    k = control.ss(
        0.99 * eye,
        eye,
        -50.0 * eye,
        0 * eye,
        1e-3,
        inputs=["piezo_1", "piezo_2", "piezo_3"],
        outputs=["pz_1", "pz_2", "pz_3"],
    )
    env = IsolationEnv(plant=plant, duration=0.3, reward_scale=0.1)
    policy = StateSpacePolicy(k, voltage_scale=env.core.voltage_scale)
    obs, _ = env.reset(seed=5)
    poi = []
    for _ in range(300):
        obs, _, _, _, info = env.step(policy(obs))
        poi.append(info["poi_acc"])
    dist = closed_loop.Disturbance(vc=env.disturbance_record, sample_rate=1000.0, kind="env")
    rec = closed_loop.run_closed_loop(plant, k, dist, seed=env.noise_seed)
    ref = rec.poi_acc[1:] - rec.poi_acc[0]  # t_1 .. t_299, as the env's info
    ours = np.array(poi)[: ref.shape[0]]

    def rms(z):  # the runner's objective RMS: root of the summed mean squares, a_x..a_z
        z = z[:, 3:] - z[:, 3:].mean(axis=0)
        return np.sqrt(np.sum(np.mean(z**2, axis=0)))

    assert rms(ours) == pytest.approx(rms(ref), rel=1e-9)
    # Per component the env's action normalisation (volts / scale * scale) changes the
    # last bit of some commands, which the stiff plant turns into ~3e-8 of the a_z RMS.
    per = np.sqrt(np.mean(ours**2, axis=0))
    np.testing.assert_allclose(per, np.sqrt(np.mean(ref**2, axis=0)), rtol=1e-6)
