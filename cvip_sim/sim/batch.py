"""Fast closed-loop stepping of one or many copies of a :class:`cvip_sim.sim.plant.Plant`.

:class:`PlantBatch` steps ``n`` independent copies of a plant's physics and signal chain
one control sample at a time; :meth:`Plant.step` is its single-copy case. A control
period costs:

- physics, few copies: ``mj_forward`` then the integrator (``mj_implicit`` for the
  implicit integrators; what ``mj_step`` does minus its NaN checks) per converter
  sample, then ``mj_step`` for its other ``S - 1`` physics steps, one call each (the
  ground truth needs every step's sensors), so the forward pass that gives the reading
  at the end of a period is also the first half of the next period's first step:
  exactly ``R S`` forward passes and integrations, as ``mj_step(nstep=R S)``;
- physics, from :data:`ROLLOUT_MIN_COPIES` copies on: one ``mujoco.rollout`` call over
  all copies on ``nthread`` threads with ``R S + 1`` steps (the last step's sensors are
  the end-of-period reading, its state is discarded);
- signal chain: the stages of :mod:`cvip_sim.sim.signal_chain` (reconstruction FIR or IIR
  sections, analogue filters, one-clock DA latency, charge-amplifier high-pass, noise,
  ADC range, quantisation, anti-alias FIR or IIR sections, decimation) on a batch axis,
  a fixed handful of numpy calls per control period; with an FIR only the one decimated
  output is computed.

The arithmetic is that of :class:`~cvip_sim.sim.signal_chain.ReconstructionStage` and
:class:`~cvip_sim.sim.signal_chain.AcquisitionStage`, operation for operation: each FIR sums
its taps in :class:`~cvip_sim.sim.signal_chain.StreamingFir`'s order (a reduction over a
non-contiguous axis adds sequentially), the IIR sections run through ``sosfilt``'s kernel
with their state carried as :class:`~cvip_sim.sim.signal_chain.StreamingSos` carries it, and
the noise is drawn from one ``numpy.random.Generator`` per copy in the plant's order. A
copy therefore gives :meth:`Plant.run`'s numbers bit for bit. That matters more than it
seems: the stiff implicit step amplifies a 1-ulp change of a coil current to ~4e-9 of the
RMS of the true POI acceleration within 0.15 s.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING

import mujoco
import mujoco.rollout
import numpy as np
from scipy import signal

from cvip_sim.sim.signal_chain import (
    SignalChainConfig,
    StageFilter,
    charge_amplifier_coefficients,
    quantise,
    stage_filter,
)
from cvip_sim.sim.truth import truth_from_moments, truth_moments

if TYPE_CHECKING:
    from cvip_sim.sim.plant_setup import PlantSetup

__all__ = ["ROLLOUT_MIN_COPIES", "PlantBatch", "StepResult", "reconstruction_matrix"]

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: From this many copies on, one threaded ``mujoco.rollout`` call beats the Python loop
#: (2 cores: loop 0.59 ms vs rollout 0.77-1.05 ms for 2 copies, 3.2 ms vs 1.5 ms for 8).
ROLLOUT_MIN_COPIES = 4


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """A run of consecutive column indices as a slice (a view, no gather), else itself."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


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


def _fast_lfilter():
    """``(b, a, x, axis, zi) -> (y, zf)``: ``lfilter``'s compiled kernel without its checks.

    The kernel (private scipy API, 5x less overhead) is used only where it returns
    exactly what ``scipy.signal.lfilter`` returns on a test block; otherwise ``lfilter``.
    """

    def public(b, a, x, axis, zi):
        return signal.lfilter(b, a, x, axis=axis, zi=zi)

    kernel = getattr(getattr(signal, "_sigtools", None), "_linear_filter", None)
    if kernel is None:
        return public
    b, a = charge_amplifier_coefficients(1.0, 1e4)
    rng = np.random.default_rng(0)
    x, zi = rng.standard_normal((2, 10, 3)), rng.standard_normal((2, 1, 3))
    ok = _probe(kernel, public, (b, a, x, 1, zi), (b, a, x, 1, zi))
    return kernel if ok else public


