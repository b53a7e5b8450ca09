"""Simulated runs in a recording: ground truth split by unit, and the replayed motion.

:func:`log_truth_split` puts a run's 6-DOF ground-truth accelerations into the
``acceleration`` (m/s^2) and ``angular_acceleration`` (rad/s^2) series groups with each
channel's mean over the run removed (the +9.81 m/s^2 of gravity on ``a_z``, the static
offsets), so translational and rotational quantities never share an axis.

:func:`log_loop_runs` records the closed-loop runs of the demo one after another: their
animated motion (:func:`cvip_sim.viz.rerun_motion.log_motion`, replayed from the applied
inputs), the actuator commands and the split ground truth of the POI.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from cvip_sim.viz.rerun_motion import DEFAULT_DECIMATION, log_motion, loop_qpos

if TYPE_CHECKING:
    from cvip_sim.viz.recorder import Recorder

__all__ = ["UNIT_GROUPS", "log_loop_runs", "log_truth_split"]

#: Series group of each ground-truth unit.
UNIT_GROUPS: dict[str, str] = {"m/s^2": "acceleration", "rad/s^2": "angular_acceleration"}


def log_truth_split(
    recorder: Recorder,
    times: np.ndarray,
    values: np.ndarray,
    names: Sequence[str],
    units: Sequence[str],
    *,
    label: str,
) -> dict[str, np.ndarray]:
    """Log ground-truth accelerations split by unit, each channel's mean removed.

    Parameters
    ----------
    recorder : Recorder
    times : array_like, shape (T,)
    values : array_like, shape (T, n)
        E.g. ``[alpha_x, alpha_y, alpha_z, a_x, a_y, a_z]`` (rad/s^2, m/s^2).
    names, units : sequence of str, length n
        Units must be keys of :data:`UNIT_GROUPS`.
    label : str
        Body (``"poi"``, ``"pedestal"``): the entity under each group.

    Returns
    -------
    dict of str to ndarray
        The mean removed per group, in the order of that group's columns.

    Raises
    ------
    ValueError
        On a unit not in :data:`UNIT_GROUPS` or a shape that does not match ``names``.
    """
    v = np.asarray(values, dtype=float)
    names, units = tuple(names), tuple(units)
    if v.ndim != 2 or v.shape[1] != len(names) or len(units) != len(names):
        raise ValueError(f"values must have one column per name {names}, got shape {v.shape}")
    bad = sorted(set(units) - set(UNIT_GROUPS))
    if bad:
        raise ValueError(f"units must be among {sorted(UNIT_GROUPS)}, got {bad}")
    removed = {}
    for unit, group in UNIT_GROUPS.items():
        cols = [i for i, u in enumerate(units) if u == unit]
        if not cols:
            continue
        block = v[:, cols]
        mean = block.mean(axis=0)
        recorder.log_series(
            group,
            times,
            block - mean,
            [f"{names[i]} - mean" for i in cols],
            [unit] * len(cols),
            label=label,
        )
        removed[group] = mean
    return removed


def log_loop_runs(
    recorder: Recorder,
    runs: Mapping[str, object],
    *,
    t0: float,
    gap: float = 1.0,
    decimation: int = DEFAULT_DECIMATION,
    plant: object = None,
) -> float:
    """Log closed-loop runs one after another from ``t0``: motion, commands, POI truth.

    Parameters
    ----------
    recorder : Recorder
        With the model logged.
    runs : mapping of str to LoopRecord
        Run ``k`` (in mapping order) starts at ``t0 + k (duration + gap)``; its POI
        truth goes to the entities ``poi_<key>`` of the unit groups.
    t0, gap : float
        Seconds.
    decimation : int
        Samples per drawn pose.
    plant : cvip_sim.sim.plant.Plant, optional
        The plant of the runs (default: the tightened table, as the demo's).

    Returns
    -------
    float
        The time after the last run, s.
    """
    start = float(t0)
    # No roving sensor in the closed loop: the campaign's highlighted mount goes dark.
    recorder.log_active_site([start], [None])
    for key, rec in runs.items():
        plant, qpos = loop_qpos(rec.u, plant)
        t = start + np.asarray(rec.time) - rec.time[0]
        log_motion(
            recorder,
            plant,
            t,
            qpos,
            u=rec.u,
            input_names=rec.input_names,
            input_units=rec.input_units,
            decimation=decimation,
        )
        log_truth_split(
            recorder, t, rec.poi_acc, rec.truth_names, rec.truth_units, label=f"poi_{key.lower()}"
        )
        start = float(t[-1]) + 1.0 / rec.sample_rate + gap
    return start
