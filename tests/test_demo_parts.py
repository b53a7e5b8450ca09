"""Pieces of ``cvip-sim demo``: the exact structural subsystem of the Bode plot, the summary
block and the exit status of the command."""

from __future__ import annotations

import argparse

import control
import numpy as np
import pytest

from cvip_sim.cli import demo as demo_cmd
from cvip_sim.cli import demo_pipeline as demo_mod
from cvip_sim.cli.demo_identify import structural_subsystem
from cvip_sim.cli.demo_pipeline import summary_lines


def chain_system() -> control.StateSpace:
    """u1 -> x0 -> x1 -> y1; u2 -> x2 (idle for u1); x3 -> y2 only (unreachable from u1);
    x4 reached from x0 but seen by no output; x5 a filter on y2 fed by x1."""
    rng = np.random.default_rng(3)
    n = 6
    a = np.diag(rng.uniform(0.2, 0.8, n))
    a[1, 0] = 0.5  # x0 -> x1
    a[4, 0] = 0.3  # x0 -> x4 (x4 reaches no output)
    a[5, 1] = 0.4  # x1 -> x5
    a[3, 2] = 0.7  # x2 -> x3
    b = np.zeros((n, 2))
    b[0, 0], b[2, 1] = 1.0, 1.0
    c = np.zeros((2, n))
    c[0, 1] = 1.0  # y1 sees x1
    c[1, 3], c[1, 5] = 1.0, 2.0  # y2 sees x3 and x5
    d = np.array([[0.1, 0.0], [0.0, 0.2]])
    return control.ss(a, b, c, d, 1e-3, inputs=["u1", "u2"], outputs=["y1", "y2"])


def test_structural_subsystem_drops_only_idle_states_and_keeps_the_response():
    sys_ = chain_system()
    sub = structural_subsystem(sys_, ["u1"], ["y1", "y2"])
    # x0, x1 (u1 -> y1) and x5 (u1 -> x1 -> x5 -> y2) take part; x2, x3, x4 cannot.
    assert sub.nstates == 3
    assert list(sub.input_labels) == ["u1"] and list(sub.output_labels) == ["y1", "y2"]
    assert sub.dt == sys_.dt
    z = np.exp(1j * 2 * np.pi * np.array([0.3, 12.0, 150.0, 480.0]) * 1e-3)
    full = np.stack([sys_(zk)[:, [0]] for zk in z])
    np.testing.assert_allclose(np.stack([sub(zk) for zk in z]), full, rtol=1e-12, atol=0)
    # The other input's block keeps x2, x3 only.
    assert structural_subsystem(sys_, ["u2"], ["y2"]).nstates == 2


def test_structural_subsystem_of_the_true_model_matches_its_frequency_response():
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant

    sys_ = linearize(Plant(table="tightened", roving_position=4))
    refs = ["piezo_1", "piezo_2", "piezo_3", "acc_1_x", "acc_1_y", "acc_1_z"]
    sub = structural_subsystem(sys_, ["vc_1"], refs)
    assert sub.nstates < sys_.nstates
    full = sys_[[list(sys_.output_labels).index(r) for r in refs], 0]
    for f in (5.0, 60.0, 300.0):
        zk = np.exp(1j * 2 * np.pi * f * sys_.dt)
        # 1e-8 of the column's largest response: the default chain's IIR sections round
        # at 1.6e-9 here (FIR: < 1e-9). Of the column, not per entry: radial coil 1 at
        # 90 deg drives acc_1_x only through the scatter (1e-3 of acc_1_y), where the same
        # rounding is 1.1e-8 of the entry (numpy 2.0).
        want = full(zk)
        np.testing.assert_allclose(sub(zk), want, rtol=0, atol=1e-8 * np.abs(want).max())


def test_structural_subsystem_refuses_unknown_names():
    sys_ = chain_system()
    with pytest.raises(KeyError, match="inputs"):
        structural_subsystem(sys_, ["u3"], ["y1"])
    with pytest.raises(KeyError, match="outputs"):
        structural_subsystem(sys_, ["u1"], ["y9"])


