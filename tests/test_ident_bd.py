"""``ident.bd.bd_regression`` (Algorithm 2, thesis Eqs. 2-70 .. 2-76) against the per-channel,
per-sample implementation it replaced (``tests/ident_reference.py``), to rounding."""

from __future__ import annotations

import numpy as np
import pytest
from ident_reference import bd_regression_loop
from ident_systems import random_stable

from ident import bd
from ident.simulate import lsim


def _campaign(a, b, c, d, l0, lj, n_exp, n_samples, rng, noise=0.05):
    """Roving outputs (reference rows first) of ``n_exp`` experiments with random x0."""
    u = rng.standard_normal((n_samples, b.shape[1]))
    ys = []
    for j in range(n_exp):
        rows = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
        y = lsim(a, b, c[rows], d[rows], u, rng.standard_normal(a.shape[0]))
        ys.append(y + noise * y.std(axis=0) * rng.standard_normal(y.shape))
    return u, ys


def _assert_same(got, want, rtol):
    for name, g, w in zip(("B", "D", "x0"), got, want, strict=True):
        assert g.shape == w.shape, name
        err = np.abs(g - w).max() / np.abs(w).max()
        assert err < rtol, f"{name}: relative difference {err:.1e}"


@pytest.mark.parametrize(
    ("n", "m", "l0", "lj", "n_exp", "n_samples", "seed"),
    [
        (4, 2, 2, 1, 3, 500, 0),
        (6, 1, 3, 0, 1, 300, 1),  # one experiment, no roving channels
        (5, 3, 1, 2, 4, 1000, 2),
        (9, 2, 2, 2, 3, 2500, 3),  # several frames of the default length
        (7, 2, 3, 1, 2, 40, 4),  # fewer samples than unknowns of one channel
    ],
)
def test_structured_regression_equals_the_per_channel_one(n, m, l0, lj, n_exp, n_samples, seed):
    rng = np.random.default_rng(seed)
    a, b, c, d = random_stable(n, m, l0 + n_exp * lj, rng, radius=(0.5, 0.99))
    u, ys = _campaign(a, b, c, d, l0, lj, n_exp, n_samples, rng)
    # (A, C) slightly off, as estimated ones are: the fit is not exact
    a = a + 1e-3 * rng.standard_normal(a.shape)
    c = c + 1e-3 * rng.standard_normal(c.shape)
    assert bd._modal_basis(a) is not None  # the structured (modal) path is taken
    _assert_same(bd.bd_regression(a, c, u, ys, l0), bd_regression_loop(a, c, u, ys, l0), 1e-9)


def test_noise_free_data_give_the_true_b_d_and_x0():
    rng = np.random.default_rng(8)
    n, m, l0, lj, n_exp = 6, 2, 2, 1, 3
    a, b, c, d = random_stable(n, m, l0 + n_exp * lj, rng)
    u = rng.standard_normal((800, m))
    x0 = rng.standard_normal((n_exp, n))
    ys = []
    for j in range(n_exp):
        rows = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
        ys.append(lsim(a, b, c[rows], d[rows], u, x0[j]))
    got = bd.bd_regression(a, c, u, ys, l0)
    _assert_same(got, (b, d, x0), 1e-9)


def _jordan_system(rng, n_out, split=0.0):
    """A with a 2x2 Jordan block at 0.9 (``split`` moves one of its eigenvalues)."""
    a0 = np.diag([0.9, 0.9 + split, 0.5, -0.3, 0.7])
    a0[0, 1] = 1.0
    t = rng.standard_normal((5, 5)) + 3 * np.eye(5)
    a = np.linalg.solve(t, a0 @ t)
    return (
        a,
        rng.standard_normal((5, 2)),
        rng.standard_normal((n_out, 5)),
        rng.standard_normal((n_out, 2)),
    )


def test_a_defective_a_falls_back_to_the_state_basis_with_the_same_result():
    rng = np.random.default_rng(5)
    l0, lj, n_exp = 2, 1, 3
    a, b, c, d = _jordan_system(rng, l0 + n_exp * lj)
    u, ys = _campaign(a, b, c, d, l0, lj, n_exp, 3000, rng)
    assert bd._modal_basis(a) is None  # no well-conditioned eigenvector basis
    want = bd_regression_loop(a, c, u, ys, l0)
    _assert_same(bd.bd_regression(a, c, u, ys, l0), want, 1e-10)
    # frames that are not a multiple of the lifted block length
    _assert_same(bd.bd_regression(a, c, u, ys, l0, frame=100), want, 1e-10)


def test_a_nearly_defective_a_stays_within_rounding_on_the_modal_path():
    # cond(V) ~ 6e4, just below the switch to the fallback: the modal basis costs digits
    # in proportion to cond(V), still far below any statistical error.
    rng = np.random.default_rng(6)
    l0, lj, n_exp = 2, 1, 3
    a, b, c, d = _jordan_system(rng, l0 + n_exp * lj, split=1e-4)
    u, ys = _campaign(a, b, c, d, l0, lj, n_exp, 3000, rng)
    assert bd._modal_basis(a) is not None
    _assert_same(bd.bd_regression(a, c, u, ys, l0), bd_regression_loop(a, c, u, ys, l0), 1e-8)


def test_the_frame_length_does_not_change_the_result():
    rng = np.random.default_rng(9)
    l0, lj, n_exp = 2, 2, 2
    a, b, c, d = random_stable(6, 2, l0 + n_exp * lj, rng)
    u, ys = _campaign(a, b, c, d, l0, lj, n_exp, 1500, rng)
    whole = bd.bd_regression(a, c, u, ys, l0, frame=1500)
    for frame in (1, 7, 64, 333):
        _assert_same(bd.bd_regression(a, c, u, ys, l0, frame=frame), whole, 1e-10)


def test_bad_arguments_are_named():
    rng = np.random.default_rng(0)
    a, b, c, d = random_stable(3, 1, 2, rng)
    u, ys = _campaign(a, b, c, d, 2, 0, 1, 50, rng)
    with pytest.raises(ValueError, match="finite"):
        bd.bd_regression(np.full((3, 3), np.nan), c, u, ys, 2)
    with pytest.raises(ValueError, match="square A"):
        bd.bd_regression(a[:, :2], c, u, ys, 2)
    with pytest.raises(ValueError, match="frame"):
        bd.bd_regression(a, c, u, ys, 2, frame=0)
    with pytest.raises(ValueError, match=r"ys\[1\] has shape"):
        bd.bd_regression(a, c, u, [ys[0], ys[0][:-1]], 2)


def test_an_unstable_a_that_overflows_is_an_error_that_says_so():
    # spectral radius 1.78 (as in issue 14's --order 60 campaign): C A^k overflows
    rng = np.random.default_rng(1)
    a = np.diag([1.78, 0.5, -0.2])
    c = rng.standard_normal((2, 3))
    u = rng.standard_normal((2000, 1))
    with pytest.raises(ValueError, match=r"overflow: A has spectral radius 1\.78"):
        bd.bd_regression(a, c, u, [rng.standard_normal((2000, 2))], 2)
    a[0, 1] = 1.0  # defective (fallback path)
    a[1, 1] = 1.78
    with pytest.raises(ValueError, match="overflow"):
        bd.bd_regression(a, c, u, [rng.standard_normal((2000, 2))], 2)