def _fast_sosfilt():
    """``(sos, x, zi) -> (y, zf)`` along axis 1 of ``x`` (m, L, p), ``zi`` (k, m, 2, p).

    ``sosfilt`` moves the filtered axis last, makes the arrays contiguous and calls its
    compiled kernel on ``(signals, samples)`` rows; done here with the layout fixed, its
    argument checks (most of its cost on a 10-sample block) are skipped. Used only where
    it returns exactly what ``scipy.signal.sosfilt`` returns on a test block.
    """

    def public(sos, x, zi):
        return signal.sosfilt(sos, x, axis=1, zi=zi)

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


@dataclass(frozen=True)
class StepResult:
    """Outputs of :meth:`PlantBatch.step` (and :meth:`PlantBatch.reset`) for every copy.

    The arrays are views of buffers that the next call overwrites: copy what you keep.

    Attributes
    ----------
    y : ndarray, shape (n, p)
        Readings ``[piezo_1..3 (V), acc_1_x/y/z (m/s^2), roving triad]`` at ``t_{k+1}``.
    poi_acc, cold_plate_acc : ndarray, shape (n, 6)
        Ground-truth ``[alpha (rad/s^2), a (m/s^2)]`` at ``t_{k+1}`` (gravity included,
        the accelerometer convention of the model): the triangular mean over the
        physics steps of the periods ending at ``t_k`` and ``t_{k+1}``, the difference
        of their mean velocities over ``T`` (see :mod:`cvip_sim.sim.plant`, "Ground truth").
    stroke : ndarray, shape (n, 3)
        Piezo stack length minus its equilibrium length, m (extension positive).
    ctrl_peak : ndarray, shape (n, 6)
        Largest ``|ctrl|`` the DA converter wrote during the period, per actuator.
    diverged : ndarray of bool, shape (n,)
        NaN, runaway motion (``|qpos - qpos_eq| > plant.max_excursion``) or a MuJoCo
        state reset during the period.
    sensordata : ndarray, shape (n, nsensordata)
        All sensor values at ``t_{k+1}`` (under the ctrl then applied); the triads as the
        mean of the physics steps either side of ``t_{k+1}``, the ground-truth columns
        as ``poi_acc`` / ``cold_plate_acc``, as :class:`~cvip_sim.sim.plant.Plant` reads them.
    """

    y: np.ndarray
    poi_acc: np.ndarray
    cold_plate_acc: np.ndarray
    stroke: np.ndarray
    ctrl_peak: np.ndarray
    diverged: np.ndarray
    sensordata: np.ndarray


def _integrator(model: mujoco.MjModel):
    """The second half of ``mj_step`` for the model's integrator (after ``mj_forward``)."""
    kind = mujoco.mjtIntegrator(model.opt.integrator)
    if kind in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
        return mujoco.mj_implicit
    if kind == mujoco.mjtIntegrator.mjINT_EULER:
        return mujoco.mj_Euler
    if kind == mujoco.mjtIntegrator.mjINT_RK4:
        return partial(mujoco.mj_RungeKutta, N=4)
    raise ValueError(f"PlantBatch does not know the integrator {kind.name}")


