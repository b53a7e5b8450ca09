"""Filter design of the signal chain: coefficients, group delays, state-space forms.

The digital anti-alias and reconstruction low-passes of thesis 2-2-9 footnote 5 (the
least-squares FIRs of :func:`fir_lowpass`, the Butterworth sections of
:func:`butterworth_lowpass`, the elliptic sections of :func:`elliptic_lowpass`), the
analogue 2 kHz filters discretised at the converter rate
(:func:`analog_lowpass`) and the charge amplifier's DC-blocking high-pass
(:func:`charge_amplifier_coefficients`); :class:`StageFilter` holds the filters of one side
of the chain (:func:`cvip_sim.sim.signal_chain.stage_filter` picks them for a
:class:`~cvip_sim.sim.signal_chain.SignalChainConfig`), and the ``*_state_space`` functions
give their state-space forms for the linear model (:mod:`cvip_sim.sim.linearize`). The
streaming stages that run these filters are in :mod:`cvip_sim.sim.chain_stages`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

__all__ = [
    "StageFilter",
    "analog_lowpass",
    "butterworth_lowpass",
    "charge_amplifier_coefficients",
    "dc_group_delay",
    "elliptic_lowpass",
    "fir_lowpass",
    "fir_state_space",
    "highpass_state_space",
    "sos_state_space",
]


def fir_lowpass(taps: int, passband: float, stopband: float, rate: float) -> np.ndarray:
    """Linear-phase least-squares FIR low-pass with unit DC gain.

    Parameters
    ----------
    taps : int
        Odd filter length.
    passband, stopband : float
        Band edges, Hz.
    rate : float
        Sample rate, Hz.

    Returns
    -------
    h : ndarray, shape (taps,)
        Impulse response, symmetric, ``h.sum() == 1`` to rounding.

    Notes
    -----
    ``scipy.signal.firls`` with unit weight on ``[0, passband]`` and zero on
    ``[stopband, rate / 2]``; the coefficients are then scaled to unit DC gain so that
    static signals (gravity on the accelerometers) pass unchanged. At 10 kHz, 500/1500 Hz:
    21 taps give -0.2 dB at 500 Hz, -7 dB at 1 kHz, -37 dB at 1.5 kHz, -52 dB at 2 kHz;
    17 taps -0.2, -5, -27, -55 dB.
    """
    if taps == 1:
        return np.ones(1)
    h = signal.firls(taps, [0.0, passband, stopband, rate / 2], [1.0, 1.0, 0.0, 0.0], fs=rate)
    return h / h.sum()


def butterworth_lowpass(order: int, corner: float, rate: float) -> np.ndarray:
    """Digital Butterworth low-pass as second-order sections, unit DC gain.

    Parameters
    ----------
    order : int
        Filter order (``ceil(order / 2)`` sections).
    corner : float
        -3 dB corner, Hz.
    rate : float
        Sample rate, Hz.

    Returns
    -------
    sos : ndarray, shape (ceil(order / 2), 6)
        Sections ``[b0, b1, b2, 1, a1, a2]`` (``scipy.signal.sosfilt`` form), scaled so
        that the DC gain of the cascade is 1 to rounding.

    Notes
    -----
    ``scipy.signal.butter``: the analogue prototype ``|H(j w)|^2 = 1 / (1 + (w / w_c)^(2N))``
    with ``w_c`` pre-warped, ``w_c = 2 f_s tan(pi f_c / f_s)``, mapped by the bilinear
    transform (zeros at ``z = -1``). Maximally flat passband, monotone magnitude,
    ``-20 N log10(f / f_c)`` dB far above the corner. At 10 kHz, N = 4, 500 Hz:
    -0.02 dB at 200 Hz, -33 dB at 1246 Hz, -49 dB at 1833 Hz, -62 dB at 2.4 kHz; group
    delay at DC 8.25 converter samples (0.82 ms).
    """
    return _unit_dc_gain(signal.butter(order, corner, fs=rate, output="sos"))


def elliptic_lowpass(
    order: int, passband: float, ripple_db: float, attenuation_db: float, rate: float
) -> np.ndarray:
    """Digital elliptic (Cauer) low-pass as second-order sections, unit DC gain.

    Thesis 2-2-9: the anti-alias and reconstruction filters "needed to suppress all
    resonant modes above the new Nyquist frequency, while not introducing too much phase
    shift for the remaining modes"; footnote 5: "digital anti alias and reconstruction
    filters with a passband frequency of 500 Hz". This design reads the 500 Hz as the
    passband edge (the ripple band ends there) and puts the stopband zeros just above
    it, where the hold's images of the 1 kHz command (``1 kHz +- f``) and the table's
    piston mode lie.

    Parameters
    ----------
    order : int
        Filter order (``ceil(order / 2)`` sections).
    passband : float
        Passband edge, Hz: the gain stays within ``ripple_db`` of its DC value up to here.
    ripple_db : float
        Peak-to-peak passband ripple, dB.
    attenuation_db : float
        Minimum stopband attenuation, dB (relative to the passband maximum).
    rate : float
        Sample rate, Hz.

    Returns
    -------
    sos : ndarray, shape (ceil(order / 2), 6)
        Sections ``[b0, b1, b2, 1, a1, a2]`` (``scipy.signal.sosfilt`` form), scaled so
        that the DC gain of the cascade is 1 to rounding.

    Notes
    -----
    ``scipy.signal.ellip(order, ripple_db, attenuation_db, passband, fs=rate,
    output="sos")``: equiripple in the passband and in the stopband, zeros on the unit
    circle. An even order starts the passband at the bottom of its ripple
    (``-ripple_db`` at DC), so after the DC scaling the passband lies in
    ``[0, +ripple_db]`` dB: static signals (gravity on the accelerometers) pass
    unchanged. At 10 kHz, order 6, 0.01 dB, 40 dB, 500 Hz: 0.00..+0.01 dB to 500 Hz,
    -13 dB at 600 Hz, -25 dB at 640 Hz, at least -40 dB from 672 Hz up (zeros at
    687, 860 and 1933 Hz; -42 dB at 984 Hz, -41 dB at 1016 and 1246 Hz, where the 4th-order
    Butterworth at 500 Hz gives -24, -26 and -33 dB); group delay at DC 8.50 converter
    samples (the Butterworth's 8.25); step overshoot 19 % (the Butterworth's 11 %).
    """
    return _unit_dc_gain(
        signal.ellip(order, ripple_db, attenuation_db, passband, fs=rate, output="sos")
    )


def _unit_dc_gain(sos: np.ndarray) -> np.ndarray:
    """``sos`` as floats with the first section's numerator scaled to a DC gain of 1."""
    sos = np.asarray(sos, dtype=float)
    dc = np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1))
    sos[0, :3] /= dc
    return sos


