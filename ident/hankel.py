"""Block Hankel matrices, their Gramian from the sequences, and row permutations.

Thesis 2-2-3 (Eq. 2-7), 2-2-6 (Eqs. 2-54 .. 2-56), Appendix A-1-3 (Lemmas 9-11) and
Listings B.1, B.2, B.7, B.8, B.12.

Conventions: sequences have samples in rows and channels in columns, shape ``(N, c)``.
A block Hankel matrix with ``s`` block rows has row index ``i * c + a`` for block row
``i`` and channel ``a``, and ``N - s + 1`` columns.
"""

from __future__ import annotations

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft

__all__ = [
    "block_hankel",
    "block_hankel_permutation",
    "global_obsv_permutation",
    "hankel_gramian",
    "perfect_shuffle",
]


def _as_sequence(name: str, value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be an (N, channels) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def block_hankel(y: np.ndarray, s: int) -> np.ndarray:
    """Block Hankel matrix of a sequence (thesis Eq. 2-7, Listing B.1).

    Parameters
    ----------
    y : array_like, shape (N, c)
        Sequence, samples in rows.
    s : int
        Number of block rows.

    Returns
    -------
    Y : ndarray, shape (s * c, N - s + 1)
        ``Y[i * c + a, t] = y[t + i, a]``.

    Raises
    ------
    ValueError
        If ``s < 1`` or ``N < s``.

    Notes
    -----
    Meant for tests and small problems: the identification itself never builds the
    Hankel matrix (see :func:`hankel_gramian`).
    """
    y = _as_sequence("y", y)
    if s < 1:
        raise ValueError(f"s must be >= 1, got {s}")
    n_samples, c = y.shape
    ncols = n_samples - s + 1
    if ncols < 1:
        raise ValueError(f"y has {n_samples} samples, fewer than s = {s} block rows")
    windows = np.lib.stride_tricks.sliding_window_view(y, s, axis=0)  # (ncols, c, s)
    return windows.transpose(2, 1, 0).reshape(s * c, ncols).copy()


def hankel_gramian(w: np.ndarray, s: int, v: np.ndarray | None = None) -> np.ndarray:
    """Product of two block Hankel matrices, ``H_w @ H_v.T``, straight from the sequences.

    Parameters
    ----------
    w : array_like, shape (N, c)
        First sequence.
    s : int
        Number of block rows of both Hankel matrices.
    v : array_like, shape (N, d), optional
        Second sequence (default ``w``: the Gramian of ``H_w``).

    Returns
    -------
    G : ndarray, shape (s * c, s * d)
        ``G[i*c + a, k*d + b] = sum_{t=0}^{N-s} w[t+i, a] v[t+k, b]``.

    Raises
    ------
    ValueError
        On NaN, mismatched lengths or fewer than ``2 s - 1`` samples.

    Notes
    -----
    Lemma 11 of the thesis (Appendix A-1-3): with ``M = N - s + 1`` columns, the sum
    for block ``(i, k = i + d)`` runs over ``t in [i, i + M - 1]``, which splits into
    the common core ``[s - 1, M - 1]``, a head ``[i, s - 2]`` and a tail
    ``[M, M - 1 + i]``. The core is one sample cross correlation for every lag
    ``d in (-s, s)``, computed with real FFTs of length ``next_fast_len(N)`` (Lemma 10);
    heads and tails are cumulative sums of at most ``s - 1`` outer products
    (Lemma 9). No Hankel matrix is formed, nothing is recursive over the diagonals
    (the recursion of Haverkamp accumulates rounding errors), and the cost is
    ``O(c d N log N + s^2 c d)``.

    References
    ----------
    P.J. Prins, "Control for a Cryo Vibration Isolation Platform", TU Delft 2017,
    Lemmas 9-11 and Listing B.8.
    """
    w = _as_sequence("w", w)
    v = w if v is None else _as_sequence("v", v)
    if v.shape[0] != w.shape[0]:
        raise ValueError(f"w has {w.shape[0]} samples but v has {v.shape[0]}")
    if s < 1:
        raise ValueError(f"s must be >= 1, got {s}")
    n_samples, c = w.shape
    d = v.shape[1]
    ncols = n_samples - s + 1
    if ncols < s:
        raise ValueError(
            f"sequences of {n_samples} samples are too short for {s} block rows "
            f"(need at least {2 * s - 1})"
        )
    if c == 0 or d == 0:
        return np.zeros((s * c, s * d))

    # Core: r[e] = sum_{t=s-1}^{M-1} w[t] v[t + e - (s-1)]^T for e in [0, 2s-2] (Lemma 10).
    nfft = next_fast_len(n_samples, real=True)
    core = w[s - 1 : ncols]
    wf = rfft(core, n=nfft, axis=0)
    vf = rfft(v, n=nfft, axis=0)
    nlag = 2 * s - 1
    r = np.empty((nlag, c, d))
    for a in range(c):
        r[:, a, :] = irfft(np.conj(wf[:, a : a + 1]) * vf, n=nfft, axis=0)[:nlag]
    del wf, vf

    i_grid = np.arange(s)[:, None]
    k_grid = np.arange(s)[None, :]
    if v is w:
        # Symmetric Gramian: blocks (i, k) with k >= i suffice, G[k, i] = G[i, k]^T.
        lag = np.abs(k_grid - i_grid)
        first = np.minimum(i_grid, k_grid)
        x = r[s - 1 + lag] + _edges(w, w, s, ncols, 0, s)[first, lag]
        upper = k_grid >= i_grid
        g = np.where(upper[:, :, None, None], x, x.transpose(0, 1, 3, 2))
    else:
        e_grid = k_grid - i_grid + s - 1
        g = r[e_grid] + _edges(w, v, s, ncols, -(s - 1), s)[i_grid, e_grid]
    return g.transpose(0, 2, 1, 3).reshape(s * c, s * d)


def _edges(w: np.ndarray, v: np.ndarray, s: int, ncols: int, lag0: int, lag1: int) -> np.ndarray:
    """Head plus tail corrections of Lemma 11 for lags ``lag0 <= lag < lag1``.

    Returns ``x[i, e]`` (``e = lag - lag0``) equal to
    ``sum_{t=i}^{s-2} w[t] v[t+lag]^T + sum_{tau<i} w[M+tau] v[M+tau+lag]^T`` (Lemma 9:
    products of triangular Hankel matrices, here as cumulative sums along the
    diagonals). Zero padding of ``v`` only meets terms that are never summed.
    """
    c, d = w.shape[1], v.shape[1]
    nl = lag1 - lag0
    x = np.zeros((s, nl, c, d))
    if s == 1:
        return x
    pad_lo = max(0, -lag0)
    # Head, built with t reversed so that the cumulative sum runs over contiguous rows.
    vh = np.vstack([np.zeros((pad_lo, d)), v[: s - 2 + lag1], np.zeros((s, d))])
    win = np.lib.stride_tricks.sliding_window_view(vh, nl, axis=0)  # [q] = vh[q : q+nl]
    t_rev = np.arange(s - 2, -1, -1)
    prod = w[t_rev, None, :, None] * win[t_rev + lag0 + pad_lo].transpose(0, 2, 1)[:, :, None, :]
    np.cumsum(prod, axis=0, out=prod)  # prod[q] = sum_{t >= s-2-q}
    x[: s - 1] += prod[::-1]
    # Tail: forward cumulative sum over tau.
    base = ncols + lag0
    vt = v[max(base, 0) :]
    vt = np.vstack([np.zeros((max(0, -base), d)), vt, np.zeros((2 * s, d))])
    win = np.lib.stride_tricks.sliding_window_view(vt, nl, axis=0)
    tau = np.arange(s - 1)
    prod = w[ncols + tau, None, :, None] * win[tau].transpose(0, 2, 1)[:, :, None, :]
    np.cumsum(prod, axis=0, out=prod)  # prod[q] = sum_{tau <= q}
    x[1:] += prod
    return x


def perfect_shuffle(p: int, r: int) -> np.ndarray:
    """Index form of the mod-``p`` perfect shuffle (thesis Eq. 2-54, Listing B.12).

    Returns ``idx`` with ``P @ x == x[idx]`` for the perfect shuffle permutation
    ``P`` of size ``p * r``: ``idx = [0, r, 2r, ..., 1, r+1, ...]``.
    """
    if p < 1 or r < 1:
        raise ValueError(f"p and r must be >= 1, got p={p}, r={r}")
    return np.arange(p * r).reshape(p, r).T.ravel()


def block_hankel_permutation(s: int, m: int, l0: int, lj: int) -> np.ndarray:
    """Row order of the PO-MOESP data matrix (thesis Eq. 2-18, Listing B.2).

    Parameters
    ----------
    s : int
        PO-MOESP parameter (past and future have ``s`` block rows each).
    m, l0, lj : int
        Numbers of inputs, reference outputs and roving outputs.

    Returns
    -------
    idx : ndarray of int, shape (2 s (m + l0 + lj),)
        ``block_hankel(np.hstack([u, y0, yj]), 2 s)[idx]`` is
        ``[U_f; U_p; Y_p^(0); Y_p^(j); Y_f^(0); Y_f^(j)]``, each block ordered by
        block row, then channel.
    """
    c = m + l0 + lj
    rows = np.arange(2 * s)[:, None] * c

    def part(first_row: int, ch: np.ndarray) -> np.ndarray:
        return (rows[first_row : first_row + s] + ch[None, :]).ravel()

    ch_u = np.arange(m)
    ch_0 = m + np.arange(l0)
    ch_j = m + l0 + np.arange(lj)
    return np.concatenate(
        [part(s, ch_u), part(0, ch_u), part(0, ch_0), part(0, ch_j), part(s, ch_0), part(s, ch_j)]
    )


def global_obsv_permutation(s: int, l0: int, lj: int, n_experiments: int) -> np.ndarray:
    """Rows that turn a global into an ordinary observability matrix (Eqs. 2-53 .. 2-56).

    The global matrix stacks ``O_s(A, C_0), O_s(A, C_1), ..., O_s(A, C_J)`` (Eq. 2-23);
    ``global[idx]`` is ``O_s(A, [C_0; C_1; ...; C_J])``. Covers ``l0 != lj``
    (Eq. 2-56, Listing B.7); for ``l0 == lj`` it equals ``P*_{J+1,s} (x) I_l``.
    """
    if min(s, l0, n_experiments) < 1 or lj < 0:
        raise ValueError(
            f"need s, l0, J >= 1 and lj >= 0, got s={s}, l0={l0}, lj={lj}, J={n_experiments}"
        )
    lv = l0 + n_experiments * lj
    idx = np.empty(s * lv, dtype=int)
    for i in range(s):
        idx[i * lv : i * lv + l0] = i * l0 + np.arange(l0)
        for j in range(n_experiments):
            start = i * lv + l0 + j * lj
            idx[start : start + lj] = s * l0 + j * s * lj + i * lj + np.arange(lj)
    return idx
