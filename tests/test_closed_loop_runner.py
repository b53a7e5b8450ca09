"""Closed-loop runner: controller checks, disturbances, the stepping loop, files, report."""

from __future__ import annotations

from dataclasses import replace

import control
import h5py
import numpy as np
import pytest
from scipy import signal

from cvip_sim.control import closed_loop as cl
from cvip_sim.control.discrete_controller import DiscreteController
from cvip_sim.control.evaluation import evaluate
from cvip_sim.control.iff import ROLLOFF_HZ, leaky_iff, tune_leaky_iff
from cvip_sim.control.runs_file import load_runs, save_runs
from cvip_sim.sim.plant import Plant

DT = 1e-3


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant()


def _static(gain: np.ndarray, inputs=cl.SENSOR_NAMES, outputs=cl.ACTUATOR_NAMES):
    return control.ss([], [], [], gain, DT, inputs=list(inputs), outputs=list(outputs))


# ------------------------------------------------------------------------- controller
def test_controller_ports_are_reordered_by_name():
    rng = np.random.default_rng(0)
    a = np.diag([0.5, 0.2])
    b, c, d = rng.standard_normal((2, 3)), rng.standard_normal((3, 2)), rng.standard_normal((3, 3))
    ins = ["piezo_3", "piezo_1", "piezo_2"]
    outs = ["pz_2", "pz_3", "pz_1"]
    k = control.ss(a, b, c, d, DT, inputs=ins, outputs=outs)
    ctl = DiscreteController.from_statespace(k, name="k")
    # Column i of the frozen B is the input named SENSOR_NAMES[i].
    for i, nm in enumerate(cl.SENSOR_NAMES):
        np.testing.assert_array_equal(ctl.b[:, i], b[:, ins.index(nm)])
    for o, nm in enumerate(cl.ACTUATOR_NAMES):
        np.testing.assert_array_equal(
            ctl.d[o], d[outs.index(nm)][[ins.index(s) for s in cl.SENSOR_NAMES]]
        )
    assert ctl.a.flags.c_contiguous and not ctl.a.flags.writeable
    back = ctl.to_statespace()
    zf = np.exp(0.3j)
    np.testing.assert_allclose(
        back(zf),
        k(zf)[
            np.ix_(
                [outs.index(n) for n in cl.ACTUATOR_NAMES], [ins.index(n) for n in cl.SENSOR_NAMES]
            )
        ],
    )


def test_controller_checks_time_base_names_and_values():
    with pytest.raises(ValueError, match="discrete"):
        DiscreteController.from_statespace(
            control.ss(
                [],
                [],
                [],
                np.eye(3),
                0,
                inputs=list(cl.SENSOR_NAMES),
                outputs=list(cl.ACTUATOR_NAMES),
            )
        )
    with pytest.raises(ValueError, match="dt"):
        DiscreteController.from_statespace(
            control.ss(
                [],
                [],
                [],
                np.eye(3),
                2e-3,
                inputs=list(cl.SENSOR_NAMES),
                outputs=list(cl.ACTUATOR_NAMES),
            )
        )
    with pytest.raises(KeyError, match="inputs"):
        DiscreteController.from_statespace(_static(np.eye(3), inputs=["u[0]", "u[1]", "u[2]"]))
    with pytest.raises(KeyError, match="outputs"):
        DiscreteController.from_statespace(_static(np.eye(3), outputs=["pz_1", "pz_2", "vc_1"]))
    with pytest.raises(TypeError, match="StateSpace"):
        DiscreteController.from_statespace(np.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        DiscreteController(
            np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)), np.full((3, 3), np.nan), DT
        )
    with pytest.raises(ValueError, match="shape"):
        DiscreteController(
            np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((3, 1)), np.zeros((3, 3)), DT
        )


# ----------------------------------------------------------------------- disturbances
def test_noise_disturbance_is_seeded_scaled_and_band_limited():
    d1 = cl.noise_disturbance(4.0, rms=0.2, seed=3)
    d2 = cl.noise_disturbance(4.0, rms=0.2, seed=3)
    np.testing.assert_array_equal(d1.vc, d2.vc)
    assert d1.vc.shape == (4000, 3)
    np.testing.assert_allclose(np.sqrt(np.mean(d1.vc**2, axis=0)), 0.2)
    band = cl.noise_disturbance(8.0, rms=0.1, band=(20.0, 60.0), seed=4)
    f, p = signal.welch(band.vc, fs=1000.0, nperseg=512, axis=0)
    assert p[(f > 15) & (f < 75)].sum() > 0.9 * p.sum()
    assert p[f > 150].sum() < 0.01 * p.sum()
    with pytest.raises(ValueError, match="band"):
        cl.noise_disturbance(1.0, band=(60.0, 20.0))
    with pytest.raises(ValueError, match="rms"):
        cl.noise_disturbance(1.0, rms=-1.0)
    with pytest.raises(ValueError, match="duration"):
        cl.noise_disturbance(0.0)


