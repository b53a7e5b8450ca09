"""Ordinary PO-MOESP for one experiment, with or without inputs (thesis 2-2-4, 2-1).

With inputs it returns the deterministic model ``(A, B, C, D)``; with ``u`` of zero
columns it is output-only PO-MOESP and returns ``(A, C)`` plus a Kalman gain ``K`` and
innovation covariance, i.e. the innovation model ``x(k+1) = A x(k) + K e(k)``,
``y(k) = C x(k) + e(k)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ident.bd import bd_compressed, bd_regression
from ident.compress import compress
from ident.factorise import local_factorisation
from ident.hankel import hankel_gramian
from ident.shift import ac_from_observability

__all__ = ["PoMoespResult", "po_moesp"]


@dataclass(frozen=True)
class PoMoespResult:
    """Result of :func:`po_moesp`.

    Attributes
    ----------
    A, B, C, D : ndarray
        Model matrices (``B`` is ``(n, 0)`` and ``D`` is ``(l, 0)`` without inputs;
        rows/columns of unactuated inputs are zero).
    singular_values : ndarray
        Singular values of the compressed data matrix ``R_{52:54}`` (Eq. 2-21), for
        order selection.
    K : ndarray or None
        Kalman gain ``(n, l)`` of the innovation model; estimated for output-only data,
        ``None`` when there are inputs.
    innovation_cov : ndarray or None
        Covariance ``(l, l)`` of the innovation ``e``; with ``K``.
    s, order : int
        Settings used.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    singular_values: np.ndarray
    K: np.ndarray | None
    innovation_cov: np.ndarray | None
    s: int
    order: int

    def __iter__(self):
        """Unpack as ``A, B, C, D, singular_values``."""
        return iter((self.A, self.B, self.C, self.D, self.singular_values))


