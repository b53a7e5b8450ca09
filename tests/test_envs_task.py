"""envs.disturbances and envs.task: disturbances, the weighting J and the reward scale."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy import signal

import envs.task
from cvip_sim.control.design import OBJECTIVE
from cvip_sim.control.weighting import band_weighting
from cvip_sim.experiments import coldplate
from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import SignalChainConfig
from envs.disturbances import ShakerFeedforward, VoiceCoilNoise
from envs.isolation import IsolationEnv
from envs.task import (
    POI_NAMES,
    JFilter,
    measured_power,
    poi_weighting,
    stationary_power,
)


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant()


def lowpass_feedforward(gain: float = 0.2) -> control.StateSpace:
    """A stand-in C_vc: first-order 50 Hz low-pass per coil, ``gain`` A per unit noise."""
    pole = math.exp(-2 * math.pi * 50 * 1e-3)
    eye = np.eye(3)
    return control.ss(pole * eye, eye, gain * (1 - pole) * eye, 0 * eye, 1e-3)


def test_voice_coil_noise_rms_correlation_and_limit():
    noise = VoiceCoilNoise(rms=0.2, correlation=0.6)
    x = noise(np.random.default_rng(0), 60_000, 1000.0)[5000:]
    np.testing.assert_allclose(x.std(axis=0), 0.2, rtol=0.05)
    corr = np.corrcoef(x.T)[0, 1:]
    np.testing.assert_allclose(corr, 0.6, atol=0.05)
    clipped = VoiceCoilNoise(rms=0.2, limit=0.1)(np.random.default_rng(0), 1000, 1000.0)
    assert np.max(np.abs(clipped)) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="Nyquist"):
        VoiceCoilNoise(band=(5.0, 600.0))(np.random.default_rng(0), 10, 1000.0)
    with pytest.raises(ValueError, match="correlation"):
        VoiceCoilNoise(correlation=1.0)


def test_voice_coil_shaping_matches_the_generator():
    noise = VoiceCoilNoise(correlation=0.3)
    a, b, c, d = noise.shaping(1000.0)
    white = np.random.default_rng(1).standard_normal((3000, 4))
    _, ss_out, _ = signal.dlsim((a, b, c, d, 1e-3), white)
    direct = noise(np.random.default_rng(1), 3000, 1000.0)
    np.testing.assert_allclose(ss_out, direct, atol=1e-9 * np.max(np.abs(direct)))


def test_poi_weighting_shape():
    j = poi_weighting(1e-3)
    assert j.ninputs == 6 and j.noutputs == 6 and j.dt == 1e-3
    f = np.array([1.0, 20.0, 400.0])
    mag = np.abs(j(np.exp(2j * np.pi * f * 1e-3)))[3, 3]
    assert mag[1] == pytest.approx(1.0, abs=0.01)  # peak at sqrt(10 * 40) Hz
    assert mag[0] < 0.1 and mag[2] < 0.1
    ang = np.abs(j(np.exp(2j * np.pi * 20.0 * 1e-3)))[0, 0]
    assert ang == pytest.approx(0.1, rel=0.01)  # the 0.1 m lever arm
    with pytest.raises(ValueError, match="Nyquist"):
        poi_weighting(1e-3, high_hz=600.0)
    with pytest.raises(ValueError, match="lever_arm"):
        poi_weighting(1e-3, lever_arm=0.0)


def test_poi_weighting_is_the_designs_band_weighting_times_the_lever_arm():
    j = poi_weighting(1e-3, low_hz=8.0, floor=0.02, lever_arm=0.25)
    ref = band_weighting(list(POI_NAMES), 1e-3, low_hz=8.0, floor=0.02)
    z = np.exp(2j * np.pi * np.array([0.5, 8.0, 16.0, 30.0, 200.0, 499.0]) * 1e-3)
    scale = np.array([0.25] * 3 + [1.0] * 3)
    np.testing.assert_allclose(j(z), ref(z) * scale[None, :, None], rtol=1e-12, atol=1e-15)
    assert list(j.input_labels) == list(POI_NAMES)
    assert list(j.output_labels) == [f"J:{n}" for n in POI_NAMES]
    assert not hasattr(envs.task, "band_weighting")  # one definition, in cvip_sim.control


def test_j_filter_streams_like_a_record_filter():
    j = JFilter(poi_weighting(1e-3), 1e-3, n=2)
    a = np.random.default_rng(2).standard_normal((200, 6))
    streamed = np.array([j(np.stack([row, 2 * row]))[0] for row in a])
    np.testing.assert_allclose(streamed, j.filter(a), atol=1e-12)
    with pytest.raises(ValueError, match="dt"):
        JFilter(poi_weighting(1e-4), 1e-3)
    with pytest.raises(ValueError, match="POI components"):
        JFilter(band_weighting(["poi_a_x", "table_a_x"], 1e-3), 1e-3)


def test_shaker_feedforward_is_the_filtered_enveloped_noise():
    ff = lowpass_feedforward()
    gen = ShakerFeedforward(ff, burn_in=0.5)
    got = gen(np.random.default_rng(3), 1000, 1000.0)
    s = np.random.default_rng(3).standard_normal((1500, 3))
    s *= coldplate.true_envelope((np.arange(1500) - 500) / 1000.0)[:, None]
    _, want, _ = signal.dlsim((ff.A, ff.B, ff.C, ff.D, 1e-3), s)
    np.testing.assert_allclose(got, want[500:], rtol=1e-12, atol=1e-15)
    plain = ShakerFeedforward(ff, envelope=False, burn_in=0.0)(np.random.default_rng(3), 100, 1e3)
    _, want, _ = signal.dlsim(
        (ff.A, ff.B, ff.C, ff.D, 1e-3), np.random.default_rng(3).standard_normal((100, 3))
    )
    np.testing.assert_allclose(plain, want, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="dt"):
        ShakerFeedforward(ff).shaping(10_000.0)
    with pytest.raises(ValueError, match="3 coil"):
        ShakerFeedforward(control.ss(0.5, 1.0, 1.0, 0.0, 1e-3))
    with pytest.raises(TypeError, match="StateSpace"):
        ShakerFeedforward(np.eye(3))


def test_env_runs_on_the_shaker_feedforward(plant):
    env = IsolationEnv(
        plant=plant, disturbance=ShakerFeedforward(lowpass_feedforward()), duration=0.05
    )
    expected = stationary_power(plant, env.core.disturbance.shaping(1000.0), env.core.weighting)
    assert env.reward_scale == pytest.approx(expected)  # the exact scale, not a run
    env.reset(seed=0)
    for _ in range(50):
        _, r, term, _, _ = env.step(np.zeros(3))
        assert not term and r <= 0.0


def test_env_takes_the_runners_weighting_on_the_linear_poi(plant):
    """The runner's J (band weighting on poi_a_x..z) scores the env as it scores a run."""
    j = band_weighting([f"poi_{c}" for c in OBJECTIVE], 1e-3)
    env = IsolationEnv(plant=plant, weighting=j, duration=0.2)
    exact = stationary_power(plant, env.core.disturbance.shaping(1000.0), j)
    assert env.reward_scale == pytest.approx(exact, rel=1e-12)
    env.reset(seed=4)
    poi, reward = [], []
    for _ in range(200):
        _, r, _, _, info = env.step(np.zeros(3))
        poi.append(info["poi_acc"])
        reward.append(r)
    _, e, _ = signal.dlsim((j.A, j.B, j.C, j.D, 1e-3), np.array(poi)[:, 3:])
    want = -np.sum(e**2, axis=1) / env.reward_scale
    np.testing.assert_allclose(reward, want, rtol=1e-9, atol=1e-12 * np.max(np.abs(want)))
    # Only the linear components count: an angular-only J scores the same run differently.
    angular = IsolationEnv(
        plant=plant, weighting=band_weighting(["poi_alpha_x"], 1e-3), duration=0.2
    )
    assert angular.reward_scale != pytest.approx(env.reward_scale, rel=0.1)


@pytest.mark.slow
@pytest.mark.parametrize("design", ["fir", "butterworth"])
def test_stationary_power_matches_a_long_open_loop_run(plant, design):
    if design == "butterworth":  # the lifted model on the IIR reconstruction's G
        plant = Plant(chain=SignalChainConfig.butterworth())
    j = poi_weighting(1e-3)
    noise = VoiceCoilNoise()
    exact = stationary_power(plant, noise.shaping(1000.0), j)
    runs = [measured_power(plant, noise, j, duration=4.0, seed=s) for s in (0, 1)]
    assert np.mean(runs) == pytest.approx(exact, rel=0.2)
