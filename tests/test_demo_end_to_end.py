"""``cvip-sim demo`` (cvip_sim.cli.demo_pipeline): the pipeline at a reduced size, read back."""

from __future__ import annotations

import importlib
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import rerun
from test_demo_campaign_rrd import blueprint_origins, read_rrd, scalars, static

from cvip_sim.cli import demo_identify, demo_loop
from cvip_sim.cli import demo_pipeline as demo_mod
from cvip_sim.cli.demo_identify import voice_coil_experiments
from cvip_sim.cli.demo_pipeline import DEMO_FILES, DemoConfig, run_demo
from cvip_sim.viz import layout as L
from cvip_sim.viz.campaign import roving_label
from cvip_sim.viz.rerun_signals import vaf_markdown
from ident.experiment import RovingExperiment

#: The reduced demo of CI: 2 positions, 4 s (3 s train), order 8, s = 20, both controllers
#: for 2 s.
SMALL = DemoConfig(
    positions=(2, 3),
    duration=4.0,
    train_seconds=3.0,
    order=8,
    s=20,
    closed_loop_seconds=2.0,
    controllers=("iff", "wiener"),
)

#: Controller labels of the reduced demo.
LABELS = ("IFF", "Wiener")

#: Lowest weighted POI acceleration reduction [dB] per controller of the reduced demo:
#: a broken controller gives 0 dB or less. Measured 1.83 dB for IFF since the table's
#: x/y damping went to 0.004 (issue 17: the lightly damped 224 Hz pair, which IFF leaves
#: alone, now carries more of the weighted POI power; 2.73 dB before), 2.97 dB for the
#: Wiener filter before it (2 s loops; the 12 s runs of test_control_feedback_mujoco
#: give 3.77 and 4.96 dB); 4.8 and 7.9 dB on the plant before the radial coils, whose
#: payload vibration was mostly horizontal, where the Wiener filter gained most.
REDUCTION_FLOORS_DB = {"IFF": 1.2, "Wiener": 2.0}

#: Lowest validation VAF [%] per output of the reduced demo (4 s per position, order 8),
#: for the outputs the reduced model explains well; measured per position, on two
#: versions of the identification defaults (the other rows, piezo_3 and roving x/y, moved
#: between 2 and 88 % with them).
VAF_FLOORS = {
    "piezo_1": 55.0,  # 69, 69 / 88, 88
    "piezo_2": 40.0,  # 52, 52 / 89, 89
    "acc_1_x": 55.0,  # 75, 75 / 71, 70
    "acc_1_y": 40.0,  # 75, 75 / 51, 52
    "acc_1_z": 85.0,  # 95, 95 / 94, 94
    "roving z": 65.0,  # 92, 95 / 90, 84; 74.8 with the light table x/y damping
}

#: Every figure of the reduced demo.
PLOTS = (
    "bode.png",
    "psd_voice_coil_reference.png",
    "psd_voice_coil_roving.png",
    "singular_values.png",
    "transmissibility_iff.png",
    "transmissibility_iff_model.png",
    "transmissibility_wiener.png",
    "transmissibility_wiener_model.png",
    "vaf.png",
)


def _refuse_viewer(*args, **kwargs):
    raise AssertionError("a viewer process was started in headless mode")


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory, shared_design):
    out = tmp_path_factory.mktemp("demo") / "out"
    # Leftovers of an earlier run with other controllers must not survive this one.
    (out / DEMO_FILES["plots"]).mkdir(parents=True)
    (out / DEMO_FILES["closed_loop"]).write_bytes(b"stale")
    # ... nor the partial campaign of an interrupted run (here not even HDF5).
    (out / (DEMO_FILES["campaign"] + ".partial")).write_bytes(b"stale")
    (out / DEMO_FILES["plots"] / "transmissibility_cautious.png").write_bytes(b"stale")
    lines: list[str] = []
    with pytest.MonkeyPatch.context() as mp:
        # the server sink's name as the recorder looks it up (renamed in rerun 0.4x)
        sink = "RelayServerSink" if hasattr(rerun, "RelayServerSink") else "GrpcServerSink"
        for name in ("spawn", sink, "serve_grpc"):
            mp.setattr(rerun, name, _refuse_viewer)
        # The demo's designs (default plant, seed 0) are those of the closed-loop tests:
        # the session's memo of design_controller computes each once.
        mp.setattr(demo_loop, "design_controller", shared_design)
        result = run_demo(out, SMALL, progress=False, say=lines.append)
    return out, result, lines