class PlantBatch:
    """``n`` copies of a plant's physics and signal chain, stepped one control sample at a time.

    Parameters
    ----------
    plant : cvip_sim.sim.plant_setup.PlantSetup
        A :class:`~cvip_sim.sim.plant.Plant` (any set-up: its model, chain and equilibrium).
        Supplies the model, its initial state, the signal-chain configuration, the channel
        specs, the stack-force map, the actuator ranges and the runaway bound. Not
        modified.
    n : int
        Number of independent copies.
    nthread : int or None
        Threads of the ``mujoco.rollout`` path (default ``min(n, os.cpu_count())``).
    use_rollout : bool or None
        Step the physics with one threaded ``mujoco.rollout`` call (default: when
        ``n >= 4``; below that its thread hand-off costs more than it saves, measured) or
        with a per-copy Python loop of ``mj_forward`` / integrator. Both give the same
        bits.
    trace : bool
        Keep every converter sample's ``qpos`` and MuJoCo clock of the last period in
        :attr:`qpos_trace` / :attr:`time_trace` (what :meth:`Plant.step` checks for
        divergence sample by sample); loop path only.

    Raises
    ------
    ValueError
        ``n < 1``; an integrator other than Euler, RK4, implicit or implicitfast.

    Notes
    -----
    Timing is the plant's (see :mod:`cvip_sim.sim.plant`): the command ``u_k`` is held for
    ``R`` converter samples and filtered, ``w = F v``; physics steps of converter sample
    ``n`` run with ``w[n - 1]``; the reading ``y_{k+1}`` is the anti-alias output at
    converter sample ``(k + 1) R``, which samples the state at ``t_{k+1}`` under
    ``w[(k+1)R - 1]``. With the FIR, because ``v`` is constant over a control period, the
    taps act on a history of ``R`` repeated rows per command, gathered in one index.
    """

    def __init__(
        self,
        plant: PlantSetup,
        n: int = 1,
        *,
        nthread: int | None = None,
        use_rollout: bool | None = None,
        trace: bool = False,
    ) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"n must be an int >= 1, got {n!r}")
        model = plant.model
        self._advance = _integrator(model)
        chain = plant.chain
        self.plant = plant
        self.model = model
        self.n = n
        self.decimation = r = plant.decimation
        self.substeps = plant.substeps
        self.control_rate = chain.control_rate
        self.input_low = plant.input_low.copy()
        self.input_high = plant.input_high.copy()
        self.max_excursion = plant.max_excursion
        self.use_rollout = (n >= ROLLOUT_MIN_COPIES) if use_rollout is None else bool(use_rollout)
        self.trace = bool(trace) and not self.use_rollout

        # The plant's initial state and the sensors there (loaded equilibrium, zero ctrl).
        self._x0 = plant._x0.copy()
        self.nstate = self._x0.size
        self.qpos_eq = plant._qpos_eq.copy()
        self._qvel0 = self._x0[1 + model.nq : 1 + model.nq + model.nv].copy()
        self._sensor_eq = sensor_eq = plant._sensor_eq.copy()
        slices = plant._slices
        stroke = np.array([slices[f"stack_{j}_length"].start for j in (1, 2, 3)])
        poi, cold = plant._truth_index["poi"], plant._truth_index["cold_plate"]
        self._truth_index = np.concatenate([poi, cold, stroke])
        self.stack_length_eq = sensor_eq[stroke].copy()
        #: Ground truth at the equilibrium (gravity on the linear accelerations).
        self.poi_eq = sensor_eq[poi].copy()
        self.cold_plate_eq = sensor_eq[cold].copy()
        self._physical_plant = plant._physical
        self._physical_eq = physical_eq = plant._physical_eq.copy()

        # ---- reconstruction (ReconstructionStage, batched)
        recon = stage_filter(chain, "reconstruction")
        g = reconstruction_matrix(chain)
        #: Bound on |w| / max|u|: commands scaled below 1 / recon_gain never overshoot.
        self.recon_gain = float(np.max(np.abs(g).sum(axis=1)))
        if recon.sos.size:
            self.recon_gain *= 1 + 1e-9  # covers the IIR tail reconstruction_matrix drops
        h_r = recon.fir
        self._recon_taps = h_r[None, :, None, None]
        kr = h_r.size - 1
        # ext rows: kr history samples then the R new ones; output j reads ext[kr + j - i].
        self._recon_gather = kr + np.arange(r)[None, :] - np.arange(h_r.size)[:, None]
        self._recon_ext = np.zeros((n, kr + r, model.nu))
        self._recon_prod = np.empty((n, *self._recon_gather.shape, model.nu))
        self._kr = kr
        self._recon_sos = np.ascontiguousarray(recon.sos)
        self._sosfilt = _fast_sosfilt()
        self._recon_zi = np.zeros((recon.sos.shape[0], n, 2, model.nu)) if recon.sos.size else None

        # ---- acquisition (AcquisitionStage, batched)
        channels = plant.channels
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
        self._lfilter = _fast_lfilter()
        scaled = self._gain * physical_eq
        self._hp_zi_eq = []
        for ix, bb, aa in self._hp_groups:
            self._hp_zi_eq.append(signal.lfilter_zi(bb, aa)[:, None] * scaled[None, ix])
            scaled[ix] = 0.0
        acq = stage_filter(chain, "anti_alias")
        self._analog_sos = np.ascontiguousarray(acq.analog_sos)
        self._analog_zi_eq = self._sos_zi(acq.analog_sos, scaled)
        if self._adc_range:
            scaled = np.clip(scaled, -limit, limit)
        if self._quantise:
            scaled = quantise(scaled, self._lsb)
        self._aa_eq = scaled
        self._digital_sos = np.ascontiguousarray(acq.digital_sos)
        self._digital_zi_eq = self._sos_zi(acq.digital_sos, scaled)
        h_a = acq.fir
        self.na = h_a.size
        self._aa_taps = h_a[None, :, None]
        self._aa_gather = (h_a.size - 1) - np.arange(h_a.size)  # newest first
        #: Largest possible |reading| per channel: the ADC range times the digital
        #: anti-alias filter's peak gain (its impulse response's absolute sum).
        peak = _impulse_l1(StageFilter(h_a, acq.digital_sos, np.zeros((0, 6))))
        self.reading_bound = self._full_scale * peak if self._adc_range else np.full(p, np.inf)

        # ---- per-copy state
        self._data = [mujoco.MjData(model) for _ in range(0 if self.use_rollout else n)]
        nstep = r * self.substeps + 1
        if self.use_rollout:
            self._nthread = max(
                1, min(n, os.cpu_count() or 1) if nthread is None else int(nthread)
            )
            self._rollout = mujoco.rollout.Rollout(nthread=self._nthread)
            self._rollout_data = [mujoco.MjData(model) for _ in range(self._nthread)]
            self._models = [model] * n
            self._state = np.empty((n, self.nstate))
            self._ctrl_buf = np.zeros((n, nstep, model.nu))
            self._state_out = np.empty((n, nstep, self.nstate))
            self._sens_out = np.empty((n, nstep, model.nsensordata))
        self._nstep = nstep
        self._w_prev = np.zeros((n, model.nu))
        self._hp_zi = [np.repeat(z[None], n, axis=0) for z in self._hp_zi_eq]
        self._analog_zi = self._batched(self._analog_zi_eq)
        self._digital_zi = self._batched(self._digital_zi_eq)
        self._aa_ext = np.zeros((n, self.na - 1 + r, p))
        # The same rows for a whole period as a reversed view (no gather).
        self._aa_period = slice(r + self.na - 2, r - 2 if r >= 2 else None, -1)
        # Raw sensors of the period before's last converter sample (row 0), then this
        # period's (rows 1..R). With one physics step per converter sample, row i is what
        # sensordata holds after the integration of step kR + i (the integrators leave it
        # alone), so the triads' and the truth's step readings are rows 0..R-1: gathered
        # once per period instead of per step.
        self._sens_ext = np.empty((n, r + 1, model.nsensordata))
        self._sensed = self._sens_ext[:, 1:]
        self._fast_loop = not self.use_rollout and self.substeps == 1 and not self.trace
        self._acc_cols = plant._acc_cols.copy()
        self._acc_sel = _as_slice(self._acc_cols)
        # Triad sensors of the physics step before each converter sample.
        self._acc_prev = np.empty((n, r, self._acc_cols.size))
        # The truth columns in sensordata order (columns are independent): a slice where
        # they are one run, read as a view.
        self._truth_cols = np.sort(plant._truth_cols)
        self._truth_sel = _as_slice(self._truth_cols)
        # Ground-truth sensors of every physics step of the period, the equilibrium's,
        # and Q of the period before (see cvip_sim.sim.truth.truth_moments).
        self._truth_steps = np.empty((n, r * self.substeps, self._truth_cols.size))
        self._truth_rest = sensor_eq[self._truth_cols].copy()
        self._truth_q = np.zeros((n, self._truth_cols.size))
        self._sim_time = np.empty(n)
        self._rngs: list[np.random.Generator] = []
        self._noise_buf = np.empty((n, r, p))
        self.clipped = np.zeros((n, p), dtype=np.int64)
        #: Control samples since each copy's reset.
        self.k = np.zeros(n, dtype=np.int64)
        self.qpos = np.empty((n, model.nq))
        self.qvel = np.empty((n, model.nv))
        #: Per converter sample of the last period (``trace=True``): qpos and MuJoCo clock.
        self.qpos_trace = np.empty((n, r, model.nq)) if self.trace else None
        self.time_trace = np.empty((n, r)) if self.trace else None

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _sos_zi(sos: np.ndarray, initial: np.ndarray) -> np.ndarray | None:
        """StreamingSos's steady state at ``initial`` (k, 2, p), None without sections."""
        if not sos.size:
            return None
        return signal.sosfilt_zi(sos)[:, :, None] * initial[None, None, :]

    def _batched(self, zi: np.ndarray | None) -> np.ndarray | None:
        return None if zi is None else np.repeat(zi[:, None], self.n, axis=1)

    def _physical(self, sensordata: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """The plant's ``_physical`` (stack forces, triads) on (m, R, .) blocks."""
        m, rows = sensordata.shape[:2]
        flat = self._physical_plant(sensordata.reshape(m * rows, -1), ctrl.reshape(m * rows, -1))
        return flat.reshape(m, rows, -1)

    def _sos(self, sos, x, zi_all, idx):
        """Sections over axis 1 of ``x`` for the copies ``idx``, their state carried."""
        if isinstance(idx, slice):
            y, zi_all[:] = self._sosfilt(sos, x, zi_all)
        else:
            y, zi_all[:, idx] = self._sosfilt(sos, x, zi_all[:, idx])
        return y

    def _acquire(self, x: np.ndarray, idx) -> np.ndarray:
        """AD side for blocks ``x`` (m_copies, m, p) ending at a control instant: readings.

        ``idx`` selects the copies (their filter states, noise generators and counters).
        """
        m = x.shape[1]
        g = np.multiply(x, self._gain, out=x)  # x is the caller's fresh block
        for k, (ch, bb, aa) in enumerate(self._hp_groups):
            zi = self._hp_zi[k]
            g[:, :, ch], zi[idx] = self._lfilter(bb, aa, g[:, :, ch], 1, zi[idx])
        if self._analog_zi is not None:
            g = self._sos(self._analog_sos, g, self._analog_zi, idx)
        if self._noise:
            if isinstance(idx, slice) and self.n == 1:
                g += self._rngs[0].standard_normal((m, self.p)) * self._sigma
            else:
                copies = range(self.n)[idx] if isinstance(idx, slice) else idx
                buf = self._noise_buf[: len(copies), :m]
                for j, i in enumerate(copies):
                    buf[j] = self._rngs[i].standard_normal((m, self.p))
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
            return self._sos(self._digital_sos, g, self._digital_zi, idx)[:, -1]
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

    def _result(self, last: np.ndarray, ctrl_peak: np.ndarray, diverged: np.ndarray, y):
        truth = last[:, self._truth_index]
        return StepResult(
            y=y,
            poi_acc=truth[:, :6],
            cold_plate_acc=truth[:, 6:12],
            stroke=truth[:, 12:] - self.stack_length_eq,
            ctrl_peak=ctrl_peak,
            diverged=diverged,
            sensordata=last,
        )

    # ------------------------------------------------------------------ API
    def reset(
        self,
        seeds: Sequence[int | np.random.Generator | None],
        index: Sequence[int] | None = None,
    ) -> StepResult:
        """Put copies at the loaded equilibrium and read their ``y_0``.

        Parameters
        ----------
        seeds : sequence of int, Generator or None
            Sensor-noise seed per reset copy, as ``Plant.reset(seed=...)`` takes it.
        index : sequence of int, optional
            The copies to reset (default all, then ``len(seeds) == n``); the others keep
            their state.

        Returns
        -------
        StepResult
            For the reset copies only (in ``index`` order): ``y_0`` and the truth at
            ``t_0`` (``ctrl_peak`` zero).

        Raises
        ------
        ValueError
            ``seeds`` and ``index`` of different lengths, repeated or unknown copies.
        """
        idx = np.arange(self.n) if index is None else np.asarray(index, dtype=int).reshape(-1)
        if len(seeds) != idx.size:
            raise ValueError(
                f"seeds must have {idx.size} entries (one per reset copy), got {len(seeds)}"
            )
        if idx.size and (idx.min() < 0 or idx.max() >= self.n or np.unique(idx).size != idx.size):
            raise ValueError(f"index must hold distinct copies in 0..{self.n - 1}, got {idx}")
        model = self.model
        if not self._rngs:
            self._rngs = [np.random.default_rng(0) for _ in range(self.n)]
        for i, sd in zip(idx, seeds, strict=True):
            self._rngs[i] = np.random.default_rng(sd)
            if not self.use_rollout:
                d = self._data[i]
                mujoco.mj_setState(model, d, self._x0, _STATE_SPEC)
                d.ctrl[:] = 0.0
                mujoco.mj_forward(model, d)
                self._sens_ext[i, 0] = d.sensordata
        if self.use_rollout:
            self._state[idx] = self._x0
        self._recon_ext[idx] = 0.0
        if self._recon_zi is not None:
            self._recon_zi[:, idx] = 0.0
        self._w_prev[idx] = 0.0
        for zi, zi_eq in zip(self._hp_zi, self._hp_zi_eq, strict=True):
            zi[idx] = zi_eq
        sections = (self._analog_zi, self._analog_zi_eq), (self._digital_zi, self._digital_zi_eq)
        for zi, zi_eq in sections:
            if zi is not None:
                zi[:, idx] = zi_eq[:, None]
        self._aa_ext[idx] = self._aa_eq
        self._truth_q[idx] = 0.0  # at rest before t_0
        self.clipped[idx] = 0
        self.k[idx] = 0
        self.qpos[idx] = self.qpos_eq
        self.qvel[idx] = self._qvel0
        # y_0: the reading of the equilibrium under zero ctrl, as Plant.reset reads it.
        m = idx.size
        x = np.repeat(self._physical_eq[None, None], m, axis=0)
        y = self._acquire(x, idx if index is not None else slice(None))
        sens = np.repeat(self._sensor_eq[None], m, axis=0)
        return self._result(sens, np.zeros((m, model.nu)), np.zeros(m, dtype=bool), y)

    def reconstruct(self, u: np.ndarray) -> np.ndarray:
        """DA side of one control period: ``u_k`` (n, 6) -> ``w[kR .. kR + R - 1]`` (n, R, 6).

        Advances the reconstruction filter's state; :meth:`simulate` then :meth:`read`
        finish the period (:meth:`step` does all three).
        """
        ext, kr, r = self._recon_ext, self._kr, self.decimation
        ext[:, :kr] = ext[:, r:]
        ext[:, kr:] = u[:, None, :]
        prod = np.take(ext, self._recon_gather, axis=1, out=self._recon_prod)
        np.multiply(self._recon_taps, prod, out=prod)
        w = np.add.reduce(prod, axis=1)  # (n, R, nu)
        if self._recon_zi is not None:
            w = self._sos(self._recon_sos, w, self._recon_zi, slice(None))
        return w

    def command(self, w: np.ndarray) -> np.ndarray:
        """What the DA converter writes over the period: ``[w_prev, w[:-1]]`` (n, R, 6)."""
        return np.concatenate([self._w_prev[:, None], w[:, :-1]], axis=1)

    def simulate(self, w: np.ndarray) -> None:
        """Physics of one control period under the converter samples ``w`` (n, R, 6)."""
        model, r, s = self.model, self.decimation, self.substeps
        sensed = self._sensed
        if self.use_rollout:
            ctrl = self._ctrl_buf
            if s == 1:
                ctrl[:, 0] = self._w_prev
                ctrl[:, 1:] = w
            else:
                ctrl[:, :s] = self._w_prev[:, None]
                ctrl[:, s:-1] = np.repeat(w[:, :-1], s, axis=1)
                ctrl[:, -1] = w[:, -1]
            # Buffers are allocated with the exact shapes at set-up: skip the wrapper's
            # argument checks (their numpy calls cost more than the physics of a copy).
            self._rollout.rollout(
                self._models,
                self._rollout_data,
                self._state,
                ctrl,
                skip_checks=True,
                nstep=self._nstep,
                control_spec=mujoco.mjtState.mjSTATE_CTRL.value,
                state=self._state_out,
                sensordata=self._sens_out,
            )
            sensed[:] = self._sens_out[:, s::s]
            self._acc_prev[:] = self._sens_out[:, s - 1 : r * s : s][:, :, self._acc_cols]
            self._truth_steps[:] = self._sens_out[:, : r * s][:, :, self._truth_cols]
            final = self._state_out[:, r * s - 1]
            self._state[:] = final
            nq, nv = model.nq, model.nv
            self.qpos[:] = final[:, 1 : 1 + nq]
            self.qvel[:] = final[:, 1 + nq : 1 + nq + nv]
            self._sim_time[:] = final[:, 0]
        elif self._fast_loop:
            fwd, integrate, ext = mujoco.mj_forward, self._advance, self._sens_ext
            for b, d in enumerate(self._data):
                # d holds the state at t_k with mj_forward done under w[kR - 1] (its
                # sensors in ext[b, 0]): the first half of the first physics step.
                ctrl_d, sd, ext_b, w_b = d.ctrl, d.sensordata, ext[b], w[b]
                integrate(model, d)
                for i in range(1, r):
                    ctrl_d[:] = w_b[i - 1]
                    fwd(model, d)
                    ext_b[i] = sd  # the state at converter sample kR + i under its ctrl
                    integrate(model, d)
                ctrl_d[:] = w_b[r - 1]
                fwd(model, d)
                ext_b[r] = sd
                self.qpos[b] = d.qpos
                self.qvel[b] = d.qvel
                self._sim_time[b] = d.time
            before = ext[:, :r]  # sensordata before each physics step of the period
            self._acc_prev[:] = before[:, :, self._acc_sel]
            moments = truth_moments(before[:, :, self._truth_sel], self._truth_rest)
            ext[:, 0] = ext[:, r]  # raw, before the averaging below
        else:
            fwd, integrate, stp = mujoco.mj_forward, self._advance, mujoco.mj_step
            trace, acc, acc_prev = self.trace, self._acc_cols, self._acc_prev
            tc = self._truth_cols
            for b, d in enumerate(self._data):
                # d holds the state at t_k with mj_forward done under w[kR - 1]: the first
                # half of the first physics step.
                ctrl_d, sd, sens_b, w_b = d.ctrl, d.sensordata, sensed[b], w[b]
                steps_b = self._truth_steps[b]
                for i in range(r):
                    if i:
                        ctrl_d[:] = w_b[i - 1]
                        fwd(model, d)
                        # The sensors of the state at converter sample kR + i under its
                        # ctrl.
                        sens_b[i - 1] = sd
                    steps_b[i * s] = sd[tc]
                    integrate(model, d)
                    # The integrators leave sensordata alone: after each mj_step it holds
                    # the sensors of the state before that step.
                    for j in range(1, s):
                        stp(model, d)
                        steps_b[i * s + j] = sd[tc]
                    # Now the last physics step's before converter sample kR + i + 1.
                    acc_prev[b, i] = sd[acc]
                    if trace:
                        self.qpos_trace[b, i] = d.qpos
                        self.time_trace[b, i] = d.time
                ctrl_d[:] = w_b[r - 1]
                fwd(model, d)
                sens_b[r - 1] = sd
                self.qpos[b] = d.qpos
                self.qvel[b] = d.qvel
                self._sim_time[b] = d.time
        # The triads at t_n: (s_n + s_{n-1}) / 2 over the physics steps; the truth at
        # t_{k+1} (in the last row): the triangular mean over this period's and the last
        # one's physics steps. As Plant.run reads them.
        acc = self._acc_sel
        if isinstance(acc, slice):  # in place on the view: the same two operations
            triads = sensed[:, :, acc]
            np.add(triads, self._acc_prev, out=triads)
            np.multiply(triads, 0.5, out=triads)
        else:
            sensed[:, :, acc] = 0.5 * (sensed[:, :, acc] + self._acc_prev)
        rest, steps = self._truth_rest, self._truth_steps.shape[1]
        if not self._fast_loop:
            moments = truth_moments(self._truth_steps, rest)
        p_k, q_k = moments
        sensed[:, -1, self._truth_sel] = truth_from_moments(self._truth_q, p_k, q_k, rest, steps)
        self._truth_q[:] = q_k
        self._w_prev[:] = w[:, -1]  # the first converter sample of the next period
        self.k += 1

    def read(self, w: np.ndarray, ctrl_peak: np.ndarray | None = None) -> StepResult:
        """AD side of the period :meth:`simulate` just ran: ``y_{k+1}`` and the truth."""
        sensed = self._sensed
        last = sensed[:, -1]
        # NaN propagates through max, so one comparison catches NaN and runaway; MuJoCo's
        # own reset on blow-up shows as a clock that disagrees with the expected time.
        excursion = np.abs(self.qpos - self.qpos_eq).max(axis=1)
        sim_time = self._sim_time
        if self.n == 1:
            expected = int(self.k[0]) / self.control_rate
            late = abs(float(sim_time[0]) - expected) > 1e-6 * max(1.0, expected)
            diverged = np.array([late or not excursion[0] <= self.max_excursion])
        else:
            expected = self.k / self.control_rate
            diverged = ~(excursion <= self.max_excursion) | (
                np.abs(sim_time - expected) > 1e-6 * np.maximum(1.0, expected)
            )
        # Converter samples kR + 1 .. (k + 1)R ran under ctrl w[kR .. kR + R - 1].
        y = self._acquire(self._physical(sensed, w), slice(None))
        peak = np.abs(w).max(axis=1) if ctrl_peak is None else ctrl_peak
        return self._result(last, peak, diverged, y)

    def step(self, u: np.ndarray) -> StepResult:
        """Apply ``u_k`` (n, 6) to every copy over one control period; read ``y_{k+1}``.

        ``u`` must be finite and inside the actuator ranges divided by :attr:`recon_gain`
        (then the reconstructed command cannot leave the range); the caller checks, this
        hot path does not (:meth:`Plant.step` does).
        """
        w = self.reconstruct(u)
        self.simulate(w)
        return self.read(w)

    @property
    def sensed(self) -> np.ndarray:
        """Sensors at the converter samples ``kR + 1 .. (k + 1)R`` of the last period.

        The triad columns are ``(s_n + s_{n-1}) / 2`` over the physics steps; the
        ground-truth columns of the last row hold the truth at ``t_{k+1}``, of the other
        rows the raw reading ``s_n`` of the step.
        """
        return self._sensed

    def data(self, index: int = 0) -> mujoco.MjData:
        """A fresh MjData holding copy ``index``'s current qpos/qvel (for rendering)."""
        if not 0 <= index < self.n:
            raise IndexError(f"index must be in 0..{self.n - 1}, got {index}")
        d = mujoco.MjData(self.model)
        d.qpos[:] = self.qpos[index]
        d.qvel[:] = self.qvel[index]
        return d