def test_feedforward_disturbance_is_the_filter_applied_to_seeded_white_noise():
    lp = control.ss(control.tf([0.1], [1.0, -0.9], DT))
    c_vc = control.ss(
        np.asarray(lp.A),
        np.asarray(lp.B),
        np.vstack([np.asarray(lp.C)] * 3),
        np.vstack([np.asarray(lp.D)] * 3) * [[1.0], [2.0], [3.0]],
        DT,
        inputs=["s1"],
        outputs=["vc_2", "vc_1", "vc_3"],
    )
    d = cl.feedforward_disturbance(c_vc, 2.0, seed=5, burn_in=0.0)
    s = np.random.default_rng(5).standard_normal((2000, 1))
    ref = control.forced_response(c_vc, U=s.T).outputs  # rows vc_2, vc_1, vc_3
    np.testing.assert_allclose(d.vc, ref[[1, 0, 2]].T, atol=1e-12)
    assert d.kind == "feedforward"
    with pytest.raises(KeyError, match="vc_1"):
        cl.feedforward_disturbance(control.ss(lp.A, lp.B, lp.C, lp.D, DT, outputs=["x"]), 1.0)
    unstable = control.ss(
        [[1.1]],
        [[1.0]],
        [[1.0], [1.0], [1.0]],
        np.zeros((3, 1)),
        DT,
        outputs=list(cl.VOICE_COIL_NAMES),
    )
    with pytest.raises(ValueError, match="unstable"):
        cl.feedforward_disturbance(unstable, 1.0)


