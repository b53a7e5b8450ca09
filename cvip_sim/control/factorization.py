"""Inner-outer and outer-inner factorisation, and the state-space pseudo-inverse.

Listings B.16 (``ssIO``), B.17 (``ssOI``) and B.18 (``sspinv``) of the thesis, for stable
discrete-time ``control.StateSpace`` systems.

The thesis obtains the outer factor from MATLAB's ``spectralfact`` and the inner factor
as ``minreal(sys / sys_outer)``. Here both factors come from one discrete algebraic
Riccati equation (DARE), share the state matrix of the system, and need no minimal
realisation step. The DARE is solved by :func:`scipy.linalg.solve_discrete_are`, whose
extended-pencil (generalised Schur) method also handles the *singular* case
``D^T D`` not invertible, e.g. a plant with input delays (``D = 0``). The result is checked
(residual, positive definite ``R + B^T X B``, stable closed loop), so a failure raises
instead of returning a wrong factor.
"""

from __future__ import annotations

import warnings

import control
import numpy as np
from scipy import linalg

from cvip_sim.control.realization import diagonal_scaling
from cvip_sim.control.statespace import (
    make_ss,
    matrices,
    require_stable,
    sampling_time,
    transpose,
)

__all__ = ["inner_outer", "outer_inner", "pinv", "static_pinv"]


def inner_outer(
    sys: control.StateSpace, *, name: str = "io"
) -> tuple[control.StateSpace, control.StateSpace]:
    """Inner-outer factorisation ``G = G_i G_o`` (Listing B.16, ``ssIO``).

    Parameters
    ----------
    sys : control.StateSpace
        Stable discrete-time ``G`` of size ``p x m`` with ``p >= m``, full column rank on
        the unit circle (no transmission zeros on ``|z| = 1``).
    name : str
        Prefix of the intermediate signal names (outputs of ``G_o``): ``"<name>_1"``, ...

    Returns
    -------
    inner : control.StateSpace
        ``G_i`` (p x m), ``G_i~ G_i = I``; outputs named as those of ``G``.
    outer : control.StateSpace
        ``G_o`` (m x m), stable with a stable inverse (poles and zeros inside the unit
        disk); inputs named as those of ``G``.

    Raises
    ------
    ValueError
        Continuous-time or unstable ``G``, a wide ``G`` (use :func:`outer_inner`), or
        zeros on the unit circle / rank deficiency (no stabilising DARE solution). Zeros
        at ``z = 1`` are typical of acceleration outputs; regularise the problem (e.g.
        stack a small control-effort weight under ``G``).

    Notes
    -----
    With ``X`` the stabilising solution of

    .. math::

        X = A^T X A + C^T C - (A^T X B + C^T D) R^{-1} (B^T X A + D^T C),
        \\quad R = D^T D + B^T X B,

    ``F = R^{-1}(B^T X A + D^T C)`` and ``R = L L^T`` (Cholesky),
    ``G_o = (A, B, L^T F, L^T)`` and ``G_i = (A - B F, B L^{-T}, C - D F, D L^{-T})``.
    Then ``G~ G = G_o~ G_o`` and ``A - B F`` (the zeros of ``G_o``) is stable.

    References
    ----------
    R. Fraanje, "Robust and fast schemes in broadband active noise and vibration
    control", PhD thesis, University of Twente, 2004 (ref. [4] of the thesis).
    """
    dt = sampling_time(sys, "inner_outer: sys")
    require_stable(sys, "inner_outer: sys")
    p, m = sys.noutputs, sys.ninputs
    if p < m:
        raise ValueError(
            f"inner_outer: sys is wide ({p} outputs < {m} inputs); G~G is singular, "
            "use outer_inner instead"
        )
    A, B, C, D = matrices(diagonal_scaling(sys))
    n = A.shape[0]
    inner_names = [f"{name}_{i + 1}" for i in range(m)]
    if n == 0:
        Q, R = np.linalg.qr(D)
        _check_rank(R, "inner_outer: D")
        sign = np.sign(np.diag(R))
        return (
            make_ss(
                np.zeros((0, 0)),
                np.zeros((0, m)),
                np.zeros((p, 0)),
                Q * sign,
                dt,
                inputs=inner_names,
                outputs=list(sys.output_labels),
            ),
            make_ss(
                np.zeros((0, 0)),
                np.zeros((0, m)),
                np.zeros((m, 0)),
                sign[:, None] * R,
                dt,
                inputs=list(sys.input_labels),
                outputs=inner_names,
            ),
        )
    _require_full_column_rank_on_circle(A, B, C, D, dt)
    X = _solve_spectral_dare(A, B, C, D)
    R = D.T @ D + B.T @ X @ B
    R = 0.5 * (R + R.T)
    try:
        L = linalg.cholesky(R, lower=True)
    except linalg.LinAlgError as exc:
        raise ValueError(
            "inner_outer: R = D^T D + B^T X B is not positive definite: sys is not of full "
            "column rank on the unit circle"
        ) from exc
    F = linalg.cho_solve((L, True), B.T @ X @ A + D.T @ C)
    Acl = A - B @ F
    rho = np.max(np.abs(linalg.eigvals(Acl)))
    if rho >= 1.0 - 1e-10:
        raise ValueError(
            f"inner_outer: no stabilising DARE solution (zeros of G at |z| = {rho:.10g}); "
            "sys has transmission zeros on the unit circle, regularise the problem"
        )
    Lt = L.T
    Lt_inv_T = linalg.solve_triangular(L, np.eye(m), lower=True).T  # L^{-T}
    outer = make_ss(A, B, Lt @ F, Lt, dt, inputs=list(sys.input_labels), outputs=inner_names)
    inner = make_ss(
        Acl,
        B @ Lt_inv_T,
        C - D @ F,
        D @ Lt_inv_T,
        dt,
        inputs=inner_names,
        outputs=list(sys.output_labels),
    )
    return inner, outer


