"""The Parquet results table (issue 20, item 3): the HDF5 table's columns and rows,
written incrementally, resumed after an interruption, refused for another spec."""

import numpy as np
import pytest

from cvip_sim import cli
from cvip_sim.sweep import SweepSpec, read_table, run_sweep

pytest.importorskip("pyarrow")  # the optional [parquet] extra

#: Three tiny points; order 200 fails in identification (a failed row has text columns).
DATA = {
    "seed": 3,
    "campaign": {"positions": [2], "phases": ["all"], "duration": 1.0, "settle": 0.1},
    "identify": {"s": 8},
    "metrics": ["vaf_min", "vaf_median", "clipped"],
    "parameters": [{"name": "identify.order", "values": [4, 200, 6]}],
}


@pytest.fixture(scope="module")
def spec():
    return SweepSpec.from_dict(DATA)


@pytest.fixture(scope="module")
def hdf5(spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("h5") / "ref.h5"
    run_sweep(spec, out, engine="inprocess")
    return read_table(out)


def _assert_same(a, b):
    assert sorted(a) == sorted(b)  # the same columns
    for k in a:
        assert a[k].dtype == b[k].dtype, k
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_a_parquet_table_has_the_hdf5_tables_columns_and_rows(spec, hdf5, tmp_path):
    import pyarrow.parquet as pq

    out = tmp_path / "t.parquet"
    run = run_sweep(spec, out, engine="inprocess")
    assert (run.computed, run.failed) == (3, 1)
    _assert_same(read_table(out), hdf5)
    meta = pq.read_schema(out).metadata
    assert meta[b"spec"].decode() == spec.fingerprint()
    assert not (tmp_path / "t.parquet.partial").exists()


class _Stop(Exception):
    pass


def test_an_interrupted_parquet_sweep_resumes_without_redoing_points(spec, hdf5, tmp_path):
    out = tmp_path / "r.parquet"

    def stop(row):
        raise _Stop

    with pytest.raises(_Stop):
        run_sweep(spec, out, engine="inprocess", on_row=stop)
    partial = tmp_path / "r.parquet.partial"
    assert not out.exists() and sorted(p.name for p in partial.iterdir()) == [
        "meta.json",
        "row-0.parquet",
    ]
    (partial / "row-1.parquet.tmp").write_bytes(b"cut short by a kill")
    assert read_table(partial)["index"].tolist() == [0]
    seen = []
    run = run_sweep(spec, out, engine="inprocess", on_row=lambda r: seen.append(r["index"]))
    assert (run.computed, run.resumed) == (2, 1) and seen == [1, 2]
    _assert_same(read_table(out), hdf5)
    with pytest.raises(FileExistsError, match="finished"):
        run_sweep(spec, out, engine="inprocess")


def test_a_parquet_partial_of_another_spec_or_version_is_refused(spec, tmp_path):
    import json

    out = tmp_path / "o.parquet"
    with pytest.raises(_Stop):
        run_sweep(spec, out, engine="inprocess", on_row=lambda r: (_ for _ in ()).throw(_Stop()))
    with pytest.raises(ValueError, match="different sweep spec"):
        run_sweep(SweepSpec.from_dict({**DATA, "seed": 4}), out, engine="inprocess")
    meta = tmp_path / "o.parquet.partial" / "meta.json"
    meta.write_text(
        json.dumps({**json.loads(meta.read_text()), "software_version": "cvip-sim 0.0.1"})
    )
    with pytest.raises(ValueError, match=r"written by cvip-sim 0\.0\.1"):
        run_sweep(spec, out, engine="inprocess")


def test_the_command_chooses_parquet_by_the_suffix(spec, hdf5, tmp_path, capsys):
    path = spec.save(tmp_path / "s.toml")
    out = tmp_path / "c.parquet"
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    _assert_same(read_table(out), hdf5)
