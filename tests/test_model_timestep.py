"""The collocated piezo reading converges in the physics timestep (stack_forces' hold term).

MuJoCo's semi-implicit step misses the zero-order hold's half-step lag of the stack
extension; with ``SimulationParams(piezo_hold_correction=True)``
:func:`cvip_sim.sim.model.stack_forces` puts it back with ``+ k dt / 2 dL/dt`` (derivation
in its Notes; opt-in for now, see SimulationParams). Checked two ways: the linearised
pz_1 -> stack-1 force against the exact ZOH discretisation of the continuous (M, C, K)
model, and the plant's 1 kHz readings at dt = 1e-4 s against finer steps.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg
from test_plant_timestep import timestep_convergence

from cvip_sim.sim.model import (
    MODEL_FILE,
    build_model,
    equilibrium_state,
    physics_jacobians,
    sensor_slices,
    stack_forces,
)
from cvip_sim.sim.modes import mass_damping_stiffness
from cvip_sim.sim.params import PlatformParams, ScatterParams, SimulationParams
from cvip_sim.sim.resources import asset_path
from cvip_sim.sim.signal_chain import SignalChainConfig

# Scatter off: the stack constants are then exactly the parameters.
HOLD = PlatformParams(
    simulation=SimulationParams(piezo_hold_correction=True), scatter=ScatterParams.off()
)
FREQS = np.array([1.0, 5.0, 20.0, 50.0, 100.0, 200.0, 300.0, 400.0, 500.0])


def _tendon_jacobian(m, d) -> np.ndarray:
    """The dense (ntendon, nv) tendon Jacobian, on every supported MuJoCo.

    MuJoCo 4.2 stores ``d.ten_J`` sparse, with its row and column indices on the model;
    earlier releases stored it dense. MuJoCo's own converter does the sparse case.
    """
    if hasattr(m, "ten_J_rownnz"):
        out = np.zeros((m.ntendon, m.nv))
        mujoco.mju_sparse2dense(out, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        return out
    return np.asarray(d.ten_J).reshape(m.ntendon, m.nv)


def _transfer(a, b, c, d, z):
    return c @ np.linalg.solve(z * np.eye(a.shape[0]) - a, b) + d


@pytest.fixture(scope="module")
def stack_1_responses():
    """pz_1 -> stack-1 force per FREQS: exact ZOH, model as is, model without the term."""
    p = HOLD
    m = build_model(p)
    d = equilibrium_state(m)
    nv, dt = m.nv, m.opt.timestep
    k, c, kd = p.stacks.stiffness, p.stacks.damping, p.stacks.force_per_volt
    # Continuous model: M q'' + C q' + K q = kd J^T V, F = -k J q - c J q' + kd V.
    mass, damp, stiff = mass_damping_stiffness(m, d)
    jac = _tendon_jacobian(m, d)[0]
    minv = np.linalg.inv(mass)
    ac = np.block([[np.zeros((nv, nv)), np.eye(nv)], [-minv @ stiff, -minv @ damp]])
    bc = np.concatenate([np.zeros(nv), minv @ (kd * jac)])[:, None]
    cc = np.concatenate([-k * jac, -c * jac])[None]
    aug = np.zeros((2 * nv + 1, 2 * nv + 1))
    aug[: 2 * nv, : 2 * nv], aug[: 2 * nv, 2 * nv :] = ac, bc
    zoh = scipy.linalg.expm(aug * dt)
    az, bz = zoh[: 2 * nv, : 2 * nv], zoh[: 2 * nv, 2 * nv :]
    # Discrete model: physics_jacobians, then stack_forces' Jacobian on the sensordata.
    a, b, cs, ds = physics_jacobians(m, d)
    f0 = stack_forces(m, d.sensordata, np.zeros(m.nu))
    js = np.array(
        [
            stack_forces(m, d.sensordata + np.eye(m.nsensordata)[i], np.zeros(m.nu)) - f0
            for i in range(m.nsensordata)
        ]
    )
    jv = stack_forces(m, d.sensordata, np.eye(m.nu)[3]) - f0
    sl = sensor_slices(m)
    raw = np.zeros(m.nsensordata)
    raw[sl["stack_1_length"]], raw[sl["stack_1_velocity"]] = -k, -c
    out = {"zoh": [], "model": [], "raw": []}
    for f in FREQS:
        z = np.exp(2j * np.pi * f * dt)
        out["zoh"].append(_transfer(az, bz, cc, np.array([[kd]]), z)[0, 0])
        for name, row in (("model", js[:, 0]), ("raw", raw)):
            h = _transfer(a, b[:, 3:4], row[None] @ cs, row[None] @ ds[:, 3:4] + kd, z)
            out[name].append(h[0, 0])
        assert jv[0] == pytest.approx(kd)
    return {key: np.array(v) for key, v in out.items()} | {"blocked": kd}


def test_collocated_reading_is_a_small_residue_of_the_blocked_force(stack_1_responses):
    r = stack_1_responses
    share = np.abs(r["zoh"]) / r["blocked"]
    assert np.all(share[FREQS <= 300] < 0.11), share  # 0.03 % at 1 Hz .. 10 % at 300 Hz


def test_linearised_reading_matches_the_exact_zero_order_hold(stack_1_responses):
    """Measured |H_model / H_zoh - 1|: 0.64 % (1-20 Hz), 1.1 % (100 Hz), 4.3 % (500 Hz)."""
    r = stack_1_responses
    err = np.abs(r["model"] / r["zoh"] - 1.0)
    assert np.all(err[FREQS <= 100] < 0.015), err
    assert np.all(err < 0.05), err


def test_reading_without_the_hold_term_misses_the_zero_order_hold(stack_1_responses):
    """Tendon force alone, k (L0 - L) - c dL/dt + k d V: 89-99 % off (the old model)."""
    r = stack_1_responses
    err = np.abs(r["raw"] / r["zoh"] - 1.0)
    assert np.all(err > 0.85), err


def test_hold_term_is_k_dt_over_2_when_asked_and_absent_for_rk4():
    p = PlatformParams()
    cases = (
        (False, "implicitfast", 0.0),
        (True, "implicitfast", 0.5 * p.stacks.stiffness * 1e-4),
        (True, "rk4", 0.0),
    )
    for hold, integrator, lead in cases:
        sim = SimulationParams(timestep=1e-4, integrator=integrator, piezo_hold_correction=hold)
        m = build_model(PlatformParams(simulation=sim, scatter=ScatterParams.off()))
        d = mujoco.MjData(m)  # the force is affine: any state will do (no RK4 statics)
        mujoco.mj_forward(m, d)
        sl = sensor_slices(m)
        bumped = d.sensordata.copy()
        bumped[sl["stack_2_velocity"]] += 1e-3
        df = stack_forces(m, bumped, d.ctrl) - stack_forces(m, d.sensordata, d.ctrl)
        np.testing.assert_allclose(df, [0.0, 1e-3 * (lead - p.stacks.damping), 0.0], atol=1e-9)
        assert m.opt.integrator == getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")


def test_hold_correction_must_be_a_bool_and_the_model_must_carry_it():
    with pytest.raises(TypeError, match="piezo_hold_correction"):
        SimulationParams(piezo_hold_correction=1)
    spec = mujoco.MjSpec.from_file(str(asset_path(MODEL_FILE)))
    spec.delete(spec.numeric("piezo_hold_correction"))
    m = spec.compile()
    with pytest.raises(KeyError, match="piezo_hold_correction"):
        stack_forces(m, np.zeros(m.nsensordata), np.zeros(m.nu))


@pytest.mark.slow
def test_piezo_readings_converge_at_the_default_timestep():
    """2 s white noise on the piezos, RMS error of the 1 kHz readings (deviation from rest).

    Measured with the hold term: Butterworth chain 3.0 % at 1e-4 s (75 % without),
    FIR chain 2.5 % (169 %), 0.5 % at 5e-5 s; the 2.5e-5 s reference is 0.08 % from
    1.25e-5 s (9-14 % without). Accelerometer channels are not affected (7-13 %, see
    tests/test_plant_timestep.py).
    """
    butter = SignalChainConfig.butterworth()
    assert np.all(timestep_convergence(butter, 1e-4, params=HOLD)[:3] < 0.05)
    assert np.all(timestep_convergence(SignalChainConfig(), 1e-4, params=HOLD)[:3] < 0.05)
    fine = timestep_convergence(butter, 2.5e-5, 1.25e-5, seconds=1.0, params=HOLD)
    assert np.all(fine[:3] < 0.005), fine
