"""The rig's converters and filters between the controller (1 kHz) and the physics.

Thesis 2-2-9 and its footnote 5: the AD and DA converters ran at 10 kHz, with digital
anti-alias and reconstruction filters (passband 500 Hz) helping the analogue filters
(passband about 2 kHz); the data were taken at 1 kHz and showed an input-output delay of
2 samples between every actuator-sensor pair. This module is that chain, as streaming
stages that carry their state between calls, so that one long record and many short
control samples give the same numbers.

Input side (:class:`ReconstructionStage`): the 1 kHz command is held for ``R`` converter
samples (``R = converter_rate / control_rate``, 10 by default) and smoothed by the digital
reconstruction low-pass (and, with ``analog`` on, the analogue filter after the DA
converter); the DA converter then holds each converter sample.

Output side (:class:`AcquisitionStage`): each sensor signal, sampled by the AD converter at
the converter rate, gets its gain (and the charge amplifier's DC-blocking high-pass for the
piezo force sensors), the analogue anti-alias filter (with ``analog`` on), white sensor
noise, the ADC range (clipping) and quantisation, then the digital anti-alias filter and
decimation to the control rate.

Two designs of the digital filters (:attr:`SignalChainConfig.filter_design`):

- ``"butterworth"`` (the default): 4th-order IIR Butterworth low-passes with the corner at
  500 Hz, streamed as second-order sections, with the analogue 2 kHz filters of footnote 5
  (``analog=True``): the input-output path attenuates every frequency from 1246 Hz up by
  at least 67 dB and is flat to 0.01 dB up to 200 Hz.
- ``"fir"`` (:meth:`SignalChainConfig.fir`): linear-phase least-squares FIRs of 17
  (reconstruction) and 21 (anti-alias) taps, passband 500 Hz, stopband 1500 Hz, no
  analogue filters. They pass 1 kHz at only -12..-16 dB each and 1246 Hz (payload twist,
  lowest piezo-stack modes) at -12 / -16 dB, so the images of the 1 kHz command hold
  (``1 kHz +- f``) and the lightly damped stack modes alias into the 1 kHz data. Under a
  16 Hz coil sine the centre triad acc_1_z reads 3.7x the cold plate's true acceleration
  (60 Hz: 1.8x); with the Butterworth chain 1.00x (1.03x). Kept for comparison with the
  first sessions' results.

Timing (what the plant does with these stages, see :mod:`cvip_sim.sim.plant`): the AD sample at
``t_n`` sees the DA value written at ``t_{n-1}`` (one converter clock of pipeline latency),
so the sampled system is strictly proper. The delay this chain adds to the physics sampled
with a zero-order hold (the 1 kHz staircase, readings at ``t_k``: the "no chain" model of
:func:`cvip_sim.sim.linearize.linearize`), in converter samples of 0.1 ms
(:meth:`SignalChainConfig.delay_samples`, group delays at DC):

- default (Butterworth): reconstruction Butterworth 8.25 + analogue 0.97 + DA latency 1 +
  DA hold 0.5 + analogue 0.97 + anti-alias Butterworth 8.25 = 19.9, i.e. 1.99 ms (without
  the analogue filters 1.80 ms);
- :meth:`SignalChainConfig.fir`: reconstruction FIR 8 + DA latency 1 + DA hold of the
  smoothed command 0.5 + anti-alias FIR 10 = 19.5, i.e. 1.95 ms;

both the "input-output delay of 2 samples" the thesis found (2-2-9).

The analogue filters (about 2 kHz) are on by default; :meth:`SignalChainConfig.fir` turns
them off, since with the FIRs their group delay (0.1 ms each for a second-order
Butterworth) would push the delay to 2.14 samples. They are discretised at the converter
rate (:func:`analog_lowpass`), since the plant has no signal between converter samples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import signal

__all__ = [
    "FILTER_DESIGNS",
    "STAGES",
    "AcquisitionStage",
    "ChannelSpec",
    "ReconstructionStage",
    "SignalChainConfig",
    "StageFilter",
    "StreamingFir",
    "StreamingSos",
    "analog_lowpass",
    "butterworth_lowpass",
    "charge_amplifier_coefficients",
    "dc_group_delay",
    "fir_lowpass",
    "fir_state_space",
    "highpass_state_space",
    "quantise",
    "sos_state_space",
    "stage_filter",
]

#: Designs of the digital low-passes (:attr:`SignalChainConfig.filter_design`).
FILTER_DESIGNS: tuple[str, ...] = ("fir", "butterworth")
#: Stage switches of :class:`SignalChainConfig` (``ideal()`` turns all off).
STAGES: tuple[str, ...] = (
    "reconstruction",
    "anti_alias",
    "analog",
    "charge_amplifier",
    "noise",
    "adc_range",
    "quantisation",
)


@dataclass(frozen=True)
class SignalChainConfig:
    """Rates, filter designs and stage switches of the signal chain.

    Parameters
    ----------
    control_rate : float
        Rate of the controller and of the recorded data, Hz (thesis: 1 kHz).
    converter_rate : float
        AD/DA converter rate, Hz (thesis footnote 5: 10 kHz). Must be an integer multiple
        of ``control_rate``; the physics timestep must divide ``1 / converter_rate``.
    filter_design : {"butterworth", "fir"}
        Design of the digital anti-alias and reconstruction low-passes (default
        ``"butterworth"``, see Notes). ``"fir"``: the
        linear-phase least-squares FIRs of :func:`fir_lowpass` (``anti_alias_taps``,
        ``reconstruction_taps``, ``stopband``). ``"butterworth"``: IIR Butterworth
        low-passes of order ``iir_order`` with their -3 dB corner at ``passband``
        (:func:`butterworth_lowpass`), which suppress the piezo-stack modes above
        1.2 kHz (the FIRs pass them at -12..-16 dB, see Notes).
    passband, stopband : float
        Band edges, Hz. Passband 500 Hz as in the thesis (the Butterworth corner); the
        stopband edge sets the transition band of the least-squares FIR design.
    anti_alias_taps, reconstruction_taps : int
        Odd FIR lengths (linear phase, group delay ``(taps - 1) / 2`` converter samples);
        used with ``filter_design="fir"``. The defaults 21 and 17 make the FIR chain's
        input-output delay 1.95 control samples.
    iir_order : int
        Order of each Butterworth low-pass (1..12).
    analog_corner : float
        -3 dB corner of the analogue anti-alias and reconstruction filters (thesis
        footnote 5: "about 2 kHz"), Hz; used when ``analog`` is on.
    analog_order : int
        Order of each analogue Butterworth filter (1..8; 2 by default, an assumption:
        the thesis gives the corner only).
    reconstruction : bool
        Smooth the held 1 kHz command with the reconstruction FIR (else a plain hold).
    anti_alias : bool
        Filter with the digital anti-alias filter before decimation (else plain sampling).
    analog : bool
        Model the analogue filters (on by default): one after the DA converter
        (reconstruction side), one before the AD converter (anti-alias side), each
        discretised at the converter rate (bilinear transform, corner pre-warped).
    charge_amplifier : bool
        Pass the piezo force channels through the charge amplifier's high-pass (else the
        sensor reads the total force, static preload included, times its gain).
    noise : bool
        Add white sensor noise with each channel's density.
    adc_range : bool
        Clip each channel at its full scale (the count of clipped samples is reported).
    quantisation : bool
        Round each channel to its ADC step.
    adc_bits : int
        ADC resolution (16 bits: assumption, the thesis does not state it).
    adc_volts : float
        ADC input range +-``adc_volts`` (10 V: assumption, the usual range of a lab
        converter and the charge amplifier's output swing).

    Raises
    ------
    ValueError
        Non-positive or non-finite rates, a converter rate that is not an integer
        multiple of the control rate, band edges outside ``(0, converter_rate / 2)`` or
        in the wrong order, even or non-positive tap counts, an unknown
        ``filter_design``, filter orders out of range.

    Notes
    -----
    Why the Butterworth design is the default. The rig's 1 kHz command is held for a
    control sample, so the command carries images at ``1 kHz +- f``; the stiff table's
    mass-line acceleration there is 10-27x its quasi-static acceleration at 16 Hz, and
    the FIRs attenuate ~1 kHz by only 12-16 dB each, so the images alias back onto
    ``f``. Under a 0.1 A, 16 Hz sine on coil 1 the centre triad acc_1_z read through the
    FIRs is 3.71x the cold plate's true a_z (60 Hz: 1.76x), though the pedestal is rigid
    on the table and both should agree; through the Butterworth chain 1.000x and 1.028x
    (tests/test_signal_chain_aliasing.py). That made the simulated triads, the
    identification data, wrong below the table modes.

    The FIRs also attenuate 1246 Hz (payload twist and the lowest piezo-stack modes) by
    only 16 dB (anti-alias) and 12 dB (reconstruction), so the lightly damped stack modes
    at 1.2-2.4 kHz alias into the 1 kHz data, where MuJoCo's implicitfast at dt = 1e-4 s
    warps them by +2..9 %. A 4th-order Butterworth at 500 Hz attenuates 1 kHz by 24 dB,
    1246 Hz by 33 dB, 1833 Hz by 49 dB, 2.4 kHz by 62 dB, with a maximally flat,
    ripple-free passband (-0.02 dB at 200 Hz) and 0.82 ms of group delay at DC.
    Chebyshev-II and elliptic designs reach more stopband attenuation per order but stop
    at their stopband floor (40-50 dB) and have more delay near 500 Hz; a Bessel filter of
    the same delay attenuates 1246 Hz by only 5 dB. With the 2 kHz second-order analogue
    filters (0.1 ms each) the chain's delay is 1.99 control samples
    (:meth:`delay_samples`), the thesis' 2 samples.
    """

    control_rate: float = 1000.0
    converter_rate: float = 10000.0
    passband: float = 500.0
    stopband: float = 1500.0
    anti_alias_taps: int = 21
    reconstruction_taps: int = 17
    reconstruction: bool = True
    anti_alias: bool = True
    filter_design: str = "butterworth"
    iir_order: int = 4
    analog: bool = True
    analog_corner: float = 2000.0
    analog_order: int = 2
    charge_amplifier: bool = True
    noise: bool = True
    adc_range: bool = True
    quantisation: bool = True
    adc_bits: int = 16
    adc_volts: float = 10.0

    def __post_init__(self) -> None:
        if not (isinstance(self.adc_bits, int) and 1 <= self.adc_bits <= 32):
            raise ValueError(f"adc_bits must be an int in 1..32, got {self.adc_bits!r}")
        if self.filter_design not in FILTER_DESIGNS:
            raise ValueError(
                f"filter_design must be one of {FILTER_DESIGNS}, got {self.filter_design!r}"
            )
        for name, top in (("iir_order", 12), ("analog_order", 8)):
            order = getattr(self, name)
            if not (isinstance(order, int) and not isinstance(order, bool) and 1 <= order <= top):
                raise ValueError(f"{name} must be an int in 1..{top}, got {order!r}")
        for name in (
            "control_rate",
            "converter_rate",
            "passband",
            "stopband",
            "adc_volts",
            "analog_corner",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        ratio = self.converter_rate / self.control_rate
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ValueError(
                f"converter_rate ({self.converter_rate} Hz) must be an integer multiple of "
                f"control_rate ({self.control_rate} Hz)"
            )
        nyquist = self.converter_rate / 2
        if not (self.passband < self.stopband < nyquist):
            raise ValueError(
                f"need passband < stopband < converter_rate / 2, got passband="
                f"{self.passband}, stopband={self.stopband}, converter_rate / 2={nyquist}"
            )
        if not self.analog_corner < nyquist:
            raise ValueError(
                f"analog_corner ({self.analog_corner} Hz) must be below converter_rate / 2 "
                f"({nyquist} Hz)"
            )
        for name in ("anti_alias_taps", "reconstruction_taps"):
            taps = getattr(self, name)
            if not (isinstance(taps, int) and taps >= 1 and taps % 2 == 1):
                raise ValueError(f"{name} must be an odd integer >= 1, got {taps!r}")
        for name in STAGES:
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name} must be a bool, got {getattr(self, name)!r}")

    @property
    def adc_lsb_volts(self) -> float:
        """ADC step in volts, ``2 adc_volts / 2**adc_bits``."""
        return 2.0 * self.adc_volts / 2**self.adc_bits

    @property
    def decimation(self) -> int:
        """Converter samples per control sample, ``R``."""
        return round(self.converter_rate / self.control_rate)

    @classmethod
    def ideal(cls, **overrides: object) -> SignalChainConfig:
        """Every stage off: plain 1 kHz hold on the inputs, plain sampling on the outputs.

        This is not an ideal sensor. It is the zero-order-hold sampled physics (the "no
        chain" model of :func:`cvip_sim.sim.linearize.linearize`) plus one converter clock of
        DA latency, :meth:`delay_samples` 0.1: the reference for the chain's timing and
        for the sampled model, not the truth of the motion. Its readings are point
        samples of the sensors under the held command, so the hold's images at
        ``1 kHz +- f`` alias onto ``f`` unfiltered (acc_1_z under a 16 Hz coil sine: 27x
        the cold plate's true a_z, 60 Hz: 7.4x). For a sensor without noise and
        quantisation use ``SignalChainConfig(noise=False, quantisation=False)``; for the
        motion itself read the plant's ground truth (``cold_plate_acc``).
        """
        off = dict.fromkeys(STAGES, False)
        off.update(overrides)
        return cls(**off)  # type: ignore[arg-type]

    def without(self, *stages: str) -> SignalChainConfig:
        """A copy with the named stages switched off (``KeyError`` for unknown names)."""
        for stage in stages:
            if stage not in STAGES:
                raise KeyError(f"unknown stage {stage!r}; stages: {STAGES}")
        return replace(self, **dict.fromkeys(stages, False))

    @classmethod
    def butterworth(cls, **overrides: object) -> SignalChainConfig:
        """The default chain, named: Butterworth digital filters plus analogue filters.

        ``filter_design="butterworth"`` (4th order at 500 Hz on both sides) and
        ``analog=True`` (2nd order at 2 kHz on both sides): at least 67 dB through the
        input-output path from 1246 Hz up, 1.99 control samples of delay. Other fields
        as given in ``overrides``.
        """
        fields: dict[str, object] = {"filter_design": "butterworth", "analog": True}
        fields.update(overrides)
        return cls(**fields)  # type: ignore[arg-type]

    @classmethod
    def fir(cls, **overrides: object) -> SignalChainConfig:
        """The first sessions' chain: the 17- and 21-tap FIRs, no analogue filters.

        ``filter_design="fir"``, ``analog=False``: 1.95 control samples of delay, but
        the hold's images near 1 kHz pass at -12..-16 dB per filter and alias onto the
        passband (acc_1_z reads 3.7x the truth at 16 Hz, see the class Notes). Other
        fields as given in ``overrides``.
        """
        fields: dict[str, object] = {"filter_design": "fir", "analog": False}
        fields.update(overrides)
        return cls(**fields)  # type: ignore[arg-type]

    def delay_samples(self) -> float:
        """Delay the chain adds to the zero-order-hold sampled physics, control samples.

        Group delay at DC of the reconstruction filters (digital, then analogue), one
        converter sample of DA latency, half a converter sample of DA hold (only when the
        command is smoothed: a plain 1 kHz staircase changes on the converter grid),
        group delay at DC of the anti-alias filters (analogue, then digital); in converter
        samples, divided by ``R`` (:attr:`StageFilter.dc_delay`: an FIR of ``L`` taps
        delays by ``(L - 1) / 2``, IIR sections by :func:`dc_group_delay`).

        At the defaults (4th-order Butterworths at 500 Hz, 2nd-order analogue filters at
        2 kHz): (8.25 + 0.97 + 1 + 0.5 + 0.97 + 8.25) / 10 = 1.99. :meth:`fir` (FIRs of
        17 and 21 taps): (8 + 1 + 0.5 + 10) / 10 = 1.95.
        """
        delay = 1.0
        if self.reconstruction or self.analog:
            delay += 0.5
        delay += stage_filter(self, "reconstruction").dc_delay
        delay += stage_filter(self, "anti_alias").dc_delay
        return delay / self.decimation


@dataclass(frozen=True)
class ChannelSpec:
    """One acquired channel: how the AD side turns a physical quantity into a reading.

    Parameters
    ----------
    name, unit : str
        Channel name (``"piezo_1"``, ``"acc_1_x"``) and the unit of the reading.
    gain : float
        Reading per unit of the physical input (e.g. V per N of stack force for a piezo
        sensor through its charge amplifier, 1 for an accelerometer read in m/s^2).
    highpass : float or None
        Corner of the first-order DC-blocking high-pass (charge amplifier), Hz, or None.
    noise_density : float
        One-sided white noise density of the reading, unit/sqrt(Hz).
    full_scale : float
        ADC range: readings are clipped to ``[-full_scale, full_scale]``.
    lsb : float
        Quantisation step of the reading (0 for none); for an ADC of ``b`` bits over
        ``+-V_fs`` volts and a sensitivity ``s`` V per unit, ``lsb = 2 V_fs / 2**b / s``.
    """

    name: str
    unit: str
    gain: float = 1.0
    highpass: float | None = None
    noise_density: float = 0.0
    full_scale: float = math.inf
    lsb: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain != 0):
            raise ValueError(f"channel {self.name}: gain must be finite and non-zero")
        if self.highpass is not None and not (math.isfinite(self.highpass) and self.highpass > 0):
            raise ValueError(f"channel {self.name}: highpass must be > 0 Hz or None")
        if not (math.isfinite(self.noise_density) and self.noise_density >= 0):
            raise ValueError(f"channel {self.name}: noise_density must be finite and >= 0")
        if not self.full_scale > 0:
            raise ValueError(f"channel {self.name}: full_scale must be > 0")
        if not (math.isfinite(self.lsb) and self.lsb >= 0):
            raise ValueError(f"channel {self.name}: lsb must be finite and >= 0")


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
    sos = np.asarray(signal.butter(order, corner, fs=rate, output="sos"), dtype=float)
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


def stage_filter(config: SignalChainConfig, stage: str) -> StageFilter:
    """The filters of the ``"reconstruction"`` or ``"anti_alias"`` side of ``config``.

    Raises
    ------
    KeyError
        ``stage`` is neither ``"reconstruction"`` nor ``"anti_alias"``.
    """
    if stage not in ("reconstruction", "anti_alias"):
        raise KeyError(f"stage must be 'reconstruction' or 'anti_alias', got {stage!r}")
    none = np.zeros((0, 6))
    fir, digital = np.ones(1), none
    if getattr(config, stage):
        if config.filter_design == "fir":
            taps = (
                config.reconstruction_taps if stage == "reconstruction" else config.anti_alias_taps
            )
            fir = fir_lowpass(taps, config.passband, config.stopband, config.converter_rate)
        else:
            digital = butterworth_lowpass(config.iir_order, config.passband, config.converter_rate)
    analog = (
        analog_lowpass(config.analog_order, config.analog_corner, config.converter_rate)
        if config.analog
        else none
    )
    return StageFilter(fir=fir, digital_sos=digital, analog_sos=analog)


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
    :attr:`ChannelSpec.gain`, the sign convention there too; this is the high-pass factor
    that blocks the static preload of the stack.
    """
    wc = 2.0 * rate * math.tan(math.pi * corner / rate)
    b, a = signal.bilinear([1.0, 0.0], [1.0, wc], fs=rate)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


def quantise(x: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Round each column of ``x`` to a multiple of its step (0 = leave unchanged)."""
    step = np.asarray(step, dtype=float)
    out = np.array(x, dtype=float, copy=True)
    cols = step > 0
    if out.ndim == 0:
        return np.round(out / step) * step if cols else out
    if cols.all():
        out /= step
        np.round(out, out=out)
        out *= step
    elif cols.any():
        out[..., cols] = np.round(out[..., cols] / step[cols]) * step[cols]
    return out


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


class StreamingSos:
    """IIR filter (second-order sections) over consecutive blocks, its state carried.

    Parameters
    ----------
    sos : ndarray, shape (k, 6)
        Sections; none gives the identity.
    initial : ndarray, shape (p,)
        Input value assumed before the first block (the filter starts in steady state
        there, ``scipy.signal.sosfilt_zi`` scaled per channel).

    Notes
    -----
    ``scipy.signal.sosfilt`` (transposed direct form II per section) runs sample after
    sample with the state ``zi`` in and out, so a record filtered whole or cut into
    blocks of any length gives the same numbers bit for bit. Unlike the FIR, every
    output must be computed (the recursion needs them); ``first``/``step`` only select.
    """

    def __init__(self, sos: np.ndarray, initial: np.ndarray) -> None:
        self.sos = np.asarray(sos, dtype=float).reshape(-1, 6)
        initial = np.asarray(initial, dtype=float)
        if self.sos.shape[0]:
            zi = signal.sosfilt_zi(self.sos)  # (k, 2), steady state for a unit input
            self._zi = zi[:, :, None] * initial[None, None, :]
        else:
            self._zi = None

    def __call__(self, x: np.ndarray, first: int = 0, step: int = 1) -> np.ndarray:
        """Filter the block ``x`` (n, p); return the outputs at rows ``first::step``."""
        if self._zi is None:
            return x[first::step].copy()
        y, self._zi = signal.sosfilt(self.sos, x, axis=0, zi=self._zi)
        return y[first::step] if step != 1 or first else y


class StreamingFir:
    """FIR filter over consecutive blocks, the input history carried between calls.

    Parameters
    ----------
    taps : ndarray, shape (L,)
        Impulse response ``h``.
    initial : ndarray, shape (p,)
        Input value assumed before the first block (steady state there).

    Notes
    -----
    ``y[n] = sum_i h[i] x[n - i]``, evaluated tap by tap in a fixed order, so the result of
    a sample does not depend on how the record was cut into blocks (bit for bit). Only the
    requested output samples are computed, which makes filter-and-decimate cost ``1/R`` of
    the full-rate filter.
    """

    def __init__(self, taps: np.ndarray, initial: np.ndarray) -> None:
        self.taps = np.asarray(taps, dtype=float)
        k = self.taps.size - 1
        self._history = np.repeat(np.asarray(initial, dtype=float)[None, :], k, axis=0)

    def __call__(self, x: np.ndarray, first: int = 0, step: int = 1) -> np.ndarray:
        """Filter the block ``x`` (n, p); return the outputs at rows ``first::step``."""
        k = self.taps.size - 1
        if k == 0:
            return self.taps[0] * x[first::step]
        ext = np.concatenate([self._history, x])
        n = x.shape[0]
        # Strided views, no copies: output row j is input row first + j * step.
        stop = n + k
        y = self.taps[0] * ext[k + first : stop : step]
        tmp = np.empty_like(y)
        for i in range(1, k + 1):
            np.multiply(ext[k + first - i : stop - i : step], self.taps[i], out=tmp)
            y += tmp
        self._history = ext[-k:].copy()
        return y


def _as_block(name: str, x: np.ndarray, width: int, multiple: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != width:
        raise ValueError(f"{name} must have shape (n, {width}), got {x.shape}")
    if x.shape[0] % multiple:
        raise ValueError(f"{name} must have a multiple of {multiple} rows, got {x.shape[0]}")
    return x


class ReconstructionStage:
    """DA side: hold the control-rate command and smooth it at the converter rate.

    Parameters
    ----------
    config : SignalChainConfig
        Rates, filter design and the ``reconstruction`` switch.
    initial : array_like, shape (m,)
        The command before the first sample (the filter starts in steady state there).

    Notes
    -----
    ``v[n] = u[floor(n / R)]``, ``w[n] = sum_i h_r[i] v[n - i]`` with the FIR of
    :func:`fir_lowpass`, or ``w = F_a(F_d(v))`` with the digital IIR ``F_d`` and the
    discretised analogue filter ``F_a`` (:func:`stage_filter`); the filter state is carried
    between :meth:`process` calls.
    """

    def __init__(self, config: SignalChainConfig, initial: np.ndarray) -> None:
        self.config = config
        self._initial = np.array(initial, dtype=float).reshape(-1)
        self.width = self._initial.size
        self.filters = stage_filter(config, "reconstruction")
        self.taps = self.filters.fir
        self.reset()

    def reset(self) -> None:
        """Return the filter to steady state at the initial command."""
        self._fir = StreamingFir(self.taps, self._initial)
        self._iir = StreamingSos(self.filters.sos, self._initial)

    def process(self, u: np.ndarray) -> np.ndarray:
        """Turn ``(n, m)`` control-rate commands into ``(n R, m)`` converter samples."""
        u = _as_block("u", u, self.width, 1)
        w = self._fir(np.repeat(u, self.config.decimation, axis=0))
        return self._iir(w) if self.filters.sos.size else w


class AcquisitionStage:
    """AD side: sensor model, converter and anti-alias decimation, streaming.

    Parameters
    ----------
    config : SignalChainConfig
        Rates, filter design and stage switches.
    channels : sequence of ChannelSpec
        One spec per acquired channel, in output order.
    initial : array_like, shape (p,)
        Physical value of each channel before the first sample (equilibrium: gravity on
        the accelerometers, preload on the stacks); every filter starts in steady state
        there, so a record at rest starts without a transient.
    rng : numpy.random.Generator
        Source of the sensor noise (drawn row by row, so the noise does not depend on how
        a record is split into calls).

    Notes
    -----
    For each channel: ``g = gain * x``; ``g <- HP(g)`` for channels with a high-pass;
    ``g <- g + sigma e`` with ``sigma = density sqrt(f_conv / 2)`` (white noise of
    one-sided density ``density`` sampled at ``f_conv``); ``g <- clip(g, +-full_scale)``;
    ``g <- lsb round(g / lsb)``; the digital anti-alias filter (FIR, or IIR sections run at
    the full converter rate); keep every ``R``-th sample, the one at the start of each
    control period (``y_k = f[k R]``). The stage counts converter samples
    across calls, so blocks of any length may be fed: the closed loop feeds ``a[0]`` alone
    and then ``a[k R + 1 .. (k + 1) R]`` per control sample, the open loop long chunks.
    """

    def __init__(
        self,
        config: SignalChainConfig,
        channels: Sequence[ChannelSpec],
        initial: np.ndarray,
        rng: np.random.Generator,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.config = config
        self.channels = tuple(channels)
        self.width = len(self.channels)
        self._initial = np.array(initial, dtype=float).reshape(-1)
        if self._initial.size != self.width:
            raise ValueError(
                f"initial must have {self.width} values (one per channel), "
                f"got {self._initial.size}"
            )
        self.rng = rng
        self.gain = np.array([c.gain for c in self.channels])
        self.full_scale = np.array([c.full_scale for c in self.channels])
        self.lsb = np.array([c.lsb for c in self.channels])
        # The largest reading the converter can output: with quantisation, the last code
        # inside the range (so clipping and rounding never leave the range).
        self._limit = self.full_scale.copy()
        if config.quantisation:
            coded = self.lsb > 0
            self._limit[coded] = (
                np.floor(self.full_scale[coded] / self.lsb[coded]) * self.lsb[coded]
            )
        self.sigma = np.array([c.noise_density for c in self.channels]) * math.sqrt(
            config.converter_rate / 2
        )
        use_hp = config.charge_amplifier
        self.hp_index = np.array(
            [i for i, c in enumerate(self.channels) if use_hp and c.highpass is not None],
            dtype=int,
        )
        # Channels with the same corner share one filter call.
        groups: dict[float, list[int]] = {}
        for i in self.hp_index:
            groups.setdefault(self.channels[i].highpass, []).append(int(i))
        self.hp_groups = [
            (np.array(idx), *charge_amplifier_coefficients(fc, config.converter_rate))
            for fc, idx in groups.items()
        ]
        self.filters = stage_filter(config, "anti_alias")
        self.taps = self.filters.fir
        self.reset()

    def reset(self) -> None:
        """Return every filter to steady state at the initial values; zero the counters."""
        scaled = self.gain * self._initial
        self._hp_zi = []
        for idx, b, a in self.hp_groups:
            self._hp_zi.append(signal.lfilter_zi(b, a)[:, None] * scaled[None, idx])
            scaled[idx] = 0.0  # the high-pass blocks the static value
        self._analog = StreamingSos(self.filters.analog_sos, scaled)
        # The converter's view of the initial value (clipped and rounded like the data).
        if self.config.adc_range:
            scaled = np.clip(scaled, -self._limit, self._limit)
        if self.config.quantisation:
            scaled = quantise(scaled, self.lsb)
        self._fir = StreamingFir(self.taps, scaled)
        self._digital = StreamingSos(self.filters.digital_sos, scaled)
        self.clipped = np.zeros(self.width, dtype=np.int64)
        self.samples = 0

    def _quantise_inplace(self, g: np.ndarray) -> np.ndarray:
        cols = self.lsb > 0
        if cols.all():
            g /= self.lsb
            np.round(g, out=g)
            g *= self.lsb
            return g
        return quantise(g, self.lsb)

    def process(self, x: np.ndarray) -> np.ndarray:
        """Turn ``(n, p)`` converter-rate physical samples into control-rate readings.

        Returns the filtered samples whose converter index (counted from the last
        :meth:`reset`) is a multiple of ``R``: ``ceil(n / R)`` rows for the first block,
        in general however many such indices the block holds.
        """
        x = _as_block("x", x, self.width, 1)
        g = x * self.gain
        for k, (idx, b, a) in enumerate(self.hp_groups):
            g[:, idx], self._hp_zi[k] = signal.lfilter(b, a, g[:, idx], axis=0, zi=self._hp_zi[k])
        if self.filters.analog_sos.size:
            g = self._analog(g)
        if self.config.noise:
            e = self.rng.standard_normal(g.shape)
            e *= self.sigma
            g += e
        # Two reductions decide; the per-sample count only runs when something clips.
        if self.config.adc_range and (
            np.any(g.max(axis=0) > self._limit) or np.any(g.min(axis=0) < -self._limit)
        ):
            over = np.abs(g) > self._limit
            self.clipped += over.sum(axis=0)
            np.clip(g, -self._limit, self._limit, out=g)
        if self.config.quantisation:
            g = self._quantise_inplace(g)
        r = self.config.decimation
        first = (-self.samples) % r
        self.samples += x.shape[0]
        if self.filters.digital_sos.size:
            return self._digital(g, first, r)
        return self._fir(g, first, r)
