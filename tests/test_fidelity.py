"""Physics fidelity (issue 17): voice-coil line of action, the in-band table modes, the
roving sensor's cable and the manufacturing scatter."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from cvip_sim.sim.model import build_model, equilibrium_state
from cvip_sim.sim.modes import modes
from cvip_sim.sim.params import AccelerometerParams, PlatformParams, ScatterParams, VoiceCoilParams

OFF = PlatformParams(scatter=ScatterParams.off())


def _with_coils(params: PlatformParams, **kw) -> PlatformParams:
    return replace(params, voice_coils=replace(params.voice_coils, **kw))


# --- 1. voice-coil line of action ------------------------------------------------------


def test_default_coils_lean_radially_and_span_x_y_z_well_conditioned():
    vc = VoiceCoilParams()
    assert vc.lean == "radial"
    d = np.array(vc.directions())
    for j, deg in enumerate(vc.angles_deg):
        a = math.radians(deg)
        # Horizontal part along the outward radius, none along the tangent.
        assert d[j, :2] @ [math.cos(a), math.sin(a)] > 0.7
        assert abs(d[j, :2] @ [-math.sin(a), math.cos(a)]) < 1e-12
    # The force map currents -> (F_x, F_y, F_z): singular values sqrt(3/2) sin b (x, y)
    # and sqrt(3) cos b (z); condition sqrt(2) at b = 45 deg, as for the tangential lean.
    for lean in ("radial", "tangential"):
        sv = np.linalg.svd(np.array(VoiceCoilParams(lean=lean).directions()).T, compute_uv=False)
        np.testing.assert_allclose(sorted(sv), [math.sqrt(1.5) / math.sqrt(2)] * 2 + [1.5**0.5])
        assert sv.max() / sv.min() == pytest.approx(math.sqrt(2.0))


def test_explicit_lean_azimuths_override_and_vertical_coils_push_straight_up():
    skew = VoiceCoilParams(lean="radial", lean_azimuths_deg=(90.0, 90.0, 90.0))
    np.testing.assert_allclose(
        skew.directions(), VoiceCoilParams(lean="tangential").directions(), atol=1e-12
    )
    up = VoiceCoilParams(lean="vertical", inclination_deg=0.0)
    np.testing.assert_allclose(up.directions(), [(0.0, 0.0, 1.0)] * 3, atol=1e-12)
    with pytest.raises(ValueError, match=r"VoiceCoilParams\.lean"):
        VoiceCoilParams(lean="sideways")
    with pytest.raises(ValueError, match="lean_azimuths_deg"):
        VoiceCoilParams(lean_azimuths_deg=(0.0, 1.0))
    with pytest.raises(ValueError, match="inclination_deg"):
        VoiceCoilParams(lean="radial", inclination_deg=90.0)


def _coil_torque_z(params: PlatformParams) -> float:
    """Generalised force on the table's twist joint per ampere of equal coil currents."""
    m = build_model(params)
    d = equilibrium_state(m)
    d.ctrl[:3] = 1.0
    mujoco.mj_fwdActuation(m, d)
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "table_rz")
    return float(d.qfrc_actuator[m.jnt_dofadr[j]])


def test_radial_coils_do_not_twist_the_table_tangential_ones_do():
    radial = _coil_torque_z(OFF)
    tangential = _coil_torque_z(_with_coils(OFF, lean="tangential"))
    # Tangential: 3 r F sin b = 3 * 0.12 m * 10 N * 0.707 = 2.5 N m per ampere.
    assert abs(tangential) == pytest.approx(3 * 0.12 * 10.0 * math.sqrt(0.5), rel=1e-6)
    assert abs(radial) < 1e-9


# --- 2. table modes as the thesis reports them -----------------------------------------


