"""Transmissibility: the H1 estimate from records and the exact one of a linear model.

:func:`transmissibility_h1` estimates ``H`` with ``y = H x`` from records;
:func:`transmissibility_exact` computes the quantity it estimates from a discrete
``control.StateSpace`` model (through :func:`frequency_response`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg, signal

from cvip_sim.control.metrics._checks import _discrete, _rate, _record

__all__ = [
    "Transmissibility",
    "frequency_response",
    "transmissibility_exact",
    "transmissibility_h1",
]


@dataclass(frozen=True)
class Transmissibility:
    """An H1 frequency-response estimate ``H(f)`` from ``x`` to ``y``.

    Attributes
    ----------
    freqs : ndarray, shape (F,)
        Hz.
    h : ndarray, shape (F, ny, nx)
        ``y = H x`` in the least-squares sense at each frequency.
    input_singular_values : ndarray, shape (F, nx)
        Singular values of the input cross-spectral matrix ``S_xx`` of the inputs scaled
        to unit RMS (descending, (unit RMS)^2/Hz): how many
        independent directions the excitation had. Directions below ``rcond`` times the
        largest are not identified (the estimate is the minimum-norm one there).
    rank : ndarray of int, shape (F,)
        Identified rank per frequency.
    coherence : ndarray, shape (F, ny)
        Multiple coherence of each output with all inputs, in [0, 1].
    """

    freqs: np.ndarray
    h: np.ndarray
    input_singular_values: np.ndarray
    rank: np.ndarray
    coherence: np.ndarray

    def magnitude_db(self, output: int, inp: int) -> np.ndarray:
        """``20 log10 |H[:, output, inp]|``."""
        return 20.0 * np.log10(np.maximum(np.abs(self.h[:, output, inp]), 1e-300))


def _cross_spectra(x: np.ndarray, y: np.ndarray, fs: float, nperseg: int):
    # scipy's csd(a, b) = E[conj(A) B]; S_yx[i, j] = E[Y_i conj(X_j)] = csd(x_j, y_i).
    f, s_yx = signal.csd(x.T[None, :, :], y.T[:, None, :], fs=fs, nperseg=nperseg, axis=-1)
    _, s_xx = signal.csd(x.T[None, :, :], x.T[:, None, :], fs=fs, nperseg=nperseg, axis=-1)
    _, s_yy = signal.welch(y.T, fs=fs, nperseg=nperseg, axis=-1)
    return f, np.moveaxis(s_yx, -1, 0), np.moveaxis(s_xx, -1, 0), s_yy.T


def _min_norm_solve(
    a: np.ndarray, b: np.ndarray, rcond: float, max_rank: int | None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Minimum-norm least-squares ``a x = b`` on at most ``max_rank`` singular directions.

    Returns ``(x, singular values of a, rank used)``; directions below ``rcond * s_max``
    are dropped as well. Through the SVD (no explicit inverse).
    """
    u, sv, vh = np.linalg.svd(a, full_matrices=False)
    keep = int(np.sum(sv > rcond * sv[0])) if sv.size and sv[0] > 0 else 0
    if max_rank is not None:
        keep = min(keep, int(max_rank))
    x = vh[:keep].conj().T @ ((u[:, :keep].conj().T @ b) / sv[:keep, None])
    return x, sv, keep


