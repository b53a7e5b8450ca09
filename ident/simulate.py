"""Validation: initial state per experiment, simulation, VAF and VAF tables.

Thesis 2-2-9 (Tables 2-1 .. 2-10) and Listings B.5 (``dinit_batch``), B.10
(``lsim_batch``) and B.13 (``vaf_batch``). Simulation and the x0 estimate use a lifted
block recursion (matrix products over blocks of samples, one Python step per block), not
a loop per sample; ``scipy.signal.dlsim`` loops per sample, and the modal ``lfilter``
recursion of :func:`ident.statespace.simulate` loses digits on near-defective ``A``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg as sla

__all__ = ["estimate_x0", "lsim", "vaf", "vaf_table"]


# Samples per block of the lifted recursion: the in-block convolution costs O(L l m) per
# sample in one matrix product, the block-to-block recursion one Python step per L samples.
_BLOCK = 32


def _powers(a: np.ndarray, c: np.ndarray, count: int) -> np.ndarray:
    """``[C; C A; ...; C A^(count-1)]`` as an array of shape ``(count, l, n)``.

    Built by doubling (``O_2k = [O_k; O_k A^k]``): ``log2(count)`` matrix products
    instead of one per power.
    """
    out = np.empty((count, c.shape[0], a.shape[0]))
    if count == 0:
        return out
    out[0] = c
    have, ak = 1, a
    while have < count:
        take = min(have, count - have)
        out[have : have + take] = out[:take] @ ak
        have += take
        ak = ak @ ak
    return out


def _response(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, u: np.ndarray, x0: np.ndarray
) -> np.ndarray:
    """``C x(k)`` for ``k = 0..N-1`` of ``x(k+1) = A x(k) + B u(k)``, ``x(0) = x0``.

    Lifted (block) recursion: with blocks of ``L`` samples and ``x_i`` the state at the
    start of block ``i``, ``y(iL + t) = C A^t x_i + sum_{s<t} C A^(t-1-s) B u(iL + s)``
    (one product of all blocks with the block-Toeplitz matrix of Markov parameters) and
    ``x_{i+1} = A^L x_i + [A^(L-1) B ... B] u_i`` (one Python step per block).
    """
    n_samples, m = u.shape
    n, l = a.shape[0], c.shape[0]
    if n_samples == 0 or n == 0:
        return np.zeros((n_samples, l))
    big = min(_BLOCK, n_samples)
    nb = -(-n_samples // big)
    ub = np.zeros((nb * big, m))
    ub[:n_samples] = u
    ub = ub.reshape(nb, big * m)
    obs = _powers(a, c, big)  # C A^t, t < L
    ctr = _powers(a.T, b.T, big)  # (A^t B)^T, t < L
    markov = obs[: big - 1] @ b  # C A^i B, i < L - 1
    toep = np.zeros((big, l, big, m))
    for lag in range(1, big):
        # y(t) gets C A^(lag-1) B u(t - lag)
        t = np.arange(lag, big)
        toep[t, :, t - lag, :] = markov[lag - 1]
    y = ub @ toep.reshape(big * l, big * m).T
    drive = ub @ ctr[::-1].reshape(big * m, n)  # [A^(L-1) B ... B] u_i
    a_big_t = np.linalg.matrix_power(a, big).T
    xs = np.empty((nb, n))
    xk = np.array(x0, dtype=float)
    for i in range(nb):
        xs[i] = xk
        xk = xk @ a_big_t + drive[i]
    y += xs @ obs.reshape(big * l, n).T
    return y.reshape(nb * big, l)[:n_samples]


def lsim(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    u: np.ndarray,
    x0: np.ndarray | None = None,
) -> np.ndarray:
    """Response ``y (N, l)`` of the discrete model ``(A, B, C, D)`` to ``u (N, m)``.

    ``x0`` is the state at sample 0 (default zero).

    Notes
    -----
    ``y(k) = C A^k x0 + sum_{tau<k} C A^(k-1-tau) B u(tau) + D u(k)`` (thesis Eq. 2-70),
    evaluated by a lifted block recursion: blocks of 32 samples are convolved with the
    Markov parameters in one matrix product, and only the block-to-block state update
    is a Python loop (one step per 32 samples). It agrees with the per-sample recursion
    of Listing B.10 to rounding (about ``1e-12`` relative for stable models).
    """
    a, b, c, d, u = (np.asarray(v, dtype=float) for v in (a, b, c, d, u))
    if u.ndim != 2 or u.shape[1] != b.shape[1]:
        raise ValueError(f"u must be (N, {b.shape[1]}), got shape {u.shape}")
    x0 = np.zeros(a.shape[0]) if x0 is None else np.asarray(x0, dtype=float)
    if x0.shape != (a.shape[0],):
        raise ValueError(f"x0 must have shape ({a.shape[0]},), got {x0.shape}")
    return _response(a, b, c, u, x0) + u @ d.T


def estimate_x0(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    *,
    frame: int = 256,
) -> np.ndarray:
    """Least-squares initial state of one experiment given the model (Listing B.5).

    Parameters
    ----------
    a, b, c, d : ndarray
        Model; ``c`` and ``d`` are the rows of the outputs in ``y``.
    u : ndarray, shape (N, m)
    y : ndarray, shape (N, l)
    frame : int
        Samples per frame: memory is ``O(frame l n)``, independent of ``N``; short
        frames keep the one QR of ``O_F`` cheap.

    Returns
    -------
    x0 : ndarray, shape (n,)

    Notes
    -----
    ``y(k) - y_0(k) = C A^k x0`` with ``y_0`` the zero-state response (thesis Eq. 2-70).
    The rows of frame ``i`` are ``O_F A^(iF)`` with one ``O_F = [C; ...; C A^(F-1)] =
    Q_F R_F`` for all frames, so each frame reduces to the ``n`` rows
    ``R_F A^(iF) x0 = Q_F^T r_i`` (the QR compression of Eq. 2-74 without a loop over
    samples); the reduced frames are stacked and solved by least squares.
    """
    a, b, c, d, u, y = (np.asarray(v, dtype=float) for v in (a, b, c, d, u, y))
    n = a.shape[0]
    if frame < 1:
        raise ValueError(f"frame must be a positive number of samples, got {frame}")
    n_samples, l = y.shape[0], c.shape[0]
    resid = y - lsim(a, b, c, d, u)
    frame = min(frame, max(n_samples, 1))
    obs = _powers(a, c, frame).reshape(frame * l, n)
    q_f, r_f = sla.qr(obs, mode="economic", check_finite=False)
    a_frame = np.linalg.matrix_power(a, frame)
    parts = [np.zeros((0, n + 1))]
    p = np.eye(n)  # A^(frame start)
    for start in range(0, n_samples, frame):
        r_i = resid[start : start + frame].reshape(-1)
        if r_i.size == obs.shape[0]:
            parts.append(np.hstack([r_f @ p, (q_f.T @ r_i)[:, None]]))
        else:  # the last, shorter frame: its rows as they are
            parts.append(np.hstack([obs[: r_i.size] @ p, r_i[:, None]]))
        p = p @ a_frame
    stacked = np.vstack(parts)
    r = sla.qr(stacked, mode="r", check_finite=False)[0][: min(n + 1, len(stacked))]
    return sla.lstsq(r[:, :n], r[:, n], check_finite=False, lapack_driver="gelsy")[0]


def vaf(y: np.ndarray, y_est: np.ndarray) -> np.ndarray:
    """Variance accounted for per output, in percent (Listing B.13).

    ``VAF_i = max(0, 1 - var(y_i - y_est_i) / var(y_i)) * 100``, as the LTI System
    Identification Toolbox's ``vaf`` that the thesis used.
    """
    y = np.asarray(y, dtype=float)
    y_est = np.asarray(y_est, dtype=float)
    if y.shape != y_est.shape:
        raise ValueError(f"y has shape {y.shape} but y_est has shape {y_est.shape}")
    var_y = np.var(y, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(var_y > 0, np.var(y - y_est, axis=0) / var_y, np.inf)
    return np.maximum(0.0, 1.0 - ratio) * 100.0


def vaf_table(
    values: np.ndarray,
    row_names: Sequence[str],
    positions: Sequence[int],
    *,
    max_columns: int = 7,
    decimals: int = 0,
) -> str:
    """Format VAFs in the layout of thesis Tables 2-1 .. 2-10.

    Parameters
    ----------
    values : ndarray, shape (rows, J)
        VAF in percent, one column per experiment (roving sensor position).
    row_names : sequence of str
        Output names (reference outputs, then the roving sensor's channels).
    positions : sequence of int
        Roving sensor position of every column.
    max_columns : int
        Positions per block; wider tables are split as in Table 2-2.
    decimals : int
        Decimals of the percentages.

    Returns
    -------
    str
    """
    values = np.asarray(values, dtype=float)
    if values.shape != (len(row_names), len(positions)):
        raise ValueError(
            f"values has shape {values.shape}, expected ({len(row_names)}, {len(positions)})"
        )
    name_w = max([len("Sensor output"), *map(len, row_names)])
    cell_w = max(4 + decimals + (decimals > 0), *(len(str(p)) for p in positions))
    blocks = []
    for start in range(0, len(positions), max_columns):
        cols = range(start, min(len(positions), start + max_columns))
        head = f"{'Sensor output':<{name_w}} | Roving sensor position"
        pos = f"{'':<{name_w}} | " + " ".join(f"{positions[k]!s:>{cell_w}}" for k in cols)
        rule = "-" * len(pos)
        lines = [head, pos, rule]
        for i, name in enumerate(row_names):
            cells = " ".join(f"{values[i, k]:>{cell_w - 1}.{decimals}f}%" for k in cols)
            lines.append(f"{name:<{name_w}} | {cells}")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)