def test_only_the_horizontal_table_pair_is_in_band_on_the_tightened_table():
    tab = modes(build_model(OFF))
    table = [i for i, lab in enumerate(tab.labels) if lab.startswith("table")]
    inside = tab.in_band(500.0)
    in_band = [i for i in table if inside[i]]
    assert {tab.labels[i] for i in in_band} == {"table x", "table y"}
    assert np.all(np.abs(tab.frequencies_hz[in_band] - 225.0) < 5.0)
    assert np.all(tab.frequencies_hz[[i for i in table if not inside[i]]] > 600.0)
    text = tab.format(1000.0, nyquist_hz=500.0)
    assert "table modes in band: table" in text and "(4 of 6 above)" in text
    # The loose table keeps all six of its modes in band (in the CVIP band).
    loose = modes(build_model(OFF, table="loose"))
    loose_table = [i for i, lab in enumerate(loose.labels) if lab.startswith("table")]
    assert np.all(loose.in_band(500.0)[loose_table])


# --- 3. the roving sensor's cable --------------------------------------------------------


def _tendon(m: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, name)


def test_cable_is_a_spring_damper_to_the_world_and_absent_for_the_ideal_sensor():
    r = OFF.roving
    m = build_model(OFF, roving_position=12)
    for axis in "xyz":
        t = _tendon(m, f"roving_cable_{axis}")
        assert t >= 0
        assert m.tendon_stiffness[t] == pytest.approx(r.cable_stiffness)
        assert m.tendon_damping[t] == pytest.approx(r.cable_damping)
    # Rest length = the built length: the cable then carries k times the payload's ~1 mm
    # static sag (0.2 N), which moves the payload's equilibrium by only micrometres.
    z = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "payload_z")
    free = replace(OFF, roving=replace(r, cable_stiffness=0.0, cable_damping=0.0))
    m_free = build_model(free, roving_position=12)
    shift = (
        equilibrium_state(m).qpos[m.jnt_qposadr[z]]
        - equilibrium_state(m_free).qpos[m_free.jnt_qposadr[z]]
    )
    assert 0.0 < shift < 10e-6
    ideal = build_model(OFF, roving_position=12, roving_mass=0.0)
    assert _tendon(ideal, "roving_cable_x") < 0


def test_cable_damps_the_piston_mode_of_the_payload_it_sits_on_and_stays_stable():
    free = replace(OFF, roving=replace(OFF.roving, cable_stiffness=0.0, cable_damping=0.0))
    with_cable = modes(build_model(OFF, roving_position=8))
    without = modes(build_model(free, roving_position=8))
    piston = with_cable.find("payload z")[0]
    assert (
        with_cable.damping_ratios[piston]
        > 1.2 * without.damping_ratios[without.find("payload z")[0]]
    )
    # implicitfast at 1e-4 s: every discrete mode still decays, the band within 0.5 %.
    assert np.all(with_cable.discrete_damping_ratios > 0)
    assert with_cable.max_relative_error(500.0) < 0.005


# --- 4. manufacturing scatter -------------------------------------------------------------


def _pair_split(params: PlatformParams, label_a: str, label_b: str) -> float:
    tab = modes(build_model(params))
    fa = tab.frequencies_hz[tab.find(label_a)[0]]
    fb = tab.frequencies_hz[tab.find(label_b)[0]]
    return abs(fa / fb - 1.0)


def test_scatter_splits_the_degenerate_pairs_and_off_keeps_them_exact():
    assert _pair_split(OFF, "table x", "table y") < 1e-6
    default = PlatformParams()
    assert default.scatter.active and not ScatterParams.off().active
    assert _pair_split(default, "table x", "table y") > 3e-4
    assert _pair_split(default, "payload x", "payload y") > 1e-3


def test_scatter_is_seeded_and_small():
    a, b = ScatterParams(seed=3).draws(), ScatterParams(seed=3).draws()
    np.testing.assert_array_equal(a.stack_factors, b.stack_factors)
    c = ScatterParams(seed=4).draws()
    assert not np.array_equal(a.stack_factors, c.stack_factors)
    off = ScatterParams.off().draws()
    np.testing.assert_array_equal(off.suspension_factors, np.ones(6))
    np.testing.assert_array_equal(off.coil_angles_deg, np.zeros(3))
    assert np.all(np.abs(a.suspension_factors - 1.0) <= 3 * 0.01 + 1e-12)
    with pytest.raises(ValueError, match=r"ScatterParams\.relative"):
        ScatterParams(relative=-0.01)
    with pytest.raises(ValueError, match=r"ScatterParams\.seed"):
        ScatterParams(seed=-1)


