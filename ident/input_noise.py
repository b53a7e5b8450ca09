"""The independent input noise of the noise-generating model (thesis 2-1-2, Figure 2-4).

Once ``G_n,s_corr`` is known (Eq. 2-1), the record is filtered through its inverse to get
the correlated input noise ``s_corr`` (Eq. 2-2), whose principal components are the
mutually uncorrelated unit-variance inputs ``s`` with ``s_corr = M s`` (Eq. 2-3,
Listing B.19 l. 237-241); ``G_n = G_n,s_corr M``.

Functions
---------
inverse_filter
    Eq. (2-2), ``s_corr = G_n,s_corr^{-1} a``; refuses a model that is not minimum phase.
decorrelate
    Eq. (2-3), principal components ``s`` and the gain ``M``.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

from ident.checks import as_signal
from ident.npzfile import Matrices
from ident.statespace import invert, simulate

__all__ = ["decorrelate", "inverse_filter"]


def inverse_filter(model: Matrices, a: np.ndarray) -> np.ndarray:
    """Eq. (2-2): ``s_corr = G_n,s_corr^{-1} a``.

    Parameters
    ----------
    model : tuple (A, B, C, D)
        Square, minimum-phase noise model.
    a : array_like, shape (N, l)

    Returns
    -------
    ndarray, shape (N, l)

    Raises
    ------
    ValueError
        If the model is not minimum phase (its inverse would be unstable).
    """
    inv = invert(*model)
    rho = np.max(np.abs(np.linalg.eigvals(inv[0]))) if inv[0].size else 0.0
    if rho >= 1:
        raise ValueError(
            f"the noise model is not minimum phase (largest zero modulus {rho:.4f}): "
            "Eq. (2-2) needs a stable inverse"
        )
    return simulate(*inv, a)


def decorrelate(s_corr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal components of the input noise: ``s_corr = s M^T`` (Eq. 2-3, l. 237-241).

    Parameters
    ----------
    s_corr : array_like, shape (N, l)

    Returns
    -------
    s : ndarray, shape (N, l)
        Uncorrelated (at lag 0) channels of unit variance, in order of decreasing variance.
    M : ndarray, shape (l, l)
        Gain with ``s_corr[k] = M s[k]``, so ``G_n = G_n,s_corr M``.

    Notes
    -----
    Eigen-decomposition of the sample covariance, :math:`\\Sigma = V\\Lambda V^T`,
    :math:`s = (s_{corr} - \\bar s) V \\Lambda^{-1/2}` and :math:`M = V\\Lambda^{1/2}`. The
    sign of each principal direction is fixed (largest entry positive) so the result is
    deterministic.
    """
    x = as_signal("s_corr", s_corr)
    x = x - x.mean(axis=0)
    cov = (x.T @ x) / (x.shape[0] - 1)
    lam, vec = linalg.eigh(cov)
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order]
    if lam[-1] <= np.finfo(float).eps * lam[0] * x.shape[1]:
        raise ValueError("s_corr has linearly dependent channels: no independent inputs")
    signs = np.sign(vec[np.argmax(np.abs(vec), axis=0), np.arange(vec.shape[1])])
    vec = vec * signs
    root = np.sqrt(lam)
    return (x @ vec) / root, vec * root
