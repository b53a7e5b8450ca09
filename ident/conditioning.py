"""Unit-invariant input scaling and reported stabilisation for the roving pipeline.

Two defaults of :func:`ident.identify_roving` (issue 14) that the thesis did by hand in
Listing B.27: a static scaling of the data so that no channel's units decide the fit
(the outputs' scaling is :mod:`ident.weighting`; the inputs' is here), and the
projection of unstable eigenvalues of ``A`` inside the unit circle, reported pole by
pole so that a user sees what moved and how far.
"""

from __future__ import annotations

import warnings

import numpy as np

from ident.shift import StabilityWarning, ac_from_observability, stabilize
from ident.validation import moved_poles_message

__all__ = ["input_weights_of", "stable_ac"]


def input_weights_of(u: np.ndarray, input_weights: object) -> np.ndarray:
    """Scale of every input column: ``1 / RMS`` (``"rms"``), ones (``None``) or given.

    Parameters
    ----------
    u : ndarray, shape (N, m)
        The input sequence.
    input_weights : "rms", None or array_like of m positive values

    Returns
    -------
    ndarray, shape (m,)
        ``v`` with the identification run on ``u diag(v)``; the model is compensated as
        ``B = B_s diag(v)``, ``D = D_s diag(v)`` (the input counterpart of Listing B.27's
        output weights). Unactuated (all-zero) columns get 1.

    Raises
    ------
    ValueError
        An unknown string, a wrong count, or non-positive or non-finite values.
    """
    m = u.shape[1]
    if isinstance(input_weights, str):
        if input_weights != "rms":
            raise ValueError(
                f"input_weights must be None, 'rms' or an array, got {input_weights!r}"
            )
        rms = np.sqrt(np.mean(u**2, axis=0)) if u.shape[0] else np.zeros(m)
        # Unactuated (all-zero) inputs are dropped by the compression; keep them at 1.
        return np.where(rms > 0, 1.0 / np.where(rms > 0, rms, 1.0), 1.0)
    if input_weights is None:
        return np.ones(m)
    v = np.asarray(input_weights, dtype=float).ravel()
    if v.size != m:
        raise ValueError(f"input_weights must have m = {m} entries, got {v.size}")
    if not np.all(np.isfinite(v) & (v > 0)):
        raise ValueError("input_weights must be finite and positive")
    return v


def stable_ac(
    os_ord: np.ndarray, lv: int, stabilize_a: bool, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(A, C)`` by shift invariance, unstable poles moved as Listing B.27 and reported.

    Parameters
    ----------
    os_ord : ndarray, shape (s lv, n)
        Ordinary extended observability matrix (:func:`ident.ac_from_observability`).
    lv : int
        Virtual outputs.
    stabilize_a : bool
        Move eigenvalues with ``|z| >= 1`` radially to ``1 - 1e-8``
        (:func:`ident.shift.stabilize`, Listing B.27 lines 106-112).
    dt : float
        Sample time in seconds, for the frequencies in the warning.

    Returns
    -------
    A, C : ndarray

    Warns
    -----
    StabilityWarning
        When the estimate is unstable: with ``stabilize_a`` one entry per moved pole
        (frequency, ``|z|`` before and after), else the spectral radius and the count.
        Called from :func:`ident.identify_roving`, the warning points at its caller.
    """
    with warnings.catch_warnings():
        # ac_from_observability's own warning gives the spectral radius only; the one
        # below says which poles moved and how far.
        warnings.simplefilter("ignore", StabilityWarning)
        a, c = ac_from_observability(os_ord, lv)
    z = np.linalg.eigvals(a) if a.size else np.zeros(0)
    if not np.any(np.abs(z) >= 1):
        return a, c
    rho = float(np.max(np.abs(z)))
    if not stabilize_a:
        warnings.warn(
            f"estimated A is unstable (spectral radius {rho:.6g}, "
            f"{int(np.sum(np.abs(z) >= 1))} eigenvalues on or outside the unit circle): "
            "its simulation diverges; pass stabilize=True (the default) to move them "
            "inside the unit circle (Listing B.27)",
            StabilityWarning,
            stacklevel=3,
        )
        return a, c
    a_st = stabilize(a)
    warnings.warn(
        f"estimated A was unstable (spectral radius {rho:.6g}); moved radially to "
        f"|z| = 1 - 1e-8 before (B, D) (Listing B.27): {moved_poles_message(a, a_st, dt)}. "
        "Many or far-moved poles mean the order or s does not fit the data",
        StabilityWarning,
        stacklevel=3,
    )
    return a_st, c