# ----------------------------------------------------------------------------- runner
def test_zero_controller_reproduces_the_open_loop_run(plant):
    d = cl.noise_disturbance(0.25, rms=0.1, seed=6)
    zero = _static(np.zeros((3, 3)))
    closed = cl.run_closed_loop(plant, zero, d, seed=7)
    open_ = cl.run_open_loop(plant, d, seed=7)
    np.testing.assert_array_equal(closed.u, open_.u)
    np.testing.assert_allclose(closed.y_ref, open_.y_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(closed.poi_acc, open_.poi_acc, rtol=0, atol=1e-12)
    np.testing.assert_allclose(closed.cold_plate_acc, open_.cold_plate_acc, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(closed.disturbance.vc, closed.u[:, :3])


def test_runner_applies_u_equals_plus_c_y_and_clips_at_the_margin(plant):
    d = cl.noise_disturbance(0.2, rms=0.5, band=(5.0, 40.0), seed=8)
    # A static controller: u_k = D y_k must hold sample by sample (no sign flip, no delay).
    gain = np.array([[200.0, 0.0, 0.0], [0.0, -150.0, 0.0], [0.0, 0.0, 0.0]])
    rec = cl.run_closed_loop(plant, _static(gain), d, seed=9, saturation_margin=0.25)
    cmd = rec.y_ref[:, :3] @ gain.T
    lo, hi = rec.saturation_limits[:, 0], rec.saturation_limits[:, 1]
    np.testing.assert_allclose(hi, 0.75 * 50.0)
    np.testing.assert_allclose(rec.piezo_commands, np.clip(cmd, lo, hi), atol=1e-12)
    expected = np.sum((cmd < lo) | (cmd > hi), axis=0)
    np.testing.assert_array_equal(rec.saturated, expected)
    assert rec.saturated[0] > 0 and rec.saturated[2] == 0


def test_runner_refuses_a_bad_disturbance(plant):
    big = cl.Disturbance(vc=np.full((10, 3), 5.0), sample_rate=1000.0, kind="noise")
    with pytest.raises(ValueError, match="voice-coil range"):
        cl.run_open_loop(plant, big)
    slow = cl.Disturbance(vc=np.zeros((10, 3)), sample_rate=500.0, kind="noise")
    with pytest.raises(ValueError, match="sample_rate"):
        cl.run_closed_loop(plant, _static(np.zeros((3, 3))), slow)
    with pytest.raises(ValueError, match="saturation_margin"):
        cl.run_open_loop(plant, cl.noise_disturbance(0.01, seed=0), saturation_margin=1.0)


# ------------------------------------------------------------------------------ files
def test_runs_round_trip_through_hdf5(plant, tmp_path):
    d = cl.noise_disturbance(0.05, rms=0.1, seed=10)
    k = leaky_iff(1e3)
    closed = cl.run_closed_loop(plant, k, d, seed=11)
    open_ = cl.run_open_loop(plant, d, seed=11)
    path = save_runs(tmp_path / "runs.h5", {"open_loop": open_, "iff": closed})
    assert [p.name for p in tmp_path.iterdir()] == ["runs.h5"]
    back = load_runs(path)
    assert list(back) == ["open_loop", "iff"]
    assert back["open_loop"].controller is None
    for key in ("u", "y_ref", "cold_plate_acc", "poi_acc", "time"):
        np.testing.assert_array_equal(getattr(back["iff"], key), getattr(closed, key))
    for key in ("a", "b", "c", "d"):
        np.testing.assert_array_equal(
            getattr(back["iff"].controller, key), getattr(closed.controller, key)
        )
    assert back["iff"].controller.name == "iff"
    assert back["iff"].seed == 11 and back["iff"].disturbance.seed == 10
    assert back["iff"].disturbance.kind == "noise"
    np.testing.assert_array_equal(back["iff"].saturated, closed.saturated)


def test_save_refuses_bad_input_and_load_names_what_is_wrong(plant, tmp_path):
    d = cl.noise_disturbance(0.02, rms=0.1, seed=12)
    rec = cl.run_open_loop(plant, d, seed=0)
    with pytest.raises(ValueError, match="label"):
        save_runs(tmp_path / "x.h5", {"bad label": rec})
    with pytest.raises(TypeError, match="LoopRecord"):
        save_runs(tmp_path / "x.h5", {"a": object()})
    with pytest.raises(ValueError, match="empty"):
        save_runs(tmp_path / "x.h5", {})
    assert not any(tmp_path.iterdir())
    path = save_runs(tmp_path / "ok.h5", {"a": rec})
    with h5py.File(path, "r+") as f:
        del f["runs/a/poi_acc"]
    with pytest.raises(ValueError, match="runs/a/poi_acc"):
        load_runs(path)
    with h5py.File(path, "r+") as f:
        f.attrs["format"] = "cvip-roving-campaign"
    with pytest.raises(ValueError, match="format"):
        load_runs(path)
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(ValueError, match="HDF5"):
        load_runs(tmp_path / "junk.h5")
    with pytest.raises(FileNotFoundError):
        load_runs(tmp_path / "missing.h5")


# ---------------------------------------------------------------------- IFF and report
def test_leaky_iff_is_an_integrator_with_a_leak():
    k = leaky_iff(2.0, leak_hz=1.0)
    # At 100 Hz it integrates: |K| ~ g / w; at DC it is g / beta.
    f = 100.0
    mag = abs(k(np.exp(2j * np.pi * f * DT))[0, 0])
    assert mag == pytest.approx(2.0 / (2 * np.pi * f), rel=0.02)
    assert abs(k(1.0)[0, 0]) == pytest.approx(2.0 / (2 * np.pi), rel=1e-6)
    assert abs(k(1.0)[0, 1]) == 0.0
    with pytest.raises(ValueError, match="leak_hz"):
        leaky_iff(1.0, leak_hz=0.0)


LINEAR_X = ["cold_plate_a_x", "cold_plate_a_y", "cold_plate_a_z"]
LINEAR_Y = ["poi_a_x", "poi_a_y", "poi_a_z"]


# ideal_linear: the plant with an ideal chain and its linearisation (tests/conftest.py)


@pytest.fixture(scope="module")
def iff_tuning(ideal_linear):
    return tune_leaky_iff(ideal_linear[1], n_gains=21)


def _linear_transmissibility_peaks(sys, band):
    """Peak dB of the (well-posed, 3 coils -> 3 DOF) linear-acceleration diagonal."""
    from cvip_sim.control.metrics import signals, transmissibility

    f = np.arange(band[0], band[1], 0.01)
    t = transmissibility.transmissibility_exact(
        sys, f, inputs=list(cl.VOICE_COIL_NAMES), x_outputs=LINEAR_X, y_outputs=LINEAR_Y
    )
    return np.array([signals.band_peak_db(f, t.h[:, i, i], band)[0] for i in range(3)])


def test_tuned_iff_lowers_the_exact_16_hz_peak_by_10_db_and_the_30_hz_peak_by_its_damping(
    ideal_linear, iff_tuning
):
    # The exact tilt peak (a_x, a_y -> a_x, a_y near 30 Hz) is a plain resonance on the
    # plant of issue 17 (radial coils, table rotations above 500 Hz): its height goes as
    # 1 / zeta, so IFF lowers it by 20 log10(zeta / zeta_0). Measured: tilt damping 0.0098
    # -> 0.0297 (9.63 dB), peaks -9.43 / -9.44 dB; piston 0.0099 -> 0.0364, -11.15 dB.
    # (The tangential coils and the softer old table gave -15.6 dB at 30 Hz, more than the
    # damping explains; 10 dB on the new tilt peak would take a margin near 1.25.)
    from cvip_sim.control.metrics.loops import feedback_interconnection, stability

    _, lin = ideal_linear
    tuning = iff_tuning
    loop = feedback_interconnection(lin, tuning.controller)
    assert stability(np.linalg.eigvals(loop.A), DT).stable
    # Piston: a_z -> a_z near 16 Hz; tilt: a_x, a_y -> a_x, a_y (the POI rocks) near 30 Hz.
    piston = _linear_transmissibility_peaks(lin, (12.0, 20.0)) - _linear_transmissibility_peaks(
        loop, (12.0, 20.0)
    )
    tilt = _linear_transmissibility_peaks(lin, (25.0, 35.0)) - _linear_transmissibility_peaks(
        loop, (25.0, 35.0)
    )
    assert piston[2] >= 10.0
    by_damping = 20 * np.log10(tuning.damping[1] / tuning.open_loop_damping[1])
    assert np.all(tilt[:2] >= by_damping - 0.5)  # the non-resonant background: 0.2 dB
    assert np.all(tilt[:2] >= 9.0)
    assert np.all(tuning.open_loop_damping < 0.015)
    assert np.all(tuning.damping > 3 * tuning.open_loop_damping)


#: Where the loop of each IFF design goes unstable (Hz) and the band its sensor noise rings
#: at the edge: without the roll-off a table mode (273.7 Hz behind the Butterworth chain),
#: with the default 150 Hz roll-off the roll-off's own loop pole (144.4 Hz).
LIMIT_BANDS = {None: (150.0, 300.0), ROLLOFF_HZ: (100.0, 200.0)}


@pytest.fixture(scope="module")
def iff_tunings(ideal_linear, iff_tuning):
    return {
        ROLLOFF_HZ: iff_tuning,
        None: tune_leaky_iff(ideal_linear[1], n_gains=21, rolloff_hz=None),
    }


@pytest.mark.parametrize("rolloff", [ROLLOFF_HZ, None], ids=["rolloff", "plain"])
def test_iff_tuning_keeps_its_gain_margin_to_the_root_locus_limit(
    ideal_linear, iff_tunings, rolloff
):
    from cvip_sim.control.metrics.loops import feedback_interconnection, stability

    _, lin = ideal_linear
    tuning = iff_tunings[rolloff]
    assert tuning.gain_margin == 1.5 and tuning.rolloff_hz == rolloff
    assert abs(tuning.gain) == pytest.approx(tuning.stability_limit / 1.5, rel=1e-6)

    # The limit is where the loop really goes unstable (LIMIT_BANDS).
    def radius(g: float) -> float:
        k = leaky_iff(np.sign(tuning.gain) * g, leak_hz=5.0, rolloff_hz=rolloff)
        return stability(np.linalg.eigvals(feedback_interconnection(lin, k).A), DT)

    assert radius(0.995 * tuning.stability_limit).stable
    assert not radius(1.005 * tuning.stability_limit).stable
    lo, hi = LIMIT_BANDS[rolloff]
    assert lo < tuning.limit_hz < hi
    with pytest.raises(ValueError, match="gain_margin"):
        tune_leaky_iff(lin, gain_margin=0.5)


@pytest.mark.parametrize("rolloff", [ROLLOFF_HZ, None], ids=["rolloff", "plain"])
def test_the_gain_margin_keeps_sensor_noise_off_the_232_hz_table_pole(
    ideal_linear, iff_tunings, rolloff
):
    # Sensor noise (the charge amplifier's 1e-5 V/sqrt(Hz)) enters at the piezo readings;
    # near the stability limit it rings the barely damped closed-loop pole there (a table
    # mode without the roll-off, the roll-off's loop pole with it), which made IFF worse
    # than passive on the POI RMS with the default chain.
    from cvip_sim.control.metrics import transmissibility
    from cvip_sim.sim.params import ChargeAmplifierParams

    _, lin = ideal_linear
    tuning = iff_tunings[rolloff]
    density = ChargeAmplifierParams().noise_density
    f = np.arange(1.0, 500.0, 0.1)
    g = transmissibility.frequency_response(
        lin, f, inputs=list(cl.ACTUATOR_NAMES), outputs=list(cl.SENSOR_NAMES)
    )
    gp = transmissibility.frequency_response(
        lin, f, inputs=list(cl.ACTUATOR_NAMES), outputs=LINEAR_Y
    )
    lo, hi = LIMIT_BANDS[rolloff]

    def noise_rms(k):
        kf = transmissibility.frequency_response(k, f)
        t = gp @ np.linalg.solve(np.eye(3) - kf @ g, kf)
        psd = density**2 * np.sum(np.abs(t) ** 2, axis=2)
        band = (f > lo) & (f < hi)
        return np.sqrt(psd.sum(axis=0) * 0.1), psd[band].sum(axis=0) / psd.sum(axis=0)

    sign = np.sign(tuning.gain)
    tuned, _ = noise_rms(tuning.controller)
    edge, share = noise_rms(
        leaky_iff(sign * 0.99 * tuning.stability_limit, leak_hz=5.0, rolloff_hz=rolloff)
    )
    assert np.all(share[:2] > 0.9)
    # Measured edge / tuned (x/y table damping 0.004): plain 3.2, 4.7, 3.5 behind the
    # default Butterworth chain (its loop goes unstable at a 273.7 Hz table mode, gain
    # 1.36e5; 4.0, 4.0, 3.6 at the damping 0.02; 9.0, 9.0, 7.7 behind the FIRs, 233 Hz,
    # 1.19e5); with the 150 Hz roll-off 5.0, 7.0, 7.4 (144.4 Hz, 2.06e5).
    assert np.all(tuned < edge / 3)


@pytest.mark.slow
def test_mujoco_h1_resolves_the_16_hz_reduction_of_the_tuned_iff(ideal_linear, iff_tuning):
    # A 40 s band-limited run analysed with 8192-sample segments (0.12 Hz bins): the old
    # 1024-sample estimate smeared the 0.32 Hz wide passive peak and reported -6.8 dB.
    p, lin = ideal_linear
    d = cl.noise_disturbance(41.0, rms=0.05, band=(5.0, 60.0), seed=13)
    closed = cl.run_closed_loop(p, iff_tuning.controller, d, seed=14)
    open_ = cl.run_open_loop(p, d, seed=14)
    rep = evaluate(closed, open_, linear_plant=lin, objective=("a_z",))
    assert rep.stability.stable
    # The segment comes from the open-loop piston's half-power band (zeta 0.01 at 16 Hz).
    assert rep.resolution.nperseg == 8192 and rep.resolution.resolved
    o, c = rep.transmissibility_peak_db("a_z", (5.0, 22.0))
    eo, ec = rep.transmissibility_peak_db("a_z", (5.0, 22.0), exact=True)
    assert eo - ec >= 10.0
    assert o - c >= 9.0
    assert abs((o - c) - (eo - ec)) < 1.5
    assert rep.modes_closed[0].damping > 3 * rep.modes_open[0].damping
    text = rep.format()
    assert "linear model" in text and "stable" in text
    # 40 s resolve the peaks: each H1 peak within 3 dB of the linear model, and said so.
    assert text.count("agrees within 3 dB") == 6 and "record too short" not in text
    other = replace(open_, disturbance=replace(d, vc=0.5 * d.vc))
    with pytest.raises(ValueError, match="different disturbance"):
        evaluate(closed, other)
    with pytest.raises(ValueError, match="no controller"):
        evaluate(open_, open_)


def test_an_unstable_loop_raises_or_stops_with_the_reason(plant, tmp_path):
    from cvip_sim.sim.errors import PlantDivergedError

    d = cl.noise_disturbance(0.5, rms=0.1, seed=15)
    # A huge static gain drives the stacks rail to rail from sample to sample; without a
    # clipping margin the reconstruction filter's overshoot leaves the actuator range.
    bang = _static(1e4 * np.eye(3))
    with pytest.raises(PlantDivergedError, match="range"):
        cl.run_closed_loop(plant, bang, d, seed=16, saturation_margin=0.0)
    rec = cl.run_closed_loop(
        plant, bang, d, seed=16, saturation_margin=0.0, stop_on_divergence=True
    )
    # The default margin covers the overshoot of a full swing: the same loop completes.
    assert cl.run_closed_loop(plant, bang, d, seed=16).divergence is None
    assert rec.divergence is not None and "diverged" in rec.divergence
    assert 0 < rec.n_samples < d.n_samples
    assert rec.u.shape[0] == rec.poi_acc.shape[0] == rec.disturbance.n_samples == rec.n_samples
    assert np.all(np.isfinite(rec.poi_acc))
    back = load_runs(save_runs(tmp_path / "bad.h5", {"unstable": rec}))["unstable"]
    assert back.divergence == rec.divergence
    with pytest.raises(ValueError, match="did not complete"):
        evaluate(rec, cl.run_open_loop(plant, d, seed=16))


def _synthetic(poi: np.ndarray, controller) -> cl.LoopRecord:
    n = poi.shape[0]
    rng = np.random.default_rng(0)
    cold = rng.standard_normal((n, 6))
    dist = cl.Disturbance(vc=np.zeros((n, 3)), sample_rate=1000.0, kind="noise")
    u = np.zeros((n, 6))
    u[:, 3] = 10.0  # a constant pz_1 command
    return cl.LoopRecord(
        time=np.arange(n) / 1000.0,
        u=u,
        y_ref=np.zeros((n, 6)),
        cold_plate_acc=cold,
        poi_acc=poi,
        saturated=np.zeros(3, dtype=np.int64),
        saturation_limits=np.array([[-40.0, 40.0]] * 3),
        disturbance=dist,
        controller=controller,
        sample_rate=1000.0,
    )


def test_evaluate_figures_on_known_signals():
    n = 4000
    t = np.arange(n) / 1000.0
    base = np.sin(2 * np.pi * 30 * t)[:, None] * np.ones(6) + 9.81 * (np.arange(6) == 5)
    ctl = DiscreteController.from_statespace(_static(np.zeros((3, 3))), name="half")
    closed = _synthetic(0.5 * base, ctl)
    open_ = _synthetic(base, None)
    j = control.ss([], [], [], 0.1 * np.eye(2), DT)
    rep = evaluate(closed, open_, weighting=j, objective=("a_x", "a_z"), transient=0.5)
    np.testing.assert_allclose(rep.poi_reduction_db, 20 * np.log10(2), atol=1e-9)
    # Gravity is removed before J; J = 0.1 on two unit-amplitude sines.
    assert rep.weighted_rms_open == pytest.approx(0.1 * np.sqrt(2 * 0.5), rel=1e-3)
    assert rep.weighted_reduction_db == pytest.approx(20 * np.log10(2), abs=1e-6)
    np.testing.assert_allclose(rep.actuator.rms, [10.0, 0.0, 0.0])
    assert rep.stability is None and rep.modes_closed == []
    with pytest.raises(KeyError, match="objective"):
        evaluate(closed, open_, objective=("a_w",))
    with pytest.raises(ValueError, match="transient"):
        evaluate(closed, open_, transient=10.0)


def test_a_controller_that_overflows_stops_the_run_with_its_reason(plant):
    from cvip_sim.sim.errors import PlantDivergedError

    d = cl.noise_disturbance(0.5, rms=0.1, seed=17)
    runaway = control.ss(
        [[10.0]],
        [[1.0, 0.0, 0.0]],
        [[0.0]] * 3,
        np.zeros((3, 3)),
        DT,
        inputs=list(cl.SENSOR_NAMES),
        outputs=list(cl.ACTUATOR_NAMES),
    )
    with pytest.raises(PlantDivergedError, match="controller state"):
        cl.run_closed_loop(plant, runaway, d, seed=18)
    rec = cl.run_closed_loop(plant, runaway, d, seed=18, stop_on_divergence=True)
    assert "controller state" in rec.divergence
    assert 0 < rec.n_samples < d.n_samples and np.all(np.isfinite(rec.u))
