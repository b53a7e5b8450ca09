"""Validation beyond VAF: normalised RMS fit, frequency-response error, moved poles.

The thesis validates by VAF only (Tables 2-1 .. 2-10, Listing B.13). An identification
user also expects the fit figure of MATLAB's ``compare`` (normalised RMS error, which
unlike VAF also counts a bias in the simulated output) and, where the data set carries
the true model (the simulator's campaigns do), the error of the frequency response over
a band. :func:`moved_poles` reports what the stabilisation of Listing B.27 changed.

Functions
---------
fit_percent
    ``100 (1 - ||y - y_est|| / ||y - mean(y)||)`` per output.
frequency_response
    ``C (z I - A)^{-1} B + D`` (or ``s`` for continuous time) at given frequencies.
compare_frequency_response
    Magnitude and phase error of an estimated model against a true one over a band.
moved_poles
    Eigenvalues that a stabilisation moved, with frequency, damping and distance.
value_table
    Any per-output, per-position figure in the layout of the thesis' VAF tables.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ident.npzfile import check_abcd

__all__ = [
    "FrequencyResponseComparison",
    "compare_frequency_response",
    "compare_roving_model",
    "fit_percent",
    "frequency_response",
    "moved_poles",
    "moved_poles_message",
    "value_table",
]


def fit_percent(y: np.ndarray, y_est: np.ndarray) -> np.ndarray:
    """Normalised RMS fit per output in percent (MATLAB ``compare``'s NRMSE fit).

    Parameters
    ----------
    y, y_est : array_like, shape (N, l)
        Measured and simulated outputs.

    Returns
    -------
    ndarray, shape (l,)
        ``100 (1 - ||y_i - y_est_i||_2 / ||y_i - mean(y_i)||_2)``; 100 is a perfect fit,
        0 is no better than the mean, negative is worse than the mean (kept, not clipped
        as VAF is, so that a model worse than nothing shows as such).

    Raises
    ------
    ValueError
        Shapes differ, the data are not finite, or an output is constant (its fit is
        undefined, ``0 / 0``).

    Notes
    -----
    For a zero-mean error, ``fit = 100 (1 - sqrt(1 - VAF / 100))``: a VAF of 99 % is a
    fit of 90 %. Unlike VAF (thesis Listing B.13, which uses variances) the fit counts a
    constant offset of ``y_est`` as error.

    References
    ----------
    L. Ljung, System Identification Toolbox, ``compare`` (NRMSE fit); thesis Listing B.13
    for the VAF it complements.
    """
    y = np.asarray(y, dtype=float)
    y_est = np.asarray(y_est, dtype=float)
    if y.ndim == 1:
        y, y_est = y[:, None], y_est.reshape(-1, 1)
    if y.shape != y_est.shape or y.ndim != 2:
        raise ValueError(f"y has shape {y.shape} but y_est has shape {y_est.shape}")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(y_est))):
        raise ValueError("y and y_est must be finite to compute a fit")
    spread = np.linalg.norm(y - y.mean(axis=0), axis=0)
    if np.any(spread == 0):
        const = np.flatnonzero(spread == 0).tolist()
        raise ValueError(f"outputs {const} of y are constant: their fit is undefined")
    return 100.0 * (1.0 - np.linalg.norm(y - y_est, axis=0) / spread)


def frequency_response(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    frequencies: np.ndarray,
    dt: float,
) -> np.ndarray:
    """Frequency response of a state-space model, shape ``(F, l, m)``.

    Parameters
    ----------
    a, b, c, d : array_like
        The model.
    frequencies : array_like, shape (F,)
        Frequencies in Hz.
    dt : float
        Sample time in seconds; ``0`` for a continuous-time model.

    Returns
    -------
    ndarray of complex, shape (F, l, m)
        ``C (z I - A)^{-1} B + D`` with ``z = exp(j 2 pi f dt)``, or ``s = j 2 pi f``.

    Notes
    -----
    ``A`` is reduced to upper Hessenberg form once, ``A = Q H Q^T``; every frequency is
    then one solve with ``z I - H`` (Laub's method, as ``control``'s ``freqresp`` and
    SLICOT ``TB05AD``).
    """
    a, b, c, d = check_abcd(a, b, c, d)
    f = np.asarray(frequencies, dtype=float).ravel()
    if not np.all(np.isfinite(f)) or np.any(f < 0):
        raise ValueError("frequencies must be finite and non-negative (Hz)")
    if not (np.isfinite(dt) and dt >= 0):
        raise ValueError(f"dt must be a non-negative sample time, got {dt!r}")
    if dt > 0 and np.any(f > 0.5 / dt):
        raise ValueError(f"frequencies must not exceed the Nyquist frequency {0.5 / dt:g} Hz")
    w = 2j * np.pi * f
    z = np.exp(w * dt) if dt > 0 else w
    n = a.shape[0]
    out = np.empty((f.size, c.shape[0], b.shape[1]), dtype=complex)
    if n == 0:
        out[:] = d
        return out
    h, q = sla.hessenberg(a, calc_q=True)
    qb, cq = q.T @ b, c @ q
    eye = np.eye(n)
    for k, zk in enumerate(z):
        out[k] = cq @ np.linalg.solve(zk * eye - h, qb) + d
    return out


@dataclass(frozen=True)
class FrequencyResponseComparison:
    """Result of :func:`compare_frequency_response`.

    Attributes
    ----------
    frequencies : ndarray, shape (F,)
        Hz, log-spaced over the band.
    estimated, true : ndarray of complex, shape (F, l, m)
    magnitude_error_db : ndarray, shape (l, m)
        Per channel pair, RMS over the band of ``20 log10 |G_est / G_true|``.
    phase_error_deg : ndarray, shape (l, m)
        Per channel pair, RMS over the band of the wrapped ``angle(G_est / G_true)``.
    output_magnitude_error_db, output_phase_error_deg : ndarray, shape (l,)
        Per output, the same errors averaged over inputs and frequencies with weights
        ``|G_true|^2``, so that where the true response is negligible (an input that
        barely reaches an output) the figure is not dominated by it.
    relative_error : ndarray, shape (l,)
        Per output, ``||G_est - G_true|| / ||G_true||`` over inputs and frequencies.
    """

    frequencies: np.ndarray
    estimated: np.ndarray
    true: np.ndarray
    magnitude_error_db: np.ndarray
    phase_error_deg: np.ndarray
    output_magnitude_error_db: np.ndarray
    output_phase_error_deg: np.ndarray
    relative_error: np.ndarray


def compare_frequency_response(
    estimated: Sequence[np.ndarray],
    true: Sequence[np.ndarray],
    *,
    dt: float,
    band: tuple[float, float],
    true_dt: float | None = None,
    delay: int = 0,
    n_frequencies: int = 200,
) -> FrequencyResponseComparison:
    """Magnitude and phase error of an estimated model against the true one over a band.

    Parameters
    ----------
    estimated : (A, B, C, D)
        The identified discrete model (sample time ``dt``).
    true : (A, B, C, D)
        The true model with the same inputs and outputs, in the same order.
    dt : float
        Sample time of ``estimated`` in seconds.
    band : (float, float)
        Lowest and highest frequency in Hz, ``0 < low < high <= 1 / (2 dt)``.
    true_dt : float, optional
        Sample time of ``true``; ``0`` for continuous time; default ``dt``.
    delay : int
        Samples (of ``dt``) by which the identification data's outputs were advanced
        (the removal of the known delay, thesis 2-2-9): ``true`` is compared as
        ``z^delay G_true``.
    n_frequencies : int
        Log-spaced frequencies in the band.

    Returns
    -------
    FrequencyResponseComparison

    Raises
    ------
    ValueError
        Mismatched channel counts, a band outside ``(0, Nyquist]``, a true response that
        is zero over the band for every input of some output, or non-finite responses.

    Notes
    -----
    The identified model is only defined up to a similarity transform, so models are
    compared by their transfer functions, never their matrices. The phase error is that
    of ``G_est / G_true``, wrapped to ``(-180, 180]`` degrees.

    References
    ----------
    L. Ljung, System Identification: Theory for the User, 2nd ed., 1999, §16.6 (model
    validation in the frequency domain).
    """
    est = check_abcd(*estimated)
    tru = check_abcd(*true)
    if est[2].shape[0] != tru[2].shape[0] or est[1].shape[1] != tru[1].shape[1]:
        raise ValueError(
            f"estimated has {est[2].shape[0]} outputs and {est[1].shape[1]} inputs, true "
            f"has {tru[2].shape[0]} and {tru[1].shape[1]}"
        )
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive sample time, got {dt!r}")
    true_dt = dt if true_dt is None else float(true_dt)
    lo, hi = (float(x) for x in band)
    if not 0 < lo < hi <= 0.5 / dt * (1 + 1e-12):
        raise ValueError(f"band must satisfy 0 < low < high <= {0.5 / dt:g} Hz, got {band}")
    if isinstance(n_frequencies, bool) or int(n_frequencies) < 2:
        raise ValueError(f"n_frequencies must be an integer >= 2, got {n_frequencies!r}")
    f = np.geomspace(lo, min(hi, 0.5 / dt), int(n_frequencies))
    g_est = frequency_response(*est, f, dt)
    g_true = frequency_response(*tru, f, true_dt)
    g_true = g_true * np.exp(2j * np.pi * f * delay * dt)[:, None, None]
    if not (np.all(np.isfinite(g_est)) and np.all(np.isfinite(g_true))):
        raise ValueError("a frequency response is not finite (a pole on the band?)")
    power = np.abs(g_true) ** 2
    total = power.sum(axis=(0, 2))
    if np.any(total == 0):
        raise ValueError(
            f"the true response of outputs {np.flatnonzero(total == 0).tolist()} is zero "
            "over the band: no error relative to it is defined"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = g_est / g_true
        mag_db = 20 * np.log10(np.abs(ratio))
    phase = np.degrees(np.angle(ratio))
    # Pairs with a zero true response have no relative error; they get weight 0 below.
    finite = np.isfinite(mag_db) & (power > 0)
    mag_db = np.where(finite, mag_db, 0.0)
    phase = np.where(finite, phase, 0.0)
    count = np.maximum(finite.sum(axis=0), 1)
    pair_mag = np.sqrt((mag_db**2).sum(axis=0) / count)
    pair_phase = np.sqrt((phase**2).sum(axis=0) / count)
    pair_mag[finite.sum(axis=0) == 0] = np.nan
    pair_phase[finite.sum(axis=0) == 0] = np.nan
    out_mag = np.sqrt((power * mag_db**2).sum(axis=(0, 2)) / total)
    out_phase = np.sqrt((power * phase**2).sum(axis=(0, 2)) / total)
    rel = np.sqrt((np.abs(g_est - g_true) ** 2).sum(axis=(0, 2)) / total)
    return FrequencyResponseComparison(
        f, g_est, g_true, pair_mag, pair_phase, out_mag, out_phase, rel
    )


def moved_poles(
    before: np.ndarray, after: np.ndarray, dt: float, *, atol: float = 1e-9
) -> list[tuple[complex, complex, float]]:
    """Eigenvalues that differ between two estimates of ``A``: ``(z_before, z_after, Hz)``.

    Parameters
    ----------
    before, after : ndarray, shape (n, n)
        ``A`` before and after a stabilisation (e.g. Listing B.27's projection).
    dt : float
        Sample time in seconds, for the frequencies.
    atol : float
        Eigenvalues closer than this count as unmoved.

    Returns
    -------
    list of (complex, complex, float)
        One entry per moved eigenvalue with a non-negative imaginary part (a conjugate
        pair is listed once), with its frequency ``|angle(z)| / (2 pi dt)``.

    Notes
    -----
    The pairing is by the Hungarian assignment of the eigenvalues on distance
    (``scipy.optimize.linear_sum_assignment``), so unmoved poles pair with themselves.
    """
    from scipy.optimize import linear_sum_assignment

    zb = np.linalg.eigvals(np.asarray(before, dtype=float))
    za = np.linalg.eigvals(np.asarray(after, dtype=float))
    rows, cols = linear_sum_assignment(np.abs(zb[:, None] - za[None, :]))
    out = []
    for i, k in zip(rows, cols, strict=True):
        if abs(zb[i] - za[k]) > atol and zb[i].imag >= 0:
            out.append(
                (complex(zb[i]), complex(za[k]), float(abs(np.angle(zb[i])) / (2 * np.pi * dt)))
            )
    return sorted(out, key=lambda t: -abs(t[0]))


def moved_poles_message(before: np.ndarray, after: np.ndarray, dt: float) -> str:
    """One line per moved pole of :func:`moved_poles`: frequency, ``|z|`` before and after."""
    moved = moved_poles(before, after, dt)
    parts = [f"{hz:.4g} Hz: |z| {abs(zb):.6g} -> {abs(za):.6g}" for zb, za, hz in moved]
    return f"{len(moved)} pole(s) (conjugate pairs once) moved: " + "; ".join(parts)


def value_table(
    values: np.ndarray,
    row_names: Sequence[str],
    positions: Sequence[int],
    *,
    unit: str = "%",
    decimals: int = 0,
    max_columns: int = 7,
) -> str:
    """Per-output, per-position figures in the layout of thesis Tables 2-1 .. 2-10.

    Like :func:`ident.simulate.vaf_table` for any figure and unit (fit in percent, errors
    in dB or degrees); a figure that is ``nan`` prints as ``n/a``.
    """
    values = np.asarray(values, dtype=float)
    if values.shape != (len(row_names), len(positions)):
        raise ValueError(
            f"values has shape {values.shape}, expected ({len(row_names)}, {len(positions)})"
        )
    cells = [
        [("n/a" if np.isnan(v) else f"{v:.{decimals}f}{unit}") for v in row] for row in values
    ]
    name_w = max([len("Sensor output"), *map(len, row_names)])
    cell_w = max(4, *(len(c) for row in cells for c in row), *(len(str(p)) for p in positions))
    blocks = []
    for start in range(0, len(positions), max_columns):
        cols = range(start, min(len(positions), start + max_columns))
        pos = f"{'':<{name_w}} | " + " ".join(f"{positions[k]!s:>{cell_w}}" for k in cols)
        lines = [f"{'Sensor output':<{name_w}} | Roving sensor position", pos, "-" * len(pos)]
        for name, row in zip(row_names, cells, strict=True):
            lines.append(f"{name:<{name_w}} | " + " ".join(f"{row[k]:>{cell_w}}" for k in cols))
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def compare_roving_model(
    model: object,
    experiments: Sequence[object],
    true_models: object,
    *,
    band: tuple[float, float],
    delay: int = 0,
    n_frequencies: int = 200,
) -> dict[int, FrequencyResponseComparison]:
    """:func:`compare_frequency_response` of a roving model at every position with a true one.

    Parameters
    ----------
    model : ident.RovingModel
        The identified model.
    experiments : sequence of ident.RovingExperiment
        The experiments it is compared for (one per position): their channel names
        pick the rows and columns of the true model, and only their actuated inputs
        (columns that are not identically zero) are compared.
    true_models : mapping of int to model
        Per roving position a model with ``A, B, C, D, dt, input_names, output_names``
        (:class:`ident.campaign_format.TrueModel`, as the simulator's campaigns hold).
        Positions without one are skipped.
    band, delay, n_frequencies
        As :func:`compare_frequency_response`; ``delay`` is the preprocessing's removed
        delay in samples.

    Returns
    -------
    dict of int to FrequencyResponseComparison
        Rows are the experiment's ``[reference, roving]`` outputs, columns its actuated
        inputs.

    Raises
    ------
    KeyError
        A true model lacks a channel that the experiments name.
    """
    out = {}
    a, b, c, d = model.A, model.B, model.C, model.D
    dt = float(model.system.dt)
    for e in experiments:
        tm = true_models.get(e.position) if hasattr(true_models, "get") else None
        if tm is None:
            continue
        names = [*e.ref_names, *e.rov_names]
        missing = [
            x for x in [*names, *e.input_names] if x not in (*tm.output_names, *tm.input_names)
        ]
        if missing:
            raise KeyError(f"the true model at position {e.position} has no channels {missing}")
        active = np.flatnonzero(np.any(np.asarray(e.u) != 0, axis=0))
        t_rows = [tm.output_names.index(x) for x in names]
        t_cols = [tm.input_names.index(e.input_names[k]) for k in active]
        rows = model.output_rows(e.position)
        out[e.position] = compare_frequency_response(
            (a, b[:, active], c[rows], d[np.ix_(rows, active)]),
            (tm.A, tm.B[:, t_cols], tm.C[t_rows], tm.D[np.ix_(t_rows, t_cols)]),
            dt=dt,
            true_dt=tm.dt,
            band=band,
            delay=delay,
            n_frequencies=n_frequencies,
        )
    return out
