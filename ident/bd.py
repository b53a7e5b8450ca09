"""(B, D) estimation for sensor roving (thesis 2-2-7, Listing B.26).

Algorithm 1 (:func:`bd_compressed`) works on the compressed data of every experiment
(Eqs. 2-57 .. 2-69); Algorithm 2 (:func:`bd_regression`) is the linear regression on the
raw data with one initial state per experiment (Eqs. 2-70 .. 2-76), compressed by QR over
time frames so that its memory does not depend on the number of samples.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg as sla

from ident.compress import CompressedData
from ident.shift import observability

__all__ = ["bd_compressed", "bd_regression"]

# Condition-number bound of the rank check of Eq. (2-68), as in Listing B.26.
_RANK_COND = 1e3


def _qr_r(a: np.ndarray) -> np.ndarray:
    """Upper-triangular R of ``a`` (``min(rows, cols)`` rows), Q never formed."""
    return sla.qr(a, mode="r", overwrite_a=True, check_finite=False)[0][: min(a.shape)]


def _pool_rows(c_virtual: np.ndarray, l0: int, lj: int, n_exp: int) -> list[slice]:
    pools = [slice(0, l0)]
    pools += [slice(l0 + j * lj, l0 + (j + 1) * lj) for j in range(n_exp)] if lj else []
    if c_virtual.shape[0] != l0 + n_exp * lj:
        raise ValueError(
            f"C has {c_virtual.shape[0]} rows, expected l0 + J lj = {l0 + n_exp * lj}"
        )
    return pools


def bd_compressed(a: np.ndarray, c: np.ndarray, data: CompressedData) -> tuple[np.ndarray, ...]:
    """Algorithm 1: ``(B, D)`` from the compressed data (thesis Eq. 2-66).

    Parameters
    ----------
    a : ndarray, shape (n, n)
    c : ndarray, shape (l0 + J lj, n)
        ``C`` of all virtual outputs: reference rows, then each experiment's roving rows.
    data : CompressedData
        Output of :func:`ident.compress.compress` (actuated inputs only).

    Returns
    -------
    B : ndarray, shape (n, m)
    D : ndarray, shape (l0 + J lj, m)

    Raises
    ------
    ValueError
        If ``s l_k <= n`` for some sensor pool or the rank condition of Eq. (2-68) fails
        (condition number above 1e3, as in Listing B.26): choose a larger ``s`` or use
        Algorithm 2.

    Notes
    -----
    For every sensor pool ``k`` (reference ``0`` and roving ``j``) the data equation
    compressed by the RQ factor gives (Eq. 2-59)
    ``O_s^{(k)perp T} [R_31 R_32 R_51] [R_21 R_22 R_11]^dagger = O_s^{(k)perp T} T_s^{(k)}``,
    whose ``s`` blocks of width ``m`` stacked (Eq. 2-64) are linear in ``[B; D_k]``
    through ``T_{s,i} = Delta^{i-1} [[0, I], [O_{s-1}, 0]] [B; D_k]`` (Eqs. 2-61 .. 2-63).
    The reference equations of all experiments are combined as their scaled sum
    (Eqs. 2-66, 2-69), which is the least-squares equivalent of stacking them. Each
    pool's equation is QR-compressed before the global solve, so the large matrix of
    Eq. (2-66) is never formed.

    References
    ----------
    Verhaegen & Dewilde (1992), Int. J. Control 56(5); Verhaegen (1994), Automatica
    30(1); thesis Eqs. (2-57) .. (2-69), Lemma 14, Listing B.26.
    """
    a = np.asarray(a, dtype=float)
    c = np.asarray(c, dtype=float)
    n = a.shape[0]
    s, m, l0, lj, n_exp = data.s, data.m, data.l0, data.lj, data.n_experiments
    pools = _pool_rows(c, l0, lj, n_exp)
    lv = c.shape[0]
    if m == 0:
        return np.zeros((n, 0)), np.zeros((lv, 0))

    ru = data.r_u
    uf, up = data.col("Uf"), data.col("Up")
    r_in = np.hstack([ru[up, uf], ru[up, up], ru[uf, uf]])  # [R21 R22 R11], sm x 3sm
    q_in, tri_in = sla.qr(r_in.T, mode="economic", check_finite=False)

    def right_pinv(x: np.ndarray) -> np.ndarray:
        # x @ r_in^dagger = x Q R^{-T}, r_in full row rank.
        return sla.solve_triangular(tri_in, (x @ q_in).T, lower=False, check_finite=False).T

    def pool_data(j: int, past: str, fut: str) -> np.ndarray:
        r = data.r_y[j]
        return np.hstack([r[data.row(past), uf], r[data.row(past), up], r[data.row(fut), uf]])

    blocks = []  # (R of [Phi_k | Upsilon_k], column indices of its unknowns)
    for k, rows in enumerate(pools):
        ck = c[rows]
        lk = ck.shape[0]
        if s * lk <= n + lk - 1:
            raise ValueError(
                f"Algorithm 1 needs s l_k >= n + l_k for every sensor pool; pool {k} has "
                f"s l_k = {s * lk} with n = {n}: choose a larger s or bd='regression'"
            )
        obs = observability(a, ck, s)
        q_full = sla.qr(obs, mode="full", check_finite=False)[0]
        perp_t = q_full[:, n:].T  # (s lk - n, s lk)
        if np.linalg.cond(perp_t[:, -lk:]) > _RANK_COND:
            raise ValueError(
                f"rank condition of Eq. (2-68) fails for sensor pool {k} (D is not "
                "identifiable from the compressed data): choose a larger s or "
                "bd='regression'"
            )
        if k == 0:
            x = sum(pool_data(j, "Yp0", "Yf0") for j in range(n_exp))
            weight = np.sqrt(n_exp)
            x = x / n_exp  # sqrt(J) Phi theta = (1/sqrt(J)) sum Upsilon, divided by sqrt(J)
        else:
            x = pool_data(k - 1, "Ypj", "Yfj")
            weight = 1.0
        ybar = perp_t @ right_pinv(x)  # (s lk - n, s m), Eq. (2-59)
        nr = ybar.shape[0]
        upsilon = ybar.reshape(nr, s, m).transpose(1, 0, 2).reshape(s * nr, m)  # Eq. 2-64
        # M_k = [[0, I_lk], [O_{s-1}, 0]] maps [B; D_k] to the first block column of T_s.
        mk = np.zeros((s * lk, n + lk))
        mk[:lk, n:] = np.eye(lk)
        mk[lk:, :n] = obs[: (s - 1) * lk]
        phi = np.empty((s * nr, n + lk))
        for i in range(s):
            # perp^T Delta^i keeps the columns from block row i on (Eq. 2-63).
            phi[i * nr : (i + 1) * nr] = perp_t[:, i * lk :] @ mk[: (s - i) * lk]
        r = _qr_r(np.hstack([phi, upsilon]) * weight)
        cols = np.concatenate([np.arange(n), n + np.arange(rows.start, rows.stop)])
        blocks.append((r, cols))

    nunk = n + lv
    big = np.zeros((sum(r.shape[0] for r, _ in blocks), nunk))
    rhs = np.zeros((big.shape[0], m))
    at = 0
    for r, cols in blocks:
        big[at : at + r.shape[0], cols] = r[:, : cols.size]
        rhs[at : at + r.shape[0]] = r[:, cols.size :]
        at += r.shape[0]
    theta = sla.lstsq(big, rhs, check_finite=False, lapack_driver="gelsy")[0]
    return theta[:n], theta[n:]


def bd_regression(
    a: np.ndarray,
    c: np.ndarray,
    u: np.ndarray,
    ys: Sequence[np.ndarray],
    l0: int,
    *,
    frame: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Algorithm 2: ``(B, D)`` and one ``x0`` per experiment by linear regression.

    Parameters
    ----------
    a : ndarray, shape (n, n)
    c : ndarray, shape (l0 + J lj, n)
        ``C`` of all virtual outputs (reference rows, then each experiment's roving rows).
    u : ndarray, shape (N, m)
        Input shared by all experiments.
    ys : sequence of ndarray, each (N, l0 + lj)
        Outputs per experiment, reference channels first.
    l0 : int
        Number of reference outputs.
    frame : int, optional
        Samples per QR frame; the default keeps each frame's regressors near 512 MB.

    Returns
    -------
    B : ndarray, shape (n, m)
    D : ndarray, shape (l0 + J lj, m)
    x0 : ndarray, shape (J, n)
        Initial state of every experiment.

    Notes
    -----
    For scalar output ``i`` of experiment ``j`` (Eqs. 2-70, 2-71)
    ``y_i(k) = C_i A^k x0_j + sum_tau (u(tau)^T (x) C_i A^{k-1-tau}) vec(B) + u(k)^T D_i^T``.
    The regressors of ``vec(B)`` are ``C_i Xi(k)`` with the ``n x nm`` state sequence
    ``Xi(k+1) = A Xi(k) + u(k)^T (x) I_n`` [Haverkamp 2001]. Every scalar signal's rows
    are QR-compressed frame by frame, ``R <- qr([R; Phi_frame | psi_frame])``
    (Eqs. 2-74 .. 2-76), and the final ``R`` factors are wired into the global system
    with columns ``[x0_1 .. x0_J, vec(B), vec(D^T)]`` (Eq. 2-73). A reference channel
    has the same regressors in every experiment, so it is compressed once with the
    ``J`` experiments' outputs as right-hand sides. Each experiment's initial state is
    then eliminated by a QR with its columns first, and the remaining equations in
    ``[vec(B), vec(D^T)]`` are solved together. Memory is ``O(frame l n m)``,
    independent of ``N``.

    References
    ----------
    Haverkamp (2001), PhD thesis TU Delft, Algorithm 3.3; thesis Eqs. (2-70) .. (2-76),
    Listing B.26.
    """
    a = np.asarray(a, dtype=float)
    c = np.asarray(c, dtype=float)
    u = np.asarray(u, dtype=float)
    n = a.shape[0]
    n_samples, m = u.shape
    n_exp = len(ys)
    if n_exp == 0 or u.ndim != 2:
        raise ValueError("need u of shape (N, m) and at least one output sequence in ys")
    ys = [np.asarray(y, dtype=float) for y in ys]
    lj = ys[0].shape[1] - l0
    for j, y in enumerate(ys):
        if y.shape != (u.shape[0], l0 + lj):
            raise ValueError(f"ys[{j}] has shape {y.shape}, expected {(u.shape[0], l0 + lj)}")
    _pool_rows(c, l0, lj, n_exp)  # checks the row count of C
    lv = c.shape[0]
    nm = n * m
    width = n + nm + m  # unknowns of one scalar signal: x0_j, vec(B), D_i
    if frame is None:
        # About 512 MB of regressors per frame; long frames keep the re-factoring of the
        # accumulated R (width rows per frame) a small overhead.
        frame = int(min(max(1024, 6.4e7 // max(lv * (nm + n), 1)), max(n_samples, 1)))

    r_ref = [np.zeros((0, width + n_exp)) for _ in range(l0)]
    r_rov = [[np.zeros((0, width + 1)) for _ in range(lj)] for _ in range(n_exp)]
    xi = np.zeros((n, nm))
    c_ak = c.copy()  # C A^k at the frame start
    # Xi(k+1) = A Xi(k) + u(k)^T (x) I_n: u_a(k) enters entry (b, a n + b).
    diag_r, diag_c = np.tile(np.arange(n), m), np.arange(nm)
    for start in range(0, n_samples, frame):
        stop = min(n_samples, start + frame)
        f = stop - start
        uf = u[start:stop]
        phib = np.empty((f, lv, nm))  # regressors of vec(B) for every virtual output
        cak = np.empty((f, lv, n))  # C A^(start+t), regressors of x0
        for t in range(f):
            phib[t] = c @ xi
            cak[t] = c_ak
            xi = a @ xi
            xi[diag_r, diag_c] += np.repeat(uf[t], n)
            c_ak = c_ak @ a
        for i in range(l0):
            outs = np.stack([ys[j][start:stop, i] for j in range(n_exp)], axis=1)
            block = np.hstack([cak[:, i], phib[:, i], uf, outs])
            r_ref[i] = _qr_r(np.vstack([r_ref[i], block]))
        for j in range(n_exp):
            for q in range(lj):
                v = l0 + j * lj + q
                block = np.hstack([cak[:, v], phib[:, v], uf, ys[j][start:stop, l0 + q, None]])
                r_rov[j][q] = _qr_r(np.vstack([r_rov[j][q], block]))
        del phib, cak

    # Per experiment, eliminate x0_j by a QR with its columns first: rows n: of that R
    # are the x0-free equations in [vec(B), D_0, D_j]; the first n rows give x0_j by
    # back substitution. The global system then has only nm + lv m unknowns.
    ncols_j = n + nm + (l0 + lj) * m
    eq_rows, eq_rhs, heads = [], [], []
    for j in range(n_exp):
        parts = []
        for i in range(l0):
            r = r_ref[i]
            k = min(r.shape[0], width)
            blk = np.zeros((k, ncols_j + 1))
            blk[:, : n + nm] = r[:k, : n + nm]
            blk[:, n + nm + i * m : n + nm + (i + 1) * m] = r[:k, n + nm : width]
            blk[:, -1] = r[:k, width + j]
            parts.append(blk)
        for q in range(lj):
            r = r_rov[j][q]
            k = min(r.shape[0], width)
            blk = np.zeros((k, ncols_j + 1))
            blk[:, : n + nm] = r[:k, : n + nm]
            col = n + nm + (l0 + q) * m
            blk[:, col : col + m] = r[:k, n + nm : width]
            blk[:, -1] = r[:k, width]
            parts.append(blk)
        rj = _qr_r(np.vstack(parts))
        heads.append(rj[:n])
        rest = rj[n:]
        glob = np.zeros((rest.shape[0], nm + lv * m))
        glob[:, :nm] = rest[:, n : n + nm]
        glob[:, nm : nm + l0 * m] = rest[:, n + nm : n + nm + l0 * m]
        v0 = nm + (l0 + j * lj) * m
        glob[:, v0 : v0 + lj * m] = rest[:, n + nm + l0 * m : ncols_j]
        eq_rows.append(glob)
        eq_rhs.append(rest[:, -1])
    theta = sla.lstsq(
        np.vstack(eq_rows), np.concatenate(eq_rhs), check_finite=False, lapack_driver="gelsy"
    )[0]
    b = theta[:nm].reshape(m, n).T
    d = theta[nm:].reshape(lv, m)
    x0 = np.empty((n_exp, n))
    for j, head in enumerate(heads):
        rows_j = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
        known = np.concatenate([theta[:nm], d[rows_j].ravel()])
        rhs = head[:, -1] - head[:, n:ncols_j] @ known
        x0[j] = sla.solve_triangular(head[:, :n], rhs, check_finite=False)
    return b, d, x0
