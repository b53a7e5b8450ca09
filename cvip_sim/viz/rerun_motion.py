"""Animated 3-D motion of simulated runs in a rerun recording.

Neither a campaign experiment (:class:`~cvip_sim.experiments.campaign.ExperimentResult`)
nor a closed-loop run (:class:`~cvip_sim.control.closed_loop.LoopRecord`) keeps the
plant's generalised coordinates, so the motion is replayed here: the recorded inputs
``u`` are run open loop through a plant built like the one that produced the record
(:meth:`cvip_sim.sim.plant.Plant.run`). The physics does not depend on the sensor noise
and a closed loop acts on the plant only through the applied ``u``, so the replayed
``qpos`` is the run's own (checked in ``tests/test_recording_motion.py`` against the
record's ground-truth accelerations). The cost is a second simulation of the run
(about 0.18 s CPU per simulated second).

Every ``decimation``-th sample is drawn (:data:`DEFAULT_DECIMATION`: 100 poses per
second at the 1 kHz control rate, about 330 bytes per pose of the 5-body model), magnified
about the plant's loaded equilibrium by the recorder's magnification, with the
actuators' commands as arrows at their attachment points (``world/bodies/<body>/
actuators/<name>``, length proportional to the command, one scale per unit).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import rerun as rr

from cvip_sim.viz import layout
from cvip_sim.viz.rerun_signals import time_column

if TYPE_CHECKING:
    from cvip_sim.experiments.spec import CampaignSpec
    from cvip_sim.sim.plant import Plant
    from cvip_sim.viz.recorder import Recorder

__all__ = [
    "ARROW_LENGTH",
    "DEFAULT_DECIMATION",
    "actuator_anchors",
    "body_poses",
    "check_decimation",
    "experiment_qpos",
    "log_motion",
    "loop_qpos",
]

#: Samples per drawn pose by default: 100 poses/s at 1 kHz keeps 60 s of motion (poses
#: and actuator arrows of the 5-body model) at 2.0 MB of ``.rrd`` (every sample: 19 MB,
#: measured with rerun-sdk 0.47) and still shows the 16 and 30 Hz passive modes at 3-6
#: poses per period.
DEFAULT_DECIMATION = 10

#: Length in metres of the arrow of the largest command of a unit over the logged block.
ARROW_LENGTH = 0.06

_ARROW_RGBA = {"A": (255, 140, 0, 255), "V": (0, 170, 255, 255)}


def check_decimation(decimation: object) -> int:
    """``decimation`` as an int >= 1, else ``ValueError`` naming it."""
    if isinstance(decimation, bool) or not isinstance(decimation, int | np.integer):
        raise ValueError(f"decimation must be an int >= 1, got {decimation!r}")
    if decimation < 1:
        raise ValueError(f"decimation must be an int >= 1, got {decimation!r}")
    return int(decimation)


def body_poses(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses of every body for each row of ``qpos`` (MuJoCo forward kinematics).

    Parameters
    ----------
    model : mujoco.MjModel
    qpos : array_like, shape (T, nq)

    Returns
    -------
    xpos : ndarray, shape (T, nbody, 3)
    xquat : ndarray, shape (T, nbody, 4)
        Scalar-first, as ``data.xquat``.
    """
    q = np.asarray(qpos, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise ValueError(f"qpos must have shape (T, {model.nq}), got {q.shape}")
    data = mujoco.MjData(model)
    xpos = np.empty((q.shape[0], model.nbody, 3))
    xquat = np.empty((q.shape[0], model.nbody, 4))
    for k, row in enumerate(q):
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        xpos[k] = data.xpos
        xquat[k] = data.xquat
    return xpos, xquat


def actuator_anchors(model: mujoco.MjModel) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
    """Where each actuator acts: ``{name: (body, point, direction)}`` in the body frame.

    A site actuator (the voice coils) acts at its site along its gear direction; a
    tendon actuator (the piezo stacks) at the midpoint of its first two wrap sites, along
    the line between them, on the first site's body.
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    out = {}
    for a in range(model.nu):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        kind, target = int(model.actuator_trntype[a]), int(model.actuator_trnid[a, 0])
        if kind == mujoco.mjtTrn.mjTRN_SITE:
            sites = [target]
        elif kind == mujoco.mjtTrn.mjTRN_TENDON:
            adr, num = model.tendon_adr[target], model.tendon_num[target]
            sites = [
                int(model.wrap_objid[i])
                for i in range(adr, adr + num)
                if model.wrap_type[i] == mujoco.mjtWrap.mjWRAP_SITE
            ][:2]
        else:
            continue
        if not sites:
            continue
        body = int(model.site_bodyid[sites[0]])
        p0 = np.array(model.site_pos[sites[0]])
        if len(sites) == 2:
            # The line between the two sites at rest, in the first site's body frame.
            rot = data.xmat[body].reshape(3, 3)
            axis = rot.T @ (data.site_xpos[sites[1]] - data.site_xpos[sites[0]])
            point = p0 + 0.5 * axis
        else:
            # A site actuator pushes along gear[:3] of the site frame.
            mat = np.empty(9)
            mujoco.mju_quat2Mat(mat, model.site_quat[sites[0]])
            axis, point = mat.reshape(3, 3) @ model.actuator_gear[a, :3], p0
        norm = np.linalg.norm(axis)
        direction = axis / norm if norm > 0 else np.array([0.0, 0.0, 1.0])
        bname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
        out[name] = (bname, point, direction)
    return out


def experiment_qpos(
    spec: CampaignSpec, position: int, phase: str, params: object = None
) -> tuple[Plant, np.ndarray]:
    """Replay experiment ``(position, phase)`` of ``spec``: its plant and the ``qpos`` of
    the recorded samples (the settling samples dropped, as the experiment drops them)."""
    from cvip_sim.experiments.campaign import chain_config
    from cvip_sim.sim.plant import Plant

    plant = Plant(
        params,
        table=spec.table,
        roving_position=position,
        roving_mass=spec.roving_mass,
        chain=chain_config(spec),
    )
    record = plant.run(spec.input_record(phase, position), seed=0)
    return plant, np.asarray(record.qpos[spec.n_settle :])


def loop_qpos(u: np.ndarray, plant: Plant | None = None) -> tuple[Plant, np.ndarray]:
    """Replay a closed-loop run from its applied inputs ``u`` (shape (N, 6)) on
    ``plant`` (default: the tightened table of ``cvip-sim closed-loop`` and the demo)."""
    from cvip_sim.sim.plant import Plant

    plant = Plant(table="tightened") if plant is None else plant
    return plant, np.asarray(plant.run(np.asarray(u, dtype=float), seed=0).qpos)


def log_motion(
    recorder: Recorder,
    plant: Plant,
    times: np.ndarray,
    qpos: np.ndarray,
    *,
    u: np.ndarray | None = None,
    input_names: Sequence[str] = (),
    input_units: Sequence[str] = (),
    decimation: int = DEFAULT_DECIMATION,
) -> np.ndarray:
    """Log every ``decimation``-th pose of a run, and its actuator commands as arrows.

    Parameters
    ----------
    recorder : Recorder
        With :meth:`~cvip_sim.viz.recorder.Recorder.log_model` called on a model with the
        plant's bodies.
    plant : cvip_sim.sim.plant.Plant
        The plant of the run: its model gives the kinematics, its loaded equilibrium the
        rest pose the motion is magnified about.
    times : array_like, shape (N,)
        Recording times of the samples, s.
    qpos : array_like, shape (N, nq)
    u : array_like, shape (N, m), optional
        Actuator commands, columns ``input_names`` (actuators of the model).
    input_names, input_units : sequence of str
    decimation : int
        Draw every ``decimation``-th sample (>= 1).

    Returns
    -------
    ndarray
        The times of the poses drawn.
    """
    d = check_decimation(decimation)
    t = np.asarray(times, dtype=float)
    q = np.asarray(qpos, dtype=float)
    if q.shape[0] != t.size:
        raise ValueError(f"qpos must have {t.size} rows (one per time), got {q.shape}")
    model = plant.model
    # The plant may have bodies the logged model lacks (the roving sensor's mass):
    # the poses of the logged bodies are picked by name.
    ids = []
    for name in recorder.body_names:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise ValueError(f"body {name!r} of the logged model is not in the plant's model")
        ids.append(bid)
    xpos, xquat = body_poses(model, q[::d])
    rest_pos, rest_quat = body_poses(model, plant.equilibrium_qpos[None])
    recorder.log_trajectory(
        t[::d], xpos[:, ids], xquat[:, ids], rest=(rest_pos[0, ids], rest_quat[0, ids])
    )
    if u is not None:
        _send_commands(
            recorder.stream, model, t[::d], np.asarray(u)[::d], input_names, input_units
        )
    return t[::d]


def _send_commands(
    stream: rr.RecordingStream,
    model: mujoco.MjModel,
    t: np.ndarray,
    u: np.ndarray,
    names: Sequence[str],
    units: Sequence[str],
) -> None:
    anchors = actuator_anchors(model)
    names, units = tuple(names), tuple(units)
    if u.ndim != 2 or u.shape[1] != len(names) or len(units) != len(names):
        raise ValueError(f"u must have one column per input name {names}, got {u.shape}")
    # One arrow scale per unit, so the three voice coils (A) compare with each other.
    scale = {}
    for unit in set(units):
        cols = [i for i, un in enumerate(units) if un == unit]
        peak = float(np.max(np.abs(u[:, cols]))) if u.size else 0.0
        scale[unit] = ARROW_LENGTH / peak if peak > 0 else 0.0
    index = [time_column(t)]
    for i, name in enumerate(names):
        if name not in anchors:
            continue
        body, point, direction = anchors[name]
        path = f"{layout.body_path(body)}/actuators/{rr.escape_entity_path_part(name)}"
        stream.log(
            path,
            rr.Arrows3D.from_fields(
                origins=[point],
                colors=[_ARROW_RGBA.get(units[i], (200, 200, 200, 255))],
                labels=[f"{name} [{units[i]}]"],
            ),
            static=True,
        )
        vectors = (scale[units[i]] * u[:, i])[:, None] * direction
        stream.send_columns(path, indexes=index, columns=rr.Arrows3D.columns(vectors=vectors))
