"""Hankel machinery: block Hankel, the Gramian from the sequences, row permutations."""

import numpy as np
import pytest

from ident.compress import compress
from ident.hankel import (
    block_hankel,
    block_hankel_permutation,
    global_obsv_permutation,
    hankel_gramian,
    perfect_shuffle,
)


def test_block_hankel_layout():
    y = np.arange(20.0).reshape(10, 2)
    h = block_hankel(y, 3)
    assert h.shape == (6, 8)
    np.testing.assert_array_equal(h[:, 0], [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(h[4:, -1], y[-1])


@pytest.mark.parametrize(
    ("n_samples", "c", "d", "s"),
    [(10, 1, 1, 1), (11, 2, 3, 5), (9, 1, 2, 5), (37, 3, 2, 7), (257, 4, 1, 13), (1001, 2, 5, 31)],
)
def test_gramian_equals_explicit_product(n_samples, c, d, s):
    rng = np.random.default_rng(n_samples)
    w = rng.standard_normal((n_samples, c)) * rng.uniform(0.1, 100, c)
    v = rng.standard_normal((n_samples, d)) + 3.0  # nonzero mean: no cancellation help
    got = hankel_gramian(w, s, v)
    want = block_hankel(w, s) @ block_hankel(v, s).T
    assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max()
    sym = hankel_gramian(w, s)
    want = block_hankel(w, s) @ block_hankel(w, s).T
    assert np.abs(sym - want).max() <= 1e-10 * np.abs(want).max()


def test_gramian_rejects_bad_input():
    with pytest.raises(ValueError, match="too short"):
        hankel_gramian(np.ones((8, 1)), 5)
    with pytest.raises(ValueError, match="NaN"):
        hankel_gramian(np.array([[1.0], [np.nan], [0.0]]), 1)
    with pytest.raises(ValueError, match="samples"):
        hankel_gramian(np.ones((10, 1)), 2, np.ones((9, 1)))


def test_perfect_shuffle():
    np.testing.assert_array_equal(perfect_shuffle(3, 4), [0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11])


@pytest.mark.parametrize(("s", "m", "l0", "lj"), [(3, 2, 2, 1), (2, 1, 1, 3), (4, 0, 3, 0)])
def test_block_hankel_permutation_gives_eq_2_18_order(s, m, l0, lj):
    rng = np.random.default_rng(0)
    n_samples = 30
    u = rng.standard_normal((n_samples, m))
    y0 = rng.standard_normal((n_samples, l0))
    yj = rng.standard_normal((n_samples, lj))
    h = block_hankel(np.hstack([u, y0, yj]), 2 * s)[block_hankel_permutation(s, m, l0, lj)]

    def hk(x, first):  # block Hankel of x starting at sample `first`, s block rows
        return block_hankel(x[first:], s)[:, : n_samples - 2 * s + 1]

    want = np.vstack([hk(u, s), hk(u, 0), hk(y0, 0), hk(yj, 0), hk(y0, s), hk(yj, s)])
    np.testing.assert_array_equal(h, want)


@pytest.mark.parametrize(("s", "l0", "lj", "n_exp"), [(4, 2, 2, 3), (3, 3, 1, 2), (5, 1, 2, 4)])
def test_global_obsv_permutation(s, l0, lj, n_exp):
    rng = np.random.default_rng(1)
    n = 3
    a = rng.standard_normal((n, n)) / 3
    cs = [rng.standard_normal((l0, n))] + [rng.standard_normal((lj, n)) for _ in range(n_exp)]

    def obs(c):
        return np.vstack([c @ np.linalg.matrix_power(a, i) for i in range(s)])

    glob = np.vstack([obs(c) for c in cs])
    np.testing.assert_allclose(glob[global_obsv_permutation(s, l0, lj, n_exp)], obs(np.vstack(cs)))
    if l0 == lj:  # Eq. (2-55): perfect shuffle (x) I_l
        idx = perfect_shuffle(n_exp + 1, s)
        kron = (idx[:, None] * lj + np.arange(lj)).ravel()
        np.testing.assert_array_equal(global_obsv_permutation(s, l0, lj, n_exp), kron)


def test_compression_matches_explicit_factor():
    rng = np.random.default_rng(2)
    n_samples, m, l0, lj, s = 400, 2, 2, 1, 4
    u = rng.standard_normal((n_samples, m))
    ys = [rng.standard_normal((n_samples, l0 + lj)) for _ in range(2)]
    data = compress(u, ys, s, l0)
    assert data.method == "cholesky"
    for j, y in enumerate(ys):
        h = block_hankel(np.hstack([u, y]), 2 * s)[block_hankel_permutation(s, m, l0, lj)]
        lfac = np.linalg.cholesky(h @ h.T / h.shape[1])
        np.testing.assert_allclose(data.u_factor(j), lfac[: 2 * s * m, : 2 * s * m], atol=1e-12)
        np.testing.assert_allclose(data.r_y[j], lfac[2 * s * m :], atol=1e-12)
    rq = compress(u, ys, s, l0, method="rq")
    np.testing.assert_allclose(rq.r_y, data.r_y, atol=1e-12)
    with pytest.raises(ValueError, match="method"):
        compress(u, ys, s, l0, method="qr")
