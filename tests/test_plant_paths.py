"""Open-loop records and closed-loop stepping: same numbers, seeded noise, the 2-sample delay."""

from __future__ import annotations

import control
import mujoco
import mujoco.rollout
import numpy as np
import pytest

from cvip_sim.sim.chain_stages import ReconstructionStage
from cvip_sim.sim.linearize import linearize
from cvip_sim.sim.params import AccelerometerParams, PlatformParams, SimulationParams
from cvip_sim.sim.plant import INPUT_NAMES, TRUTH_COMPONENTS, Plant
from cvip_sim.sim.signal_chain import SignalChainConfig


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant(roving_position=9)


def _white(n: int, seed: int = 0, vc: float = 0.2, pz: float = 5.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([vc * rng.standard_normal((n, 3)), pz * rng.standard_normal((n, 3))])


def _readings(obj) -> np.ndarray:
    return np.concatenate([obj.y_ref, obj.y_rov, obj.cold_plate_acc, obj.poi_acc], axis=-1)


def test_open_and_closed_loop_agree(plant):
    u = _white(400)
    rec = plant.run(u, seed=5)
    first = plant.reset(seed=5)
    steps = [first] + [plant.step(u[k]) for k in range(u.shape[0] - 1)]
    closed = np.array([_readings(s) for s in steps])
    scale = np.max(np.abs(_readings(rec)), axis=0)
    np.testing.assert_allclose(closed, _readings(rec), rtol=0, atol=1e-9 * scale.max())
    np.testing.assert_allclose(np.array([s.qpos for s in steps]), rec.qpos, rtol=0, atol=1e-15)
    np.testing.assert_allclose([s.time for s in steps], rec.time, atol=1e-12)


def test_chunking_does_not_change_the_record():
    u = _white(300, seed=1)
    whole = Plant(roving_position=3).run(u, seed=2)
    # 2 000 physics steps per rollout call: 20 control samples per chunk, 15 chunks.
    chunked = Plant(roving_position=3, chunk_steps=2_000).run(u, seed=2)
    np.testing.assert_array_equal(_readings(chunked), _readings(whole))
    serial = Plant(roving_position=3, chunk_steps=2_000, overlap_chunks=False).run(u, seed=2)
    np.testing.assert_array_equal(_readings(serial), _readings(whole))


def test_noise_is_seeded(plant):
    u = _white(100, seed=3)
    a = plant.run(u, seed=11)
    b = plant.run(u, seed=11)
    c = plant.run(u, seed=12)
    np.testing.assert_array_equal(a.y_ref, b.y_ref)
    assert not np.array_equal(a.y_ref, c.y_ref)
    # Ground truth carries no sensor noise.
    np.testing.assert_array_equal(a.poi_acc, c.poi_acc)
    gen = plant.run(u, seed=np.random.default_rng(11))
    np.testing.assert_array_equal(gen.y_ref, a.y_ref)


def test_record_names_units_and_readonly(plant):
    rec = plant.run(np.zeros((5, 6)), seed=0)
    assert rec.input_names == INPUT_NAMES
    assert rec.ref_names == ("piezo_1", "piezo_2", "piezo_3", "acc_1_x", "acc_1_y", "acc_1_z")
    assert rec.rov_names == ("acc_9_x", "acc_9_y", "acc_9_z")
    assert rec.ref_units == ("V",) * 3 + ("m/s^2",) * 3
    assert rec.y_ref.shape == (5, 6) and rec.y_rov.shape == (5, 3)
    assert rec.cold_plate_acc.shape == (5, 6) and rec.qpos.shape == (5, plant.model.nq)
    with pytest.raises(ValueError):
        rec.y_ref[0, 0] = 1.0
    exp = rec.to_experiment(phase="piezo")
    assert exp.position == 9 and exp.phase == "piezo"
    np.testing.assert_array_equal(exp.y_rov, rec.y_rov)


def test_at_rest_readings_gravity_and_blocked_preload():
    cfg = SignalChainConfig(noise=False, quantisation=False)
    aligned = PlatformParams(accelerometer=AccelerometerParams().aligned())
    rec = Plant(aligned, roving_position=8, chain=cfg).run(np.zeros((20, 6)))
    np.testing.assert_allclose(rec.y_ref[:, 5], 9.80665, rtol=1e-6)  # acc_1_z reads +g
    np.testing.assert_allclose(rec.y_rov[:, 2], 9.80665, rtol=1e-6)
    np.testing.assert_allclose(rec.y_ref[:, :3], 0.0, atol=1e-9)  # charge amp blocks DC
    np.testing.assert_allclose(rec.cold_plate_acc[:, 5], 9.80665, rtol=1e-6)
    # Without the charge amplifier the piezo sensor reads the static preload.
    raw = Plant(chain=cfg.without("charge_amplifier")).run(np.zeros((3, 6)))
    assert np.all(np.abs(raw.y_ref[:, :3]) > 0.5)


def test_no_roving_position_gives_empty_roving_outputs():
    rec = Plant().run(np.zeros((4, 6)), seed=0)
    assert rec.y_rov.shape == (4, 0) and rec.rov_names == () and rec.position is None


def _xcorr(y: np.ndarray, x: np.ndarray, max_lag: int) -> np.ndarray:
    y = y - y.mean()
    x = x - x.mean()
    n = x.size
    return np.array([np.dot(y[lag:], x[: n - lag]) for lag in range(max_lag + 1)])


def test_chain_delays_the_response_by_two_samples():
    """Thesis 2-2-9: every actuator-sensor pair showed a 2-sample input-output delay.

    White noise on one actuator: the cross-correlation with the sensors it drives (an
    estimate of the impulse response) is negligible at lags 0 and 1 and starts at lag 2;
    the ideally sampled plant (no filters) responds from lag 1 already. Voice coil 1 is
    checked on the centre triad's y and z (the radially leaning coil at 90 deg pushes
    along y and up; acc_1_x only sees it through the scatter, peak 3.3e-3 against
    1.35 m/s^2 on acc_1_y), piezo actuator 1 on the three piezo sensors. Why not coil 1
    on the piezo sensors: the stacks see the coil only through the 224.5 Hz horizontal
    pair's rocking, whose in-band response builds up over 4 samples (ideal sampling:
    0.15 / 0.16 / 0.49 / 1 of its peak at lags 1-4; with the 300-400 Hz table modes of
    before it peaked at lag 2) since the table's twist, rocking and piston now sit above
    Nyquist (642-825 Hz) and the anti-alias filters remove them; lag 2 then holds 0.07 of
    the peak, below what N = 3000 resolves.
    (The peak itself comes later, at lag 3 or beyond, because the plant's own impulse
    response is not a spike.)
    """
    n = 12000
    noise = np.random.default_rng(4).standard_normal(n)
    for actuator, amplitude, channels in (
        (0, 0.3, (4, 5)),  # voice coil 1 -> acc_1_y, acc_1_z
        (3, 5.0, (0, 1, 2)),  # piezo actuator 1 -> piezo_1..3
    ):
        u = np.zeros((n, 6))
        u[:, actuator] = amplitude * noise
        chained = Plant(chain=SignalChainConfig(quantisation=False)).run(u, seed=0).y_ref
        ideal = Plant(chain=SignalChainConfig.ideal(charge_amplifier=True)).run(u).y_ref
        for channel in channels:
            c = np.abs(_xcorr(chained[:, channel], u[:, actuator], 8))
            c /= c.max()
            # Lags 0 and 1 hold only the estimate's scatter (<= 0.054 of the peak at
            # N = 12000; at N = 3000 the ringing of the lightly damped 224 Hz pair, table
            # x/y zeta 0.004 since issue 17, put 0.19 at lag 1 of coil 1 -> acc_1_y, against
            # <= 0.08 at zeta 0.02). Lag 2 holds 0.32 / 0.42 (coil 1 -> acc_1_y / z) and
            # 0.80 / 0.32 / 0.32 (piezo actuator 1 -> piezo_1..3) through the default
            # Butterworth chain.
            assert c[0] < 0.15 and c[1] < 0.15 and c[2] > 0.2, (actuator, channel, c)
            c_ideal = np.abs(_xcorr(ideal[:, channel], u[:, actuator], 8))
            # Lag 1: 0.12 / 0.10 (acc_1_y / z; the triads read the hold's mid-point, half
            # the force step of u_k lands at t_{k+1}) and 0.55 / 0.36 / 0.37 (piezo).
            assert c_ideal[1] > 0.1 * c_ideal.max(), (actuator, channel, c_ideal / c_ideal.max())
    # The same with an impulse and no noise: y_0 is untouched (strictly proper).
    cfg = SignalChainConfig(noise=False, quantisation=False)
    imp = np.zeros((6, 6))
    imp[0, 0] = 1.0
    resp = np.abs(Plant(chain=cfg).run(imp).y_ref - Plant(chain=cfg).run(np.zeros((6, 6))).y_ref)
    assert np.all(resp[0] == 0.0)
    # Lag 1 against the peak of its kind (piezo sensors, triad): the filters' skirt of the
    # response's first millisecond (1.2 % of the peak for a plant that merely scaled the
    # held force; the modes' build-up makes the peaks larger). acc_1_z against its
    # own peak would give 3.5 %: its lag-1 skirt is as large as before the stiffer table
    # (7.9e-3 m/s^2, was 9.4e-3) but its peak over these 6 samples fell from 1.08 to
    # 0.23 m/s^2 (the table's piston moved from 400 to 803 Hz, 4x stiffer and above
    # Nyquist). Measured: triad 0.99 % (acc_1_y) and 0.69 % (acc_1_z) of 1.14 m/s^2,
    # piezo <= 0.07 % of 0.026 V.
    peak = resp.max(axis=0)
    kind = np.repeat([peak[:3].max(), peak[3:].max()], 3)
    assert np.all(resp[1] < 0.01 * kind), resp[1] / kind
    # Lag 2 against each channel's own peak: 7.0-41 % (piezo_3 least, see above).
    assert np.all(resp[2] > 0.05 * peak), resp[2] / peak


def test_physics_finer_than_the_converters():
    """At 20 kHz physics the converters still run at 10 kHz (two steps per sample)."""
    params = PlatformParams(simulation=SimulationParams(timestep=5e-5))
    quiet = SignalChainConfig(noise=False, quantisation=False, adc_range=False)
    fine = Plant(params, roving_position=4, chain=quiet)
    assert fine.substeps == 2 and fine.steps_per_sample == 20
    u = _white(150, seed=6, vc=0.005, pz=0.2)
    rec = fine.run(u)
    steps = [fine.reset()] + [fine.step(u[k]) for k in range(u.shape[0] - 1)]
    closed = np.array([_readings(s) for s in steps])
    np.testing.assert_allclose(closed, _readings(rec), rtol=0, atol=1e-9)
    # The 1 kHz linear model follows the same timing, the truth's two periods of L = R S
    # = 20 steps included.
    truth = [f"{b}_{c}" for b in ("cold_plate", "poi") for c in TRUTH_COMPONENTS]
    names = list(fine.ref_names + fine.rov_names) + truth
    sys = linearize(fine, outputs=names)
    rest = _readings(fine.run(np.zeros((1, 6))))[0]

    def misfit(record, inputs: np.ndarray) -> np.ndarray:
        dev = _readings(record) - rest
        lin = control.forced_response(sys, U=inputs.T).outputs.T
        return np.abs(lin - dev).max(axis=0) / np.abs(dev).max(axis=0)

    full, half = misfit(rec, u), misfit(fine.run(0.5 * u), 0.5 * u)
    twist = np.array([n.endswith("alpha_z") for n in names])
    assert full[~twist].max() < 1e-4, full
    # The twist rates, which the symmetric inputs hardly drive, carry the rotation's
    # second-order kinematics (the rocking's angles), which no linear model holds: their
    # misfit halves with the amplitude (measured 3.3e-4 / 6.2e-5 at full amplitude, 1.6e-4
    # / 3.2e-5 at half), where a timing error would stay put.
    assert full[twist].max() < 1e-3 and np.all(half[twist] < 0.6 * full[twist]), (full, half)


def test_table_and_roving_mass_reach_the_model():
    u = _white(200, seed=7, vc=0.05, pz=1.0)
    quiet = SignalChainConfig(noise=False, quantisation=False)
    heavy = Plant(roving_position=8, chain=quiet)
    ideal = Plant(roving_position=8, roving_mass=0.0, chain=quiet)
    assert heavy.model.body("roving_sensor").mass[0] > 0
    assert ideal.model.body("roving_sensor").mass[0] < 1e-6  # "0": a negligible mass
    assert not np.allclose(heavy.run(u).y_rov, ideal.run(u).y_rov, rtol=1e-6, atol=0)
    loose = Plant(table="loose", chain=quiet)
    assert loose.table == "loose"
    assert not np.allclose(loose.run(u).y_ref, Plant(chain=quiet).run(u).y_ref)
    rigid = Plant(table="rigid", chain=quiet).run(u)
    # Table top held: its triad's x, y stay at the gravity its ~1 deg misalignment sees.
    np.testing.assert_allclose(rigid.y_ref[:, 3:5] - rigid.y_ref[:1, 3:5], 0.0, atol=1e-9)


def test_accelerations_read_alike_on_every_path():
    """Triads read ``(s_n + s_{n-1}) / 2`` over physics steps, the truth the triangular
    mean over two control periods; bit-equal on all paths, with 4 physics steps per
    converter sample and rollout chunks of 10 samples."""
    params = PlatformParams(simulation=SimulationParams(timestep=2.5e-5))
    plant = Plant(params, roving_position=5, chunk_steps=400)
    assert plant.substeps == 4 and plant.chunk_samples == 10
    u = _white(30, seed=8, vc=0.05, pz=1.0)
    rec = plant.run(u, seed=3)
    steps = [plant.reset(seed=3)] + [plant.step(u[k]) for k in range(u.shape[0] - 1)]
    np.testing.assert_array_equal(np.array([_readings(s) for s in steps]), _readings(rec))
    truth = np.hstack([rec.cold_plate_acc, rec.poi_acc])
    stepped = np.array([np.r_[s.cold_plate_acc, s.poi_acc] for s in steps])
    np.testing.assert_array_equal(stepped, truth)
    batch = plant.batch(4, use_rollout=True)
    first = batch.reset([3] * 4)
    got = [np.hstack([first.cold_plate_acc, first.poi_acc])]
    for k in range(u.shape[0] - 1):
        res = batch.step(np.repeat(u[k][None], 4, axis=0))
        got.append(np.hstack([res.cold_plate_acc, res.poi_acc]))
    for i in range(4):
        np.testing.assert_array_equal(np.array(got)[:, i], truth)
    # By hand: a raw rollout under the plant's commands (reconstruction, one converter
    # clock of DA latency, S steps per converter sample); row n is the state before step
    # n under its ctrl. The truth at t_{k+1} is the triangular mean of rows (k - 1) L ..
    # (k + 1) L - 1, weights (0, 1, .., L - 1, L, L - 1, .., 1) / L^2 with L = R S, the
    # rest reading before t_0; at t_0 it is the equilibrium's.
    model = plant.model
    recon = ReconstructionStage(plant.chain, np.zeros(model.nu))
    w = recon.process(u)
    ctrl = np.repeat(np.concatenate([np.zeros((1, model.nu)), w[:-1]]), plant.substeps, axis=0)
    _, sens = mujoco.rollout.rollout(model, mujoco.MjData(model), plant._x0[None], ctrl[None])
    sens = sens[0]
    rs = plant.steps_per_sample
    cold = plant._truth_index["cold_plate"]
    rest = plant._sensor_eq[cold]
    ext = np.vstack([np.repeat(rest[None], rs, axis=0), sens[:, cold]])
    weights = np.r_[np.arange(rs), rs - np.arange(rs)] / rs**2
    windows = ext[np.arange(u.shape[0] - 1)[:, None] * rs + np.arange(2 * rs)]
    want = np.vstack([rest[None], np.einsum("kjc,j->kc", windows, weights)])
    np.testing.assert_allclose(rec.cold_plate_acc, want, rtol=1e-12, atol=1e-12)
    # ... which is neither the point reading s_n at t_k, the hold's mid-point, nor the
    # plain mean of the period.
    mid = 0.5 * (sens + np.vstack([plant._sensor_eq[None], sens[:-1]]))
    box = np.vstack([rest[None], sens[:, cold].reshape(-1, rs, 6).mean(axis=1)[:-1]])
    scale = np.abs(want[1:] - want[0]).max()
    for other in (sens[::rs, cold], mid[::rs, cold], box):
        assert np.abs(other[1:] - want[1:]).max() > 0.1 * scale


@pytest.mark.parametrize("use_rollout", [False, True], ids=["loop", "rollout"])
def test_a_copy_reset_mid_run_forgets_its_truth_history(use_rollout):
    """The truth at t_1 weighs the period before t_0 as at rest, also after a reset of
    one copy mid-run (the other copies keep theirs)."""
    plant = Plant(chain=SignalChainConfig(noise=False))
    u = _white(12, seed=9, vc=0.05, pz=1.0)
    rec = plant.run(u)
    truth = np.hstack([rec.cold_plate_acc, rec.poi_acc])
    batch = plant.batch(4, use_rollout=use_rollout)
    batch.reset([0] * 4)
    for k in range(7):
        batch.step(np.repeat(u[k][None], 4, axis=0))
    first = batch.reset([0], index=[2])
    got = [np.hstack([first.cold_plate_acc, first.poi_acc])[0]]
    for k in range(u.shape[0] - 1):
        drive = np.repeat(u[(k + 7) % u.shape[0]][None], 4, axis=0)
        drive[2] = u[k]
        res = batch.step(drive)
        got.append(np.hstack([res.cold_plate_acc[2], res.poi_acc[2]]))
    np.testing.assert_array_equal(np.array(got), truth)
    # Plant.reset after a run of steps: the same.
    plant.reset()
    for k in range(5):
        plant.step(u[k])
    again = [plant.reset()] + [plant.step(u[k]) for k in range(u.shape[0] - 1)]
    np.testing.assert_array_equal(
        np.array([np.r_[s.cold_plate_acc, s.poi_acc] for s in again]), truth
    )
