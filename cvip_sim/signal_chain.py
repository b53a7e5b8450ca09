"""The rig's converters and filters between the controller (1 kHz) and the physics.

Thesis 2-2-9 and its footnote 5: the AD and DA converters ran at 10 kHz, with digital
anti-alias and reconstruction filters (passband 500 Hz) helping the analogue filters
(passband about 2 kHz); the data were taken at 1 kHz and showed an input-output delay of
2 samples between every actuator-sensor pair. This module is that chain, as streaming
stages that carry their state between calls, so that one long record and many short
control samples give the same numbers.

Input side (:class:`ReconstructionStage`): the 1 kHz command is held for ``R`` converter
samples (``R = converter_rate / control_rate``, 10 by default) and smoothed by a
linear-phase FIR low-pass; the DA converter then holds each converter sample.

Output side (:class:`AcquisitionStage`): each sensor signal, sampled by the AD converter at
the converter rate, gets its gain (and the charge amplifier's DC-blocking high-pass for the
piezo force sensors), white sensor noise, the ADC range (clipping) and quantisation, then
the FIR anti-alias filter and decimation to the control rate.

Timing (what the plant does with these stages, see :mod:`cvip_sim.plant`): the AD sample at
``t_n`` sees the DA value written at ``t_{n-1}`` (one converter clock of pipeline latency),
so the sampled system is strictly proper. The delay this chain adds to the physics sampled
with a zero-order hold (the 1 kHz staircase, readings at ``t_k``: the "no chain" model of
:func:`cvip_sim.linearize.linearize`), at the default settings, in converter samples of
0.1 ms: reconstruction FIR 8 + DA latency 1 + DA hold of the smoothed command 0.5 +
anti-alias FIR 10 = 19.5, i.e. 1.95 ms, the "input-output delay of 2 samples" the thesis
found (2-2-9).

The analogue filters (about 2 kHz) are not modelled: their group delay (about 0.1 ms for a
second-order Butterworth) is within the budget's rounding and the digital filters dominate
the attenuation above 1.5 kHz.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import signal

__all__ = [
    "AcquisitionStage",
    "ChannelSpec",
    "ReconstructionStage",
    "SignalChainConfig",
    "StreamingFir",
    "charge_amplifier_coefficients",
    "fir_lowpass",
    "fir_state_space",
    "highpass_state_space",
    "quantise",
]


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
    passband, stopband : float
        Band edges of both FIR low-passes, Hz. Passband 500 Hz as in the thesis; the
        stopband edge sets the transition band of the least-squares design.
    anti_alias_taps, reconstruction_taps : int
        Odd FIR lengths (linear phase, group delay ``(taps - 1) / 2`` converter samples).
        The defaults 21 and 17 make the chain's input-output delay 1.95 control samples.
    reconstruction : bool
        Smooth the held 1 kHz command with the reconstruction FIR (else a plain hold).
    anti_alias : bool
        Filter with the anti-alias FIR before decimation (else plain sampling).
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
        in the wrong order, even or non-positive tap counts.
    """

    control_rate: float = 1000.0
    converter_rate: float = 10000.0
    passband: float = 500.0
    stopband: float = 1500.0
    anti_alias_taps: int = 21
    reconstruction_taps: int = 17
    reconstruction: bool = True
    anti_alias: bool = True
    charge_amplifier: bool = True
    noise: bool = True
    adc_range: bool = True
    quantisation: bool = True
    adc_bits: int = 16
    adc_volts: float = 10.0

    def __post_init__(self) -> None:
        if not (isinstance(self.adc_bits, int) and 1 <= self.adc_bits <= 32):
            raise ValueError(f"adc_bits must be an int in 1..32, got {self.adc_bits!r}")
        for name in ("control_rate", "converter_rate", "passband", "stopband", "adc_volts"):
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
        for name in ("anti_alias_taps", "reconstruction_taps"):
            taps = getattr(self, name)
            if not (isinstance(taps, int) and taps >= 1 and taps % 2 == 1):
                raise ValueError(f"{name} must be an odd integer >= 1, got {taps!r}")
        for name in (
            "reconstruction",
            "anti_alias",
            "charge_amplifier",
            "noise",
            "adc_range",
            "quantisation",
        ):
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
        """Every stage off: plain hold on the inputs, plain sampling on the outputs."""
        off = dict.fromkeys(
            (
                "reconstruction",
                "anti_alias",
                "charge_amplifier",
                "noise",
                "adc_range",
                "quantisation",
            ),
            False,
        )
        off.update(overrides)
        return cls(**off)  # type: ignore[arg-type]

    def without(self, *stages: str) -> SignalChainConfig:
        """A copy with the named stages switched off (``KeyError`` for unknown names)."""
        switches = (
            "reconstruction",
            "anti_alias",
            "charge_amplifier",
            "noise",
            "adc_range",
            "quantisation",
        )
        for stage in stages:
            if stage not in switches:
                raise KeyError(f"unknown stage {stage!r}; stages: {switches}")
        return replace(self, **dict.fromkeys(stages, False))

    def delay_samples(self) -> float:
        """Delay the chain adds to the zero-order-hold sampled physics, control samples.

        Group delay of the reconstruction FIR, one converter sample of DA latency, half a
        converter sample of DA hold (only when the command is smoothed: a plain 1 kHz
        staircase changes on the converter grid), group delay of the anti-alias FIR; in
        converter samples, divided by ``R``.
        """
        delay = 1.0
        if self.reconstruction:
            delay += 0.5 + (self.reconstruction_taps - 1) / 2
        if self.anti_alias:
            delay += (self.anti_alias_taps - 1) / 2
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
    :func:`fir_lowpass`; the filter state is carried between :meth:`process` calls.
    """

    def __init__(self, config: SignalChainConfig, initial: np.ndarray) -> None:
        self.config = config
        self._initial = np.array(initial, dtype=float).reshape(-1)
        self.width = self._initial.size
        self.taps = (
            fir_lowpass(
                config.reconstruction_taps,
                config.passband,
                config.stopband,
                config.converter_rate,
            )
            if config.reconstruction
            else np.ones(1)
        )
        self.reset()

    def reset(self) -> None:
        """Return the filter to steady state at the initial command."""
        self._fir = StreamingFir(self.taps, self._initial)

    def process(self, u: np.ndarray) -> np.ndarray:
        """Turn ``(n, m)`` control-rate commands into ``(n R, m)`` converter samples."""
        u = _as_block("u", u, self.width, 1)
        return self._fir(np.repeat(u, self.config.decimation, axis=0))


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
    ``g <- lsb round(g / lsb)``; anti-alias FIR; keep every ``R``-th sample, the one at the
    start of each control period (``y_k = f[k R]``). The stage counts converter samples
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
        self.taps = (
            fir_lowpass(
                config.anti_alias_taps,
                config.passband,
                config.stopband,
                config.converter_rate,
            )
            if config.anti_alias
            else np.ones(1)
        )
        self.reset()

    def reset(self) -> None:
        """Return every filter to steady state at the initial values; zero the counters."""
        scaled = self.gain * self._initial
        self._hp_zi = []
        for idx, b, a in self.hp_groups:
            self._hp_zi.append(signal.lfilter_zi(b, a)[:, None] * scaled[None, idx])
            scaled[idx] = 0.0  # the high-pass blocks the static value
        # The converter's view of the initial value (clipped and rounded like the data).
        if self.config.adc_range:
            scaled = np.clip(scaled, -self._limit, self._limit)
        if self.config.quantisation:
            scaled = quantise(scaled, self.lsb)
        self._fir = StreamingFir(self.taps, scaled)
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
        return self._fir(g, first, r)
