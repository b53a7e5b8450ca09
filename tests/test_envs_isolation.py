"""cvip/Isolation-v0: checker, spaces, determinism, open-loop equivalence, errors, episode end."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs
from cvip_sim.sim.batch_chain import reconstruction_matrix
from cvip_sim.sim.plant import Plant
from envs.isolation import IsolationEnv

SCALE = 0.1  # reward_scale for tests that do not look at the calibration


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant()


def make(plant, **kw) -> IsolationEnv:
    kw.setdefault("duration", 0.2)
    kw.setdefault("reward_scale", SCALE)
    return IsolationEnv(plant=plant, **kw)


def rollout(env: IsolationEnv, seed, steps: int, action=None):
    action = np.zeros(3) if action is None else action
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards, infos = [], []
    for _ in range(steps):
        obs, r, _term, _trunc, info = env.step(action)
        out.append(obs)
        rewards.append(r)
        infos.append(info)
    return np.array(out), np.array(rewards), infos


def test_registered_and_make_works_with_module_prefix():
    assert envs.ENV_ID in gym.registry
    env = gym.make("envs:cvip/Isolation-v0", duration=0.01, reward_scale=SCALE)
    assert isinstance(env.unwrapped, IsolationEnv)
    env.close()


@pytest.mark.slow
def test_make_without_import_in_fresh_process():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('envs:cvip/Isolation-v0', duration=0.01, reward_scale=0.1)\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.shape)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
    )
    assert out.returncode == 0, out.stderr
    assert "IsolationEnv (3,)" in out.stdout


def test_check_env_passes_without_warnings(plant):
    env = make(plant)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert not [str(w.message) for w in caught]


@pytest.mark.parametrize(("observation", "size"), [("piezo", 3), ("piezo_triad", 6), ("full", 36)])
def test_spaces_and_dtypes(plant, observation, size):
    env = make(plant, observation=observation)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    assert env.observation_space.shape == (size,)
    assert env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=1)
    assert obs.shape == (size,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    obs, r, term, trunc, _info = env.step(env.action_space.sample())
    assert obs.shape == (size,) and isinstance(r, float)
    assert isinstance(term, bool) and isinstance(trunc, bool)
    if observation == "piezo_triad":
        assert obs[5] == pytest.approx(9.81, abs=0.05)  # the triad reads gravity on z
    if observation == "full":
        assert np.all(np.abs(obs[6:21]) < 1e-4)  # qpos deviation: micrometres


def test_unknown_observation_raises(plant):
    with pytest.raises(ValueError, match="observation must be one of"):
        make(plant, observation="piezos")


def test_same_seed_same_episode_bit_for_bit_and_seeds_differ(plant):
    env = make(plant)
    a = np.array([0.3, -0.2, 0.1])
    obs1, r1, i1 = rollout(env, 7, 40, a)
    dist1 = env.disturbance_record.copy()
    obs2, r2, i2 = rollout(env, 7, 40, a)
    assert np.array_equal(obs1, obs2) and np.array_equal(r1, r2)
    assert np.array_equal(dist1, env.disturbance_record)
    for x, y in zip(i1, i2, strict=True):
        assert np.array_equal(x["poi_acc"], y["poi_acc"])
        assert np.array_equal(x["piezo_stroke"], y["piezo_stroke"])
    obs3, _r3, _ = rollout(env, 8, 40, a)
    assert not np.allclose(obs1[1:], obs3[1:])
    assert not np.array_equal(dist1, env.disturbance_record)
    # reset() without a seed continues the generator: a new episode.
    obs4, _, _ = rollout(env, None, 40, a)
    assert not np.allclose(obs3[1:], obs4[1:])


def test_zero_action_reproduces_open_loop_plant_run(plant):
    env = make(plant, observation="piezo_triad", dtype=np.float64)  # the physics' own bits
    steps = 150
    obs, _, infos = rollout(env, 11, steps)
    u = np.zeros((steps + 1, 6))
    u[:steps, :3] = env.disturbance_record[:steps]
    rec = plant.run(u, seed=env.noise_seed)
    # Bit for bit: the true accelerations are as sensitive as the stiff implicit step (a
    # 1-ulp change of one coil current moves them by ~4e-9 of their RMS within 0.15 s), so
    # anything but the plant's own arithmetic would show here.
    np.testing.assert_array_equal(obs, rec.y_ref)
    poi = np.array([i["poi_acc"] for i in infos])
    np.testing.assert_array_equal(poi, rec.poi_acc[1:] - rec.poi_acc[0])
    table = np.array([i["table_acc"] for i in infos])
    np.testing.assert_array_equal(table, rec.cold_plate_acc[1:] - rec.cold_plate_acc[0])
    # The disturbance moves the payload in every direction. Each RMS is compared with the
    # largest of its kind (angular, linear): the coils drive the payload's z only through
    # the common part of the three currents, onto the table's piston, now at 803 Hz (4x
    # stiffer): a_z 3.2e-4 m/s^2 = 6.7e-4 of a_x 0.48 (1.4e-3 with the 400 Hz piston). The
    # radially leaning coils do not twist the table, only the scatter does: alpha_z
    # 4.7e-3 rad/s^2 = 4.1e-4 of the tilts' 11.5 (8e-6 with ScatterParams.off(); 4.4 before,
    # with the tangential lean). The tilts and the horizontal pair reach 0.94-1. Those were
    # the 5-200 Hz coil noise's figures; the default 5-60 Hz noise (issue 17) drives the
    # table less and the passive modes ring up over seconds, so in these 0.15 s: a_x/a_y
    # 0.23/0.25 m/s^2, a_z 8.0e-5 (3.2e-4 of them), tilts 8.7e-3 / 7.9e-3 rad/s^2,
    # alpha_z 4.7e-4.
    rms = np.sqrt(np.mean(poi**2, axis=0))
    kind = np.repeat([rms[:3].max(), rms[3:].max()], 3)
    assert np.all(rms > 1e-4 * kind) and np.all(kind > 1e-3), (rms, kind)


def test_info_terms(plant):
    env = make(plant, ctrl_cost_weight=0.5)
    env.reset(seed=2)
    a = np.array([0.5, -1.0, 0.0])
    _, r, _, _, info = env.step(a)
    assert r == pytest.approx(info["reward_poi"] + info["reward_ctrl"])
    assert info["reward_ctrl"] == pytest.approx(-0.5 * 1.25)
    assert info["reward_poi"] == pytest.approx(-info["poi_power"] / SCALE)
    assert info["poi_acc"].shape == (6,) and info["table_acc"].shape == (6,)
    np.testing.assert_allclose(info["piezo_voltage"], a * env.core.voltage_scale)
    assert info["saturation"].tolist() == [False, True, False]
    assert info["piezo_stroke"].shape == (3,)
    assert info["time"] == pytest.approx(1e-3)
    np.testing.assert_array_equal(info["disturbance"], env.disturbance_record[0])


def test_voltage_scale_keeps_the_da_inside_its_range(plant):
    env = make(plant)
    env.reset(seed=0)
    # The worst sequence for the reconstruction filter: full-scale commands with the signs
    # of its pulse response, oldest first, peak at the converter sample of largest gain.
    g = reconstruction_matrix(plant.chain)
    row = g[int(np.argmax(np.abs(g).sum(axis=1)))]
    peak = 0.0
    for sign in np.sign(row[::-1]):
        _, _, term, _, info = env.step(np.full(3, sign))
        peak = max(peak, float(np.max(info["ctrl_peak"][3:])))
        assert not term
    assert 49.9 < peak <= 50.0


def test_bad_actions_raise_clearly(plant):
    env = make(plant)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        env.step(np.array([0.0, 1.5, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4))


def test_clip_actions_clips_and_reports_saturation(plant):
    env = make(plant, clip_actions=True)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([3.0, -2.0, 0.5]))
    np.testing.assert_allclose(info["piezo_voltage"], env.core.voltage_scale * [1.0, -1.0, 0.5])
    assert info["saturation"].tolist() == [True, True, False]


def test_truncation_at_duration(plant):
    env = make(plant, duration=0.03)
    env.reset(seed=0)
    for k in range(30):
        _, _, term, trunc, _ = env.step(np.zeros(3))
        assert not term
        assert trunc == (k == 29)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))


def test_terminates_on_stroke_violation(plant):
    # A margin of -0.99 puts the limit at 1 % of the free stroke: full voltage exceeds it.
    env = make(plant, stroke_margin=-0.99)
    env.reset(seed=0)
    for _ in range(30):
        _, _, term, _trunc, info = env.step(np.ones(3))
        if term:
            break
    assert term and info["stroke_violation"] and not info["diverged"]
    assert np.max(np.abs(info["piezo_stroke"])) > env.core.stroke_limit


def test_terminates_on_divergence():
    env = make(Plant(max_excursion=1e-9))  # a 1 nm runaway bound: the disturbance passes it
    env.reset(seed=0)
    for _ in range(100):
        obs, _, term, _, info = env.step(np.zeros(3))
        if term:
            break
    assert term and info["diverged"]
    assert np.all(np.isfinite(obs))


def test_bad_arguments_raise(plant):
    with pytest.raises(ValueError, match="duration"):
        make(plant, duration=0.0)
    with pytest.raises(ValueError, match="render_mode"):
        make(plant, render_mode="human")
    with pytest.raises(ValueError, match="reward_scale"):
        make(plant, reward_scale=-1.0)
    with pytest.raises(ValueError, match="disturbance"):
        make(plant, disturbance=lambda rng, n, rate: np.zeros((n, 2))).reset(seed=0)
    with pytest.raises(ValueError, match="exceeds"):
        make(plant, disturbance=lambda rng, n, rate: np.full((n, 3), 1.9)).reset(seed=0)


def test_custom_disturbance_is_applied(plant):
    env = make(plant, disturbance=lambda rng, n, rate: np.zeros((n, 3)))
    _obs, rewards, _infos = rollout(env, 0, 20)
    # Nothing drives the platform: what is left is the equilibrium solver's residual.
    assert np.all(np.abs(rewards) < 1e-12)
    assert np.all(env.disturbance_record == 0.0)


@pytest.mark.filterwarnings("ignore:.*DISPLAY environment variable:UserWarning")
@pytest.mark.filterwarnings("ignore:.*GLFW library is not initialized:UserWarning")
def test_render_rgb_array_magnifies_motion(plant, opengl):
    env = make(plant, render_mode="rgb_array", width=64, height=64)
    env.reset(seed=0)
    still = env.render()
    assert still.shape == (64, 64, 3) and still.dtype == np.uint8
    for _ in range(20):
        env.step(np.ones(3))
    moved = env.render()
    assert np.any(still != moved)
    env.close()


@pytest.mark.slow
def test_uncontrolled_platform_scores_about_minus_one(plant):
    # The reward scale is the exact stationary power, so the mean tends to -1; the 5-60 Hz
    # coil noise rings the passive modes (time constant ~1 s), so one short episode's
    # mean scatters (3.5 s: -0.78 .. -1.64 over seeds 0-5): four seeds of 7 s are averaged
    # (measured -1.09; seeds 0-5: -1.04).
    env = IsolationEnv(plant=plant, duration=8.0)
    mean = float(np.mean([np.mean(rollout(env, seed, 8000)[1][1000:]) for seed in range(4)]))
    assert -1.35 < mean < -0.7, mean


def test_default_episode_is_ten_seconds(plant):
    env = IsolationEnv(plant=plant, reward_scale=SCALE)
    env.reset(seed=0)
    assert env.core.max_steps == 10_000
    assert env.disturbance_record.shape == (10_000, 3)
    assert env.core.max_steps == envs.MAX_EPISODE_STEPS  # what the registration says


def test_observation_bounds_are_the_documented_adc_ranges(plant):
    env = make(plant, observation="piezo_triad")
    # ADC range times the anti-alias path's peak gain (Butterworth + analogue: 1.047).
    np.testing.assert_allclose(env.observation_space.high[:3], 13.09, atol=0.05)
    np.testing.assert_allclose(env.observation_space.high[3:], 64.2, atol=0.1)
    assert env.core.voltage_scale == pytest.approx(50.0 / 1.304, rel=1e-3)
