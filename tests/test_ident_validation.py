"""ident.validation: NRMSE fit, frequency response and its comparison, moved poles."""

import numpy as np
import pytest
from ident_systems import random_stable

from ident.shift import stabilize
from ident.simulate import vaf
from ident.validation import (
    compare_frequency_response,
    fit_percent,
    frequency_response,
    moved_poles,
    moved_poles_message,
    value_table,
)


def test_fit_percent_matches_its_definition_and_vaf():
    rng = np.random.default_rng(0)
    y = rng.standard_normal((500, 3)) + 5.0  # a mean that the fit must not count
    err = 0.1 * rng.standard_normal((500, 3))
    err -= err.mean(axis=0)
    y_est = y - err
    want = 100 * (1 - np.linalg.norm(err, axis=0) / np.linalg.norm(y - y.mean(0), axis=0))
    np.testing.assert_allclose(fit_percent(y, y_est), want)
    # For a zero-mean error, fit = 100 (1 - sqrt(1 - VAF / 100)).
    np.testing.assert_allclose(fit_percent(y, y_est), 100 * (1 - np.sqrt(1 - vaf(y, y_est) / 100)))
    np.testing.assert_allclose(fit_percent(y, y), 100.0)
    np.testing.assert_allclose(
        fit_percent(y, np.broadcast_to(y.mean(0), y.shape)), 0.0, atol=1e-12
    )
    # Unlike VAF, an offset counts, and a model worse than the mean is negative.
    assert fit_percent(y, y + 2.0)[0] < 0 < vaf(y, y + 2.0)[0]
    with pytest.raises(ValueError, match="constant"):
        fit_percent(np.ones((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="finite"):
        fit_percent(y, np.full_like(y, np.nan))
    with pytest.raises(ValueError, match="shape"):
        fit_percent(y, y[:, :2])


def test_frequency_response_matches_the_transfer_function():
    rng = np.random.default_rng(1)
    a, b, c, d = random_stable(4, 2, 3, rng)
    f = np.array([0.0, 12.5, 100.0, 499.0])
    g = frequency_response(a, b, c, d, f, 1e-3)
    for k, fk in enumerate(f):
        z = np.exp(2j * np.pi * fk * 1e-3)
        np.testing.assert_allclose(g[k], c @ np.linalg.inv(z * np.eye(4) - a) @ b + d)
    gc = frequency_response(
        -np.eye(1), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), [1.0], 0.0
    )
    np.testing.assert_allclose(gc[0, 0, 0], 1 / (2j * np.pi + 1))
    with pytest.raises(ValueError, match="Nyquist"):
        frequency_response(a, b, c, d, [600.0], 1e-3)


def test_comparison_measures_gain_phase_and_delay():
    rng = np.random.default_rng(2)
    a, b, c, d = random_stable(4, 2, 3, rng)
    same = compare_frequency_response((a, b, c, d), (a, b, c, d), dt=1e-3, band=(5, 400))
    np.testing.assert_allclose(same.relative_error, 0, atol=1e-12)
    np.testing.assert_allclose(same.magnitude_error_db, 0, atol=1e-9)
    double = compare_frequency_response((a, 2 * b, c, 2 * d), (a, b, c, d), dt=1e-3, band=(5, 400))
    np.testing.assert_allclose(double.magnitude_error_db, 20 * np.log10(2))
    np.testing.assert_allclose(double.output_magnitude_error_db, 20 * np.log10(2))
    np.testing.assert_allclose(double.phase_error_deg, 0, atol=1e-9)
    np.testing.assert_allclose(double.relative_error, 1.0)
    # The true model carries a 2-sample delay that the identification data had removed.
    # y(k) = G u(k - 2): u runs through a 2-sample delay line (states 0:4), then G.
    n = a.shape[0]
    ad = np.zeros((4, 4))
    ad[2:, :2] = np.eye(2)
    late = np.hstack([np.zeros((2, 2)), np.eye(2)])  # picks u(k - 2) from the line
    big_a = np.block([[ad, np.zeros((4, n))], [b @ late, a]])
    big_b = np.vstack([np.eye(2), np.zeros((2 + n, 2))])
    big_c = np.hstack([d @ late, c])
    delayed = (big_a, big_b, big_c, np.zeros((3, 2)))
    raw = compare_frequency_response((a, b, c, d), delayed, dt=1e-3, band=(5, 400))
    assert raw.output_phase_error_deg.min() > 10
    fixed = compare_frequency_response((a, b, c, d), delayed, dt=1e-3, band=(5, 400), delay=2)
    np.testing.assert_allclose(fixed.relative_error, 0, atol=1e-9)
    with pytest.raises(ValueError, match="band"):
        compare_frequency_response((a, b, c, d), (a, b, c, d), dt=1e-3, band=(5, 600))
    with pytest.raises(ValueError, match="outputs"):
        compare_frequency_response((a, b, c[:2], d[:2]), (a, b, c, d), dt=1e-3, band=(5, 400))


def test_moved_poles_lists_what_the_stabilisation_changed():
    th = 2 * np.pi * 50e-3  # 50 Hz at 1 kHz
    rot = 1.01 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    a = np.block([[rot, np.zeros((2, 1))], [np.zeros((1, 2)), np.array([[0.5]])]])
    moved = moved_poles(a, stabilize(a), 1e-3)
    assert len(moved) == 1  # the conjugate pair once, the stable pole not at all
    zb, za, hz = moved[0]
    assert abs(zb) == pytest.approx(1.01) and abs(za) == pytest.approx(1 - 1e-8)
    assert hz == pytest.approx(50.0)
    assert "50 Hz: |z| 1.01 -> 1" in moved_poles_message(a, stabilize(a), 1e-3)
    assert moved_poles(a, a, 1e-3) == []


def test_value_table_prints_units_and_missing_figures():
    text = value_table(np.array([[1.25, np.nan]]), ["acc_1_x"], [2, 3], unit=" dB", decimals=1)
    assert "1.2 dB" in text and "n/a" in text and "nan" not in text
