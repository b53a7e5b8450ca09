"""Model building: contract names, parameter plumbing and bad-input errors."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from cvip_sim.sim import params as P
from cvip_sim.sim.model import ACTUATOR_NAMES, MODEL_FILE, build_model, sensor_slices, stack_forces
from cvip_sim.sim.params import PlatformParams
from cvip_sim.sim.params.isolator import PAYLOAD_LATERAL_TARGET_HZ, PISTON_TARGET_HZ
from cvip_sim.sim.params.shaker import TIGHTENED_TARGET_HZ
from cvip_sim.sim.resources import asset_path


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, n: int) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) for i in range(n)]


def test_contract_names_and_sizes():
    m = build_model()
    assert _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu) == list(ACTUATOR_NAMES)
    bodies = _names(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody)
    for b in ("table", "pedestal", "ring", "payload"):
        assert b in bodies
    assert "roving_sensor" not in bodies
    sites = _names(m, mujoco.mjtObj.mjOBJ_SITE, m.nsite)
    for s in [f"mount_{j}" for j in range(1, 15)] + ["cold_plate", "poi"]:
        assert s in sites
    sl = sensor_slices(m)
    for j in range(1, 15):
        assert sl[f"acc_{j}"].stop - sl[f"acc_{j}"].start == 3
    for name in ("cold_plate_linacc", "cold_plate_angacc", "poi_linacc", "poi_angacc"):
        assert sl[name].stop - sl[name].start == 3
    assert max(s.stop for s in sl.values()) == m.nsensordata
    assert (m.nq, m.nv, m.nu) == (15, 15, 6)
    assert build_model(table="rigid").nv == 9
    assert build_model(table="loose").nv == 15


def test_values_come_from_params_not_the_xml():
    # Scatter off: the model's values are then exactly the parameters (scatter multiplies
    # stiffness and gear by seeded factors, tests/test_fidelity.py).
    p = PlatformParams(scatter=P.ScatterParams.off())
    heavy = replace(p, payload=replace(p.payload, dummy_mass=1.7))
    m = build_model(heavy)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "payload")
    assert m.body_mass[body] == pytest.approx(heavy.payload.mass)
    assert m.opt.timestep == p.simulation.timestep
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "ring_z")
    assert m.jnt_stiffness[j] == pytest.approx(3 * p.passive_layer.axial_stiffness)
    t = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, "stack_2")
    assert m.tendon_stiffness[t] == pytest.approx(p.stacks.stiffness)
    a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "pz_3")
    assert m.actuator_gear[a, 0] == pytest.approx(p.stacks.force_per_volt)
    np.testing.assert_allclose(m.actuator_ctrlrange[a], p.stacks.voltage_range)
    a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "vc_1")
    assert m.actuator_gear[a, 2] == pytest.approx(p.voice_coils.force_constant)
    tight, loose = build_model(p, table="tightened"), build_model(p, table="loose")
    jx = mujoco.mj_name2id(tight, mujoco.mjtObj.mjOBJ_JOINT, "table_x")
    assert tight.jnt_stiffness[jx] == pytest.approx(p.tightened.stiffness[0])
    assert loose.jnt_stiffness[jx] == pytest.approx(p.loose.stiffness[0])


@pytest.mark.parametrize(("lean", "offset"), [("radial", 0.0), ("tangential", 90.0)])
def test_voice_coil_directions_are_inclined_as_the_lean_says(lean, offset):
    p = PlatformParams(scatter=P.ScatterParams.off())
    p = replace(p, voice_coils=replace(p.voice_coils, lean=lean))
    m = build_model(p)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    beta = math.radians(p.voice_coils.inclination_deg)
    for i, deg in enumerate(p.voice_coils.angles_deg, start=1):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"vc_{i}")
        axis = d.site_xmat[sid].reshape(3, 3)[:, 2]
        a = math.radians(deg + offset)
        expected = [math.cos(a) * math.sin(beta), math.sin(a) * math.sin(beta), math.cos(beta)]
        np.testing.assert_allclose(axis, expected, atol=1e-12)


def test_roving_body_mass_default_and_ideal():
    p = PlatformParams()
    assert p.roving_mass == pytest.approx(0.01 * p.moving_mass)
    for pos, parent in ((2, "table"), (12, "payload")):
        m = build_model(roving_position=pos)
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "roving_sensor")
        assert b > 0
        # The sensor carries half of its cable's free length.
        assert m.body_mass[b] == pytest.approx(p.roving_mass + p.roving.cable_mass)
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.body_parentid[b]) == parent
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"mount_{pos}")
        np.testing.assert_allclose(d.xpos[b], d.site_xpos[site], atol=1e-12)
    ideal = build_model(roving_position=5, roving_mass=0.0)
    b = mujoco.mj_name2id(ideal, mujoco.mjtObj.mjOBJ_BODY, "roving_sensor")
    assert ideal.body_mass[b] < 1e-8
    explicit = build_model(roving_position=5, roving_mass=0.03)
    assert explicit.body_mass[b] == pytest.approx(0.03 + p.roving.cable_mass)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"table": "wobbly"}, ValueError, "tightened"),
        ({"table": None}, ValueError, "table"),
        ({"roving_position": 15}, ValueError, "2..14"),
        ({"roving_position": 1}, ValueError, "2..14"),
        ({"roving_position": 2.0}, TypeError, "roving_position"),
        ({"roving_mass": -0.01}, ValueError, "roving_mass"),
        ({"roving_mass": float("nan")}, ValueError, "roving_mass"),
    ],
)
def test_bad_build_options_raise(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        build_model(**kwargs)


def test_bad_params_raise_naming_the_field():
    with pytest.raises(ValueError, match=r"PayloadParams.dummy_mass"):
        P.PayloadParams(dummy_mass=-1.0)
    with pytest.raises(ValueError, match=r"TableParams.mass"):
        P.TableParams(mass=0.0)
    with pytest.raises(ValueError, match=r"RingParams.mass"):
        P.RingParams(mass=float("nan"))
    with pytest.raises(ValueError, match="inclination_deg"):
        P.VoiceCoilParams(inclination_deg=0.0)
    with pytest.raises(ValueError, match=r"SimulationParams.integrator"):
        P.SimulationParams(integrator="RK45")
    with pytest.raises(ValueError, match=r"SimulationParams.timestep"):
        P.SimulationParams(timestep=-1e-4)
    with pytest.raises(ValueError, match="voltage_range"):
        P.PiezoStackParams(voltage_range=(10.0, 50.0))
    with pytest.raises(ValueError, match=r"SuspensionParams.stiffness"):
        P.SuspensionParams(stiffness=(1.0,) * 5 + (-1.0,), damping=(0.0,) * 6)
    with pytest.raises(ValueError, match=r"RovingSensorParams.mass"):
        P.RovingSensorParams(mass=-0.1)
    with pytest.raises(TypeError, match=r"PlatformParams.payload"):
        PlatformParams(payload=P.RingParams())
    with pytest.raises(TypeError, match="params"):
        build_model({"payload": 1})


def test_derived_stiffnesses_follow_their_targets():
    p = PlatformParams()
    m_moving = p.ring.mass + p.payload.mass
    f_piston = math.sqrt(p.passive_layer.piston_stiffness / m_moving) / (2 * math.pi)
    assert f_piston == pytest.approx(PISTON_TARGET_HZ)
    f_lat = math.sqrt(p.stacks.lateral_stiffness / p.payload.mass) / (2 * math.pi)
    assert f_lat == pytest.approx(PAYLOAD_LATERAL_TARGET_HZ)
    assert p.tightened.target_hz == TIGHTENED_TARGET_HZ
    assert all(15.0 <= f <= 40.0 for f in p.loose.target_hz)


def test_asset_path_finds_the_mjcf_and_its_includes():
    path = asset_path(MODEL_FILE)
    assert path.is_file()
    for name in ("cvip2_actuation.xml", "cvip2_sensors.xml"):
        assert asset_path(name).parent == path.parent
    text = path.read_text()
    assert "placeholder" in text
    with pytest.raises(FileNotFoundError, match="known assets"):
        asset_path("no_such_model.xml")


def test_stack_forces_input_checks():
    m = build_model()
    with pytest.raises(ValueError, match="sensordata"):
        stack_forces(m, np.zeros(m.nsensordata - 1), np.zeros(6))
    with pytest.raises(ValueError, match="ctrl"):
        stack_forces(m, np.zeros(m.nsensordata), np.zeros(5))
