"""Analytic normal equations and Levenberg-Marquardt for :func:`ident.refine_roving`.

The finite-difference Jacobian of :mod:`ident.refine` is an ``(N sum_j l_j) x p``
matrix whose ``A`` and ``B`` columns are dense: at thesis scale (J = 13, n = 60, m = 6,
l0 = 6, lj = 3, 40 s at 1 kHz) that is 15.7 GB and 420 simulations per experiment and
iteration. Here the simulation criterion's Jacobian is never formed. In the real modal
form every parameter moves the state of one mode only, so the output sensitivity of a
parameter ``q`` on experiment ``j`` is ``dy_hat = Phi_j M_q``: ``Phi_j`` holds, per mode,
the state sensitivities (forward sensitivity recursions ``s(k+1) = A_k s(k) + dA_k/dq
x_k(k)`` for the poles, ``A_k s + e u`` for ``B``, ``A_k^k e`` for ``x0``), the states
and the inputs; ``M_q`` is the sparse loading through ``C_j`` (or a unit entry for ``C``
and ``D``). Each sensitivity is a second-order IIR filter of the mode
(``(zI - A_k)^-1 = adj / det``, :func:`scipy.signal.lfilter`), so a pass costs
``N n_s^2`` for the Gramian ``Phi_j^T Phi_j`` (``n_s = n (m + 3) + m`` columns: a
mode's 2x2 block commutes with its own derivatives, so two signals per mode serve both
of its pole parameters, both ``B`` entries of an input, both ``x0`` entries)
and ``J^T J = sum_j sum_r M_r^T (Phi_j^T Phi_j) M_r``, ``J^T e`` likewise: memory
``N n_s`` per experiment and ``p^2`` in all instead of ``N sum l_j p``.

The step is Levenberg-Marquardt (Marquardt's diagonal scaling, Nielsen's update of the
damping), the acceptance test the actual cost; the model stays stable by the
parameterisation of :mod:`ident.refine`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["R_MAX", "GaussNewtonResult", "levenberg_marquardt", "normal_equations"]

# Poles stay strictly inside |z| < R_MAX (the parameterisation cannot reach it). Here
# rather than in ident.refine, which uses it too, so that the two import one way only.
R_MAX = 1.0 - 1e-6


def _filters(ak: np.ndarray) -> tuple[np.ndarray, list[list[np.ndarray]]]:
    """``(zI - A_k)^-1`` as ``den`` and ``num[comp][dir]`` in powers of ``z^-1``."""
    if ak.shape == (1, 1):
        return np.array([1.0, -ak[0, 0]]), [[np.array([0.0, 1.0])]]
    (a11, a12), (a21, a22) = ak
    den = np.array([1.0, -(a11 + a22), a11 * a22 - a12 * a21])
    # adj(zI - A) = [[z - a22, a12], [a21, z - a11]], divided by z^2.
    num = [
        [np.array([0.0, 1.0, -a22]), np.array([0.0, 0.0, a12])],
        [np.array([0.0, 0.0, a21]), np.array([0.0, 1.0, -a11])],
    ]
    return den, num


def _powers(ak: np.ndarray, count: int) -> np.ndarray:
    """``A_k^t`` for ``t < count``, shape ``(count, k, k)`` (closed form of a modal block)."""
    t = np.arange(count)
    if ak.shape == (1, 1):
        return (ak[0, 0] ** t)[:, None, None]
    rho = np.hypot(ak[0, 0], ak[0, 1])
    ang = np.arctan2(ak[0, 1], ak[0, 0])
    r = np.exp(t * np.log(rho)) if rho > 0 else (t == 0).astype(float)
    cs, sn = r * np.cos(t * ang), r * np.sin(t * ang)
    return np.stack([np.stack([cs, sn], -1), np.stack([-sn, cs], -1)], 1)


def _dpole(opt, theta: np.ndarray, idx: np.ndarray) -> list[np.ndarray]:
    k = int(idx[0])
    rho = R_MAX * np.exp(-np.exp(theta[k]))
    drho = -rho * np.exp(theta[k])
    if len(idx) == 1:
        return [np.array([[opt.signs[k] * drho]])]
    cs, sn = np.cos(theta[k + 1]), np.sin(theta[k + 1])
    return [drho * np.array([[cs, sn], [-sn, cs]]), rho * np.array([[-sn, cs], [-cs, -sn]])]


# e_2 = G e_1 with G commuting with every modal 2x2 block [[s, w], [-w, s]].
_G = np.array([[0.0, -1.0], [1.0, 0.0]])


def _experiment(opt, theta, j, u, y, rows, sens):
    """Residual ``E (N, l_j)`` and, with ``sens``, ``(Phi^T Phi, Phi^T E, loadings)``.

    Every 2x2 block commutes with ``dA/dq`` and with ``G``, so the state sensitivities
    of a mode span few signals: ``(zI - A_k)^-1 x_k`` for both pole parameters (``s_q =
    dA_q (zI - A_k)^-1 x_k``), ``(zI - A_k)^-1 e_1 u_jj`` for both ``B`` entries of input
    ``jj`` (``e_2 = G e_1``) and ``A_k^t e_1`` for both ``x0`` entries: ``Phi`` has
    ``|I_k| (ma + 2)`` columns per mode, and the 2x2 factors go into the loadings.
    """
    import scipy.sparse as sp
    from scipy.signal import lfilter

    a, b, c, d, x0 = opt.matrices(theta)
    o, act = opt.offsets, opt.active
    n_s, n = len(u), a.shape[0]
    ma = len(act)
    ua = u[:, act]
    x = np.empty((n_s, n))
    cols = []
    # Loading entries: M[col, q] += C[r, i] * coef for every recorded channel r.
    e_col, e_q, e_i, e_coef = [], [], [], []

    def group(signals, q, idx, lmat):
        """Columns ``signals (N, |I|)`` (added once) and parameter ``q`` with factor L."""
        for ci in range(len(idx)):
            for ii in range(len(idx)):
                e_col.append(signals + ci)
                e_q.append(q)
                e_i.append(idx[ii])
                e_coef.append(lmat[ii, ci])

    k = 0
    for size in opt.sizes:
        idx = np.arange(k, k + size)
        k += size
        ak = a[np.ix_(idx, idx)]
        den, num = _filters(ak)
        bu = u @ b[idx].T
        powers = _powers(ak, n_s)
        xk = powers @ x0[j, idx]
        for ci in range(size):
            for di in range(size):
                xk[:, ci] += lfilter(num[ci][di], den, bu[:, di])
        x[:, idx] = xk
        if not sens:
            continue
        eye = np.eye(size)
        # Poles: (zI - A_k)^-1 x_k, loaded with dA_q.
        yk = np.zeros((n_s, size))
        for ci in range(size):
            for di in range(size):
                yk[:, ci] += lfilter(num[ci][di], den, xk[:, di])
        base = len(cols)
        cols.extend(yk.T)
        for qi, da in enumerate(_dpole(opt, theta, idx)):
            group(base, idx[0] + qi, idx, da)
        # B[idx, act[jj]]: (zI - A_k)^-1 e_1 u_jj, loaded with I (e_1) or G (e_2).
        f = [lfilter(num[ci][0], den, ua, axis=0) for ci in range(size)]
        for jj in range(ma):
            base = len(cols)
            cols.extend(f[ci][:, jj] for ci in range(size))
            group(base, o[1] + idx[0] * ma + jj, idx, eye)
            if size == 2:
                group(base, o[1] + idx[1] * ma + jj, idx, _G)
        # x0_j[idx]: A_k^t e_1, loaded likewise.
        base = len(cols)
        cols.extend(powers[:, ci, 0] for ci in range(size))
        group(base, o[4] + j * n + idx[0], idx, eye)
        if size == 2:
            group(base, o[4] + j * n + idx[1], idx, _G)
    cj, dj = c[rows], d[rows]
    e = y - x @ cj.T - u @ dj.T
    if not sens:
        return e, None
    n_sens = len(cols)
    phi = np.empty((n_s, n_sens + n + ma), order="F")  # contiguous columns
    for ci, col in enumerate(cols):
        phi[:, ci] = col
    phi[:, n_sens : n_sens + n] = x
    phi[:, n_sens + n :] = ua
    gram = phi.T @ phi
    phi_e = phi.T @ e
    e_col, e_q, e_i, e_coef = map(np.array, (e_col, e_q, e_i, e_coef))
    loads = []
    p = o[-1]
    for rr in (int(v) for v in rows):
        r_idx = np.r_[e_col, n_sens + np.arange(n), n_sens + n + np.arange(ma)]
        cc = np.r_[e_q, o[2] + rr * n + np.arange(n), o[3] + rr * ma + np.arange(ma)]
        vals = np.r_[c[rr, e_i] * e_coef, np.ones(n + ma)]
        loads.append(sp.csr_matrix((vals, (r_idx, cc)), shape=(phi.shape[1], p)))
    return e, (gram, phi_e, loads)


def _scales(opt, n_exp: int) -> tuple[np.ndarray | None, ...]:
    """Per experiment the residual scale of every recorded channel (``None``: all 1)."""
    scales = tuple(getattr(opt, "residual_scales", ()) or ())
    return scales if len(scales) == n_exp else (None,) * n_exp


def normal_equations(
    opt, theta: np.ndarray, us: list[np.ndarray], ys: list[np.ndarray], rows: list[np.ndarray]
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Cost ``1/2 |r|^2``, gradient ``J^T r``, ``J^T J`` and ``J^T S J`` of the residuals.

    The residuals are the output errors of thesis Eq. 2-70 with one ``x0`` per
    experiment (Algorithm 2's structure), weighted as in :func:`ident.refine_roving`:
    ``r_ji(k) = s_ji e_ji(k)`` with ``s_ji`` the
    :attr:`ident.refine.RefinementOptimum.residual_scales` of channel ``i`` of
    experiment ``j`` (all 1 when ``opt`` has none).

    ``opt`` is a :class:`ident.refine.RefinementOptimum` (its layout; ``theta`` replaces
    its parameters); ``us``, ``ys`` the weighted inputs and recorded outputs of every
    experiment, ``rows`` their rows of ``C``. ``r = y - y_hat``, ``J = dr/dtheta``,
    never formed (module docstring). ``S`` is diagonal: every residual's mean square
    over its (experiment, channel), without a degrees-of-freedom correction (the
    "meat" of the covariance of :func:`ident.uncertainty.covariance_from_normal`).
    """
    p = opt.offsets[-1]
    h = np.zeros((p, p))
    meat = np.zeros((p, p))
    g = np.zeros(p)
    cost = 0.0
    scales = _scales(opt, len(us))
    for j, (u, y, r) in enumerate(zip(us, ys, rows, strict=True)):
        e, (gram, phi_e, loads) = _experiment(opt, theta, j, u, y, r, True)
        s2 = np.ones(e.shape[1]) if scales[j] is None else np.asarray(scales[j]) ** 2
        cost += 0.5 * float(np.sum(e**2 @ s2))
        ms = s2 * np.mean(e**2, axis=0) if len(e) else np.zeros(e.shape[1])
        for ri, m_r in enumerate(loads):
            t = (m_r.T @ gram).T  # Gram M_r, dense (n_s, p)
            if s2[ri] != 1.0:  # scale the (n_s, p) factor, not the (p, p) block
                t *= s2[ri]
            block = m_r.T @ t
            h += block
            meat += ms[ri] * block
            g -= s2[ri] * (m_r.T @ phi_e[:, ri])
    return cost, g, 0.5 * (h + h.T), 0.5 * (meat + meat.T)


