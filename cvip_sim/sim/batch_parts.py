"""Parts of :class:`cvip_sim.sim.batch.PlantBatch`: its step result, the integrator call,
column runs as slices, the per-substep loop paths of its period (kept apart so that the
batch module stays short)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import mujoco
import numpy as np

from cvip_sim.sim.truth import truth_moments

__all__ = ["StepResult", "as_slice", "integrator", "loop_period", "loop_period_fast"]


def as_slice(index: np.ndarray) -> slice | np.ndarray:
    """A run of consecutive column indices as a slice (a view, no gather), else itself."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


@dataclass(frozen=True)
class StepResult:
    """Outputs of :meth:`cvip_sim.sim.batch.PlantBatch.step` (and ``reset``) for every copy.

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


def integrator(model: mujoco.MjModel):
    """The second half of ``mj_step`` for the model's integrator (after ``mj_forward``)."""
    kind = mujoco.mjtIntegrator(model.opt.integrator)
    if kind in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
        return mujoco.mj_implicit
    if kind == mujoco.mjtIntegrator.mjINT_EULER:
        return mujoco.mj_Euler
    if kind == mujoco.mjtIntegrator.mjINT_RK4:
        return partial(mujoco.mj_RungeKutta, N=4)
    raise ValueError(f"PlantBatch does not know the integrator {kind.name}")


def loop_period_fast(batch, w: np.ndarray):
    """:meth:`PlantBatch.simulate`'s loop path with one physics step per converter sample:
    ``mj_forward`` and the integrator per step, per copy; the truth's moments."""
    model, r = batch.model, batch.decimation
    fwd, integrate, ext = mujoco.mj_forward, batch._advance, batch._sens_ext
    for b, d in enumerate(batch._data):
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
        batch.qpos[b] = d.qpos
        batch.qvel[b] = d.qvel
        batch._sim_time[b] = d.time
    before = ext[:, :r]  # sensordata before each physics step of the period
    batch._acc_prev[:] = before[:, :, batch._acc_sel]
    moments = truth_moments(before[:, :, batch._truth_sel], batch._truth_rest)
    ext[:, 0] = ext[:, r]  # raw, before the averaging below
    return moments


def loop_period(batch, w: np.ndarray) -> None:
    """:meth:`PlantBatch.simulate`'s loop path in general (``S`` physics steps per converter
    sample, ``trace``): the reference, one MuJoCo call per physics step."""
    model, r, s, sensed = batch.model, batch.decimation, batch.substeps, batch._sensed
    fwd, integrate, stp = mujoco.mj_forward, batch._advance, mujoco.mj_step
    trace, acc, acc_prev = batch.trace, batch._acc_cols, batch._acc_prev
    tc = batch._truth_cols
    for b, d in enumerate(batch._data):
        # d holds the state at t_k with mj_forward done under w[kR - 1]: the first
        # half of the first physics step.
        ctrl_d, sd, sens_b, w_b = d.ctrl, d.sensordata, sensed[b], w[b]
        steps_b = batch._truth_steps[b]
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
                batch.qpos_trace[b, i] = d.qpos
                batch.time_trace[b, i] = d.time
        ctrl_d[:] = w_b[r - 1]
        fwd(model, d)
        sens_b[r - 1] = sd
        batch.qpos[b] = d.qpos
        batch.qvel[b] = d.qvel
        batch._sim_time[b] = d.time
