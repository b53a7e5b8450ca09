"""Model reduction of stable discrete-time systems by square-root balanced truncation.

The linearised plant has about 200 states (physics, converter filters, charge amplifiers)
and the controllers synthesised on it (thesis 3-2) several hundred; most of those states
barely couple the inputs to the outputs. Balanced truncation keeps the states with the
largest Hankel singular values and comes with an a-priori bound on the error, which makes
the order a choice with a known price.

python-control's ``balred`` would do this, but it needs slycot, which this project does
not ship; the Gramians here come from :func:`cvip_sim.control.statespace.stein`, which
balances ``A`` before scipy's ``solve_discrete_lyapunov`` (unbalanced, scipy's solver
returned wrong Gramians for more than about 10 states of these models).
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg

from cvip_sim.control.realization import balance_states, diagonal_scaling
from cvip_sim.control.statespace import (
    make_ss,
    matrices,
    require_stable,
    sampling_time,
    stein,
)

__all__ = [
    "BalancedReduction",
    "balanced_truncation",
    "drop_slow_modes",
    "gramian_factors",
    "hankel_order",
    "hankel_singular_values",
]


@dataclass(frozen=True)
class BalancedReduction:
    """The result of :func:`balanced_truncation`.

    Attributes
    ----------
    system : control.StateSpace
        The reduced model (same ports and sampling time), in balanced coordinates.
    hankel_singular_values : ndarray
        All Hankel singular values of the original system, descending.
    order : int
        Number of states kept.
    error_bound : float
        ``2 sum_{i > order} sigma_i``: no frequency response error (largest singular
        value of ``G - G_r``) exceeds it.
    """

    system: control.StateSpace
    hankel_singular_values: np.ndarray
    order: int
    error_bound: float


def _psd_factor(gram: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = gram`` for a symmetric positive semi-definite Gramian.

    By the symmetric eigendecomposition, so that numerically singular Gramians (states
    that are not controllable or not observable) need no Cholesky factorisation; rounding
    makes their smallest eigenvalues slightly negative, which are set to zero.
    """
    sym = 0.5 * (gram + gram.T)
    vals, vecs = linalg.eigh(sym)
    return vecs * np.sqrt(np.clip(vals, 0.0, None))[None, :]


