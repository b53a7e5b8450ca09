"""Per-sample reference implementations of ``ident.bd.bd_regression`` and ``ident.simulate``.

The code of commit 2eedbc0 (before issue 14): Algorithm 2 with one QR-compressed R factor
per output channel and the regressors advanced one sample at a time in Python, and the
per-sample simulation and x0 estimate. Only the tests (results to rounding) and
``benchmarks/bench_ident.py`` (speed and memory ratios) use it; it is not product code.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg as sla

__all__ = ["bd_regression_loop", "estimate_x0_loop", "lsim_loop"]


def _qr_r(a: np.ndarray) -> np.ndarray:
    return sla.qr(a, mode="r", overwrite_a=True, check_finite=False)[0][: min(a.shape)]


def _states(a: np.ndarray, b: np.ndarray, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """State sequence ``x(0..N-1)`` of ``x(k+1) = A x(k) + B u(k)``."""
    n_samples = u.shape[0]
    x = np.empty((n_samples, a.shape[0]))
    bu = u @ b.T
    xk = np.array(x0, dtype=float)
    at = a.T
    for k in range(n_samples):
        x[k] = xk
        xk = xk @ at + bu[k]
    return x


def lsim_loop(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    u: np.ndarray,
    x0: np.ndarray | None = None,
) -> np.ndarray:
    """Listing B.10 as of commit 2eedbc0: the per-sample recursion."""
    a, b, c, d, u = (np.asarray(v, dtype=float) for v in (a, b, c, d, u))
    if u.ndim != 2 or u.shape[1] != b.shape[1]:
        raise ValueError(f"u must be (N, {b.shape[1]}), got shape {u.shape}")
    x0 = np.zeros(a.shape[0]) if x0 is None else np.asarray(x0, dtype=float)
    return _states(a, b, u, x0) @ c.T + u @ d.T


def estimate_x0_loop(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    *,
    frame: int = 4096,
) -> np.ndarray:
    """Listing B.5 as of commit 2eedbc0: ``C A^k`` built one sample at a time."""
    a, b, c, d, u, y = (np.asarray(v, dtype=float) for v in (a, b, c, d, u, y))
    n = a.shape[0]
    resid = y - lsim_loop(a, b, c, d, u)
    r = np.zeros((0, n + 1))
    row = c.copy()
    for start in range(0, y.shape[0], frame):
        stop = min(y.shape[0], start + frame)
        cak = np.empty((stop - start, c.shape[0], n))
        for t in range(stop - start):
            cak[t] = row
            row = row @ a
        block = np.hstack([cak.reshape(-1, n), resid[start:stop].reshape(-1, 1)])
        stacked = np.vstack([r, block])
        r = sla.qr(stacked, mode="r", check_finite=False)[0][: min(n + 1, len(stacked))]
    return sla.lstsq(r[:, :n], r[:, n], check_finite=False, lapack_driver="gelsy")[0]


def bd_regression_loop(
    a: np.ndarray,
    c: np.ndarray,
    u: np.ndarray,
    ys: Sequence[np.ndarray],
    l0: int,
    *,
    frame: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Algorithm 2 as of commit 2eedbc0: one R factor per output channel."""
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