def _kalman_output_only(
    y: np.ndarray, s: int, l11: np.ndarray, fac_sigma_vt: np.ndarray, a: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Kalman gain and innovation covariance from the estimated state sequence.

    The states ``x(k+s) = M [y(k); ...; y(k+s-1)]`` with ``M = Sigma_n V_n^T L_11^{-1}``
    (projection of the future on the past, in the basis of ``U_n``) and
    ``x(k+s+1) = M [y(k+1); ...; y(k+s)]`` are linear in the window
    ``[y(k); ...; y(k+s)]``, so the covariances of the residuals
    ``w = x(k+s+1) - A x(k+s)`` and ``v = y(k+s) - C x(k+s)`` follow from the Hankel
    Gramian with ``s + 1`` block rows. ``K`` solves the Riccati equation of
    ``(A, C, Q_w, S_wv, R_v)`` [Van Overschee & De Moor 1996, §4.3]; if it has no
    stabilising solution, ``K = S_wv R_v^{-1}`` (the regression of ``w`` on ``v``).
    """
    n = a.shape[0]
    l = c.shape[0]
    m_map = sla.solve_triangular(l11, fac_sigma_vt.T, trans="T", lower=True, check_finite=False).T
    g = hankel_gramian(y, s + 1) / (y.shape[0] - s)
    tx = np.zeros((n, (s + 1) * l))
    tx[:, l:] += m_map
    tx[:, : s * l] -= a @ m_map
    ty = np.zeros((l, (s + 1) * l))
    ty[:, : s * l] = -c @ m_map
    ty[:, s * l :] = np.eye(l)
    q = tx @ g @ tx.T
    sw = tx @ g @ ty.T
    r = ty @ g @ ty.T
    q, r = (q + q.T) / 2, (r + r.T) / 2
    try:
        p = sla.solve_discrete_are(a.T, c.T, q, r, s=sw)
        re = c @ p @ c.T + r
        k = sla.solve(re, (a @ p @ c.T + sw).T, assume_a="pos").T
    except (np.linalg.LinAlgError, ValueError):
        re = r
        k = sla.solve(r, sw.T, assume_a="pos").T
    return k, (re + re.T) / 2


def po_moesp(
    u: np.ndarray,
    y: np.ndarray,
    s: int,
    order: int,
    *,
    bd: str = "compressed",
    stabilize: bool = False,
) -> PoMoespResult:
    """Identify a state-space model from one experiment with PO-MOESP.

    Parameters
    ----------
    u : array_like, shape (N, m)
        Input; ``m = 0`` columns (``np.zeros((N, 0))``) for output-only identification.
        Identically zero columns (unactuated inputs) are excluded and get zero columns
        in ``B`` and ``D``.
    y : array_like, shape (N, l)
        Output.
    s : int
        Block rows of past and future (``s > order / l``).
    order : int
        Model order ``n``, ``1 <= n <= (s - 1) l``.
    bd : {"compressed", "regression"}
        ``(B, D)`` by Algorithm 1 (compressed data, Eq. 2-66) or Algorithm 2 (regression
        with an initial state, Eqs. 2-70 .. 2-76). Ignored without inputs.
    stabilize : bool
        Move eigenvalues of an unstable ``A`` just inside the unit circle (warns).

    Returns
    -------
    PoMoespResult
        Unpacks as ``A, B, C, D, singular_values``; output-only results also carry
        ``K`` and ``innovation_cov``.

    Raises
    ------
    ValueError
        On NaN/inf, mismatched lengths, data too short for ``s``, ``order`` outside
        ``[1, (s-1) l]`` or above the available singular values, or an unknown ``bd``.

    Notes
    -----
    The data matrix of Eq. (2-18) is compressed with the Cholesky factor of its Gramian
    (RQ fallback), the column space of ``R_{52:54} = Y_f Pi_{U_f}^perp Z^T R_22:44^{-T}``
    (Eqs. 2-19 .. 2-21) estimates ``O_s``, and ``(A, C)`` follow by shift invariance.
    This is the thesis' roving implementation with ``l0 = l`` and one experiment.

    References
    ----------
    Verhaegen (1994), Automatica 30(1); Verhaegen & Verdult (2007), Filtering and
    System Identification, §9.6; thesis 2-2-4 and Listings B.21, B.22, B.26.

    Examples
    --------
    >>> import numpy as np
    >>> from ident import po_moesp
    >>> rng = np.random.default_rng(0)
    >>> u = rng.standard_normal((2000, 1))
    >>> y = np.zeros((2000, 1)); x = 0.0
    >>> for k in range(2000):
    ...     y[k] = x; x = 0.9 * x + u[k, 0]
    >>> A, B, C, D, sv = po_moesp(u, y, s=5, order=1)
    >>> round(float(A[0, 0]), 6)
    0.9
    """
    if bd not in ("compressed", "regression"):
        raise ValueError(f"bd must be 'compressed' or 'regression', got {bd!r}")
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if u.ndim != 2 or y.ndim != 2:
        raise ValueError(f"u and y must be 2-D (N, channels), got {u.shape} and {y.shape}")
    if u.shape[0] != y.shape[0]:
        if u.shape[1] == 0:
            u = np.zeros((y.shape[0], 0))
        else:
            raise ValueError(f"u has {u.shape[0]} samples but y has {y.shape[0]}")
    l = y.shape[1]
    if l == 0:
        raise ValueError("y must have at least one output channel")
    if not isinstance(order, int | np.integer) or not 1 <= order <= (s - 1) * l:
        raise ValueError(
            f"order must be an integer in [1, (s-1) l] = [1, {(s - 1) * l}], got {order!r}"
        )
    data = compress(u, [y], s, l)
    fac = local_factorisation(data, 0, order)
    a, c = ac_from_observability(fac.u, l, stabilize_a=stabilize)
    n = a.shape[0]
    m_all = u.shape[1]
    active = data.active_inputs
    b = np.zeros((n, m_all))
    d = np.zeros((l, m_all))
    k_gain = re = None
    if data.m:
        if bd == "compressed":
            b_act, d_act = bd_compressed(a, c, data)
        else:
            b_act, d_act, _ = bd_regression(a, c, u[:, active], [y], l)
        b[:, active] = b_act
        d[:, active] = d_act
    elif m_all == 0:
        l11 = data.r_y[0][data.row("Yp0"), data.col("Yp0")]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", sla.LinAlgWarning)
            k_gain, re = _kalman_output_only(y, s, l11, fac.state(0), a, c)
    return PoMoespResult(a, b, c, d, fac.singular_values, k_gain, re, int(s), int(order))
