"""The reference cold-plate process: spectrum, envelope, stability, minimum phase."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

from cvip_sim.experiments import coldplate as cp

P = cp.DEFAULT_PARAMS


@pytest.fixture(scope="module")
def recording() -> cp.ColdPlateRecording:
    return cp.record(seed=11)


def test_recording_is_10_s_at_20_khz_and_seeded(recording):
    assert recording.acceleration.shape == (200_000, 3)
    assert recording.sample_rate == 20_000.0
    again = cp.record(seed=11)
    np.testing.assert_array_equal(again.acceleration, recording.acceleration)
    other = cp.record(seed=12)
    assert not np.allclose(other.acceleration, recording.acceleration)
    assert not recording.acceleration.flags.writeable


def test_amplitude_assumption(recording):
    # Documented assumption: 1e-3 .. 1e-2 m/s^2 RMS per axis, 1e-4-ish below 100 Hz.
    acc = signal.detrend(recording.acceleration, axis=0)
    rms = acc.std(axis=0)
    assert np.all((rms > 1e-3) & (rms < 1e-2)), rms
    sos = signal.butter(4, 100, fs=P.sample_rate, output="sos")
    lf = signal.sosfiltfilt(sos, acc, axis=0).std(axis=0)
    assert np.all((lf > 5e-5) & (lf < 1e-3)), lf


def test_offset_and_drift_are_in_the_recording_not_the_process(recording):
    t = recording.t
    fit = np.polynomial.polynomial.polyfit(t, recording.acceleration, 1)
    np.testing.assert_allclose(fit[0], P.offset, atol=2e-4)
    np.testing.assert_allclose(fit[1], P.drift_rate, atol=5e-5)


def test_welch_of_long_simulation_matches_true_psd():
    x = cp.simulate(P, 60 * 20_000, seed=5)
    f, p = signal.welch(x, fs=P.sample_rate, nperseg=20_000, axis=0)  # 1 Hz bins, 119 avg
    truth = cp.true_psd(f, P)
    for lo, hi in ((8, 20), (20, 60), (60, 200), (200, 600), (600, 2000), (2000, 9000)):
        sel = (f >= lo) & (f < hi)
        err = 10 * np.log10(p[sel].mean(axis=0) / truth[sel].mean(axis=0))
        assert np.all(np.abs(err) < 0.5), (lo, hi, err)


def test_spectral_shape_of_figure_2_3():
    f = np.linspace(10, 2500, 5000)  # the band the noise model must reproduce
    psd = cp.true_psd(f, P)
    mid = (f > 40) & (f < 200)
    for axis in range(3):
        minimum_at = f[np.argmin(psd[:, axis])]
        assert 40 <= minimum_at <= 200, minimum_at
        assert psd[f < 40, axis].max() > 10 * psd[mid, axis].min()
        # Much more power at high frequencies, with resonances into the kHz range.
        assert psd[f > 300, axis].max() > 100 * psd[mid, axis].max()
        assert f[np.argmax(psd[:, axis])] > 400


def test_cross_axis_correlation_is_present():
    f = np.linspace(5, 2500, 2000)
    csd = cp.true_csd(f, P)
    coherence = np.abs(csd[:, 0, 2]) ** 2 / (csd[:, 0, 0].real * csd[:, 2, 2].real)
    assert coherence.max() > 0.3
    assert np.all(coherence <= 1 + 1e-12)
    np.testing.assert_allclose(csd, np.conj(np.swapaxes(csd, 1, 2)), rtol=1e-12, atol=0)


def test_shaping_filter_is_stable_and_minimum_phase():
    g = cp.shaping_filter(P)
    assert g.dt == 1 / P.sample_rate
    assert g.input_labels == ["e1", "e2", "e3"] and g.output_labels == list(cp.AXES)
    a, b, c, d = cp.shaping_matrices(P)
    assert np.max(np.abs(np.linalg.eigvals(a))) < 1
    zeros = np.linalg.eigvals(a - b @ np.linalg.solve(d, c))
    assert np.max(np.abs(zeros)) < 1


def test_minimum_phase_holds_for_other_parameters():
    rng = np.random.default_rng(3)
    for _ in range(5):
        params = dataclasses.replace(
            P,
            mode_gains=tuple(rng.uniform(0, 2e-2, len(P.mode_freqs))),
            mode_shapes=tuple(tuple(v) for v in rng.standard_normal((len(P.mode_freqs), 3))),
        )
        a, b, c, d = cp.shaping_matrices(params)
        assert np.max(np.abs(np.linalg.eigvals(a - b @ np.linalg.solve(d, c)))) < 1


def test_frequency_response_matches_state_space():
    f = np.array([3.0, 11.0, 100.0, 840.0, 4200.0])
    z = np.exp(2j * np.pi * f / P.sample_rate)
    a, b, c, d = cp.shaping_matrices(P)
    eye = np.eye(a.shape[0])
    ss = np.stack([c @ np.linalg.solve(zk * eye - a, b) + d for zk in z])
    np.testing.assert_allclose(cp.frequency_response(f, P), ss, rtol=1e-8, atol=1e-12)


def test_resonances_sit_at_their_frequency_with_their_gain():
    # Single mode, no shelf influence at the peak: |b_k| = 1 exactly at f_k (prewarped).
    params = dataclasses.replace(
        P,
        mode_freqs=(840.0,),
        mode_damping=(0.02,),
        mode_gains=(1e-2,),
        mode_shapes=((1.0, 0.0, 0.0),),
        floor_gain=(1e-9, 1e-9, 1e-9),
        shelf_zero_hz=(9000.0,) * 3,
        shelf_pole_hz=(9000.0,) * 3,
    )
    f = np.linspace(800, 880, 8001)
    mag = np.abs(cp.frequency_response(f, params)[:, 0, 0])
    assert abs(f[np.argmax(mag)] - 840.0) < 0.02
    assert mag.max() == pytest.approx(1e-2, rel=1e-4)


def test_lfilter_simulation_equals_state_space():
    params = dataclasses.replace(P, duration=0.1)
    y = cp.simulate(params, 2000, seed=4)
    # Reproduce the same input and run the assembled state space.
    burn = cp._burn_in_samples(params)
    rng = np.random.default_rng(4)
    t = np.arange(-burn, 2000) / params.sample_rate
    u = rng.standard_normal((t.size, 3)) * cp.true_envelope(t, params)[:, None]
    a, b, c, d = cp.shaping_matrices(params)
    _, ys, _ = signal.dlsim((a, b, c, d, 1 / params.sample_rate), u[-(burn + 2000) :])
    np.testing.assert_allclose(y, ys[burn:], rtol=1e-7, atol=1e-12 * np.abs(ys).max())


def test_true_envelope_has_unit_mean_square_and_is_positive():
    t = np.arange(0, P.envelope_period, 1e-4)
    env = cp.true_envelope(t, P)
    assert np.all(env > 0)
    assert np.mean(env**2) == pytest.approx(1.0, rel=1e-3)
    # Peaks well above the mean: the reason the thesis models the envelope (2-1-3).
    assert env.max() > 1.5 * np.sqrt(np.mean(env**2))
    np.testing.assert_allclose(cp.true_envelope(t + P.envelope_period, P), env, atol=1e-9)


def test_recording_follows_the_envelope(recording):
    acc = signal.detrend(recording.acceleration, axis=0)
    # Short-time power in phase bins of the pulse-tube cycle tracks env^2.
    phase = np.mod(recording.t, P.envelope_period) / P.envelope_period
    bins = np.minimum((phase * 10).astype(int), 9)
    power = np.array([np.mean(acc[bins == k] ** 2) for k in range(10)])
    env2 = np.array([np.mean(cp.true_envelope(recording.t[bins == k], P) ** 2) for k in range(10)])
    assert np.corrcoef(power, env2)[0, 1] > 0.95


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"sample_rate": -1.0}, "sample_rate"),
        ({"mode_damping": (0.1,)}, "mode_damping"),
        ({"mode_freqs": (11.0, 16.0, 27.0, 430.0, 840.0, 1320.0, 1750.0, 12000.0)}, "mode_freqs"),
        ({"floor_correlation": ((1, 2, 0), (2, 1, 0), (0, 0, 1))}, "positive definite"),
        ({"envelope_harmonics": (0.6, 0.5, 0.0, 0.0)}, "sum to less than 1"),
        ({"pulse_tube_hz": 0.0}, "pulse_tube_hz"),
    ],
)
def test_bad_parameters_are_rejected(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(P, **change)


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="f must lie"):
        cp.true_psd([-1.0], P)
    with pytest.raises(ValueError, match="f must lie"):
        cp.true_psd([np.nan], P)
    with pytest.raises(TypeError, match="seed"):
        cp.record(P, seed=1.5)
    with pytest.raises(ValueError, match="n_samples"):
        cp.simulate(P, 0, seed=1)
