"""``cvip-sim closed-loop`` and its recipes; controller files."""

from __future__ import annotations

import re

import control
import numpy as np
import pytest

from cvip_sim.cli import closed_loop as cmd
from cvip_sim.control import closed_loop as cl
from cvip_sim.control import design as recipes
from cvip_sim.control import disturbances
from cvip_sim.control.iff import leaky_iff
from cvip_sim.control.runs_file import load_controller, load_runs, save_controller
from cvip_sim.sim.params import PlatformParams

DT = 1e-3


def test_controller_file_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    k = control.ss(
        np.diag([0.3, 0.7]),
        rng.standard_normal((2, 3)),
        rng.standard_normal((3, 2)),
        rng.standard_normal((3, 3)),
        DT,
        inputs=["piezo_2", "piezo_1", "piezo_3"],
        outputs=list(cl.ACTUATOR_NAMES),
        name="mine",
    )
    path = save_controller(tmp_path / "k.npz", k)
    back = load_controller(path)
    assert list(back.input_labels) == ["piezo_2", "piezo_1", "piezo_3"]
    assert back.name == "mine" and back.dt == DT
    for m in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(back, m), getattr(k, m))
    static = control.ss(
        [], [], [], np.eye(3), DT, inputs=list(cl.SENSOR_NAMES), outputs=list(cl.ACTUATOR_NAMES)
    )
    assert load_controller(save_controller(tmp_path / "s.npz", static)).nstates == 0
    with pytest.raises(ValueError, match="npz"):
        save_controller(tmp_path / "k.txt", k)
    np.savez(tmp_path / "bad.npz", A=np.eye(1))
    with pytest.raises(ValueError, match="lacks"):
        load_controller(tmp_path / "bad.npz")
    with pytest.raises(FileNotFoundError):
        load_controller(tmp_path / "none.npz")


def test_noise_shaping_filter_has_the_requested_stationary_rms():
    white = disturbances.noise_shaping_filter(0.2, None)
    np.testing.assert_allclose(white.D, 0.2 * np.eye(3))
    f = disturbances.noise_shaping_filter(0.1, (5.0, 60.0))
    assert list(f.output_labels) == list(cl.VOICE_COIL_NAMES)
    # Stationary variance of each output for unit white inputs: trace of C P C^T + D D^T.
    from scipy import linalg

    gram = linalg.solve_discrete_lyapunov(f.A, f.B @ f.B.T)
    var = np.diag(f.C @ gram @ f.C.T + f.D @ f.D.T)
    np.testing.assert_allclose(np.sqrt(var), 0.1, rtol=1e-9)
    # Cross-check with the impulse-response energy of the Butterworth sections.
    from scipy import signal as sig

    sos = sig.butter(4, (5.0, 60.0), btype="bandpass", fs=1000.0, output="sos")
    impulse = np.zeros(20_000)
    impulse[0] = 1.0
    energy = np.sum(sig.sosfilt(sos, impulse) ** 2)
    h0 = f(np.exp(2j * np.pi * 20.0 * DT))[0, 0]
    ref = np.abs(sig.sosfreqz(sos, [20.0], fs=1000.0)[1][0]) * 0.1 / np.sqrt(energy)
    assert abs(h0) == pytest.approx(ref, rel=1e-6)
    # The same shape as the runner's noise: matching spectra up to the random draw.
    d = cl.noise_disturbance(60.0, rms=0.1, band=(5.0, 60.0), seed=1)
    from scipy import signal

    fr, p = signal.welch(d.vc[:, 0], fs=1000.0, nperseg=1024)
    h = f(np.exp(2j * np.pi * fr[10:200] * DT))[0, 0]
    model = 2 * np.abs(h) ** 2 / 1000.0
    assert np.median(np.abs(10 * np.log10(p[10:200] / model))) < 0.5


def test_payload_variant_scales_only_the_payload():
    p = PlatformParams()
    heavy = recipes.payload_variant(p, 1.2)
    assert heavy.payload.mass == pytest.approx(1.2 * p.payload.mass)
    assert heavy.stacks == p.stacks and heavy.ring == p.ring
    with pytest.raises(ValueError, match="scale"):
        recipes.payload_variant(p, 0.0)


def test_design_controller_refuses_unknown_kinds_and_missing_models():
    lin = control.ss([], [], [], np.zeros((3, 3)), DT)
    with pytest.raises(ValueError, match="one of"):
        recipes.design_controller("lqg", lin)
    with pytest.raises(ValueError, match="disturbance model"):
        recipes.design_controller("wiener", lin)


@pytest.mark.slow
def test_cli_runs_a_controller_file_and_writes_the_runs(tmp_path, capsys):
    from cvip_sim.cli import main

    k = save_controller(tmp_path / "iff.npz", leaky_iff(3e4))
    out = tmp_path / "runs.h5"
    code = main(
        [
            "closed-loop",
            "--controller",
            str(k),
            "--duration",
            "1.6",
            "--disturbance",
            "noise",
            "--noise-band",
            "5",
            "60",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "linear-model loop: stable" in text
    assert "weighted J a_poi" in text and "passive band" in text
    # 1.1 s of record cannot resolve the 0.32 Hz piston peak: the output says so, and
    # every H1 peak is either within 3 dB of the linear model or its gap is explained.
    assert "(record too short: run --duration 38)" in text
    lines = text.splitlines()
    peaks = [i for i, line in enumerate(lines) if line.startswith("transmissibility ")]
    assert len(peaks) == 3
    for i in peaks:
        notes = re.fullmatch(r"\s+open (.+); closed (.+)", lines[i + 1])
        assert notes is not None, lines[i + 1]
        for note in notes.groups():
            assert note == "agrees within 3 dB" or "off the linear model" in note, note
    runs = load_runs(out)
    assert list(runs) == ["open_loop", "closed_loop"]
    assert runs["closed_loop"].controller.n_states == 3
    assert main(["closed-loop", "--controller", "nope", "--duration", "2"]) == 2
    assert "must be one of" in capsys.readouterr().err


def test_the_cautious_weight_is_an_option():
    import argparse

    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    args = parser.parse_args(["closed-loop", "--controller", "cautious", "--rho", "100"])
    assert args.rho == 100.0
    assert parser.parse_args(["closed-loop", "--controller", "wiener"]).rho == 1.0


def test_the_default_run_is_the_thesis_scenario_long_enough_for_the_piston_peak():
    import argparse

    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    args = parser.parse_args(["closed-loop", "--controller", "iff"])
    assert args.disturbance == "coldplate"
    assert parser.parse_args(["closed-loop", "--controller", "iff", "--disturbance", "noise"])
    from cvip_sim.control.evaluation import welch_resolution

    # The passive piston (16 Hz, zeta 0.01): its segments fit the default record.
    res = welch_resolution(2 * 0.01 * 16.0, 1000.0, round((args.duration - args.transient) * 1e3))
    assert res.resolved and args.duration - args.transient >= res.record_needed_s
