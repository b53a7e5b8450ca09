"""The demo's closed-loop results (cvip_sim.cli.demo_loop.DemoLoop): figures and recording."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from test_demo_campaign_rrd import read_rrd, scalars, static

from cvip_sim.cli.demo_loop import PATHS, DemoLoop
from cvip_sim.sim.plant import TRUTH_COMPONENTS, TRUTH_UNITS
from cvip_sim.viz import layout as L
from cvip_sim.viz.recorder import Recorder

N, FS, F = 300, 1000.0, 33


def fake_run(rng, controller):
    return SimpleNamespace(
        time=np.arange(N) / FS,
        poi_acc=rng.standard_normal((N, 6)),
        piezo_commands=rng.standard_normal((N, 3)),
        truth_names=TRUTH_COMPONENTS,
        truth_units=TRUTH_UNITS,
        input_names=("vc_1", "vc_2", "vc_3", "pz_1", "pz_2", "pz_3"),
        input_units=("A",) * 3 + ("V",) * 3,
        controller=controller,
    )


def fake_report(rng, open_h):
    freqs = np.linspace(0, 500, F)
    h = rng.standard_normal((F, 6, 6)) + 1j * rng.standard_normal((F, 6, 6))
    h[5, 5, 5] = 0  # a_z -> a_z without excitation at bin 5: left out, not clipped
    h[7, 2, 2] = 0  # alpha_z is not shown: its zero removes nothing
    return SimpleNamespace(
        truth_names=TRUTH_COMPONENTS,
        transmissibility_open=SimpleNamespace(freqs=freqs, h=open_h),
        transmissibility_closed=SimpleNamespace(freqs=freqs, h=h),
        weighted_reduction_db=-3.5,
        poi_reduction_db=np.arange(6.0),
    )


@pytest.fixture
def loop():
    rng = np.random.default_rng(7)
    open_h = rng.standard_normal((F, 6, 6)) + 1j * rng.standard_normal((F, 6, 6))
    runs = {
        "open_loop": fake_run(rng, None),
        "IFF": fake_run(rng, "k1"),
        "Wiener": fake_run(rng, "k2"),
    }
    reports = {"IFF": fake_report(rng, open_h), "Wiener": fake_report(rng, open_h)}
    return DemoLoop(runs=runs, reports=reports, transient=0.5, failures={})


def test_reductions_name_the_weighted_objective_and_every_component(loop):
    red = loop.reductions_db
    assert set(red) == {"IFF", "Wiener"}
    assert red["IFF"]["weighted"] == -3.5
    assert [red["IFF"][c] for c in TRUTH_COMPONENTS] == list(np.arange(6.0))


def test_both_controllers_are_recorded_with_their_values(loop, tmp_path):
    path = tmp_path / "loop.rrd"
    with Recorder(path) as rec:
        loop.log(rec, t0=12.0)
    data = read_rrd(path)
    for label in ("IFF", "Wiener"):
        t, cmd = scalars(data, L.series_path("controller", label.lower()))
        np.testing.assert_array_equal(cmd, loop.runs[label].piezo_commands)
        np.testing.assert_array_equal(
            t, np.round((12.0 + np.arange(N) / FS) * 1e9).astype(np.int64)
        )
    _, poi = scalars(data, L.series_path("ground_truth", "poi_open_loop"))
    np.testing.assert_array_equal(poi, loop.runs["open_loop"].poi_acc)
    assert L.series_path("controller", "open_loop") not in {e.lstrip("/") for e in data}
    # Transmissibility: one entity per loop kind with a column per (controller, path); the
    # bin where an estimate is zero is gone.
    f, closed = scalars(data, L.transmissibility_path("closed_loop"), L.FREQUENCY)
    freqs = np.linspace(0, 500, F)
    keep = np.ones(F, bool)
    keep[[0, 5]] = False
    np.testing.assert_array_equal(f, np.round(freqs[keep] * 1000).astype(np.int64))
    idx = [TRUTH_COMPONENTS.index(c) for c in PATHS]
    want = np.hstack(
        [20 * np.log10(np.abs(loop.reports[k].transmissibility_closed.h[keep][:, idx, idx]))
         for k in ("IFF", "Wiener")]
    )  # fmt: skip
    np.testing.assert_allclose(closed, want, rtol=1e-12)
    names = static(data, L.transmissibility_path("closed_loop"), "SeriesLines:names")
    assert names[0] == f"pedestal {PATHS[0]} -> POI {PATHS[0]} (IFF) (closed loop) [dB]"
    assert names[-1].startswith(f"pedestal {PATHS[-1]} -> POI {PATHS[-1]} (Wiener)")


def test_figures_per_controller_simulated_and_exact(loop, tmp_path):
    from dataclasses import replace

    # Without exact transmissibilities in the reports: the H1 figures only.
    assert [p.name for p in loop.plots(tmp_path)] == [
        "transmissibility_iff.png", "transmissibility_wiener.png",
    ]  # fmt: skip
    rng = np.random.default_rng(11)
    grid = np.linspace(5.0, 45.0, 17)
    exact = {}
    for label, rep in loop.reports.items():
        h_o, h_c = (rng.standard_normal((17, 6, 6)) + 0j for _ in range(2))
        exact[label] = SimpleNamespace(
            **vars(rep),
            exact_open=SimpleNamespace(freqs=grid, h=h_o),
            exact_closed=SimpleNamespace(freqs=grid, h=h_c),
        )
    with_exact = replace(loop, reports=exact)
    written = with_exact.plots(tmp_path)
    assert [p.name for p in written] == [
        "transmissibility_iff.png", "transmissibility_wiener.png",
        "transmissibility_iff_model.png", "transmissibility_wiener_model.png",
    ]  # fmt: skip
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in written)
    f, ols, clos, _ = DemoLoop._paths(*exact.values(), exact=True)
    np.testing.assert_array_equal(f, grid)
    idx = [TRUTH_COMPONENTS.index(c) for c in PATHS]
    np.testing.assert_array_equal(clos[1], exact["Wiener"].exact_closed.h[:, idx, idx])
    np.testing.assert_array_equal(ols[0], exact["IFF"].exact_open.h[:, idx, idx])


def test_no_report_no_transmissibility(tmp_path):
    rng = np.random.default_rng(1)
    loop = DemoLoop(
        runs={"open_loop": fake_run(rng, None)}, reports={}, transient=0.5,
        failures={"Wiener": "closed loop diverged"},
    )  # fmt: skip
    assert loop.reductions_db == {} and loop.plots(tmp_path) == []
    path = tmp_path / "loop.rrd"
    with Recorder(path) as rec:
        loop.log(rec)
    assert "/" + L.transmissibility_path("closed_loop") not in read_rrd(path)


def stability(stable: bool):
    return SimpleNamespace(
        stable=stable, unstable_poles=0 if stable else 2, spectral_radius=1.0012,
        worst_frequency_hz=61.25,
    )  # fmt: skip


def test_verdict_fails_unstable_and_worse_controllers():
    from cvip_sim.cli.demo_loop import verdict

    good = SimpleNamespace(stability=stability(True), weighted_reduction_db=3.2)
    assert verdict(good) == ""
    assert verdict(SimpleNamespace(stability=None, weighted_reduction_db=0.1)) == ""
    worse = SimpleNamespace(stability=stability(True), weighted_reduction_db=-5.06)
    assert verdict(worse) == (
        "WORSE than the passive platform: weighted POI acceleration reduction -5.1 dB"
    )
    assert "WORSE" in verdict(SimpleNamespace(stability=None, weighted_reduction_db=0.0))
    unstable = SimpleNamespace(stability=stability(False), weighted_reduction_db=9.0)
    assert verdict(unstable) == (
        "the loop on the linearised plant is unstable (2 poles on or outside the unit "
        "circle, spectral radius 1.001200 at 61.2 Hz)"
    )


@pytest.mark.slow
def test_a_worse_controller_is_a_failure_with_its_run_kept(monkeypatch):
    import control

    from cvip_sim.cli import demo_loop
    from cvip_sim.control import closed_loop, evaluation
    from cvip_sim.sim.errors import PlantDivergedError

    designed = {}

    def design(kind, lin, c_vc, **kwargs):
        designed[kind] = kwargs
        return control.ss(
            [], [], [], np.zeros((3, 3)), 1e-3, inputs=[f"piezo_{i}" for i in (1, 2, 3)],
            outputs=[f"pz_{i}" for i in (1, 2, 3)], name=kind,
        )  # fmt: skip

    def run_closed_loop(plant, k, dist, seed):
        if k.name == "iff":
            raise PlantDivergedError(0.25, "qpos", "runaway motion")
        return SimpleNamespace(controller=k)

    def evaluate(rec, open_loop, **kwargs):
        return SimpleNamespace(
            stability=stability(True), weighted_reduction_db=-2.0, truth_names=TRUTH_COMPONENTS,
            poi_reduction_db=np.zeros(6),
        )  # fmt: skip

    monkeypatch.setattr(demo_loop, "design_controller", design)
    monkeypatch.setattr(closed_loop, "run_closed_loop", run_closed_loop)
    monkeypatch.setattr(evaluation, "evaluate", evaluate)
    lines: list[str] = []
    loop = demo_loop.run(2.0, say=lines.append)
    assert set(loop.runs) == {"open_loop", "Wiener"} and set(loop.reports) == {"Wiener"}
    assert loop.failures["IFF"].startswith("closed loop diverged: plant diverged at t = 0.25")
    assert loop.failures["Wiener"] == (
        "WORSE than the passive platform: weighted POI acceleration reduction -2.0 dB"
    )
    assert "      Wiener: FAILED: WORSE than the passive platform" in "\n".join(lines)
    assert list(loop.timings) == [
        "linearisation", "C_vc design", "open-loop run", "IFF design", "IFF run",
        "Wiener design", "Wiener run", "Wiener evaluation",
    ]  # fmt: skip
    assert all(v >= 0 for v in loop.timings.values())
    # Both designs get the sensor noise of the plant they run on.
    assert set(designed) == {"iff", "wiener"}
    from cvip_sim.control.design import sensor_noise_model

    noise, want = designed["wiener"]["noise_model"], sensor_noise_model()  # default chain
    assert designed["iff"]["noise_model"] is noise
    assert list(noise.output_labels) == ["piezo_1", "piezo_2", "piezo_3"]
    np.testing.assert_array_equal(noise.D, want.D)
    np.testing.assert_array_equal(noise.B, want.B)
    assert np.abs(want.D).max() > 0


@pytest.mark.slow
def test_a_design_that_cannot_be_done_is_a_named_failure(monkeypatch):
    import control

    from cvip_sim.cli import demo_loop

    riccati = "inner_outer: the Riccati equation has no stabilising solution"

    def no_feedforward(*args, **kwargs):
        raise ValueError(riccati)

    monkeypatch.setattr(demo_loop, "shaker_feedforward", no_feedforward)
    lines: list[str] = []
    loop = demo_loop.run(2.0, say=lines.append)
    assert loop.runs == {} and loop.reports == {} and list(loop.timings)[-1] == "C_vc design"
    assert loop.failures == {
        "shaker feedforward C_vc": f"design failed: {riccati}",
        "IFF": "not run: no shaker feedforward C_vc",
        "Wiener": "not run: no shaker feedforward C_vc",
    }
    assert any(x.startswith("      shaker feedforward C_vc: FAILED: design failed") for x in lines)

    # A controller design that fails numerically: named, the others still designed.
    def small_feedforward(lin, g_n, u, y):
        return control.ss([], [], [], 1e-3 * np.eye(3), 1e-3, inputs=["s1", "s2", "s3"], outputs=u)

    def design(kind, lin, c_vc, **kwargs):
        raise (ValueError if kind == "iff" else np.linalg.LinAlgError)(f"{kind}: singular")

    monkeypatch.setattr(demo_loop, "shaker_feedforward", small_feedforward)
    monkeypatch.setattr(demo_loop, "design_controller", design)
    loop = demo_loop.run(2.0, say=lines.append)
    assert set(loop.runs) == {"open_loop"} and loop.reports == {}
    assert loop.failures == {
        "IFF": "design failed: iff: singular", "Wiener": "design failed: wiener: singular",
    }  # fmt: skip
    assert "IFF design" in loop.timings and "IFF run" not in loop.timings

    # Anything else is a bug and is not hidden.
    def broken(kind, lin, c_vc, **kwargs):
        raise TypeError("design_controller() got an unexpected keyword argument")

    monkeypatch.setattr(demo_loop, "design_controller", broken)
    with pytest.raises(TypeError, match="unexpected keyword"):
        demo_loop.run(2.0, controllers=("wiener",), say=lines.append)


@pytest.mark.slow
def test_a_diverging_loop_is_a_named_failure_not_a_crash(monkeypatch):
    from cvip_sim.cli import demo_loop
    from cvip_sim.control import closed_loop
    from cvip_sim.sim.errors import PlantDivergedError

    def diverge(*args, **kwargs):
        raise PlantDivergedError(0.1, "qpos", "runaway motion")

    monkeypatch.setattr(closed_loop, "run_closed_loop", diverge)
    lines: list[str] = []
    loop = demo_loop.run(2.0, controllers=("iff",), say=lines.append)
    assert loop.reports == {} and set(loop.runs) == {"open_loop"}
    assert loop.failures == {
        "IFF": "closed loop diverged: plant diverged at t = 0.100000 s: qpos: runaway motion"
    }
    assert any(line.strip().startswith("IFF: FAILED: closed loop diverged") for line in lines)
    with pytest.raises(ValueError, match="controllers"):
        demo_loop.run(2.0, controllers=("lqg",))
    with pytest.raises(ValueError, match="duration"):
        demo_loop.run(1.0)
