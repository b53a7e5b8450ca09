"""Running a sweep (issue 20): reproducible points, failed points recorded, incremental
writes that resume, and the same table from every engine."""

import h5py
import numpy as np
import pytest

from cvip_sim import cli
from cvip_sim.sweep import ResultsWriter, SweepSpec, read_table, run_point, run_sweep
from cvip_sim.sweep.figure import summarise

#: Three tiny points (one position, 1 s); order 200 > s * l0 = 48 fails in identification.
DATA = {
    "seed": 3,
    "campaign": {"positions": [2], "phases": ["all"], "duration": 1.0, "settle": 0.1},
    "identify": {"s": 8},
    "metrics": ["vaf_min", "vaf_median", "clipped"],
    "parameters": [{"name": "identify.order", "values": [4, 200, 6]}],
    "figure": {"x": "identify.order", "y": "vaf_median"},
}


@pytest.fixture(scope="module")
def spec():
    return SweepSpec.from_dict(DATA)


@pytest.fixture(scope="module")
def reference(spec, tmp_path_factory):
    """The uninterrupted in-process table."""
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    run = run_sweep(spec, out, engine="inprocess")
    assert (run.computed, run.resumed, run.failed) == (3, 0, 1)
    return read_table(out)


def _assert_same(a, b):
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_a_point_is_the_same_from_its_index_alone(spec, reference):
    row = run_point(spec, 2)
    assert row == run_point(SweepSpec.from_dict(DATA), 2)
    assert row["seed"] == int(np.random.SeedSequence([3, 2]).generate_state(1)[0])
    assert row["vaf_median"] == reference["vaf_median"][2]
    assert row["status"] == "ok" and np.isfinite(row["vaf_median"])


def test_a_failed_point_is_recorded_and_the_others_run(reference):
    assert list(reference["index"]) == [0, 1, 2]
    assert list(reference["status"]) == ["ok", "failed", "ok"]
    assert reference["error"][0] == "" and reference["error"][2] == ""
    assert reference["error"][1].startswith("ValueError:") and "order" in reference["error"][1]
    assert np.isnan(reference["vaf_min"][1]) and np.isnan(reference["clipped"][1])
    assert np.isfinite(reference["vaf_min"][[0, 2]]).all()
    assert list(reference["identify.order"]) == [4, 200, 6]


class _Stop(Exception):
    pass


def test_an_interrupted_sweep_resumes_without_redoing_finished_points(spec, reference, tmp_path):
    out = tmp_path / "r.h5"

    def stop(row):
        raise _Stop

    with pytest.raises(_Stop):
        run_sweep(spec, out, engine="inprocess", on_row=stop)
    partial = tmp_path / "r.h5.partial"
    assert not out.exists() and partial.exists()
    with h5py.File(partial, "r") as f:
        assert f.attrs["n_rows"] == 1
    with h5py.File(partial, "a") as f:
        # A kill inside the next append: some columns got a row, n_rows was not counted.
        for name in ("index", "seed", "identify.order"):
            f["table"][name].resize((2,))
            f["table"][name][1] = 99
    seen = []
    run = run_sweep(spec, out, engine="inprocess", on_row=lambda r: seen.append(r["index"]))
    assert (run.computed, run.resumed) == (2, 1)
    assert seen == [1, 2]  # point 0 was not run again
    assert not partial.exists()
    _assert_same(read_table(out), reference)
    with pytest.raises(FileExistsError, match="finished"):
        run_sweep(spec, out, engine="inprocess")


def test_a_partial_file_of_another_spec_is_refused(spec, tmp_path):
    out = tmp_path / "r.h5"
    with pytest.raises(_Stop):
        run_sweep(spec, out, engine="inprocess", on_row=lambda r: (_ for _ in ()).throw(_Stop()))
    other = SweepSpec.from_dict({**DATA, "seed": 4})
    with pytest.raises(ValueError, match="different sweep spec"):
        run_sweep(other, out, engine="inprocess")
    with h5py.File(tmp_path / "r.h5.partial", "a") as f:
        f.attrs["software_version"] = "cvip-sim 0.0.1"
    with pytest.raises(ValueError, match=r"written by cvip-sim 0\.0\.1"):
        run_sweep(spec, out, engine="inprocess")


def test_the_process_pool_gives_the_in_process_table(spec, reference, tmp_path):
    out = tmp_path / "p.h5"
    run = run_sweep(spec, out, engine="process", workers=2)
    assert run.computed == 3
    _assert_same(read_table(out), reference)


def test_a_dask_local_cluster_gives_the_in_process_table(spec, reference, tmp_path):
    pytest.importorskip("distributed")  # the optional [sweep] extra
    out = tmp_path / "d.h5"
    run_sweep(spec, out, engine="dask", workers=2)
    _assert_same(read_table(out), reference)


def test_the_command_runs_a_spec_and_lists_its_points(spec, reference, tmp_path, capsys):
    path = spec.save(tmp_path / "s.toml")
    assert cli.main(["sweep", str(path), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "identify.order=200" in text and "3 points" in text
    assert "3.3 s of simulated records" in text  # 3 points x 1 position x (1 + 0.1) s
    out = tmp_path / "c.h5"
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 0
    text = capsys.readouterr().out
    assert "3 points (0 resumed, 3 run now, 1 failed)" in text
    _assert_same(read_table(out), reference)
    assert f"wrote {tmp_path / 'c.png'}" in text and (tmp_path / "c.png").stat().st_size > 0


def test_the_figure_shows_the_median_of_the_ok_points_over_the_parameter(reference):
    table = {k: np.concatenate([v, v]) for k, v in reference.items()}  # two replicates
    table["vaf_median"][3:] += 2.0
    ((xs, med, lo, hi),) = summarise(table, "identify.order", "vaf_median").values()
    assert list(xs) == [4, 6]  # the failed order-200 point is left out
    np.testing.assert_allclose(med, reference["vaf_median"][[0, 2]] + 1.0)
    np.testing.assert_allclose(hi - lo, [2.0, 2.0])


def test_the_command_refuses_a_bad_spec_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[parameters]]\nname = "campaign.durtion"\nvalues = [1.0]\n')
    assert cli.main(["sweep", str(bad), "--out", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown parameter 'campaign.durtion'" in err[0]
    assert not (tmp_path / "x.h5.partial").exists()


def test_the_final_table_is_sorted_by_index_whatever_the_finishing_order(spec, tmp_path):
    rows = [run_point(spec, i) for i in (2, 0, 1)]
    with ResultsWriter(tmp_path / "o.h5", spec) as writer:
        for row in rows:
            writer.append(row)
        assert writer.done() == {0, 1, 2}
        writer.finalize()
    table = read_table(tmp_path / "o.h5")
    assert list(table["index"]) == [0, 1, 2]
    assert list(table["identify.order"]) == [4, 200, 6]
    assert table["seed"][0] == rows[1]["seed"]
