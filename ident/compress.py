"""PO-MOESP data compression of every roving experiment (thesis Eq. 2-18, Listing B.21).

The lower-triangular factor ``R`` of ``P H = R Q`` (``H`` the block Hankel matrix of
``[u, y_0, y_j]`` with ``2 s`` block rows, ``P`` the row order of Eq. 2-18) is computed
as the Cholesky factor of the Gramian ``P H H^T P^T`` built straight from the sequences
(:func:`ident.hankel.hankel_gramian`). The thesis' experiments share one input sequence
(2-2-2), so the input blocks ``R11, R21, R22`` are factored once and only the output rows
are computed per experiment. Each experiment may also have an input record of its own
(issue 16, item 5), as SLICOT's ``IB01AD`` takes unconnected data batches of one setup
(``BATCH``, ``CONCT = 'N'``): then the input blocks are factored once per distinct
record, and experiments whose records are equal share theirs, so a shared input keeps
the single factorisation. Where the Gramian is not numerically positive definite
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

__all__ = ["CompressedData", "CompressionWarning", "compress", "input_records"]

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
    r_u : ndarray, shape (G, 2 s m, 2 s m)
        ``[[R11, 0], [R21, R22]]``, rows/columns ``[U_f; U_p]``, one per distinct input
        record (``G = 1`` when all experiments share the input, thesis 2-2-2).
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
    input_index : ndarray of int, shape (J,)
        Which ``r_u`` each experiment's rows belong to (all 0 for a shared input).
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
    input_index: np.ndarray

    @property
    def shared_input(self) -> bool:
        """Whether every experiment has the same input record (thesis 2-2-2)."""
        return self.r_u.shape[0] == 1

    def u_factor(self, j: int) -> np.ndarray:
        """``[[R11, 0], [R21, R22]]`` of experiment ``j``'s input record."""
        return self.r_u[self.input_index[j]]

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


def input_records(u: object, n_experiments: int) -> tuple[list[np.ndarray], np.ndarray]:
    """The distinct input records of a campaign and the one each experiment uses.

    Parameters
    ----------
    u : array_like, shape (N, m), or list or tuple of ``n_experiments`` such arrays
        One input sequence shared by every experiment (thesis 2-2-2), or one record per
        experiment (issue 16, item 5). A 1-D array is one input channel.
    n_experiments : int
        Number of experiments ``J``.

    Returns
    -------
    records : list of ndarray, each (N, m)
        The distinct records as float arrays, in order of first use.
    index : ndarray of int, shape (J,)
        ``records[index[j]]`` is the input of experiment ``j``. Records that are equal
        (``np.array_equal``) are one record, so a list of ``J`` copies of one input is
        the shared case.

    Raises
    ------
    ValueError
        If a list or tuple does not hold one record per experiment, a record is not
        1-D or 2-D, holds NaN or inf, or differs in shape from ``u[0]`` (every
        experiment needs ``N`` samples of the same ``m`` inputs).
    """

    def as_record(value: object, name: str) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.ndim != 2:
            raise ValueError(f"{name} must be an (N, m) array, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN or inf")
        return arr

    if not isinstance(u, list | tuple):
        return [as_record(u, "u")], np.zeros(n_experiments, dtype=int)
    if len(u) != n_experiments:
        raise ValueError(
            f"u holds {len(u)} input records for {n_experiments} experiments: give one "
            "(N, m) array shared by all, or one per experiment"
        )
    records: list[np.ndarray] = []
    index = np.empty(n_experiments, dtype=int)
    for j, value in enumerate(u):
        arr = as_record(value, f"u[{j}]")
        if records and arr.shape != records[0].shape:
            raise ValueError(
                f"u[{j}] has shape {arr.shape}, expected {records[0].shape} like u[0]: "
                "every experiment needs records of the same length and the same inputs"
            )
        for g, rec in enumerate(records):
            if np.array_equal(arr, rec):
                index[j] = g
                break
        else:
            index[j] = len(records)
            records.append(arr)
    return records, index


