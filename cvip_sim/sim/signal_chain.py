"""The rig's converters and filters between the controller (1 kHz) and the physics.

Thesis 2-2-9 and its footnote 5: the AD and DA converters ran at 10 kHz, with digital
anti-alias and reconstruction filters (passband 500 Hz) helping the analogue filters
(passband about 2 kHz); the data were taken at 1 kHz and showed an input-output delay of
2 samples between every actuator-sensor pair. This module is that chain, as streaming
stages that carry their state between calls, so that one long record and many short
control samples give the same numbers.

Input side (:class:`~cvip_sim.sim.chain_stages.ReconstructionStage`): the 1 kHz command is
held for ``R`` converter samples (``R = converter_rate / control_rate``, 10 by default) and
smoothed by the digital reconstruction low-pass (and, with ``analog`` on, the analogue
filter after the DA converter); the DA converter then holds each converter sample.

Output side (:class:`~cvip_sim.sim.chain_stages.AcquisitionStage`): each sensor signal,
sampled by the AD converter at the converter rate, gets its gain (and the charge
amplifier's DC-blocking high-pass for the piezo force sensors), the analogue anti-alias
filter (with ``analog`` on), white sensor noise, the ADC range (clipping) and
quantisation, then the digital anti-alias filter and decimation to the control rate.

Three designs of the digital filters (:attr:`SignalChainConfig.filter_design`; the
reconstruction side may differ, :attr:`SignalChainConfig.reconstruction_design`):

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
- ``"elliptic"`` (:meth:`SignalChainConfig.elliptic`): 6th-order elliptic low-passes,
  passband edge 500 Hz, 0.01 dB ripple, 40 dB stopband from 672 Hz up, with the
  analogue filters. On issue 17's stiff table (piston 803 Hz) the Butterworths pass the
  hold's images at 984 / 1016 Hz at -24 / -26 dB per filter and acc_1_z reads 1.26x the truth
  at 16 Hz (60 Hz: 1.20x); elliptic on both sides 1.002x (1.013x), on the anti-alias
  side only 0.989x (0.989x).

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
- :meth:`SignalChainConfig.elliptic`: elliptic 8.50 + 0.97 + 1 + 0.5 + 0.97 + elliptic
  8.50 = 20.4, i.e. 2.04 ms (elliptic on one side, Butterworth on the other: 2.02 ms);

all the "input-output delay of 2 samples" the thesis found (2-2-9).

The analogue filters (about 2 kHz) are on by default; :meth:`SignalChainConfig.fir` turns
them off, since with the FIRs their group delay (0.1 ms each for a second-order
Butterworth) would push the delay to 2.14 samples. They are discretised at the converter
rate (:func:`~cvip_sim.sim.chain_filters.analog_lowpass`), since the plant has no signal
between converter samples.

Three modules hold it: this one the configuration (:class:`SignalChainConfig`, the
:class:`ChannelSpec` of each acquired channel, :func:`stage_filter`: the filters a
configuration asks for); :mod:`cvip_sim.sim.chain_filters` the filter design
(coefficients, group delays, state-space forms); :mod:`cvip_sim.sim.chain_stages` the
streaming stages that run them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cvip_sim.sim.chain_filters import (
    StageFilter,
    analog_lowpass,
    butterworth_lowpass,
    elliptic_lowpass,
    fir_lowpass,
)

__all__ = [
    "FILTER_DESIGNS",
    "STAGES",
    "ChannelSpec",
    "SignalChainConfig",
    "stage_filter",
]

#: Designs of the digital low-passes (:attr:`SignalChainConfig.filter_design`).
FILTER_DESIGNS: tuple[str, ...] = ("fir", "butterworth", "elliptic")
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
    filter_design : {"butterworth", "elliptic", "fir"}
        Design of the digital anti-alias and reconstruction low-passes (default
        ``"butterworth"``, see Notes). ``"fir"``: the linear-phase least-squares FIRs of
        :func:`~cvip_sim.sim.chain_filters.fir_lowpass` (``anti_alias_taps``,
        ``reconstruction_taps``, ``stopband``). ``"butterworth"``: IIR Butterworth
        low-passes of order ``iir_order`` with their -3 dB corner at ``passband``
        (:func:`~cvip_sim.sim.chain_filters.butterworth_lowpass`), which suppress the
        piezo-stack modes above 1.2 kHz (the FIRs pass them at -12..-16 dB, see Notes).
        ``"elliptic"`` (:meth:`elliptic`): IIR elliptic low-passes of order
        ``iir_order`` with their passband edge at ``passband``, ``passband_ripple_db`` of
        ripple and ``stopband_attenuation_db`` of stopband attenuation
        (:func:`~cvip_sim.sim.chain_filters.elliptic_lowpass`), whose stopband zeros sit
        on the hold's images near 1 kHz (see Notes).
    passband, stopband : float
        Band edges, Hz. Passband 500 Hz as in the thesis (footnote 5: "a passband
        frequency of 500 Hz"; the Butterworth corner, the elliptic passband edge); the
        stopband edge sets the transition band of the least-squares FIR design.
    anti_alias_taps, reconstruction_taps : int
        Odd FIR lengths (linear phase, group delay ``(taps - 1) / 2`` converter samples);
        used with ``filter_design="fir"``. The defaults 21 and 17 make the FIR chain's
        input-output delay 1.95 control samples.
    iir_order : int
        Order of each IIR (Butterworth or elliptic) low-pass (1..12).
    passband_ripple_db : float
        Peak-to-peak passband ripple of the elliptic design, dB (> 0, below
        ``stopband_attenuation_db``; default 0.01 dB).
    stopband_attenuation_db : float
        Minimum stopband attenuation of the elliptic design, dB (default 40 dB).
    reconstruction_design : {None, "butterworth", "elliptic", "fir"}
        Design of the reconstruction side's digital filter where it differs from the
        anti-alias side's; None (default): ``filter_design`` on both sides.
    reconstruction_order : int or None
        Order of the reconstruction side's IIR filter where it differs (1..12); None
        (default): ``iir_order``.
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
        ``filter_design`` or ``reconstruction_design``, filter orders out of range, a
        passband ripple or stopband attenuation that is not finite, not positive, or
        (ripple) not below the attenuation.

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
    A Bessel filter of the same delay attenuates 1246 Hz by only 5 dB. With the 2 kHz
    second-order analogue filters (0.1 ms each) the chain's delay is 1.99 control
    samples (:meth:`delay_samples`), the thesis' 2 samples.

    Why the elliptic design exists (issue 17). With the tightened table's piston at
    803 Hz the hold's images at ``1 kHz -+ 16 Hz`` move the cold plate 7.7x and 5.8x as
    much as its 16 Hz line, and the Butterworths (-24..-26 dB each there) let them fold
    back: acc_1_z reads 1.26x the truth at 16 Hz, 1.20x at 60 Hz (complex alias error
    ``|sum of folded image lines| / |line|`` 0.51 at 16 Hz, 1.75 at 200 Hz). The
    elliptic design reads footnote 5's "passband frequency of 500 Hz" as the passband
    edge and puts its zeros at 687, 860 and 1933 Hz: at least 40 dB from 672 Hz
    up, so it "suppress[es] all resonant modes above the new Nyquist frequency" (2-2-9)
    at 0.025 control samples more delay per side than the Butterworth. On both sides:
    1.002x / 1.013x, alias error at most 0.011 from 16 to 350 Hz, 2.04 samples of delay,
    but the reconstruction's step overshoot rises from 11 % to 19 % (its peak gain
    ``sum |h|`` from 1.30 to 2.00), which drives closed-loop piezo commands past their
    range. On the anti-alias side only (``reconstruction_design="butterworth",
    reconstruction_order=4``): 0.989x / 0.989x, alias error 0.072 at 16 Hz and 0.071 at
    200 Hz, 2.02 samples, the commands untouched. Per filter the elliptic's phase lags the
    Butterworth's by 1.0 deg at 100 Hz, 2.7 deg at 200 Hz, 11 deg at 400 Hz.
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
    passband_ripple_db: float = 0.01
    stopband_attenuation_db: float = 40.0
    reconstruction_design: str | None = None
    reconstruction_order: int | None = None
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
        if self.reconstruction_design is not None and (
            self.reconstruction_design not in FILTER_DESIGNS
        ):
            raise ValueError(
                f"reconstruction_design must be None or one of {FILTER_DESIGNS}, "
                f"got {self.reconstruction_design!r}"
            )
        orders = [("iir_order", 12), ("analog_order", 8)]
        if self.reconstruction_order is not None:
            orders.append(("reconstruction_order", 12))
        for name, top in orders:
            order = getattr(self, name)
            if not (isinstance(order, int) and not isinstance(order, bool) and 1 <= order <= top):
                raise ValueError(f"{name} must be an int in 1..{top}, got {order!r}")
        for name in ("passband_ripple_db", "stopband_attenuation_db"):
            value = getattr(self, name)
            if not (
                isinstance(value, int | float)
                and not isinstance(value, bool)
                and math.isfinite(value)
                and value > 0
            ):
                raise ValueError(f"{name} must be a finite number of dB > 0, got {value!r}")
        if not self.passband_ripple_db < self.stopband_attenuation_db:
            raise ValueError(
                f"passband_ripple_db ({self.passband_ripple_db} dB) must be below "
                f"stopband_attenuation_db ({self.stopband_attenuation_db} dB)"
            )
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

    @classmethod
    def elliptic(cls, **overrides: object) -> SignalChainConfig:
        """Elliptic digital filters on both sides, plus the analogue filters.

        Thesis 2-2-9: the filters "needed to suppress all resonant modes above the new
        Nyquist frequency, while not introducing too much phase shift for the remaining
        modes"; footnote 5: "digital anti alias and reconstruction filters with a
        passband frequency of 500 Hz". ``filter_design="elliptic"``, ``iir_order=6``,
        ``passband=500`` (the passband edge), ``analog=True``, with the default 0.01 dB
        of ripple and 40 dB of stopband attenuation
        (:func:`~cvip_sim.sim.chain_filters.elliptic_lowpass`). Other fields as given in
        ``overrides`` (``reconstruction_design="butterworth", reconstruction_order=4``
        keeps the default reconstruction filter).
        """
        fields: dict[str, object] = {
            "filter_design": "elliptic",
            "iir_order": 6,
            "passband": 500.0,
            "analog": True,
        }
        fields.update(overrides)
        return cls(**fields)  # type: ignore[arg-type]

    def side_design(self, stage: str) -> tuple[str, int]:
        """``(design, order)`` of the digital filter of the ``"reconstruction"`` or
        ``"anti_alias"`` side (the order is that of an IIR design).

        Raises
        ------
        KeyError
            ``stage`` is neither ``"reconstruction"`` nor ``"anti_alias"``.
        """
        if stage not in ("reconstruction", "anti_alias"):
            raise KeyError(f"stage must be 'reconstruction' or 'anti_alias', got {stage!r}")
        design, order = self.filter_design, self.iir_order
        if stage == "reconstruction":
            if self.reconstruction_design is not None:
                design = self.reconstruction_design
            if self.reconstruction_order is not None:
                order = self.reconstruction_order
        return design, order

    def delay_samples(self) -> float:
        """Delay the chain adds to the zero-order-hold sampled physics, control samples.

        Group delay at DC of the reconstruction filters (digital, then analogue), one
        converter sample of DA latency, half a converter sample of DA hold (only when the
        command is smoothed: a plain 1 kHz staircase changes on the converter grid),
        group delay at DC of the anti-alias filters (analogue, then digital); in converter
        samples, divided by ``R``
        (:attr:`~cvip_sim.sim.chain_filters.StageFilter.dc_delay`: an FIR of ``L`` taps
        delays by ``(L - 1) / 2``, IIR sections by
        :func:`~cvip_sim.sim.chain_filters.dc_group_delay`).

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


def stage_filter(config: SignalChainConfig, stage: str) -> StageFilter:
    """The filters of the ``"reconstruction"`` or ``"anti_alias"`` side of ``config``.

    Raises
    ------
    KeyError
        ``stage`` is neither ``"reconstruction"`` nor ``"anti_alias"``.
    """
    design, order = config.side_design(stage)
    none = np.zeros((0, 6))
    fir, digital = np.ones(1), none
    rate = config.converter_rate
    if getattr(config, stage):
        if design == "fir":
            taps = (
                config.reconstruction_taps if stage == "reconstruction" else config.anti_alias_taps
            )
            fir = fir_lowpass(taps, config.passband, config.stopband, rate)
        elif design == "elliptic":
            digital = elliptic_lowpass(
                order,
                config.passband,
                config.passband_ripple_db,
                config.stopband_attenuation_db,
                rate,
            )
        else:
            digital = butterworth_lowpass(order, config.passband, rate)
    analog = (
        analog_lowpass(config.analog_order, config.analog_corner, config.converter_rate)
        if config.analog
        else none
    )
    return StageFilter(fir=fir, digital_sos=digital, analog_sos=analog)
