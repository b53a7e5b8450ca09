"""Model-based metrics: the feedback interconnection, stability, pole damping, dominant modes."""

from __future__ import annotations

import control
import numpy as np
import pytest

from cvip_sim.control.metrics import loops

DT = 1e-3


def _mode(f_hz: float, zeta: float, gain: float = 1.0) -> control.StateSpace:
    w = 2 * np.pi * f_hz
    cont = control.ss(control.tf([gain * w**2], [1.0, 2 * zeta * w, w**2]))
    return control.sample_system(cont, DT, method="zoh")


def _plant() -> control.StateSpace:
    """Two inputs (w disturbance, u actuator), two outputs (y sensor, z performance)."""
    rng = np.random.default_rng(0)
    g = control.append(_mode(16, 0.01), _mode(30, 0.02), _mode(80, 0.05))
    a = np.asarray(g.A)
    n = a.shape[0]
    b = rng.standard_normal((n, 2)) * 0.1
    c = rng.standard_normal((2, n))
    d = np.array([[0.0, 0.3], [0.1, 0.0]])
    return control.ss(a, b, c, d, DT, inputs=["w", "u"], outputs=["y", "z"])


def test_interconnection_matches_python_control_positive_feedback():
    plant = _plant()
    ctrl = control.ss(
        [[0.9]], [[0.5]], [[0.2]], [[0.4]], DT, inputs=["y"], outputs=["u"], name="k"
    )
    loop = loops.feedback_interconnection(plant, ctrl)
    assert list(loop.input_labels) == ["w"]
    assert list(loop.output_labels) == ["y", "z", "cmd:u"]
    # Reference, frequency by frequency: u = K y, y = G_yw w + G_yu u.
    for f in (3.0, 16.0, 31.0, 200.0):
        zf = np.exp(1j * 2 * np.pi * f * DT)
        g = plant(zf)
        k = ctrl(zf)
        u = k * g[0, 0] / (1 - k * g[0, 1])
        y = g[0, 0] + g[0, 1] * u
        z = g[1, 0] + g[1, 1] * u
        np.testing.assert_allclose(loop(zf)[:, 0], [y, z, u], rtol=1e-9)
    assert loop.nstates == plant.nstates + ctrl.nstates


def test_interconnection_of_a_static_gain_controller():
    # A stateless controller (0 states) has empty A/B/C; closing it must work and equal
    # the frequency-by-frequency reference.
    plant = _plant()
    gain = 0.4
    ctrl = control.ss(
        np.zeros((0, 0)),
        np.zeros((0, 1)),
        np.zeros((1, 0)),
        [[gain]],
        DT,
        inputs=["y"],
        outputs=["u"],
    )
    loop = loops.feedback_interconnection(plant, ctrl)
    assert loop.nstates == plant.nstates
    for f in (3.0, 16.0, 200.0):
        zf = np.exp(1j * 2 * np.pi * f * DT)
        g = plant(zf)
        u = gain * g[0, 0] / (1 - gain * g[0, 1])
        np.testing.assert_allclose(loop(zf)[2, 0], u, rtol=1e-9)


def test_interconnection_refuses_unknown_ports_ill_posed_loops_and_dt_mismatch():
    plant = _plant()
    wrong = control.ss([], [], [], [[1.0]], DT, inputs=["nope"], outputs=["u"])
    with pytest.raises(KeyError, match="nope"):
        loops.feedback_interconnection(plant, wrong)
    # D_yu = 0.3, so a static K = 1 / 0.3 makes I - K D_yu singular.
    algebraic = control.ss([], [], [], [[1 / 0.3]], DT, inputs=["y"], outputs=["u"])
    with pytest.raises(ValueError, match="ill-posed"):
        loops.feedback_interconnection(plant, algebraic)
    other_dt = control.ss([], [], [], [[0.1]], 2 * DT, inputs=["y"], outputs=["u"])
    with pytest.raises(ValueError, match="dt"):
        loops.feedback_interconnection(plant, other_dt)


def test_pole_frequency_damping_inverts_the_zoh_map():
    w, zeta = 2 * np.pi * 16.0, 0.05
    s = -zeta * w + 1j * w * np.sqrt(1 - zeta**2)
    f, z = loops.pole_frequency_damping(np.exp(np.array([s]) * DT), DT)
    assert f[0] == pytest.approx(16.0)
    assert z[0] == pytest.approx(0.05)


def test_stability_verdict_from_poles():
    stable = loops.stability(np.array([0.5, 0.9 + 0.1j, 0.9 - 0.1j]), DT)
    assert stable.stable and stable.unstable_poles == 0
    assert stable.spectral_radius == pytest.approx(abs(0.9 + 0.1j))
    bad = loops.stability(np.array([0.5, 1.01 * np.exp(0.2j), 1.01 * np.exp(-0.2j)]), DT)
    assert not bad.stable and bad.unstable_poles == 2
    assert bad.worst_damping < 0
    assert bad.worst_frequency_hz == pytest.approx(abs(np.log(1.01) + 0.2j) / (2 * np.pi * DT))


def test_dominant_modes_ignore_a_pole_cancelled_from_the_path():
    # The 16 Hz mode appears twice with opposite sign (an internal model cancelling the
    # plant): it is a closed-loop eigenvalue but invisible on the path; the band's
    # dominant mode must be the 18 Hz one that remains.
    lightly = _mode(16, 0.01)
    cancelled = control.parallel(lightly, -lightly)
    visible = _mode(18, 0.2, gain=0.5)
    sys = control.parallel(cancelled, visible)
    sys = control.ss(sys.A, sys.B, sys.C, sys.D, DT, inputs=["w"], outputs=["z"])
    pole16 = np.linalg.eigvals(lightly.A)[0]
    assert np.sum(np.abs(np.linalg.eigvals(sys.A) - pole16) < 1e-9) == 2
    (mode,) = loops.dominant_modes(sys, [(10.0, 25.0)])
    assert mode.frequency_hz == pytest.approx(18.0, rel=1e-6)
    assert mode.damping == pytest.approx(0.2, rel=1e-6)
    empty = loops.dominant_modes(sys, [(100.0, 200.0)])[0]
    assert np.isnan(empty.frequency_hz) and empty.peak == 0.0
    with pytest.raises(KeyError, match="unknown input"):
        loops.dominant_modes(sys, [(10.0, 25.0)], inputs=["x"])
    with pytest.raises(ValueError, match="band"):
        loops.dominant_modes(sys, [(25.0, 10.0)])