def outer_inner(
    sys: control.StateSpace, *, name: str = "oi"
) -> tuple[control.StateSpace, control.StateSpace]:
    """Outer-inner (co-outer, co-inner) factorisation ``G = G_co G_ci`` (Listing B.17).

    Parameters
    ----------
    sys : control.StateSpace
        Stable ``G`` of size ``p x m`` with ``p <= m``, full row rank on the unit circle.
    name : str
        Prefix of the intermediate signal names (inputs of ``G_co``).

    Returns
    -------
    outer : control.StateSpace
        ``G_co`` (p x p), stable with a stable inverse; outputs named as those of ``G``.
    inner : control.StateSpace
        ``G_ci`` (p x m), ``G_ci G_ci~ = I``; inputs named as those of ``G``.

    Raises
    ------
    ValueError
        As :func:`inner_outer`, for the transposed system.

    Notes
    -----
    ``G^T = G_i' G_o'`` (inner-outer of the transpose) gives ``G_co = G_o'^T`` and
    ``G_ci = G_i'^T``, exactly the ``spectralfact(sys.', [])`` route of Listing B.17.
    """
    sampling_time(sys, "outer_inner: sys")
    if sys.noutputs > sys.ninputs:
        raise ValueError(
            f"outer_inner: sys is tall ({sys.noutputs} outputs > {sys.ninputs} inputs); "
            "use inner_outer instead"
        )
    inner_t, outer_t = inner_outer(transpose(sys), name=name)
    return transpose(outer_t), transpose(inner_t)


def _solve_spectral_dare(A, B, C, D) -> np.ndarray:
    Q = C.T @ C
    R = D.T @ D
    S = C.T @ D
    try:
        X = linalg.solve_discrete_are(A, B, Q, R, s=S)
    except (linalg.LinAlgError, ValueError) as exc:
        raise ValueError(
            "inner_outer: the Riccati equation has no stabilising solution "
            f"({exc}); sys has transmission zeros on the unit circle or is not of full "
            "column normal rank, regularise the problem"
        ) from exc
    X = 0.5 * (X + X.T)
    G = R + B.T @ X @ B
    K = B.T @ X @ A + S.T
    residual = A.T @ X @ A - X + Q - K.T @ np.linalg.lstsq(G, K, rcond=None)[0]
    scale = max(np.linalg.norm(Q), np.linalg.norm(X), 1e-300)
    if not np.all(np.isfinite(X)) or np.linalg.norm(residual) > 1e-6 * scale:
        raise ValueError(
            "inner_outer: inaccurate Riccati solution (relative residual "
            f"{np.linalg.norm(residual) / scale:.2e}); the spectral factorisation is "
            "numerically singular, regularise the problem"
        )
    return X


