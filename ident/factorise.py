"""Singular values for order selection and the factorisations of Eq. (2-21) (Listing B.22)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ident.compress import CompressedData

__all__ = ["Factorisation", "local_factorisation", "reference_factorisation", "svd"]


def svd(a: np.ndarray, *, full: bool = True) -> tuple[np.ndarray, ...]:
    """Thin SVD with LAPACK ``gesdd``, falling back to ``gesvd`` if it does not converge."""
    try:
        return sla.svd(a, full_matrices=False, compute_uv=full, check_finite=False)
    except np.linalg.LinAlgError:
        return sla.svd(
            a, full_matrices=False, compute_uv=full, check_finite=False, lapack_driver="gesvd"
        )


@dataclass(frozen=True)
class Factorisation:
    """Order-``n`` truncated SVD ``U_n Sigma_n V_n^T`` of a compressed data matrix.

    Attributes
    ----------
    u : ndarray, shape (rows, n)
        Left singular vectors: the extended observability matrix in some basis ``T``.
    sigma : ndarray, shape (n,)
    vt : ndarray, shape (J, n, cols)
        ``V_n^(j)T`` per experiment (one page for a local factorisation).
    singular_values : ndarray
        All singular values, for order selection.
    """

    u: np.ndarray
    sigma: np.ndarray
    vt: np.ndarray
    singular_values: np.ndarray

    def state(self, j: int = 0) -> np.ndarray:
        """``T^{-1} Xi_s^(j) = Sigma_n V_n^(j)T`` (Eqs. 2-21, 2-43)."""
        return self.sigma[:, None] * self.vt[j]


def _truncate(mat: np.ndarray, n: int, pages: int) -> Factorisation:
    rows, cols_all = mat.shape
    if cols_all > 2 * rows:
        # Wide matrix: SVD of the triangular factor of mat^T (mat = R^T Q^T), then
        # V_n^T = Sigma_n^{-1} U_n^T mat. The full V (cols x rows) is never formed.
        tri = sla.qr(mat.T, mode="r", check_finite=False)[0][:rows]
        u, sv, _ = svd(tri.T)
    else:
        u, sv, _ = svd(mat)
    if n > sv.size:
        raise ValueError(f"order {n} exceeds the {sv.size} singular values available")
    if sv[n - 1] <= 0:
        raise ValueError(f"the data matrix has rank below the requested order {n}")
    vt = (u[:, :n].T @ mat) / sv[:n, None]
    cols = cols_all // pages
    vt_n = vt.reshape(n, pages, cols).transpose(1, 0, 2)
    return Factorisation(u[:, :n], sv[:n], vt_n, sv)


def reference_factorisation(data: CompressedData, n: int) -> Factorisation:
    """Global SVD of ``[R_52:54^(0,1) ... R_52:54^(0,J)]`` (Eqs. 2-42, 2-43).

    ``u`` estimates ``O_s^(0) T``; ``state(j)`` estimates ``T^{-1} Xi_s^(j)``.
    """
    mat = np.hstack([data.ref_data(j) for j in range(data.n_experiments)])
    return _truncate(mat, n, data.n_experiments)


def local_factorisation(data: CompressedData, j: int, n: int) -> Factorisation:
    """SVD of ``[R_52:54^(0,j); R_62:64^(j,j)]`` of one experiment (Eq. 2-21).

    The first ``s l0`` rows of ``u`` estimate ``O_s^(0) T^(j)``, the rest ``O_s^(j) T^(j)``.
    """
    mat = np.vstack([data.ref_data(j), data.rov_data(j)])
    return _truncate(mat, n, 1)