def compress(
    u: np.ndarray | Sequence[np.ndarray],
    ys: Sequence[np.ndarray],
    s: int,
    l0: int,
    *,
    method: str = "auto",
) -> CompressedData:
    """PO-MOESP compression of every experiment of a roving campaign (Eq. 2-18).

    Parameters
    ----------
    u : array_like, shape (N, m), or list or tuple of J such arrays
        Input sequence shared by all experiments (thesis 2-2-2; ``m`` may be 0), or one
        input record per experiment (:func:`input_records`). Columns that are
        identically zero (unactuated inputs) are excluded; every record must actuate
        the same columns.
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
        On NaN or inf, mismatched lengths or channel counts (of ``ys`` or of the input
        records), records that actuate different inputs, data shorter than
        ``2 s (m + l) + 2 s - 1`` samples, an input that is not persistently exciting,
        or an unknown ``method``.

    Notes
    -----
    With ``G = P H H^T P^T / M`` (``M = N - 2 s + 1``) partitioned into inputs ``u``
    and outputs ``y``, ``L_uu = chol(G_uu)`` is common to the experiments that share an
    input record, ``L_yu = G_yu L_uu^{-T}`` and ``L_yy = chol(G_yy - L_yu L_yu^T)``,
    which is the Cholesky factor of ``G`` block by block [Haverkamp 2001; thesis Listing
    B.21]. Every experiment is compressed in its own orthogonal basis (its own ``Q``), so
    nothing downstream needs the inputs to be equal: the merge (Eqs. 2-22 .. 2-52) only
    uses the past columns of each experiment's future output rows, and Algorithm 1
    (:func:`ident.bd.bd_compressed`) solves Eq. (2-59) with each experiment's own
    ``[R21 R22 R11]``.

    References
    ----------
    Thesis Eq. (2-18), Lemma 11 and Listing B.21; SLICOT ``IB01AD`` (unconnected data
    batches of one setup).
    """
    if method not in ("auto", "cholesky", "rq"):
        raise ValueError(f"method must be 'auto', 'cholesky' or 'rq', got {method!r}")
    if not isinstance(s, int | np.integer) or s < 1:
        raise ValueError(f"s must be a positive integer, got {s!r}")
    if len(ys) == 0:
        raise ValueError("ys must hold at least one output sequence")
    records, input_index = input_records(u, len(ys))
    shared = len(records) == 1
    n_samples = records[0].shape[0]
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

    active = ~np.all(records[0] == 0, axis=0)
    for g, rec in enumerate(records[1:], start=1):
        here = ~np.all(rec == 0, axis=0)
        if not np.array_equal(here, active):
            j = int(np.flatnonzero(input_index == g)[0])
            raise ValueError(
                f"u[{j}] actuates inputs {np.flatnonzero(here).tolist()} but u[0] actuates "
                f"{np.flatnonzero(active).tolist()}: every experiment must excite the same "
                "inputs"
            )
    records = [rec[:, active] for rec in records]
    u = records[0]
    m = u.shape[1]
    n_groups = len(records)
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
        r_u = np.empty((n_groups, n_u, n_u))
        done = np.zeros(n_groups, dtype=bool)
        for j, y in enumerate(arrays):
            g = input_index[j]
            full = _rq_factor(np.hstack([records[g], y]), s2, joint, ncols) / np.sqrt(ncols)
            if not done[g]:
                # The input rows come first, so their factor is that of the input alone:
                # the same (to rounding) for every experiment with this record.
                r_u[g] = full[:n_u, :n_u]
                done[g] = True
            r_y[j] = full[n_u:]
        return CompressedData(r_u, r_y, s, m, l0, lj, active, ncols, "rq", input_index)

    if method == "rq":
        return rq_all()

    # A list, not a stacked array: each factor keeps LAPACK's memory order, so the
    # triangular solves below run exactly as they did with one shared input.
    l_uu = [np.zeros((0, 0)) for _ in records]
    for g, rec in enumerate(records):
        if not m:
            break
        g_uu = hankel_gramian(rec, s2)[np.ix_(idx_u, idx_u)] / ncols
        try:
            l_uu[g] = sla.cholesky(g_uu, lower=True, check_finite=False)
            ok = _pivots_ok(l_uu[g], g_uu)
        except np.linalg.LinAlgError:
            ok = False
        if not ok:
            which = "" if shared else f" of experiment {int(np.flatnonzero(input_index == g)[0])}"
            raise ValueError(
                f"the input{which} is not persistently exciting of order 2s: its Hankel "
                "Gramian is singular (repeated or linearly dependent input channels, or too "
                "few frequencies for this s)"
            )
    r_y = np.empty((len(arrays), s2 * l, p))
    for j, y in enumerate(arrays):
        g = input_index[j]
        g_yy = hankel_gramian(y, s2)[np.ix_(idx_y, idx_y)] / ncols
        if m:
            g_uy = hankel_gramian(records[g], s2, y)[np.ix_(idx_u, idx_y)] / ncols
            l_yu = sla.solve_triangular(l_uu[g], g_uy, lower=True, check_finite=False).T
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
    r_u = np.stack(l_uu) if m else np.zeros((n_groups, 0, 0))
    return CompressedData(r_u, r_y, s, m, l0, lj, active, ncols, "cholesky", input_index)