def analog_lowpass(order: int, corner: float, rate: float) -> np.ndarray:
    """Analogue Butterworth filter of the converters, discretised at the converter rate.

    Parameters
    ----------
    order : int
        Order of the analogue filter (thesis footnote 5 gives no order: 2 by default).
    corner : float
        Its -3 dB corner, Hz (footnote 5: about 2 kHz).
    rate : float
        The converter rate it is discretised at, Hz.

    Returns
    -------
    sos : ndarray, shape (ceil(order / 2), 6)

    Notes
    -----
    The analogue filter ``H(s)`` (Butterworth, corner ``w_c``) sits between the DA
    converter and the amplifier, or between the sensor amplifier and the AD converter;
    the plant only has the signal at the converter rate, so ``H(s)`` is replaced by its
    bilinear (Tustin) discretisation with the corner pre-warped, which keeps the
    magnitude at the corner and the DC gain. That is the same arithmetic as the digital
    design :func:`butterworth_lowpass` at ``corner``. A second-order filter at 2 kHz:
    -0.0 dB at 500 Hz, -0.4 dB at 1246 Hz, group delay at DC 0.97 converter sample
    (0.1 ms; the continuous filter has ``sqrt(2) / w_c`` = 0.11 ms).
    """
    return butterworth_lowpass(order, corner, rate)


def dc_group_delay(sos: np.ndarray) -> float:
    """Group delay at DC of a cascade of second-order sections, samples.

    Notes
    -----
    For ``H(z) = B(z) / A(z)`` with ``B(z) = sum_k b_k z^-k``, the group delay
    ``-d arg H / d w`` at ``w = 0`` is ``sum_k k b_k / sum_k b_k - sum_k k a_k / sum_k a_k``
    (differentiate ``B(e^{jw})`` at ``w = 0``); a cascade adds its sections' delays.
    """
    sos = np.asarray(sos, dtype=float).reshape(-1, 6)
    k = np.arange(3.0)
    b, a = sos[:, :3], sos[:, 3:]
    return float(np.sum(b @ k / b.sum(axis=1) - a @ k / a.sum(axis=1)))


