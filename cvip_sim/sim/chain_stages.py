"""The streaming stages of the signal chain: DA reconstruction and AD acquisition.

:class:`ReconstructionStage` (the DA side: hold, reconstruction filter) and
:class:`AcquisitionStage` (the AD side: gain, charge-amplifier high-pass, analogue filter,
noise, ADC range, quantisation, anti-alias filter, decimation) of the chain described in
:mod:`cvip_sim.sim.signal_chain`, built on the filter streams :class:`StreamingFir` and
:class:`StreamingSos` and :func:`quantise`. Each carries its state between calls, so one
long record and many short control samples give the same numbers. The filters come from
:func:`cvip_sim.sim.signal_chain.stage_filter` (design in :mod:`cvip_sim.sim.chain_filters`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import signal

from cvip_sim.sim.chain_filters import charge_amplifier_coefficients
from cvip_sim.sim.signal_chain import ChannelSpec, SignalChainConfig, stage_filter

__all__ = [
    "AcquisitionStage",
    "ReconstructionStage",
    "StreamingFir",
    "StreamingSos",
    "quantise",
]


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
    :func:`~cvip_sim.sim.chain_filters.fir_lowpass`, or ``w = F_a(F_d(v))`` with the
    digital IIR ``F_d`` and the discretised analogue filter ``F_a``
    (:func:`~cvip_sim.sim.signal_chain.stage_filter`); the filter state is carried between
    :meth:`process` calls.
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
