"""Fast closed-loop stepping of one or many copies of a :class:`cvip_sim.plant.Plant`.

:meth:`Plant.step` is the reference closed loop, written for clarity: per control sample
it runs ten ``mj_step`` calls, an extra ``mj_forward`` for the reading at the end of the
period and the signal chain as general streaming stages. At 1 kHz that costs several
times the physics itself. :class:`PlantBatch` computes the same samples for ``n``
independent copies (one MjData each) with the overhead taken out:

- physics, few copies: ``mj_forward`` then ``mj_implicit`` per physics step (what
  ``mj_step`` does, minus its NaN checks), so the forward pass that gives the reading at
  the end of a period is also the first half of the next period's first step, and a control
  period costs exactly ``R S`` forward passes and integrations, as ``mj_step(nstep=R S)``;
- physics, from :data:`ROLLOUT_MIN_COPIES` copies on: one ``mujoco.rollout`` call over
  all copies on ``nthread`` threads with ``R S + 1`` steps (the last step's sensors are
  the end-of-period reading, its state is discarded);
- signal chain: the stages of :mod:`cvip_sim.signal_chain` (reconstruction FIR, one-clock
  DA latency, charge-amplifier high-pass, noise, ADC range, quantisation, anti-alias FIR,
  decimation) on a batch axis, a fixed handful of numpy calls per control period, with
  only the one decimated output computed.

The arithmetic is the plant's, operation for operation (each FIR sums its taps in the
same order: a reduction over a non-contiguous axis adds sequentially), and the noise is
drawn from one ``numpy.random.Generator`` per copy in the plant's order, so a copy gives
:meth:`Plant.step`'s and :meth:`Plant.run`'s numbers bit for bit. That matters more than
it seems: the stiff implicit step amplifies a 1-ulp change of a coil current to ~4e-9 of
the RMS of the true POI acceleration within 0.15 s.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np
from scipy import signal

from cvip_sim.model import equilibrium_state, sensor_slices
from cvip_sim.plant import Plant, stack_force_map
from cvip_sim.signal_chain import charge_amplifier_coefficients, fir_lowpass, quantise

__all__ = ["PlantBatch", "StepResult", "reconstruction_matrix"]

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: From this many copies on, one threaded ``mujoco.rollout`` call beats the Python loop
#: (2 cores: loop 0.59 ms vs rollout 0.77-1.05 ms for 2 copies, 3.2 ms vs 1.5 ms for 8).
ROLLOUT_MIN_COPIES = 4


def _lfilter(b, a, x, axis, zi):
    return signal.lfilter(b, a, x, axis=axis, zi=zi)


def _fast_lfilter():
    """``lfilter``'s compiled kernel without its argument checks (5x less overhead).

    Used only where it returns exactly what ``scipy.signal.lfilter`` returns on a test
    block (the kernel is private scipy API); otherwise ``lfilter`` itself.
    """
    kernel = getattr(getattr(signal, "_sigtools", None), "_linear_filter", None)
    if kernel is None:
        return _lfilter
    b, a = charge_amplifier_coefficients(1.0, 1e4)
    rng = np.random.default_rng(0)
    x, zi = rng.standard_normal((2, 10, 3)), rng.standard_normal((2, 1, 3))
    try:
        got = kernel(b, a, x, 1, zi)
    except Exception:
        return _lfilter
    want = signal.lfilter(b, a, x, axis=1, zi=zi)
    same = all(np.array_equal(g_, w_) for g_, w_ in zip(got, want, strict=True))
    return kernel if same else _lfilter


def _taps(chain, stage: str) -> np.ndarray:
    """FIR taps of the ``"reconstruction"`` or ``"anti_alias"`` stage (``[1]`` when off)."""
    if not getattr(chain, stage):
        return np.ones(1)
    n_taps = chain.reconstruction_taps if stage == "reconstruction" else chain.anti_alias_taps
    return fir_lowpass(n_taps, chain.passband, chain.stopband, chain.converter_rate)


def reconstruction_matrix(chain) -> np.ndarray:
    """``G`` (R, nc): converter sample ``j`` of period ``k`` is ``sum_c G[j, c] u_{k-c}``.

    Parameters
    ----------
    chain : cvip_sim.signal_chain.SignalChainConfig

    Notes
    -----
    The command is held for ``R`` converter samples, ``v[n] = u[floor(n / R)]``, and
    smoothed, ``w[n] = sum_i h_r[i] v[n - i]``; for ``n = kR + j`` the tap ``i`` reads
    ``u_{k - c}`` with ``c = -floor((j - i) / R)``, so ``G[j, c] = sum {h_r[i] : c}``.
    """
    r = chain.decimation
    h_r = _taps(chain, "reconstruction")
    nc = (h_r.size - 1 + r - 1) // r + 1
    g = np.zeros((r, nc))
    for j in range(r):
        for i, hi in enumerate(h_r):
            g[j, -((j - i) // r)] += hi
    return g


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
        the accelerometer convention of the model).
    stroke : ndarray, shape (n, 3)
        Piezo stack length minus its equilibrium length, m (extension positive).
    ctrl_peak : ndarray, shape (n, 6)
        Largest ``|ctrl|`` the DA converter wrote during the period, per actuator.
    diverged : ndarray of bool, shape (n,)
        NaN, runaway motion (``|qpos - qpos_eq| > plant.max_excursion``) or a MuJoCo
        state reset during the period.
    """

    y: np.ndarray
    poi_acc: np.ndarray
    cold_plate_acc: np.ndarray
    stroke: np.ndarray
    ctrl_peak: np.ndarray
    diverged: np.ndarray


