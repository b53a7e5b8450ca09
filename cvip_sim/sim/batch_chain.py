"""The signal chain on a batch axis: the DA and AD sides of ``n`` plant copies.

:class:`BatchReconstruction` and :class:`BatchAcquisition` are the
:class:`~cvip_sim.sim.chain_stages.ReconstructionStage` and
:class:`~cvip_sim.sim.chain_stages.AcquisitionStage` of :class:`cvip_sim.sim.batch.PlantBatch`:
one control period of ``n`` copies per call (reconstruction FIR or IIR sections, analogue
filters, charge-amplifier high-pass, noise, ADC range, quantisation, anti-alias FIR or IIR
sections, decimation), a fixed handful of numpy calls; with an FIR only the one decimated
output is computed. :func:`reconstruction_matrix` is the DA side as a matrix on the
commands.

The arithmetic is that of the streaming stages, operation for operation: each FIR sums
its taps in :class:`~cvip_sim.sim.chain_stages.StreamingFir`'s order (a reduction over a
non-contiguous axis adds sequentially), the IIR sections run through ``sosfilt``'s kernel
with their state carried as :class:`~cvip_sim.sim.chain_stages.StreamingSos` carries it,
and the noise is drawn from one ``numpy.random.Generator`` per copy in the plant's order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import signal

from cvip_sim.sim import chain_kernels
from cvip_sim.sim.chain_filters import StageFilter, charge_amplifier_coefficients
from cvip_sim.sim.chain_stages import quantise
from cvip_sim.sim.signal_chain import ChannelSpec, SignalChainConfig, stage_filter

__all__ = ["NOISE_PERIODS", "BatchAcquisition", "BatchReconstruction", "reconstruction_matrix"]

#: Control periods of sensor noise drawn per generator call on the compiled path.
NOISE_PERIODS = 32


def _probe(kernel, reference, *args) -> bool:
    """True when a private scipy kernel returns exactly what its public wrapper returns."""
    try:
        got = kernel(*args[0])
    except Exception:
        return False
    want = reference(*args[1])
    got = got if isinstance(got, tuple) else (got,)
    want = want if isinstance(want, tuple) else (want,)
    return len(got) == len(want) and all(
        np.array_equal(g_, w_) for g_, w_ in zip(got, want, strict=True)
    )


def _fast_lfilter(compiled: bool = True):
    """``(b, a, x, axis, zi) -> (y, zf)``: ``lfilter``'s compiled kernel without its checks.

    With ``compiled`` and numba installed, :func:`cvip_sim.sim.chain_kernels.lfilter_axis1`
    (the recursion on the chain's layout, no copies); else scipy's kernel (private API,
    5x less overhead than ``lfilter``). Either is used only where it returns exactly what
    ``scipy.signal.lfilter`` returns on a test block (a non-contiguous view, as the
    chain passes); otherwise ``lfilter``.
    """

    def public(b, a, x, axis, zi):
        return signal.lfilter(b, a, x, axis=axis, zi=zi)

    b, a = charge_amplifier_coefficients(1.0, 1e4)
    rng = np.random.default_rng(0)
    x, zi = rng.standard_normal((2, 10, 5))[:, :, 1:4], rng.standard_normal((2, 1, 3))
    candidates = [chain_kernels.lfilter_axis1] if compiled and chain_kernels.AVAILABLE else []
    candidates.append(getattr(getattr(signal, "_sigtools", None), "_linear_filter", None))
    for kernel in candidates:
        if kernel is not None and _probe(kernel, public, (b, a, x, 1, zi), (b, a, x, 1, zi)):
            return kernel
    return public


def _fast_sosfilt(compiled: bool = True):
    """``(sos, x, zi) -> (y, zf)`` along axis 1 of ``x`` (m, L, p), ``zi`` (k, m, 2, p).

    With ``compiled`` and numba installed, :func:`cvip_sim.sim.chain_kernels.sosfilt_axis1`
    (the recursion on this layout in one call). Else: ``sosfilt`` moves the filtered axis
    last, makes the arrays contiguous and calls its compiled kernel on ``(signals,
    samples)`` rows; done here with the layout fixed, its argument checks (most of its
    cost on a 10-sample block) are skipped. Either is used only where it returns exactly
    what ``scipy.signal.sosfilt`` returns on a test block.
    """

    def public(sos, x, zi):
        return signal.sosfilt(sos, x, axis=1, zi=zi)

    if compiled and chain_kernels.AVAILABLE:
        sos = signal.butter(4, 0.1, output="sos")
        rng = np.random.default_rng(0)
        x, zi = rng.standard_normal((2, 10, 5))[:, :, 1:4], rng.standard_normal((2, 2, 2, 3))
        kernel = chain_kernels.sosfilt_axis1
        if _probe(kernel, public, (sos, x, zi), (sos, x, zi)):
            return kernel

    module = getattr(signal, "_sosfilt", None)
    kernel = getattr(module, "_sosfilt", None)
    if kernel is None:
        return public

    def fast(sos, x, zi):
        m, n, p = x.shape
        k = sos.shape[0]
        # Copies (the kernel works in place): rows are (copy, channel), zi (row, section, 2).
        xt = np.array(x.transpose(0, 2, 1), order="C").reshape(m * p, n)
        zt = np.array(zi.transpose(1, 3, 0, 2), order="C").reshape(m * p, k, 2)
        kernel(sos, xt, zt)
        y = xt.reshape(m, p, n).transpose(0, 2, 1)
        return y, zt.reshape(m, p, k, 2).transpose(2, 0, 3, 1)

    sos = signal.butter(4, 0.1, output="sos")
    rng = np.random.default_rng(0)
    x, zi = rng.standard_normal((2, 10, 3)), rng.standard_normal((2, 2, 2, 3))
    ok = _probe(fast, public, (sos, x.copy(), zi.copy()), (sos, x, zi))
    return fast if ok else public


def reconstruction_matrix(chain: SignalChainConfig, tol: float = 1e-13) -> np.ndarray:
    """``G`` (R, nc): converter sample ``j`` of period ``k`` is ``sum_c G[j, c] u_{k-c}``.

    Parameters
    ----------
    chain : cvip_sim.sim.signal_chain.SignalChainConfig
    tol : float
        For IIR sections (Butterworth design, analogue filters): the columns kept hold all
        but ``tol`` of the pulse response's absolute sum (the rest is dropped). An FIR
        reconstruction gives the exact, finite ``G`` and ignores ``tol``.

    Returns
    -------
    ndarray, shape (R, nc)

    Notes
    -----
    The command is held for ``R`` converter samples, ``v[n] = u[floor(n / R)]``, and
    filtered, ``w = F v``; ``G[j, c] = p[c R + j]`` with ``p`` the response of ``F`` to a
    unit pulse of ``R`` samples. For the FIR ``w[n] = sum_i h_r[i] v[n - i]`` this is
    ``G[j, c] = sum {h_r[i] : -floor((j - i) / R) = c}``, summed exactly as written; with
    sections, ``p`` comes from ``sosfilt`` and decays geometrically.
    """
    if not isinstance(chain, SignalChainConfig):
        raise TypeError(f"chain must be a SignalChainConfig, got {type(chain).__name__}")
    if not (math.isfinite(tol) and 0 < tol < 1):
        raise ValueError(f"tol must be in (0, 1), got {tol!r}")
    r = chain.decimation
    stage = stage_filter(chain, "reconstruction")
    h_r = stage.fir
    if not stage.sos.size:
        nc = (h_r.size - 1 + r - 1) // r + 1
        g = np.zeros((r, nc))
        for j in range(r):
            for i, hi in enumerate(h_r):
                g[j, -((j - i) // r)] += hi
        return g
    # The slowest pole sets the length: |p| falls by max|pole| per converter sample.
    poles = np.concatenate([np.roots(sec[3:]) for sec in stage.sos])
    rho = float(np.max(np.abs(poles)))
    length = h_r.size + r + math.ceil(math.log(tol * (1 - rho) / 1e3) / math.log(rho))
    pulse = np.zeros(length)
    pulse[:r] = 1.0
    p = signal.sosfilt(stage.sos, np.convolve(pulse, h_r)[:length])
    tail = np.cumsum(np.abs(p[::-1]))[::-1]  # tail[n] = sum |p[n:]|
    keep = int(np.argmax(tail <= tol * tail[0])) if np.any(tail <= tol * tail[0]) else length
    nc = max(1, -(-keep // r))
    p = np.concatenate([p, np.zeros(nc * r - min(nc * r, length))])[: nc * r]
    return np.ascontiguousarray(p.reshape(nc, r).T)


def _impulse_l1(stage, tol: float = 1e-15) -> float:
    """``sum |h|`` of a stage's whole impulse response (FIR then sections)."""
    if not stage.sos.size:
        return float(np.sum(np.abs(stage.fir)))
    poles = np.concatenate([np.roots(sec[3:]) for sec in stage.sos])
    rho = float(np.max(np.abs(poles)))
    length = stage.fir.size + math.ceil(math.log(tol * (1 - rho)) / math.log(rho))
    x = np.zeros(length)
    x[: stage.fir.size] = stage.fir
    # The dropped tail is below tol of the peak's geometric bound: a relative 1e-9 covers it.
    return float(np.sum(np.abs(signal.sosfilt(stage.sos, x)))) * (1 + 1e-9)


def _sos_zi(sos: np.ndarray, initial: np.ndarray) -> np.ndarray | None:
    """StreamingSos's steady state at ``initial`` (k, 2, p), None without sections."""
    if not sos.size:
        return None
    return signal.sosfilt_zi(sos)[:, :, None] * initial[None, None, :]


def _sections(sosfilt, sos, x, zi_all, idx):
    """Sections over axis 1 of ``x`` for the copies ``idx``, their state carried."""
    if isinstance(idx, slice):
        y, zi_all[:] = sosfilt(sos, x, zi_all)
    else:
        y, zi_all[:, idx] = sosfilt(sos, x, zi_all[:, idx])
    return y


class BatchReconstruction:
    """DA side of ``n`` copies: hold the command and smooth it, one control period a call.

    Parameters
    ----------
    chain : cvip_sim.sim.signal_chain.SignalChainConfig
    n : int
        Number of copies.
    width : int
        Commands per copy (the actuators).
    compiled : bool
        Run the IIR sections through :mod:`cvip_sim.sim.chain_kernels` where numba is
        installed (the same bits); False: scipy's kernels (the reference path).

    Notes
    -----
    :class:`~cvip_sim.sim.chain_stages.ReconstructionStage` on a batch axis. With the FIR,
    because the held command is constant over a control period, the taps act on a
    history of ``R`` repeated rows per command, gathered in one index.
    """

    def __init__(
        self, chain: SignalChainConfig, n: int, width: int, *, compiled: bool = True
    ) -> None:
        self.decimation = r = chain.decimation
        recon = stage_filter(chain, "reconstruction")
        g = reconstruction_matrix(chain)
        #: Bound on |w| / max|u|: commands scaled below 1 / gain never overshoot.
        self.gain = float(np.max(np.abs(g).sum(axis=1)))
        if recon.sos.size:
            self.gain *= 1 + 1e-9  # covers the IIR tail reconstruction_matrix drops
        h_r = recon.fir
        self._taps = h_r[None, :, None, None]
        kr = h_r.size - 1
        # ext rows: kr history samples then the R new ones; output j reads ext[kr + j - i].
        self._gather = kr + np.arange(r)[None, :] - np.arange(h_r.size)[:, None]
        self._ext = np.zeros((n, kr + r, width))
        self._prod = np.empty((n, *self._gather.shape, width))
        self._kr = kr
        self._sos = np.ascontiguousarray(recon.sos)
        self._sosfilt = _fast_sosfilt(compiled)
        self._zi = np.zeros((recon.sos.shape[0], n, 2, width)) if recon.sos.size else None
        # The whole period in one compiled call (chain_kernels.reconstruct_period).
        self._fused = compiled and chain_kernels.AVAILABLE
        self._fused_args = (
            np.ascontiguousarray(h_r, dtype=float),
            np.ascontiguousarray(self._gather),
            self._sos if recon.sos.size else np.zeros((0, 6)),
            self._zi if self._zi is not None else np.zeros((0, n, 2, width)),
        )

    def reset(self, idx: np.ndarray) -> None:
        """Copies ``idx`` at rest: zero command history and filter state."""
        self._ext[idx] = 0.0
        if self._zi is not None:
            self._zi[:, idx] = 0.0

    def process(self, u: np.ndarray) -> np.ndarray:
        """``u_k`` (n, m) -> ``w[kR .. kR + R - 1]`` (n, R, m); advances the filter state."""
        if self._fused:
            w = np.empty((u.shape[0], self.decimation, u.shape[1]))
            chain_kernels.reconstruct_period(u, self._ext, *self._fused_args, w)
            return w
        return self._process_staged(u)

    def process_into(self, u: np.ndarray, w: np.ndarray) -> None:
        """:meth:`process` into ``w`` (n, R, m), C-ordered float64 (fused path only)."""
        chain_kernels.reconstruct_period(u, self._ext, *self._fused_args, w)

    def _process_staged(self, u: np.ndarray) -> np.ndarray:
        ext, kr, r = self._ext, self._kr, self.decimation
        ext[:, :kr] = ext[:, r:]
        ext[:, kr:] = u[:, None, :]
        prod = np.take(ext, self._gather, axis=1, out=self._prod)
        np.multiply(self._taps, prod, out=prod)
        w = np.add.reduce(prod, axis=1)  # (n, R, nu)
        if self._zi is not None:
            w = _sections(self._sosfilt, self._sos, w, self._zi, slice(None))
        return w


class BatchAcquisition:
    """AD side of ``n`` copies: sensor model, converter and anti-alias decimation.

    Parameters
    ----------
    chain : cvip_sim.sim.signal_chain.SignalChainConfig
    channels : sequence of ChannelSpec
        One spec per acquired channel, in output order.
    initial : ndarray, shape (p,)
        Physical value of each channel at the equilibrium (every filter of a reset copy
        starts in steady state there).
    n : int
        Number of copies.
    compiled : bool
        As :class:`BatchReconstruction`: numba kernels for the high-pass and the sections.

    Attributes
    ----------
    rngs : list of numpy.random.Generator
        The sensor-noise generator of each copy (empty until the first reset; set by
        :meth:`cvip_sim.sim.batch.PlantBatch.reset`).
    clipped : ndarray of int64, shape (n, p)
        Converter samples clipped by the ADC range since each copy's reset.
    reading_bound : ndarray, shape (p,)
        Largest possible ``|reading|`` per channel.

    Notes
    -----
    :class:`~cvip_sim.sim.chain_stages.AcquisitionStage` on a batch axis, for blocks that
    end at a control instant: only the decimated output there is computed.
    """

    def __init__(
        self,
        chain: SignalChainConfig,
        channels: Sequence[ChannelSpec],
        initial: np.ndarray,
        n: int,
        *,
        compiled: bool = True,
    ) -> None:
        self.n = n
        self.decimation = r = chain.decimation
        self.channel_names = tuple(c.name for c in channels)
        self.p = p = len(channels)
        self._gain = np.array([c.gain for c in channels])
        self._full_scale = np.array([c.full_scale for c in channels])
        self._lsb = np.array([c.lsb for c in channels])
        limit = self._full_scale.copy()
        if chain.quantisation:
            coded = self._lsb > 0
            limit[coded] = np.floor(self._full_scale[coded] / self._lsb[coded]) * self._lsb[coded]
        self._limit = limit
        self._lim_min = float(np.min(limit))
        self._sigma = np.array([c.noise_density for c in channels]) * math.sqrt(
            chain.converter_rate / 2
        )
        self._noise = chain.noise
        self._adc_range = chain.adc_range
        self._quantise = chain.quantisation
        self._all_lsb = bool(np.all(self._lsb > 0))
        groups: dict[float, list[int]] = {}
        for i, c in enumerate(channels):
            if chain.charge_amplifier and c.highpass is not None:
                groups.setdefault(c.highpass, []).append(i)
        # Contiguous channel groups index by a slice (a view, no gather).
        self._hp_groups = [
            (
                slice(ix[0], ix[-1] + 1) if ix == list(range(ix[0], ix[-1] + 1)) else np.array(ix),
                *charge_amplifier_coefficients(fc, chain.converter_rate),
            )
            for fc, ix in groups.items()
        ]
        self._lfilter = _fast_lfilter(compiled)
        self._sosfilt = _fast_sosfilt(compiled)
        scaled = self._gain * initial
        self._hp_zi_eq = []
        for ix, bb, aa in self._hp_groups:
            self._hp_zi_eq.append(signal.lfilter_zi(bb, aa)[:, None] * scaled[None, ix])
            scaled[ix] = 0.0
        acq = stage_filter(chain, "anti_alias")
        self._analog_sos = np.ascontiguousarray(acq.analog_sos)
        self._analog_zi_eq = _sos_zi(acq.analog_sos, scaled)
        if self._adc_range:
            scaled = np.clip(scaled, -limit, limit)
        if self._quantise:
            scaled = quantise(scaled, self._lsb)
        self._aa_eq = scaled
        self._digital_sos = np.ascontiguousarray(acq.digital_sos)
        self._digital_zi_eq = _sos_zi(acq.digital_sos, scaled)
        h_a = acq.fir
        self.na = h_a.size
        self._aa_taps = h_a[None, :, None]
        self._aa_gather = (h_a.size - 1) - np.arange(h_a.size)  # newest first
        #: Largest possible |reading| per channel: the ADC range times the digital
        #: anti-alias filter's peak gain (its impulse response's absolute sum).
        peak = _impulse_l1(StageFilter(h_a, acq.digital_sos, np.zeros((0, 6))))
        self.reading_bound = self._full_scale * peak if self._adc_range else np.full(p, np.inf)

        # ---- per-copy state
        self._hp_zi = [np.repeat(z[None], n, axis=0) for z in self._hp_zi_eq]
        self._analog_zi = self._batched(self._analog_zi_eq)
        self._digital_zi = self._batched(self._digital_zi_eq)
        self._aa_ext = np.zeros((n, self.na - 1 + r, p))
        # The same rows for a whole period as a reversed view (no gather).
        self._aa_period = slice(r + self.na - 2, r - 2 if r >= 2 else None, -1)
        self.rngs: list[np.random.Generator] = []
        self._noise_buf = np.empty((n, r, p))
        # Fused path: each copy's noise drawn NOISE_PERIODS periods at a time into its
        # block (one generator call instead of one per period; the same numbers in the
        # same order: a draw of (a + b, p) rows is the draws of (a, p) then (b, p)).
        # _noise_row[i]: rows of copy i's block already used; the block is read only
        # through _noise_rows / the kernel, refilled (with the unused rows kept first)
        # when a copy has fewer rows left than a draw needs.
        self._block_rows = NOISE_PERIODS * max(r, 1)
        self._noise_block = np.empty((n, self._block_rows, p))
        self._noise_row = np.full(n, self._block_rows, dtype=np.int64)
        self._rows_left = 0  # min over copies of the rows left in their blocks
        self.clipped = np.zeros((n, p), dtype=np.int64)
        # The whole AD side of a period in one compiled call (chain_kernels.acquire_period)
        # where its layout applies: at most one high-pass group, a run of channels; the
        # digital sections; every quantisation step > 0.
        hp = self._hp_groups
        self._fused = (
            compiled
            and chain_kernels.AVAILABLE
            and self._digital_zi is not None
            and (not hp or (len(hp) == 1 and isinstance(hp[0][0], slice)))
            and (not self._quantise or self._all_lsb)
        )
        if self._fused:
            if hp:
                ch, bb, aa = hp[0]
                self._hp_args = (ch.start, ch.stop, np.asarray(bb, float), np.asarray(aa, float))
                self._hp_state = self._hp_zi[0]
            else:
                self._hp_args = (0, 0, np.ones(2), np.ones(2))
                self._hp_state = np.zeros((n, 1, 0))
            no_sections = np.zeros((0, 6))
            self._analog_args = (
                (self._analog_sos, self._analog_zi)
                if self._analog_zi is not None
                else (no_sections, np.zeros((0, n, 2, p)))
            )
            #: The compiled AD side's arguments after the block (buffers updated in place).
            self.kernel_args = (
                self._gain, *self._hp_args, self._hp_state, *self._analog_args,
                self._noise_block, self._noise_row, self._sigma, self._noise,
                self._adc_range, self._limit, self._lim_min, self.clipped, self._quantise,
                self._lsb, self._digital_sos, self._digital_zi,
            )  # fmt: skip

    def _batched(self, zi: np.ndarray | None) -> np.ndarray | None:
        return None if zi is None else np.repeat(zi[:, None], self.n, axis=1)

    def _refill(self, m: int) -> None:
        """Every copy with fewer than ``m`` unused noise rows: its block refilled."""
        block, row, rows = self._noise_block, self._noise_row, self._block_rows
        for i in np.flatnonzero(rows - row < m).tolist():
            left = rows - int(row[i])
            block[i, :left] = block[i, rows - left :]
            self.rngs[i].standard_normal(out=block[i, left:])
            row[i] = 0
        self._rows_left = rows - int(row.max())

    def _noise_rows(self, copies, m: int) -> np.ndarray:
        """The next ``m`` noise rows of each of ``copies`` (len(copies), m, p), consumed."""
        if self._rows_left < m:
            self._refill(m)
        out = np.empty((len(copies), m, self.p))
        row = self._noise_row
        for j, i in enumerate(copies):
            out[j] = self._noise_block[i, row[i] : row[i] + m]
            row[i] += m
        self._rows_left = self._block_rows - int(row.max())
        return out

    def reset(self, idx: np.ndarray) -> None:
        """Copies ``idx``: every filter in steady state at the equilibrium, no clips.

        Their noise blocks are emptied: the next draw starts from their generators (set
        before this call)."""
        self._noise_row[idx] = self._block_rows
        self._rows_left = 0
        for zi, zi_eq in zip(self._hp_zi, self._hp_zi_eq, strict=True):
            zi[idx] = zi_eq
        sections = (self._analog_zi, self._analog_zi_eq), (self._digital_zi, self._digital_zi_eq)
        for zi, zi_eq in sections:
            if zi is not None:
                zi[:, idx] = zi_eq[:, None]
        self._aa_ext[idx] = self._aa_eq
        self.clipped[idx] = 0

    def _process_fused(self, x: np.ndarray, m: int) -> np.ndarray:
        """:meth:`process` of all copies in one compiled call (the same bits)."""
        self.reserve_noise(m)
        y = np.empty((self.n, self.p))
        chain_kernels.acquire_period(x, *self.kernel_args, y)
        return y

    def reserve_noise(self, m: int) -> None:
        """Make sure every copy's noise block holds ``m`` unused rows, which the next
        compiled call takes (fused path)."""
        if self._noise:
            if self._rows_left < m:
                self._refill(m)
            self._rows_left -= m

    def process_physical(self, ext, forces, coupling, offset, acc_index, x) -> np.ndarray:
        """:meth:`process` of all copies from the period's sensors (fused path only).

        See :func:`cvip_sim.sim.chain_kernels.acquire_physical`; ``x`` is scratch.
        """
        self.reserve_noise(self.decimation)
        y = np.empty((self.n, self.p))
        chain_kernels.acquire_physical(
            ext, forces, coupling, offset, acc_index, x, *self.kernel_args, y
        )
        return y

    def process(self, x: np.ndarray, idx) -> np.ndarray:
        """AD side for blocks ``x`` (m_copies, m, p) ending at a control instant: readings.

        ``idx`` selects the copies (their filter states, noise generators and counters).
        """
        m = x.shape[1]
        if self._fused and isinstance(idx, slice) and idx == slice(None):
            return self._process_fused(x, m)
        g = np.multiply(x, self._gain, out=x)  # x is the caller's fresh block
        for k, (ch, bb, aa) in enumerate(self._hp_groups):
            zi = self._hp_zi[k]
            g[:, :, ch], zi[idx] = self._lfilter(bb, aa, g[:, :, ch], 1, zi[idx])
        if self._analog_zi is not None:
            g = _sections(self._sosfilt, self._analog_sos, g, self._analog_zi, idx)
        if self._noise and self._fused:
            # The copies' noise blocks hold their generators' next draws: read from them.
            copies = range(self.n)[idx] if isinstance(idx, slice) else idx
            g += self._noise_rows(copies, m) * self._sigma
        elif self._noise:
            if isinstance(idx, slice) and self.n == 1:
                g += self.rngs[0].standard_normal((m, self.p)) * self._sigma
            else:
                copies = range(self.n)[idx] if isinstance(idx, slice) else idx
                buf = self._noise_buf[: len(copies), :m]
                for j, i in enumerate(copies):
                    buf[j] = self.rngs[i].standard_normal((m, self.p))
                g += buf * self._sigma
        if self._adc_range and (g.max() > self._lim_min or g.min() < -self._lim_min):
            over = np.abs(g) > self._limit
            if over.any():
                self.clipped[idx] += over.sum(axis=1)
                g = np.clip(g, -self._limit, self._limit)
        if self._quantise:
            # quantise() with every step > 0 is exactly this (its safe step is the step).
            if self._all_lsb:
                np.divide(g, self._lsb, out=g)
                np.round(g, out=g)
                np.multiply(g, self._lsb, out=g)
            else:
                g = quantise(g, self._lsb)
        if self._digital_zi is not None:
            # Every output feeds the recursion; the reading is the block's last one.
            return _sections(self._sosfilt, self._digital_sos, g, self._digital_zi, idx)[:, -1]
        # The output is the block's last row: taps on it and the na - 1 rows before it.
        # _aa_ext holds the na - 1 history rows, then room for a control period.
        keep = self.na - 1
        if isinstance(idx, slice) and m == self.decimation:
            ext = self._aa_ext
            ext[:, keep:] = g
            # A C-ordered product, so the reduction adds the taps in StreamingFir's order.
            prod = np.multiply(self._aa_taps, ext[:, self._aa_period], order="C")
            y = np.add.reduce(prod, axis=1)
            ext[:, :keep] = ext[:, m:]
            return y
        ext = np.concatenate([self._aa_ext[idx, :keep], g], axis=1)
        y = np.add.reduce(self._aa_taps * ext[:, ext.shape[1] - self.na + self._aa_gather], axis=1)
        self._aa_ext[idx, :keep] = ext[:, ext.shape[1] - keep :]
        return y
