"""Record-based metrics: RMS, PSD, reductions, weighting, H1 transmissibility, actuators."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import signal

from cvip_sim.control.metrics import signals, transmissibility

FS = 1000.0


def test_rms_removes_the_mean_unless_told_not_to():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((20_000, 2)) * [1.0, 3.0] + [9.81, -2.0]
    np.testing.assert_allclose(signals.rms(x), x.std(axis=0))
    np.testing.assert_allclose(signals.rms(x, detrend=False), np.sqrt(np.mean(x**2, axis=0)))
    with pytest.raises(ValueError, match="NaN"):
        signals.rms(np.array([1.0, np.nan, 2.0]))
    with pytest.raises(ValueError, match="shape"):
        signals.rms(np.zeros((3, 2, 2)))


def test_psd_of_white_noise_has_the_one_sided_level():
    rng = np.random.default_rng(1)
    sigma = 0.3
    x = sigma * rng.standard_normal((200_000, 1))
    f, p = signals.psd(x, FS, nperseg=512)
    assert p.shape == (f.size, 1)
    # One-sided density of white noise: 2 sigma^2 / fs.
    assert np.median(p[5:-5, 0]) == pytest.approx(2 * sigma**2 / FS, rel=0.03)


def test_reduction_db_is_positive_for_an_improvement_and_checks_input():
    np.testing.assert_allclose(signals.reduction_db([1.0, 2.0], [0.1, 2.0]), [20.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        signals.reduction_db([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="positive"):
        signals.reduction_db([1.0], [0.0])


def test_weighted_signal_matches_lfilter_and_refuses_a_wrong_rate():
    b, a = signal.butter(2, [10, 40], btype="bandpass", fs=FS)
    j = control.ss(control.tf(b, a, 1 / FS))
    rng = np.random.default_rng(2)
    z = rng.standard_normal((3000, 1))
    e = signals.weighted_signal(j, z, FS)
    np.testing.assert_allclose(e[:, 0], signal.lfilter(b, a, z[:, 0]), atol=1e-9)
    with pytest.raises(ValueError, match="dt"):
        signals.weighted_signal(j, z, 2 * FS)
    with pytest.raises(ValueError, match="columns"):
        signals.weighted_signal(j, np.zeros((100, 2)), FS)


def _fir_mimo(x: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """y_i = sum_j taps[i, j] * x_j (FIR per pair)."""
    ny, nx, _ = taps.shape
    y = np.zeros((x.shape[0], ny))
    for i in range(ny):
        for j in range(nx):
            y[:, i] += signal.lfilter(taps[i, j], [1.0], x[:, j])
    return y


def _fir_response(taps: np.ndarray, f: np.ndarray) -> np.ndarray:
    k = np.arange(taps.shape[-1])
    phase = np.exp(-2j * np.pi * np.outer(f / FS, k))  # (F, L)
    return np.einsum("fl,ijl->fij", phase, taps)


def test_h1_recovers_a_mimo_response_despite_output_noise():
    rng = np.random.default_rng(3)
    taps = rng.standard_normal((2, 3, 6))
    x = rng.standard_normal((60_000, 3))
    y = _fir_mimo(x, taps) + 0.3 * rng.standard_normal((60_000, 2))
    t = transmissibility.transmissibility_h1(x, y, FS, nperseg=256)
    truth = _fir_response(taps, t.freqs)
    assert np.all(t.rank == 3)
    err = np.abs(t.h - truth) / np.abs(truth).max()
    assert np.median(err) < 0.03
    assert np.all(t.coherence[5:-5] > 0.8)


def test_h1_with_fewer_sources_than_inputs_is_exact_on_the_excited_subspace():
    rng = np.random.default_rng(4)
    # Three independent sources drive six input channels through a fixed mixing matrix:
    # S_xx has rank 3, like three voice coils moving a 6-DOF pedestal.
    mix = rng.standard_normal((6, 3))
    s = rng.standard_normal((40_000, 3))
    x = s @ mix.T
    taps = rng.standard_normal((2, 6, 4))
    y = _fir_mimo(x, taps)
    t = transmissibility.transmissibility_h1(x, y, FS, nperseg=256)
    assert np.all(t.rank == 3)
    assert np.all(t.input_singular_values[:, 3] < 1e-8 * t.input_singular_values[:, 0])
    truth = _fir_response(taps, t.freqs)
    # What the data determine: the response to input directions that occurred (up to
    # the Welch leakage of an FIR response, about taps / nperseg).
    err = np.abs(t.h @ mix - truth @ mix) / np.abs(truth @ mix).max()
    assert np.median(err) < 0.01
    # Without truncation the rank-deficient S_xx would give garbage of any size.
    assert np.abs(t.h).max() < 10 * np.abs(truth).max()


def test_h1_rejects_bad_records():
    x = np.zeros((1000, 2))
    with pytest.raises(ValueError, match="same length"):
        transmissibility.transmissibility_h1(x, np.zeros((999, 1)), FS)
    with pytest.raises(ValueError, match="two segments"):
        transmissibility.transmissibility_h1(x, np.zeros((1000, 1)), FS, nperseg=1024)
    with pytest.raises(ValueError, match="rcond"):
        transmissibility.transmissibility_h1(x, np.zeros((1000, 1)), FS, nperseg=128, rcond=0.0)


def test_band_peak_and_actuator_usage():
    f = np.linspace(0, 100, 101)
    mag = np.ones_like(f)
    mag[16] = 10.0
    mag[80] = 100.0
    assert signals.band_peak_db(f, mag, (5, 22)) == (pytest.approx(20.0), 16.0)
    with pytest.raises(ValueError, match="band"):
        signals.band_peak_db(f, mag, (200, 300))
    u = np.array([[0.0, 45.0], [3.0, -45.0], [-4.0, 10.0], [0.0, 0.0]])
    usage = signals.actuator_usage(u, [-45.0, -45.0], [45.0, 45.0])
    np.testing.assert_allclose(usage.saturated_fraction, [0.0, 0.5])
    np.testing.assert_allclose(usage.peak, [4.0, 45.0])
    np.testing.assert_allclose(usage.rms, np.sqrt(np.mean(u**2, axis=0)))
    np.testing.assert_allclose(usage.range_fraction, [4 / 45, 1.0])
    with pytest.raises(ValueError, match="low < high"):
        signals.actuator_usage(u, [1.0, 1.0], [1.0, 2.0])


def test_h1_does_not_depend_on_the_units_of_rank_deficient_inputs():
    rng = np.random.default_rng(5)
    mix = rng.standard_normal((4, 2))
    x = rng.standard_normal((20_000, 2)) @ mix.T
    y = x @ rng.standard_normal((1, 4)).T + 0.01 * rng.standard_normal((20_000, 1))
    units = np.array([1.0, 1e3, 1e-3, 10.0])  # e.g. one channel in mm/s^2, one in km/s^2
    t1 = transmissibility.transmissibility_h1(x, y, FS, nperseg=256)
    t2 = transmissibility.transmissibility_h1(x * units, y, FS, nperseg=256)
    # The same physical response, expressed per new unit.
    np.testing.assert_allclose(t2.h * units, t1.h, rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="constant"):
        transmissibility.transmissibility_h1(np.column_stack([x[:, 0], np.zeros(20_000)]), y, FS)
