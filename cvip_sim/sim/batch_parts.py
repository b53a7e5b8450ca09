"""Parts of :class:`cvip_sim.sim.batch.PlantBatch`: its step result, the integrator call,
column runs as slices (kept apart so that the batch module stays short)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import mujoco
import numpy as np

__all__ = ["StepResult", "as_slice", "integrator"]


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
