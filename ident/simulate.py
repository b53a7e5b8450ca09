"""Validation: initial state per experiment, simulation, VAF and VAF tables.

Thesis 2-2-9 (Tables 2-1 .. 2-10) and Listings B.5 (``dinit_batch``), B.10
(``lsim_batch``) and B.13 (``vaf_batch``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg as sla

__all__ = ["estimate_x0", "lsim", "vaf", "vaf_table"]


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
    """
    a, b, c, d, u = (np.asarray(v, dtype=float) for v in (a, b, c, d, u))
    if u.ndim != 2 or u.shape[1] != b.shape[1]:
        raise ValueError(f"u must be (N, {b.shape[1]}), got shape {u.shape}")
    x0 = np.zeros(a.shape[0]) if x0 is None else np.asarray(x0, dtype=float)
    return _states(a, b, u, x0) @ c.T + u @ d.T


def estimate_x0(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    *,
    frame: int = 4096,
) -> np.ndarray:
    """Least-squares initial state of one experiment given the model (Listing B.5).

    Parameters
    ----------
    a, b, c, d : ndarray
        Model; ``c`` and ``d`` are the rows of the outputs in ``y``.
    u : ndarray, shape (N, m)
    y : ndarray, shape (N, l)
    frame : int
        Samples per QR frame (memory independent of ``N``).

    Returns
    -------
    x0 : ndarray, shape (n,)

    Notes
    -----
    ``y(k) - y_0(k) = C A^k x0`` with ``y_0`` the zero-state response; the stacked
    equations are QR-compressed frame by frame (as Eq. 2-74) and solved by least squares.
    """
    a, b, c, d, u, y = (np.asarray(v, dtype=float) for v in (a, b, c, d, u, y))
    n = a.shape[0]
    resid = y - lsim(a, b, c, d, u)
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
