"""The ground truth is the acceleration averaged over the control periods (issue #2).

The table is stiff (modes 228-400 Hz) and the DA converter's staircase rings it at every
force step; a point sample at the control rate keeps that ripple, in step with the drive,
and aliases it to the drive frequency. So does the velocity sampled at ``t_k``, and with
it the plain period mean ``(v(t_k) - v(t_{k-1})) / T``. The truth is the difference of
the periods' mean velocities, ``(vbar_k - vbar_{k-1}) / T``: under a slow coil sine it is
``-w^2 x`` of the table (see the module docstring of :mod:`cvip_sim.sim.plant`).

These checks run behind the FIR chain (:meth:`SignalChainConfig.fir`), whose reconstruction
leaves the most staircase ripple, so that the wrong truths visibly alias (the plain period
mean under the 2 Hz sine: -17 %; behind the default Butterworth and analogue smoothing
only -2.8 %). The truth itself does not depend on the chain; the default chain's triad
against it: tests/test_signal_chain_aliasing.py.
"""

from __future__ import annotations

from dataclasses import replace

import control
import mujoco
import mujoco.rollout
import numpy as np
import pytest
from peaks import peak_of_kind

from cvip_sim.sim.chain_stages import ReconstructionStage
from cvip_sim.sim.linearize import linearize
from cvip_sim.sim.params import STANDARD_GRAVITY, PlatformParams
from cvip_sim.sim.plant import TRUTH_COMPONENTS, Plant
from cvip_sim.sim.signal_chain import SignalChainConfig
from cvip_sim.sim.truth import truth_from_moments, truth_moments

F_SINE = 2.0  # Hz
AMP = 0.2  # A, on all three coils (common mode: mostly z)
QUIET = SignalChainConfig.fir(noise=False, quantisation=False)


def _plant(timestep: float = 1e-4) -> Plant:
    p = PlatformParams()
    return Plant(replace(p, simulation=replace(p.simulation, timestep=timestep)), chain=QUIET)


def _sine_record(plant: Plant, n: int = 2000):
    t = np.arange(n) / plant.control_rate
    u = np.zeros((n, 6))
    u[:, :3] = AMP * np.sin(2 * np.pi * F_SINE * t)[:, None]
    return plant.run(u)


def _phasor(t: np.ndarray, x: np.ndarray) -> complex:
    """Complex 2 Hz component ``c`` of ``x ~ m + Re(c e^{j w t})`` (least squares)."""
    return _phasor_at(t, x, F_SINE)


def _phasor_at(t: np.ndarray, x: np.ndarray, f: float) -> complex:
    """Complex ``f`` component ``c`` of ``x ~ m + Re(c e^{j w t})`` (least squares)."""
    w = 2 * np.pi * f
    basis = np.column_stack([np.ones(t.size), np.cos(w * t), np.sin(w * t)])
    coef = np.linalg.lstsq(basis, x, rcond=None)[0]
    return complex(coef[1], -coef[2])


def _step_velocities(plant: Plant, rec, site: str) -> np.ndarray:
    """World linear velocity of ``site`` after every physics step of ``rec``'s run.

    A raw rollout under the plant's commands (reconstruction, one converter clock of DA
    latency, S steps per converter sample); the site's Jacobian at the equilibrium
    (the motion is micrometres: the change of the Jacobian is of relative order 1e-6).
    """
    model = plant.model
    w = ReconstructionStage(plant.chain, np.zeros(model.nu)).process(rec.u)
    ctrl = np.repeat(np.concatenate([np.zeros((1, model.nu)), w[:-1]]), plant.substeps, axis=0)
    state, _ = mujoco.rollout.rollout(model, mujoco.MjData(model), plant._x0[None], ctrl[None])
    qvel = state[0, :, 1 + model.nq : 1 + model.nq + model.nv]
    return qvel @ _site_jacobian(plant, site, plant.equilibrium_qpos).T


def _site_jacobian(plant: Plant, site: str, qpos: np.ndarray) -> np.ndarray:
    model = plant.model
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac, None, model.site(site).id)
    return jac


def _site_height(plant: Plant, rec, site: str) -> np.ndarray:
    """World z of ``site`` at every ``t_k`` of ``rec``."""
    model = plant.model
    data = mujoco.MjData(model)
    sid = model.site(site).id
    z = np.empty(rec.time.size)
    for k in range(rec.time.size):
        data.qpos[:] = rec.qpos[k]
        mujoco.mj_kinematics(model, data)
        z[k] = data.site_xpos[sid, 2]
    return z


@pytest.fixture(scope="module")
def sine():
    plant = _plant()
    return plant, _sine_record(plant)


