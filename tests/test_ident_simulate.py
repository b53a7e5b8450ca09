"""``ident.simulate``: the VAF of Listing B.13, on signals whose VAF is known exactly."""

from __future__ import annotations

import numpy as np
import pytest
from ident_reference import estimate_x0_loop, lsim_loop
from ident_systems import random_stable

from ident.simulate import estimate_x0, lsim, vaf

#: Whole periods of two orthogonal tones: sample means and cross terms vanish exactly.
N = 1000
_T = np.arange(N) / N
SIN = np.sin(2 * np.pi * 5 * _T)
COS = np.cos(2 * np.pi * 7 * _T)


def test_vaf_is_one_minus_the_error_variance_over_the_output_variance():
    # y_est = y + e with e orthogonal to y: var(y - y_est) / var(y) = var(e) / var(y), so
    # VAF = 75 % for var(e) = var(y) / 4 while var(y_est) / var(y) = 1.25 (the error
    # variance is what counts, not how much variance the estimate has).
    y = np.column_stack([SIN, 3.0 * SIN])
    y_est = y + np.column_stack([0.5 * COS, 3.0 * np.sqrt(0.1) * COS])
    np.testing.assert_allclose(vaf(y, y_est), [75.0, 90.0], rtol=1e-9)


def test_a_perfect_fit_is_100_and_offsets_do_not_count():
    y = np.column_stack([SIN, COS])
    np.testing.assert_allclose(vaf(y, y), 100.0)
    # variances remove the mean, as the toolbox's vaf does
    np.testing.assert_allclose(vaf(y + 5.0, y - 2.0), 100.0, atol=1e-9)


def test_an_estimate_worse_than_zero_is_clipped_to_0():
    y = SIN[:, None]
    assert vaf(y, np.zeros_like(y))[0] == pytest.approx(0.0, abs=1e-9)
    # the wrong sign leaves an error of 4 var(y): 1 - 4 < 0, reported as 0 %
    assert vaf(y, -y)[0] == 0.0
    # an estimate of twice the size explains nothing either: var(y - 2y) = var(y)
    assert vaf(y, 2.0 * y)[0] == pytest.approx(0.0, abs=1e-9)


def test_half_the_output_explains_three_quarters_of_its_variance():
    y = COS[:, None]
    np.testing.assert_allclose(vaf(y, 0.5 * y), 75.0, rtol=1e-12)
    np.testing.assert_allclose(vaf(y, 1.5 * y), 75.0, rtol=1e-12)


def test_a_constant_output_has_no_variance_to_account_for():
    y = np.column_stack([np.full(N, 2.0), SIN])
    np.testing.assert_allclose(vaf(y, np.column_stack([np.full(N, 2.0), SIN])), [0.0, 100.0])


def test_one_dimensional_signals_and_mismatched_shapes():
    np.testing.assert_allclose(vaf(SIN, SIN + 0.5 * COS), 75.0, rtol=1e-9)
    with pytest.raises(ValueError, match=r"y has shape \(1000, 1\) but y_est has shape"):
        vaf(SIN[:, None], SIN[:-1, None])


# ------------------------------------------------- simulation and x0 (Listings B.5, B.10)


def _rel(got, want):
    return np.abs(got - want).max() / np.abs(want).max()


@pytest.mark.parametrize(
    ("n", "m", "l", "n_samples"),
    [(12, 6, 9, 5000), (3, 1, 2, 5), (5, 2, 1, 33), (2, 3, 4, 64), (30, 2, 45, 2001)],
)
def test_lsim_equals_the_per_sample_recursion(n, m, l, n_samples):
    # lengths below, at and off a multiple of the 32-sample block of the lifted recursion
    rng = np.random.default_rng(n + n_samples)
    a, b, c, d = random_stable(n, m, l, rng, radius=(0.5, 0.999))
    u = rng.standard_normal((n_samples, m))
    x0 = rng.standard_normal(n)
    assert _rel(lsim(a, b, c, d, u, x0), lsim_loop(a, b, c, d, u, x0)) < 1e-10
    assert _rel(lsim(a, b, c, d, u), lsim_loop(a, b, c, d, u)) < 1e-10


def test_lsim_of_an_unstable_or_defective_model_equals_the_recursion():
    rng = np.random.default_rng(3)
    a = np.array([[0.9, 1.0, 0.0], [0.0, 0.9, 0.0], [0.0, 0.0, 1.002]])  # Jordan + unstable
    b, c, d = rng.standard_normal((3, 2)), rng.standard_normal((2, 3)), rng.standard_normal((2, 2))
    u = rng.standard_normal((3000, 2))
    assert _rel(lsim(a, b, c, d, u, np.ones(3)), lsim_loop(a, b, c, d, u, np.ones(3))) < 1e-10


def test_lsim_edge_shapes_and_errors():
    a, b, c, d = np.eye(2) * 0.5, np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1))
    assert lsim(a, b, c, d, np.zeros((0, 1))).shape == (0, 1)
    y = lsim(
        np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)), np.ones((4, 1))
    )
    np.testing.assert_array_equal(y, np.ones((4, 1)))
    with pytest.raises(ValueError, match=r"x0 must have shape \(2,\)"):
        lsim(a, b, c, d, np.zeros((5, 1)), np.zeros(3))
    with pytest.raises(ValueError, match=r"u must be \(N, 1\)"):
        lsim(a, b, c, d, np.zeros((5, 2)))


@pytest.mark.parametrize(("n_samples", "frame"), [(9000, 4096), (9000, 256), (700, 64), (10, 3)])
def test_estimate_x0_equals_the_per_sample_estimate(n_samples, frame):
    rng = np.random.default_rng(n_samples + frame)
    a, b, c, d = random_stable(8, 2, 3, rng, radius=(0.5, 0.999))
    u = rng.standard_normal((n_samples, 2))
    y = lsim(a, b, c, d, u, rng.standard_normal(8))
    y = y + 0.05 * y.std(axis=0) * rng.standard_normal(y.shape)
    want = estimate_x0_loop(a, b, c, d, u, y)
    assert _rel(estimate_x0(a, b, c, d, u, y, frame=frame), want) < 1e-10
    with pytest.raises(ValueError, match="frame"):
        estimate_x0(a, b, c, d, u, y, frame=0)