def test_scatter_makes_the_table_twist_weakly_visible_at_the_centre():
    """By three-fold symmetry the centre triad cannot see the twist mode; scatter makes it
    weak rather than exactly zero (the elastic centre and coils sit slightly off)."""

    def twist_share_at_centre(params: PlatformParams) -> float:
        m = build_model(params)
        tab = modes(m)
        return tab.share(tab.find("table rz")[0], "table x") + tab.share(
            tab.find("table rz")[0], "table y"
        )

    assert twist_share_at_centre(OFF) < 1e-12
    assert 1e-8 < twist_share_at_centre(PlatformParams()) < 0.05


# --- 5. the triads' transverse sensitivity ----------------------------------------------


def _piezo_snr_at_the_reference_z(params: PlatformParams) -> float:
    """Variance of acc_1_z under the default piezo excitation over its noise variance.

    Position 8 (Table 2-1's experiment), 12 V RMS per stack with correlation 0.5
    (:class:`~cvip_sim.experiments.excitation.WhiteNoiseExcitation`), the sensor's white
    noise over the 500 Hz band; from the linear model, no simulation."""
    from control import frequency_response

    from cvip_sim.experiments.excitation import WhiteNoiseExcitation
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant

    exc = WhiteNoiseExcitation()
    freqs = np.arange(0.25, 500.0, 0.5)
    lin = linearize(Plant(params, roving_position=8), outputs=["acc_1_z"])
    h = frequency_response(lin[:, 3:6], 2 * np.pi * freqs).frdata[0]  # (3 stacks, f)
    rho = exc.correlation
    psd = exc.rms_piezo**2 / 500.0 * (rho * np.ones((3, 3)) + (1 - rho) * np.eye(3))
    variance = float(np.real(np.einsum("if,ij,jf->", h.conj(), psd, h))) * 0.5
    return variance / (params.accelerometer.noise_density**2 * 500.0)


def test_misaligned_triads_put_the_table_pair_into_the_reference_z_reading():
    """Thesis Table 2-1 identifies the reference z at 91 % from the piezo experiment. The
    stacks move the table centre 200 times less in z than in x, y, so aligned axes leave
    that reading at the sensor noise (VAF bound SNR / (1 + SNR) = 54 %; identified 48 %);
    the default 2 % transverse sensitivity gives SNR 18.5 (bound 95 %, identified 94 %)."""
    default = _piezo_snr_at_the_reference_z(PlatformParams())
    aligned = _piezo_snr_at_the_reference_z(
        replace(PlatformParams(), accelerometer=AccelerometerParams().aligned())
    )
    assert default > 10.0, default  # 91 %, the rig's value, needs about 10
    assert aligned < 2.0, aligned


def test_misalignment_is_validated_and_two_units_differ():
    acc = AccelerometerParams()
    tilt = [
        math.hypot(*np.radians(v[:2])) for v in (acc.misalignment_deg, acc.roving_misalignment_deg)
    ]
    np.testing.assert_allclose(tilt, 0.02, rtol=0.01)  # 2 % on each unit's z element
    assert acc.misalignment_of(1) == acc.misalignment_deg
    assert all(acc.misalignment_of(j) == acc.roving_misalignment_deg for j in range(2, 15))
    assert acc.aligned().misalignment_of(5) == (0.0, 0.0, 0.0)
    for bad in [(0.0, 1.0), (0.0, float("nan"), 0.0), (0.0, 20.0, 0.0), "abc", "123", 1.0]:
        with pytest.raises(ValueError, match=r"AccelerometerParams\.misalignment_deg"):
            AccelerometerParams(misalignment_deg=bad)
    # A list (as a JSON record gives back) becomes the same hashable tuple of floats.
    listed = AccelerometerParams(roving_misalignment_deg=[1, 0.5, 0])
    assert listed.roving_misalignment_deg == (1.0, 0.5, 0.0)
    assert hash(listed) == hash(AccelerometerParams(roving_misalignment_deg=(1.0, 0.5, 0.0)))
