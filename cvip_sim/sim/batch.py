"""Fast closed-loop stepping of one or many copies of a :class:`cvip_sim.sim.plant.Plant`.

:class:`PlantBatch` steps ``n`` independent copies of a plant's physics and signal chain
one control sample at a time; :meth:`Plant.step` is its single-copy case. A control
period costs:

- physics (default, any number of copies): one ``mujoco.rollout`` call per period
  (threaded from :data:`ROLLOUT_MIN_COPIES` copies on, else in the caller's thread).
  With one physics step per converter sample (``S = 1``, the default plant) the state
  runs one physics step ahead (the lead path): the first step of a period uses the last
  period's final converter sample, known when that period ends, so each call runs this
  period's steps ``1 .. R - 1`` and the next one's step 0, ``R`` forward passes and
  integrations, as ``mj_step(nstep=R)``; its raw sensors then go through one compiled
  call for the triads, the truth, the ctrl peak and divergence, the stack-force map and
  the whole AD side (:func:`cvip_sim.sim.chain_kernels.finish_acquire`, into buffers:
  :meth:`PlantBatch.step_arrays`, the envs' hot path, allocates nothing per period).
  With ``S > 1``: ``R S + 1`` steps (the last step's sensors are the end-of-period
  reading, its state discarded);
- physics, the reference path (``_reference=True``, and ``trace=True`` for
  :meth:`Plant.step`): below :data:`ROLLOUT_MIN_COPIES` copies, ``mj_forward`` then the
  integrator (``mj_implicit`` for the implicit integrators; what ``mj_step`` does minus
  its NaN checks) per converter sample, then ``mj_step`` for its other ``S - 1`` physics
  steps, one call each (the ground truth needs every step's sensors), so the forward
  pass that gives the reading at the end of a period is also the first half of the next
  period's first step;
- signal chain: the stages of :mod:`cvip_sim.sim.chain_stages` on a batch axis
  (:mod:`cvip_sim.sim.batch_chain`: reconstruction FIR or IIR sections, analogue filters,
  charge-amplifier high-pass, noise, ADC range, quantisation, anti-alias FIR or IIR
  sections, decimation), one compiled call per side and period where numba is installed
  (:mod:`cvip_sim.sim.chain_kernels`), else a fixed handful of numpy calls; with an FIR
  only the one decimated output is computed. The one-clock DA latency is here.

Every path gives the same bits (``tests/test_envs_fast_path.py``,
``tests/test_envs_physics.py``).
The chain's arithmetic is that of the streaming stages, operation for operation, its
noise drawn from one ``numpy.random.Generator`` per copy in the plant's order (see
:mod:`cvip_sim.sim.batch_chain`). A copy therefore gives :meth:`Plant.run`'s numbers bit
for bit. That matters more than it seems: the stiff implicit step amplifies a 1-ulp change
of a coil current to ~4e-9 of the RMS of the true POI acceleration within 0.15 s.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import mujoco.rollout
import numpy as np

from cvip_sim.sim import chain_kernels
from cvip_sim.sim.batch_chain import BatchAcquisition, BatchReconstruction
from cvip_sim.sim.batch_parts import (
    StepResult,
    as_slice,
    integrator,
    loop_period,
    loop_period_fast,
)
from cvip_sim.sim.truth import truth_from_moments, truth_moments

if TYPE_CHECKING:
    from cvip_sim.sim.plant_setup import PlantSetup

__all__ = ["ROLLOUT_MIN_COPIES", "PlantBatch", "StepResult"]

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL_SPEC = mujoco.mjtState.mjSTATE_CTRL.value
#: From this many copies on, the rollout runs on a thread pool; below, in the caller's
#: thread (2 cores, threads: 0.77-1.05 ms for 2 copies against the reference loop's
#: 0.59 ms, 1.5 ms against 3.2 ms for 8; without a pool one copy's period costs 1.1x
#: ``mj_step(nstep=R)``, the loop's 1.7x).
ROLLOUT_MIN_COPIES = 4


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
        Threads of the ``mujoco.rollout`` path (default ``min(n, os.cpu_count())`` from
        :data:`ROLLOUT_MIN_COPIES` copies on, else 0: the caller's thread).
    use_rollout : bool or None
        Step the physics with one ``mujoco.rollout`` call per period or with a per-copy
        Python loop of ``mj_forward`` / integrator; both give the same bits. Default:
        with numba installed the rollout, unless ``trace`` (threaded from
        :data:`ROLLOUT_MIN_COPIES` copies on, below that in the caller's thread, where a
        thread hand-off costs more than it saves, measured); without numba, or with
        ``_reference``, the loop below :data:`ROLLOUT_MIN_COPIES` copies (the period's
        bookkeeping in numpy costs as much as the loop saves, measured).
    trace : bool
        Keep every converter sample's ``qpos`` and MuJoCo clock of the last period in
        :attr:`qpos_trace` / :attr:`time_trace` (what :meth:`Plant.step` checks for
        divergence sample by sample); loop path only.
    _reference : bool
        The per-substep reference implementation, what runs where numba is not installed:
        the Python loop below :data:`ROLLOUT_MIN_COPIES` copies and scipy's filter
        kernels. The default path with numba (one ``mujoco.rollout`` call per period for
        any ``n``, the compiled kernels of :mod:`cvip_sim.sim.chain_kernels`) gives its
        bits (``tests/test_envs_fast_path.py``); kept to check that.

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
    ``w[(k+1)R - 1]``. The chain's two sides are a
    :class:`~cvip_sim.sim.batch_chain.BatchReconstruction` and a
    :class:`~cvip_sim.sim.batch_chain.BatchAcquisition` of ``n`` copies.
    """

    def __init__(
        self,
        plant: PlantSetup,
        n: int = 1,
        *,
        nthread: int | None = None,
        use_rollout: bool | None = None,
        trace: bool = False,
        _reference: bool = False,
    ) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"n must be an int >= 1, got {n!r}")
        model = plant.model
        self._advance = integrator(model)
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
        compiled = chain_kernels.AVAILABLE and not _reference
        if use_rollout is None:
            # With the compiled bookkeeping one rollout call per period beats the Python
            # loop of 2 R S calls even for one copy (1.2x against 1.7x mj_step(nstep=R),
            # benchmarks/bench_env.py); the reference keeps the loop below
            # ROLLOUT_MIN_COPIES.
            use_rollout = not trace if compiled else n >= ROLLOUT_MIN_COPIES
        self.use_rollout = bool(use_rollout)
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

        # ---- signal chain (ReconstructionStage and AcquisitionStage, batched)
        self._reconstruction = BatchReconstruction(chain, n, model.nu, compiled=compiled)
        #: Bound on |w| / max|u|: commands scaled below 1 / recon_gain never overshoot.
        self.recon_gain = self._reconstruction.gain
        self._acquisition = acq = BatchAcquisition(
            chain, plant.channels, physical_eq, n, compiled=compiled
        )
        self.channel_names = acq.channel_names
        self.p = acq.p
        self.na = acq.na
        #: Largest possible |reading| per channel: the ADC range times the digital
        #: anti-alias filter's peak gain (its impulse response's absolute sum).
        self.reading_bound = acq.reading_bound
        #: Converter samples clipped by the ADC range since each copy's reset (n, p).
        self.clipped = acq.clipped

        # ---- per-copy state
        self._data = [mujoco.MjData(model) for _ in range(0 if self.use_rollout else n)]
        self._nthread = 0  # rollout threads (none on the loop path)
        nstep = r * self.substeps + 1
        if self.use_rollout:
            if nthread is None:
                # Below ROLLOUT_MIN_COPIES: no pool, the copies run in the caller's thread.
                nthread = min(n, os.cpu_count() or 1) if n >= ROLLOUT_MIN_COPIES else 0
            self._nthread = max(0, int(nthread))
            self._rollout = mujoco.rollout.Rollout(nthread=self._nthread)
            self._rollout_data = [mujoco.MjData(model) for _ in range(max(1, self._nthread))]
            self._models = [model] * n
            self._state = np.empty((n, self.nstate))
            self._ctrl_buf = np.zeros((n, nstep, model.nu))
            self._state_out = np.empty((n, nstep, self.nstate))
            self._sens_out = np.empty((n, nstep, model.nsensordata))
        # The lead path (one physics step per converter sample, compiled kernels): each
        # rollout runs R steps, the period's steps 1 .. R - 1 and the next period's step
        # 0, whose ctrl (this period's last converter sample) is known: R forward passes
        # and integrations per period, as mj_step(nstep=R) (the R S + 1 steps above
        # repeat the forward pass at t_{k+1}). See simulate().
        runs = all(
            isinstance(as_slice(cols), slice)
            for cols in (plant._acc_cols, np.sort(plant._truth_cols))
        )
        self._lead = compiled and self.use_rollout and self.substeps == 1 and r >= 2 and runs
        self._lead_out: tuple | None = None  # finish_period's outputs for read()
        if self._lead:
            nstep = r
            self._ctrl_buf = np.zeros((n, r, model.nu))
            self._state_out = np.empty((n, r, self.nstate))
            self._sens_out = np.empty((n, r, model.nsensordata))
            # What a reset copy's first rollout starts from: the state after the first
            # physics step from the equilibrium under zero ctrl (the step every copy's
            # first period begins with), and the sensors it read at the equilibrium.
            d = mujoco.MjData(model)
            mujoco.mj_setState(model, d, self._x0, _STATE_SPEC)
            d.ctrl[:] = 0.0
            mujoco.mj_step(model, d)
            self._sens_x0 = d.sensordata.copy()
            self._x1 = np.empty(self.nstate)
            mujoco.mj_getState(model, d, self._x1, _STATE_SPEC)
        self._nstep = nstep
        self._w_prev = np.zeros((n, model.nu))
        # step_arrays' path (see there): the lead path with the fused chain on both sides.
        self._lean = self._lead and self._reconstruction._fused and acq._fused
        self._w = np.zeros((n, r, model.nu))  # converter samples of the period (lean path)
        self._w2d = self._w.reshape(n * r, model.nu)  # a view
        cols = plant._force_cols
        self._force_cols = np.ascontiguousarray(cols if self._lean else cols[:0])
        self._sub = np.empty((n * r, self._force_cols.size))
        self._force_js = plant._force_js_used
        self._force_jc = plant._force_jc
        self._force_offset = np.asarray(plant._force_offset, dtype=float)
        self._acc_index = np.ascontiguousarray(plant._acc_index)
        self._forces = np.empty((n * r, 3))
        self._coupling = np.empty((n * r, 3))
        self._x = np.empty((n, r, 3 + self._acc_index.size))
        # Raw sensors of the period before's last converter sample (row 0), then this
        # period's (rows 1..R). With one physics step per converter sample, row i is what
        # sensordata holds after the integration of step kR + i (the integrators leave it
        # alone), so the triads' and the truth's step readings are rows 0..R-1: gathered
        # once per period instead of per step.
        self._sens_ext = np.empty((n, r + 1, model.nsensordata))
        self._sensed = self._sens_ext[:, 1:]
        self._fast_loop = not self.use_rollout and self.substeps == 1 and not self.trace
        self._acc_cols = plant._acc_cols.copy()
        self._acc_sel = as_slice(self._acc_cols)
        # Triad sensors of the physics step before each converter sample.
        self._acc_prev = np.empty((n, r, self._acc_cols.size))
        # The truth columns in sensordata order (columns are independent): a slice where
        # they are one run, read as a view.
        self._truth_cols = np.sort(plant._truth_cols)
        self._truth_sel = as_slice(self._truth_cols)
        # Ground-truth sensors of every physics step of the period, the equilibrium's,
        # and Q of the period before (see cvip_sim.sim.truth.truth_moments).
        self._truth_steps = np.empty((n, r * self.substeps, self._truth_cols.size))
        self._truth_rest = sensor_eq[self._truth_cols].copy()
        self._truth_q = np.zeros((n, self._truth_cols.size))
        self._sim_time = np.empty(n)
        #: Control samples since each copy's reset.
        self.k = np.zeros(n, dtype=np.int64)
        self.qpos = np.empty((n, model.nq))
        self.qvel = np.empty((n, model.nv))
        #: Per converter sample of the last period (``trace=True``): qpos and MuJoCo clock.
        self.qpos_trace = np.empty((n, r, model.nq)) if self.trace else None
        self.time_trace = np.empty((n, r)) if self.trace else None
        if self._lead:
            # finish_period's arguments before and after w (the buffers are updated in
            # place, never rebound).
            acc, tc = self._acc_sel, self._truth_sel
            self._finish_args = (
                self._state_out, self._state, self.qpos, self.qvel, self._sim_time, self.k,
                self.control_rate, self.qpos_eq, self.max_excursion,
            )  # fmt: skip
            self._finish_args2 = (
                self._w_prev, self._truth_index, self.stack_length_eq, self._sens_ext,
                self._sens_out, acc.start, acc.stop, tc.start, tc.stop, self._truth_rest,
                self._truth_q,
            )  # fmt: skip
        # The whole period after the rollout in one compiled call where the kernels' BLAS
        # gives numpy's products (chain_kernels.dot_matches on these shapes).
        self._one_call = self._lean and chain_kernels.dot_matches(
            ((n * r, self._force_cols.size), self._force_js), ((n * r, model.nu), self._force_jc)
        )
        if self._one_call:
            # Its outputs are buffers (views made once), overwritten by the next call.
            truth = np.empty((n, self._truth_index.size))
            peak, diverged = np.empty((n, model.nu)), np.zeros(n, dtype=bool)
            y = np.empty((n, self.p))
            self._outputs = (y, truth[:, :6], truth[:, 6:12], truth[:, 12:], peak, diverged)
            self._one_call_args = (
                *self._finish_args, self._w, *self._finish_args2, truth, peak, diverged,
                self._force_cols, self._sub, self._force_js, self._force_jc, self._force_offset,
                self._acc_index, self._x, *acq.kernel_args, y,
            )  # fmt: skip

    # ------------------------------------------------------------------ helpers
    def _physical(self, sensordata: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """The plant's ``_physical`` (stack forces, triads) on (m, R, .) blocks."""
        m, rows = sensordata.shape[:2]
        flat = self._physical_plant(sensordata.reshape(m * rows, -1), ctrl.reshape(m * rows, -1))
        return flat.reshape(m, rows, -1)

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
        model, acq = self.model, self._acquisition
        if not acq.rngs:
            acq.rngs = [np.random.default_rng(0) for _ in range(self.n)]
        for i, sd in zip(idx, seeds, strict=True):
            acq.rngs[i] = np.random.default_rng(sd)
            if not self.use_rollout:
                d = self._data[i]
                mujoco.mj_setState(model, d, self._x0, _STATE_SPEC)
                d.ctrl[:] = 0.0
                mujoco.mj_forward(model, d)
                self._sens_ext[i, 0] = d.sensordata
        if self._lead:
            self._state[idx] = self._x1
            self._sens_ext[idx, 0] = self._sens_x0
        elif self.use_rollout:
            self._state[idx] = self._x0
        self._lead_out = None  # a period simulated but not read is gone
        self._reconstruction.reset(idx)
        self._w_prev[idx] = 0.0
        acq.reset(idx)
        self._truth_q[idx] = 0.0  # at rest before t_0
        self.k[idx] = 0
        self.qpos[idx] = self.qpos_eq
        self.qvel[idx] = self._qvel0
        # y_0: the reading of the equilibrium under zero ctrl, as Plant.reset reads it.
        m = idx.size
        x = np.repeat(self._physical_eq[None, None], m, axis=0)
        y = acq.process(x, idx if index is not None else slice(None))
        sens = np.repeat(self._sensor_eq[None], m, axis=0)
        return self._result(sens, np.zeros((m, model.nu)), np.zeros(m, dtype=bool), y)

    def reconstruct(self, u: np.ndarray) -> np.ndarray:
        """DA side of one control period: ``u_k`` (n, 6) -> ``w[kR .. kR + R - 1]`` (n, R, 6).

        Advances the reconstruction filter's state; :meth:`simulate` then :meth:`read`
        finish the period (:meth:`step` does all three).
        """
        return self._reconstruction.process(u)

    def command(self, w: np.ndarray) -> np.ndarray:
        """What the DA converter writes over the period: ``[w_prev, w[:-1]]`` (n, R, 6)."""
        return np.concatenate([self._w_prev[:, None], w[:, :-1]], axis=1)

    def _roll(self, ctrl: np.ndarray) -> None:
        """One rollout call over the period into the preallocated state/sensor buffers."""
        # Buffers are allocated with the exact shapes at set-up: skip the wrapper's
        # argument checks (their numpy calls cost more than the physics of a copy).
        self._rollout.rollout(
            self._models,
            self._rollout_data,
            self._state,
            ctrl,
            skip_checks=True,
            nstep=self._nstep,
            control_spec=_CTRL_SPEC,
            state=self._state_out,
            sensordata=self._sens_out,
        )

    def _finish(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The lead path's bookkeeping after the period's rollout (fresh truth, peak,
        diverged; the stack-force columns gathered into ``_sub``)."""
        n = self.n
        truth = np.empty((n, self._truth_index.size))
        peak = np.empty((n, self.model.nu))
        diverged = np.empty(n, dtype=bool)
        chain_kernels.finish_period(
            *self._finish_args, w, *self._finish_args2, truth, peak, diverged,
            self._force_cols, self._sub,
        )  # fmt: skip
        return truth, peak, diverged

    def step_arrays(self, u: np.ndarray) -> tuple[np.ndarray, ...]:
        """:meth:`step` as the tuple ``(y, poi_acc, cold_plate_acc, stroke, ctrl_peak,
        diverged)`` of :class:`StepResult`'s fields, for the envs' hot path.

        The arrays may be buffers that the next call overwrites (copy what you keep).
        With the compiled kernels and one physics step per converter sample, a period is
        three compiled calls: the reconstruction, the rollout, and the bookkeeping, the
        stack-force products and the AD side in one (:func:`chain_kernels.finish_acquire`;
        where the kernels' BLAS differs from numpy's, the products stay in numpy between
        two calls); otherwise :meth:`step`. The same bits either way.
        """
        if not self._lean:
            res = self.step(u)
            return res.y, res.poi_acc, res.cold_plate_acc, res.stroke, res.ctrl_peak, res.diverged
        w = self._w
        self._reconstruction.process_into(u, w)
        self._roll(w)
        if self._one_call:
            self._acquisition.reserve_noise(self.decimation)
            chain_kernels.finish_acquire(*self._one_call_args)
            return self._outputs
        truth, peak, diverged = self._finish(w)
        # The plant's _physical: the two products as it forms them (BLAS, so in numpy),
        # the sums and the triad columns in the AD side's kernel.
        np.matmul(self._sub, self._force_js, out=self._forces)
        np.matmul(self._w2d, self._force_jc, out=self._coupling)
        y = self._acquisition.process_physical(
            self._sens_ext, self._forces, self._coupling, self._force_offset, self._acc_index,
            self._x,
        )  # fmt: skip
        return y, truth[:, :6], truth[:, 6:12], truth[:, 12:], peak, diverged

    def simulate(self, w: np.ndarray) -> None:
        """Physics of one control period under the converter samples ``w`` (n, R, 6)."""
        model, r, s = self.model, self.decimation, self.substeps
        sensed = self._sensed
        if self._lead:
            # The state is one physics step ahead: at converter sample kR + 1, the first
            # step of this period (under w[kR - 1]) done by the last call. Rollout step j
            # runs under w[j]: steps 1 .. R - 1 of this period, then step 0 of the next.
            ctrl = w
            if not (w.flags.c_contiguous and w.dtype == np.float64):
                ctrl = self._ctrl_buf
                ctrl[:] = w
            self._roll(ctrl)
            # State, sensors of the period, truth, ctrl peak and divergence in one call
            # (chain_kernels.finish_period); read() takes the last three.
            self._lead_out = self._finish(w)
            return
        if self.use_rollout:
            ctrl = self._ctrl_buf
            if s == 1:
                ctrl[:, 0] = self._w_prev
                ctrl[:, 1:] = w
            else:
                ctrl[:, :s] = self._w_prev[:, None]
                ctrl[:, s:-1] = np.repeat(w[:, :-1], s, axis=1)
                ctrl[:, -1] = w[:, -1]
            self._roll(ctrl)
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
            moments = loop_period_fast(self, w)
        else:
            loop_period(self, w)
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
        if self._lead_out is not None and ctrl_peak is None:
            truth, peak, diverged = self._lead_out  # fresh arrays of finish_period
            self._lead_out = None
            y = self._acquisition.process(self._physical(sensed, w), slice(None))
            return StepResult(
                y=y,
                poi_acc=truth[:, :6],
                cold_plate_acc=truth[:, 6:12],
                stroke=truth[:, 12:],
                ctrl_peak=peak,
                diverged=diverged,
                sensordata=last,
            )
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
        y = self._acquisition.process(self._physical(sensed, w), slice(None))
        peak = np.abs(w).max(axis=1) if ctrl_peak is None else ctrl_peak
        return self._result(last, peak, diverged, y)

    def step(self, u: np.ndarray) -> StepResult:
        """Apply ``u_k`` (n, 6) to every copy over one control period; read ``y_{k+1}``.

        ``u`` must be finite and inside the actuator ranges divided by :attr:`recon_gain`
        (then the reconstructed command cannot leave the range); the caller checks, this
        hot path does not (:meth:`Plant.step` does).
        """
        if self._lean:
            fresh = [a.copy() for a in self.step_arrays(u)]
            return StepResult(*fresh, self._sensed[:, -1])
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