def test_truth_is_the_kinematic_acceleration_under_a_slow_coil_sine(sine):
    """Cold plate a_z under a 0.2 A common-mode 2 Hz coil sine (second second).

    Measured (2 Hz amplitude, m/s^2): truth 2.678e-5; kinematic from the period-mean
    velocities 2.652e-5 and ``-w^2 x`` 2.652e-5 (the truth is +1.0 % high: the
    accelerometer sensors read the explicit acceleration, implicitfast advances the
    velocity with the damping-corrected one; +0.25 % at dt = 2.5e-5 s). Aliased readings:
    from the velocities at ``t_k``, i.e. the plain period mean, 2.196e-5 (-17 %); the
    point sample at the hold's mid-point 1.617e-3.
    """
    plant, rec = sine
    n, steps = rec.time.size, plant.steps_per_sample
    half = slice(n // 2, n)
    t = rec.time[half]
    T = 1.0 / plant.control_rate
    a_z = rec.cold_plate_acc[:, 5]
    np.testing.assert_allclose(a_z[0], STANDARD_GRAVITY, rtol=1e-12)  # t_0: at rest
    truth = _phasor(t, a_z[half])
    v_z = _step_velocities(plant, rec, "cold_plate")[:, 2]  # after steps 0 .. n L - 1
    vbar = v_z.reshape(n, steps).mean(axis=1)  # the period ending at t_{k+1}
    kinematic = np.diff(vbar) / T + STANDARD_GRAVITY  # at t_2 .. t_n
    kin = _phasor(t, kinematic[n // 2 - 2 : n - 2])
    assert abs(truth - kin) < 0.05 * abs(kin), (truth, kin)
    # -w^2 x, x at t_k; the truth is centred one period earlier.
    w = 2 * np.pi * F_SINE
    analytic = -(w**2) * _phasor(t, _site_height(plant, rec, "cold_plate")[half])
    analytic *= np.exp(-1j * w * T)
    assert abs(truth - analytic) < 0.05 * abs(analytic), (truth, analytic)
    # The velocity sampled at t_k carries the staircase's in-step ripple: its differences
    # (the plain period mean of the acceleration) alias it to 2 Hz.
    point = np.diff(v_z[steps - 1 :: steps]) / T + STANDARD_GRAVITY
    aliased = _phasor(t, point[n // 2 - 1 : n - 1])
    assert abs(aliased - analytic) > 0.1 * abs(analytic), (aliased, analytic)


def test_truth_converges_in_the_timestep(sine):
    """2 Hz component of the truth a_z at dt = 1e-4 s and 2.5e-5 s (second second).

    Measured: cold plate 2.678e-5 and 2.658e-5 m/s^2 (0.75 %, the implicitfast
    damping term's dt), POI 2.6949e-5 at both. The plain period mean converged too, to the
    aliased 2.19e-5: convergence alone does not make a truth.
    """
    _, rec = sine
    fine = _sine_record(_plant(2.5e-5))
    half = slice(rec.time.size // 2, None)
    for name in ("cold_plate_acc", "poi_acc"):
        coarse_c = _phasor(rec.time[half], getattr(rec, name)[half, 5])
        fine_c = _phasor(fine.time[half], getattr(fine, name)[half, 5])
        assert abs(coarse_c - fine_c) < 0.02 * abs(fine_c), (name, coarse_c, fine_c)


def test_linearized_truth_reproduces_the_plant():
    """linearize's truth outputs against Plant.run on the same random input.

    Tolerance 1e-4 of the peak of the channel's kind (angular or linear acceleration of
    the same body): what is left is the finite-difference Jacobians of
    ``mjd_transitionFD`` (relative ~1e-6 of the motion) and the plant's second-order
    nonlinearity at micrometre amplitudes; measured 3.0e-7 .. 3.0e-6. Per kind, not per
    channel: with radially leaning coils only the manufacturing scatter drives the
    twist, so alpha_z is ~1e-3 of alpha_x/y and its own peak would turn the same absolute
    error into 1.8e-4.
    """
    plant = Plant(chain=SignalChainConfig(noise=False, quantisation=False, adc_range=False))
    rng = np.random.default_rng(7)
    n = 400
    u = np.column_stack([5e-3 * rng.standard_normal((n, 3)), 0.2 * rng.standard_normal((n, 3))])
    names = [f"{b}_{c}" for b in ("cold_plate", "poi") for c in TRUTH_COMPONENTS]
    sys = linearize(plant, outputs=names)
    rec = plant.run(u)
    got = np.hstack([rec.cold_plate_acc, rec.poi_acc])
    dev = got - got[0]
    lin = control.forced_response(sys, U=u.T).outputs.T
    err = np.abs(lin - dev).max(axis=0) / peak_of_kind(np.abs(dev).max(axis=0), names)
    assert err.max() < 1e-4, dict(zip(names, err, strict=True))
    np.testing.assert_array_equal(sys.D, 0.0)


def test_linearized_transmissibility_is_one_below_the_suspension():
    """POI a_z over cold-plate a_z from common-mode coil current, 0.5-2 Hz, chain on and
    off: the payload follows the table far below its 14-18 Hz piston mode.

    Measured: 0.991, 0.994, 1.006 (both models); the point sample at the hold's
    mid-point gave 0.004-0.017 (chain) and 0.06-0.22 (no chain), the plain period mean
    1.20 and 2.42.
    """
    plant = _plant()
    freqs = np.array([0.5, 1.0, 2.0])
    for chain in (True, False):
        sys = linearize(plant, signal_chain=chain, outputs=["cold_plate_a_z", "poi_a_z"])
        z = np.exp(2j * np.pi * freqs / plant.control_rate)
        h = np.array([sys(zi)[:, :3].sum(axis=1) for zi in z])
        np.testing.assert_allclose(np.abs(h[:, 1] / h[:, 0]), 1.0, atol=0.02)


@pytest.mark.parametrize("steps", [10, 40])
def test_truth_moments_branches_agree_bit_for_bit(steps):
    """Few copies (one accumulate call) and many periods (row by row) do the same
    additions in the same order: Plant.run and PlantBatch rely on it."""
    rng = np.random.default_rng(steps)
    block = 9.8 + rng.standard_normal((40, steps, 12))
    rest = 9.8 + 1e-3 * rng.standard_normal(12)
    p_many, q_many = truth_moments(block, rest)
    assert block.shape[0] * block.shape[2] > 256  # the row-by-row branch
    for k in range(block.shape[0]):
        p_one, q_one = truth_moments(block[k : k + 1], rest)
        np.testing.assert_array_equal(p_one[0], p_many[k])
        np.testing.assert_array_equal(q_one[0], q_many[k])
    dev = block - rest
    np.testing.assert_allclose(p_many, dev.sum(axis=1), rtol=1e-12, atol=1e-12)
    ramp = np.arange(steps)[None, :, None]
    np.testing.assert_allclose(q_many, (ramp * dev).sum(axis=1), rtol=1e-12, atol=1e-11)
    # The triangular mean of a constant reading is that reading.
    flat = np.full((3, steps, 12), 2.5)
    p, q = truth_moments(flat, rest)
    np.testing.assert_allclose(truth_from_moments(q, p, q, rest, steps), 2.5, rtol=1e-14)


def test_truth_follows_the_full_rate_line_under_a_sine():
    """A 20 Hz sine, 1 V on the three piezos for the POI and 0.1 A on the three voice coils
    for the cold plate: the 20 Hz line of the truth (its one-period delay removed) against
    that of the 10 kHz step readings.

    Measured: 0.2 % off the line for the POI (the point sample at the hold's mid-point
    read 3.04 times it: the stacks' staircase ripple, aliased), 3.8 % for the cold plate.
    There the hold's images at 1 kHz -/+ 20 Hz (sinc ~0.02 of the line) ride the table's
    800 Hz piston, which lifts them ~(980 / 20)^2 over the stiffness-controlled 20 Hz
    response, and the two-period mean passes ~4e-4 of them folded onto 20 Hz, coherent with
    the line: ~2-4 %, the physics of a stiff table sampled at 1 kHz, not an estimator
    error (with the previous 400 Hz piston 0.2 %). Hence 5 % there. The cold plate is
    driven by the coils: under the piezos its 20 Hz line is only the reaction through the
    suspension (3.4e-7 m/s^2, 4000 times below the POI's).
    """
    plant = _plant()
    n, f = 2000, 20.0
    t = np.arange(n) / plant.control_rate
    model = plant.model
    wT = 2 * np.pi * f / plant.control_rate
    cases = (("poi", slice(3, 6), 1.0, 0.02), ("cold_plate", slice(0, 3), 0.1, 0.05))
    for name, cols, amp, tol in cases:
        u = np.zeros((n, 6))
        u[:, cols] = amp * np.sin(2 * np.pi * f * t)[:, None]
        rec = plant.run(u)
        w = ReconstructionStage(plant.chain, np.zeros(model.nu)).process(u)
        ctrl = np.concatenate([np.zeros((1, model.nu)), w[:-1]])  # S = 1 at dt = 1e-4 s
        _, sens = mujoco.rollout.rollout(model, mujoco.MjData(model), plant._x0[None], ctrl[None])
        t_step = np.arange(sens.shape[1]) * model.opt.timestep
        late, late_k = t_step >= 1.0, t >= 1.0
        col = plant._truth_index[name][5]
        line = _phasor_at(t_step[late], sens[0, late, col], f)
        got = _phasor_at(t[late_k], getattr(rec, f"{name}_acc")[late_k, 5], f) * np.exp(1j * wT)
        assert abs(got - line) < tol * abs(line), (name, got, line)