#: Points of the unit circle where the column rank of ``G`` is checked: ``z = 1`` and
#: ``z = -1``, where acceleration outputs, charge amplifiers and differences put their
#: zeros, and a coarse grid between them that gives the gain scale.
_RANK_POINTS = np.exp(1j * np.pi * np.linspace(0.0, 1.0, 33))
#: ``sigma_min(G(z)) / max_z sigma_max(G(z))`` below which ``G`` counts as rank deficient.
_RANK_RTOL = 1e-10


def _require_full_column_rank_on_circle(A, B, C, D, dt: float) -> None:
    """Raise if ``G(z)`` loses column rank at a point of :data:`_RANK_POINTS`.

    The DARE alone does not tell: with a double zero at ``z = 1`` (an acceleration output
    and a second-difference weight) rounding splits it into two zeros ``1 - O(1e-8)``
    inside the disk, and the Riccati solver returns a "stabilising" solution whose outer
    factor has an inverse of gain ``1e16`` (seen with scipy 1.17: the residual and the
    spectral-radius checks below both pass).
    """
    n = A.shape[0]
    eye = np.eye(n)
    sv = np.array(
        [
            np.linalg.svd(C @ linalg.solve(z * eye - A, B) + D, compute_uv=False)
            for z in _RANK_POINTS
        ]
    )
    scale = sv.max()
    worst = int(np.argmin(sv[:, -1]))
    if not np.isfinite(scale) or sv[worst, -1] <= _RANK_RTOL * scale:
        f = np.angle(_RANK_POINTS[worst]) / (2 * np.pi * dt)
        raise ValueError(
            f"inner_outer: sys loses column rank on the unit circle at {f:.4g} Hz "
            f"(smallest singular value {sv[worst, -1]:.3g} against a peak "
            f"of {scale:.3g}): it has transmission zeros on the unit circle, regularise "
            "the problem"
        )


def _check_rank(R: np.ndarray, label: str) -> None:
    d = np.abs(np.diag(R))
    if d.size and (d.min() <= 1e-12 * max(d.max(), 1e-300)):
        raise ValueError(f"{label} is rank deficient (diagonal of R in its QR: {d})")


def static_pinv(D: np.ndarray, *, cond_warn: float = 1e4) -> np.ndarray:
    """Pseudo-inverse of a full-rank matrix by QR and a triangular solve.

    Raises
    ------
    ValueError
        If ``D`` is rank deficient (condition number above 1e12).

    Warns
    -----
    RuntimeWarning
        Condition number above ``cond_warn`` (Listing B.18 warns at 1e4).
    """
    D = np.atleast_2d(np.asarray(D, dtype=float))
    p, m = D.shape
    if p == 0 or m == 0:
        raise ValueError(f"static_pinv: D is empty, shape {D.shape}")
    sv = np.linalg.svd(D, compute_uv=False)
    cond = sv[0] / sv[-1] if sv[-1] > 0 else np.inf
    if cond > 1e12:
        raise ValueError(
            f"static_pinv: D is rank deficient (singular values {sv}); a state-space "
            "pseudo-inverse needs a full-rank feedthrough"
        )
    if cond > cond_warn:
        warnings.warn(
            f"D is badly conditioned, singular values: {sv}", RuntimeWarning, stacklevel=3
        )
    if p >= m:
        Q, R = np.linalg.qr(D)
        return linalg.solve_triangular(R, Q.T, lower=False)
    Q, R = np.linalg.qr(D.T)
    return Q @ linalg.solve_triangular(R, np.eye(p), lower=False, trans="T")


def pinv(sys: control.StateSpace) -> control.StateSpace:
    """State-space pseudo-inverse (Listing B.18, ``sspinv``).

    Parameters
    ----------
    sys : control.StateSpace
        Discrete-time ``G = (A, B, C, D)`` with a full-rank ``D``.

    Returns
    -------
    control.StateSpace
        ``G^+ = (A - B D^+ C, B D^+, -D^+ C, D^+)`` with ports swapped. For a tall ``D``
        (full column rank) ``G^+ G = I``; for a wide one ``G G^+ = I``; for a square one it
        is the inverse. It is stable exactly when ``A - B D^+ C`` is, e.g. for an outer
        factor.

    Raises
    ------
    ValueError
        Continuous-time system or rank-deficient ``D``.
    """
    dt = sampling_time(sys, "pinv: sys")
    A, B, C, D = matrices(sys)
    Dp = static_pinv(D)
    return make_ss(
        A - B @ Dp @ C,
        B @ Dp,
        -Dp @ C,
        Dp,
        dt,
        inputs=list(sys.output_labels),
        outputs=list(sys.input_labels),
    )
