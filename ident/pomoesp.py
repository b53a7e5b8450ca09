"""PO-MOESP for one experiment, with or without inputs (thesis 2-2-4, 2-1-2).

:func:`po_moesp`
    Ordinary PO-MOESP. With inputs it returns the deterministic model ``(A, B, C, D)``;
    with ``u`` of zero columns it is output-only PO-MOESP and returns ``(A, C)`` plus a
    Kalman gain ``K`` and innovation covariance, i.e. the innovation model
    ``x(k+1) = A x(k) + K e(k)``, ``y(k) = C x(k) + e(k)`` (the ``K`` that ``dmodpo``
    gives in Listing B.19 line 175, which Eqs. 2-1/2-2 need).
:func:`po_moesp_output_only`
    The innovation model of a stationary output sequence as the noise-generating model
    needs it (Listing B.19 l. 145-182): :func:`po_moesp` with an input of zero columns,
    plus the per-channel scaling to unit variance, the order from the singular values of
    ``R_32`` (:func:`output_only_singular_values`, thesis Figure 2-2; chosen by
    :func:`candidate_orders` / :func:`select_order`), and the refusal of models that are
    unstable or not invertible. Returns an :class:`OutputOnlyModel`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ident.bd import bd_compressed, bd_regression
from ident.checks import as_signal
from ident.compress import compress
from ident.factorise import local_factorisation
from ident.hankel import hankel_gramian
from ident.shift import StabilityWarning, ac_from_observability

__all__ = [
    "KalmanGainWarning",
    "OutputOnlyModel",
    "PoMoespResult",
    "candidate_orders",
    "output_only_singular_values",
    "po_moesp",
    "po_moesp_output_only",
    "select_order",
]


class KalmanGainWarning(UserWarning):
    """The Riccati solve failed; ``K`` is the suboptimal regression gain ``S R^-1``."""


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
    stabilising solution, ``K = S_wv R_v^{-1}`` (the regression of ``w`` on ``v``) with a
    :class:`KalmanGainWarning` that names the reason; a singular ``R_v`` raises
    ``ValueError``.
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
    except (np.linalg.LinAlgError, ValueError) as exc:
        warnings.warn(
            f"the Riccati equation of the Kalman gain has no stabilising solution ({exc}); "
            "using K = S R^-1, the regression of the state residual on the output "
            "residual, which is not the optimal (steady-state) gain: check A - K C, or "
            "choose another order",
            KalmanGainWarning,
            stacklevel=3,
        )
        re = r
        try:
            k = sla.solve(r, sw.T, assume_a="pos").T
        except np.linalg.LinAlgError:
            raise ValueError(
                "the output residual covariance R of the output-only model is singular "
                f"(eigenvalues {np.round(np.linalg.eigvalsh(r), 12).tolist()}): the outputs "
                "are (nearly) noise-free or linearly dependent, so no Kalman gain exists"
            ) from None
    return k, (re + re.T) / 2


def po_moesp(
    u: np.ndarray,
    y: np.ndarray,
    s: int,
    order: int,
    *,
    bd: str = "regression",
    stabilize: bool = True,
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
    bd : {"regression", "compressed"}
        ``(B, D)`` by Algorithm 2 (regression with an initial state, Eqs. 2-70 .. 2-76;
        the default, as in :func:`ident.roving.identify_roving`: it minimises the
        simulation error given ``(A, C)``, and on measured single-setup data Algorithm 1
        gave 0 % VAF where it gave 94 %) or Algorithm 1 (compressed data, Eq. 2-66, the
        thesis' choice). Ignored without inputs.
    stabilize : bool
        Move eigenvalues of an unstable ``A`` just inside the unit circle (Listing B.27;
        warns, naming every moved pole). Default True, as in
        :func:`ident.roving.identify_roving`; False returns ``A`` as estimated.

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

    Warns
    -----
    KalmanGainWarning
        Output-only: the Riccati equation of ``K`` has no stabilising solution (the
        reason is named), so ``K = S R^-1`` is returned instead.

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


@dataclass(frozen=True)
class OutputOnlyModel:
    """Innovation model ``x+ = A x + K e, y = C x + e`` from output-only PO-MOESP.

    Attributes
    ----------
    a, c, k : ndarray
        State-space matrices (physical output units).
    noise_cov : ndarray, shape (l, l)
        Covariance of the innovation ``e``.
    singular_values : ndarray, shape (s l,)
        Singular values of ``R_32`` (thesis Figure 2-2), outputs scaled to unit variance.
    order : int
    block_rows : int
    """

    a: np.ndarray
    c: np.ndarray
    k: np.ndarray
    noise_cov: np.ndarray
    singular_values: np.ndarray
    order: int
    block_rows: int


def candidate_orders(
    singular_values: np.ndarray, max_order: int, gap_ratio: float = 0.7
) -> list[int]:
    """Orders at which the singular values show a near-largest gap, highest first.

    Parameters
    ----------
    singular_values : array_like, shape (q,)
        Descending singular values (thesis Figure 2-2).
    max_order : int
        Largest order considered.
    gap_ratio : float
        A gap counts if it is at least this fraction of the largest one.

    Returns
    -------
    list of int
        Every ``n <= max_order`` with
        :math:`\\log(\\sigma_n/\\sigma_{n+1}) \\ge \\rho \\max_m \\log(\\sigma_m/\\sigma_{m+1})`,
        in descending order.

    Notes
    -----
    Output-only singular values have no clear noise floor: they decay gradually after the
    "signal" ones, often in steps (Figure 2-2). The single largest gap is fragile (on the
    reference process it is at 8 or at 14 depending on the realisation, and 8 misses the
    low-frequency resonances by 12 dB), while one step too many only costs states; hence
    the highest of the nearly-largest gaps comes first.
    """
    sv = np.asarray(singular_values, dtype=float)
    if sv.ndim != 1 or sv.size < 2 or np.any(sv < 0) or np.any(np.diff(sv) > 0):
        raise ValueError("singular_values must be a descending 1-D array of length >= 2")
    if isinstance(max_order, bool) or int(max_order) != max_order or max_order < 1:
        raise ValueError(f"max_order must be a positive integer, got {max_order}")
    if not 0 < gap_ratio <= 1:
        raise ValueError(f"gap_ratio must lie in (0, 1], got {gap_ratio}")
    top = min(int(max_order), sv.size - 1)
    floor = np.finfo(float).tiny
    gaps = np.log(np.maximum(sv[:top], floor)) - np.log(np.maximum(sv[1 : top + 1], floor))
    return [int(i) + 1 for i in np.flatnonzero(gaps >= gap_ratio * gaps.max())[::-1]]


def select_order(singular_values: np.ndarray, max_order: int, gap_ratio: float = 0.7) -> int:
    """The first of :func:`candidate_orders`: the highest order with a near-largest gap."""
    return candidate_orders(singular_values, max_order, gap_ratio)[0]


def output_only_singular_values(y: np.ndarray, s: int) -> np.ndarray:
    """Singular values of ``R_32`` for output-only PO-MOESP (``dordpo``, Figure 2-2).

    Parameters
    ----------
    y : array_like, shape (N, l)
    s : int
        Block rows of past and future.

    Returns
    -------
    ndarray, shape (s l,)

    Notes
    -----
    With the Cholesky factor ``L`` of the Gramian of ``[Y_p; Y_f]``
    (:func:`ident.hankel.hankel_gramian`, no Hankel matrix formed), ``L_21 Q_1 = Y_f/Y_p``
    and its singular values are those of the projection whose column space is the
    extended observability matrix.
    """
    y = as_signal("y", y)
    if isinstance(s, bool) or int(s) != s or s < 2:
        raise ValueError(f"s must be an integer >= 2, got {s}")
    s = int(s)
    sl = s * y.shape[1]
    gram = hankel_gramian(y - y.mean(axis=0), 2 * s) / (y.shape[0] - 2 * s + 1)
    try:
        lower = sla.cholesky(gram, lower=True)
    except sla.LinAlgError:
        raise ValueError(
            "the Gramian of the output Hankel matrix is not positive definite: the outputs "
            "are linearly dependent or s is too large for the data"
        ) from None
    return sla.svd(lower[sl:, :sl], compute_uv=False)


def _innovation_model(
    yn: np.ndarray, s: int, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, C, K, innovation covariance)`` of order ``n``, refused unless usable.

    Raises
    ------
    ValueError
        If :func:`po_moesp` warns that ``A`` is unstable, or ``A`` or the predictor
        ``A - K C`` is not stable (the model could not serve Eq. 2-2).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error", StabilityWarning)
        try:
            # Unstabilised: the candidate search keeps the first order that is stable.
            res = po_moesp(np.zeros((yn.shape[0], 0)), yn, s, n, stabilize=False)
        except StabilityWarning as exc:
            raise ValueError(f"order {n}: {exc}") from None
    a, c, k = res.A, res.C, res.K
    rho_a = np.max(np.abs(np.linalg.eigvals(a)))
    rho = np.max(np.abs(np.linalg.eigvals(a - k @ c)))
    if rho_a >= 1 or rho >= 1:
        raise ValueError(
            f"order {n}: the innovation model is not stable and minimum phase (spectral "
            f"radius of A {rho_a:.4f}, of A - K C {rho:.4f})"
        )
    return a, c, k, res.innovation_cov


def po_moesp_output_only(
    y: np.ndarray,
    s: int,
    order: int | None = None,
    *,
    max_order: int | None = None,
    gap_ratio: float = 0.7,
) -> OutputOnlyModel:
    """Output-only PO-MOESP: innovation model of a stationary sequence (Listing B.19 l.145-182).

    Parameters
    ----------
    y : array_like, shape (N, l)
        Output sequence.
    s : int
        Block rows of the past and of the future Hankel matrix.
    order : int, optional
        Model order. By default the orders of :func:`candidate_orders` are tried, highest
        first, and the first that gives a stable model with a stable predictor is kept
        (a model that is not both cannot serve Eq. 2-2).
    max_order : int, optional
        Upper bound for the automatic order (default ``s l // 2``).
    gap_ratio : float
        See :func:`candidate_orders`.

    Returns
    -------
    OutputOnlyModel

    Raises
    ------
    ValueError
        On too short data, or when the model of the given order (or of every candidate
        order) is not stable or its predictor ``A - K C`` is not stable (not invertible,
        so Eq. 2-2 would diverge); the message lists the spectral radii.

    Notes
    -----
    Each channel is scaled to unit variance (so nothing depends on the units), the order
    is chosen from :func:`output_only_singular_values`, and ``(A, C, K)`` come from
    :func:`ident.po_moesp` with an input of zero columns: ``(A, C)`` by shift invariance of
    the estimated observability matrix and ``K`` from the Riccati equation of the
    state-sequence residual covariances (the ``dordpo``/``dmodpo`` pair of the thesis).
    The scaling is undone on the result: ``C <- S C``, ``K <- K S^{-1}``.

    References
    ----------
    M. Verhaegen, Automatica 30(1), 1994; P. van Overschee, B. De Moor, "Subspace
    Identification for Linear Systems", 1996; thesis 2-1-2.
    """
    y = as_signal("y", y)
    if isinstance(s, bool) or int(s) != s or s < 2:
        raise ValueError(f"s must be an integer >= 2, got {s}")
    s = int(s)
    n_samples, l = y.shape
    if n_samples < 20 * s * l:
        raise ValueError(
            f"y has {n_samples} samples; output-only PO-MOESP with s = {s} block rows and "
            f"{l} outputs needs at least {20 * s * l}"
        )
    scale = np.std(y, axis=0)
    if np.any(scale == 0):
        raise ValueError("y has a constant channel")
    yn = (y - y.mean(axis=0)) / scale
    sv = output_only_singular_values(yn, s)
    if order is None:
        top = max_order if max_order is not None else s * l // 2
        orders = [n for n in candidate_orders(sv, top, gap_ratio) if n <= (s - 1) * l]
    else:
        if isinstance(order, bool) or int(order) != order or not 1 <= order <= (s - 1) * l:
            raise ValueError(f"order must be an integer in [1, {(s - 1) * l}], got {order}")
        orders = [int(order)]
    failures = []
    for n in orders:
        try:
            a, c, k, cov = _innovation_model(yn, s, n)
            break
        except ValueError as exc:
            failures.append(str(exc))
    else:
        raise ValueError("; ".join(failures))
    d_scale = np.diag(scale)
    return OutputOnlyModel(
        a=a,
        c=d_scale @ c,
        k=k / scale[None, :],
        noise_cov=d_scale @ cov @ d_scale,
        singular_values=sv,
        order=n,
        block_rows=s,
    )
