"""The design plant built from an identified roving model (rigid-body relation, Eq. 2-102)."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from cvip_sim.control.identified import (
    MIN_MODE_HZ,
    grid_gain,
    identified_plant,
    platform_points,
)
from cvip_sim.control.metrics import loops, transmissibility
from cvip_sim.control.ports import SENSOR_NAMES
from cvip_sim.experiments.campaign import platform_frames
from cvip_sim.sim.plant import TRUTH_COMPONENTS, Plant
from cvip_sim.sim.signal_chain import SignalChainConfig
from ident.rigid_body import MountFrames
from ident.roving import RovingModel, RovingSettings

ROVING = (2, 4, 8, 9, 11)
TRUTH = [f"{b}_{c}" for b in ("cold_plate", "poi") for c in TRUTH_COMPONENTS]


def _world_frames() -> MountFrames:
    return platform_frames()


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _triad_rows(frames: MountFrames, position: int, point: np.ndarray) -> np.ndarray:
    """Rigid-body kinematics: the triad at ``position`` from [alpha; a] of ``point``.

    ``a_j = a_P + alpha x (p_j - P)`` (no angular-velocity terms in a linear model), read
    in the mount frame, ``R_j^T a_j``; columns in TRUTH_COMPONENTS order (alpha, a).
    """
    i = frames.index(position)
    r = frames.origins[i] - point
    return frames.rotations[i].T @ np.hstack([-_skew(r), np.eye(3)])


def _as_roving_model(sys: control.StateSpace, positions=ROVING) -> RovingModel:
    """A model of the virtual sensors a roving campaign identifies, made from ``sys``.

    Its triads are rigid-body combinations of the 6-DOF truth outputs of ``sys`` (the
    table grid moves with the pedestal bottom, the payload grid with the POI), so the
    rigid-body relation must give that truth back.
    """
    frames, pts = _world_frames(), platform_points()
    labels = list(sys.output_labels)
    c, d = np.asarray(sys.C), np.asarray(sys.D)

    def rows(names):
        idx = [labels.index(nm) for nm in names]
        return c[idx], d[idx]

    ref = [*SENSOR_NAMES, "acc_1_x", "acc_1_y", "acc_1_z"]
    c_rows, d_rows = [rows(SENSOR_NAMES)[0]], [rows(SENSOR_NAMES)[1]]
    for p in (1, *positions):
        body = "cold_plate" if p <= 7 else "poi"
        ct, dt_ = rows([f"{body}_{comp}" for comp in TRUTH_COMPONENTS])
        k = _triad_rows(frames, p, pts[body])
        c_rows.append(k @ ct)
        d_rows.append(k @ dt_)
    names = ref + [f"pos{p}_{a}" for p in positions for a in "xyz"]
    model_sys = control.ss(
        sys.A,
        sys.B,
        np.vstack(c_rows),
        np.vstack(d_rows),
        sys.dt,
        inputs=list(sys.input_labels),
        outputs=names,
    )
    settings = RovingSettings(sys.nstates, 2, "IIb", "compressed", 0, (), False, 0.1)
    return RovingModel(
        system=model_sys,
        singular_values=np.ones(1),
        settings=settings,
        positions=tuple(positions),
        l0=len(ref),
        lj=3,
        ref_names=tuple(ref),
        rov_names=("x", "y", "z"),
        unexplained=np.zeros(len(positions)),
        unobservable_positions=(),
        x0_train=None,
        compression="cholesky",
    )


@pytest.fixture(scope="module")
def truth_and_model():
    from cvip_sim.sim.linearize import linearize

    plant = Plant(chain=SignalChainConfig(noise=False, quantisation=False))
    lin = linearize(plant, outputs=[*SENSOR_NAMES, *TRUTH])
    return lin, _as_roving_model(lin)


def test_triads_of_the_true_model_give_its_6_dof_truth(truth_and_model):
    lin, model = truth_and_model
    pts = platform_points()
    plant = identified_plant(model, _world_frames(), cold_plate=pts["cold_plate"], poi=pts["poi"])
    assert list(plant.output_labels) == [*SENSOR_NAMES, *TRUTH]
    assert list(plant.input_labels) == list(lin.input_labels)
    f = np.array([8.0, 16.0, 30.0, 60.0, 120.0, 228.0])
    got = transmissibility.frequency_response(plant, f, outputs=TRUTH)
    want = transmissibility.frequency_response(lin, f, outputs=TRUTH)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())
    np.testing.assert_array_equal(
        transmissibility.frequency_response(plant, f, outputs=list(SENSOR_NAMES)),
        transmissibility.frequency_response(lin, f, outputs=list(SENSOR_NAMES)),
    )
    # Any three non-collinear mounts of a grid do (here without the payload centre).
    other = identified_plant(
        _as_roving_model(lin, positions=(3, 5, 9, 11, 13)),
        _world_frames(),
        cold_plate=pts["cold_plate"],
        poi=pts["poi"],
    )
    got = transmissibility.frequency_response(other, f, outputs=TRUTH)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())


def test_a_wrong_rigid_body_relation_is_detected(truth_and_model):
    lin, model = truth_and_model
    pts = platform_points()
    # The POI height matters: the same triads evaluated at the payload mount plane.
    shifted = identified_plant(
        model, _world_frames(), cold_plate=pts["cold_plate"], poi=[0.0, 0.0, 0.184]
    )
    f = np.array([30.0])
    got = transmissibility.frequency_response(shifted, f, outputs=["poi_a_x"])
    want = transmissibility.frequency_response(lin, f, outputs=["poi_a_x"])
    assert np.max(np.abs(got - want)) > 0.1 * np.max(np.abs(want))


def test_grid_gain_and_plant_refuse_what_the_relation_cannot_use(truth_and_model):
    _, model = truth_and_model
    frames = _world_frames()
    pts = platform_points()
    with pytest.raises(ValueError, match="z-axis"):
        grid_gain(frames, [1, 2, 4], 1, [0.01, 0.0, 0.0])
    with pytest.raises(ValueError, match="collinear"):
        grid_gain(frames, [1, 2, 5], 1, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="three"):
        identified_plant(
            model, frames, cold_plate=pts["cold_plate"], poi=pts["poi"], payload_positions=[8, 9]
        )
    few = _as_roving_model(truth_and_model[0], positions=(2, 4, 8, 9))
    with pytest.raises(ValueError, match="three non-collinear"):
        identified_plant(few, frames, cold_plate=pts["cold_plate"], poi=pts["poi"])
    with pytest.raises(TypeError, match="RovingModel"):
        identified_plant(model.system, frames, cold_plate=pts["cold_plate"], poi=pts["poi"])


@pytest.fixture(scope="module")
def ideal_campaign_designs(tmp_path_factory, ideal_linear):
    """The true linearisation and the design plant identified from an ideal campaign.

    Reduced end to end: an ideal campaign (massless roving triad, no sensor noise) at the
    five mounts the rigid-body relation needs with the reference triad (table 1, 2, 4;
    payload 8, 9, 11), all actuators excited for 12 s; PO-MOESP (n = 60, s = 50,
    Listing B.27's stabilisation); the design plant of Eq. 2-102.
    """
    from cvip_sim.experiments.campaign import run_campaign
    from cvip_sim.experiments.spec import CampaignSpec
    from ident.data import load_campaign
    from ident.preprocess import preprocess
    from ident.roving import identify_roving

    spec = CampaignSpec(
        positions=ROVING, phases=("all",), duration=12.0, roving_mass=0.0, sensor_noise=False
    )
    path = tmp_path_factory.mktemp("ideal") / "ideal.h5"
    camp = load_campaign(run_campaign(spec, path, workers=1))
    exps = preprocess(camp.experiments("all"), [("detrend", {"type": "constant"})]).experiments
    # With the radially leaning coils (issue 17) the table's rotation modes sit above the
    # 500 Hz Nyquist frequency (rz 641 Hz, rx/ry 823-825 Hz coupled) and the anti-alias filter
    # removes them, so the reference pool (centre triad and piezos) observes every mode the
    # rim triads see: ``on_unobservable="raise"`` makes a position with unexplained roving
    # data an error here (measured: unexplained shares 0-0.0016 against the tolerance
    # 0.1). (With the tangential coils before, the twist at 299 Hz and the
    # rocking at 366 Hz were in band and invisible to the pool, and this fixture expected
    # the ReferenceObservabilityWarning.) s = 50: from 12 s of
    # data, s = 75 leaves a near-DC error in pz -> piezo that puts the IFF stability limit
    # of the model at a real pole crossing z = 1 (2.7e4 instead of 1.19e5); from 40 s
    # records s = 75 is as good as s = 50. The model has a drift mode 12 s of data cannot
    # place (|z| = 0.9999, 0.016 Hz; other seeds put one outside the unit circle, which
    # Listing B.27's stabilisation moves to 1 - 1e-8); identified_plant drops it.
    model = identify_roving(list(exps), order=60, s=50, stabilize=True, on_unobservable="raise")
    assert model.unobservable_positions == ()
    pts = platform_points()
    ident_plant = identified_plant(
        model, camp.meta.geometry, cold_plate=pts["cold_plate"], poi=pts["poi"]
    )
    plant, lin = ideal_linear  # the plant with an ideal chain and its linearisation
    return plant, lin, ident_plant, path


@pytest.mark.slow
def test_iff_designed_on_an_identified_model_keeps_80_percent_of_its_improvement(
    ideal_campaign_designs, shared_design
):
    # IFF tuned on the identified plant and on the true linearisation, both run in MuJoCo
    # on one coil-noise disturbance. Measured: 3.84 dB both (table x/y damping 0.02);
    # at 0.004 the true-model design 3.45 dB (the plain IFF without its roll-off 2.85).
    from cvip_sim.control import closed_loop as cl
    from cvip_sim.control.design import design_controller
    from cvip_sim.control.evaluation import evaluate

    plant, lin, ident_plant, _ = ideal_campaign_designs
    k_true = shared_design("iff", lin)
    k_ident = design_controller("iff", ident_plant)
    loop = loops.feedback_interconnection(lin, k_ident)
    assert loops.stability(np.linalg.eigvals(loop.A), 1e-3).stable
    d = cl.noise_disturbance(8.0, rms=0.05, band=(5.0, 60.0), seed=21)
    open_ = cl.run_open_loop(plant, d, seed=22)
    gains = {}
    for name, k in (("true", k_true), ("identified", k_ident)):
        closed = cl.run_closed_loop(plant, k, d, seed=22)
        rep = evaluate(closed, open_, objective=("a_x", "a_y", "a_z"), transient=1.0)
        gains[name] = rep.weighted_reduction_db
    assert gains["true"] > 3.0
    assert gains["identified"] >= 0.8 * gains["true"]


@pytest.mark.slow
def test_wiener_designed_on_an_identified_model_keeps_80_percent_of_its_improvement(
    ideal_campaign_designs, cold_plate_feedforward, shared_design
):
    # The nominal Wiener filter against the cold-plate vibration the shaker replicates
    # (C_vc with its default lag, designed on the true linearisation: it is the test rig,
    # not the controller), designed on the identified plant and on the true linearisation,
    # both run in MuJoCo on one disturbance realisation. Measured: 6.46 dB true, 6.42 dB
    # identified (99 %; 8.63 / 8.52 dB with the tangential coils before issue 17, whose
    # plant left more of the weighted POI variance to the piezos: exact linear design
    # values 5.99 dB now, 8.77 dB then). Before (effort weight 1e-3, drift mode kept) the
    # identified design's loop had a pole at |z| = 1.00028 (0.36 Hz) on the plant and diverged.
    from cvip_sim.control import closed_loop as cl
    from cvip_sim.control import design as recipes
    from cvip_sim.control.evaluation import evaluate
    from cvip_sim.control.weighting import band_weighting

    plant, lin, ident_plant, _ = ideal_campaign_designs
    _, c_vc = cold_plate_feedforward  # seed 0, on the true linearisation `lin`
    dist = cl.feedforward_disturbance(c_vc, 12.0, sample_rate=plant.control_rate, seed=0)
    open_loop = cl.run_open_loop(plant, dist, seed=1)
    j = band_weighting([f"poi_{x}" for x in recipes.OBJECTIVE], lin.dt)
    gains = {}
    for name, plant_model in (("true", lin), ("identified", ident_plant)):
        k = shared_design("wiener", plant_model, c_vc)
        loop = loops.feedback_interconnection(lin, k)
        assert loops.stability(np.linalg.eigvals(loop.A), lin.dt).stable, name
        rec = cl.run_closed_loop(plant, k, dist, seed=1)
        assert rec.divergence is None, name
        rep = evaluate(rec, open_loop, weighting=j, objective=recipes.OBJECTIVE)
        gains[name] = rep.weighted_reduction_db
    assert gains["true"] > 6.0
    assert gains["identified"] >= 0.8 * gains["true"]


def _drifting(model: RovingModel) -> RovingModel:
    """``model`` with a drift mode as PO-MOESP returns it from short records after Listing
    B.27's stabilisation: ``|z| = 1 - 1e-8``, a DC gain far above anything the CVIP has."""
    sys_ = model.system
    n, m, p = sys_.nstates, sys_.ninputs, sys_.noutputs
    rng = np.random.default_rng(5)
    A = np.block(
        [[np.asarray(sys_.A), np.zeros((n, 1))], [np.zeros((1, n)), np.full((1, 1), 1 - 1e-8)]]
    )
    B = np.vstack([np.asarray(sys_.B), 1e-6 * rng.standard_normal((1, m))])
    C = np.hstack([np.asarray(sys_.C), 1e-3 * rng.standard_normal((p, 1))])
    return dataclasses.replace(
        model,
        system=control.ss(
            A,
            B,
            C,
            sys_.D,
            sys_.dt,
            inputs=list(sys_.input_labels),
            outputs=list(sys_.output_labels),
        ),
    )


def test_the_design_plant_drops_the_drift_modes_the_data_cannot_place(truth_and_model):
    lin, model = truth_and_model
    n = model.system.nstates
    drifting = _drifting(model)
    frames, pts = _world_frames(), platform_points()
    kw = {"cold_plate": pts["cold_plate"], "poi": pts["poi"]}
    clean = identified_plant(model, frames, **kw)
    kept = identified_plant(drifting, frames, **kw)
    raw = identified_plant(drifting, frames, min_mode_hz=None, **kw)
    assert clean.nstates == lin.nstates  # the true model has no mode below 0.05 Hz
    assert (kept.nstates, raw.nstates) == (n, n + 1)
    f = np.array([0.0, 0.01, 1.0, 16.0, 228.0])
    want = transmissibility.frequency_response(clean, f)
    np.testing.assert_allclose(
        transmissibility.frequency_response(kept, f),
        want,
        rtol=1e-6,
        atol=1e-9 * np.abs(want).max(),
    )
    # without the drop the drift dominates the piezo path at DC
    dc = transmissibility.frequency_response(raw, f[:1], outputs=list(SENSOR_NAMES))
    assert np.abs(dc).max() > 1e3 * np.abs(want[:1, :3]).max()


def _drift_design_reduction_db(truth_and_model, cold_plate_feedforward, min_hz) -> float:
    """Exact weighted POI reduction of a Wiener design on the drifting identified model,
    scored on the true linearisation under the cold-plate disturbance (-inf: unstable)."""
    from cvip_sim.control import design as recipes
    from cvip_sim.control.interconnect import close_loop, closed_loop_poles
    from cvip_sim.control.statespace import h2_norm_squared, select, series
    from cvip_sim.control.weighting import band_weighting

    lin, model = truth_and_model
    frames, pts = _world_frames(), platform_points()
    kw = {"cold_plate": pts["cold_plate"], "poi": pts["poi"]}
    # C_vc (seed 0, default weights) of the true linearisation: the same bits from `lin`,
    # whose voice-coil -> cold-plate block is the session's.
    _, c_vc = cold_plate_feedforward
    z = [f"poi_{c}" for c in recipes.OBJECTIVE]
    j = band_weighting(z, lin.dt)
    d = list(c_vc.output_labels)
    passive = h2_norm_squared(series(j, select(lin, inputs=d, outputs=z), c_vc))
    design = identified_plant(_drifting(model), frames, min_mode_hz=min_hz, **kw)
    k = recipes.design_controller("wiener", design, c_vc)
    if np.max(np.abs(closed_loop_poles(lin, k))) >= 1.0:
        return -np.inf  # unstable on the plant
    loop = series(j, select(close_loop(lin, k), inputs=d, outputs=z), c_vc)
    return 10 * np.log10(passive / h2_norm_squared(loop))


def test_the_command_rms_does_not_depend_on_the_design_plants_realisation(
    truth_and_model, cold_plate_feedforward
):
    # The drift-dropped design plant has the true plant's transfer function in the Schur
    # basis of drop_slow_modes (||B|| ||C|| 1e8 against 7.6e4). Closed on that
    # realisation, the Stein solve of the effort search's estimate was off: a negative
    # variance for this IFF loop (0.068 V RMS on the true plant), 84.7 V against
    # 0.0685 V for the tuned IFF and 76.7 V against 0.084 V for a Wiener design, so the
    # search raised the effort weight for nothing.
    from cvip_sim.control.design import _command_rms, sensor_noise_model
    from cvip_sim.control.iff import leaky_iff
    from cvip_sim.control.interconnect import closed_loop_poles

    lin, model = truth_and_model
    _, c_vc = cold_plate_feedforward
    pts = platform_points()
    design = identified_plant(
        _drifting(model), _world_frames(), cold_plate=pts["cold_plate"], poi=pts["poi"]
    )
    k = leaky_iff(9.0e4, leak_hz=5.0, dt=float(lin.dt))
    assert np.max(np.abs(closed_loop_poles(lin, k))) < 1.0
    noise = sensor_noise_model()
    want = _command_rms(lin, k, c_vc, noise)
    assert 0.01 < want < 1.0
    assert _command_rms(design, k, c_vc, noise) == pytest.approx(want, rel=1e-6)


def test_a_wiener_design_with_the_drift_mode_dropped_works_on_the_plant(
    truth_and_model, cold_plate_feedforward
):
    # Measured on the plant of issue 17: 5.76 dB, against 5.99 dB for the design on the
    # true model (8.8 before issue 17). It was 4.31 dB (2.96 with multi-threaded BLAS)
    # while the effort search's command estimate was a Stein solve on the design plant's
    # own badly conditioned realisation: 66.6 .. 76.7 V RMS for a controller that needs
    # 0.084 V, so it raised the effort weight tenfold
    # (test_the_command_rms_does_not_depend_on_the_design_plants_realisation).
    got = _drift_design_reduction_db(truth_and_model, cold_plate_feedforward, MIN_MODE_HZ)
    assert got > 0.8 * 5.99


@pytest.mark.xfail(
    strict=True,
    reason="on the plant of issue 17 the drift mode no longer sets the peak gains that "
    "scale the regularisers: kept, the design gives 5.96 dB (dropped 5.76); before "
    "issue 17 it did nothing (< 1 dB, and 0.02 dB on two of seven real 12 s campaigns)",
)
def test_a_drift_mode_left_in_the_design_plant_spoils_the_wiener_design(
    truth_and_model, cold_plate_feedforward
):
    # With the drift kept, the filter's loop on the plant had a pole at |z| = 1 + 9e-7.
    assert _drift_design_reduction_db(truth_and_model, cold_plate_feedforward, None) < 1.0


@pytest.mark.slow
def test_the_cli_designs_on_an_identified_model_file(ideal_campaign_designs, tmp_path, capsys):
    # identify --out, then closed-loop --design-model: the Wiener filter designed on the
    # file's model runs against the cold plate. The design keeps the default chain's
    # sensor noise although the plant has ideal sensors (cvip_sim.cli.closed_loop: with
    # zero noise the loop on the plant had |z| = 1.0046 once the table's x/y damping
    # went to 0.004, and 1.0015 behind the elliptic chain of issue 17). Measured (6 s):
    # 5.32 dB, true model 10.53 dB (zero noise before the light damping: 10.07 dB).
    from cvip_sim.cli import main

    campaign_file = ideal_campaign_designs[3]
    model_file = tmp_path / "model.npz"
    argv = ["identify", str(campaign_file), "--order", "60", "-s", "50", "--stabilize"]
    assert main([*argv, "--delay", "0", "--out", str(model_file)]) == 0
    capsys.readouterr()
    argv = ["closed-loop", "--controller", "wiener", "--disturbance", "coldplate"]
    code = main([*argv, "--ideal-sensors", "--duration", "6", "--design-model", str(model_file)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert f"designed on {model_file}" in text and "default chain's sensor noise" in text
    assert "linear-model loop: stable" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("weighted J a_poi"))
    assert float(line.split("reduction")[1].split("dB")[0]) > 4.0


def _saved(model: RovingModel, path, steps=()):
    from ident.roving_file import save_roving_model

    return save_roving_model(model, path, preprocessing=steps)


def test_a_design_model_file_gets_back_the_delay_its_data_lost(truth_and_model, tmp_path):
    from cvip_sim.control.design import load_design_plant
    from ident.preprocess import StepRecord

    lin, model = truth_and_model
    plain = load_design_plant(_saved(model, tmp_path / "plain.npz"))
    steps = (StepRecord("detrend", {"type": "linear"}), StepRecord("remove_delay", {"delay": 2}))
    with pytest.warns(UserWarning, match="delay removed"):
        delayed = load_design_plant(_saved(model, tmp_path / "delayed.npz", steps))
    assert delayed.nstates == plain.nstates + 2 * plain.ninputs
    assert list(delayed.input_labels) == list(plain.input_labels)
    assert list(delayed.output_labels) == list(plain.output_labels)
    f = np.array([5.0, 30.0, 120.0])
    shift = np.exp(-2j * np.pi * f * 2 * float(lin.dt))[:, None, None]
    want = transmissibility.frequency_response(plain, f) * shift
    got = transmissibility.frequency_response(delayed, f)
    # 1e-4 of rounding in the 200-state response; a delay of one sample too few or too
    # many would be off by 0.19 .. 0.75 rad
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-6 * np.abs(want).max())


def test_a_design_model_file_it_cannot_use_is_refused_by_name(truth_and_model, tmp_path):
    from cvip_sim.cli import main
    from cvip_sim.control.design import load_design_plant
    from ident.preprocess import StepRecord

    _, model = truth_and_model
    outputs_only = StepRecord("highpass", {"cutoff": 3.0, "signals": "outputs"})
    path = _saved(model, tmp_path / "hp.npz", (outputs_only,))
    with pytest.raises(ValueError, match="outputs only"):
        load_design_plant(path)
    path = _saved(model, tmp_path / "odd.npz", (StepRecord("resample", {"factor": 2}),))
    with pytest.raises(ValueError, match="resample"):
        load_design_plant(path)
    few = _saved(_as_roving_model(truth_and_model[0], positions=(2, 4, 8, 9)), tmp_path / "f")
    with pytest.raises(ValueError, match=f"--design-model {few}.*three non-collinear"):
        load_design_plant(few)
    good = _saved(model, tmp_path / "good.npz")
    argv = ["closed-loop", "--controller", "cautious", "--design-model", str(good)]
    assert main([*argv, "--duration", "3"]) == 2
