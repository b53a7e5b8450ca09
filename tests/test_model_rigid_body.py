"""The mount frames are those of thesis Eq. 2-79: the seven triads of a grid, pushed
through Eq. 2-91, reconstruct the 6-DOF acceleration of the grid's centre frame."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cvip_sim.sim.model import build_model, equilibrium_state, sensor_slices
from cvip_sim.sim.params import (
    STANDARD_GRAVITY,
    AccelerometerParams,
    PlatformParams,
    ScatterParams,
)

#: The exact geometry: no scatter (the scattered table tilts by ~4e-8 rad at rest) and
#: triads whose axes are their mount frames (the default ones are turned by ~1 deg).
EXACT = PlatformParams(scatter=ScatterParams.off(), accelerometer=AccelerometerParams().aligned())


def eq_2_91(readings: np.ndarray, radius: float) -> np.ndarray:
    """Thesis Eq. 2-91 written out: seven triads (centre first) -> [alpha; a] (6,).

    ``readings[j]`` is the reading of triad j + 1 in its own frame; the rim triads sit at
    azimuth index j - 2 (j = 2..7 in thesis numbering).
    """
    out = np.zeros(6)
    out[3:] += readings[0] / 7.0
    for j in range(2, 8):
        a = (j - 2) * math.pi / 3
        c, s = math.cos(a), math.sin(a)
        gain = np.array(
            [
                [0, 0, -2 * s / (6 * radius)],
                [0, 0, 2 * c / (6 * radius)],
                [0, -1 / (6 * radius), 0],
                [c / 7, -s / 7, 0],
                [s / 7, c / 7, 0],
                [0, 0, 1 / 7],
            ]
        )
        out += gain @ readings[j - 1]
    return out


def _impose(model, data, qacc):
    """Sensor readings for a prescribed acceleration at zero velocity (inverse dynamics)."""
    data.qvel[:] = 0.0
    data.qacc[:] = qacc
    mujoco.mj_inverse(model, data)
    return data.sensordata.copy()


def _grid(sensordata, slices, first):
    return np.array([sensordata[slices[f"acc_{j}"]] for j in range(first, first + 7)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_table_triads_reconstruct_an_arbitrary_table_motion(seed):
    p = EXACT
    m = build_model(p)
    d = equilibrium_state(m)
    sl = sensor_slices(m)
    rng = np.random.default_rng(seed)
    qacc = rng.normal(size=m.nv) * np.r_[[1.0] * 3, [20.0] * 3, rng.uniform(0, 5, m.nv - 6)]
    y = _impose(m, d, qacc)

    # Expected, independently of MuJoCo's sensors: the table joints are world-aligned at
    # the equilibrium (no rotation) and hinge about the elastic centre (0, 0, z_c), so the
    # sensor-plane origin accelerates with a + alpha x (0 - c); accelerometers add -g.
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "table_rx")
    centre = m.jnt_pos[jid]
    np.testing.assert_allclose(
        d.xmat[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "table")],
        np.eye(3).ravel(),
        atol=1e-12,
    )
    alpha = qacc[3:6]
    lin = qacc[:3] + np.cross(alpha, -centre) + [0.0, 0.0, STANDARD_GRAVITY]

    est = eq_2_91(_grid(y, sl, 1), p.table.mount_radius)
    np.testing.assert_allclose(est[:3], alpha, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(est[3:], lin, rtol=1e-9, atol=1e-9)


def test_payload_triads_reconstruct_the_payload_motion():
    """Mounts 8..14 follow the same pattern: Eq. 2-91 with the payload grid radius gives
    the 6-DOF (proper) acceleration of the mount_8 frame, as MuJoCo computes it."""
    p = EXACT
    m = build_model(p)
    d = equilibrium_state(m)
    sl = sensor_slices(m)
    rng = np.random.default_rng(7)
    y = _impose(m, d, rng.normal(size=m.nv) * 10.0)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "mount_8")
    acc6 = np.zeros(6)
    mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, site, acc6, 1)
    est = eq_2_91(_grid(y, sl, 8), p.payload.mount_radius)
    assert np.linalg.norm(acc6[:3]) > 1.0  # a real rotation, not a trivially zero one
    np.testing.assert_allclose(est, acc6, rtol=1e-8, atol=1e-8)


def test_wrong_radius_breaks_the_reconstruction():
    """The check can fail: a wrong r_s scales the angular accelerations."""
    p = EXACT
    m = build_model(p)
    d = equilibrium_state(m)
    sl = sensor_slices(m)
    qacc = np.zeros(m.nv)
    qacc[3] = 50.0
    y = _impose(m, d, qacc)
    good = eq_2_91(_grid(y, sl, 1), p.table.mount_radius)
    bad = eq_2_91(_grid(y, sl, 1), 1.1 * p.table.mount_radius)
    assert good[0] == pytest.approx(50.0)
    assert bad[0] == pytest.approx(50.0 / 1.1)


def test_ident_rigid_body_agrees_with_the_model_geometry_and_ground_truth():
    """Integration with ``ident.rigid_body``: same mount frames, and Eq. 2-102 from the
    table triads at h_st gives the model's cold-plate ground truth."""
    from cvip_sim.sim.model import mount_geometry_of
    from ident.rigid_body import mount_frames, triads_to_rigid_body

    p = EXACT
    geo = mount_geometry_of(p)
    for grid, radius, first in (
        ("table", p.table.mount_radius, 1),
        ("payload", p.payload.mount_radius, 8),
    ):
        frames = mount_frames(radius, grid)
        rows = slice(first - 1, first + 6)
        np.testing.assert_allclose(frames.origins, geo.local_positions[rows], atol=1e-15)
        np.testing.assert_allclose(frames.rotations, geo.rotations[rows], atol=1e-15)

    m = build_model(p)
    d = equilibrium_state(m)
    sl = sensor_slices(m)
    rng = np.random.default_rng(11)
    qacc = rng.normal(size=m.nv) * 20.0
    y = _impose(m, d, qacc)
    readings = _grid(y, sl, 1).ravel()
    h_st = p.heights["pedestal_bottom"]
    est = triads_to_rigid_body(readings, mount_frames(p.table.mount_radius, "table"), h_st)
    truth = np.r_[y[sl["cold_plate_angacc"]], y[sl["cold_plate_linacc"]]]  # DOF_NAMES order
    np.testing.assert_allclose(est, truth, rtol=1e-8, atol=1e-8)