@pytest.mark.slow
def test_demo_writes_every_output(demo_run):
    from cvip_sim.control.runs_file import load_runs
    from ident.data import load_campaign

    out, result, _ = demo_run
    assert not result.skipped and not result.failed
    want = {k: out / v for k, v in DEMO_FILES.items() if k != "plots"}
    want.update({f"plot:{p.removesuffix('.png')}": out / "plots" / p for p in PLOTS})
    assert result.files == want
    assert sorted(p.name for p in out.iterdir()) == sorted(DEMO_FILES.values())
    assert sorted(p.name for p in (out / DEMO_FILES["plots"]).iterdir()) == list(PLOTS)
    for p in (out / DEMO_FILES["plots"]).iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000
    campaign = load_campaign(out / DEMO_FILES["campaign"])
    experiments = campaign.experiments("voice_coil")
    assert [e.position for e in experiments] == list(SMALL.positions)
    assert all(e.n_samples == SMALL.duration * 1e3 for e in experiments)
    assert set(campaign.truth.models) == set(SMALL.positions)
    runs = load_runs(out / DEMO_FILES["closed_loop"])
    assert set(runs) == {"open_loop", "iff", "wiener"}
    assert all(r.n_samples == SMALL.closed_loop_seconds * 1e3 for r in runs.values())
    assert read_rrd(out / DEMO_FILES["recording"])  # readable, checked in detail below
    # No temporary file is left next to the outputs.
    assert not [p for p in out.rglob(".*")]


@pytest.mark.slow
def test_demo_prints_its_progress_the_figures_and_the_times(demo_run):
    _, result, lines = demo_run
    text = "\n".join(lines)
    for k, stage in enumerate(["campaign", "identification", "closed loop"], start=1):
        assert any(line.startswith(f"[{k}/5] {stage}:") for line in lines)
    for k, p in enumerate(SMALL.positions, start=1):
        assert f"      position {p} simulated ({k}/{len(SMALL.positions)}, " in text
    assert tuple(result.reductions_db) == LABELS
    for label, red in result.reductions_db.items():
        assert red["weighted"] > REDUCTION_FLOORS_DB[label], (label, red)
        line = f"      {label}: weighted POI acceleration reduction {red['weighted']:+.1f} dB"
        assert any(x.startswith(f"{line} (POI ") for x in lines)
        parts = ", ".join(f"{c} {red[c]:+.1f}" for c in ("a_x", "a_y", "a_z"))
        summary = f"  {label}: weighted POI acceleration {red['weighted']:+.1f} dB vs passive"
        assert f"{summary} (POI {parts} dB)" in lines
    stages = ["campaign", "identification", "closed loop", "recording", "plots"]
    parts = ["linearisation", "C_vc design", "open-loop run"]
    parts += [f"{label} {what}" for label in LABELS for what in ("design", "run", "evaluation")]
    loop_parts = [f"closed loop: {p}" for p in parts]
    assert list(result.timings) == [*stages[:3], *loop_parts, *stages[3:]]
    assert list(result.cpu_seconds) == stages
    assert all(v >= 0 for v in (*result.timings.values(), *result.cpu_seconds.values()))
    for name in stages:
        want = f"    {name}: {result.timings[name]:.1f} ({result.cpu_seconds[name]:.1f} CPU)"
        assert want in lines
    assert lines[-1] == f"demo complete: outputs in {result.out_dir}"
    assert "INCOMPLETE" not in text


