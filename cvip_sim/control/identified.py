"""The design plant from an identified roving model: piezo sensors and 6-DOF motion (2-2-8).

A roving campaign identifies one model of every virtual sensor (:func:`ident.identify_roving`):
the reference pool (piezo sensors, the fixed triad at mount 1) and one triad per roving
position, in mount frames. The controller designs (:func:`cvip_sim.control.design.
design_controller`) need what the linearisation gives instead
(:func:`cvip_sim.control.design.linear_outputs`): the piezo sensors and the 6-DOF
accelerations of the pedestal bottom (the cold-plate point) and of the POI. The rigid-body
relation of thesis Eq. 2-91 / 2-102 is a static gain from the triads of one grid to those,
so the design plant is the identified model with its triad outputs replaced by
``T_table C_table`` and ``T_payload C_payload`` (:func:`identified_plant`).
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np

from cvip_sim.control.reduction import drop_slow_modes
from cvip_sim.control.statespace import matrices
from ident.rigid_body import MountFrames, rigid_body_gain
from ident.roving import RovingModel

__all__ = [
    "MIN_MODE_HZ",
    "PAYLOAD_CENTRE",
    "TABLE_CENTRE",
    "grid_gain",
    "identified_plant",
    "platform_points",
    "triad_outputs",
]

#: Centre mounts of the two grids (thesis Figure 2-7): the table's holds the reference triad.
TABLE_CENTRE = 1
PAYLOAD_CENTRE = 8
_TABLE = range(1, 8)
_PAYLOAD = range(8, 15)
# A target point counts as on the grid's centre axis within this fraction of the grid size.
_AXIS_RTOL = 1e-6
#: Slowest mode the design plant keeps, Hz (:func:`identified_plant`). The slowest
#: dynamics of the CVIP are the charge amplifiers' 0.1 Hz high-pass; a 12 s record
#: resolves 0.083 Hz. Slower identified modes are drift that the data cannot place.
MIN_MODE_HZ = 0.05


def triad_outputs(model: RovingModel, position: int) -> list[str]:
    """Names of the model outputs that hold the triad at mount ``position`` (x, y, z).

    The reference triad is ``acc_<position>_x/y/z`` among the reference outputs; a roving
    position is ``pos<position>_<channel>`` (:class:`ident.roving.RovingModel`).

    Raises
    ------
    KeyError
        The model has no triad at ``position``.
    """
    labels = list(model.system.output_labels)
    if position in model.positions:
        names = [f"pos{position}_{r}" for r in model.rov_names]
    else:
        names = [f"acc_{position}_{a}" for a in "xyz"]
    if len(names) != 3 or any(nm not in labels for nm in names):
        raise KeyError(
            f"the model has no triad at mount {position} (roving positions {model.positions}, "
            f"outputs {labels[: model.l0]} ...)"
        )
    return names


def grid_gain(
    frames: MountFrames, positions: Sequence[int], centre: int, point: Sequence[float]
) -> np.ndarray:
    """Static gain from the stacked triads at ``positions`` to the 6-DOF motion of ``point``.

    Parameters
    ----------
    frames : MountFrames
        Mount frames in world coordinates, including ``centre`` and ``positions`` (e.g.
        :attr:`ident.campaign_format.CampaignMeta.geometry`).
    positions : sequence of int
        The measured mounts of one grid (three or more, not collinear).
    centre : int
        The grid's centre mount, whose frame is the reference of Eq. 2-77 (it need not
        be among ``positions``).
    point : (3,) array_like
        World position of the target point; it must lie on the centre mount's z-axis.

    Returns
    -------
    ndarray, shape (6, 3 len(positions))
        Rows ``alpha_x, alpha_y, alpha_z, a_x, a_y, a_z`` in world axes
        (:data:`ident.rigid_body.DOF_NAMES`, the order of
        :data:`cvip_sim.sim.plant.TRUTH_COMPONENTS` and thesis Eq. 2-102).

    Raises
    ------
    ValueError
        A point off the centre axis, or positions the rigid-body relation cannot use
        (:func:`ident.rigid_body.measurable_gain`).
    KeyError
        A position or the centre not in ``frames``.

    Notes
    -----
    ``T = S(h) W`` of :func:`ident.rigid_body.rigid_body_gain` with the frames expressed
    in the centre mount's frame (``p' = R_c^T (p - p_c)``) and ``h`` the point's height
    there, then rotated to world axes by ``R_c`` (linear and angular parts alike). The
    quadratic angular-velocity terms are dropped as in the thesis (zero in a linear
    model).
    """
    local = frames.relative_to(centre).select(list(positions))
    rc = frames.rotations[frames.index(centre)]
    offset = rc.T @ (
        np.asarray(point, dtype=float).reshape(3) - frames.origins[frames.index(centre)]
    )
    size = max(float(np.max(np.abs(local.origins[:, :2]))), np.finfo(float).tiny)
    if np.any(np.abs(offset[:2]) > _AXIS_RTOL * size):
        raise ValueError(
            f"point {list(point)} is not on the z-axis of mount {centre} (offset "
            f"{offset[:2].tolist()} m): the height relation of Eq. 2-93 needs it there"
        )
    t = rigid_body_gain(local, float(offset[2]))  # rows: DOF_NAMES, centre-mount axes
    rot = np.zeros((6, 6))
    rot[:3, :3] = rc
    rot[3:, 3:] = rc
    return rot @ t


def _grid_positions(model: RovingModel, grid: range, centre: int) -> list[int]:
    have = [p for p in model.positions if p in grid]
    labels = list(model.system.output_labels)
    if centre not in have and all(f"acc_{centre}_{a}" in labels for a in "xyz"):
        have.insert(0, centre)
    return have


def platform_points(params=None) -> dict[str, np.ndarray]:
    """World positions of the pedestal-bottom (cold-plate) point and of the POI.

    From :attr:`cvip_sim.sim.params.PlatformParams.heights` (both on the platform axis), the
    same numbers the model's ``cold_plate`` and ``poi`` sites are built from.
    """
    from cvip_sim.sim.params import PlatformParams

    h = (PlatformParams() if params is None else params).heights
    return {
        "cold_plate": np.array([0.0, 0.0, h["pedestal_bottom"]]),
        "poi": np.array([0.0, 0.0, h["poi"]]),
    }


def identified_plant(
    model: RovingModel,
    frames: MountFrames,
    *,
    cold_plate: Sequence[float],
    poi: Sequence[float],
    table_positions: Sequence[int] | None = None,
    payload_positions: Sequence[int] | None = None,
    min_mode_hz: float | None = MIN_MODE_HZ,
    name: str = "identified",
) -> control.StateSpace:
    """The identified model with the ports of ``closed_loop.linear_outputs()`` (the design's).

    Parameters
    ----------
    model : ident.roving.RovingModel
        Identified from a campaign with all six actuators excited (phase ``"all"``),
        inputs named ``vc_1..3, pz_1..3``, reference outputs including ``piezo_1..3`` and
        the centre triad ``acc_1_x/y/z``, and roving positions covering three
        non-collinear mounts of each grid.
    frames : MountFrames
        World mount frames (:attr:`ident.campaign_format.CampaignMeta.geometry`).
    cold_plate, poi : (3,) array_like
        World positions of the two target points (:func:`platform_points`).
    table_positions, payload_positions : sequence of int, optional
        The triads each grid's relation uses (default every one the model has: mount 1
        and the roving positions 2..7; the roving positions 8..14).
    min_mode_hz : float or None
        Modes of the identified model slower than this are removed, DC gain and all
        (:func:`cvip_sim.control.reduction.drop_slow_modes`; Notes); ``None`` keeps
        every mode.
    name : str
        Name of the returned system.

    Returns
    -------
    control.StateSpace
        The states of ``model.system`` less the dropped modes, its inputs and sampling
        time; outputs
        ``piezo_1..3``, ``cold_plate_<c>`` and ``poi_<c>`` for ``c`` in
        :data:`cvip_sim.sim.plant.TRUTH_COMPONENTS` (rad/s^2, m/s^2, world axes).

    Raises
    ------
    KeyError
        A missing input, piezo output or triad.
    ValueError
        Too few or collinear triads in a grid, a target point off its grid's axis.

    Notes
    -----
    The output equation of the identified model is ``y = C x + D u``; the rigid-body
    relation is static, so the new rows are ``T_g C_g`` and ``T_g D_g`` for each grid
    ``g``, with ``C_g, D_g`` the rows of its stacked triads and ``T_g``
    :func:`grid_gain` (thesis Eq. 2-102, the table grid for the pedestal bottom, the
    payload grid 8..14 for the POI).

    Records shorter than a mode's time constant cannot place it, and PO-MOESP then
    returns a drift mode near ``z = 1`` (Listing B.27 moves an unstable one to
    ``|z| = 1 - 1e-8``) with an arbitrary DC gain: 1.6e-3 V/V from piezo command to piezo
    sensor at 0.001 Hz in a 12 s campaign, where the CVIP has 5e-9 (the charge amplifiers
    block DC; so does every acceleration output). Such a mode dominates the peak gains
    that scale the Wiener designs' regularisers, and the filter designed on it came out
    doing nothing (0.02 dB against 8.8 dB) for two of seven campaigns. Removing the modes
    below :data:`MIN_MODE_HZ` takes their DC gain with them, which is what the plant has.

    References
    ----------
    Thesis 2-2-8, Eqs. (2-91), (2-93), (2-102); Listing B.9.
    """
    from cvip_sim.control.ports import ACTUATOR_NAMES, SENSOR_NAMES, VOICE_COIL_NAMES
    from cvip_sim.sim.plant import TRUTH_COMPONENTS

    if not isinstance(model, RovingModel):
        raise TypeError(f"model must be an ident RovingModel, got {type(model).__name__}")
    sys_ = model.system
    ins, outs = list(sys_.input_labels), list(sys_.output_labels)
    missing = [nm for nm in (*VOICE_COIL_NAMES, *ACTUATOR_NAMES) if nm not in ins]
    if missing:
        raise KeyError(
            f"the model has no inputs {missing} (inputs {ins}): identify it from "
            "an experiment that excites every actuator (phase 'all')"
        )
    missing = [nm for nm in SENSOR_NAMES if nm not in outs]
    if missing:
        raise KeyError(f"the model has no piezo outputs {missing} (outputs {outs[: model.l0]})")
    c, d = np.asarray(sys_.C, dtype=float), np.asarray(sys_.D, dtype=float)
    rows_c, rows_d, names = [], [], []
    for nm in SENSOR_NAMES:
        rows_c.append(c[[outs.index(nm)]])
        rows_d.append(d[[outs.index(nm)]])
    names += list(SENSOR_NAMES)
    grids = (
        ("cold_plate", _TABLE, TABLE_CENTRE, table_positions, cold_plate),
        ("poi", _PAYLOAD, PAYLOAD_CENTRE, payload_positions, poi),
    )
    for body, grid, centre, chosen, point in grids:
        positions = _grid_positions(model, grid, centre) if chosen is None else list(chosen)
        bad = [p for p in positions if p not in grid]
        if bad:
            raise ValueError(f"{body}: mounts {bad} are not on its grid {list(grid)}")
        if len(positions) < 3:
            raise ValueError(
                f"{body}: the model has triads at mounts {positions} of the grid "
                f"{grid.start}..{grid.stop - 1}; the rigid-body relation needs three "
                "non-collinear ones"
            )
        idx = [outs.index(nm) for p in positions for nm in triad_outputs(model, p)]
        gain = grid_gain(frames, positions, centre, point)
        rows_c.append(gain @ c[idx])
        rows_d.append(gain @ d[idx])
        names += [f"{body}_{comp}" for comp in TRUTH_COMPONENTS]
    plant = control.ss(
        sys_.A,
        sys_.B,
        np.vstack(rows_c),
        np.vstack(rows_d),
        sys_.dt,
        inputs=ins,
        outputs=names,
        name=name,
    )
    if min_mode_hz is None:
        return plant
    kept = drop_slow_modes(plant, min_mode_hz)
    A, B, C, D = matrices(kept)
    return control.ss(A, B, C, D, sys_.dt, inputs=ins, outputs=names, name=name)
