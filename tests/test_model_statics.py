"""Static equilibrium: sag, accelerometer readings at rest, stack preload, mount frames."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from cvip_sim.sim.geometry import mount_geometry, mount_local_frame, triad_rotation
from cvip_sim.sim.model import build_model, equilibrium_state, sensor_slices, stack_forces
from cvip_sim.sim.params import (
    STANDARD_GRAVITY,
    AccelerometerParams,
    PlatformParams,
    ScatterParams,
)

G = STANDARD_GRAVITY
#: The exactly symmetric rig: the statics below are exact only without scatter (the
#: scattered rig tilts by ~1e-7 rad at rest and its stacks share the load unequally) and
#: with aligned triads (the default ones read in frames turned by ~1 deg).
EXACT = PlatformParams(scatter=ScatterParams.off(), accelerometer=AccelerometerParams().aligned())


def _qpos(model, data, joint):
    return data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)]]


def test_static_sag_is_mg_over_k():
    """Rigid table: the ring sags by (m_ring + m_payload) g / (3 k) on the passive layer,
    the payload by m_payload g / (3 k_stack) on the stacks."""
    p = EXACT
    m = build_model(p, table="rigid")
    d = equilibrium_state(m)
    sag_ring = -(p.ring.mass + p.payload.mass) * G / p.passive_layer.piston_stiffness
    sag_stack = -p.payload.mass * G / (3 * p.stacks.stiffness)
    assert _qpos(m, d, "ring_z") == pytest.approx(sag_ring, rel=0.01)
    assert _qpos(m, d, "payload_z") == pytest.approx(sag_stack, rel=0.01)
    assert abs(sag_ring) > 5e-4  # a real sag, ~1 mm, not a trivially passing zero
    np.testing.assert_allclose(d.qacc, 0.0, atol=1e-8)


def test_accelerometers_at_rest_read_g_in_their_own_frame():
    for table in ("tightened", "loose", "rigid"):
        m = build_model(EXACT, table=table)
        d = equilibrium_state(m)
        sl = sensor_slices(m)
        # The rim mounts are rotated about z only, so they read (0, 0, g) as well.
        for j in range(1, 15):
            np.testing.assert_allclose(d.sensordata[sl[f"acc_{j}"]], [0, 0, G], atol=1e-9)
        for name in ("cold_plate_linacc", "poi_linacc"):
            np.testing.assert_allclose(d.sensordata[sl[name]], [0, 0, G], atol=1e-9)
        for name in ("cold_plate_angacc", "poi_angacc"):
            np.testing.assert_allclose(d.sensordata[sl[name]], 0.0, atol=1e-9)


def test_off_centre_roving_mass_tilts_the_payload_and_the_reading_follows():
    m = build_model(roving_position=11)
    d = equilibrium_state(m)
    sl = sensor_slices(m)
    for j in (1, 8, 11, 14):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"triad_{j}")
        rot = d.site_xmat[sid].reshape(3, 3)
        np.testing.assert_allclose(d.sensordata[sl[f"acc_{j}"]], rot.T @ [0, 0, G], atol=1e-9)
    aligned = build_model(
        replace(PlatformParams(), accelerometer=AccelerometerParams().aligned()),
        roving_position=11,
    )
    da = equilibrium_state(aligned)
    tilt = da.sensordata[sensor_slices(aligned)["acc_8"]][:2]
    assert np.linalg.norm(tilt) > 1e-7  # the off-centre 67 g really tilts the payload


def test_default_triads_read_in_their_misaligned_frames():
    """Each triad reads ``R^T a_mount``, R the unit's misalignment: at rest its x and y
    elements see ``-phi_y g`` and ``phi_x g`` (2 % of g), the mount frames stay nominal."""
    p = replace(PlatformParams(), scatter=ScatterParams.off())
    m = build_model(p)  # no roving mass: it would tilt the payload by 3e-8 rad
    d = equilibrium_state(m)
    sl = sensor_slices(m)
    geo = mount_geometry(p.table.mount_radius, p.payload.mount_radius, p.heights["payload_mounts"])
    for j in (1, 2, 9, 14):
        mount = d.site_xmat[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"mount_{j}")]
        np.testing.assert_allclose(mount.reshape(3, 3), geo.rotations[j - 1], atol=1e-12)
        local = geo.rotations[j - 1].T @ [0.0, 0.0, G]  # (0, 0, g): mounts turn about z
        np.testing.assert_allclose(local, [0.0, 0.0, G], atol=1e-12)
        expected = triad_rotation(p.accelerometer.misalignment_of(j)).T @ local
        np.testing.assert_allclose(d.sensordata[sl[f"acc_{j}"]], expected, atol=1e-9)
        phi = np.radians(p.accelerometer.misalignment_of(j))
        np.testing.assert_allclose(expected[:2], [-phi[1] * G, phi[0] * G], rtol=1e-3)
    assert p.accelerometer.misalignment_of(1) != p.accelerometer.misalignment_of(2)
    assert p.accelerometer.misalignment_of(2) == p.accelerometer.misalignment_of(14)


def test_rim_mount_frames_follow_eq_2_79():
    p = PlatformParams()
    m = build_model()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    geo = mount_geometry(p.table.mount_radius, p.payload.mount_radius, p.heights["payload_mounts"])
    for j in range(1, 15):
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"mount_{j}")
        np.testing.assert_allclose(d.site_xpos[sid], geo.positions[j - 1], atol=1e-12)
        np.testing.assert_allclose(
            d.site_xmat[sid].reshape(3, 3), geo.rotations[j - 1], atol=1e-12
        )
    # Eq. 2-79 directly: rim x axis points at the centre, position (-r c_j, -r s_j, 0).
    r = p.table.mount_radius
    for j in range(2, 8):
        a = (j - 2) * math.pi / 3
        pos, rot = mount_local_frame(j, r)
        np.testing.assert_allclose(pos, [-r * math.cos(a), -r * math.sin(a), 0], atol=1e-15)
        np.testing.assert_allclose(rot @ [1, 0, 0], -pos / r, atol=1e-15)
    np.testing.assert_allclose(geo.positions[7], [0, 0, p.heights["payload_mounts"]])
    with pytest.raises(ValueError, match=r"1..14"):
        mount_local_frame(15, r)
    with pytest.raises(ValueError, match="radius"):
        mount_local_frame(3, -r)


def test_stack_forces_carry_the_preload_and_the_actuator_force():
    p = EXACT
    m = build_model(p, table="rigid")
    d = equilibrium_state(m)
    f0 = stack_forces(m, d.sensordata, d.ctrl)
    np.testing.assert_allclose(f0, p.payload.mass * G / 3, rtol=1e-6)
    # Blocked-force check: the stack force at fixed geometry changes by k d V.
    u = np.zeros(6)
    u[4] = 20.0
    f1 = stack_forces(m, d.sensordata, u)
    np.testing.assert_allclose(f1 - f0, [0, 20 * p.stacks.force_per_volt, 0], atol=1e-9)
    # Vectorised over leading axes, ctrl clipped to the actuator range like MuJoCo does.
    data = np.broadcast_to(d.sensordata, (4, 5, m.nsensordata))
    ctrl = np.zeros((4, 5, 6))
    ctrl[..., 3] = 1e4
    out = stack_forces(m, data, ctrl)
    assert out.shape == (4, 5, 3)
    np.testing.assert_allclose(
        out[..., 0], f0[0] + p.stacks.voltage_range[1] * p.stacks.force_per_volt
    )
    # At a new equilibrium under a constant voltage the stack still carries m_p g / 3 in
    # total (the payload's weight), while the actuator stretched the stacks.
    u = np.array([0, 0, 0, 30.0, 30.0, 30.0])
    d2 = equilibrium_state(m, u)
    np.testing.assert_allclose(
        stack_forces(m, d2.sensordata, u), p.payload.mass * G / 3, rtol=1e-6
    )
    z0, z2 = _qpos(m, d, "payload_z"), _qpos(m, d2, "payload_z")
    assert z2 - z0 == pytest.approx(30.0 * p.stacks.free_stroke_per_volt, rel=1e-3)


def test_equilibrium_rejects_bad_ctrl():
    m = build_model(table="rigid")
    with pytest.raises(ValueError, match="ctrl"):
        equilibrium_state(m, np.zeros(5))
    with pytest.raises(ValueError, match="ctrl"):
        equilibrium_state(m, np.full(6, np.nan))


def test_packaged_layout_finds_the_assets(tmp_path: Path):
    """A wheel installs assets/ as cvip_sim/assets (pyproject force-include); with that
    layout and no source checkout next to it, asset_path must find and load the MJCF."""
    root = Path(__file__).resolve().parent.parent
    cfg = tomllib.loads((root / "pyproject.toml").read_text())
    include = cfg["tool"]["hatch"]["build"]["targets"]["wheel"]["force-include"]
    assert include.get("assets") == "cvip_sim/assets"
    site = tmp_path / "site-packages"
    shutil.copytree(
        root / "cvip_sim", site / "cvip_sim", ignore=shutil.ignore_patterns("__pycache__")
    )
    shutil.copytree(root / "assets", site / "cvip_sim" / "assets")
    code = (
        "import cvip_sim, cvip_sim.sim.resources as r, cvip_sim.sim.model as m; "
        f"assert cvip_sim.__file__.startswith({str(site)!r}), cvip_sim.__file__; "
        "p = r.asset_path('cvip2.xml'); "
        f"assert str(p).startswith({str(site / 'cvip_sim' / 'assets')!r}), p; "
        "print(m.build_model().nv)"
    )
    env = dict(os.environ, PYTHONPATH=str(site))
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "15"
