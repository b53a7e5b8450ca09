"""Equivalent and minimal realisations of discrete state-space systems.

Physical plant states (positions in m next to velocities and filter states) and the
products of the synthesis span many decades, and products and stacks of systems that
share a model carry duplicate states. This module rescales the states exactly (diagonal
scalings by powers of two: :func:`diagonal_scaling`, :func:`balance_states`,
:func:`system_balance`) and removes
the uncontrollable and unobservable ones by orthogonal staircase reductions
(:func:`minimal_realization`); the transfer function and the port names are kept.
"""

from __future__ import annotations

import control
import numpy as np
from scipy import linalg

from cvip_sim.control.statespace import (
    is_stable,
    make_ss,
    matrices,
    require_stable,
    sampling_time,
)

__all__ = ["balance_states", "diagonal_scaling", "minimal_realization", "system_balance"]


def diagonal_scaling(sys: control.StateSpace) -> control.StateSpace:
    """Equivalent realisation with states rescaled by powers of two (no rounding error).

    Parameters
    ----------
    sys : control.StateSpace
        Stable discrete-time system.

    Returns
    -------
    control.StateSpace
        Same transfer function and ports, ``x' = T^{-1} x`` with ``T`` diagonal.

    Notes
    -----
    Physical plant states (positions in m next to velocities and filter states) and
    products with inverses of outer factors span many decades. The scaling first makes
    the diagonals of the controllability and observability Gramians equal
    (``t_i = (Wo_ii / Wc_ii)^{1/4}``, a diagonal "balancing" that stays well defined for
    non-minimal realisations, where a full balancing would divide by near-zero Hankel
    singular values), then balances the rows and columns of ``A``
    (:func:`scipy.linalg.matrix_balance`). Both are rounded to powers of two. On the test
    plants this improves the all-pass accuracy of inner factors from 1e-6 to 1e-9.
    """
    require_stable(sys, "diagonal_scaling: sys")
    A, B, C, D = matrices(sys)
    n = A.shape[0]
    if n == 0:
        return sys
    # Only the Gramian diagonals matter here, rounded to powers of two: scipy's bilinear
    # solver on the unscaled A, not :func:`stein`. The scaling picks the realisation the
    # factorisations and the staircase reductions work on, and their rank and unit-circle
    # decisions are at rounding level; with stein's Gramians C_vc of the default plant
    # keeps 164 instead of 156 states and an unregularised Eq. 3-2 (zeros at z = 1) is no
    # longer rejected by inner_outer.
    wc = np.abs(np.diag(linalg.solve_discrete_lyapunov(A, B @ B.T, method="bilinear")))
    wo = np.abs(np.diag(linalg.solve_discrete_lyapunov(A.T, C.T @ C, method="bilinear")))
    ok = (wc > 0) & (wo > 0)
    t = np.ones(n)
    t[ok] = (wc[ok] / wo[ok]) ** 0.25
    t = 2.0 ** np.round(np.log2(t))
    A1 = A * (1 / t)[:, None] * t[None, :]
    _, (s, _) = linalg.matrix_balance(A1, permute=False, separate=True)
    t = t * s
    return make_ss(
        A * (1 / t)[:, None] * t[None, :],
        B / t[:, None],
        C * t[None, :],
        D,
        sys.dt,
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
    )


