"""Single-experiment PO-MOESP (ident.po_moesp): exact recovery, output-only, bad input."""

import warnings

import numpy as np
import pytest
from ident_systems import markov, random_stable, simulate
from scipy.linalg import solve_discrete_are

from ident import CompressionWarning, po_moesp


@pytest.mark.parametrize("bd", ["compressed", "regression"])
@pytest.mark.parametrize(("n", "m", "l"), [(3, 1, 2), (5, 2, 3)])
def test_noise_free_recovery(n, m, l, bd):
    rng = np.random.default_rng(10 * n + m)
    a, b, c, d = random_stable(n, m, l, rng)
    u = rng.standard_normal((1500, m))
    y = simulate(a, b, c, d, u)
    with pytest.warns(CompressionWarning):  # noise-free Gramian is singular: RQ fallback
        res = po_moesp(u, y, s=6, order=n, bd=bd)
    A, B, C, D, sv = res
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(np.linalg.eigvals(a)), atol=1e-8
    )
    ref = markov(a, b, c, d)
    np.testing.assert_allclose(markov(A, B, C, D), ref, atol=1e-8 * np.abs(ref).max())
    assert sv[n] < 1e-10 * sv[0] < sv[n - 1]


def test_unactuated_input_gets_zero_columns():
    rng = np.random.default_rng(1)
    a, b, c, d = random_stable(3, 2, 2, rng)
    u = rng.standard_normal((1200, 3))
    u[:, 1] = 0.0
    y = simulate(a, np.insert(b, 1, 0.0, axis=1), c, np.insert(d, 1, 0.0, axis=1), u)
    with pytest.warns(CompressionWarning):
        A, B, C, D, _ = po_moesp(u, y, s=5, order=3)
    assert B.shape == (3, 3) and D.shape == (2, 3)
    assert np.all(B[:, 1] == 0) and np.all(D[:, 1] == 0)
    ref = markov(a, b, c, d)
    got = markov(A, B[:, [0, 2]], C, D[:, [0, 2]])
    np.testing.assert_allclose(got, ref, atol=1e-8 * np.abs(ref).max())


@pytest.mark.slow
def test_output_only_kalman_gain():
    rng = np.random.default_rng(7)
    n, l, N = 4, 2, 40000
    a, _, c, _ = random_stable(n, 0, l, rng, radius=(0.6, 0.9))
    # Steady-state Kalman gain of process noise I, measurement noise 0.2 I: A - KC stable.
    p = solve_discrete_are(a.T, c.T, np.eye(n), 0.2 * np.eye(l))
    re = c @ p @ c.T + 0.2 * np.eye(l)
    k = a @ p @ c.T @ np.linalg.inv(re)
    assert np.max(np.abs(np.linalg.eigvals(a - k @ c))) < 1
    e = rng.standard_normal((N, l)) @ np.linalg.cholesky(re).T
    x = np.zeros(n)
    y = np.empty((N, l))
    for t in range(N):
        y[t] = c @ x + e[t]
        x = a @ x + k @ e[t]
    res = po_moesp(np.zeros((N, 0)), y, s=15, order=n)
    assert res.B.shape == (n, 0) and res.D.shape == (l, 0)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(res.A)),
        np.sort_complex(np.linalg.eigvals(a)),
        atol=0.06,  # statistical error at N = 40000 (it shrinks like 1/sqrt(N))
    )
    np.testing.assert_allclose(res.innovation_cov, re, rtol=0.05, atol=0.05 * np.abs(re).max())
    # The identified innovation model is a near-optimal one-step predictor on fresh data:
    # its prediction error covariance is close to the true innovation covariance.
    e = rng.standard_normal((N, l)) @ np.linalg.cholesky(re).T
    x = np.zeros(n)
    xh = np.zeros(n)
    err = np.empty((N, l))
    for t in range(N):
        yt = c @ x + e[t]
        x = a @ x + k @ e[t]
        err[t] = yt - res.C @ xh
        xh = res.A @ xh + res.K @ err[t]
    cov = np.cov(err[1000:].T)
    assert np.trace(cov) < 1.03 * np.trace(re)
    # The same predictor with the gain halved is measurably worse (K matters).
    xh = np.zeros(n)
    worse = np.empty((N, l))
    e2 = rng.standard_normal((N, l)) @ np.linalg.cholesky(re).T
    x = np.zeros(n)
    for t in range(N):
        yt = c @ x + e2[t]
        x = a @ x + k @ e2[t]
        worse[t] = yt - res.C @ xh
        xh = res.A @ xh + 0.5 * res.K @ worse[t]
    assert np.trace(np.cov(worse[1000:].T)) > 1.03 * np.trace(re)


def test_bad_input():
    rng = np.random.default_rng(0)
    u = rng.standard_normal((500, 1))
    y = rng.standard_normal((500, 2))
    with pytest.raises(ValueError, match="NaN"):
        po_moesp(u, np.where(np.arange(500)[:, None] == 3, np.nan, y), s=5, order=2)
    with pytest.raises(ValueError, match="samples"):
        po_moesp(u[:400], y, s=5, order=2)
    with pytest.raises(ValueError, match="too short"):
        po_moesp(u, y, s=80, order=2)
    with pytest.raises(ValueError, match="order"):
        po_moesp(u, y, s=5, order=11)
    with pytest.raises(ValueError, match="bd"):
        po_moesp(u, y, s=5, order=2, bd="fast")


def test_kalman_fallback_warns_and_names_why():
    from ident.pomoesp import KalmanGainWarning

    # Two noise-free sinusoids at order 4: the Riccati pencil has eigenvalues on the unit
    # circle, so K falls back to S R^-1, which used to happen silently.
    t = np.arange(3000)
    y = np.stack([np.sin(0.3 * t), np.cos(0.3 * t + 0.2)], axis=1)
    with pytest.warns(KalmanGainWarning, match="Riccati.*unit circle.*S R\\^-1"):
        res = po_moesp(np.zeros((3000, 0)), y, s=6, order=4)
    assert res.K.shape == (4, 2)
    # When even R is singular (outputs without any noise at this order) the fallback
    # cannot be computed either: a clear error instead of LAPACK's "singular matrix".
    y2 = y + 1e-9 * np.random.default_rng(0).standard_normal(y.shape)
    with pytest.raises(ValueError, match=r"covariance R .* singular"), warnings.catch_warnings():
        warnings.simplefilter("ignore", KalmanGainWarning)
        po_moesp(np.zeros((3000, 0)), y2, s=6, order=2)


def test_the_defaults_are_the_robust_b_d_and_a_stable_model():
    # Undermodelled (true order 9, fitted 3) with noise: the two (B, D) algorithms differ,
    # and the default must be Algorithm 2 with the stabilised A, as identify_roving's.
    rng = np.random.default_rng(4)
    a, b, c, d = random_stable(9, 2, 3, rng)
    u = rng.standard_normal((3000, 2))
    y = simulate(a, b, c, d, u) + 0.05 * rng.standard_normal((3000, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        default = po_moesp(u, y, s=8, order=3)
        robust = po_moesp(u, y, s=8, order=3, bd="regression", stabilize=True)
        thesis = po_moesp(u, y, s=8, order=3, bd="compressed", stabilize=False)
    np.testing.assert_array_equal(default.B, robust.B)
    np.testing.assert_array_equal(default.D, robust.D)
    assert not np.allclose(default.B, thesis.B)
    assert np.max(np.abs(np.linalg.eigvals(default.A))) < 1.0