@pytest.mark.slow
def test_demo_prints_and_saves_the_vaf_table(demo_run):
    out, result, lines = demo_run
    text = "\n".join(lines)
    assert result.vaf_table in text
    assert (out / DEMO_FILES["vaf"]).read_text() == result.vaf_table + "\n"
    assert result.vaf.shape == (9, len(SMALL.positions))
    assert np.all(np.isfinite(result.vaf)) and np.all((result.vaf >= 0) & (result.vaf <= 100))
    lowest = dict(zip(result.vaf_rows, result.vaf.min(axis=1), strict=True))
    for row, floor in VAF_FLOORS.items():
        assert lowest[row] > floor, (row, lowest)
    assert result.vaf.mean() > 55.0, result.vaf  # measured 65 % / 71 %
    # The table shows the VAF values it was made from, rounded to whole percent.
    first_row = next(line for line in result.vaf_table.splitlines() if line.startswith("piezo_1"))
    cells = [float(c.rstrip("%")) for c in first_row.split("|")[1].split()]
    np.testing.assert_allclose(cells, np.round(result.vaf[0]), atol=0.5 + 1e-9)
    lows = zip(result.vaf_rows, result.vaf.min(axis=1), strict=True)
    worst = ", ".join(f"{r} {v:.0f}%" for r, v in lows)
    assert f"  lowest validation VAF per output: {worst}" in lines


@pytest.mark.slow
def test_demo_recording_holds_the_campaign_and_the_identification(demo_run):
    out, result, _ = demo_run
    from ident.data import load_campaign

    path = out / DEMO_FILES["recording"]
    rec = read_rrd(path)
    experiments = load_campaign(out / DEMO_FILES["campaign"]).experiments("voice_coil")
    t, ref = scalars(rec, "series/reference")
    np.testing.assert_array_equal(ref, np.vstack([e.y_ref for e in experiments]))
    n = experiments[0].n_samples
    assert t.size == n * len(experiments)
    gap = 1.0
    assert t[-1] == round(((len(experiments) - 1) * (SMALL.duration + gap) + (n - 1) / 1e3) * 1e9)
    for e in experiments:
        _, y = scalars(rec, L.series_path("roving", roving_label(e.position)))
        np.testing.assert_array_equal(y, e.y_rov)
    sv = result.model.singular_values
    (kept,) = static(rec, L.singular_values_path("kept"), "BarChart:values")
    assert kept["shape"] == [SMALL.order]
    np.testing.assert_allclose(kept["buffer"], np.log10(sv[: SMALL.order]), rtol=1e-12)
    (doc,) = static(rec, L.vaf_path("vaf"), "TextDocument:text")
    table = vaf_markdown(result.vaf, result.vaf_rows, [str(p) for p in SMALL.positions])
    assert doc == f"### Validation VAF [%], order {SMALL.order}, s = {SMALL.s}\n\n{table}"
    stores, origins = blueprint_origins(path)
    assert len(stores) == 1
    assert {"world", "analysis/singular_values", "analysis/vaf", "analysis/psd"} <= origins


