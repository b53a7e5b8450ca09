"""The dynamic output weighting ``W`` of the noise-model identification (thesis 2-1-2).

Output-only PO-MOESP fits the weighted acceleration ``a_W = W a``, where ``W`` is a
diagonal first-order filter that emphasises the band below 100 Hz (Listing B.19
l. 74-88); the weighting is then removed from the identified model, Eq. (2-1):
``G_n,s_corr = W^{-1} G_id``. The static per-output weights of roving data (Listing
B.27) are in :mod:`ident.weighting`.

Functions
---------
output_weighting
    ``W`` as ``(A, B, C, D)``, bilinear and prewarped so it stays minimum phase.
remove_weighting
    Eq. (2-1), the series connection of ``G_id`` and ``W^{-1}``.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from ident.checks import positive
from ident.npzfile import Matrices, check_abcd
from ident.statespace import invert, series

__all__ = ["output_weighting", "remove_weighting"]


def output_weighting(
    sample_rate: float,
    n_channels: int = 3,
    *,
    pole_hz: float = 100.0,
    attenuation_db: float = 25.0,
) -> Matrices:
    """The diagonal first-order output weighting ``W`` (Listing B.19 l. 74-88).

    Parameters
    ----------
    sample_rate : float
    n_channels : int
    pole_hz : float
        Passband edge (pole) [Hz]: 100 Hz in the thesis.
    attenuation_db : float
        Attenuation at high frequency [dB]: 25 dB, so the zero sits at
        ``pole_hz * 10**(attenuation_db / 20)`` (1.78 kHz), just below the Nyquist frequency.

    Returns
    -------
    (A, B, C, D) : tuple of ndarray
        Discrete, ``n_channels`` states, unit gain at DC and exactly ``-attenuation_db``
        at the Nyquist frequency.

    Notes
    -----
    :math:`W(s) = \\frac{\\omega_p}{\\omega_z}\\frac{s + \\omega_z}{s + \\omega_p}`. The
    thesis discretises with ``c2d`` (zero-order hold); at 5 kHz that puts the zero at
    ``z = -1.10``, outside the unit circle, so ``W^{-1}`` in Eq. (2-1) would be unstable.
    The bilinear map keeps the zero inside (``z = -0.06``) and the filter minimum phase; it
    is prewarped at the pole so the passband edge stays at ``pole_hz``.
    """
    fs = positive("sample_rate", sample_rate)
    pole_hz = positive("pole_hz", pole_hz)
    attenuation_db = positive("attenuation_db", attenuation_db)
    if int(n_channels) != n_channels or n_channels < 1:
        raise ValueError(f"n_channels must be a positive integer, got {n_channels}")
    if pole_hz >= fs / 2:
        raise ValueError(f"pole_hz must be below the Nyquist frequency {fs / 2}, got {pole_hz}")
    wp = 2 * fs * np.tan(np.pi * pole_hz / fs)
    wz = wp * 10 ** (attenuation_db / 20)
    bz, az = signal.bilinear([wp / wz, wp], [1.0, wp], fs=fs)
    aw, bw, cw, dw = signal.tf2ss(bz, az)
    eye = np.eye(int(n_channels))
    return aw.item() * eye, bw.item() * eye, cw.item() * eye, dw.item() * eye


def remove_weighting(g_id: Matrices, w: Matrices) -> Matrices:
    """Eq. (2-1): ``G_n,s_corr = W^{-1} G_id`` as ``(A, B, C, D)``.

    Parameters
    ----------
    g_id : tuple (A, B, C, D)
        Identified model of the weighted data (for the innovation model ``B = K, D = I``).
    w : tuple (A, B, C, D)
        The weighting filter (square, minimum phase).

    Returns
    -------
    tuple (A, B, C, D)
        Order ``n_id + n_W``: the zeros of ``W`` become poles (thesis: 7 -> 10 states).
    """
    g_id = check_abcd(*g_id)
    w_inv = invert(*w)
    if w_inv[1].shape[1] != g_id[2].shape[0]:
        raise ValueError(f"W has {w_inv[1].shape[1]} channels but G_id has {g_id[2].shape[0]}")
    return series(g_id, w_inv)