def test_summary_names_worst_vaf_reductions_and_stage_times():
    vaf = np.array([[97.4, 91.2], [12.0, 40.0]])
    red = {"IFF": {"weighted": 4.21, "a_x": 1.0, "a_y": -2.0, "a_z": 3.0, "alpha_x": 9.0}}
    timings = {"campaign": 10.0, "closed loop": 5.0, "closed loop: IFF design": 2.0}
    lines = summary_lines(vaf, ("piezo_1", "roving y"), red, timings)
    assert "  lowest validation VAF per output: piezo_1 91%, roving y 12%" in lines
    want = (
        "  IFF: weighted POI acceleration +4.2 dB vs passive (POI a_x +1.0, a_y -2.0, a_z +3.0 dB)"
    )
    assert want in lines
    assert "    campaign: 10.0" in lines and "      IFF design: 2.0" in lines
    # The parts of the closed loop are not counted twice.
    assert lines[-1] == "    total: 15.0"
    cpu = {"campaign": 4.0, "closed loop": 2.5}
    with_cpu = summary_lines(vaf, ("piezo_1", "roving y"), red, timings, cpu)
    assert "    campaign: 10.0 (4.0 CPU)" in with_cpu and "      IFF design: 2.0" in with_cpu
    assert with_cpu[-1] == "    total: 15.0 (6.5 CPU)"
    with pytest.raises(ValueError, match="vaf"):
        summary_lines(vaf, ("piezo_1",), red, timings)


@pytest.mark.parametrize(
    ("skipped", "failed", "code"),
    [({}, {}, 0), ({"closed loop": "no module"}, {}, 3), ({}, {"closed loop, IFF": "x"}, 3)],
)
def test_command_exit_status_says_whether_every_stage_worked(monkeypatch, skipped, failed, code):
    from cvip_sim.cli import build_parser

    assert build_parser().parse_args(["demo"]).workers == 1
    seen = {}

    def fake_run_demo(out, config):
        seen["out"], seen["config"] = out, config
        return argparse.Namespace(skipped=skipped, failed=failed)

    monkeypatch.setattr(demo_mod, "run_demo", fake_run_demo)
    args = argparse.Namespace(out="o", workers=1, seed=5)
    assert demo_cmd.run(args) == code
    assert seen["out"] == "o" and seen["config"].seed == 5 and seen["config"].workers == 1


# ------------------------------------------------- closed-loop figures (issue 19, item 2)
def _loop_system():
    """A 4-state plant with the demo's port names and a zero-gain controller around it."""
    from cvip_sim.sim.plant import TRUTH_COMPONENTS

    rng = np.random.default_rng(5)
    outs = [f"cold_plate_{c}" for c in TRUTH_COMPONENTS] + [f"poi_{c}" for c in TRUTH_COMPONENTS]
    plant = control.ss(
        np.diag([0.9, 0.7, 0.5, 0.3]),
        rng.standard_normal((4, 4)),
        rng.standard_normal((13, 4)),
        np.zeros((13, 4)),
        1 / 1000.0,
        inputs=["vc_1", "vc_2", "vc_3", "pz_1"],
        outputs=[*outs, "pz_sense"],
    )
    # one state: feedback_interconnection cannot reshape a static (0-state) controller
    k = control.ss(
        [[0.5]], [[1.0]], [[0.0]], [[0.0]], 1 / 1000.0, inputs=["pz_sense"], outputs=["pz_1"]
    )
    return plant, argparse.Namespace(to_statespace=lambda: k)


