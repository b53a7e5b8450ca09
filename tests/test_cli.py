"""The cvip-sim entry point: subcommands listed, input errors as one line, BLAS limit."""

import os
import subprocess
import sys

import pytest

from cvip_sim import cli


def test_every_subcommand_is_registered():
    text = cli.build_parser().format_help()
    for name in ("modes", "roving", "identify", "noise-model", "closed-loop", "demo"):
        assert name in text


def test_input_errors_are_one_line_without_traceback(capsys):
    assert cli.main(["roving", "--out", "x.h5", "--positions", "1-3"]) == 2
    err = capsys.readouterr().err
    assert "cvip-sim roving: error: positions" in err and "Traceback" not in err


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