def transmissibility_h1(
    x: np.ndarray,
    y: np.ndarray,
    sample_rate: float,
    *,
    nperseg: int = 1024,
    rcond: float = 1e-6,
    max_rank: int | None = None,
) -> Transmissibility:
    """H1 estimate ``H = S_yx S_xx^{-1}`` of the transmissibility from ``x`` to ``y``.

    Parameters
    ----------
    x : array_like, shape (N, nx)
        Input motion (e.g. the 6-DOF pedestal-bottom acceleration).
    y : array_like, shape (N, ny)
        Output motion (e.g. the 6-DOF POI acceleration).
    sample_rate : float
    nperseg : int
        Welch segment length (Hann, 50 % overlap).
    rcond : float
        Relative cut-off of ``S_xx``'s singular values (see Notes).
    max_rank : int, optional
        At most this many directions of ``S_xx`` are used: the number of independent
        sources that drive ``x`` (three voice coils), when it is known. Without it a
        rank-deficient excitation is cut by ``rcond`` alone, and the spectral leakage of
        a finite record leaves the unexcited directions well above any useful ``rcond``
        (1e-4 .. 1e-3 of the largest for a lightly damped plant): their inverse then
        dominates ``H``.

    Returns
    -------
    Transmissibility

    Raises
    ------
    ValueError
        Shapes, NaN, records shorter than two segments, ``rcond`` not in (0, 1),
        ``max_rank`` not in ``1..nx``.

    Notes
    -----
    With cross-spectral matrices ``S_yx = E[Y X^H]`` and ``S_xx = E[X X^H]`` from
    ``scipy.signal.csd`` (Welch averaging), the H1 estimator solves ``H S_xx = S_yx``,
    i.e. ``S_xx^T H^T = S_yx^T`` by least squares (``numpy.linalg.lstsq``, SVD-based,
    no explicit inverse). It is unbiased for noise on ``y`` only. If the excitation spans
    fewer independent directions than ``nx`` (three voice coils moving a 6-DOF pedestal:
    ``S_xx`` has rank 3) the system is underdetermined; singular values below
    ``rcond * s_max`` are dropped and ``H`` is the minimum-norm solution, exact on the
    excited subspace. That minimum norm is taken with every input channel scaled to unit
    RMS (and ``H`` scaled back), so it does not depend on the inputs' units. The multiple
    coherence is
    ``gamma_i^2 = (S_yx S_xx^+ S_xy)_ii / S_yy,ii``.

    References
    ----------
    J. S. Bendat and A. G. Piersol, *Random Data*, 4th ed., Wiley, 2010, ch. 7.
    """
    xa, ya = _record("x", x), _record("y", y)
    if xa.shape[0] != ya.shape[0]:
        raise ValueError(f"x and y must have the same length, got {xa.shape[0]} and {ya.shape[0]}")
    fs = _rate(sample_rate)
    if not (0 < rcond < 1):
        raise ValueError(f"rcond must be in (0, 1), got {rcond!r}")
    if max_rank is not None and not (
        isinstance(max_rank, int | np.integer) and 1 <= max_rank <= xa.shape[1]
    ):
        raise ValueError(f"max_rank must be an int in 1..{xa.shape[1]} or None, got {max_rank!r}")
    nper = int(nperseg)
    if nper < 8 or xa.shape[0] < 2 * nper:
        raise ValueError(
            f"need nperseg >= 8 and at least two segments (N >= {2 * nper}), got "
            f"nperseg={nperseg}, N={xa.shape[0]}"
        )
    xa = xa - xa.mean(axis=0)
    ya = ya - ya.mean(axis=0)
    # Solve in input channels of unit RMS, so that the minimum-norm solution of a
    # rank-deficient S_xx does not depend on the units of the inputs (m/s^2 against
    # rad/s^2 in a 6-DOF record); H is scaled back afterwards.
    scale = np.sqrt(np.mean(xa**2, axis=0))
    if np.any(scale == 0):
        raise ValueError(f"x has constant columns {np.flatnonzero(scale == 0).tolist()}")
    xa = xa / scale
    f, s_yx, s_xx, s_yy = _cross_spectra(xa, ya, fs, nper)
    nf, ny, nx = s_yx.shape
    h = np.empty((nf, ny, nx), dtype=complex)
    sv = np.empty((nf, nx))
    rank = np.empty(nf, dtype=int)
    coh = np.empty((nf, ny))
    for k in range(nf):
        sol, sv[k], rank[k] = _min_norm_solve(s_xx[k].T, s_yx[k].T, rcond, max_rank)
        explained = np.real(np.einsum("ij,ij->i", sol.T @ s_xx[k], sol.T.conj()))
        coh[k] = np.clip(explained / np.maximum(s_yy[k], 1e-300), 0.0, 1.0)
        h[k] = sol.T / scale
    return Transmissibility(freqs=f, h=h, input_singular_values=sv, rank=rank, coherence=coh)


def frequency_response(
    sys: control.StateSpace,
    freqs_hz: np.ndarray,
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
) -> np.ndarray:
    """``G(e^{j 2 pi f dt})`` of a discrete model on a frequency grid, shape ``(F, p, m)``.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete model.
    freqs_hz : array_like, shape (F,)
        Frequencies in ``[0, Nyquist]``, Hz.
    inputs, outputs : sequence of str, optional
        The ports (default all), in the order of the result's axes.

    Returns
    -------
    ndarray of complex, shape (F, len(outputs), len(inputs))

    Raises
    ------
    KeyError
        Unknown port names.
    ValueError
        Continuous time, frequencies outside ``[0, Nyquist]`` or not finite.

    Notes
    -----
    ``A`` is balanced by an exact power-of-two diagonal scaling and brought to complex
    Schur form ``A = Q T Q^H`` once; then ``G(z) = C Q (z I - T)^{-1} Q^H B + D`` needs one
    triangular solve per frequency, ``O(n^2)`` instead of the ``O(n^3)`` of a dense solve.
    Both steps are backward stable, so a fine grid over the lightly damped modes of a
    200-state loop costs seconds, not minutes.
    """
    dt = _discrete(sys, "sys")
    f = np.asarray(freqs_hz, dtype=float).ravel()
    if f.size == 0 or not np.all(np.isfinite(f)) or f.min() < 0 or f.max() > 0.5 / dt:
        raise ValueError(f"freqs_hz must be finite, non-empty and in [0, {0.5 / dt:g}] Hz")
    # Imported here: the cvip_sim.control package pulls in the designs and ident.
    from cvip_sim.control.statespace import matrices, select

    a, b, c, d = matrices(select(sys, inputs=inputs, outputs=outputs))
    if a.shape[0] == 0:
        return np.broadcast_to(d, (f.size, *d.shape)).astype(complex)
    _, (scale, _) = linalg.matrix_balance(a, permute=False, separate=True)
    a = a / scale[:, None] * scale[None, :]
    t, q = linalg.schur(a, output="complex")
    bq = q.conj().T @ (b / scale[:, None])
    cq = (c * scale[None, :]) @ q
    z = np.exp(2j * np.pi * f * dt)
    out = np.empty((f.size, d.shape[0], d.shape[1]), dtype=complex)
    diag = np.diag_indices(a.shape[0])
    for k, zk in enumerate(z):
        m = -t
        m[diag] += zk
        out[k] = cq @ linalg.solve_triangular(m, bq, check_finite=False) + d
    return out


