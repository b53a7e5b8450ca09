"""Merging at many orders from one set of SVDs (thesis 2-2-5, for order scans).

:func:`ident.merge.merge` factors the compressed data for one order. An order scan
needs the merge at every order, and the order-``n`` factorisation of Eq. (2-21) or
(2-42) is the leading ``n`` singular triplets of the same SVD: :class:`MergeBasis`
computes the SVDs once (the global reference SVD for IIa/IIb, the local SVDs for Ia/Ib)
and slices them per order. The formulas per order are those of :func:`ident.merge.merge`
(Eqs. 2-26, 2-32, 2-47, 2-52); a test checks that both give the same matrices.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ident.compress import CompressedData
from ident.factorise import svd
from ident.hankel import global_obsv_permutation
from ident.merge import MERGE_METHODS

__all__ = ["MergeBasis"]


class _Svd:
    """Thin SVD of a data matrix, sliceable at every order (as ``factorise._truncate``)."""

    def __init__(self, mat: np.ndarray, pages: int) -> None:
        rows, cols_all = mat.shape
        if cols_all > 2 * rows:
            # Wide matrix: SVD of the triangular factor of mat^T; V is never formed.
            tri = sla.qr(mat.T, mode="r", check_finite=False)[0][:rows]
            u, sv, _ = svd(tri.T)
        else:
            u, sv, _ = svd(mat)
        self.mat, self.u, self.sv, self.pages = mat, u, sv, pages
        self.rank = int(np.count_nonzero(sv > 0))

    def state(self, n: int, page: int = 0) -> np.ndarray:
        """``Sigma_n V_n^(page)T`` (Eqs. 2-21, 2-43)."""
        vt = (self.u[:, :n].T @ self.mat) / self.sv[:n, None]
        cols = self.mat.shape[1] // self.pages
        return self.sv[:n, None] * vt[:, page * cols : (page + 1) * cols]


def _right_pinv(x: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``x @ xi^dagger`` for a full-row-rank ``xi`` (as in :mod:`ident.merge`)."""
    return sla.lstsq(xi.T, x.T, check_finite=False, lapack_driver="gelsy")[0].T


def _rank_pinv_apply(x: np.ndarray, mat: np.ndarray, n: int) -> np.ndarray:
    u, sv, vt = svd(mat)
    return ((x @ vt[:n].T) / sv[:n]) @ u[:, :n].T


class MergeBasis:
    """The SVDs of one merge method, computed once, for the merge at any order.

    Parameters
    ----------
    data : CompressedData
        Compressed campaign (:func:`ident.compress.compress`).
    method : {"Ia", "Ib", "IIa", "IIb"}
        Merging algorithm (thesis 2-2-5).
    base : int
        Base experiment of Ia, Ib and IIa.

    Attributes
    ----------
    max_order : int
        Largest order the factorisations support: ``s l0`` (observability from the
        reference pool) and the rank of every factored matrix.
    singular_values : ndarray
        As :attr:`ident.merge.MergeResult.singular_values`.

    Notes
    -----
    IIb and Ia need no further SVD per order (Eqs. 2-52, 2-26); IIa and Ib factor their
    stacked, scaled matrix again at every order (Eqs. 2-47, 2-32).
    """

    def __init__(self, data: CompressedData, method: str = "IIb", *, base: int = 0) -> None:
        if method not in MERGE_METHODS:
            raise ValueError(f"merge must be one of {MERGE_METHODS}, got {method!r}")
        if not 0 <= base < data.n_experiments:
            raise ValueError(
                f"base must index an experiment in [0, {data.n_experiments}), got {base}"
            )
        self.data, self.method, self.base = data, method, int(base)
        n_exp = data.n_experiments
        if method in ("IIa", "IIb"):
            mat = np.hstack([data.ref_data(j) for j in range(n_exp)])
            self._ref = _Svd(mat, n_exp)
            self._locs: list[_Svd] = []
            ranks = [self._ref.rank]
            self.singular_values = self._ref.sv
        else:
            self._locs = [
                _Svd(np.vstack([data.ref_data(j), data.rov_data(j)]), 1) for j in range(n_exp)
            ]
            ranks = [loc.rank for loc in self._locs]
            self.singular_values = self._locs[base].sv
        self.max_order = int(min([data.s * data.l0, *ranks]))

    def _check(self, n: int) -> None:
        if not 1 <= n <= self.max_order:
            raise ValueError(f"order must be in [1, {self.max_order}] for this data, got {n}")

    def reference_state(self, n: int, j: int) -> np.ndarray:
        """``T^{-1} Xi_s^(j)`` of the global reference SVD (IIa/IIb only)."""
        return self._ref.state(n, j)

    def global_observability(self, n: int) -> np.ndarray:
        """``O_s^forall T`` (Eq. 2-23): reference block, then each experiment's roving block."""
        self._check(n)
        data, base = self.data, self.base
        n_exp, sl0 = data.n_experiments, data.s * data.l0
        if self.method in ("IIa", "IIb"):
            xis = [self._ref.state(n, j) for j in range(n_exp)]
            blocks = [_right_pinv(data.rov_data(j), xis[j]) for j in range(n_exp)]
            stacked = np.vstack([self._ref.u[:, :n], *blocks])
            if self.method == "IIa":
                stacked = svd(stacked @ xis[base])[0][:, :n]
            return stacked
        us = [loc.u[:, :n] for loc in self._locs]
        o0_base = us[base][:sl0]
        if self.method == "Ia":
            blocks = []
            for j, u in enumerate(us):
                if j == base:
                    blocks.append(u[sl0:])
                else:
                    scale = sla.lstsq(u[:sl0], o0_base, check_finite=False, lapack_driver="gelsy")
                    blocks.append(u[sl0:] @ scale[0])
            return np.vstack([o0_base, *blocks])
        states = [loc.state(n) for loc in self._locs]
        r52 = [u[:sl0] @ x for u, x in zip(us, states, strict=True)]
        r62 = [u[sl0:] @ x for u, x in zip(us, states, strict=True)]
        blocks = [r52[base]]
        blocks += [_rank_pinv_apply(r62[j], r52[j], n) @ r52[base] for j in range(n_exp)]
        return svd(np.vstack(blocks))[0][:, :n]

    def os_ord(self, n: int) -> np.ndarray:
        """Ordinary extended observability matrix (Eq. 2-53), as ``MergeResult.os_ord``."""
        data = self.data
        idx = global_obsv_permutation(data.s, data.l0, data.lj, data.n_experiments)
        return self.global_observability(n)[idx]
