"""The campaign's rerun recording and PSD plots (cvip_sim.viz.campaign), read back."""

from __future__ import annotations

import collections

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun
from rerun.chunk import RrdReader

from cvip_sim.experiments.campaign import ExperimentResult
from cvip_sim.experiments.spec import CampaignSpec
from cvip_sim.sim.model import build_model
from cvip_sim.viz import layout as L
from cvip_sim.viz.campaign import (
    TRUTH_UNITS,
    CampaignLogger,
    log_missing,
    plot_campaign_psds,
    psd_of_experiment,
    roving_label,
    roving_site,
    run_recorded_campaign,
)
from cvip_sim.viz.recorder import Recorder
from cvip_sim.viz.rerun_scene import ACTIVE_SITE_RGBA
from ident.campaign_format import ExperimentTruth
from ident.experiment import RovingExperiment
from ident.rigid_body import DOF_NAMES

FS = 1000.0
N = 400


# --------------------------------------------------------------------------- reading
def read_rrd(path):
    """entity -> list of (is_static, {timeline: int64 index}, {component: values})."""
    out = collections.defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        index, comps = {}, {}
        for name in batch.schema.names:
            col = batch.column(name)
            if name in chunk.timeline_names:
                index[name] = np.asarray(col.cast(pa.int64()))
            elif ":" in name:
                comps[name] = col.to_pylist()
        comps["row_id"] = batch.column("rerun.controls.RowId").to_pylist()
        out[chunk.entity_path].append((chunk.is_static, index, comps))
    return out


def temporal(rec, entity, component, timeline=L.TIME):
    """All temporal rows of one component, sorted by time then row id."""
    idx, vals, rows = [], [], []
    for is_static, index, comps in rec["/" + entity]:
        if is_static or component not in comps:
            continue
        idx += list(index[timeline])
        vals += comps[component]
        rows += comps["row_id"]
    order = sorted(range(len(idx)), key=lambda i: (idx[i], rows[i]))
    return np.array([idx[i] for i in order]), [vals[i] for i in order]


def static(rec, entity, component):
    found = [c[component] for s, _, c in rec["/" + entity] if s and component in c]
    assert found, f"no static {component} on {entity}"
    return found[-1][0]


def scalars(rec, entity, timeline=L.TIME):
    t, v = temporal(rec, entity, "Scalars:scalars", timeline)
    return t, np.array(v, dtype=float)


def blueprint_origins(path):
    reader = RrdReader(path)
    stores = list(reader.blueprints())
    origins = set()
    for store in stores:
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:space_origin" in batch.schema.names:
                origins |= {v[0] for v in batch.column("ViewBlueprint:space_origin").to_pylist()}
    return stores, origins


# -------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return build_model()


def site_body(model: mujoco.MjModel, site: str) -> str:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.site_bodyid[sid])


def synthetic_result(position: int, seed: int) -> ExperimentResult:
    rng = np.random.default_rng(seed)
    t = np.arange(N) / FS
    exp = RovingExperiment(
        u=rng.standard_normal((N, 6)),
        y_ref=rng.standard_normal((N, 6)) + np.array([0, 0, 0, 0, 0, 9.81]),
        y_rov=np.sin(2 * np.pi * 37 * t)[:, None] * [1, 2, 3] + rng.standard_normal((N, 3)),
        position=position,
        phase="voice_coil",
        sample_rate=FS,
        input_names=("vc_1", "vc_2", "vc_3", "pz_1", "pz_2", "pz_3"),
        ref_names=("piezo_1", "piezo_2", "piezo_3", "acc_1_x", "acc_1_y", "acc_1_z"),
        rov_names=tuple(f"acc_{position}_{a}" for a in "xyz"),
        input_units=("A",) * 3 + ("V",) * 3,
        ref_units=("V",) * 3 + ("m/s^2",) * 3,
        rov_units=("m/s^2",) * 3,
    )
    truth = ExperimentTruth(rng.standard_normal((N, 6)), rng.standard_normal((N, 6)))
    return ExperimentResult(exp, truth, 1.0, {})


SPEC = CampaignSpec(positions=(2, 5), phases=("voice_coil",), duration=N / FS, settle=0.1)


@pytest.fixture(scope="module")
def logged(tmp_path_factory, model):
    """Two experiments delivered in reverse run order, as a pool may finish them."""
    path = tmp_path_factory.mktemp("rrd") / "campaign.rrd"
    results = {2: synthetic_result(2, 1), 5: synthetic_result(5, 2)}
    with Recorder(path) as rec:
        rec.log_model(model, magnification=500.0)
        logger = CampaignLogger(SPEC, rec, gap=0.5)
        logger(results[5])
        logger(results[2])
        logger.finish()
    return path, read_rrd(path), results, logger