class PlantBatch:
    """``n`` copies of a plant's physics and signal chain, stepped one control sample at a time.

    Parameters
    ----------
    plant : cvip_sim.plant.Plant
        Supplies the model, the signal-chain configuration, the channel specs, the actuator
        ranges and the runaway bound. Not modified (its own MjData is not used).
    n : int
        Number of independent copies.
    nthread : int or None
        Threads of the ``mujoco.rollout`` path (default ``min(n, os.cpu_count())``).
    use_rollout : bool or None
        Step the physics with one threaded ``mujoco.rollout`` call (default: when
        ``n >= 4``; below that its thread hand-off costs more than it saves, measured) or
        with a per-copy Python loop of ``mj_forward`` / ``mj_implicit``. Both give the same
        bits.

    Raises
    ------
    ValueError
        ``n < 1``; a model whose integrator is not implicit or implicitfast (the loop path
        integrates with ``mj_implicit``); a signal chain with the Butterworth design or the
        analogue filters (not reproduced here).

    Notes
    -----
    Timing is the plant's (see :mod:`cvip_sim.plant`): the command ``u_k`` is held for
    ``R`` converter samples and smoothed, ``w = h_r * v``; physics steps of converter sample
    ``n`` run with ``w[n - 1]``; the reading ``y_{k+1}`` is the anti-alias output at
    converter sample ``(k + 1) R``, which samples the state at ``t_{k+1}`` under ``w[(k+1)R
    - 1]``. Because ``v`` is constant over a control period, the ``R`` reconstructed
    samples of period ``k`` are ``w[kR + j] = sum_c G[j, c] u_{k - c}`` with ``G[j, c] =
    sum {h_r[i] : floor((j - i) / R) = -c}``. The first-order charge-amplifier high-pass
    ``z' = a z + b x, y = c z + d x`` over a block of ``R`` samples is
    ``y = O z_0 + T x, z_R = a^R z_0 + Q x`` with ``O_j = c a^j``, ``T`` the lower
    triangular Toeplitz matrix of its impulse response and ``Q_l = a^{R-1-l} b``.
    """

    def __init__(
        self,
        plant: Plant,
        n: int = 1,
        *,
        nthread: int | None = None,
        use_rollout: bool | None = None,
    ) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"n must be an int >= 1, got {n!r}")
        model = plant.model
        if model.opt.integrator not in (
            mujoco.mjtIntegrator.mjINT_IMPLICIT,
            mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        ):
            raise ValueError(
                "PlantBatch needs the implicit or implicitfast integrator, the model uses "
                f"{mujoco.mjtIntegrator(model.opt.integrator).name}"
            )
        chain = plant.chain
        # Only the chain this module reproduces bit for bit (the default): the Butterworth
        # design and the analogue filters of cvip_sim.signal_chain are not replicated here.
        design, analog = getattr(chain, "filter_design", "fir"), getattr(chain, "analog", False)
        if design != "fir" or analog:
            raise ValueError(
                "PlantBatch (and the envs) support the FIR signal chain without analogue "
                f"filters only; the plant has filter_design={design!r}, analog={analog!r}"
            )
        self.plant = plant
        self.model = model
        self.n = n
        self.decimation = r = plant.decimation
        self.substeps = s = plant.substeps
        self.control_rate = chain.control_rate
        self.input_low = plant.input_low.copy()
        self.input_high = plant.input_high.copy()
        self.max_excursion = plant.max_excursion
        self.use_rollout = (n >= ROLLOUT_MIN_COPIES) if use_rollout is None else bool(use_rollout)

        # The plant's initial state: loaded static equilibrium, zero ctrl, clock at 0.
        eq = equilibrium_state(model)
        data = mujoco.MjData(model)
        data.qpos[:] = eq.qpos
        data.qvel[:] = eq.qvel
        if model.na:
            data.act[:] = eq.act
        data.ctrl[:] = 0.0
        data.time = 0.0
        mujoco.mj_forward(model, data)
        self.nstate = mujoco.mj_stateSize(model, _STATE_SPEC)
        self._x0 = np.empty(self.nstate)
        mujoco.mj_getState(model, data, self._x0, _STATE_SPEC)
        self.qpos_eq = data.qpos.copy()
        self._sensor_eq = sensor_eq = data.sensordata.copy()

        slices = sensor_slices(model)
        idx = np.arange(model.nsensordata)
        positions = [1] if plant.roving_position is None else [1, plant.roving_position]
        self._acc_index = np.concatenate([idx[slices[f"acc_{j}"]] for j in positions])
        poi = np.concatenate([idx[slices["poi_angacc"]], idx[slices["poi_linacc"]]])
        cold = np.concatenate([idx[slices["cold_plate_angacc"]], idx[slices["cold_plate_linacc"]]])
        stroke = np.array([slices[f"stack_{j}_length"].start for j in (1, 2, 3)])
        self._truth_index = np.concatenate([poi, cold, stroke])
        self.stack_length_eq = sensor_eq[stroke].copy()
        #: Ground truth at the equilibrium (gravity on the linear accelerations).
        self.poi_eq = sensor_eq[poi].copy()
        self.cold_plate_eq = sensor_eq[cold].copy()

        # Stack forces, affine in (sensordata, ctrl) (the plant's own map).
        f0, j_s, j_c = stack_force_map(model, sensor_eq, np.zeros(model.nu))
        self._force_offset = f0 - j_s @ sensor_eq
        self._force_js = np.ascontiguousarray(j_s.T)
        self._force_jc = np.ascontiguousarray(j_c.T)
        physical_eq = self._physical(sensor_eq[None], np.zeros((1, model.nu)))[0]

        # ---- reconstruction
        g = reconstruction_matrix(chain)
        #: Bound on |w| / max|u|: commands scaled below 1 / recon_gain never overshoot.
        self.recon_gain = float(np.max(np.abs(g).sum(axis=1)))
        h_r = _taps(chain, "reconstruction")
        self._recon_taps = h_r[None, :, None, None]
        kr = h_r.size - 1
        # ext rows: kr history samples then the R new ones; output j reads ext[kr + j - i].
        self._recon_gather = kr + np.arange(r)[None, :] - np.arange(h_r.size)[:, None]
        self._recon_ext = np.zeros((n, kr + r, model.nu))
        self._kr = kr

        # ---- acquisition (cvip_sim.signal_chain.AcquisitionStage, batched)
        channels = plant.channels
        self.channel_names = tuple(c.name for c in channels)
        self.p = p = len(channels)
        self._gain = np.array([c.gain for c in channels])
        self._full_scale = np.array([c.full_scale for c in channels])
        self._lsb = np.array([c.lsb for c in channels])
        self._sigma = np.array([c.noise_density for c in channels]) * math.sqrt(
            chain.converter_rate / 2
        )
        self._noise = chain.noise
        self._adc_range = chain.adc_range
        self._quantise = chain.quantisation
        self._all_lsb = bool(np.all(self._lsb > 0))
        self._fs_min = float(np.min(self._full_scale))
        groups: dict[float, list[int]] = {}
        for i, c in enumerate(channels):
            if chain.charge_amplifier and c.highpass is not None:
                groups.setdefault(c.highpass, []).append(i)
        # Contiguous channel groups index by a slice (a view, no gather).
        self._hp_groups = [
            (
                slice(idx[0], idx[-1] + 1)
                if idx == list(range(idx[0], idx[-1] + 1))
                else np.array(idx),
                *charge_amplifier_coefficients(fc, chain.converter_rate),
            )
            for fc, idx in groups.items()
        ]
        self._lfilter = _fast_lfilter()
        scaled = self._gain * physical_eq
        self._hp_zi_eq = []
        for idx, bb, aa in self._hp_groups:
            self._hp_zi_eq.append(signal.lfilter_zi(bb, aa)[:, None] * scaled[None, idx])
            scaled[idx] = 0.0
        if self._adc_range:
            scaled = np.clip(scaled, -self._full_scale, self._full_scale)
        if self._quantise:
            scaled = quantise(scaled, self._lsb)
        self._aa_eq = scaled
        h_a = _taps(chain, "anti_alias")
        self.na = h_a.size
        self._aa_taps = h_a[None, :, None]
        self._aa_gather = (h_a.size - 1) - np.arange(h_a.size)  # newest first
        #: Largest possible |reading| per channel: the ADC range times the FIR's peak gain.
        peak = float(np.sum(np.abs(h_a)))
        self.reading_bound = self._full_scale * peak if self._adc_range else np.full(p, np.inf)
        self._physical_eq = physical_eq

        # ---- per-copy state
        self._data = [mujoco.MjData(model) for _ in range(0 if self.use_rollout else n)]
        if self.use_rollout:
            self._nthread = max(
                1, min(n, os.cpu_count() or 1) if nthread is None else int(nthread)
            )
            self._rollout = mujoco.rollout.Rollout(nthread=self._nthread)
            self._rollout_data = [mujoco.MjData(model) for _ in range(self._nthread)]
            self._nstep = nstep = r * s + 1
            self._models = [model] * n
            self._state = np.empty((n, self.nstate))
            self._ctrl_buf = np.zeros((n, nstep, model.nu))
            self._state_out = np.empty((n, nstep, self.nstate))
            self._sens_out = np.empty((n, nstep, model.nsensordata))
        self._w_prev = np.zeros((n, model.nu))
        self._hp_zi = [np.repeat(z[None], n, axis=0) for z in self._hp_zi_eq]
        self._aa_ext = np.zeros((n, self.na - 1 + r, p))
        self._aa_gather_period = r - 1 + self._aa_gather
        self._sensed = np.empty((n, r, model.nsensordata))
        self._sim_time = np.empty(n)
        self._rngs: list[np.random.Generator] = []
        self._noise_buf = np.empty((n, r, p))
        self.clipped = np.zeros((n, p), dtype=np.int64)
        #: Control samples since each copy's reset.
        self.k = np.zeros(n, dtype=np.int64)
        self.qpos = np.empty((n, model.nq))
        self.qvel = np.empty((n, model.nv))

    # ------------------------------------------------------------------ helpers
    def _physical(self, sensordata: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """Stack forces (N) then triads (m/s^2), the plant's ``_physical`` on (..., m, .)."""
        forces = sensordata @ self._force_js + ctrl @ self._force_jc + self._force_offset
        return np.concatenate([forces, sensordata[..., self._acc_index]], axis=-1)

    def _acquire(self, x: np.ndarray, idx) -> np.ndarray:
        """AD side for blocks ``x`` (m_copies, m, p) ending at a control instant: readings.

        ``idx`` selects the copies (their filter states, noise generators and counters).
        """
        m = x.shape[1]
        g = x * self._gain
        for k, (ch, bb, aa) in enumerate(self._hp_groups):
            zi = self._hp_zi[k]
            g[:, :, ch], zi[idx] = self._lfilter(bb, aa, g[:, :, ch], 1, zi[idx])
        if self._noise:
            if isinstance(idx, slice) and self.n == 1:
                g += self._rngs[0].standard_normal((m, self.p)) * self._sigma
            else:
                copies = range(self.n)[idx] if isinstance(idx, slice) else idx
                buf = self._noise_buf[: len(copies), :m]
                for j, i in enumerate(copies):
                    buf[j] = self._rngs[i].standard_normal((m, self.p))
                g += buf * self._sigma
        if self._adc_range and (g.max() > self._fs_min or g.min() < -self._fs_min):
            over = np.abs(g) > self._full_scale
            if over.any():
                self.clipped[idx] += over.sum(axis=1)
                g = np.clip(g, -self._full_scale, self._full_scale)
        if self._quantise:
            # quantise() with every step > 0 is exactly this (its safe step is the step).
            g = np.round(g / self._lsb) * self._lsb if self._all_lsb else quantise(g, self._lsb)
        # The output is the block's last row: taps on it and the na - 1 rows before it.
        # _aa_ext holds the na - 1 history rows, then room for a control period.
        keep = self.na - 1
        if isinstance(idx, slice) and m == self.decimation:
            ext = self._aa_ext
            ext[:, keep:] = g
            y = np.add.reduce(self._aa_taps * ext[:, self._aa_gather_period], axis=1)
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
        if self.use_rollout:
            self._state[idx] = self._x0
        self._recon_ext[idx] = 0.0
        self._w_prev[idx] = 0.0
        for zi, zi_eq in zip(self._hp_zi, self._hp_zi_eq, strict=True):
            zi[idx] = zi_eq
        self._aa_ext[idx] = self._aa_eq
        self.clipped[idx] = 0
        self.k[idx] = 0
        self.qpos[idx] = self.qpos_eq
        self.qvel[idx] = 0.0
        # y_0: the reading of the equilibrium under zero ctrl, as Plant.reset reads it.
        m = idx.size
        x = np.repeat(self._physical_eq[None, None], m, axis=0)
        y = self._acquire(x, idx)
        sens = np.repeat(self._sensor_eq[None], m, axis=0)
        return self._result(sens, np.zeros((m, model.nu)), np.zeros(m, dtype=bool), y)

    def step(self, u: np.ndarray) -> StepResult:
        """Apply ``u_k`` (n, 6) to every copy over one control period; read ``y_{k+1}``.

        ``u`` must be finite and inside the actuator ranges divided by :attr:`recon_gain`
        (then the reconstructed command cannot leave the range); the caller checks, this
        hot path does not.
        """
        model, r, s = self.model, self.decimation, self.substeps
        ext, kr = self._recon_ext, self._kr
        ext[:, :kr] = ext[:, r:]
        ext[:, kr:] = u[:, None, :]
        w = np.add.reduce(self._recon_taps * ext[:, self._recon_gather], axis=1)  # (n, R, nu)
        ctrl_peak = np.abs(w).max(axis=1)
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
            self._w_prev[:] = w[:, -1]  # the first converter sample of the next period
            sensed[:] = self._sens_out[:, s::s]
            final = self._state_out[:, r * s - 1]
            self._state[:] = final
            nq, nv = model.nq, model.nv
            self.qpos[:] = final[:, 1 : 1 + nq]
            self.qvel[:] = final[:, 1 + nq : 1 + nq + nv]
            sim_time = final[:, 0]
        else:
            sim_time = self._sim_time
            fwd, impl, stp = mujoco.mj_forward, mujoco.mj_implicit, mujoco.mj_step
            for b, d in enumerate(self._data):
                # d holds the state at t_k with mj_forward done under w[kR - 1]: the first
                # half of the first physics step.
                ctrl_d = d.ctrl
                sd = d.sensordata
                sens_b = sensed[b]
                w_b = w[b]
                impl(model, d)
                if s > 1:
                    stp(model, d, nstep=s - 1)
                for i in range(r - 1):
                    ctrl_d[:] = w_b[i]
                    fwd(model, d)
                    sens_b[i] = sd
                    impl(model, d)
                    if s > 1:
                        stp(model, d, nstep=s - 1)
                ctrl_d[:] = w_b[r - 1]
                fwd(model, d)
                sens_b[r - 1] = sd
                self.qpos[b] = d.qpos
                self.qvel[b] = d.qvel
                sim_time[b] = d.time
        self.k += 1
        last = sensed[:, -1]
        # NaN propagates through max, so one comparison catches NaN and runaway; MuJoCo's
        # own reset on blow-up shows as a clock that disagrees with the expected time.
        excursion = np.abs(self.qpos - self.qpos_eq).max(axis=1)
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
        return self._result(last, ctrl_peak, diverged, y)

    def data(self, index: int = 0) -> mujoco.MjData:
        """A fresh MjData holding copy ``index``'s current qpos/qvel (for rendering)."""
        if not 0 <= index < self.n:
            raise IndexError(f"index must be in 0..{self.n - 1}, got {index}")
        d = mujoco.MjData(self.model)
        d.qpos[:] = self.qpos[index]
        d.qvel[:] = self.qvel[index]
        return d