def system_balance(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Power-of-two state scaling ``t`` that balances the system matrix ``[[A, B], [C, 0]]``.

    Parameters
    ----------
    A, B, C : arrays of shapes (n, n), (n, m), (p, n)
        A realisation (stable or not).

    Returns
    -------
    ndarray, shape (n,)
        Powers of two; ``x = diag(t) x'`` gives ``A' = T^{-1} A T``, ``B' = T^{-1} B``,
        ``C' = C T`` with the rows of ``[A', B']`` and the columns of ``[A'; C']`` of
        comparable norms (SLICOT's ``TB01ID``, without the port scalings).

    Notes
    -----
    :func:`scipy.linalg.matrix_balance` of ``[[A, 0, B], [C, 0, 0], [0, 0, 0]]``: the port
    indices have a zero row or column, which LAPACK's ``gebal`` leaves unscaled. Unlike
    balancing ``A`` alone (:func:`diagonal_scaling`, :func:`balance_states`) it leaves a
    state that only drives the outputs at its scale: after an orthogonal reduction its
    column of ``A`` is at rounding level, and balancing that against its row scaled three
    such states of the default plant's voice-coil block by ``2^22`` (the inner factor then
    has ``||C|| = 1.9e7`` against ``||B|| = 3.8``). The Stein solve for ``P_o^+ P_i~`` in
    those coordinates has a residual of 7e-15 of ``||X|| = 6.6e6`` and still misses the
    product by 2 % at 228 Hz and 5 % at 400 Hz (its causal part is 110 times the sum);
    balanced with this scaling first, by 1.4e-8 and 1.7e-8
    (:func:`cvip_sim.control.twosided.split_adright`). :func:`minimal_realization` keeps
    :func:`diagonal_scaling` as it is: its rank decisions are at rounding level on this
    plant, and with this balancing in ``diagonal_scaling`` it kept 85 or 86 of the
    voice-coil block's 90 states by BLAS thread count.
    """
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    M = np.zeros((n + p + m, n + p + m))
    M[:n, :n] = A
    M[:n, n + p :] = B
    M[n : n + p, :n] = C
    _, (s, _) = linalg.matrix_balance(M, permute=False, separate=True)
    return s[:n]


def _controllable_part(A, B, C, rtol):
    from scipy.linalg import lapack

    n = A.shape[0]
    A, B, C = (np.asfortranarray(M.copy()) for M in (A, B, C))
    scale = max(np.linalg.norm(A, 2), np.linalg.norm(B, 2), 1e-300)
    k = 0
    Bk = B
    while k < n and Bk.size:
        # Householder QR with column pivoting reveals the rank of the coupling; its Q is
        # applied implicitly (dormqr), so one step costs O(n^2 q), not O(n^3).
        qr, _, tau, _, info = lapack.dgeqp3(np.asfortranarray(Bk))
        if info != 0:
            raise ValueError(f"minimal_realization: QR of the staircase failed (info={info})")
        d = np.abs(np.diag(qr))
        r = int(np.sum(d > rtol * scale))
        if r == 0:
            break
        rows = slice(k, n)
        qr = np.asfortranarray(qr[:, : tau.size])
        lw = 64 * n + 64
        A[rows, :], _, _ = lapack.dormqr("L", "T", qr, tau, A[rows, :], lw)
        A[:, rows], _, _ = lapack.dormqr("R", "N", qr, tau, A[:, rows], lw)
        B[rows], _, _ = lapack.dormqr("L", "T", qr, tau, B[rows], lw)
        C[:, rows], _, _ = lapack.dormqr("R", "N", qr, tau, C[:, rows], lw)
        Bk = A[k + r :, k : k + r]
        k += r
    return np.array(A[:k, :k]), np.array(B[:k]), np.array(C[:, :k])


def _power_of_two_ratio(A: np.ndarray, M: np.ndarray) -> float:
    """``2^k`` closest to ``||A|| / ||M||`` (1 when either is zero)."""
    a, m = np.linalg.norm(A, 2), np.linalg.norm(M, 2)
    if not (a > 0 and m > 0):
        return 1.0
    return float(2.0 ** np.round(np.log2(a / m)))


def minimal_realization(sys: control.StateSpace, rtol: float = 1e-10) -> control.StateSpace:
    """Remove uncontrollable and unobservable states by orthogonal staircase reductions.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete-time system.
    rtol : float
        Rank threshold of the staircase steps, relative to ``||A||`` once ``B`` (``C``
        for the observability step) is scaled to ``||A||`` by a power of two (so that a
        large input matrix does not hide the later couplings, which are blocks of
        ``A``). A stable system is first rescaled with
        :func:`diagonal_scaling`, so that the threshold does not depend on the units of
        the states (an unscaled position state in metres would otherwise look negligible).

    Returns
    -------
    control.StateSpace
        Same transfer function (up to the removed, ``rtol``-small couplings) and ports.

    Notes
    -----
    The controllability staircase (Van Dooren 1981; Varga's ``tb01pd``) rotates the
    state space with SVDs of the successive input couplings; the states never reached
    are dropped, then the same is done on the dual ``(A^T, C^T)``. Only orthogonal
    transformations are used, so nothing is inverted. Products and stacks of systems
    that share a model (``[P_1 - P; P_2 - P]``, IMC loops) lose their duplicate states
    exactly.
    """
    dt = sampling_time(sys, "minimal_realization: sys")
    if not (np.isfinite(rtol) and 0 <= rtol < 1):
        raise ValueError(f"minimal_realization: rtol must be in [0, 1), got {rtol!r}")
    A, B, C, D = matrices(sys)
    names = {"inputs": list(sys.input_labels), "outputs": list(sys.output_labels)}
    if A.shape[0] == 0:
        return sys
    if is_stable(sys):
        A, B, C, D = matrices(diagonal_scaling(sys))
    # The staircase's threshold is relative to max(||A||, ||B||): an input (or, on the
    # dual, output) matrix 1e8 times larger than A would make every later coupling, a
    # block of A, look negligible. Scaling B and C to ||A|| by powers of two (exact)
    # keeps one threshold meaningful for every step.
    beta = _power_of_two_ratio(A, B)
    A, B, C = _controllable_part(A, B * beta, C, rtol)
    B = B / beta
    if A.shape[0]:
        gamma = _power_of_two_ratio(A, C)
        At, Ct, Bt = _controllable_part(A.T, C.T * gamma, B.T, rtol)
        A, B, C = At.T, Bt.T, Ct.T / gamma
    if A.shape[0] == 0:
        # python-control needs a realisation; one decoupled state keeps it a system.
        A, B, C = np.zeros((1, 1)), np.zeros((1, D.shape[1])), np.zeros((D.shape[0], 1))
    return make_ss(A, B, C, D, dt, **names)


def balance_states(sys: control.StateSpace) -> control.StateSpace:
    """Equivalent realisation with ``A`` balanced by an exact power-of-two diagonal scaling.

    Unlike :func:`diagonal_scaling` it needs no Gramians, so it also applies to unstable
    systems (IMC controllers may be unstable).
    """
    dt = sampling_time(sys, "balance_states: sys")
    A, B, C, D = matrices(sys)
    if A.shape[0] == 0:
        return sys
    _, (s, _) = linalg.matrix_balance(A, permute=False, separate=True)
    return make_ss(
        A * (1 / s)[:, None] * s[None, :],
        B / s[:, None],
        C * s[None, :],
        D,
        dt,
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
    )