# ---------------------------------------------------------------------------- tests
def test_experiments_sit_in_run_order_with_their_values(logged):
    _, rec, results, logger = logged
    for k, position in enumerate(SPEC.positions):
        assert logger.t0(position, "voice_coil") == pytest.approx(k * (N / FS + 0.5))
    t, v = scalars(rec, "series/inputs")
    t0s = [logger.t0(p, "voice_coil") for p in SPEC.positions]
    expected_t = np.concatenate([np.round((t0 + np.arange(N) / FS) * 1e9) for t0 in t0s])
    assert v.shape == (2 * N, 6)
    np.testing.assert_array_equal(t, expected_t.astype(np.int64))
    np.testing.assert_array_equal(v, np.vstack([results[p].experiment.u for p in SPEC.positions]))
    _, ref = scalars(rec, "series/reference")
    np.testing.assert_array_equal(
        ref, np.vstack([results[p].experiment.y_ref for p in SPEC.positions])
    )
    # Time range: first sample of the first experiment to the last of the last.
    assert t[0] == 0 and t[-1] == round((t0s[-1] + (N - 1) / FS) * 1e9)


def test_each_roving_triad_has_its_own_entity_with_names(logged):
    _, rec, results, logger = logged
    for position in SPEC.positions:
        entity = L.series_path("roving", roving_label(position))
        t, v = scalars(rec, entity)
        e = results[position].experiment
        assert v.shape == (N, 3)
        np.testing.assert_array_equal(v, e.y_rov)
        t0 = logger.t0(position, "voice_coil")
        assert t[0] == round(t0 * 1e9) and t.size == N
        names = static(rec, entity, "SeriesLines:names")
        assert names == [f"acc_{position}_{a} [m/s^2]" for a in "xyz"]


def test_ground_truth_series(logged):
    """Split by unit, each experiment's mean removed (gravity on a_z), never mixed."""
    _, rec, results, _ = logged
    for label, attr in (("poi", "poi"), ("pedestal", "pedestal_bottom")):
        assert "/" + L.series_path("ground_truth", label) not in rec
        for group, cols in (("angular_acceleration", slice(0, 3)), ("acceleration", slice(3, 6))):
            entity = L.series_path(group, label)
            _, v = scalars(rec, entity)
            blocks = [getattr(results[p].truth, attr)[:, cols] for p in SPEC.positions]
            want = np.vstack([b - b.mean(axis=0) for b in blocks])
            np.testing.assert_allclose(v, want, rtol=0, atol=1e-12)
            names = static(rec, entity, "SeriesLines:names")
            assert names == [
                f"{n} - mean [{u}]"
                for n, u in zip(DOF_NAMES[cols], TRUTH_UNITS[cols], strict=True)
            ]


def test_active_roving_site_is_highlighted_per_experiment(logged, model):
    _, rec, _, logger = logged
    active = int.from_bytes(bytes(ACTIVE_SITE_RGBA), "big")
    for position in SPEC.positions:
        t0 = round(logger.t0(position, "voice_coil") * 1e9)
        for other in SPEC.positions:
            site = roving_site(other)
            t, colors = temporal(rec, L.site_path(site_body(model, site), site), "Points3D:colors")
            at = [c for ti, c in zip(t, colors, strict=True) if ti == t0]
            assert at, f"no style of {site} at {t0} ns"
            assert (at[-1][0] == active) == (other == position)


def test_psds_logged_equal_welch_of_the_data(logged):
    _, rec, results, _ = logged
    for position in SPEC.positions:
        psd = psd_of_experiment(results[position].experiment)
        f, v = scalars(rec, L.psd_path(f"roving_pos{position:02d}_voice_coil"), L.FREQUENCY)
        np.testing.assert_array_equal(f, np.round(psd.freqs * 1000).astype(np.int64))
        np.testing.assert_allclose(v, 10 * np.log10(psd.roving), rtol=1e-12)
    mean_ref = np.mean(
        [psd_of_experiment(results[p].experiment).reference for p in SPEC.positions], axis=0
    )
    _, v = scalars(rec, L.psd_path("reference_voice_coil"), L.FREQUENCY)
    np.testing.assert_allclose(v, 10 * np.log10(mean_ref), rtol=1e-12)


def test_blueprint_and_model_are_in_the_recording(logged):
    path, rec, _, _ = logged
    stores, origins = blueprint_origins(path)
    assert len(stores) == 1
    assert {"world", "series/inputs", "series/roving", "analysis/psd"} <= origins
    assert "/world/bodies/payload" in rec


def test_psd_drops_dc_and_removes_the_gravity_offset():
    e = synthetic_result(3, 4).experiment
    p = psd_of_experiment(e, nperseg=128)
    assert p.freqs[0] > 0 and p.reference.shape == (64, 6) and p.roving.shape == (64, 3)
    # The 37 Hz line of the synthetic roving signal is the peak of every roving channel.
    assert np.all(np.abs(p.freqs[np.argmax(p.roving, axis=0)] - 37) < FS / 128)
    with pytest.raises(TypeError, match="RovingExperiment"):
        psd_of_experiment(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="nperseg"):
        psd_of_experiment(e, nperseg=4)


