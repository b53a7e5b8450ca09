"""(B, D) estimation for sensor roving (thesis 2-2-7, Listing B.26).

Algorithm 1 (:func:`bd_compressed`) works on the compressed data of every experiment
(Eqs. 2-57 .. 2-69); Algorithm 2 (:func:`bd_regression`) is the linear regression on the
raw data with one initial state per experiment (Eqs. 2-70 .. 2-76). Both take one input
record shared by every experiment (the thesis) or one per experiment. Algorithm 2's
output channels share one structured regression (in the real modal basis of A) per input
record, compressed by one running QR over time frames, so its cost is one factorisation
of ``N x (n + nm + m)`` per distinct record and its memory does not depend on the number
of samples.

Length: the two algorithms share the pool and frame helpers, and Algorithm 2's modal and
state-basis regressors share the channel equations and their solve; apart they would
export private helpers to each other.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import numpy as np
import scipy.linalg as sla

from ident.compress import CompressedData, input_records
from ident.shift import observability

__all__ = ["bd_compressed", "bd_regression"]

# Condition-number bound of the rank check of Eq. (2-68), as in Listing B.26.
_RANK_COND = 1e3
# Algorithm 2 regresses in the real modal basis of A up to this condition number of the
# basis (the error it adds is about cond * eps); a near-defective A falls back to the
# regressors in the given basis, one R factor per output channel (slower, same result).
_MODAL_COND = 1e5
# Doubles per time frame of Algorithm 2's regressors: memory independent of N.
_FRAME_ELEMENTS = 4_000_000
_FRAME_ROWS = 8192
# Samples per block of the lifted recursion of the fallback's regressors.
_SUB_BLOCK = 32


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
    (Eqs. 2-66, 2-69), which is the least-squares equivalent of stacking them; with an
    input record per experiment, each experiment's ``Upsilon`` comes from its own
    ``[R21 R22 R11]`` (:meth:`ident.compress.CompressedData.u_factor`) before the sum. Each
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

    uf, up = data.col("Uf"), data.col("Up")
    factors = []  # QR of [R21 R22 R11]^T (sm x 3sm) of every distinct input record
    for ru in data.r_u:
        r_in = np.hstack([ru[up, uf], ru[up, up], ru[uf, uf]])
        factors.append(sla.qr(r_in.T, mode="economic", check_finite=False))
    groups = [np.flatnonzero(data.input_index == g) for g in range(len(factors))]

    def right_pinv(x: np.ndarray, g: int) -> np.ndarray:
        # x @ r_in^dagger = x Q R^{-T}, r_in full row rank.
        q_in, tri_in = factors[g]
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
            # sqrt(J) Phi theta = (1/sqrt(J)) sum_j Upsilon_j, divided by sqrt(J). Eq.
            # (2-59) is linear in the data, so experiments that share an input record
            # are summed before the solve (with one shared input: a single solve).
            weight = np.sqrt(n_exp)
            ybar = sum(
                perp_t @ right_pinv(sum(pool_data(j, "Yp0", "Yf0") for j in js) / n_exp, g)
                for g, js in enumerate(groups)
            )
        else:
            x = pool_data(k - 1, "Ypj", "Yfj")
            weight = 1.0
            ybar = perp_t @ right_pinv(x, data.input_index[k - 1])  # Eq. (2-59)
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


def _frame_length(frame: int | None, n_samples: int, row_width: int, qr_width: int) -> int:
    """Samples per frame: ``frame``, or about ``_FRAME_ELEMENTS`` doubles of regressors."""
    if frame is None:
        # A few thousand rows: long enough that re-factoring the accumulated R (qr_width
        # rows per frame) is a small overhead, short enough to stay in cache.
        frame = max(2 * qr_width, min(_FRAME_ROWS, _FRAME_ELEMENTS // max(row_width, 1)))
    if frame < 1:
        raise ValueError(f"frame must be a positive number of samples, got {frame}")
    return int(min(frame, max(n_samples, 1)))


def _modal_basis(a: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int, complex]]] | None:
    """Real block-modal basis ``V`` of ``A`` and its blocks, or None if ill-conditioned.

    ``A V = V blkdiag(lambda_i or [[Re z, Im z], [-Im z, Re z]])``: one column per real
    eigenvalue, the real and imaginary parts of the eigenvector of ``z`` (``Im z > 0``)
    for a complex pair. Returns ``(V, [(first column, size, eigenvalue), ...])``.
    """
    n = a.shape[0]
    lam, vec = sla.eig(a, check_finite=False)
    v = np.empty((n, n))
    blocks = []
    i = 0
    while i < n:
        if lam[i].imag == 0.0:
            v[:, i] = vec[:, i].real
            blocks.append((i, 1, lam[i]))
            i += 1
        else:  # LAPACK puts the eigenvalue with the positive imaginary part first
            x = vec[:, i] * np.exp(-0.5j * np.angle(vec[:, i] @ vec[:, i]))
            # the phase makes Re x and Im x orthogonal: the best-conditioned real pair
            v[:, i], v[:, i + 1] = x.real, x.imag
            blocks.append((i, 2, lam[i]))
            i += 2
    if not np.isfinite(v).all() or np.linalg.cond(v) > _MODAL_COND:
        return None
    return v, blocks


def _check_finite(r: np.ndarray, a: np.ndarray, n_samples: int) -> None:
    if not np.isfinite(r).all():
        rho = np.max(np.abs(np.linalg.eigvals(a))) if a.size else 0.0
        raise ValueError(
            f"the regressors of Algorithm 2 overflow: A has spectral radius {rho:.4g} and "
            f"C A^k grows without bound over {n_samples} samples (or the data are not "
            "finite); stabilise A (stabilize=True) or check the data"
        )


def _output_columns(ys: Sequence[np.ndarray], start: int, stop: int, l0: int) -> np.ndarray:
    """Outputs of a frame: reference channel i of experiment j at column ``i J + j``,
    then the roving channels experiment by experiment."""
    ref = [y[start:stop, i] for i in range(l0) for y in ys]
    rov = [y[start:stop, q] for y in ys for q in range(l0, y.shape[1])]
    return np.column_stack(ref + rov) if ref or rov else np.zeros((stop - start, 0))


def _modal_compress(
    a: np.ndarray,
    c: np.ndarray,
    u: np.ndarray,
    ys: Sequence[np.ndarray],
    l0: int,
    frame: int | None,
    basis: tuple[np.ndarray, list[tuple[int, int, complex]]],
) -> tuple[np.ndarray, np.ndarray]:
    """Channel equations ``M_v theta_jv = z_jv`` from one structured regression.

    In the real modal basis of ``A`` (``x = V x~``) the regressor row of output ``v`` is
    ``[E(k) K_v | F_1(k) K_v .. F_m(k) K_v | u(k)^T]`` with the shared signals
    ``E(k) = z^k`` (per mode) and ``F_a(k) = sum_{tau<k} z^(k-1-tau) u_a(tau)`` and the
    channel's ``K_v = blkdiag(c~_v)`` (``c~_v = c_v V`` as a real scalar or rotation
    block per mode). One running R factor of ``W = [E | F | U | Y]`` over time frames
    (``R <- qr([R; W_frame])``) then serves every channel: ``M_v = R_W G_v``,
    ``z_jv = (Q^T y_jv)``.
    """
    v_basis, blocks = basis
    n_samples, m = u.shape
    n = a.shape[0]
    nm = n * m
    width = n + nm + m
    n_out = sum(y.shape[1] for y in ys)
    frame = _frame_length(frame, n_samples, width + n_out, width + n_out)
    z = np.array([blk[2] for blk in blocks], dtype=complex)
    zt = np.empty((frame, z.size), dtype=complex)  # z^t within a frame, t < frame
    zt[0], zt[1:] = 1.0, z
    zt = np.cumprod(zt, axis=0)  # repeated multiplication, as C A^k is built
    z_frame = zt[-1] * z
    zk = np.ones_like(z)  # z^(frame start)
    states = [np.zeros((1, m), dtype=complex if size == 2 else float) for _, size, _ in blocks]
    acc = np.zeros((0, width + n_out))
    for start in range(0, n_samples, frame):
        stop = min(n_samples, start + frame)
        f = stop - start
        uf = u[start:stop]
        powers = zt[:f] * zk
        rows = np.empty((f, width + n_out))
        filt = rows[:, n : n + nm].reshape(f, m, n)
        for b, (col, size, lam) in enumerate(blocks):
            if size == 1:
                rows[:, col] = powers[:, b].real
                coef = lam.real
            else:
                rows[:, col], rows[:, col + 1] = powers[:, b].real, powers[:, b].imag
                coef = lam
            if m:
                # x(k+1) = z x(k) + u(k), x(k) out: the filter z^-1 / (1 - z z^-1)
                # Imported here: scipy.signal costs ~3 s per process, and ``import ident``
                # (every spawned sweep worker) should not pay it for the other paths.
                from scipy.signal import lfilter

                out, states[b] = lfilter([0.0, 1.0], [1.0, -coef], uf, axis=0, zi=states[b])
                filt[:, :, col] = out.real
                if size == 2:
                    filt[:, :, col + 1] = out.imag
        rows[:, n + nm : width] = uf
        rows[:, width:] = _output_columns(ys, start, stop, l0)
        acc = _qr_r(np.vstack([acc, rows]))
        zk = zk * z_frame
    _check_finite(acc, a, n_samples)
    r_w = np.zeros((width, width + n_out))
    r_w[: min(width, acc.shape[0])] = acc[:width]
    ct = c @ v_basis
    lv = c.shape[0]
    k_mat = np.zeros((lv, n, n))
    for col, size, _ in blocks:
        k_mat[:, col, col] = ct[:, col]
        if size == 2:
            k_mat[:, col, col + 1] = ct[:, col + 1]
            k_mat[:, col + 1, col] = -ct[:, col + 1]
            k_mat[:, col + 1, col + 1] = ct[:, col]
    mats = np.empty((lv, width, width))
    mats[:, :, :n] = r_w[:, :n] @ k_mat
    mats[:, :, n : n + nm] = (
        r_w[None, :, n : n + nm].reshape(1, width, m, n) @ k_mat[:, None]
    ).reshape(lv, width, nm)
    mats[:, :, n + nm :] = r_w[:, n + nm : width]
    return mats, r_w[:, width:]


def _state_regressors(
    a: np.ndarray, c: np.ndarray, u: np.ndarray, frame: int
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Frames ``(start, C A^k, C Xi(k))`` of Eq. (2-70) in the given state basis.

    ``Xi(k) = sum_{tau<k} u(tau)^T (x) A^(k-1-tau)`` is advanced by a lifted recursion
    over blocks of ``L`` samples (``Xi_{i+1} = A^L Xi_i + sum_s u(iL+s)^T (x) A^(L-1-s)``);
    inside a block ``C Xi(iL+t) = C A^t Xi_i + sum_{s<t} u(iL+s)^T (x) C A^(t-1-s)`` is one
    batched product with a Toeplitz array, so the Python loop runs once per block.
    """
    n_samples, m = u.shape
    n, lv = a.shape[0], c.shape[0]
    nm = n * m
    big = _SUB_BLOCK
    obs = observability(a, c, big).reshape(big, lv, n)  # C A^t
    apow = observability(a, np.eye(n), big).reshape(big, n, n)[::-1]  # A^(L-1-s)
    toep = np.zeros((big, big, lv * n))  # [s, t] -> C A^(t-1-s), s < t
    for lag in range(1, big):
        s = np.arange(big - lag)
        toep[s, s + lag] = obs[lag - 1].ravel()
    obs2 = obs.reshape(big * lv, n)
    a_big = np.linalg.matrix_power(a, big)
    xi = np.zeros((n, nm))
    p = np.eye(n)
    for start in range(0, n_samples, frame):
        f = min(n_samples, start + frame) - start
        nsub = -(-f // big)
        ub = np.zeros((nsub * big, m))
        ub[:f] = u[start : start + f]
        ub = ub.reshape(nsub, big, m)
        # (m, nsub, L lv n) -> (nsub, L, lv, m, n): the in-block convolution
        conv = np.matmul(ub.transpose(2, 0, 1), toep.reshape(big, -1))
        phib = (
            conv.reshape(m, nsub, big, lv, n).transpose(1, 2, 3, 0, 4).reshape(nsub, big, lv, nm)
        )
        drive = np.einsum("isa,snk->inak", ub, apow).reshape(nsub, n, nm)
        cak = np.empty((nsub, big, lv, n))
        for i in range(nsub):
            free = obs2 @ np.hstack([p, xi])
            cak[i] = free[:, :n].reshape(big, lv, n)
            phib[i] += free[:, n:].reshape(big, lv, nm)
            xi = a_big @ xi + drive[i]
            p = p @ a_big
        yield start, cak.reshape(-1, lv, n)[:f], phib.reshape(-1, lv, nm)[:f]


def _direct_compress(
    a: np.ndarray,
    c: np.ndarray,
    u: np.ndarray,
    ys: Sequence[np.ndarray],
    l0: int,
    frame: int | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Channel equations from one running R factor per output channel (Eqs. 2-74 .. 2-76).

    The fallback for a near-defective ``A`` (no well-conditioned modal basis): a reference
    channel has the same regressors in every experiment and is compressed once with the
    ``J`` outputs as right-hand sides.
    """
    n_samples, m = u.shape
    n, lv, n_exp = a.shape[0], c.shape[0], len(ys)
    nm = n * m
    width = n + nm + m
    frame = _frame_length(frame, n_samples, lv * (n + nm), width + n_exp)
    frame = -(-frame // _SUB_BLOCK) * _SUB_BLOCK
    r_ch = [np.zeros((0, width + (n_exp if v < l0 else 1))) for v in range(lv)]
    for start, cak, phib in _state_regressors(a, c, u, frame):
        stop = start + cak.shape[0]
        uf = u[start:stop]
        for v in range(lv):
            if v < l0:
                outs = np.stack([y[start:stop, v] for y in ys], axis=1)
            else:
                j, q = divmod(v - l0, (lv - l0) // n_exp)
                outs = ys[j][start:stop, l0 + q, None]
            block = np.hstack([cak[:, v], phib[:, v], uf, outs])
            r_ch[v] = _qr_r(np.vstack([r_ch[v], block]))
    for r in r_ch:
        _check_finite(r, a, n_samples)
    mats = np.zeros((lv, width, width))
    rhs = np.zeros((width, sum(y.shape[1] for y in ys)))
    for v, r in enumerate(r_ch):
        k = min(r.shape[0], width)
        mats[v, :k] = r[:k, :width]
        cols = slice(v * n_exp, (v + 1) * n_exp) if v < l0 else l0 * n_exp + v - l0
        rhs[:k, cols] = r[:k, width:] if v < l0 else r[:k, width]
    return mats, rhs


def _group_equations(
    mats: np.ndarray,
    rhs: np.ndarray,
    n: int,
    m: int,
    l0: int,
    lj: int,
    exps: np.ndarray,
    lv_all: int,
) -> tuple[list[np.ndarray], list[tuple[list[int], np.ndarray]]]:
    """Equations in ``[vec B, vec D^T]`` and the ``x0`` heads of one input record's group.

    ``mats``/``rhs`` are the channel equations ``M_v theta_jv = z_jv`` of the experiments
    ``exps`` (global indices) that share one input record, their channels in the local
    order ``[reference, roving of exps[0], roving of exps[1], ...]``. ``M_v`` is upper
    triangular in its ``x0`` columns, so only its first ``n`` rows hold ``x0``; the others
    are stacked directly (a reference channel's rows are the same in every experiment of
    the group: once, times ``sqrt(J_g)``, with the mean right-hand side, which has the
    same least-squares solution). Per experiment, ``x0_j`` is eliminated from the first
    rows of its channels by a QR with its columns first. Returns the equation blocks
    (columns ``[vec B, vec D^T, rhs]`` over all ``lv_all`` virtual outputs) and, per
    experiment, its global channel rows and the ``n`` rows that give ``x0_j``.
    """
    lv, width = mats.shape[0], mats.shape[1]
    n_exp = len(exps)
    nm = n * m
    nglob = nm + lv_all * m
    ncols_j = n + nm + (l0 + lj) * m

    def column(j: int, v: int) -> int:
        return v * n_exp + j if v < l0 else l0 * n_exp + v - l0

    def global_row(v: int) -> int:
        # Local channel v -> its row of C and D among all virtual outputs.
        if v < l0:
            return v
        j, q = divmod(v - l0, lj)
        return l0 + int(exps[j]) * lj + q

    eq = []
    for v in range(lv):
        vg = global_row(v)
        low = np.zeros((width - n, nglob + 1))
        low[:, :nm] = mats[v, n:, n : n + nm]
        low[:, nm + vg * m : nm + (vg + 1) * m] = mats[v, n:, n + nm :]
        if v < l0:
            low[:, -1] = rhs[n:, v * n_exp : (v + 1) * n_exp].mean(axis=1)
            low *= np.sqrt(n_exp)
        else:
            low[:, -1] = rhs[n:, column(0, v)]
        eq.append(low)
    heads = []
    for j in range(n_exp):
        rows_j = [*range(l0), *range(l0 + j * lj, l0 + (j + 1) * lj)]
        top = np.zeros((len(rows_j) * n, ncols_j + 1))
        for p, v in enumerate(rows_j):
            blk = top[p * n : (p + 1) * n]
            blk[:, : n + nm] = mats[v, :n, : n + nm]
            blk[:, n + nm + p * m : n + nm + (p + 1) * m] = mats[v, :n, n + nm :]
            blk[:, -1] = rhs[:n, column(j, v)]
        rj = _qr_r(top)
        rows_g = [global_row(v) for v in rows_j]
        heads.append((rows_g, rj[:n]))
        rest = rj[n:]
        glob = np.zeros((rest.shape[0], nglob + 1))
        glob[:, :nm] = rest[:, n : n + nm]
        for p, vg in enumerate(rows_g):
            glob[:, nm + vg * m : nm + (vg + 1) * m] = rest[
                :, n + nm + p * m : n + nm + (p + 1) * m
            ]
        glob[:, -1] = rest[:, -1]
        eq.append(glob)
    return eq, heads


def _solve_channels(
    groups: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]],
    n: int,
    m: int,
    l0: int,
    lj: int,
    n_exp: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(vec B, D, x0_j)`` from the channel equations of every input group (Eq. 2-73).

    ``groups`` holds ``(mats, rhs, exps)`` per distinct input record
    (:func:`_group_equations`). The equations of all groups in ``[vec(B), vec(D^T)]`` are
    reduced by one running QR (one group: a single QR of all of them, as with the
    thesis' shared input) and solved together; then each ``x0_j`` from its heads.
    """
    lv = l0 + n_exp * lj
    nm = n * m
    nglob = nm + lv * m
    r = np.zeros((0, nglob + 1))
    heads: list[tuple[list[int], np.ndarray] | None] = [None] * n_exp
    for mats, rhs, exps in groups:
        eq, heads_g = _group_equations(mats, rhs, n, m, l0, lj, exps, lv)
        for j, head in zip(exps, heads_g, strict=True):
            heads[int(j)] = head
        # Memory stays that of one group's equations, however many records there are.
        r = _qr_r(np.vstack([r, *eq]))
    theta = sla.lstsq(r[:, :nglob], r[:, nglob], check_finite=False, lapack_driver="gelsy")[0]
    d = theta[nm:].reshape(lv, m)
    x0 = np.empty((n_exp, n))
    ncols_j = n + nm + (l0 + lj) * m
    for j, head_j in enumerate(heads):
        rows_j, head = head_j
        known = np.concatenate([theta[:nm], d[rows_j].ravel()])
        x0[j] = sla.solve_triangular(
            head[:, :n], head[:, -1] - head[:, n:ncols_j] @ known, check_finite=False
        )
    return theta[:nm], d, x0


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
    u : ndarray, shape (N, m), or list or tuple of J such arrays
        Input shared by all experiments (thesis 2-2-2), or one input record per
        experiment (:func:`ident.compress.input_records`; equal records are one).
    ys : sequence of ndarray, each (N, l0 + lj)
        Outputs per experiment, reference channels first.
    l0 : int
        Number of reference outputs.
    frame : int, optional
        Samples per QR frame; the default keeps each frame near 32 MB.

    Returns
    -------
    B : ndarray, shape (n, m)
    D : ndarray, shape (l0 + J lj, m)
    x0 : ndarray, shape (J, n)
        Initial state of every experiment.

    Raises
    ------
    ValueError
        If the shapes do not fit (of ``ys`` or of the input records: one per experiment,
        all of one shape) or ``A`` / ``C`` are not finite.

    Notes
    -----
    For scalar output ``v`` of experiment ``j`` (Eqs. 2-70, 2-71)
    ``y_v(k) = C_v A^k x0_j + sum_tau (u_j(tau)^T (x) C_v A^(k-1-tau)) vec(B) + u_j(k)^T D_v^T``,
    stacked over all experiments with the columns ``[x0_1 .. x0_J, vec(B), vec(D^T)]``
    (Eq. 2-73); each experiment contributes the channels it recorded.

    All output channels share one structured regression: in the real modal basis of
    ``A`` (``A = V Lambda V^{-1}``, ``x~ = V^{-1} x``) the regressors of channel ``v``
    are ``W(k) G_v`` with ``W(k) = [z^k | sum_tau z^(k-1-tau) u(tau)^T | u(k)^T]``
    shared by every channel (one column per mode and input, the modes run by a compiled
    first-order filter) and ``G_v`` a block-diagonal matrix of the channel's ``C V``.
    ``W`` and all outputs are QR-compressed over time frames of bounded length,
    ``R <- qr([R; W_frame | Y_frame])`` (Eqs. 2-74 .. 2-76), so one factorisation of
    ``N x (n + nm + m)`` replaces one per channel and memory does not grow with ``N``. A
    running R factor rather than accumulated normal equations keeps the condition number
    of the regression instead of squaring it. Each ``x0_j`` is then eliminated by a QR
    with its columns first and ``[vec(B), vec(D^T)]`` solved together. With an input
    record per experiment, ``W`` differs between records: one running R factor per
    distinct record serves the channels of its experiments, and the equations of all
    records are reduced into one R before the solve (the same least-squares problem as
    stacking Eq. 2-73 over the experiments; with a shared input, the single factor of the
    thesis' case and the same arithmetic). When ``V`` is
    ill-conditioned (near-defective ``A``) the regressors are built in the given basis
    by a lifted block recursion and compressed channel by channel (the same solution,
    more work).

    References
    ----------
    Haverkamp (2001), PhD thesis TU Delft, Algorithm 3.3; thesis Eqs. (2-70) .. (2-76),
    Listing B.26.
    """
    a = np.asarray(a, dtype=float)
    c = np.asarray(c, dtype=float)
    n_exp = len(ys)
    if n_exp == 0:
        raise ValueError("need at least one output sequence in ys")
    records, index = input_records(u, n_exp)
    n_samples, m = records[0].shape
    n = a.shape[0]
    if a.shape != (n, n) or c.ndim != 2 or c.shape[1] != n:
        raise ValueError(f"need a square A and C with n columns, got {a.shape} and {c.shape}")
    if not (np.isfinite(a).all() and np.isfinite(c).all()):
        raise ValueError("A and C must be finite")
    ys = [np.asarray(y, dtype=float) for y in ys]
    lj = ys[0].shape[1] - l0
    for j, y in enumerate(ys):
        if y.shape != (n_samples, l0 + lj):
            raise ValueError(f"ys[{j}] has shape {y.shape}, expected {(n_samples, l0 + lj)}")
    _pool_rows(c, l0, lj, n_exp)  # checks the row count of C
    basis = _modal_basis(a) if n else (np.zeros((0, 0)), [])

    def groups() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        # The experiments of one input record share its regressors W(k): one running R
        # factor for all of their channels (with the thesis' shared input, one for the
        # whole campaign). A generator, so one group's equations are in memory at a time.
        for g, u_g in enumerate(records):
            exps = np.flatnonzero(index == g)
            if len(records) == 1:
                c_g = c
            else:
                rows = np.concatenate(
                    [np.arange(l0), *(l0 + j * lj + np.arange(lj) for j in exps)]
                )
                c_g = c[rows.astype(int)]
            ys_g = [ys[j] for j in exps]
            # An unstable A makes C A^k overflow; reported by _check_finite, by name.
            with np.errstate(over="ignore", invalid="ignore"):
                if basis is not None:
                    mats, rhs = _modal_compress(a, c_g, u_g, ys_g, l0, frame, basis)
                else:
                    mats, rhs = _direct_compress(a, c_g, u_g, ys_g, l0, frame)
            yield mats, rhs, exps

    v_basis = basis[0] if basis is not None else np.eye(n)
    vec_b, d, x0 = _solve_channels(groups(), n, m, l0, lj, n_exp)
    b = v_basis @ vec_b.reshape(m, n).T
    return b, d, x0 @ v_basis.T