def _cost(opt, theta, us, ys, rows) -> float:
    total = 0.0
    scales = _scales(opt, len(us))
    with np.errstate(all="ignore"):
        for j, (u, y, r) in enumerate(zip(us, ys, rows, strict=True)):
            e, _ = _experiment(opt, theta, j, u, y, r, False)
            s2 = 1.0 if scales[j] is None else np.asarray(scales[j])[None, :] ** 2
            total += 0.5 * float(np.sum(e**2 * s2))
    return total if np.isfinite(total) else np.inf


@dataclass(frozen=True)
class GaussNewtonResult:
    """Outcome of :func:`levenberg_marquardt`: parameters, cost history, counts, and
    ``J^T J`` (``gram``) and ``J^T S J`` (``gram_weighted``) at ``x``
    (:func:`normal_equations`)."""

    x: np.ndarray
    cost_history: tuple[float, ...]
    iterations: int
    n_evaluations: int
    message: str
    gram: np.ndarray
    gram_weighted: np.ndarray


def levenberg_marquardt(
    opt,
    theta0: np.ndarray,
    us: list[np.ndarray],
    ys: list[np.ndarray],
    rows: list[np.ndarray],
    *,
    max_iter: int = 30,
    tol: float = 1e-8,
) -> GaussNewtonResult:
    """Minimise the simulation cost (thesis Eq. 2-70 summed over the experiments) by
    Levenberg-Marquardt on the analytic normal equations.

    Steps solve ``(J^T J + mu diag(J^T J)) delta = -J^T r`` (Marquardt 1963) by Cholesky;
    ``mu`` follows Nielsen (1999): ``mu *= max(1/3, 1 - (2 rho - 1)^3)`` on an accepted
    step (``rho`` actual over predicted decrease), doubled growth on a rejected one.
    Stops when the relative cost decrease, the relative step or the scaled gradient
    (``|g_i| / sqrt(H_ii)`` against ``|r|``) of an accepted step is below ``tol``, after
    ``max_iter`` normal-equation passes, or when ``mu`` overflows.
    """
    import scipy.linalg as sla

    theta = np.array(theta0, dtype=float)
    cost, g, h, meat = normal_equations(opt, theta, us, ys, rows)
    history, nfev, its = [cost], 1, 0
    diag = np.maximum(np.diag(h), 1e-12 * max(float(np.max(np.diag(h))), 1e-300))
    mu, nu = 1e-3, 2.0
    message = "maximum number of iterations"
    passes = 1
    while passes < max_iter:
        try:
            step = sla.cho_solve(sla.cho_factor(h + mu * np.diag(diag)), -g)
        except np.linalg.LinAlgError:
            mu, nu = mu * nu, 2 * nu
            continue
        new = _cost(opt, theta + step, us, ys, rows)
        nfev += 1
        predicted = -(g @ step + 0.5 * step @ h @ step)
        ratio = (cost - new) / predicted if predicted > 0 else -1.0
        if new < cost and ratio > 0:
            theta = theta + step
            decrease = (cost - new) / max(cost, 1e-300)
            mu *= max(1 / 3, 1 - (2 * ratio - 1) ** 3)
            nu = 2.0
            its += 1
            cost, g, h, meat = normal_equations(opt, theta, us, ys, rows)
            passes += 1
            history.append(cost)
            diag = np.maximum(diag, np.diag(h))
            if decrease < tol:
                message = "relative cost decrease below tol"
                break
            if np.linalg.norm(step) < tol * (tol + np.linalg.norm(theta)):
                message = "relative step below tol"
                break
            if np.max(np.abs(g) / np.sqrt(diag)) < tol * np.sqrt(2 * max(cost, 1e-300)):
                message = "scaled gradient below tol"
                break
        else:
            mu, nu = mu * nu, 2 * nu
            if mu > 1e16:
                message = "no decrease found (damping overflow)"
                break
    return GaussNewtonResult(theta, tuple(history), its, nfev, message, h, meat)