def test_logger_refuses_duplicates_unknown_and_missing():
    logger = CampaignLogger(SPEC)
    logger(synthetic_result(2, 1))
    with pytest.raises(ValueError, match="already logged"):
        logger(synthetic_result(2, 1))
    with pytest.raises(KeyError, match="not part of the campaign"):
        logger(synthetic_result(9, 1))
    assert logger.missing == [(5, "voice_coil")]
    with pytest.raises(ValueError, match="never logged"):
        logger.finish()
    with pytest.raises(TypeError, match="ExperimentResult"):
        logger(synthetic_result(5, 1).experiment)
    with pytest.raises(ValueError, match="gap"):
        CampaignLogger(SPEC, gap=-1.0)


def test_plot_campaign_psds_refuses_bad_input(tmp_path):
    logger = CampaignLogger(SPEC)
    logger(synthetic_result(2, 1))
    with pytest.raises(ValueError, match="empty"):
        plot_campaign_psds({}, tmp_path)
    with pytest.raises(FileNotFoundError):
        plot_campaign_psds(logger.psds, tmp_path / "nope")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------ real campaign, end to end
TINY = CampaignSpec(
    positions=(2, 8), phases=("voice_coil",), duration=0.3, settle=0.05, roving_mass=0.0
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """``cvip-sim roving --rrd --plots`` on a tiny real campaign, once per module."""
    from cvip_sim.cli import main

    d = tmp_path_factory.mktemp("tiny")
    spec_file = d / "spec.json"
    TINY.save(spec_file)
    out, rrd, plots = d / "c.h5", d / "c.rrd", d / "figs"
    with pytest.MonkeyPatch.context() as mp:
        # the server sink's name as the recorder looks it up (renamed in rerun 0.4x)
        sink = "RelayServerSink" if hasattr(rerun, "RelayServerSink") else "GrpcServerSink"
        for name in ("spawn", sink, "serve_grpc"):
            mp.setattr(rerun, name, _refuse_viewer)
        code = main(
            ["roving", "--out", str(out), "--spec", str(spec_file), "--workers", "1",
             "--rrd", str(rrd), "--plots", str(plots), "--motion-decimation", "50"]
        )  # fmt: skip
    assert code == 0
    return out, rrd, plots


def _refuse_viewer(*args, **kwargs):
    raise AssertionError("a viewer process was started in headless mode")


@pytest.mark.slow
def test_roving_command_writes_recording_equal_to_the_dataset(tiny_run):
    from ident.data import load_campaign

    out, rrd, plots = tiny_run
    rec = read_rrd(rrd)
    campaign = load_campaign(out)
    experiments = campaign.experiments("voice_coil")
    n = TINY.n_samples
    _, u = scalars(rec, "series/inputs")
    np.testing.assert_array_equal(u, np.vstack([e.u for e in experiments]))
    _, poi = scalars(rec, L.series_path("acceleration", "poi"))
    for k, e in enumerate(experiments):
        assert e.position == TINY.positions[k]
        t, y = scalars(rec, L.series_path("roving", roving_label(e.position)))
        np.testing.assert_array_equal(y, e.y_rov)
        assert t.size == n
        truth = campaign.truth.experiment(e.position, "voice_coil")
        a = truth.poi[:, 3:]
        np.testing.assert_allclose(poi[k * n : (k + 1) * n], a - a.mean(axis=0), atol=1e-12)
    assert sorted(p.name for p in plots.iterdir()) == [
        "psd_voice_coil_reference.png",
        "psd_voice_coil_roving.png",
    ]
    for p in plots.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    stores, origins = blueprint_origins(rrd)
    assert len(stores) == 1 and "world" in origins
    # --motion-decimation 50: every 50th sample of each experiment replayed as a pose
    # (plus the rest pose at t = 0), and the poses move.
    t, trans = temporal(rec, L.body_path("payload"), "Transform3D:translation")
    assert len(t) == 1 + len(experiments) * -(-n // 50)
    assert np.ptp(np.array(trans, dtype=float).reshape(len(t), 3)[1:], axis=0).max() > 0


@pytest.mark.slow
def test_resumed_experiments_are_logged_from_the_dataset(tiny_run):
    """A campaign resumed from its partial file never reports the finished experiments to
    on_result: log_missing reads them back so the recording is still complete."""
    from ident.data import load_campaign

    out, _, _ = tiny_run
    logger = CampaignLogger(TINY, None)
    assert log_missing(logger, out) == len(TINY.positions)
    assert logger.missing == [] and log_missing(logger, out) == 0
    for e in load_campaign(out).experiments("voice_coil"):
        np.testing.assert_array_equal(
            logger.psds[(e.position, "voice_coil")].roving, psd_of_experiment(e).roving
        )


def test_failed_run_leaves_no_recording(tmp_path, monkeypatch):
    import cvip_sim.experiments.campaign as campaign_mod

    def boom(*args, **kwargs):
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(campaign_mod, "run_campaign", boom)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run_recorded_campaign(TINY, tmp_path / "c.h5", rrd=tmp_path / "c.rrd")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match=r"\.rrd"):
        run_recorded_campaign(TINY, tmp_path / "c.h5", rrd=tmp_path / "c.txt")