@pytest.mark.slow
def test_demo_closed_loop_is_printed_saved_and_recorded(demo_run):
    from cvip_sim.control.runs_file import load_runs

    out, result, lines = demo_run
    assert not result.skipped and not result.failed
    runs = load_runs(out / DEMO_FILES["closed_loop"])
    keys = [label.lower() for label in LABELS]
    assert set(runs) == {"open_loop", *keys}
    rec = read_rrd(out / DEMO_FILES["recording"])
    t_end = len(SMALL.positions) * (SMALL.duration + 1.0)
    for key in keys:
        t, cmd = scalars(rec, L.series_path("controller", key))
        np.testing.assert_array_equal(cmd, runs[key].u[:, 3:])
        want_t = np.round((t_end + runs[key].time) * 1e9).astype(np.int64)
        np.testing.assert_array_equal(t, want_t)
    for key in ("open_loop", *keys):
        _, poi = scalars(rec, L.series_path("ground_truth", f"poi_{key}"))
        np.testing.assert_array_equal(poi, runs[key].poi_acc)
    f, ol = scalars(rec, L.transmissibility_path("open_loop"), L.FREQUENCY)
    _, clo = scalars(rec, L.transmissibility_path("closed_loop"), L.FREQUENCY)
    # Three pedestal -> POI paths per controller, on increasing frequencies.
    assert ol.shape == clo.shape and ol.shape[1] == 3 * len(LABELS) and np.all(np.diff(f) > 0)
    # The weighted reductions printed are those of the saved runs.
    from cvip_sim.control.design import OBJECTIVE
    from cvip_sim.control.evaluation import evaluate
    from cvip_sim.control.weighting import band_weighting

    j = band_weighting([f"poi_{c}" for c in OBJECTIVE], 1e-3)
    for label, key in zip(LABELS, keys, strict=True):
        rep = evaluate(runs[key], runs["open_loop"], weighting=j, objective=OBJECTIVE)
        assert rep.weighted_reduction_db == pytest.approx(
            result.reductions_db[label]["weighted"], abs=1e-9
        )
    assert not (out / DEMO_FILES["plots"] / "transmissibility_cautious.png").exists()
    assert "demo complete" in "\n".join(lines)