def test_wideband_transmissibility_covers_the_band_outside_the_fine_grid():
    from types import SimpleNamespace

    from cvip_sim.cli.demo_loop import WIDEBAND_POINTS, wideband_transmissibility
    from cvip_sim.control.metrics.transmissibility import transmissibility_exact
    from cvip_sim.sim.plant import TRUTH_COMPONENTS

    plant, k = _loop_system()
    rng = np.random.default_rng(2)
    rec = SimpleNamespace(
        truth_names=TRUTH_COMPONENTS,
        sample_rate=1000.0,
        cold_plate_acc=rng.standard_normal((600, 6)),
        controller=k,
    )
    skip = SimpleNamespace(freqs=np.arange(5.0, 45.0 + 1e-9, 0.05))
    t_o, t_c = wideband_transmissibility(plant, rec, rec, transient=0.1, skip=skip)
    grid = np.logspace(0, np.log10(490.0), WIDEBAND_POINTS)
    want = grid[(grid < 5.0) | (grid > 45.0)]
    np.testing.assert_allclose(t_o.freqs, want)
    assert t_o.freqs[0] == pytest.approx(1.0) and t_o.freqs[-1] == pytest.approx(490.0)
    # zero controller gain: the closed loop is the open loop
    np.testing.assert_allclose(t_c.h, t_o.h, rtol=1e-9, atol=1e-12)
    x = rec.cold_plate_acc[100:]
    ref = transmissibility_exact(
        plant, want, inputs=["vc_1", "vc_2", "vc_3"],
        x_outputs=[f"cold_plate_{c}" for c in TRUTH_COMPONENTS],
        y_outputs=[f"poi_{c}" for c in TRUTH_COMPONENTS], x_scale=x.std(axis=0),
    )  # fmt: skip
    np.testing.assert_allclose(t_o.h, ref.h, rtol=1e-9)
    keep = [*range(11), 12]  # poi_a_z gone
    lacking = control.ss(
        plant.A, plant.B, plant.C[keep], plant.D[keep], plant.dt,
        inputs=plant.input_labels, outputs=[plant.output_labels[i] for i in keep],
    )  # fmt: skip
    assert wideband_transmissibility(lacking, rec, rec, transient=0.1) is None


def test_loop_figures_get_coherence_and_the_model_over_the_whole_band(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from cvip_sim.cli.demo_loop import PATHS, DemoLoop
    from cvip_sim.sim.plant import TRUTH_COMPONENTS
    from cvip_sim.viz import frequency_figures

    rng = np.random.default_rng(9)

    def tr(freqs, coherence=None):
        h = rng.standard_normal((freqs.size, 6, 6)) + 1j * rng.standard_normal((freqs.size, 6, 6))
        return SimpleNamespace(freqs=freqs, h=h, coherence=coherence)

    f = np.linspace(0, 500, 33)
    coh = rng.uniform(0, 1, (33, 6))
    fine, wide = np.linspace(5, 45, 9), np.array([1.0, 2.0, 100.0, 400.0])
    rep = SimpleNamespace(
        truth_names=TRUTH_COMPONENTS,
        transmissibility_open=tr(f, coh),
        transmissibility_closed=tr(f, coh[:, ::-1]),
        exact_open=tr(fine),
        exact_closed=tr(fine),
    )
    loop = DemoLoop(
        runs={}, reports={"IFF": rep}, transient=0.5, failures={},
        wideband={"IFF": (tr(wide), tr(wide))},
    )  # fmt: skip
    calls = []
    real = frequency_figures.plot_transmissibility

    def spy(*args, **kwargs):
        calls.append((args, kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(frequency_figures, "plot_transmissibility", spy)
    names = [p.name for p in loop.plots(tmp_path)]
    assert names == ["transmissibility_iff.png", "transmissibility_iff_model.png"]
    idx = [TRUTH_COMPONENTS.index(c) for c in PATHS]
    (_, h1_kw), (model_args, _) = calls
    np.testing.assert_array_equal(h1_kw["coherence_open"], coh[1:, idx])
    np.testing.assert_array_equal(h1_kw["coherence_closed"], coh[1:, ::-1][:, idx])
    fm, ol, _ = h1_kw["model"]
    np.testing.assert_array_equal(fm, np.sort(np.r_[fine, wide]))
    np.testing.assert_array_equal(model_args[0], fm)  # the exact figure: the whole band
    np.testing.assert_array_equal(ol[fm == 100.0][0], loop.wideband["IFF"][0].h[2][idx, idx])
    np.testing.assert_array_equal(ol[fm == 5.0][0], rep.exact_open.h[0][idx, idx])