def gramian_factors(sys: control.StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """Square-root factors of the controllability and observability Gramians.

    Parameters
    ----------
    sys : control.StateSpace
        Stable discrete-time system ``(A, B, C, D)``.

    Returns
    -------
    lc, lo : ndarray, shape (n, n)
        ``lc lc^T = P`` and ``lo lo^T = Q`` with ``P = A P A^T + B B^T`` and
        ``Q = A^T Q A + C^T C``.

    Raises
    ------
    ValueError
        If ``sys`` is unstable or not discrete-time.
    """
    sampling_time(sys, "gramian_factors: sys")
    require_stable(sys, "gramian_factors: sys")
    A, B, C, _ = matrices(sys)
    P = stein(A, A.T, B @ B.T)
    Q = stein(A.T, A, C.T @ C)
    return _psd_factor(P), _psd_factor(Q)


def hankel_singular_values(sys: control.StateSpace) -> np.ndarray:
    """Hankel singular values ``sigma_i = sqrt(lambda_i(P Q))``, descending.

    Computed as the singular values of ``lo^T lc`` (:func:`gramian_factors`), which avoids
    forming the product ``P Q``. ``sigma_1`` is the Hankel norm, a lower bound of the
    H-infinity norm.

    Raises
    ------
    ValueError
        If ``sys`` is unstable or not discrete-time.
    """
    if sys.nstates == 0:
        sampling_time(sys, "hankel_singular_values: sys")
        return np.zeros(0)
    lc, lo = gramian_factors(_gramian_coordinates(sys))
    return linalg.svd(lo.T @ lc, compute_uv=False)


def _gramian_coordinates(sys: control.StateSpace) -> control.StateSpace:
    """The realisation whose Gramian factors :func:`gramian_factors` can resolve.

    :func:`_psd_factor` keeps a Gramian's eigenvalues only down to rounding of its
    largest one, so the factors resolve ``sigma_i^2 = lambda_i(P Q)`` only where
    neither ``P`` nor ``Q`` is small in the direction that carries it. Balancing ``A``
    alone left the scaled generalised plant of :func:`cvip_sim.control.problem.cvip_problem`
    (43 states) with ``||lc|| = 1.8`` against ``||lo|| = 4.8e6``: ``P`` and ``Q`` 13 decades
    apart, the Hankel singular values wrong from the 29th on (the 32nd 86 times too
    large) and the truncation 12 times its bound at order 30 (``rtol = 1e-4``).
    :func:`cvip_sim.control.realization.diagonal_scaling` makes the Gramians' diagonals
    equal by an exact power-of-two scaling (after the same balancing of ``A``); there the
    factors have norms 5.8 and 5.3 and every order keeps its bound.
    """
    return diagonal_scaling(balance_states(sys))


def hankel_order(hsv: np.ndarray, rtol: float) -> int:
    """Smallest order whose truncation bound is at most ``rtol`` times the Hankel norm.

    Parameters
    ----------
    hsv : array_like
        Hankel singular values, descending (:func:`hankel_singular_values`).
    rtol : float
        Allowed bound ``2 sum_{i > r} sigma_i <= rtol sigma_1``, in ``(0, 2 n)``.

    Returns
    -------
    int
        The order ``r`` (0 for a system without states or with ``sigma_1 = 0``).

    Raises
    ------
    ValueError
        If ``hsv`` is not a descending 1-D array of finite non-negative values, or
        ``rtol`` is not positive and finite.
    """
    s = np.asarray(hsv, dtype=float)
    if s.ndim != 1 or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError("hankel_order: hsv must be a 1-D array of finite values >= 0")
    if np.any(np.diff(s) > 1e-12 * max(s[0] if s.size else 0.0, 1e-300)):
        raise ValueError("hankel_order: hsv must be in descending order")
    if not (np.isfinite(rtol) and rtol > 0):
        raise ValueError(f"hankel_order: rtol must be finite and > 0, got {rtol!r}")
    if s.size == 0 or s[0] == 0:
        return 0
    # tail[r] = 2 sum_{i >= r} sigma_i (0-based), the bound when r states are kept.
    tail = 2.0 * np.concatenate([np.cumsum(s[::-1])[::-1], [0.0]])
    return int(np.argmax(tail <= rtol * s[0]))


def balanced_truncation(
    sys: control.StateSpace,
    order: int | None = None,
    *,
    rtol: float | None = None,
) -> BalancedReduction:
    """Reduce a stable discrete-time system by square-root balanced truncation.

    Parameters
    ----------
    sys : control.StateSpace
        Stable discrete-time system.
    order : int, optional
        Number of states to keep, ``0 <= order <= n``.
    rtol : float, optional
        Instead of ``order``: keep the fewest states whose error bound is at most
        ``rtol`` times the Hankel norm ``sigma_1`` (:func:`hankel_order`). Exactly one of
        ``order`` and ``rtol`` must be given.

    Returns
    -------
    BalancedReduction
        The reduced system and the Hankel singular values, order and error bound.

    Raises
    ------
    ValueError
        Unstable or continuous-time ``sys``; neither or both of ``order`` and ``rtol``;
        ``order`` outside ``[0, n]``.
    TypeError
        ``order`` not an int.

    Notes
    -----
    With ``P = lc lc^T``, ``Q = lo lo^T`` and the SVD ``lo^T lc = U Sigma V^T``, the
    projections ``T_r = lc V_r Sigma_r^{-1/2}`` and ``T_l = Sigma_r^{-1/2} U_r^T lo^T``
    satisfy ``T_l T_r = I`` and give the balanced truncation
    ``(T_l A T_r, T_l B, C T_r, D)`` without ever forming the balancing transformation
    of the discarded part (Laub et al. 1987; Tombs and Sreedhar 1987). Its Gramians are
    both ``Sigma_r``; it is stable when ``sigma_r > sigma_{r+1}``, and (Al-Saggaf and
    Franklin 1987, Enns 1984)

    .. math::

        \\| G - G_r \\|_\\infty \\le 2 \\sum_{i > r} \\sigma_i .

    The states are first rescaled by exact powers of two, balancing ``A`` and then
    equalising the Gramians' diagonals (:func:`_gramian_coordinates`), so that states in
    very different units (metres next to volts) do not spoil the Gramian factors: with
    ``A`` balanced alone the computed truncations of the CVIP generalised plant broke the
    bound above by up to 5e8 times. The factors come from the Gramians themselves, not
    from a square-root Lyapunov solver (Hammarling's, which scipy lacks), so they resolve
    the Hankel singular values only to about ``sqrt(eps) sigma_1``: a bound below that
    floor is not met (measured on ``P_ps,vc C_vc`` of the test plant: errors of
    ``3e-9 sigma_1`` at orders whose bound is ``2e-15 sigma_1``).

    References
    ----------
    K. Zhou, J. C. Doyle, K. Glover, *Robust and Optimal Control*, 1996, ch. 7.
    U. M. Al-Saggaf, G. F. Franklin, "An error bound for a discrete reduced order model
    of a linear multivariable system", IEEE TAC 32(9), 1987.
    """
    dt = sampling_time(sys, "balanced_truncation: sys")
    require_stable(sys, "balanced_truncation: sys")
    if (order is None) == (rtol is None):
        raise ValueError("balanced_truncation: give exactly one of order and rtol")
    n = sys.nstates
    if order is not None:
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
            raise TypeError(f"balanced_truncation: order must be an int, got {order!r}")
        if not 0 <= order <= n:
            raise ValueError(f"balanced_truncation: order must be in [0, {n}], got {order}")
    names = {"inputs": list(sys.input_labels), "outputs": list(sys.output_labels)}
    scaled = _gramian_coordinates(sys) if n else sys
    A, B, C, D = matrices(scaled)
    if n == 0:
        return BalancedReduction(sys, np.zeros(0), 0, 0.0)
    lc, lo = gramian_factors(scaled)
    U, s, Vt = linalg.svd(lo.T @ lc)
    r = int(order) if order is not None else hankel_order(s, rtol)
    # A Hankel singular value at rounding level carries no state: dividing by its root
    # would only amplify rounding noise.
    r = min(r, int(np.sum(s > s[0] * 1e-14))) if s[0] > 0 else 0
    bound = float(2.0 * np.sum(s[r:]))
    if r == 0:
        # No state left: the best constant model under the bound is the feedthrough.
        red = make_ss(
            np.zeros((0, 0)), np.zeros((0, B.shape[1])), np.zeros((C.shape[0], 0)), D, dt, **names
        )
        return BalancedReduction(red, s, 0, bound)
    root = 1.0 / np.sqrt(s[:r])
    t_r = (lc @ Vt[:r].T) * root[None, :]
    t_l = (U[:, :r].T @ lo.T) * root[:, None]
    red = make_ss(t_l @ A @ t_r, t_l @ B, C @ t_r, D, dt, **names)
    return BalancedReduction(red, s, r, bound)


def drop_slow_modes(sys: control.StateSpace, min_hz: float) -> control.StateSpace:
    """Remove the modes slower than ``min_hz`` by modal truncation.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete-time system (stable or not).
    min_hz : float
        Lowest pole frequency kept, Hz: a pole ``z`` stays when its continuous
        equivalent ``s = ln(z) / dt`` has ``|s| / (2 pi) >= min_hz``; finite, ``> 0``
        and below the Nyquist frequency.

    Returns
    -------
    control.StateSpace
        Same ports, sampling time and ``D``; the kept modes with their own ``B`` and
        ``C`` parts, so that its transfer function is ``G`` minus the dropped modes' terms
        (``sys`` itself when no mode is dropped).

    Raises
    ------
    ValueError
        A continuous-time ``sys``, a bad ``min_hz``, or a slow and a fast mode too close
        to be separated (an ill-conditioned decoupling).

    Notes
    -----
    Unlike balanced truncation (which keeps the modes a Gramian finds large, and a pole
    near ``z = 1`` has the largest Gramian) and residualisation (which keeps the DC gain),
    this removes the slow modes' contribution entirely, DC gain included. That is what a
    model identified from records shorter than a mode's time constant needs: the data
    cannot place such a mode, and its DC gain is an artefact. The ordered real Schur form
    ``Q^T A Q = [[A_f, A_fs], [0, A_s]]`` puts the fast modes first; the Sylvester
    equation ``A_f X - X A_s = A_fs`` decouples them, and the fast part is
    ``(A_f, B_f + X B_s, C_f, D)``.
    """
    dt = sampling_time(sys, "drop_slow_modes: sys")
    if not (np.isfinite(min_hz) and 0 < min_hz < 0.5 / dt):
        raise ValueError(
            f"drop_slow_modes: min_hz must be finite in (0, {0.5 / dt:g}) Hz, got {min_hz!r}"
        )
    n = sys.nstates
    if n == 0:
        return sys
    # States in metres next to volts: an orthogonal Schur basis of the unbalanced A loses
    # the small ones to rounding.
    A, B, C, D = matrices(balance_states(sys))

    def fast(re: float, im: float) -> bool:
        z = complex(re, im)
        return z == 0 or abs(np.log(z)) >= 2 * np.pi * min_hz * dt

    T, Q, k = linalg.schur(A, output="real", sort=fast)
    if k == n:
        return sys
    Bt, Ct = Q.T @ B, C @ Q
    X = linalg.solve_sylvester(T[:k, :k], -T[k:, k:], T[:k, k:])
    scale = max(1.0, float(np.linalg.norm(T, 1)))
    if not np.all(np.isfinite(X)) or np.linalg.norm(X, 1) > 1e8 * scale:
        raise ValueError(
            "drop_slow_modes: the modes just above and below min_hz are too close to "
            f"separate ({min_hz!r} Hz); choose a min_hz between two distinct poles"
        )
    names = {"inputs": list(sys.input_labels), "outputs": list(sys.output_labels)}
    return make_ss(T[:k, :k], Bt[:k] + X @ Bt[k:], Ct[:, :k], D, dt, **names)
