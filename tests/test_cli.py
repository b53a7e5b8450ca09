"""The cvip-sim entry point: subcommands listed, every error as one line, BLAS limit."""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from fault_helpers import read_only_dir

from cvip_sim import cli
from ident.campaign_format import CampaignMeta
from ident.campaign_writer import write_campaign
from ident.experiment import RovingExperiment
from ident.rigid_body import MountFrames, mount_frames


def test_every_subcommand_is_registered():
    text = cli.build_parser().format_help()
    for name in ("modes", "roving", "identify", "noise-model", "closed-loop", "demo"):
        assert name in text


def _one_error_line(capsys, command: str) -> str:
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"cvip-sim {command}: "), err
    return lines[0]


def test_input_errors_are_one_line_without_traceback(capsys):
    assert cli.main(["roving", "--out", "x.h5", "--positions", "1-3"]) == 2
    assert "cvip-sim roving: error: positions" in _one_error_line(capsys, "roving")


def test_a_finished_campaign_is_not_run_again(tmp_path, capsys):
    out = tmp_path / "c.h5"
    out.write_bytes(b"")  # checked by name before anything runs
    assert cli.main(["roving", "--out", str(out), "--duration", "0.1"]) == 2
    line = _one_error_line(capsys, "roving")
    assert "is a finished campaign: nothing to resume; pass --overwrite" in line


def test_spec_type_errors_are_one_line(tmp_path, capsys):
    spec = tmp_path / "s.json"
    spec.write_text('{"duration": "5"}')
    assert cli.main(["roving", "--out", str(tmp_path / "c.h5"), "--spec", str(spec)]) == 2
    line = _one_error_line(capsys, "roving")
    assert "campaign spec key 'duration': expected a number (seconds), got '5'" in line


@pytest.mark.parametrize(
    "argv",
    [
        ["roving", "--duration", "0.1", "--out"],
        # the input file does not even exist: the output is checked before anything else
        ["identify", "missing.h5", "--order", "2", "-s", "4", "--out"],
        ["closed-loop", "--controller", "iff", "--out"],
    ],
    ids=["roving", "identify", "closed-loop"],
)
def test_unwritable_outputs_fail_before_the_computation(tmp_path, capsys, argv):
    with read_only_dir(tmp_path / "ro") as ro:
        assert cli.main([*argv, str(ro / "result.h5")]) == 2
        assert list(ro.iterdir()) == []
    line = _one_error_line(capsys, argv[0])
    assert f"--out {ro / 'result.h5'}: cannot write in {ro}" in line
    assert cli.main([*argv, str(tmp_path / "no" / "such" / "dir.h5")]) == 2
    assert "does not exist" in _one_error_line(capsys, argv[0])


def _campaign_file(path):
    rng = np.random.default_rng(0)
    table, payload = mount_frames(0.085, "table"), mount_frames(0.04, "payload")
    geometry = MountFrames(
        table.positions + payload.positions,
        np.vstack([table.origins, payload.origins]),
        np.vstack([table.rotations, payload.rotations]),
    )
    meta = CampaignMeta(sample_rate=1000.0, positions=(2, 3), phases=("all",), geometry=geometry)
    exps = [
        RovingExperiment(
            u=rng.standard_normal((2000, 1)),
            y_ref=rng.standard_normal((2000, 2)),
            y_rov=rng.standard_normal((2000, 1)),
            position=p,
            phase="all",
        )
        for p in (2, 3)
    ]
    return write_campaign(path, meta, exps)


def test_a_corrupted_chunk_is_one_line_naming_the_group(tmp_path, capsys):
    path = _campaign_file(tmp_path / "c.h5")
    with h5py.File(path, "r") as f:
        info = f["experiments/all/pos03/y_ref"].id.get_chunk_info(0)
    with open(path, "r+b") as fh:  # a bad sector in the middle of one compressed chunk
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(b"\xff" * 64)
    assert cli.main(["identify", str(path), "--order", "2", "-s", "4"]) == 2
    line = _one_error_line(capsys, "identify")
    assert f"{path}: /experiments/all/pos03: stored data cannot be read" in line


def test_unexpected_errors_and_ctrl_c_are_one_line(monkeypatch, capsys):
    from cvip_sim.cli import modes

    def boom(args):
        raise ZeroDivisionError("division by zero\nin a bug")

    monkeypatch.setattr(modes, "run", boom)
    assert cli.main(["modes"]) == 2
    line = _one_error_line(capsys, "modes")
    assert "error: ZeroDivisionError: division by zero in a bug" in line
    assert "CVIP_SIM_TRACEBACK=1" in line

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(modes, "run", interrupted)
    assert cli.main(["modes"]) == 130
    assert _one_error_line(capsys, "modes") == "cvip-sim modes: interrupted"

    def interrupted_with_hint(args):
        raise KeyboardInterrupt("kept in c.h5.partial")

    monkeypatch.setattr(modes, "run", interrupted_with_hint)
    assert cli.main(["modes"]) == 130
    assert _one_error_line(capsys, "modes") == "cvip-sim modes: interrupted: kept in c.h5.partial"
    monkeypatch.setenv("CVIP_SIM_TRACEBACK", "1")
    monkeypatch.setattr(modes, "run", boom)
    with pytest.raises(ZeroDivisionError):
        cli.main(["modes"])


def test_blas_limit_is_set_before_numpy_and_yields_to_the_user():
    code = (
        "import os, sys\n"
        "from cvip_sim import cli\n"
        "cli._limit_blas_threads()\n"
        "assert 'numpy' not in sys.modules\n"
        "print(os.environ['OPENBLAS_NUM_THREADS'])\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "1", out.stderr
    env["OPENBLAS_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == "2", out.stderr


@pytest.mark.parametrize("argv", [["--version"], ["modes", "--help"]])
def test_help_and_version_exit_cleanly(argv):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 0
