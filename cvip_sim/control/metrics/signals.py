"""Figures of merit of time-domain records: RMS, PSD, reductions, weighting, actuator usage.

Records ``x`` have shape ``(N, channels)`` (time along axis 0) at a sample rate in Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy import signal

from cvip_sim.control.metrics._checks import _rate, _record

__all__ = [
    "ActuatorUsage",
    "actuator_usage",
    "band_peak_db",
    "psd",
    "reduction_db",
    "rms",
    "weighted_signal",
]


def rms(x: np.ndarray, *, detrend: bool = True) -> np.ndarray:
    """Root mean square per column.

    Parameters
    ----------
    x : array_like, shape (N,) or (N, channels)
    detrend : bool
        Remove each column's mean first (gravity in proper acceleration, sensor offsets),
        i.e. return the standard deviation.

    Returns
    -------
    ndarray, shape (channels,)
    """
    arr = _record("x", x)
    if detrend:
        arr = arr - arr.mean(axis=0)
    return np.sqrt(np.mean(arr**2, axis=0))


def psd(
    x: np.ndarray, sample_rate: float, *, nperseg: int = 1024
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD per column (Hann window, 50 % overlap, mean removed).

    Returns ``(f, P)`` with ``P`` of shape ``(len(f), channels)`` in unit^2/Hz; ``nperseg``
    is shortened to ``N`` for short records.
    """
    arr = _record("x", x, min_rows=8)
    fs = _rate(sample_rate)
    nper = int(min(nperseg, arr.shape[0]))
    f, p = signal.welch(arr, fs=fs, nperseg=nper, axis=0, detrend="constant")
    return f, p


def reduction_db(reference: np.ndarray, controlled: np.ndarray) -> np.ndarray:
    """``20 log10(reference / controlled)`` elementwise: positive = an improvement.

    For RMS values (or amplitudes). Raises ``ValueError`` on shape mismatch or values that
    are not positive and finite.
    """
    ref = np.asarray(reference, dtype=float)
    ctl = np.asarray(controlled, dtype=float)
    if ref.shape != ctl.shape:
        raise ValueError(f"reference {ref.shape} and controlled {ctl.shape} differ in shape")
    for name, arr in (("reference", ref), ("controlled", ctl)):
        if not np.all(np.isfinite(arr) & (arr > 0)):
            raise ValueError(f"{name} must be positive and finite, got {arr}")
    return 20.0 * np.log10(ref / ctl)


def weighted_signal(
    weighting: control.StateSpace, z: np.ndarray, sample_rate: float
) -> np.ndarray:
    """``e = J z``: a record filtered by a discrete weighting filter, from zero state.

    Parameters
    ----------
    weighting : control.StateSpace
        ``J``, discrete with ``dt = 1 / sample_rate`` and ``z.shape[1]`` inputs.
    z : array_like, shape (N, inputs)
        The weighted quantity (e.g. POI accelerations with the mean removed: a constant
        such as gravity would ring through ``J``'s transient).
    sample_rate : float

    Returns
    -------
    ndarray, shape (N, outputs)
    """
    if not isinstance(weighting, control.StateSpace):
        raise TypeError(f"weighting must be a control.StateSpace, got {type(weighting).__name__}")
    fs = _rate(sample_rate)
    if not weighting.isdtime(strict=True) or abs(float(weighting.dt) * fs - 1) > 1e-9:
        raise ValueError(
            f"weighting must be discrete with dt = {1 / fs:g} s, got {weighting.dt!r}"
        )
    arr = _record("z", z)
    if arr.shape[1] != weighting.ninputs:
        raise ValueError(f"z has {arr.shape[1]} columns, weighting has {weighting.ninputs} inputs")
    a, b, c, d = (
        np.asarray(m, dtype=float) for m in (weighting.A, weighting.B, weighting.C, weighting.D)
    )
    if a.size == 0:
        return arr @ d.T
    _, y, _ = signal.dlsim((a, b, c, d, 1.0 / fs), arr)
    return np.asarray(y).reshape(arr.shape[0], -1)


def band_peak_db(
    freqs: np.ndarray, magnitude: np.ndarray, band: tuple[float, float]
) -> tuple[float, float]:
    """Largest ``20 log10 |magnitude|`` in ``band`` (Hz) and its frequency.

    Raises ``ValueError`` when the band holds no frequency.
    """
    f = np.asarray(freqs, dtype=float)
    mag = np.abs(np.asarray(magnitude))
    if f.shape != mag.shape or f.ndim != 1:
        raise ValueError(f"freqs {f.shape} and magnitude {mag.shape} must be equal 1-D shapes")
    lo, hi = band
    sel = np.flatnonzero((f >= lo) & (f <= hi))
    if sel.size == 0:
        raise ValueError(f"band {band} Hz holds none of the frequencies {f.min():g}..{f.max():g}")
    k = sel[np.argmax(mag[sel])]
    return float(20 * np.log10(max(mag[k], 1e-300))), float(f[k])


@dataclass(frozen=True)
class ActuatorUsage:
    """Actuator effort of a run.

    Attributes
    ----------
    rms : ndarray
        RMS command per channel (mean not removed).
    peak : ndarray
        Largest ``|command|`` per channel.
    saturated_fraction : ndarray
        Fraction of samples at or beyond a limit, per channel.
    range_fraction : ndarray
        ``peak`` relative to the limit on that side's magnitude.
    """

    rms: np.ndarray
    peak: np.ndarray
    saturated_fraction: np.ndarray
    range_fraction: np.ndarray


def actuator_usage(u: np.ndarray, low: np.ndarray, high: np.ndarray) -> ActuatorUsage:
    """RMS, peak and saturation of actuator commands ``u`` (N, channels) against limits."""
    arr = _record("u", u, min_rows=1)
    lo = np.broadcast_to(np.asarray(low, dtype=float), (arr.shape[1],))
    hi = np.broadcast_to(np.asarray(high, dtype=float), (arr.shape[1],))
    if np.any(lo >= hi):
        raise ValueError(f"need low < high for every channel, got low={lo}, high={hi}")
    sat = np.mean((arr <= lo) | (arr >= hi), axis=0)
    limit = np.maximum(np.abs(lo), np.abs(hi))
    peak = np.max(np.abs(arr), axis=0)
    return ActuatorUsage(
        rms=np.sqrt(np.mean(arr**2, axis=0)),
        peak=peak,
        saturated_fraction=sat,
        range_fraction=peak / limit,
    )
