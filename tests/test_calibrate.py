"""``cvip-sim calibrate``: the thesis' VAF tables, their alignment with the simulator's,
the mean absolute difference, and one small table end to end (issue 17, item 5)."""

import dataclasses
import json

import numpy as np
import pytest

from cvip_sim import cli
from cvip_sim.experiments import calibration
from cvip_sim.experiments.calibration import (
    compare_table,
    select_tables,
    simulator_row,
    vaf_cells,
)
from cvip_sim.experiments.thesis_tables import (
    POC_POSITIONS,
    ROW_LABELS,
    STEP_POSITIONS,
    TABLES,
    IdentificationRun,
    ThesisTable,
)
from cvip_sim.sim.params import PlatformParams
from cvip_sim.sim.records import to_plain
from ident.preprocess import preprocess

# Sum and count of the cells of every table, from a separate parse of the thesis text
# (each line "label<TAB>v1%<TAB>v2% ..." under "Table 2-k:"), not from the data module.
THESIS_CHECKSUMS = {
    "2-1": (588, 6),
    "2-2": (6767, 78),
    "2-3": (3350, 36),
    "2-4": (6731, 117),
    "2-5": (5455, 117),
    "2-6": (5199, 54),
    "2-7": (5200, 54),
    "2-8": (4961, 54),
    "2-9": (5204, 54),
    "2-10": (4968, 54),
}


def test_the_thesis_tables_are_transcribed_whole():
    assert tuple(TABLES) == tuple(THESIS_CHECKSUMS)
    for name, (total, count) in THESIS_CHECKSUMS.items():
        values = [v for row in TABLES[name].values for v in row if v is not None]
        assert (sum(values), len(values)) == (total, count), name
    # Cells the thesis discusses in its text (2-2-9, 2-2-10).
    assert TABLES["2-3"].value("Reference accelerometer z", "4/1") == 28
    assert TABLES["2-3"].value("Roving accelerometer z", "4/1") == 63
    assert TABLES["2-2"].value("Reference accelerometer z", "12") == 24
    assert TABLES["2-4"].value("Roving accelerometer y", "13") == 2
    assert TABLES["2-6"].value("Roving accelerometer z", "5") == 84
    assert TABLES["2-6"].value("Reference accelerometer z", "7") == 100


def test_the_thesis_tables_carry_the_scripts_settings():
    for name in ("2-1", "2-2", "2-3", "2-4", "2-5"):
        for run in TABLES[name].runs:
            assert (run.phase, run.s, run.order) == ("piezo", 150, 60), name
            assert run.weights[:6] == (1, 1, 1, 1, 1, 50)
            assert run.weights[6:] in ((), (2, 1, 10))
    assert TABLES["2-1"].rows == ROW_LABELS[:6] and TABLES["2-2"].rows == ROW_LABELS[:6]
    assert TABLES["2-2"].runs[0].positions == STEP_POSITIONS == tuple(range(2, 15))
    assert [r.outputs for r in TABLES["2-3"].runs] == ["all_as_reference"] * 2 + ["roving"] * 2
    assert [r.bd for r in TABLES["2-3"].runs] == ["compressed", "regression"] * 2
    poc = {name: TABLES[name].runs[0] for name in ("2-6", "2-7", "2-8", "2-9", "2-10")}
    for run in poc.values():
        assert (run.phase, run.positions, run.s, run.order) == (
            "voice_coil",
            POC_POSITIONS,
            75,
            11,
        )
        assert run.weights == (1, 1, 1, 1, 1, 50, 1, 1, 1)
    assert (poc["2-6"].merge, poc["2-6"].base_position, poc["2-6"].bd) == ("Ia", 2, "compressed")
    assert (poc["2-7"].merge, poc["2-7"].base_position) == ("Ia", 3)
    assert (poc["2-10"].merge, poc["2-10"].bd) == ("IIb", "regression")


def _run(positions=(2, 3, 4)) -> IdentificationRun:
    return IdentificationRun("piezo", positions, "reference", "IIb", "compressed", 4, 10, (1,) * 6)


