"""Gaussian voice-coil noise: the one generator of white or band-limited coil currents.

The shaker's three voice coils carry the disturbance of a closed-loop run, fixed before
the run starts (thesis 3-1, Figure 3-2). When the disturbance is not the cold-plate
replication ``u_vc = C_vc s`` it is Gaussian noise on the coils, white or through a
Butterworth band-pass. Two users draw it, with different conventions, both here:

- :func:`cvip_sim.control.closed_loop.noise_disturbance`: three independent sequences,
  4th-order band-pass with a 1 s burn-in, scaled so that each channel's *sample* RMS
  equals ``rms`` exactly (``scale="sample"``);
- :class:`envs.disturbances.VoiceCoilNoise`: optionally correlated coils (a common sequence mixed
  in), a band-pass of any order from rest, scaled by the filter's impulse-response energy
  so that the *stationary* standard deviation is ``rms`` (``scale="stationary"``).

This module holds :func:`coil_noise` (the samples) and the pieces both users also need
on their own: :func:`bandpass_sos` (the shaping filter), :func:`stationary_gain` (its
RMS gain for unit white noise) and :func:`coil_mixing` (the correlation mix).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

__all__ = ["N_COILS", "bandpass_sos", "coil_mixing", "coil_noise", "stationary_gain"]

#: Number of voice coils (``vc_1..3``).
N_COILS = 3
_SCALES = ("sample", "stationary")


def bandpass_sos(band: tuple[float, float], sample_rate: float, order: int = 4) -> np.ndarray:
    """Butterworth band-pass ``band = (low, high)`` Hz of ``order`` (per edge), as SOS."""
    lo, hi = band
    return signal.butter(order, [lo, hi], btype="bandpass", fs=sample_rate, output="sos")


def stationary_gain(sos: np.ndarray, sample_rate: float, low: float) -> float:
    """RMS gain of ``sos`` for unit white noise: ``sqrt(sum h^2)``.

    ``h`` is the impulse response over ``20 sample_rate / low`` samples (twenty periods of
    the lower band edge, long enough for the band-pass to ring out).
    """
    impulse = np.zeros(int(20 * sample_rate / low))
    impulse[0] = 1.0
    return math.sqrt(float(np.sum(signal.sosfilt(sos, impulse) ** 2)))


def coil_mixing(correlation: float) -> np.ndarray:
    """``(3, 4)`` mix ``e_i = sqrt(c) n_0 + sqrt(1 - c) n_i`` of a common sequence ``n_0``
    (column 0) and three independent ones, giving coils of correlation ``c``."""
    c = correlation
    return np.hstack([np.full((N_COILS, 1), math.sqrt(c)), math.sqrt(1 - c) * np.eye(N_COILS)])


def coil_noise(
    rng: np.random.Generator,
    n: int,
    sample_rate: float,
    *,
    rms: float,
    band: tuple[float, float] | None = None,
    order: int = 4,
    correlation: float | None = None,
    burn_in: int = 0,
    scale: str = "sample",
) -> np.ndarray:
    """Gaussian noise on the three voice coils, white or band-limited, ``(n, 3)`` in A.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the standard normal draws (one call, ``(n + burn, k)`` values).
    n : int
        Samples returned.
    sample_rate : float
        Hz.
    rms : float
        Target RMS per coil, A (what it is the RMS *of* is set by ``scale``).
    band : (float, float), optional
        ``(low, high)`` Hz inside ``(0, sample_rate / 2)``: the noise goes through
        :func:`bandpass_sos` of ``order`` (``sosfilt`` from rest). None: white.
    order : int
        Butterworth order per band edge.
    correlation : float, optional
        None: three independent sequences (``k = 3`` normals per sample). A number ``c``
        in ``[0, 1)``: a common sequence is drawn as well (``k = 4``, the common one first)
        and mixed by :func:`coil_mixing` before the filter. ``c = 0`` still draws the
        common sequence, so it is not the same random stream as None.
    burn_in : int
        Band-limited noise only: samples filtered and dropped before the record, so that
        it starts stationary (white noise is stationary from its first sample and draws
        none).
    scale : {"sample", "stationary"}
        ``"sample"``: each channel is scaled so that its sample RMS (about zero) is
        ``rms`` exactly. ``"stationary"``: all channels are scaled by ``rms`` over
        :func:`stationary_gain` of the filter (1 for white noise), so that ``rms`` is the
        stationary standard deviation (the sample RMS scatters around it).

    Returns
    -------
    ndarray, shape (n, 3)

    Raises
    ------
    ValueError
        Unknown ``scale``, a negative ``burn_in``, ``correlation`` outside
        ``[0, 1)``, a band not inside ``(0, sample_rate / 2)``.
    """
    if scale not in _SCALES:
        raise ValueError(f"scale must be one of {_SCALES}, got {scale!r}")
    if burn_in < 0:
        raise ValueError(f"burn_in must be >= 0, got {burn_in!r}")
    if correlation is not None and not 0 <= correlation < 1:
        raise ValueError(f"correlation must be None or in [0, 1), got {correlation!r}")
    if band is not None and not 0 < band[0] < band[1] < sample_rate / 2:
        raise ValueError(
            f"band must satisfy 0 < low < high < {sample_rate / 2:g} Hz, got {band!r}"
        )
    burn = 0 if band is None else burn_in
    k = N_COILS if correlation is None else N_COILS + 1
    e = rng.standard_normal((n + burn, k))
    if correlation is not None:
        e = e @ coil_mixing(correlation).T
    if band is None:
        w, gain = e, 1.0
    else:
        sos = bandpass_sos(band, sample_rate, order)
        w = signal.sosfilt(sos, e, axis=0)[burn:]
        gain = stationary_gain(sos, sample_rate, band[0]) if scale == "stationary" else 1.0
    if scale == "sample":
        return w * (rms / np.sqrt(np.mean(w**2, axis=0)))
    return w * (rms / gain)
