"""Objective weighting filter ``J`` on the payload acceleration (thesis 3-2, Figure 3-2).

The CVIP controller minimises the variance of ``e = J a_pl``. The thesis leaves ``J``
open; by default we emphasise the band where the passive modes of the CVIP live (piston
near 16 Hz, tilts near 30 Hz), because that is what feedback from the piezo sensors can
change, and keep a small broadband floor so that the weighted plant has no zeros of ``J``
on the unit circle (the spectral factorisations of the Wiener filter need that).
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np

from cvip_sim.control.statespace import block_diag, make_ss, matrices

__all__ = ["band_weighting"]


def band_weighting(
    names: Sequence[str],
    dt: float,
    *,
    low_hz: float = 10.0,
    high_hz: float = 40.0,
    floor: float = 0.01,
) -> control.StateSpace:
    """Diagonal band-emphasis weighting ``J`` as a discrete ``control.StateSpace``.

    Parameters
    ----------
    names : sequence of str
        Names of the weighted signals (the plant outputs ``z``, e.g. payload
        accelerations); the filter's inputs get these names, its outputs ``"J:<name>"``.
    dt : float
        Sampling time [s].
    low_hz, high_hz : float
        -3 dB band edges of the emphasis (of the band-pass term) [Hz].
    floor : float
        Broadband gain outside the band, relative to the peak gain 1 (0.01 = -40 dB).

    Returns
    -------
    control.StateSpace
        ``len(names)`` identical scalar filters on the diagonal.

    Raises
    ------
    ValueError
        Non-positive ``dt``, band edges not ordered inside (0, Nyquist), ``floor`` outside
        [0, 1), empty or repeated names.

    Notes
    -----
    Per channel

    .. math::

        J(s) = f + (1 - f) \\frac{\\omega_b s}{s^2 + \\omega_b s + \\omega_0^2},
        \\quad \\omega_0 = 2\\pi\\sqrt{f_l f_h},\\ \\omega_b = 2\\pi (f_h - f_l),

    whose band-pass term has its -3 dB points exactly at ``f_l`` and ``f_h`` and unit
    gain at ``omega_0``. The band-pass term is positive real, so ``Re J(j w) >= f > 0``: for
    ``f > 0`` ``J`` has no zeros on the imaginary axis. The Tustin map (prewarped at
    ``omega_0``) preserves positive realness, hence the discrete filter has no zeros on the
    unit circle either.
    """
    if isinstance(names, str) or len(names) == 0:
        raise ValueError("band_weighting: names must be a non-empty sequence of signal names")
    if len(set(names)) != len(names):
        raise ValueError(f"band_weighting: repeated names in {list(names)}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"band_weighting: dt must be a positive sampling time, got {dt!r}")
    nyq = 0.5 / dt
    if not (0 < low_hz < high_hz < nyq):
        raise ValueError(
            f"band_weighting: need 0 < low_hz < high_hz < Nyquist ({nyq:g} Hz), "
            f"got low_hz={low_hz!r}, high_hz={high_hz!r}"
        )
    if not (0 <= floor < 1):
        raise ValueError(f"band_weighting: floor must be in [0, 1), got {floor!r}")
    w0 = 2 * np.pi * np.sqrt(low_hz * high_hz)
    wb = 2 * np.pi * (high_hz - low_hz)
    num = [floor, floor * wb + (1 - floor) * wb, floor * w0**2]
    den = [1.0, wb, w0**2]
    cont = control.ss(control.tf(num, den))
    disc = control.sample_system(cont, dt, method="tustin", prewarp_frequency=w0)
    A, B, C, D = matrices(disc)
    blocks = [make_ss(A, B, C, D, dt, inputs=[nm], outputs=[f"J:{nm}"]) for nm in names]
    if len(blocks) == 1:
        return blocks[0]
    return block_diag(*blocks)