def verify_in_viewer(path) -> None:
    """``rerun rrd verify``: the installed rerun (the viewer of ``rerun demo.rrd``) loads it."""
    proc = subprocess.run(
        [sys.executable, "-m", "rerun_cli", "rrd", "verify", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 file verified without error" in proc.stdout + proc.stderr


@pytest.mark.slow
def test_the_demo_recording_opens_in_the_installed_viewer(demo_run):
    out, _, _ = demo_run
    verify_in_viewer(out / DEMO_FILES["recording"])


def test_a_recording_of_every_kind_opens_in_the_installed_viewer(tmp_path):
    # The fast check of the .rrd format (the floors' CI venv runs only the fast tests):
    # model geometry, a series, singular values and a VAF table, as the demo logs them.
    from cvip_sim.sim.model import build_model
    from cvip_sim.viz.recorder import Recorder

    path = tmp_path / "small.rrd"
    with Recorder(path) as rec:
        rec.log_model(build_model(), magnification=500.0)
        t = np.arange(50) / 1e3
        rec.log_series("reference", t, np.column_stack([t, -t]), ["a", "b"], ["V", "V"])
        rec.log_singular_values(np.array([1.0, 0.3, 0.01]), order=2)
        rec.log_vaf_table(np.array([[97.0], [12.0]]), row_labels=["a", "b"], col_labels=["2"])
    verify_in_viewer(path)
    # ... and a broken one does not: the check is not a formality.
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(AssertionError, match="failed"):
        verify_in_viewer(path)


def test_missing_closed_loop_module_is_reported_not_hidden(monkeypatch):
    real = importlib.import_module

    def import_module(name, *args):
        if name == "cvip_sim.cli.demo_loop":
            raise ModuleNotFoundError(
                "No module named 'cvip_sim.control.closed_loop'",
                name="cvip_sim.control.closed_loop",
            )
        return real(name, *args)

    monkeypatch.setattr(demo_mod.importlib, "import_module", import_module)
    loop, reason = demo_mod.closed_loop_stage(SMALL, None, print)
    assert loop is None
    assert "'cvip_sim.control.closed_loop'" in reason and "not available in this version" in reason


def test_no_controller_is_a_named_skip():
    loop, reason = demo_mod.closed_loop_stage(replace(SMALL, controllers=()), None, print)
    assert loop is None and "no controller" in reason


def test_other_errors_of_the_closed_loop_stage_propagate(monkeypatch):
    def import_module(name, *args):
        raise ImportError("cannot import name 'run_closed_loop'")

    monkeypatch.setattr(demo_mod.importlib, "import_module", import_module)
    with pytest.raises(ImportError, match="run_closed_loop"):
        demo_mod.closed_loop_stage(SMALL, None, print)


def test_config_validates_its_fields():
    assert DemoConfig().positions == (2, 3, 4, 5, 6, 7)
    spec = SMALL.campaign_spec()
    assert spec.phases == ("voice_coil",) and spec.roving_mass == 0.0
    assert spec.positions == (2, 3) and spec.duration == 4.0
    with pytest.raises(ValueError, match="train_seconds"):
        DemoConfig(duration=5.0, train_seconds=5.0)
    with pytest.raises(ValueError, match="order"):
        DemoConfig(order=0)
    with pytest.raises(ValueError, match="positions"):
        DemoConfig(positions=())
    with pytest.raises(ValueError, match="workers"):
        DemoConfig(workers=0)
    with pytest.raises(ValueError, match="controllers"):
        DemoConfig(controllers=("lqg",))
    with pytest.raises(TypeError, match="DemoConfig"):
        run_demo("x", config={"order": 3})


def test_voice_coil_experiments_keep_only_vc_columns():
    rng = np.random.default_rng(0)
    u = rng.standard_normal((50, 6))
    e = RovingExperiment(
        u=u,
        y_ref=rng.standard_normal((50, 2)),
        y_rov=rng.standard_normal((50, 1)),
        position=4,
        input_names=("pz_1", "vc_2", "pz_2", "vc_1", "vc_3", "pz_3"),
        input_units=("V", "A", "V", "A", "A", "V"),
    )
    (v,) = voice_coil_experiments([e])
    np.testing.assert_array_equal(v.u, u[:, [3, 1, 4]])
    assert v.input_names == ("vc_1", "vc_2", "vc_3") and v.input_units == ("A",) * 3
    np.testing.assert_array_equal(v.y_ref, e.y_ref)
    with pytest.raises(KeyError, match="vc_1"):
        voice_coil_experiments([RovingExperiment(u=u[:, :2], y_ref=e.y_ref, y_rov=e.y_rov)])


def test_demo_command_is_registered():
    from cvip_sim.cli import build_parser

    args = build_parser().parse_args(["demo", "--out", "somewhere"])
    assert args.out == "somewhere" and args.func.__module__ == "cvip_sim.cli.demo"


@pytest.mark.slow
def test_a_failed_controller_makes_the_demo_incomplete_with_its_outputs(tmp_path, monkeypatch):
    from cvip_sim.cli.demo_loop import DemoLoop
    from cvip_sim.viz import campaign as campaign_recording

    failures = {"shaker feedforward C_vc": "design failed: no Riccati solution"}
    failures["IFF"] = "not run: no shaker feedforward C_vc"
    loop = DemoLoop(runs={}, reports={}, transient=0.5, failures=failures, timings={"x": 1.0})

    def stage(config, recorder, say, *, t0=0.0):
        return loop, None

    # The figures are checked above; here they would only cost time.
    monkeypatch.setattr(demo_mod, "closed_loop_stage", stage)
    monkeypatch.setattr(demo_identify, "identification_plots", lambda *a: [])
    monkeypatch.setattr(campaign_recording, "plot_campaign_psds", lambda *a: [])
    tiny = replace(SMALL, duration=2.0, train_seconds=1.5, order=4, s=10)
    lines: list[str] = []
    result = run_demo(tmp_path / "out", tiny, progress=False, say=lines.append)
    assert result.failed == {f"closed loop, {k}": v for k, v in failures.items()}
    assert result.reductions_db == {} and not result.skipped
    i = lines.index("demo INCOMPLETE:")
    assert lines[i + 1 :] == [
        "  - FAILED closed loop, shaker feedforward C_vc: design failed: no Riccati solution",
        "  - FAILED closed loop, IFF: not run: no shaker feedforward C_vc",
    ]
    assert "demo complete" not in "\n".join(lines)
    # What did run is written; no closed-loop file pretends the loop ran.
    out = tmp_path / "out"
    written = sorted(p.name for p in out.iterdir())
    assert written == ["campaign.h5", "demo.rrd", "plots", "vaf_table.txt"]
    assert result.timings["closed loop: x"] == 1.0
