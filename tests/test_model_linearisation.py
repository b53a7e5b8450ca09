"""physics_jacobians is the physics-rate linearisation at the loaded equilibrium."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from cvip_sim.sim.model import build_model, equilibrium_state, physics_jacobians, sensor_slices
from cvip_sim.sim.modes import mass_damping_stiffness, modes
from cvip_sim.sim.params import PlatformParams, ScatterParams


def test_jacobians_predict_a_step_and_the_sensors():
    # Scatter off: the 1e-6 relative tolerance is the finite-difference accuracy of the
    # symmetric rig (measured 9.6e-7); the scattered rig's stacks, unequally loaded, add
    # a second-order term of 1.05e-6 in the payload tilt rate.
    m = build_model(PlatformParams(scatter=ScatterParams.off()), roving_position=4)
    a, b, c, d = physics_jacobians(m)
    nv = m.nv
    assert a.shape == (2 * nv, 2 * nv) and b.shape == (2 * nv, m.nu)
    assert c.shape == (m.nsensordata, 2 * nv) and d.shape == (m.nsensordata, m.nu)

    eq = equilibrium_state(m)
    rng = np.random.default_rng(3)
    dx = np.r_[rng.normal(size=nv) * 1e-7, rng.normal(size=nv) * 1e-5]
    du = rng.normal(size=m.nu) * np.r_[[0.01] * 3, [1.0] * 3]

    def run(dx_, du_):
        data = mujoco.MjData(m)
        data.qpos[:] = eq.qpos + dx_[:nv]
        data.qvel[:] = dx_[nv:]
        data.ctrl[:] = du_
        mujoco.mj_forward(m, data)
        y = data.sensordata.copy()
        mujoco.mj_step(m, data)
        return np.r_[data.qpos - eq.qpos, data.qvel], y

    x0, y0 = run(np.zeros(2 * nv), np.zeros(m.nu))
    x1, y1 = run(dx, du)
    np.testing.assert_allclose(x1 - x0, a @ dx + b @ du, atol=1e-6 * np.max(np.abs(x1 - x0)))
    np.testing.assert_allclose(y1 - y0, c @ dx + d @ du, atol=1e-6 * np.max(np.abs(y1 - y0)))


def test_jacobians_do_not_touch_the_callers_data():
    m = build_model(table="rigid")
    eq = equilibrium_state(m)
    eq.qvel[0] = 1e-3
    before = (eq.qpos.copy(), eq.qvel.copy())
    physics_jacobians(m, eq)
    np.testing.assert_array_equal(eq.qpos, before[0])
    np.testing.assert_array_equal(eq.qvel, before[1])


def test_mass_matrix_and_stiffness_are_symmetric_and_physical():
    m = build_model()
    mass, damp, stiff = mass_damping_stiffness(m)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, equilibrium_state(m), full)
    np.testing.assert_allclose(mass, full, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(stiff, stiff.T, atol=1e-6 * np.max(np.abs(stiff)))
    assert np.all(np.linalg.eigvalsh(0.5 * (stiff + stiff.T)) > 0)
    assert np.all(np.linalg.eigvalsh(0.5 * (damp + damp.T)) > 0)


def test_energy_shares_are_fractions_and_labels_name_bodies():
    tab = modes(build_model(roving_position=10))
    np.testing.assert_allclose(tab.energy_shares.sum(axis=1), 1.0)
    assert np.all(tab.energy_shares >= 0)
    bodies = {n.split(" ")[0] for n in tab.share_names}
    assert bodies == {"table", "ring", "payload"}  # pedestal/roving sensor ride on them
    assert tab.labels[0] == "payload z"
    with pytest.raises(KeyError, match="unknown share"):
        tab.share(0, "pedestal x")
    with pytest.raises(ValueError, match="no mode below"):
        tab.max_relative_error(1.0)


def test_poi_height_is_configurable():
    p = PlatformParams()
    up = replace(p, payload=replace(p.payload, poi_height=0.05))
    sl = sensor_slices(build_model(up))
    assert "poi_linacc" in sl
    z = []
    for params in (p, up):
        m = build_model(params)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        z.append(d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "poi")][2])
    assert z[1] - z[0] == pytest.approx(0.05)
    assert z[0] == pytest.approx(p.heights["payload_frame"] + p.payload.top_thickness)


def test_jacobians_reject_rk4():
    p = PlatformParams()
    rk4 = replace(p, simulation=replace(p.simulation, integrator="rk4"))
    with pytest.raises(ValueError, match="RK4"):
        physics_jacobians(build_model(rk4, table="rigid"))
