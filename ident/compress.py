"""PO-MOESP data compression of every roving experiment (thesis Eq. 2-18, Listing B.21).

The lower-triangular factor ``R`` of ``P H = R Q`` (``H`` the block Hankel matrix of
``[u, y_0, y_j]`` with ``2 s`` block rows, ``P`` the row order of Eq. 2-18) is computed
as the Cholesky factor of the Gramian ``P H H^T P^T`` built straight from the sequences
(:func:`ident.hankel.hankel_gramian`). All experiments share the input sequence, so the
input blocks ``R11, R21, R22`` are factored once and only the output rows are
computed per experiment. Where the Gramian is not numerically positive definite
(noise-free data, redundant channels) the factor is computed instead by an RQ
factorisation of the data, accumulated over time frames so that its memory does not
grow with ``N``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ident.hankel import hankel_gramian

__all__ = ["CompressedData", "CompressionWarning", "compress"]

# A Cholesky pivot below this fraction of its own row's norm (the square root of the
# Gramian's diagonal entry) means that row is within ~1e-6 of the span of the rows before
# it: the Gramian has lost about 12 of its 16 digits there. The test is relative per row,
# so a change of units of any channel (a diagonal scaling of the Gramian, which scales
# its Cholesky factor's rows the same way) never changes the compression path.
_PIVOT_RTOL = 1e-6
# Rows of the Hankel matrix processed per RQ frame (times the row width, in doubles).
_FRAME_ELEMENTS = 4_000_000


class CompressionWarning(UserWarning):
    """The Gramian was not positive definite; the RQ fallback was used."""


@dataclass(frozen=True)
class CompressedData:
    """Compressed data matrices of a roving campaign (thesis Eq. 2-18).

    Attributes
    ----------
    r_u : ndarray, shape (2 s m, 2 s m)
        ``[[R11, 0], [R21, R22]]``, rows/columns ``[U_f; U_p]``, shared by all
        experiments (the inputs are identical).
    r_y : ndarray, shape (J, 2 s (l0 + lj), 2 s (m + l0 + lj))
        Per experiment the output rows ``[Y_p^(0); Y_p^(j); Y_f^(0); Y_f^(j)]`` of ``R``
        (columns ``[U_f, U_p, Y_p^(0), Y_p^(j), Y_f^(0), Y_f^(j)]``), i.e. the
        ``R_3166`` of Listing B.21.
    s, m, l0, lj : int
        PO-MOESP parameter and dimensions; ``m`` counts actuated inputs only.
    active_inputs : ndarray of bool
        Which of the original input columns were actuated (nonzero).
    n_columns : int
        Columns of the Hankel matrices, ``N - 2 s + 1``; ``R`` is scaled by
        ``1 / sqrt(n_columns)``.
    method : str
        ``"cholesky"`` or ``"rq"``.
    """

    r_u: np.ndarray
    r_y: np.ndarray
    s: int
    m: int
    l0: int
    lj: int
    active_inputs: np.ndarray
    n_columns: int
    method: str

    @property
    def n_experiments(self) -> int:
        """Number of experiments ``J``."""
        return self.r_y.shape[0]

    # Row and column slices of Eq. (2-18), in the order [Uf, Up, Yp0, Ypj, Yf0, Yfj].
    def _edges(self) -> np.ndarray:
        s, m, l0, lj = self.s, self.m, self.l0, self.lj
        return np.cumsum([0, s * m, s * m, s * l0, s * lj, s * l0, s * lj])

    def col(self, name: str) -> slice:
        """Column slice of block ``name`` in ``Uf, Up, Yp0, Ypj, Yf0, Yfj``."""
        k = _BLOCKS.index(name)
        e = self._edges()
        return slice(int(e[k]), int(e[k + 1]))

    def row(self, name: str) -> slice:
        """Row slice of output block ``name`` (``Yp0, Ypj, Yf0, Yfj``) in ``r_y[j]``."""
        k = _BLOCKS.index(name)
        if k < 2:
            raise KeyError(f"{name} rows live in r_u, not in r_y")
        e = self._edges() - self._edges()[2]
        return slice(int(e[k]), int(e[k + 1]))

    def ref_data(self, j: int) -> np.ndarray:
        """``R_{52:54}^{(0,j)}``: future reference rows, past columns (Eq. 2-19)."""
        return self.r_y[j, self.row("Yf0"), self.s * self.m : self.col("Ypj").stop]

    def rov_data(self, j: int) -> np.ndarray:
        """``R_{62:64}^{(j,j)}``: future roving rows, past columns (Eq. 2-19)."""
        return self.r_y[j, self.row("Yfj"), self.s * self.m : self.col("Ypj").stop]


_BLOCKS = ("Uf", "Up", "Yp0", "Ypj", "Yf0", "Yfj")


def _index_u(s: int, m: int) -> np.ndarray:
    """Rows of the input Hankel Gramian (2s block rows) in the order [Uf; Up]."""
    blk = np.arange(2 * s)[:, None] * m + np.arange(m)[None, :]
    return np.concatenate([blk[s:].ravel(), blk[:s].ravel()])


def _index_y(s: int, l0: int, lj: int) -> np.ndarray:
    """Rows of the output Hankel Gramian in the order [Yp0; Ypj; Yf0; Yfj]."""
    l = l0 + lj
    blk = np.arange(2 * s)[:, None] * l
    parts = [
        (blk[:s] + np.arange(l0)).ravel(),
        (blk[:s] + l0 + np.arange(lj)).ravel(),
        (blk[s:] + np.arange(l0)).ravel(),
        (blk[s:] + l0 + np.arange(lj)).ravel(),
    ]
    return np.concatenate(parts)


def _pivots_ok(factor: np.ndarray, gram: np.ndarray) -> bool:
    """Every Cholesky pivot is above ``_PIVOT_RTOL`` times its own row's norm.

    ``factor[i, i]**2`` is what is left of row ``i`` of the data after projecting it on
    the rows before it, ``gram[i, i]`` its whole energy: their ratio does not depend on
    the units of any channel (thesis Eq. 2-18 with the rows scaled).
    """
    pivots = np.diag(factor)
    norms = np.sqrt(np.maximum(np.diag(gram), 0.0))
    return bool(np.all(pivots > _PIVOT_RTOL * norms))


def _rq_factor(w: np.ndarray, s2: int, order: np.ndarray, ncols: int) -> np.ndarray:
    """Lower-triangular ``L`` with ``H[order] = L Q``, by QR of ``H^T`` in time frames.

    ``R_k = qr([R_{k-1}; H_k^T])`` for consecutive column frames ``H_k`` of the Hankel
    matrix (thesis 2-2-7, Eq. 2-74): the stacked orthogonal factors are orthogonal, so
    the final ``R`` is that of the whole matrix, while only one frame is in memory.
    """
    p = order.size
    windows = np.lib.stride_tricks.sliding_window_view(w, s2, axis=0)  # (ncols, c, 2s)
    frame = max(p, _FRAME_ELEMENTS // max(p, 1))
    r = np.zeros((0, p))
    for start in range(0, ncols, frame):
        stop = min(ncols, start + frame)
        block = windows[start:stop].transpose(0, 2, 1).reshape(stop - start, -1)[:, order]
        stacked = np.vstack([r, block])
        r = sla.qr(stacked, mode="r", check_finite=False)[0][: min(p, len(stacked))]
    if r.shape[0] < p:
        r = np.vstack([r, np.zeros((p - r.shape[0], p))])
    r = np.triu(r)
    sign = np.where(np.diag(r) < 0, -1.0, 1.0)
    return (sign[:, None] * r).T


def compress(
    u: np.ndarray,
    ys: Sequence[np.ndarray],
    s: int,
    l0: int,
    *,
    method: str = "auto",
) -> CompressedData:
    """PO-MOESP compression of every experiment of a roving campaign (Eq. 2-18).

    Parameters
    ----------
    u : array_like, shape (N, m)
        Input sequence shared by all experiments (``m`` may be 0). Columns that are
        identically zero (unactuated inputs) are excluded.
    ys : sequence of array_like, each shape (N, l0 + lj)
        Outputs per experiment: the ``l0`` reference channels first, then the ``lj``
        roving channels.
    s : int
        PO-MOESP parameter (block rows of past and of future).
    l0 : int
        Number of reference outputs.
    method : {"auto", "cholesky", "rq"}
        ``"auto"`` uses the Gramian's Cholesky factor and falls back to RQ (with a
        :class:`CompressionWarning`) where a pivot is not positive or below ``1e-6``
        of the norm of its own Hankel row (so the choice does not depend on the units of
        any channel); ``"cholesky"`` raises instead of falling back; ``"rq"`` always
        factors the data.

    Returns
    -------
    CompressedData

    Raises
    ------
    ValueError
        On NaN or inf, mismatched lengths or channel counts, data shorter than
        ``2 s (m + l) + 2 s - 1`` samples, an input that is not persistently exciting,
        or an unknown ``method``.

    Notes
    -----
    With ``G = P H H^T P^T / M`` (``M = N - 2 s + 1``) partitioned into inputs ``u``
    and outputs ``y``, ``L_uu = chol(G_uu)`` is common to all experiments,
    ``L_yu = G_yu L_uu^{-T}`` and ``L_yy = chol(G_yy - L_yu L_yu^T)``, which is the
    Cholesky factor of ``G`` block by block [Haverkamp 2001; thesis Listing B.21].

    References
    ----------
    Thesis Eq. (2-18), Lemma 11 and Listing B.21.
    """
    if method not in ("auto", "cholesky", "rq"):
        raise ValueError(f"method must be 'auto', 'cholesky' or 'rq', got {method!r}")
    if not isinstance(s, int | np.integer) or s < 1:
        raise ValueError(f"s must be a positive integer, got {s!r}")
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if u.ndim != 2:
        raise ValueError(f"u must be an (N, m) array, got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("u contains NaN or inf")
    if len(ys) == 0:
        raise ValueError("ys must hold at least one output sequence")
    n_samples = u.shape[0]
    arrays = []
    for j, y in enumerate(ys):
        y = np.asarray(y, dtype=float)
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2 or y.shape[0] != n_samples:
            raise ValueError(f"ys[{j}] has shape {y.shape}, expected ({n_samples}, l)")
        if y.shape[1] != np.asarray(ys[0]).reshape(n_samples, -1).shape[1]:
            raise ValueError(f"ys[{j}] has {y.shape[1]} channels, ys[0] has a different count")
        if not np.all(np.isfinite(y)):
            raise ValueError(f"ys[{j}] contains NaN or inf")
        arrays.append(y)
    l = arrays[0].shape[1]
    if not 1 <= l0 <= l:
        raise ValueError(f"l0 must be in [1, {l}] (the output channel count), got {l0}")
    lj = l - l0

    active = ~np.all(u == 0, axis=0)
    u = u[:, active]
    m = u.shape[1]
    s2 = 2 * s
    ncols = n_samples - s2 + 1
    p = s2 * (m + l)
    if ncols < p:
        raise ValueError(
            f"data of {n_samples} samples is too short for s = {s} with m = {m} actuated "
            f"inputs and l = {l} outputs: need at least {p + s2 - 1} samples "
            f"(N - 2s + 1 >= 2s(m + l))"
        )

    idx_u = _index_u(s, m)
    idx_y = _index_y(s, l0, lj)
    n_u = s2 * m
    # Row order of [u, y] Hankel rows: block row i, channel a -> i*(m+l) + a.
    i_u, a_u = np.divmod(idx_u, m) if m else (np.zeros(0, int), np.zeros(0, int))
    i_y, a_y = np.divmod(idx_y, l)
    joint = np.concatenate([i_u * (m + l) + a_u, i_y * (m + l) + m + a_y])

    def rq_all() -> CompressedData:
        r_y = np.empty((len(arrays), s2 * l, p))
        r_u = None
        for j, y in enumerate(arrays):
            full = _rq_factor(np.hstack([u, y]), s2, joint, ncols) / np.sqrt(ncols)
            if r_u is None:
                r_u = full[:n_u, :n_u].copy()
            r_y[j] = full[n_u:]
        return CompressedData(r_u, r_y, s, m, l0, lj, active, ncols, "rq")

    if method == "rq":
        return rq_all()

    if m:
        g_uu = hankel_gramian(u, s2)[np.ix_(idx_u, idx_u)] / ncols
        try:
            l_uu = sla.cholesky(g_uu, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            l_uu = None
        if l_uu is None or not _pivots_ok(l_uu, g_uu):
            raise ValueError(
                "the input is not persistently exciting of order 2s: its Hankel Gramian "
                "is singular (repeated or linearly dependent input channels, or too "
                "few frequencies for this s)"
            )
    else:
        l_uu = np.zeros((0, 0))
    r_y = np.empty((len(arrays), s2 * l, p))
    for j, y in enumerate(arrays):
        g_yy = hankel_gramian(y, s2)[np.ix_(idx_y, idx_y)] / ncols
        if m:
            g_uy = hankel_gramian(u, s2, y)[np.ix_(idx_u, idx_y)] / ncols
            l_yu = sla.solve_triangular(l_uu, g_uy, lower=True, check_finite=False).T
            # Lower triangle of G_yy - L_yu L_yu^T (all that potrf reads), half the flops.
            schur = sla.blas.dsyrk(-1.0, l_yu, beta=1.0, c=g_yy, lower=1, overwrite_c=1)
        else:
            l_yu = np.zeros((s2 * l, 0))
            schur = g_yy
        try:
            l_yy = sla.cholesky(schur, lower=True, check_finite=False)
            ok = _pivots_ok(l_yy, g_yy)
        except np.linalg.LinAlgError:
            ok = False
        if not ok:
            if method == "cholesky":
                raise ValueError(
                    f"the Gramian of experiment {j} is not numerically positive definite "
                    "(noise-free or redundant outputs); use method='auto' or 'rq'"
                )
            warnings.warn(
                f"Cholesky of the Gramian of experiment {j} failed (not numerically "
                "positive definite), using RQ of the data instead",
                CompressionWarning,
                stacklevel=2,
            )
            return rq_all()
        r_y[j, :, :n_u] = l_yu
        r_y[j, :, n_u:] = l_yy
    return CompressedData(l_uu, r_y, s, m, l0, lj, active, ncols, "cholesky")
