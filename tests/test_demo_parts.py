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
        # rtol 1e-8: the default chain's IIR sections round at 1.6e-9 here (FIR: < 1e-9)
        np.testing.assert_allclose(sub(zk), full(zk), rtol=1e-8)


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
