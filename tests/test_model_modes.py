"""Modal targets of the three table configurations, the discrete-time check, free decay,
the roving-sensor mass, voice-coil authority and the horizontal-to-tilt coupling."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cvip_sim.sim.model import (
    build_model,
    equilibrium_state,
    physics_jacobians,
    sensor_slices,
)
from cvip_sim.sim.modes import modes
from cvip_sim.sim.params import PlatformParams
from cvip_sim.sim.params.shaker import TABLE_DAMPING_RATIO, TIGHTENED_DAMPING_RATIOS


@pytest.fixture(scope="module")
def tables():
    return {t: modes(build_model(table=t)) for t in ("tightened", "loose", "rigid")}


def _passive(tab):
    """Indices of the piston mode and the tilt pair (the three lowest payload modes)."""
    piston = next(i for i in range(len(tab.labels)) if tab.labels[i] == "payload z")
    tilt = [
        i
        for i in range(len(tab.labels))
        if tab.labels[i] in ("payload x", "payload y") and tab.frequencies_hz[i] < 100
    ]
    return piston, tilt


@pytest.mark.parametrize("table", ["tightened", "rigid"])
def test_passive_modes_on_a_stiff_base(tables, table):
    tab = tables[table]
    piston, tilt = _passive(tab)
    assert 14.0 <= tab.frequencies_hz[piston] <= 18.0
    assert len(tilt) == 2
    assert all(27.0 <= tab.frequencies_hz[i] <= 33.0 for i in tilt)
    # Tilt: the payload rotates (rx/ry share) while its centre of mass swings sideways.
    assert tab.share(tilt[0], "payload rx") + tab.share(tilt[0], "payload ry") > 0.1
    assert tab.damping_ratios[piston] == pytest.approx(0.01, rel=0.05)
    # Everything inside the CVIP 2 other than the three passive modes is a stack mode.
    cvip_internal = [
        i
        for i in range(len(tab.labels))
        if i not in (piston, *tilt) and not tab.labels[i].startswith("table")
    ]
    assert len(cvip_internal) == 6
    assert min(tab.frequencies_hz[cvip_internal]) > 1000.0


def test_tightened_table_modes(tables):
    tab = tables["tightened"]
    table_modes = [i for i, lab in enumerate(tab.labels) if lab.startswith("table")]
    assert len(table_modes) == 6
    f = tab.frequencies_hz[table_modes]
    # "a couple of severe shaker table modes near 225 Hz": the lowest two are horizontal.
    assert np.all((f[:2] > 215.0) & (f[:2] < 235.0))
    assert {tab.labels[i] for i in table_modes[:2]} == {"table x", "table y"}
    # The others lie above the 500 Hz Nyquist frequency of the 1 kHz experiments, which
    # the anti-alias filters had to suppress (2-2-9).
    assert np.all(f[2:] > 500.0)
    # The CVIP passive modes hardly move the stiff table.
    piston, tilt = _passive(tab)
    for i in (piston, *tilt):
        assert tab.body_share(i, "table") < 0.05


def test_loose_table_couples_strongly_with_the_cvip(tables):
    tab = tables["loose"]
    p = PlatformParams()
    assert all(15.0 <= f <= 40.0 for f in p.loose.target_hz)
    low = tab.frequencies_hz < 100.0
    assert np.count_nonzero(low) == 9  # 6 table + 3 passive modes, all in the CVIP band
    assert np.all((tab.frequencies_hz[low] > 10.0) & (tab.frequencies_hz[low] < 60.0))
    coupled = [
        i
        for i in np.flatnonzero(low)
        if tab.body_share(i, "table") > 0.15 and tab.body_share(i, "payload") > 0.15
    ]
    assert len(coupled) >= 4
    # The tilt modes move far from their stiff-base frequency.
    f_rigid = tables["rigid"].frequencies_hz[_passive(tables["rigid"])[1]]
    f_loose = tab.frequencies_hz[_passive(tab)[1]]
    assert np.all(np.abs(f_loose / f_rigid - 1.0) > 0.2)


@pytest.mark.parametrize("table", ["tightened", "loose", "rigid"])
def test_discrete_simulation_matches_continuous_modes_below_500_hz(tables, table):
    tab = tables[table]
    assert tab.timestep == PlatformParams().simulation.timestep
    assert tab.max_relative_error(500.0) < 0.005
    low = tab.frequencies_hz < 500.0
    np.testing.assert_allclose(
        tab.discrete_damping_ratios[low], tab.damping_ratios[low], rtol=0.05
    )
    # Stable: every discrete mode (also the ~2 kHz stack modes) decays.
    assert np.all(tab.discrete_damping_ratios > 0)


def test_discrete_check_detects_a_coarse_timestep():
    """The check is not vacuous: at dt = 2.5e-4 s the table modes at 640-800 Hz are warped
    beyond 0.5 %, and the stack modes (omega dt > 2) have no stable discrete match. (Below
    500 Hz only the 225 Hz pair is left, warped 0.13 % at 2.5e-4 s.)"""
    from dataclasses import replace

    p = PlatformParams()
    coarse = replace(p, simulation=replace(p.simulation, timestep=2.5e-4))
    tab = modes(build_model(coarse))
    assert tab.max_relative_error(1000.0) > 0.005
    assert np.isnan(tab.max_relative_error(3000.0))


def test_format_lists_modes_and_labels(tables):
    text = tables["tightened"].format(max_freq=500.0)
    assert "payload z" in text and "table x" in text
    assert "1832" not in text  # modes above max_freq are left out
    # Below 500 Hz: piston, the tilt pair and the table's horizontal pair (the other
    # table modes lie above the Nyquist frequency, thesis 2-2-9).
    assert len(text.splitlines()) == 1 + 5 + 1


def test_free_decay_of_the_piston_mode_matches_its_damping_ratio():
    m = build_model(table="rigid")
    tab = modes(m)
    piston, _ = _passive(tab)
    d = equilibrium_state(m)
    rz = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "ring_z")]
    z0 = d.qpos[rz]
    d.qpos[rz] += 1e-4
    n = int(1.0 / m.opt.timestep)
    z = np.empty(n)
    for k in range(n):
        mujoco.mj_step(m, d)
        z[k] = d.qpos[rz] - z0
    # Peaks of the piston oscillation: logarithmic decrement over many cycles.
    peaks = np.flatnonzero((z[1:-1] > z[:-2]) & (z[1:-1] >= z[2:]) & (z[1:-1] > 0)) + 1
    assert len(peaks) >= 10
    t = peaks * m.opt.timestep
    slope = np.polyfit(t, np.log(z[peaks]), 1)[0]
    f = 1.0 / np.mean(np.diff(t))
    zeta = -slope / (2 * np.pi * tab.frequencies_hz[piston])
    assert f == pytest.approx(tab.frequencies_hz[piston] * np.sqrt(1 - zeta**2), rel=0.01)
    assert zeta == pytest.approx(tab.damping_ratios[piston], rel=0.05)


def test_roving_sensor_mass_lowers_the_modes_it_sits_on():
    ideal = modes(build_model(roving_position=8, roving_mass=0.0))
    none = modes(build_model())
    heavy = modes(build_model(roving_position=8))
    np.testing.assert_allclose(ideal.frequencies_hz, none.frequencies_hz, rtol=1e-6)
    # Adding mass can only lower undamped eigenfrequencies (Rayleigh); the piston mode of
    # the payload that carries the sensor drops measurably.
    # (|s| of the damped modes: equal to the undamped frequency up to ~1e-5 here.)
    assert np.all(heavy.frequencies_hz <= ideal.frequencies_hz * (1 + 1e-4))
    p_ideal, _ = _passive(ideal)
    p_heavy, _ = _passive(heavy)
    assert heavy.frequencies_hz[p_heavy] < ideal.frequencies_hz[p_ideal] * 0.995
    # On the table rim the sensor lowers the table modes instead and splits the pairs.
    rim = modes(build_model(roving_position=3))
    f0 = none.frequencies_hz
    f1 = rim.frequencies_hz
    table_idx = [i for i, lab in enumerate(none.labels) if lab.startswith("table")]
    assert np.all(f1[table_idx] <= f0[table_idx] * (1 + 1e-4))
    assert np.max(f0[table_idx] - f1[table_idx]) > 0.5


def _frequency_response(a, b, c, d, dt, freqs, rows, cols):
    eye = np.eye(a.shape[0])
    out = []
    for f in freqs:
        z = np.exp(2j * np.pi * f * dt)
        out.append(c[rows] @ np.linalg.solve(z * eye - a, b[:, cols]) + d[np.ix_(rows, cols)])
    return np.array(out)


def test_voice_coils_drive_the_cold_plate_in_x_y_z_invertibly_over_5_to_400_hz():
    m = build_model()
    a, b, c, d = physics_jacobians(m)
    sl = sensor_slices(m)
    rows = np.arange(sl["cold_plate_linacc"].start, sl["cold_plate_linacc"].stop)
    freqs = np.geomspace(5.0, 400.0, 300)
    h = _frequency_response(a, b, c, d, m.opt.timestep, freqs, rows, [0, 1, 2])
    cond = np.linalg.cond(h)
    # Measured (radial coils, scatter on, table x/y damping 0.02): 6.7 at 5 Hz, at most
    # 118 at the 224 Hz table resonance. Why larger than with the earlier 400 Hz table
    # piston (1.2 and ~20): the table's z suspension is now above the Nyquist frequency
    # (800 Hz, thesis 2-2-9), so it is ~(800 / 225)^2 / 2 ~ 6 times stiffer than the
    # horizontal one, and near the horizontal pair the resonance (Q ~ 22) multiplies that.
    # The lean does not set it (tangential coils: 6.9 and 131). The resonance's Q is
    # physics, not a defect of the coils: with the default x/y damping 0.004 (issue 17,
    # thesis Table 2-2) the two large singular values rise to 103 / 94 at 225.9 Hz while
    # the stiff z one stays 0.27, and the condition number is 387; away from the pair
    # (outside 215-235 Hz) it is at most 55. So the bound is 150 at the damping 0.02 it
    # was set for, scaled by the pair's damping (387 * 0.004 / 0.02 = 77).
    away = (freqs < 215.0) | (freqs > 235.0)
    assert np.max(cond[away]) < 150.0
    # At the pair the bound follows its Q: 150 was set at zeta 0.02 (measured 118).
    zeta_xy = min(TIGHTENED_DAMPING_RATIOS[:2])
    assert np.max(cond) < 150.0 * TABLE_DAMPING_RATIO / zeta_xy
    assert np.min(np.linalg.svd(h, compute_uv=False)) > 1e-4  # (m/s^2)/A at 5 Hz


def test_horizontal_base_motion_passes_and_tilts_the_payload():
    """Thesis 4-1: horizontal cold-plate motion is not isolated and tilts the payload,
    which the payload rim accelerometers see in z; vertical motion is isolated."""
    m = build_model()
    a, b, c, d = physics_jacobians(m)
    sl = sensor_slices(m)

    def idx(name):
        return list(range(sl[name].start, sl[name].stop))

    cp = idx("cold_plate_linacc")
    poi = idx("poi_linacc") + idx("poi_angacc")
    rim_z = [sl[f"acc_{j}"].start + 2 for j in (9, 12)]
    freqs = np.array([100.0, 200.0, 300.0])
    h_cp = _frequency_response(a, b, c, d, m.opt.timestep, freqs, cp, [0, 1, 2])
    h_out = _frequency_response(a, b, c, d, m.opt.timestep, freqs, poi + rim_z, [0, 1, 2])
    # Transmissibility from the cold plate's (a_x, a_y, a_z) to the outputs.
    t = h_out @ np.linalg.inv(h_cp)
    ax_to_ax = np.abs(t[:, 0, 0])
    ax_to_tilt = np.abs(t[:, 4, 0])
    az_to_az = np.abs(t[:, 2, 2])
    ax_to_rim_z = np.abs(t[:, 6, 0])
    assert np.all(ax_to_ax > 10 * az_to_az)
    assert np.all(ax_to_tilt > 2.0)  # rad/s^2 per m/s^2 (measured 16, 24, 3.9)
    assert np.all(az_to_az < 0.05)
    assert np.all(ax_to_rim_z > 5 * az_to_az)
