"""(A, C) from an extended observability matrix by shift invariance (thesis 2-2-6).

Also holds the optional stabilisation of marginally unstable estimates of Listing B.27.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla

__all__ = ["StabilityWarning", "ac_from_observability", "observability", "stabilize"]


class StabilityWarning(UserWarning):
    """The estimated A has eigenvalues on or outside the unit circle."""


def observability(a: np.ndarray, c: np.ndarray, s: int) -> np.ndarray:
    """Extended observability matrix ``[C; CA; ...; CA^{s-1}]`` (thesis Eq. 2-9)."""
    a = np.asarray(a, dtype=float)
    c = np.asarray(c, dtype=float)
    out = np.empty((s, c.shape[0], a.shape[0]))
    row = c
    for i in range(s):
        out[i] = row
        row = row @ a
    return out.reshape(s * c.shape[0], a.shape[0])


def stabilize(a: np.ndarray, margin: float = 1e-8) -> np.ndarray:
    """Move eigenvalues with ``|z| >= 1`` radially to ``|z| = 1 - margin`` (Listing B.27).

    Parameters
    ----------
    a : ndarray, shape (n, n)
    margin : float
        Distance from the unit circle of the moved eigenvalues.

    Returns
    -------
    ndarray, shape (n, n)
        ``Re(V diag(z') V^{-1})`` with ``z'`` the moved eigenvalues; ``a`` unchanged if
        it is already stable.

    Notes
    -----
    Meant for marginally stable poles (lightly damped modes) that noise pushed just
    outside the unit circle; it does not make a badly wrong model right.
    """
    z, v = np.linalg.eig(a)
    bad = np.abs(z) >= 1
    if not bad.any():
        return np.array(a, dtype=float, copy=True)
    z = z.copy()
    z[bad] = (1 - margin) * z[bad] / np.abs(z[bad])
    # V diag(z) V^{-1} via a solve rather than an explicit inverse.
    return np.real(np.linalg.solve(v.T, (v * z).T).T)


def ac_from_observability(
    os_ord: np.ndarray, l: int, *, stabilize_a: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Estimate ``(A, C)`` from an ordinary extended observability matrix.

    Parameters
    ----------
    os_ord : ndarray, shape (s l, n)
        ``O_s(A, C) T`` for some basis ``T`` (after the permutation of Eq. 2-53).
    l : int
        Rows of ``C`` (all virtual outputs).
    stabilize_a : bool
        Apply :func:`stabilize` when ``A`` has eigenvalues on or outside the unit circle.

    Returns
    -------
    A : ndarray, shape (n, n)
    C : ndarray, shape (l, n)

    Warns
    -----
    StabilityWarning
        When the estimate is unstable (whether or not it was stabilised).

    Notes
    -----
    ``C = O[0:l]`` and ``A`` is the least-squares solution of
    ``O[0:(s-1)l] A = O[l:sl]`` [Verhaegen & Verdult 2007, §9.2.4.2].
    """
    os_ord = np.asarray(os_ord, dtype=float)
    rows, n = os_ord.shape
    if rows % l:
        raise ValueError(f"os_ord has {rows} rows, not a multiple of l = {l}")
    if rows - l < n:
        raise ValueError(
            f"shift invariance needs (s-1) l >= n, got (s-1) l = {rows - l} and n = {n}"
        )
    c = os_ord[:l].copy()
    a = sla.lstsq(os_ord[:-l], os_ord[l:], check_finite=False, lapack_driver="gelsy")[0]
    rho = np.max(np.abs(np.linalg.eigvals(a))) if n else 0.0
    if rho >= 1:
        if stabilize_a:
            warnings.warn(
                f"estimated A is unstable (spectral radius {rho:.6g}); moving the unstable "
                "eigenvalues just inside the unit circle (Listing B.27)",
                StabilityWarning,
                stacklevel=2,
            )
            a = stabilize(a)
        else:
            warnings.warn(
                f"estimated A is unstable (spectral radius {rho:.6g}); pass "
                "stabilize=True to move marginally unstable poles inside the unit circle",
                StabilityWarning,
                stacklevel=2,
            )
    return a, c
