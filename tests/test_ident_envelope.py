"""Periodic envelope detection (thesis 2-1-3): Hilbert FIR, period, truncated DFT."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from ident import envelope as ev

FS = 5000.0
PERIOD = 0.7142857142857143


def _envelope(t: np.ndarray) -> np.ndarray:
    w = 2 * np.pi / PERIOD
    raw = 1 + 0.5 * np.cos(w * t) + 0.25 * np.cos(2 * w * t + 0.8) + 0.12 * np.cos(3 * w * t + 1.9)
    return raw / np.sqrt(np.mean(raw**2))


@pytest.fixture(scope="module")
def noise() -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(50_000) / FS
    rng = np.random.default_rng(0)
    return t, rng.standard_normal((t.size, 3)) * _envelope(t)[:, None]


def test_hilbert_fir_is_type_iii_with_unit_passband():
    h = ev.hilbert_fir(FS, transition=6.0, ripple_db=1.0)
    assert h.size % 2 == 1
    np.testing.assert_allclose(h, -h[::-1], atol=1e-15)
    f, resp = signal.freqz(h, worN=np.array([30.0, 200.0, 1000.0, 2400.0]), fs=FS)
    # Magnitude 1 within the 1 dB ripple; phase -90 deg after removing the delay.
    assert np.all(np.abs(20 * np.log10(np.abs(resp))) < 1.0)
    delay = np.exp(2j * np.pi * f * (h.size // 2) / FS)
    np.testing.assert_allclose(np.angle(resp * delay), -np.pi / 2, atol=1e-6)
    # A narrower transition needs a longer filter.
    assert ev.hilbert_fir(FS, transition=3.0).size > h.size


def test_analytic_signal_of_a_sinusoid_has_its_amplitude():
    t = np.arange(20_000) / FS
    x = 0.3 * np.cos(2 * np.pi * 173.0 * t)
    w = ev.analytic_signal(x[:, None], ev.hilbert_fir(FS))
    mag = np.abs(w[2000:-2000, 0])
    np.testing.assert_allclose(mag, 0.3, rtol=0.02)
    # Group delay compensated: the real part is the signal itself, not a delayed copy.
    np.testing.assert_array_equal(w.real[:, 0], x[: w.shape[0]])


def test_period_from_autocorrelation(noise):
    _, s = noise
    mag = np.abs(ev.analytic_signal(ev.highpass(s, FS), ev.hilbert_fir(FS)))
    cycle = ev.envelope_period(mag, FS)
    assert abs(cycle / FS - PERIOD) / PERIOD < 0.01


def test_detect_envelope_recovers_period_and_shape(noise):
    t, s = noise
    env = ev.detect_envelope(s, FS)
    assert abs(env.period - PERIOD) / PERIOD < 0.01
    assert env.normalised
    est = env(t)
    truth = _envelope(t)
    vaf = 100 * (1 - np.var(est - truth[:, None], axis=0) / np.var(truth))
    assert np.all(vaf > 95), vaf
    # DC plus three harmonics in the truth: the VAF-optimal order keeps at least those
    # and stays far below the 200 tried (the validation VAF is flat beyond the truth).
    assert all(4 <= n <= 60 for n in env.orders), env.orders
    # Unit mean square over one period.
    one = env(np.arange(round(env.period * FS)) / FS)
    np.testing.assert_allclose(np.mean(one**2, axis=0), 1.0, rtol=1e-3)


def test_unnormalised_envelope_carries_the_rayleigh_bias(noise):
    _, s = noise
    raw = ev.detect_envelope(s, FS, normalise=False)
    one = raw(np.arange(round(raw.period * FS)) / FS)
    # |w| of Gaussian noise has mean sigma sqrt(pi/2): mean square pi/2 times the variance.
    np.testing.assert_allclose(np.mean(one**2, axis=0), np.pi / 2, rtol=0.05)


def test_fit_uses_whole_cycles_of_the_end_for_training():
    cycle = 500
    n = 10 * cycle + 123
    tau = np.arange(n)
    mag = 2.0 + np.cos(2 * np.pi * (tau - (n - 7 * cycle)) / cycle)[:, None]
    env = ev.fit_periodic_envelope(mag, cycle, 1000.0, normalise=False)
    np.testing.assert_allclose(env(tau / 1000.0), mag, atol=1e-9)
    assert env.orders == (2,)
    assert env.vaf_validation[0] == pytest.approx(100.0)


def test_evaluate_envelope_is_periodic_for_large_times():
    coef = np.array([[1.0, 0.3 - 0.1j, 0.05j]])
    t = np.array([0.1, 0.1 + 1e4 * 0.7])
    out = ev.evaluate_envelope(coef, 0.7, t)
    assert out[0, 0] == pytest.approx(out[1, 0], abs=1e-9)


def test_vaf():
    y = np.sin(np.linspace(0, 10, 1000))
    assert ev.vaf(y, y)[0] == pytest.approx(100.0)
    assert ev.vaf(y, np.zeros_like(y))[0] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(ev.vaf(y, 0.5 * y), 75.0)
    with pytest.raises(ValueError, match="shape"):
        ev.vaf(y, y[:-1])


def test_bad_input_is_rejected(noise):
    _, s = noise
    with pytest.raises(ValueError, match=r"1\.5 estimated cycles"):
        ev.envelope_period(np.abs(s[:4000]), FS)
    with pytest.raises(ValueError, match="two envelope periods"):
        ev.fit_periodic_envelope(np.abs(s[:5000]), 3571, FS)
    bad = s.copy()
    bad[10, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        ev.detect_envelope(bad, FS)
    with pytest.raises(ValueError, match="antisymmetric"):
        ev.analytic_signal(s, np.ones(5))
    with pytest.raises(ValueError, match="cutoff"):
        ev.highpass(s, FS, cutoff=3000.0)
    with pytest.raises(ValueError, match="no periodic envelope"):
        ev.envelope_period(np.ones((20_000, 1)) + np.linspace(0, 1, 20_000)[:, None], FS)


def test_mean_square_is_that_of_the_envelope_over_one_period():
    env = ev.PeriodicEnvelope(
        coefficients=np.array([[1.0 + 0.5j, 0.4j, 0.1], [0.9, 0.3 - 0.2j, 0.0]]),
        period=0.7,
        orders=(3, 2),
        vaf_validation=(90.0, 90.0),
        normalised=False,
    )
    t = np.linspace(0.0, env.period, 20_001)[:-1]
    np.testing.assert_allclose(env.mean_square, np.mean(env(t) ** 2, axis=0), rtol=1e-12)
    assert ev.mean_square(env.coefficients[0]) == pytest.approx(env.mean_square[0], rel=1e-15)
