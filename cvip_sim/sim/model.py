"""Build the MuJoCo model of the CVIP 2 on its shaker table, and read it by name.

The MJCF in ``assets/cvip2.xml`` (with its includes) holds structure and names; every
number is set here from a :class:`cvip_sim.sim.params.PlatformParams` through ``MjSpec``.

Names in the compiled model (a contract with the plant, see ``CONTRACT_MODEL.md``):

- bodies ``table``, ``pedestal``, ``ring``, ``payload`` and, when mounted,
  ``roving_sensor``;
- sites ``mount_1`` .. ``mount_14`` (frames of thesis Eqs. 2-78/2-79, see
  :mod:`cvip_sim.sim.geometry`), ``cold_plate`` (pedestal bottom centre), ``poi``;
- actuators in this order: ``vc_1 .. vc_3`` (ctrl = coil current, A), ``pz_1 .. pz_3``
  (ctrl = piezo voltage deviation from the bias, V);
- sites ``triad_1`` .. ``triad_14``: the measuring axes of the triad at each mount, the
  mount frame turned by ``AccelerometerParams.misalignment_of(j)`` (about 1 deg);
- sensors ``acc_1`` .. ``acc_14`` (3 each, proper acceleration in the triad frame: an
  aligned upright triad at rest reads (0, 0, +9.81) m/s^2), ``cold_plate_linacc`` and
  ``poi_linacc`` (proper linear acceleration a - g of the site in WORLD axes: reads
  (0, 0, +9.81) at rest, i.e. gravity included exactly as an accelerometer would; subtract
  (0, 0, g) for the kinematic acceleration), ``cold_plate_angacc`` and ``poi_angacc``
  (angular acceleration in world axes, rad/s^2), ``stack_j_length`` and
  ``stack_j_velocity`` (tendon length and rate of stack j, used by :func:`stack_forces`).

World axes and the table frame coincide up to the table's small rotation (micro-radians in
normal operation), so the world-axis ground truth equals the thesis' Psi_st-frame quantity
(Eq. 2-102) to first order.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from cvip_sim.sim.geometry import MOUNT_POSITIONS, MountGeometry, mount_geometry, triad_rotation
from cvip_sim.sim.params import STANDARD_GRAVITY, TABLE_CONFIGS, PlatformParams
from cvip_sim.sim.resources import asset_path

__all__ = [
    "ACTUATOR_NAMES",
    "MODEL_FILE",
    "build_model",
    "build_spec",
    "equilibrium_state",
    "mount_geometry_of",
    "physics_jacobians",
    "sensor_slices",
    "stack_forces",
]

#: Main MJCF file in ``assets/``.
MODEL_FILE = "cvip2.xml"
#: Actuator names in ctrl order (contract).
ACTUATOR_NAMES: tuple[str, ...] = ("vc_1", "vc_2", "vc_3", "pz_1", "pz_2", "pz_3")

_TABLE_JOINTS = ("table_x", "table_y", "table_z", "table_rx", "table_ry", "table_rz")
_PAYLOAD_JOINTS = ("payload_x", "payload_y", "payload_z", "payload_rx", "payload_ry", "payload_rz")


def _quat_z(angle: float) -> list[float]:
    return [math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle)]


def _rot(axis: str, angle: float) -> np.ndarray:
    """Rotation matrix by ``angle`` (rad) about the world ``axis`` ("y" or "z")."""
    c, s = math.cos(angle), math.sin(angle)
    if axis == "z":
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_to_quat(rot: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, dtype=float).ravel())
    return quat


def mount_geometry_of(params: PlatformParams) -> MountGeometry:
    """The 14 mount frames (world, undeformed) of the set-up described by ``params``."""
    return mount_geometry(
        params.table.mount_radius, params.payload.mount_radius, params.heights["payload_mounts"]
    )


def _check_options(table: str, roving_position: int | None, roving_mass: float | None) -> None:
    if not isinstance(table, str) or table not in TABLE_CONFIGS:
        raise ValueError(f"table must be one of {TABLE_CONFIGS}, got {table!r}")
    if roving_position is not None:
        if isinstance(roving_position, bool) or not isinstance(roving_position, int | np.integer):
            raise TypeError(
                f"roving_position must be an int in 2..14 or None, got {roving_position!r}"
            )
        if not 2 <= roving_position <= 14:
            raise ValueError(
                f"roving_position must be in 2..14 (position 1 holds the reference sensor) "
                f"or None, got {roving_position}"
            )
    if roving_mass is not None and not (math.isfinite(roving_mass) and roving_mass >= 0):
        raise ValueError(f"roving_mass must be a finite number >= 0 or None, got {roving_mass!r}")


def _set_body(body, mass: float, inertia, ipos) -> None:
    body.mass = float(mass)
    body.inertia = [float(v) for v in inertia]
    body.ipos = [float(v) for v in ipos]
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.explicitinertial = True


def _set_joint(spec: mujoco.MjSpec, name: str, stiffness: float, damping: float, pos) -> None:
    joint = spec.joint(name)
    joint.stiffness = [float(stiffness), 0.0, 0.0]
    joint.damping = [float(damping), 0.0, 0.0]
    joint.springref = 0.0
    joint.pos = [float(v) for v in pos]


def _cylinder(spec: mujoco.MjSpec, name: str, radius: float, height: float, z: float) -> None:
    geom = spec.geom(name)
    geom.size = [float(radius), 0.5 * float(height), 0.0]
    geom.pos = [0.0, 0.0, float(z)]


def build_spec(
    params: PlatformParams | None = None,
    *,
    table: str = "tightened",
    roving_position: int | None = None,
    roving_mass: float | None = None,
) -> mujoco.MjSpec:
    """The MjSpec of the set-up with every value set from ``params`` (not compiled).

    Same arguments as :func:`build_model`; use this to edit the model further (a
    visualiser adding cameras, say) before ``spec.compile()``.
    """
    params = PlatformParams() if params is None else params
    if not isinstance(params, PlatformParams):
        raise TypeError(f"params must be a PlatformParams or None, got {type(params).__name__}")
    _check_options(table, roving_position, roving_mass)
    spec = mujoco.MjSpec.from_file(str(asset_path(MODEL_FILE)))
    p = params
    h = p.heights
    g = STANDARD_GRAVITY

    # --- simulation
    spec.option.timestep = p.simulation.timestep
    spec.option.integrator = {
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    }[p.simulation.integrator]
    spec.option.gravity = [0.0, 0.0, -g]
    spec.numeric(HOLD_CORRECTION_NUMERIC).data = [float(p.simulation.piezo_hold_correction)]

    # --- table top: body frame = sensor plane centre (mount_1), elastic centre at mid-plane
    tb = p.table
    _set_body(spec.body("table"), tb.mass, tb.inertia, [0.0, 0.0, tb.com_height])
    _cylinder(spec, "table_top", tb.radius, tb.thickness, tb.com_height)
    sc = p.scatter.draws()
    if table == "rigid":
        for name in _TABLE_JOINTS:
            spec.delete(spec.joint(name))
    else:
        susp = p.tightened if table == "tightened" else p.loose
        centre = [*sc.elastic_centre, tb.com_height]
        for name, k, c, f in zip(
            _TABLE_JOINTS, susp.stiffness, susp.damping, sc.suspension_factors, strict=True
        ):
            _set_joint(spec, name, k * f, c * f, centre)

    vc = p.voice_coils
    directions = vc.directions()
    for i, deg in enumerate(vc.angles_deg, start=1):
        a = math.radians(deg + sc.coil_angles_deg[i - 1])
        r = vc.radius + sc.coil_radii[i - 1]
        site = spec.site(f"vc_{i}")
        site.pos = [r * math.cos(a), r * math.sin(a), vc.attach_height]
        # The site's z axis is the line of action d (VoiceCoilParams.directions), turned
        # with the coil's azimuth scatter and tipped by its inclination scatter.
        d = np.asarray(directions[i - 1])
        tilt = math.atan2(math.hypot(d[0], d[1]), d[2]) + math.radians(
            sc.coil_inclinations_deg[i - 1]
        )
        phi = math.atan2(d[1], d[0]) + math.radians(sc.coil_angles_deg[i - 1])
        site.quat = _rot_to_quat(_rot("z", phi) @ _rot("y", tilt))
        act = spec.actuator(f"vc_{i}")
        act.gear = [0.0, 0.0, vc.force_constant * sc.coil_factors[i - 1], 0.0, 0.0, 0.0]
        act.ctrlrange = list(vc.current_range)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE

    geo = mount_geometry_of(p)
    for j in MOUNT_POSITIONS:
        pos, rot = geo.frame(j)
        site = spec.site(f"mount_{j}")
        body_z = 0.0 if j <= 7 else h["payload_frame"]
        local = [pos[0], pos[1], pos[2] - body_z]
        site.pos = local
        site.quat = _rot_to_quat(rot)
        # The triad's measuring axes sit slightly off its mount frame (transverse
        # sensitivity, AccelerometerParams.misalignment_deg); the mount keeps the nominal
        # frame that the rigid-body conversion uses.
        triad = spec.site(f"triad_{j}")
        triad.pos = local
        triad.quat = _rot_to_quat(rot @ triad_rotation(p.accelerometer.misalignment_of(j)))

    # --- pedestal: frame at its bottom centre = the cold-plate point
    pd = p.pedestal
    ped = spec.body("pedestal")
    ped.pos = [0.0, 0.0, h["pedestal_bottom"]]
    _set_body(ped, pd.mass, pd.inertia, [0.0, 0.0, 0.5 * pd.height])
    _cylinder(spec, "pedestal", pd.radius, pd.height, 0.5 * pd.height)
    spec.site("cold_plate").pos = [0.0, 0.0, 0.0]

    # --- ring on the passive layer: frame at the spring-plane centre
    rg, pl = p.ring, p.passive_layer
    ring = spec.body("ring")
    ring.pos = [0.0, 0.0, h["spring_plane"] - h["pedestal_bottom"]]
    _set_body(ring, rg.mass, rg.inertia, [0.0, 0.0, 0.5 * rg.thickness])
    _cylinder(spec, "ring", rg.radius, rg.thickness, 0.5 * rg.thickness)
    fz, frx, fry = sc.passive_factors
    _set_joint(spec, "ring_z", pl.piston_stiffness * fz, pl.piston_damping * fz, [0, 0, 0])
    _set_joint(spec, "ring_rx", pl.tilt_stiffness * frx, pl.tilt_damping * frx, [0, 0, 0])
    _set_joint(spec, "ring_ry", pl.tilt_stiffness * fry, pl.tilt_damping * fry, [0, 0, 0])
    for i, deg in enumerate(pl.angles_deg, start=1):
        a = math.radians(deg)
        spec.site(f"spring_{i}").pos = [pl.radius * math.cos(a), pl.radius * math.sin(a), 0.0]

    # --- payload on the stacks: frame at the stack-top plane centre
    st, py = p.stacks, p.payload
    payload = spec.body("payload")
    payload.pos = [0.0, 0.0, h["payload_frame"] - h["spring_plane"]]
    _set_body(payload, py.mass, py.inertia, [0.0, 0.0, py.com_height])
    for name, _, radius, thickness, z in py.parts():
        _cylinder(spec, name, radius, thickness, z)
    lateral = {
        "payload_x": (st.lateral_stiffness, st.lateral_damping),
        "payload_y": (st.lateral_stiffness, st.lateral_damping),
        "payload_z": (0.0, 0.0),
        "payload_rx": (0.0, 0.0),
        "payload_ry": (0.0, 0.0),
        "payload_rz": (st.torsional_stiffness, st.torsional_damping),
    }
    for name in _PAYLOAD_JOINTS:
        _set_joint(spec, name, *lateral[name], [0, 0, 0])
    spec.site("poi").pos = [0.0, 0.0, h["poi"] - h["payload_frame"]]
    for i, deg in enumerate(st.angles_deg, start=1):
        a = math.radians(deg + sc.stack_angles_deg[i - 1])
        r, f = st.radius + sc.stack_radii[i - 1], sc.stack_factors[i - 1]
        xy = [r * math.cos(a), r * math.sin(a)]
        spec.site(f"stack_bottom_{i}").pos = [*xy, rg.thickness]
        spec.site(f"stack_top_{i}").pos = [*xy, 0.0]
        tendon = spec.tendon(f"stack_{i}")
        tendon.stiffness = [st.stiffness * f, 0.0, 0.0]
        tendon.damping = [st.damping * f, 0.0, 0.0]
        tendon.springlength = [st.length, st.length]
        act = spec.actuator(f"pz_{i}")
        # Blocked force k d V: a stiffer stack of the same free stroke pushes harder.
        act.gear = [st.force_per_volt * f, 0.0, 0.0, 0.0, 0.0, 0.0]
        act.ctrlrange = list(st.voltage_range)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE

    # --- the roving accelerometer's own mass, welded at its mount
    if roving_position is not None:
        mass = p.roving_mass if roving_mass is None else float(roving_mass)
        parent = "table" if roving_position <= 7 else "payload"
        pos, rot = geo.frame(roving_position)
        body_z = 0.0 if parent == "table" else h["payload_frame"]
        body = spec.body(parent).add_body(name="roving_sensor")
        body.pos = [pos[0], pos[1], pos[2] - body_z]
        body.quat = _rot_to_quat(rot)
        size = p.roving.size
        ideal = mass == 0.0
        if not ideal:
            mass += p.roving.cable_mass
            _add_cable(spec, body, pos, p.roving)
        # A massless body would be rejected by the compiler; the ideal case (mass 0) keeps
        # the body for a uniform name set but with a negligible 1e-9 kg.
        m = max(mass, 1e-9)
        _set_body(body, m, [m * size**2 / 6.0] * 3, [0.0, 0.0, 0.0])
        body.add_geom(
            name="roving_sensor",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.5 * size] * 3,
            rgba=[0.9, 0.8, 0.1, 1.0],
            contype=0,
            conaffinity=0,
            group=1,
        )
    return spec


#: Length of the three cable tendons from the roving sensor to the world, m (any length
#: well above the motion gives a linear spring-damper; 0.5 m is the cable's scale).
_CABLE_TENDON_LENGTH = 0.5


def _add_cable(spec: mujoco.MjSpec, body, pos, roving) -> None:
    """The roving sensor's cable: a spring-damper from its measuring point to the world.

    Three spatial tendons from a site at the sensor to world anchors 0.5 m away along
    +x, +y and +z; each with the cable's stiffness and damping, rest length equal to the
    built length, so small motion sees an isotropic spring-damper (no preload).
    """
    if roving.cable_stiffness == 0.0 and roving.cable_damping == 0.0:
        return
    body.add_site(name="roving_cable", pos=[0.0, 0.0, 0.0])
    for axis, name in enumerate("xyz"):
        anchor = np.asarray(pos, dtype=float).copy()
        anchor[axis] += _CABLE_TENDON_LENGTH
        spec.worldbody.add_site(name=f"roving_cable_{name}", pos=[float(v) for v in anchor])
        tendon = spec.add_tendon(name=f"roving_cable_{name}")
        tendon.stiffness = [float(roving.cable_stiffness), 0.0, 0.0]
        tendon.damping = [float(roving.cable_damping), 0.0, 0.0]
        tendon.springlength = [_CABLE_TENDON_LENGTH, _CABLE_TENDON_LENGTH]
        tendon.wrap_site("roving_cable")
        tendon.wrap_site(f"roving_cable_{name}")


def build_model(
    params: PlatformParams | None = None,
    *,
    table: str = "tightened",
    roving_position: int | None = None,
    roving_mass: float | None = None,
) -> mujoco.MjModel:
    """Compile the MuJoCo model of the CVIP 2 on its shaker table.

    Parameters
    ----------
    params : PlatformParams, optional
        All physical values; default ``PlatformParams()``.
    table : {"tightened", "loose", "rigid"}
        Table suspension: leaf spring plus three stiff rods (thesis 2-2-1, nuts tightened),
        leaf spring only, or a solid floor (the set-up thesis 4-2-1 recommends).
    roving_position : int in 2..14, optional
        Where the roving accelerometer's body is mounted; None: no roving body.
    roving_mass : float, optional
        Its mass in kg; None: ``params.roving_mass`` (1 % of the moving mass); 0: the
        ideal sensor, massless and cable-free. Any other value gets the cable of
        ``params.roving`` too (half its free length's mass on the sensor and the
        ``roving_cable_x/y/z`` tendons to the world, :func:`_add_cable`).

    Returns
    -------
    mujoco.MjModel
        nq = nv = 15 (9 with ``table="rigid"``), nu = 6, nsensordata = 60.

    Raises
    ------
    ValueError
        Unknown ``table``, ``roving_position`` outside 2..14, negative ``roving_mass``.
    TypeError
        ``params`` not a PlatformParams, ``roving_position`` not an int.
    """
    return build_spec(
        params, table=table, roving_position=roving_position, roving_mass=roving_mass
    ).compile()


def sensor_slices(model: mujoco.MjModel) -> dict[str, slice]:
    """Slices into ``sensordata`` by sensor name, in model order."""
    out: dict[str, slice] = {}
    for i in range(model.nsensor):
        adr, dim = int(model.sensor_adr[i]), int(model.sensor_dim[i])
        out[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i)] = slice(adr, adr + dim)
    return out


#: Name of the model's custom numeric that switches the hold term of :func:`stack_forces`.
HOLD_CORRECTION_NUMERIC = "piezo_hold_correction"


def _hold_lead_damping(model: mujoco.MjModel, stiffness: float) -> float:
    """k dt / 2 when the model asks for the hold term, else 0 (see :func:`stack_forces`)."""
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, HOLD_CORRECTION_NUMERIC)
    if i < 0:
        raise KeyError(
            f"model has no custom numeric {HOLD_CORRECTION_NUMERIC!r}: build it with "
            "cvip_sim.sim.model.build_model"
        )
    on = model.numeric_data[model.numeric_adr[i]] != 0.0
    if not on or model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        return 0.0
    return 0.5 * float(stiffness) * float(model.opt.timestep)


def _stack_constants(model: mujoco.MjModel) -> tuple[np.ndarray, ...]:
    slices = sensor_slices(model)
    idx_len, idx_vel, k, c, l0, gear = [], [], [], [], [], []
    for j in (1, 2, 3):
        t = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, f"stack_{j}")
        a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"pz_{j}")
        if t < 0 or a < 0:
            raise KeyError(f"model has no tendon 'stack_{j}' or actuator 'pz_{j}'")
        idx_len.append(slices[f"stack_{j}_length"].start)
        idx_vel.append(slices[f"stack_{j}_velocity"].start)
        k.append(model.tendon_stiffness[t])
        c.append(model.tendon_damping[t] - _hold_lead_damping(model, model.tendon_stiffness[t]))
        l0.append(model.tendon_lengthspring[t, 0])
        gear.append(model.actuator_gear[a, 0])
    return tuple(np.asarray(v) for v in (idx_len, idx_vel, k, c, l0, gear))


def stack_forces(model: mujoco.MjModel, sensordata, ctrl) -> np.ndarray:
    """Axial force in each piezo stack's sensor element, N, compression positive.

    Parameters
    ----------
    model : mujoco.MjModel
        A model from :func:`build_model`.
    sensordata : array_like, shape (..., nsensordata)
        Sensor outputs (one row per sample; any leading axes).
    ctrl : array_like, shape (..., 6)
        The controls applied at those samples (only pz_1..pz_3 matter). Must broadcast
        against ``sensordata``'s leading axes.

    Returns
    -------
    ndarray, shape (..., 3)
        F_j = k (L0 - L_j) - (c - h) dL_j/dt + k d V_j, static preload included (about
        m_p g / 3 = 7.8 N per stack at rest). The hold term h = k dt / 2 (dt =
        ``model.opt.timestep``) is there when the model was built with
        ``SimulationParams(piezo_hold_correction=True)`` and a semi-implicit integrator
        ("implicitfast", "implicit", "euler"); else h = 0 (the default, and "rk4").

    Raises
    ------
    ValueError
        ``sensordata`` or ``ctrl`` of the wrong last dimension.
    KeyError
        The model lacks the stack tendons, pz actuators or the ``piezo_hold_correction``
        numeric (not from :func:`build_model`).

    Notes
    -----
    Actuator and sensor element are massless and in series, so they carry the same force;
    the stack's spring, damper and the actuator's k d V (the tendon's passive force plus
    the pz actuator force) are exactly that force in continuous time. Ctrl values outside
    the actuator's ctrlrange are clipped, as MuJoCo does.

    Why the hold term ``+ k dt / 2 dL/dt``. ``ctrl`` is held over each step (a zero-order
    hold, ZOH) and ``sensordata`` is read at the start of the step, right after the new
    ``V_k`` is applied. MuJoCo's semi-implicit Euler (springs explicit, q_{k+1} = q_k +
    dt v_{k+1}) turns a force held over [t_k, t_k+1) into the position sequence of the
    *unheld* force: for a free mass its transfer is dt^2 / m z / (z - 1)^2, where the
    exact ZOH discretisation is dt^2 / (2 m) (z + 1) / (z - 1)^2, i.e. the same times
    (1 + z^-1) / 2. The ZOH's half-step lag of the extension is missing: the model's
    L_k is where the exact stack is at t_k + dt / 2. The exact extension at t_k is
    therefore (L_k + L_{k-1}) / 2 = L_k - (dt / 2) dL_k/dt (semi-implicit Euler's
    velocity is exactly (L_k - L_{k-1}) / dt), which gives the term above. It matters
    only where the reading is the small difference k d V - k (L - L0): below 400 Hz the
    collocated sensor reads 0.03-15 % of the blocked force k d V, and the uncorrected
    reading misses the exact ZOH response by 89-99 % (1-500 Hz, ``physics_jacobians``
    at 1e-4 s against the exact ZOH discretisation of the (M, C, K) model); with the
    term it is within 0.6 % at 1-20 Hz, 1.1 % at 100 Hz, 4.3 % at 500 Hz (second-order
    in dt). The model's dynamics are unchanged (the term is in the reading only, not a
    damper in the simulation), so modes and damping stay as they were. Plant readings
    (2 s white noise on the piezos, dt = 1e-4 s vs 2.5e-5 s) go from 75 % to 3.0 % RMS
    error with the Butterworth chain and from 169 % to 2.5 % with the FIR chain;
    5e-5 s gives 0.5 % (tests/test_model_timestep.py). What the converged reading holds
    below ~200 Hz is mostly the stiff stack's response to each 10 kHz DA step of the
    voltage (the ZOH sample right after the step reads 0.64 % of k d V at 20 Hz where
    the continuous, unheld response is 0.01 %); the term is opt-in until the tests that
    rely on the uncorrected reading follow (see
    :class:`cvip_sim.sim.params.SimulationParams`).
    """
    data = np.asarray(sensordata, dtype=float)
    u = np.asarray(ctrl, dtype=float)
    if data.ndim < 1 or data.shape[-1] != model.nsensordata:
        raise ValueError(
            f"sensordata must have shape (..., {model.nsensordata}), got {data.shape}"
        )
    if u.ndim < 1 or u.shape[-1] != model.nu:
        raise ValueError(f"ctrl must have shape (..., {model.nu}), got {u.shape}")
    idx_len, idx_vel, k, c, l0, gear = _stack_constants(model)
    act = np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"pz_{j}") for j in (1, 2, 3)]
    )
    lo, hi = model.actuator_ctrlrange[act, 0], model.actuator_ctrlrange[act, 1]
    volts = np.clip(u[..., act], lo, hi)
    return k * (l0 - data[..., idx_len]) - c * data[..., idx_vel] + gear * volts


def equilibrium_state(
    model: mujoco.MjModel,
    ctrl: ArrayLike | None = None,
    *,
    tol: float = 1e-10,
) -> mujoco.MjData:
    """MjData at the static equilibrium under gravity (qvel = qacc = 0).

    Parameters
    ----------
    model : mujoco.MjModel
    ctrl : array_like of shape (nu,), optional
        Constant controls at the equilibrium (default zero: no current, bias voltage).
    tol : float
        Stop when the largest generalised residual force is below ``tol`` times the
        largest gravity force.

    Returns
    -------
    mujoco.MjData
        With ``mj_forward`` evaluated, so ``sensordata`` is the static reading.

    Notes
    -----
    Newton iteration on r(q) = qfrc_inverse(q, v=0, a=0) - qfrc_actuator = 0 with the
    finite-difference stiffness from ``mjd_inverseFD``; the model is linear springs plus
    gravity, so two or three iterations reach round-off.
    """
    data = mujoco.MjData(model)
    if ctrl is not None:
        u = np.asarray(ctrl, dtype=float)
        if u.shape != (model.nu,) or not np.all(np.isfinite(u)):
            raise ValueError(f"ctrl must be {model.nu} finite numbers, got shape {u.shape}")
        data.ctrl[:] = u
    nv = model.nv
    mujoco.mj_forward(model, data)
    scale = max(float(np.max(np.abs(data.qfrc_bias))), 1e-12)
    dfdq = np.zeros((nv, nv))
    for _ in range(20):
        data.qvel[:] = 0.0
        # qfrc_inverse leaves the actuators out: take their force from a forward pass.
        mujoco.mj_forward(model, data)
        actuation = data.qfrc_actuator.copy()
        data.qacc[:] = 0.0
        mujoco.mj_inverse(model, data)
        residual = data.qfrc_inverse - actuation
        if np.max(np.abs(residual)) < tol * scale:
            break
        mujoco.mjd_inverseFD(model, data, 1e-6, True, dfdq, None, None, None, None, None, None)
        # mjd output is transposed w.r.t. the control convention: dfdq[i, j] = df_j / dq_i.
        step = np.linalg.solve(dfdq.T, residual)
        mujoco.mj_integratePos(model, data.qpos, -step, 1.0)
    else:
        raise RuntimeError("equilibrium_state: Newton iteration did not converge in 20 steps")
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    return data


def physics_jacobians(
    model: mujoco.MjModel, data: mujoco.MjData | None = None, *, eps: float = 1e-6
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Discrete linearisation (A, B, C, D) at the physics timestep.

    Parameters
    ----------
    model : mujoco.MjModel
    data : mujoco.MjData, optional
        Linearisation point; default :func:`equilibrium_state` (loaded static equilibrium,
        zero controls). Not modified.
    eps : float
        Finite-difference step of ``mjd_transitionFD`` (centred differences).

    Returns
    -------
    A : ndarray (2 nv, 2 nv), B : ndarray (2 nv, nu), C : ndarray (nsensordata, 2 nv),
    D : ndarray (nsensordata, nu)
        x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k, with x = (dq, dv) (dq in the tangent
        space, here equal to qpos deviations since all joints are scalar) and y the full
        ``sensordata`` of the state before the step (MuJoCo's convention).

    Raises
    ------
    ValueError
        If the model uses the RK4 integrator (``mjd_transitionFD`` rejects it).
    """
    if model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        raise ValueError(
            "physics_jacobians: mjd_transitionFD does not support the RK4 integrator; "
            "build the model with SimulationParams(integrator='implicitfast')"
        )
    work = equilibrium_state(model) if data is None else _copy_data(model, data)
    nx, nu, ns = 2 * model.nv + model.na, model.nu, model.nsensordata
    a = np.zeros((nx, nx))
    b = np.zeros((nx, nu))
    c = np.zeros((ns, nx))
    d = np.zeros((ns, nu))
    mujoco.mjd_transitionFD(model, work, eps, True, a, b, c, d)
    return a, b, c, d


def _copy_data(model: mujoco.MjModel, data: mujoco.MjData) -> mujoco.MjData:
    out = mujoco.MjData(model)
    out.qpos[:] = data.qpos
    out.qvel[:] = data.qvel
    out.act[:] = data.act
    out.ctrl[:] = data.ctrl
    out.time = data.time
    mujoco.mj_forward(model, out)
    return out