def transmissibility_exact(
    sys: control.StateSpace,
    freqs_hz: np.ndarray,
    *,
    inputs: Sequence[str],
    x_outputs: Sequence[str],
    y_outputs: Sequence[str],
    x_scale: np.ndarray | None = None,
    rcond: float = 1e-10,
) -> Transmissibility:
    """The transmissibility from ``x`` to ``y`` of a linear model driven at ``inputs``.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete model (e.g. the plant's linearisation, or its feedback interconnection
        with a controller) with the excitation ``inputs`` (the voice coils) and outputs
        ``x_outputs`` (the pedestal-bottom motion) and ``y_outputs`` (the POI motion).
    freqs_hz : array_like, shape (F,)
        Frequency grid, Hz.
    inputs, x_outputs, y_outputs : sequence of str
        Port names.
    x_scale : array_like, shape (nx,), optional
        Positive scale of every ``x`` channel for the minimum-norm choice (see Notes);
        pass the RMS of the ``x`` columns of a record to get exactly the quantity that
        :func:`transmissibility_h1` estimates from it. Default: ones (``x`` in its units).
    rcond : float
        Relative cut-off of the singular values of the scaled ``G_x``.

    Returns
    -------
    Transmissibility
        ``h`` exact; ``input_singular_values`` the singular values of the scaled input
        response ``diag(1 / x_scale) G_x`` (an amplitude, not a spectrum), ``rank`` their
        count above ``rcond``, ``coherence`` one (a noise-free model).

    Raises
    ------
    KeyError, ValueError
        Unknown names, a bad grid (:func:`frequency_response`), a non-positive scale.

    Notes
    -----
    With ``x = G_x w`` and ``y = G_y w`` for the excitation ``w``, the transmissibility is
    the ``H`` with ``H G_x = G_y``. When ``x`` has more channels than there are
    independent inputs (six pedestal-bottom DOF, three voice coils) this only fixes ``H``
    on the excited subspace; the minimum-norm solution in channels scaled by
    ``D = diag(1 / x_scale)``, ``H = G_y (D G_x)^+ D``, is the limit of the H1 estimate
    ``S_yx S_xx^+`` for any full-rank input spectrum (``S_xx = G_x S_ww G_x^H``), which is
    why the estimator's scaling is an argument here. With as many ``x`` channels as
    inputs (e.g. the three linear pedestal-bottom accelerations against three coils)
    ``H = G_y G_x^{-1}`` is unique and ``x_scale`` does not matter. Solved per frequency
    by the SVD (no explicit inverse).
    """
    ins, xs, ys = list(inputs), list(x_outputs), list(y_outputs)
    if not (0 < rcond < 1):
        raise ValueError(f"rcond must be in (0, 1), got {rcond!r}")
    g = frequency_response(sys, freqs_hz, inputs=ins, outputs=xs + ys)
    gx, gy = g[:, : len(xs)], g[:, len(xs) :]
    scale = np.ones(len(xs)) if x_scale is None else np.asarray(x_scale, dtype=float)
    if scale.shape != (len(xs),) or not np.all(np.isfinite(scale) & (scale > 0)):
        raise ValueError(
            f"x_scale must hold {len(xs)} positive finite values, got {np.shape(x_scale)}"
        )
    nf = g.shape[0]
    h = np.empty((nf, len(ys), len(xs)), dtype=complex)
    sv = np.empty((nf, min(len(xs), len(ins))))
    rank = np.empty(nf, dtype=int)
    for k in range(nf):
        # H' (D G_x) = G_y  <=>  (D G_x)^T H'^T = G_y^T; H = H' D.
        sol, s_k, rank[k] = _min_norm_solve((gx[k] / scale[:, None]).T, gy[k].T, rcond, None)
        sv[k] = s_k
        h[k] = sol.T / scale
    f = np.asarray(freqs_hz, dtype=float).ravel()
    return Transmissibility(
        freqs=f, h=h, input_singular_values=sv, rank=rank, coherence=np.ones((nf, len(ys)))
    )
