"""``cvip-sim modes`` prints the modal table and rejects bad options."""

from __future__ import annotations

import pytest

from cvip_sim.cli import main


def test_modes_prints_the_table(capsys):
    assert main(["modes", "--max-freq", "100"]) == 0
    out = capsys.readouterr().out
    assert "table: tightened; roving sensor: none" in out
    assert "payload z" in out
    assert "228" not in out  # the table modes lie above --max-freq


def test_modes_with_roving_sensor_and_ideal(capsys):
    assert main(["modes", "--table", "rigid", "--position", "12", "--max-freq", "50"]) == 0
    heavy = capsys.readouterr().out
    assert main(["modes", "--table", "rigid", "--position", "12", "--ideal"]) == 0
    ideal = capsys.readouterr().out
    assert "position 12 (massless)" in ideal

    # The heavy sensor (and its cable) lowers the piston mode.
    def piston(text):
        row = next(line for line in text.splitlines() if "payload z" in line)
        return float(row.split()[1])

    assert piston(heavy) < piston(ideal) - 0.05


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["modes", "--ideal"], "--ideal needs --position"),
        (["modes", "--position", "15"], "2..14"),
        (["modes", "--max-freq", "-1"], "--max-freq"),
    ],
)
def test_modes_bad_options_exit_2(capsys, argv, message):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_modes_unknown_table_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["modes", "--table", "wobbly"])
    assert exc.value.code == 2
    assert "tightened" in capsys.readouterr().err