def test_a_table_whose_values_do_not_fit_its_runs_is_refused():
    good = ((90, 80, 70),) * 6
    ThesisTable("t", "c", "s", "pos", ("2", "3", "4"), good, (_run(),))
    with pytest.raises(ValueError, match="runs give columns"):
        ThesisTable("t", "c", "s", "pos", ("2", "4", "3"), good, (_run(),))
    with pytest.raises(ValueError, match="2 values"):
        ThesisTable("t", "c", "s", "pos", ("2", "3", "4"), ((90, 80),) * 6, (_run(),))
    with pytest.raises(ValueError, match=r"outside \[0, 100\]"):
        ThesisTable("t", "c", "s", "pos", ("2", "3", "4"), ((90, 80, 101),) * 6, (_run(),))


def test_the_mean_absolute_difference_is_taken_cell_by_cell_by_label():
    # Thesis values differ from row to row and column to column, one cell is not given.
    thesis = tuple(tuple(10 * i + k for k in range(3)) for i in range(6))
    thesis = ((None, 1, 2), *thesis[1:])
    table = ThesisTable("t", "c", "s", "pos", ("2", "3", "4"), thesis, (_run(),))
    # The model lists its outputs in another order than the thesis' rows, and the
    # columns are given reversed: the values must be matched by name.
    names = ["acc_1_z", "piezo_2", "acc_1_x", "piezo_1", "acc_1_y", "piezo_3"]
    columns = ["4", "3", "2"]
    offset = {"2": 1.0, "3": -2.0, "4": 4.0}  # simulator - thesis, per column
    vaf = np.zeros((6, 3))
    for i, name in enumerate(names):
        r = ROW_LABELS.index(simulator_row(name))
        for k, col in enumerate(columns):
            ref = thesis[r][int(col) - 2]
            vaf[i, k] = (0.0 if ref is None else ref) + offset[col]
    comp = compare_table(table, vaf_cells(vaf, names, columns))
    # 17 compared cells: column 2 has 5 (|+1|), columns 3 and 4 have 6 each (|-2|, |+4|).
    assert len(comp.compared) == 17 and len(comp.cells) == 18
    assert comp.mean_abs_difference == pytest.approx((5 * 1 + 6 * 2 + 6 * 4) / 17)
    cell = next(c for c in comp.cells if (c.row, c.column) == ("Reference accelerometer y", "3"))
    assert (cell.thesis, cell.simulator, cell.difference) == (41.0, 39.0, -2.0)
    first = comp.cells[0]
    assert (first.row, first.column, first.thesis, first.difference) == (
        "Piezo sensor 1",
        "2",
        None,
        None,
    )
    np.testing.assert_array_equal(comp.simulator_values()[3], [31.0, 29.0, 36.0])
    with pytest.raises(KeyError, match="no simulator value"):
        compare_table(table, dict(list(vaf_cells(vaf, names, columns).items())[1:]))
    with pytest.raises(KeyError, match="none of the thesis' rows"):
        vaf_cells(vaf, ["acc_2_x", *names[1:]], columns)


