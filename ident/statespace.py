"""Discrete state-space systems as plain ``(A, B, C, D)`` matrices (thesis 2-1).

The noise-generating model is built and used by connecting, inverting and simulating
state-space systems: ``G_n,s_corr = W^{-1} G_id`` (Eq. 2-1) is a series connection with an
inverse, Eq. (2-2) runs the inverse of ``G_n,s_corr`` on the record, and the artificial
vibration of Listing B.20 runs ``G_n`` for minutes to hours. python-control is not used
here (``ident`` stays numpy/scipy only); :meth:`ident.noise_model.NoiseModel.state_space`
converts a model when a ``control.StateSpace`` is wanted.

Functions
---------
invert
    Inverse of a square system with invertible ``D``.
series
    Series connection ``second * first``.
simulate
    Zero-state response, modal ``lfilter`` recursion (the fast simulator of Listing B.20).
decay_samples
    Samples until the slowest pole has decayed to a tolerance (burn-in length).
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, signal

from ident.checks import as_signal
from ident.npzfile import Matrices, check_abcd

__all__ = ["decay_samples", "invert", "series", "simulate"]


def invert(a: object, b: object, c: object, d: object) -> Matrices:
    """Inverse of a square state-space system with invertible ``D``.

    Returns ``(A - B D^{-1} C, B D^{-1}, -D^{-1} C, D^{-1})``; its poles are the
    transmission zeros of the system, so the inverse is stable iff the system is minimum
    phase. ``D^{-1}`` is applied by LU solves, not formed from ``pinv``.
    """
    a, b, c, d = check_abcd(a, b, c, d)
    if d.shape[0] != d.shape[1]:
        raise ValueError(f"only square systems can be inverted, D has shape {d.shape}")
    lu = linalg.lu_factor(d)
    if np.min(np.abs(np.diag(lu[0]))) <= np.finfo(float).eps * np.abs(d).max() * d.shape[0]:
        raise ValueError("D is singular: the system has no proper inverse")
    d_inv_c = linalg.lu_solve(lu, c)
    d_inv = linalg.lu_solve(lu, np.eye(d.shape[0]))
    return a - b @ d_inv_c, b @ d_inv, -d_inv_c, d_inv


def series(first: Matrices, second: Matrices) -> Matrices:
    """``second * first``: the output of ``first`` drives ``second``."""
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.block([[a1, np.zeros((n1, n2))], [b2 @ c1, a2]])
    b = np.vstack([b1, b2 @ d1])
    c = np.hstack([d2 @ c1, c2])
    return a, b, c, d2 @ d1


def simulate(a: object, b: object, c: object, d: object, u: np.ndarray) -> np.ndarray:
    """Response of ``x+ = A x + B u, y = C x + D u`` from ``x_0 = 0``, shape ``(N, p)``.

    Parameters
    ----------
    a, b, c, d : array_like
        Discrete state-space matrices.
    u : array_like, shape (N, m)

    Returns
    -------
    ndarray, shape (N, p)

    Notes
    -----
    In modal coordinates :math:`A = V\\Lambda V^{-1}` every state is a first-order
    recursion run by ``scipy.signal.lfilter`` (compiled), one mode at a time so memory
    stays at ``O(N (m + p))``; conjugate pairs are run once. When ``V`` is badly
    conditioned (near-defective ``A``, where modal coordinates lose accuracy) the plain
    recursion is used instead, which is exact but slower.
    """
    a, b, c, d = check_abcd(a, b, c, d)
    u = as_signal("u", u, channels=b.shape[1])
    n = a.shape[0]
    y = u @ d.T
    if n == 0:
        return y
    lam, vec = linalg.eig(a)
    if np.linalg.cond(vec) > 1e6:
        x = np.zeros(n)
        out = np.empty((u.shape[0], c.shape[0]))
        for k in range(u.shape[0]):
            out[k] = c @ x
            x = a @ x + b @ u[k]
        return y + out
    bm = linalg.solve(vec, b.astype(complex))
    cm = c @ vec
    # One mode of each conjugate pair is run; the pair contributes twice its real part.
    keep, factor = [], []
    done = np.zeros(n, dtype=bool)
    for i in range(n):
        if done[i]:
            continue
        done[i] = True
        weight = 1.0
        if abs(lam[i].imag) > 0:
            tol = 1e-10 * (1 + abs(lam[i]))
            mate = np.flatnonzero(~done & (np.abs(lam - np.conj(lam[i])) < tol))
            if mate.size:
                done[mate[0]] = True
                weight = 2.0
        keep.append(i)
        factor.append(weight)
    lam, bm = lam[keep], bm[keep]
    cm = cm[:, keep] * np.asarray(factor)[None, :]
    state = np.zeros(len(keep), dtype=complex)
    for lo in range(0, u.shape[0], 1 << 15):
        drive = u[lo : lo + (1 << 15)] @ bm.T  # (chunk, modes)
        xs = np.empty_like(drive)
        for j in range(lam.size):
            # x_{k+1} = lam x_k + drive_k, output uses x_k: filter 1/(z - lam).
            # Transposed direct form: zi is x at the chunk start, zf the next state.
            xs[:, j], zf = signal.lfilter([0.0, 1.0], [1.0, -lam[j]], drive[:, j], zi=[state[j]])
            state[j] = zf[0]
        y[lo : lo + (1 << 15)] += np.real(xs @ cm.T)
    return y


def decay_samples(a: np.ndarray, tol: float = 1e-9) -> int:
    """Samples until the slowest mode of ``x+ = A x`` has decayed to ``tol``.

    ``ceil(log(tol) / log(rho))`` with ``rho`` the spectral radius of ``A`` (at least 1);
    the burn-in of :func:`ident.noise_generator.generate` (Listing B.20).

    Raises
    ------
    ValueError
        If ``A`` is not stable (``rho >= 1``).
    """
    rho = np.max(np.abs(np.linalg.eigvals(a))) if a.size else 0.0
    if rho >= 1:
        raise ValueError(f"the model is not stable (spectral radius {rho:.6f})")
    if rho == 0:
        return 1
    return int(np.ceil(np.log(tol) / np.log(rho)))
