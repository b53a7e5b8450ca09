"""Roving models to .npz and back (ident.roving_file)."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from ident_systems import campaign

from ident import identify_roving
from ident.preprocess import StepRecord
from ident.roving_file import load_roving_file, load_roving_model, save_roving_model

STEPS = (
    StepRecord("detrend", {"type": "linear"}),
    StepRecord("highpass", {"cutoff": 3.0, "order": 4, "signals": "all", "zero_phase": True}),
    StepRecord("remove_delay", {"delay": 2}),
)


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    _, exps = campaign(4, 2, 3, 1, 3, 1200, rng, noise=0.01)
    return identify_roving(exps, order=4, s=6)


def test_a_saved_model_comes_back_with_everything_it_recorded(tmp_path, model):
    path = save_roving_model(model, tmp_path / "m", preprocessing=STEPS)
    assert path.name == "m.npz"
    saved = load_roving_file(path)
    back = saved.model
    assert saved.preprocessing == STEPS
    for name in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    assert float(back.system.dt) == float(model.system.dt)
    assert list(back.system.input_labels) == list(model.system.input_labels)
    assert list(back.system.output_labels) == list(model.system.output_labels)
    np.testing.assert_array_equal(back.singular_values, model.singular_values)
    np.testing.assert_array_equal(back.unexplained, model.unexplained)
    for name in ("settings", "positions", "l0", "lj", "ref_names", "rov_names"):
        assert getattr(back, name) == getattr(model, name), name
    assert back.unobservable_positions == model.unobservable_positions
    assert back.compression == model.compression
    assert (back.x0_train is None) == (model.x0_train is None)
    # the model still does what a model does
    p = model.positions[1]
    np.testing.assert_array_equal(back.output_rows(p), model.output_rows(p))
    # and plain numpy readers still find the matrices
    with np.load(path) as data:
        np.testing.assert_array_equal(data["A"], model.A)
        assert list(data["outputs"]) == list(model.system.output_labels)
    assert load_roving_model(path).settings == model.settings


def test_a_failed_write_keeps_the_old_file(tmp_path, model, monkeypatch):
    path = save_roving_model(model, tmp_path / "m.npz")
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        save_roving_model(model, path, preprocessing=STEPS)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


def test_bad_files_are_refused_with_their_reason(tmp_path, model):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_roving_file(tmp_path / "none.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip archive")
    with pytest.raises(ValueError, match="not a readable roving-model file"):
        load_roving_file(junk)
    old = tmp_path / "old.npz"  # what `cvip-sim identify --out` wrote before
    np.savez(old, A=model.A, B=model.B, C=model.C, D=model.D, dt=1e-3)
    with pytest.raises(ValueError, match="no metadata"):
        load_roving_file(old)
    good = save_roving_model(model, tmp_path / "good.npz")

    def rewritten(name: str, **changes) -> str:
        with np.load(good) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays["meta"]))
        for key, value in changes.items():
            if key in arrays and key != "meta":
                arrays[key] = value
            else:
                meta[key] = value
        arrays["meta"] = np.array(json.dumps(meta))
        out = tmp_path / name
        np.savez(out, **arrays)
        return out

    with pytest.raises(ValueError, match="version"):
        load_roving_file(rewritten("v2.npz", version=2))
    with pytest.raises(ValueError, match="inconsistent"):
        load_roving_file(rewritten("shape.npz", B=model.B[:-1]))
    with pytest.raises(ValueError, match="inconsistent"):
        load_roving_file(rewritten("nan.npz", A=np.full_like(model.A, np.nan)))
    with pytest.raises(ValueError, match="inconsistent"):
        load_roving_file(rewritten("l0.npz", l0=model.l0 + 1))
    with pytest.raises(ValueError, match="inconsistent"):
        load_roving_file(rewritten("steps.npz", preprocessing=[{"name": "detrend"}]))
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError, match="not a readable"):
        load_roving_file(truncated)
    with zipfile.ZipFile(tmp_path / "nometa.npz", "w") as zf:
        zf.writestr("A.npy", b"")
    with pytest.raises(ValueError):
        load_roving_file(tmp_path / "nometa.npz")


def test_save_refuses_what_is_not_a_roving_model(tmp_path, model):
    with pytest.raises(TypeError, match="RovingModel"):
        save_roving_model(model.system, tmp_path / "m.npz")
    with pytest.raises(TypeError, match="StepRecord"):
        save_roving_model(model, tmp_path / "m.npz", preprocessing=[("detrend", {})])
    assert not list(tmp_path.iterdir())


def _assert_same_result(a, b, where=""):
    import dataclasses

    assert type(a) is type(b), where
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        name = f"{where}.{f.name}"
        if dataclasses.is_dataclass(va):
            _assert_same_result(va, vb, name)
        elif isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and va.shape == vb.shape, name
            np.testing.assert_array_equal(va, vb, err_msg=name)
        else:
            assert va == vb and type(va) is type(vb), name


@pytest.fixture(scope="module")
def scanned():
    rng = np.random.default_rng(1)
    _, exps = campaign(4, 2, 3, 1, 3, 1500, rng, noise=0.01)
    return identify_roving(exps, order="auto", s=6)


def test_the_order_scan_and_observability_check_survive_the_file(tmp_path, scanned):
    assert scanned.order_scan is not None and scanned.observability is not None
    assert scanned.observability.missed is not None or not scanned.observability.flagged
    back = load_roving_model(save_roving_model(scanned, tmp_path / "m"))
    _assert_same_result(scanned.order_scan, back.order_scan, "order_scan")
    _assert_same_result(scanned.observability, back.observability, "observability")
    # what a report prints from them is the same
    assert back.order_scan.table() == scanned.order_scan.table()
    assert back.observability.message() == scanned.observability.message()


def test_a_file_without_the_results_loads_them_as_none(tmp_path, scanned):
    path = save_roving_model(scanned, tmp_path / "m")
    with np.load(path) as data:
        members = {k: data[k] for k in data.files}
    meta = json.loads(str(members["meta"]))
    for name in ("order_scan", "observability"):
        del meta[name]
    members = {
        k: v for k, v in members.items() if not k.startswith(("order_scan.", "observability."))
    }
    members["meta"] = np.array(json.dumps(meta))
    old = tmp_path / "old.npz"
    np.savez(old, **members)
    back = load_roving_model(old)
    assert back.order_scan is None and back.observability is None
    np.testing.assert_array_equal(back.A, scanned.A)


def test_a_missing_result_array_is_refused_with_its_name(tmp_path, scanned):
    path = save_roving_model(scanned, tmp_path / "m")
    with np.load(path) as data:
        members = {k: data[k] for k in data.files if k != "order_scan.vaf_min"}
    bad = tmp_path / "bad.npz"
    np.savez(bad, **members)
    with pytest.raises(ValueError, match=r"order_scan\.vaf_min"):
        load_roving_model(bad)