@dataclass(frozen=True)
class StageFilter:
    """The linear filters of one side of the chain, at the converter rate.

    Attributes
    ----------
    fir : ndarray, shape (L,)
        FIR taps of the digital filter (``[1.0]`` when the digital filter is an IIR or is
        switched off).
    digital_sos : ndarray, shape (k, 6)
        Sections of the digital IIR filter (none for the FIR design or when off).
    analog_sos : ndarray, shape (j, 6)
        Sections of the discretised analogue filter (none when ``analog`` is off).

    Notes
    -----
    Reconstruction side: digital filter, then (after the DA converter) the analogue one.
    Anti-alias side: analogue filter (before the converter, so before the ADC noise,
    range and quantisation), then the digital one.
    """

    fir: np.ndarray
    digital_sos: np.ndarray
    analog_sos: np.ndarray

    @property
    def sos(self) -> np.ndarray:
        """Every IIR section, digital then analogue, shape ``(k + j, 6)``."""
        return np.concatenate([self.digital_sos, self.analog_sos])

    @property
    def dc_delay(self) -> float:
        """Group delay at DC, converter samples: ``(L - 1) / 2`` plus the sections'."""
        delay = (self.fir.size - 1) / 2
        if self.digital_sos.size:
            delay += dc_group_delay(self.digital_sos)
        if self.analog_sos.size:
            delay += dc_group_delay(self.analog_sos)
        return delay

    def frequency_response(self, freqs: np.ndarray, rate: float) -> np.ndarray:
        """Complex response at ``freqs`` (Hz) for the sample rate ``rate``."""
        freqs = np.asarray(freqs, dtype=float)
        _, h = signal.freqz(self.fir, worN=freqs, fs=rate)
        for sos in (self.digital_sos, self.analog_sos):
            if sos.size:
                h = h * signal.sosfreqz(sos, worN=freqs, fs=rate)[1]
        return h

    def state_space(self, channels: int) -> tuple[np.ndarray, ...]:
        """``(A, B, C, D)`` of this stage on ``channels`` independent signals.

        The FIR delay line (:func:`fir_state_space`) in series with the sections
        (:func:`sos_state_space`); the order does not change the map of a linear filter.
        """
        fir = fir_state_space(self.fir, channels)
        return _series(fir, sos_state_space(self.sos, channels))


def charge_amplifier_coefficients(corner: float, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete first-order high-pass ``s / (s + w_c)`` of a charge amplifier.

    Parameters
    ----------
    corner : float
        Corner frequency ``f_c = 1 / (2 pi R_f C_f)``, Hz.
    rate : float
        Sample rate, Hz.

    Returns
    -------
    b, a : ndarray, shape (2,)
        Transfer-function coefficients (bilinear transform with the corner pre-warped).

    Notes
    -----
    A charge amplifier with feedback capacitor ``C_f`` and leak resistor ``R_f`` gives
    ``V(s) = -(1/C_f) q(s) s R_f C_f / (1 + s R_f C_f)``: the gain ``1/C_f`` is in
    :attr:`cvip_sim.sim.signal_chain.ChannelSpec.gain`, the sign convention there too;
    this is the high-pass factor that blocks the static preload of the stack.
    """
    wc = 2.0 * rate * math.tan(math.pi * corner / rate)
    b, a = signal.bilinear([1.0, 0.0], [1.0, wc], fs=rate)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


def fir_state_space(h: np.ndarray, channels: int) -> tuple[np.ndarray, ...]:
    """State-space form of the same FIR applied to ``channels`` independent signals.

    Returns ``(A, B, C, D)`` with ``(len(h) - 1) * channels`` states: per channel a delay
    line holding the last ``len(h) - 1`` inputs, ``y[n] = h[0] x[n] + sum_i h[i] x[n-i]``.
    """
    h = np.asarray(h, dtype=float)
    k = h.size - 1
    eye = np.eye(channels)
    if k == 0:
        z = np.zeros((0, channels))
        return np.zeros((0, 0)), z, z.T.copy(), h[0] * eye
    shift = np.eye(k, k, -1)
    first = np.zeros((k, 1))
    first[0, 0] = 1.0
    a = np.kron(eye, shift)
    b = np.kron(eye, first)
    c = np.kron(eye, h[1:][None, :])
    d = h[0] * eye
    return a, b, c, d


def highpass_state_space(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, ...]:
    """State-space form ``(A, B, C, D)`` of a first-order filter ``b / a`` (one state)."""
    a_ss, b_ss, c_ss, d_ss = signal.tf2ss(b, a)
    return a_ss, b_ss, c_ss, d_ss


def sos_state_space(sos: np.ndarray, channels: int) -> tuple[np.ndarray, ...]:
    """State-space form of a cascade of second-order sections on ``channels`` signals.

    Returns ``(A, B, C, D)`` with ``2 k channels`` states for ``k`` sections (channel-major:
    the states of channel 0 first); no sections give the identity map with no states.

    Notes
    -----
    Each section ``(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)`` in controllable
    canonical form (``scipy.signal.tf2ss``); sections in series, ``x+ = A x + B u``,
    ``y = C x + D u`` of one feeding the next, so conditioning stays that of the
    individual sections (no expanded high-order polynomial).
    """
    sos = np.asarray(sos, dtype=float).reshape(-1, 6)
    one: tuple[np.ndarray, ...] = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.eye(1))
    for section in sos:
        a, b, c, d = signal.tf2ss(section[:3], section[3:])
        one = _series(one, (a, b, c, d))
    eye = np.eye(channels)
    return tuple(np.kron(eye, m) for m in one)


def _series(
    first: tuple[np.ndarray, ...], second: tuple[np.ndarray, ...]
) -> tuple[np.ndarray, ...]:
    """``second`` driven by the output of ``first``; the state is ``[x_first; x_second]``."""
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.zeros((n1 + n2, n1 + n2))
    a[:n1, :n1] = a1
    a[n1:, :n1] = b2 @ c1
    a[n1:, n1:] = a2
    b = np.vstack([b1, b2 @ d1])
    c = np.hstack([d2 @ c1, c2])
    d = d2 @ d1
    return a, b, c, d