@pytest.mark.parametrize("names", ["2-11", "2-1,2-6,table", "", ["2-1", "2_6"]])
def test_an_unknown_table_name_is_refused(names):
    with pytest.raises(ValueError, match=r"tables: unknown table name.*choose from 2-1, 2-2"):
        select_tables(names)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--tables", "2-6,2-11"], "tables: unknown table name(s) ['2-11']; choose from 2-1"),
        (["--tables", "2-1", "--duration", "0"], "duration must be a positive number"),
        (["--tables", "2-1", "--json", "/no/such/dir/c.json"], "--json"),
    ],
)
def test_the_command_refuses_bad_arguments_before_simulating(argv, message, monkeypatch, capsys):
    def must_not_run(*args, **kwargs):
        raise AssertionError("simulated although an argument was wrong")

    monkeypatch.setattr(calibration, "run_experiment", must_not_run)
    assert cli.main(["calibrate", *argv, "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cvip-sim calibrate: error: "), err
    assert message in err[0]


def test_select_tables_keeps_the_thesis_order():
    assert [t.name for t in select_tables("2-6,2-1")] == ["2-1", "2-6"]
    assert len(select_tables("all")) == len(select_tables(None)) == 10


def test_table_2_1_end_to_end(tmp_path, capsys):
    # Table 2-1 is one experiment (position 8, piezo phase); 6 s keep s = 150 feasible.
    out = tmp_path / "cal.json"
    argv = ["calibrate", "--tables", "2-1", "--duration", "6", "--workers", "1"]
    assert cli.main([*argv, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["spec"]["positions"] == [8] and data["spec"]["phases"] == ["piezo"]
    assert data["spec"]["duration"] == 6.0 and data["weighting"] == "thesis"
    assert data["parameters"] == to_plain(PlatformParams())
    (table,) = data["tables"]
    assert table["table"] == "2-1" and table["n_compared"] == 6
    cells = table["cells"]
    assert [c["row"] for c in cells] == list(ROW_LABELS[:6])
    assert [c["thesis"] for c in cells] == [100, 100, 99, 99, 99, 91]
    thesis = np.array([100, 100, 99, 99, 99, 91])
    sim = np.array([c["simulator"] for c in cells])
    assert np.all((sim >= 0) & (sim <= 100))
    assert [c["difference"] for c in cells] == pytest.approx(sim - thesis)
    assert table["mean_abs_difference"] == pytest.approx(np.mean(np.abs(sim - thesis)))
    # The printed table shows each cell as thesis/simulator and the mean.
    assert "Table 2-1:" in text
    (line,) = [x for x in text.splitlines() if x.startswith("Reference accelerometer z")]
    assert line.endswith(f"| {91:>4}/{sim[5]:.0f}")
    assert f"mean |simulator - thesis| = {table['mean_abs_difference']:.1f} points over 6" in text


def test_parallel_identifications_give_the_serial_tables():
    # Proof-of-concept runs on 3 s records (s = 75 needs about 2 s to train). The workers
    # take the largest run first: a small run listed first must still come back first.
    records = calibration.simulate_calibration("2-9,2-10", duration=3.0, workers=1)
    serial = calibration.identify_calibration(records, "2-9,2-10", workers=1)
    small = dataclasses.replace(TABLES["2-9"].runs[0], positions=(2, 3))
    jobs = [(TABLES["2-9"], small), (TABLES["2-10"], TABLES["2-10"].runs[0])]
    phases = ("voice_coil",)
    prep = preprocess(
        [records.experiments[(p, "voice_coil")] for p in POC_POSITIONS],
        [*calibration.PREPROCESS_STEPS, ("split", {"train_seconds": 2.0})],
    )
    train = {ph: dict(zip(POC_POSITIONS, prep.experiments, strict=True)) for ph in phases}
    valid = {ph: dict(zip(POC_POSITIONS, prep.validation, strict=True)) for ph in phases}
    one = calibration._identify_all(jobs, train, valid, "thesis", 1)
    two = calibration._identify_all(jobs, train, valid, "thesis", 2)
    assert [sorted(cells) for cells, _, _ in one] == [sorted(cells) for cells, _, _ in two]
    assert [cells for cells, _, _ in one] == [cells for cells, _, _ in two]
    assert len(one[0][0]) == 9 * 2 and len(one[1][0]) == 9 * 6
    # The public path gives the same Table 2-10 (its records, its split).
    t210 = serial.tables[1]
    assert {(c.row, c.column): c.simulator for c in t210.cells} == one[1][0]
    with pytest.raises(KeyError, match="records lack the experiments"):
        calibration.identify_calibration(records, "2-1")


@pytest.mark.slow
def test_the_proof_of_concept_has_the_thesis_pattern():
    """Thesis 2-2-10, Table 2-6 (n = 11, s = 75): x/y about 97 % everywhere, the reference
    z "almost perfect" and the roving z the worst, 84-92 %. Measured on 20 s records:
    roving z 74-90 %, reference z 99.5 %, roving x/y 97.6-99.8 %. With the table's earlier
    700 Hz rocking (651 Hz coupled) the rim triads' z held a stiffness line the n = 11
    model cannot, and roving z was 23-36 % (``TIGHTENED_TARGET_HZ``)."""
    report = calibration.calibrate("2-6", duration=20.0, workers=1)
    (table,) = report.tables
    got = {(c.row, c.column): c.simulator for c in table.cells}
    cols = table.table.columns
    rov_z = np.array([got["Roving accelerometer z", c] for c in cols])
    ref_z = np.array([got["Reference accelerometer z", c] for c in cols])
    for axis in "xy":
        assert all(got[f"Roving accelerometer {axis}", c] >= 95.0 for c in cols), got
    assert np.all(rov_z >= 60.0) and np.all(ref_z > rov_z + 5.0), (rov_z, ref_z)
