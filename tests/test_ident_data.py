"""The campaign dataset: round trip, schema validation, atomic and resumable writing."""

import os

import h5py
import numpy as np
import pytest

import ident.campaign_writer as campaign_writer
from ident.campaign_format import (
    FORMAT_NAME,
    PARTIAL_SUFFIX,
    CampaignMeta,
    DatasetError,
    ExperimentTruth,
    TrueModel,
)
from ident.campaign_writer import CampaignWriter, write_campaign
from ident.data import iter_tree, load_campaign
from ident.experiment import RovingExperiment
from ident.rigid_body import DOF_NAMES, DOF_UNITS, MountFrames, mount_frames

POSITIONS = (2, 3, 8)
PHASES = ("all", "piezo")
N = 300


def _geometry():
    table = mount_frames(0.085, "table")
    payload = mount_frames(0.04, "payload")
    return MountFrames(
        table.positions + payload.positions,
        np.vstack([table.origins, payload.origins + np.array([0.0, 0.0, 0.5])]),
        np.vstack([table.rotations, payload.rotations]),
    )


def _meta(has_truth=True, **kw):
    args = dict(
        sample_rate=1000.0,
        positions=POSITIONS,
        phases=PHASES,
        geometry=_geometry(),
        spec={"duration": 0.3, "positions": list(POSITIONS), "table": "tightened"},
        parameters={"payload": {"mass": 12.5}, "passive": [1.0, 2.0]},
        software_version="0.1.0",
        seed=1234,
        created="2026-12-14T06:00:00+00:00",
        has_truth=has_truth,
        history=[{"name": "detrend", "parameters": {"type": "linear"}}],
    )
    args.update(kw)
    return CampaignMeta(**args)


def _experiment(position, phase, rng):
    return RovingExperiment(
        u=rng.standard_normal((N, 2)),
        y_ref=rng.standard_normal((N, 3)),
        y_rov=rng.standard_normal((N, 3)),
        position=position,
        phase=phase,
        sample_rate=1000.0,
        input_names=("vc_1", "pz_1"),
        ref_names=("piezo_1", "acc_1_x", "acc_1_z"),
        rov_names=tuple(f"acc_{position}_{a}" for a in "xyz"),
        input_units=("A", "V"),
        ref_units=("N", "m/s^2", "m/s^2"),
        rov_units=("m/s^2",) * 3,
    )


def _truth(rng):
    return ExperimentTruth(rng.standard_normal((N, 6)), rng.standard_normal((N, 6)))


def _model(position, rng):
    return TrueModel(
        A=0.5 * np.eye(4) + 0.01 * rng.standard_normal((4, 4)),
        B=rng.standard_normal((4, 2)),
        C=rng.standard_normal((6, 4)),
        D=np.zeros((6, 2)),
        dt=0.001,
        input_names=("vc_1", "pz_1"),
        output_names=("piezo_1", "acc_1_x", "acc_1_z", *(f"acc_{position}_{a}" for a in "xyz")),
    )


def _content(seed=0):
    """Every experiment, truth and model of the test campaign, deterministic in seed."""
    rng = np.random.default_rng(seed)
    items = []
    for phase in PHASES:
        for k, pos in enumerate(POSITIONS):
            items.append((_experiment(pos, phase, rng), 60.0 * k, _truth(rng)))
    models = {pos: _model(pos, rng) for pos in POSITIONS}
    return items, models


def _write_all(path, meta=None, upto=None):
    items, models = _content()
    with CampaignWriter(path, meta or _meta()) as w:
        for e, t0, truth in items[:upto]:
            if not w.has(e.position, e.phase):
                w.write_experiment(e, start_time=t0, truth=truth)
        if upto is None:
            for pos, model in models.items():
                w.write_true_model(pos, model)
            w.finalize()
    return items, models


def _same_tree(a, b):
    ta, tb = list(iter_tree(a)), list(iter_tree(b))
    assert [k for k, _ in ta] == [k for k, _ in tb]
    for (key, va), (_, vb) in zip(ta, tb, strict=True):
        assert np.array_equal(np.asarray(va), np.asarray(vb)), key


def test_round_trip_every_field(tmp_path):
    path = tmp_path / "c.h5"
    items, models = _write_all(path)
    assert not (tmp_path / ("c.h5" + PARTIAL_SUFFIX)).exists()
    c = load_campaign(path)
    meta = _meta()
    for name in ("sample_rate", "positions", "phases", "spec", "parameters", "seed"):
        assert getattr(c.meta, name) == getattr(meta, name), name
    assert c.meta.software_version == "0.1.0"
    assert c.meta.created == "2026-12-14T06:00:00+00:00"
    assert c.meta.has_truth
    assert c.meta.spec_dict()["table"] == "tightened"
    assert c.meta.parameters_dict()["payload"]["mass"] == 12.5
    assert c.meta.history_list() == [{"name": "detrend", "parameters": {"type": "linear"}}]
    assert c.meta.geometry.positions == tuple(range(1, 15))
    np.testing.assert_array_equal(c.meta.geometry.origins, meta.geometry.origins)
    np.testing.assert_array_equal(c.meta.geometry.rotations, meta.geometry.rotations)
    got = c.experiments()
    assert [(e.phase, e.position) for e in got] == [(e.phase, e.position) for e, _, _ in items]
    for e, (want, t0, truth) in zip(got, items, strict=True):
        for attr in ("u", "y_ref", "y_rov"):
            np.testing.assert_array_equal(getattr(e, attr), getattr(want, attr))
        for attr in ("input_names", "ref_names", "rov_names", "input_units", "ref_units"):
            assert getattr(e, attr) == getattr(want, attr)
        assert e.rov_units == want.rov_units and e.sample_rate == 1000.0
        rec = c.record(e.position, e.phase)
        assert rec.start_time == t0 and rec.n_samples == N
        t = c.truth.experiment(e.position, e.phase)
        np.testing.assert_array_equal(t.pedestal_bottom, truth.pedestal_bottom)
        np.testing.assert_array_equal(t.poi, truth.poi)
    for pos, model in models.items():
        stored = c.truth.models[pos]
        for name in "ABCD":
            np.testing.assert_array_equal(getattr(stored, name), getattr(model, name))
        assert stored.dt == 0.001 and stored.output_names == model.output_names
        sys = stored.to_statespace()
        assert list(sys.output_labels) == list(model.output_names) and sys.dt == 0.001
        again = TrueModel.from_statespace(sys)
        np.testing.assert_array_equal(again.A, model.A)
    with h5py.File(path, "r") as f:
        ds = f["experiments/all/pos02/y_ref"]
        assert ds.chunks is not None and ds.compression == "gzip"
        assert list(f["truth/experiments/all/pos02/poi"].attrs["names"]) == list(DOF_NAMES)


def test_selection_order_and_unknown_names(tmp_path):
    path = tmp_path / "c.h5"
    _write_all(path)
    c = load_campaign(path)
    sel = c.experiments(phase="piezo", positions=[8, 2])
    assert [(e.phase, e.position) for e in sel] == [("piezo", 8), ("piezo", 2)]
    with pytest.raises(KeyError, match="voice_coil"):
        c.experiments(phase="voice_coil")
    with pytest.raises(KeyError, match="position 5"):
        c.experiments(positions=[5])
    with pytest.raises(KeyError, match="position 5"):
        c.record(5, "all")


def test_lab_data_without_truth_or_seed_and_lzf(tmp_path):
    rng = np.random.default_rng(1)
    meta = _meta(has_truth=False, seed=None, created=None, spec='{"verbatim":  1}')
    exps = [_experiment(p, ph, rng) for ph in PHASES for p in POSITIONS]
    path = write_campaign(tmp_path / "lab.h5", meta, exps, compression="lzf")
    c = load_campaign(path)
    assert c.truth is None and c.meta.seed is None
    assert c.meta.spec == '{"verbatim":  1}'  # string spec is stored verbatim
    assert c.meta.created and c.meta.created.endswith("+00:00")  # stamped by the writer
    with h5py.File(path, "r") as f:
        assert f["experiments/all/pos03/u"].compression == "lzf"
    np.testing.assert_array_equal(c.experiments("all", [3])[0].u, exps[1].u)


def test_partial_file_never_loads_as_complete(tmp_path):
    path = tmp_path / "c.h5"
    _write_all(path, upto=3)
    partial = tmp_path / ("c.h5" + PARTIAL_SUFFIX)
    assert partial.exists() and not path.exists()
    with pytest.raises(FileNotFoundError):
        load_campaign(path)
    with pytest.raises(DatasetError, match="incomplete") as info:
        load_campaign(partial)
    assert info.value.where == "/"
    missing = r"missing experiment position 2, phase 'piezo'.*model position 8"
    with CampaignWriter(path, _meta()) as w, pytest.raises(ValueError, match=missing):
        w.finalize()
    # even a partial file whose root flag is forced on fails on its missing experiments
    with h5py.File(partial, "r+") as f:
        f.attrs["complete"] = True
    with pytest.raises(DatasetError, match="piezo/pos02: required group is missing"):
        load_campaign(partial)


def test_resume_gives_the_same_content_as_an_uninterrupted_write(tmp_path):
    whole = tmp_path / "whole.h5"
    _write_all(whole)
    resumed = tmp_path / "resumed.h5"
    _write_all(resumed, upto=2)
    with CampaignWriter(resumed, _meta(created=None)) as w:
        assert w.completed() == [(2, "all"), (3, "all")]
        assert w.has(3, "all") and not w.has(8, "all") and not w.has_model(2)
        assert w.meta.created == "2026-12-14T06:00:00+00:00"  # kept from the partial file
    _write_all(resumed)
    _same_tree(whole, resumed)


def test_interrupted_experiment_is_rewritten(tmp_path, monkeypatch):
    whole = tmp_path / "whole.h5"
    _write_all(whole)
    path = tmp_path / "c.h5"
    real = campaign_writer._write_array
    calls = {"n": 0}

    def dying(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 9:  # meta writes 2 arrays, each experiment 5: die inside the 2nd
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(campaign_writer, "_write_array", dying)
    with pytest.raises(KeyboardInterrupt):
        _write_all(path)
    monkeypatch.setattr(campaign_writer, "_write_array", real)
    partial = tmp_path / ("c.h5" + PARTIAL_SUFFIX)
    with h5py.File(partial, "r") as f:
        assert "experiments/all/pos03/u" in f  # half-written group is there ...
        assert not f["experiments/all/pos03"].attrs["complete"]
    with CampaignWriter(path, _meta()) as w:
        assert w.completed() == [(2, "all")]  # ... but does not count as written
    _write_all(path)
    _same_tree(whole, path)


def test_resume_with_different_meta_raises(tmp_path):
    path = tmp_path / "c.h5"
    _write_all(path, upto=1)
    with pytest.raises(DatasetError, match="cannot resume: spec, seed differ"):
        CampaignWriter(path, _meta(spec={"other": 1}, seed=5))


def test_existing_final_file_is_not_overwritten(tmp_path):
    path = tmp_path / "c.h5"
    _write_all(path)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        CampaignWriter(path, _meta())


def test_write_experiment_rejects_inconsistent_data(tmp_path):
    rng = np.random.default_rng(2)
    with CampaignWriter(tmp_path / "c.h5", _meta()) as w:
        e = _experiment(2, "all", rng)
        with pytest.raises(ValueError, match="truth=ExperimentTruth"):
            w.write_experiment(e)
        with pytest.raises(ValueError, match="truth has 299 samples"):
            w.write_experiment(e, truth=ExperimentTruth(np.zeros((299, 6)), np.zeros((299, 6))))
        w.write_experiment(e, truth=_truth(rng))
        with pytest.raises(ValueError, match="is complete"):
            w.write_experiment(e, truth=_truth(rng))
        with pytest.raises(ValueError, match="position 5 is not planned"):
            w.write_experiment(_experiment(5, "all", rng), truth=_truth(rng))
        with pytest.raises(ValueError, match="phase 'voice_coil' is not planned"):
            w.write_experiment(_experiment(3, "voice_coil", rng), truth=_truth(rng))
        slow = RovingExperiment(e.u, e.y_ref, e.y_rov, position=3, phase="all", sample_rate=500)
        with pytest.raises(ValueError, match="sample_rate 500 differs"):
            w.write_experiment(slow, truth=_truth(rng))
        wide = RovingExperiment(
            np.zeros((N, 3)), e.y_ref, e.y_rov, position=3, phase="all", sample_rate=1000.0
        )
        with pytest.raises(ValueError, match="m is 3"):
            w.write_experiment(wide, truth=_truth(rng))
        with pytest.raises(TypeError, match="TrueModel"):
            w.write_true_model(2, "model")
    lab = CampaignWriter(tmp_path / "lab.h5", _meta(has_truth=False))
    with lab as w, pytest.raises(ValueError, match="stores no truth"):
        w.write_experiment(_experiment(2, "all", rng), truth=_truth(rng))
    with pytest.raises(ValueError, match="compression"):
        CampaignWriter(tmp_path / "x.h5", _meta(), compression="zip")


def test_bad_records_raise():
    with pytest.raises(ValueError, match="phases"):
        _meta(phases=("all", "a/b"))
    with pytest.raises(ValueError, match="sample_rate"):
        _meta(sample_rate=0.0)
    with pytest.raises(ValueError, match="not JSON-serialisable"):
        _meta(spec={"x": object()})
    with pytest.raises(ValueError, match="JSON text"):
        _meta(parameters="{not json")
    with pytest.raises(ValueError, match=r"poi must have shape \(N, 6\)"):
        ExperimentTruth(np.zeros((5, 6)), np.zeros((5, 5)))
    with pytest.raises(ValueError, match=r"D must have shape \(1, 1\)"):
        TrueModel(
            np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.ones((2, 1)), 0.1, ("u",), ("y",)
        )
    with pytest.raises(ValueError, match="output_names has 2 names"):
        TrueModel(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), [[0.0]], 0.1, ("u",), ("y", "z"))


@pytest.fixture
def good_file(tmp_path):
    path = tmp_path / "c.h5"
    _write_all(path)
    return path


def _tamper_and_load(path, edit):
    with h5py.File(path, "r+") as f:
        edit(f)
    with pytest.raises(DatasetError) as info:
        load_campaign(path)
    return info.value


def test_missing_dataset_is_named(good_file):
    err = _tamper_and_load(good_file, lambda f: f.__delitem__("experiments/piezo/pos08/y_rov"))
    assert err.where == "/experiments/piezo/pos08/y_rov" and "missing" in str(err)


def test_wrong_shape_is_named(good_file):
    def edit(f):
        del f["experiments/all/pos03/y_rov"]
        ds = f.create_dataset("experiments/all/pos03/y_rov", data=np.zeros((N - 1, 3)))
        ds.attrs["names"] = campaign_writer._str_array(["a", "b", "c"])
        ds.attrs["units"] = campaign_writer._str_array(["", "", ""])

    err = _tamper_and_load(good_file, edit)
    assert err.where == "/experiments/all/pos03/y_rov" and "299 samples" in str(err)


def test_wrong_truth_shape_and_names_are_named(good_file):
    def edit(f):
        del f["truth/experiments/all/pos02/poi"]
        f.create_dataset("truth/experiments/all/pos02/poi", data=np.zeros((N, 5)))

    err = _tamper_and_load(good_file, edit)
    assert err.where == "/truth/experiments/all/pos02/poi" and "(300, 6)" in str(err)


#: The ground-truth column order of files written before the thesis' angular-first order.
OLD_ORDER = ("a_x", "a_y", "a_z", "alpha_x", "alpha_y", "alpha_z")
OLD_UNITS = ("m/s^2",) * 3 + ("rad/s^2",) * 3


def test_truth_of_the_old_linear_first_order_reads_in_dof_order(tmp_path):
    path = tmp_path / "old.h5"
    items, _ = _write_all(path)
    e, _, truth = items[0]
    assert DOF_NAMES == ("alpha_x", "alpha_y", "alpha_z", "a_x", "a_y", "a_z")  # Eq. 2-102
    old = [DOF_NAMES.index(n) for n in OLD_ORDER]
    with h5py.File(path, "r+") as f:  # the group as the old writer wrote it
        g = f[f"truth/experiments/{e.phase}/pos{e.position:02d}"]
        for name in ("pedestal_bottom", "poi"):
            del g[name]
            ds = g.create_dataset(name, data=getattr(truth, name)[:, old])
            ds.attrs["names"] = campaign_writer._str_array(OLD_ORDER)
            ds.attrs["units"] = campaign_writer._str_array(OLD_UNITS)
        assert list(g["poi"].attrs["names"]) == list(OLD_ORDER)
        np.testing.assert_array_equal(g["poi"][:, 2], truth.poi[:, DOF_NAMES.index("a_z")])
    got = load_campaign(path).truth.experiment(e.position, e.phase)
    np.testing.assert_array_equal(got.pedestal_bottom, truth.pedestal_bottom)
    np.testing.assert_array_equal(got.poi, truth.poi)
    assert DOF_UNITS == ("rad/s^2",) * 3 + ("m/s^2",) * 3


@pytest.mark.parametrize(
    ("names", "match"),
    [
        (
            ("a_x", "a_y", "a_z", "alpha_x", "alpha_y", "omega_z"),
            r"unknown column names \['omega_z'\]",
        ),
        (("a_x", "a_x", "a_z", "alpha_x", "alpha_y", "alpha_z"), r"columns \['a_x', 'a_x'"),
    ],
)
def test_truth_with_unknown_column_names_is_refused(tmp_path, names, match):
    path = tmp_path / "c.h5"
    _write_all(path)
    campaign = load_campaign(path)
    where = "/truth/experiments/all/pos02/poi"
    with h5py.File(path, "r+") as f:
        f[where].attrs["names"] = campaign_writer._str_array(names)
    with pytest.raises(DatasetError, match=match) as info:
        load_campaign(path)
    assert info.value.where == where and "must be ('alpha_x'" in str(info.value)
    with pytest.raises(DatasetError, match=match):  # a campaign opened before the edit
        campaign.truth.experiment(2, "all")


def test_wrong_channel_names_are_named(good_file):
    def edit(f):
        f["experiments/all/pos02/u"].attrs["names"] = campaign_writer._str_array(["only_one"])

    err = _tamper_and_load(good_file, edit)
    assert err.where == "/experiments/all/pos02/u" and "2 strings" in str(err)


def test_foreign_format_and_version(good_file):
    err = _tamper_and_load(good_file, lambda f: f.attrs.__setitem__("format", "something"))
    assert "expected 'cvip-roving-campaign'" in str(err)
    with h5py.File(good_file, "r+") as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = 99
    with pytest.raises(DatasetError, match="format_version 99"):
        load_campaign(good_file)


def test_missing_model_and_bad_geometry(good_file, tmp_path):
    err = _tamper_and_load(good_file, lambda f: f.__delitem__("truth/models/pos08"))
    assert err.where == "/truth/models/pos08"
    other = tmp_path / "g.h5"
    _write_all(other)

    def edit(f):
        f["meta/geometry/rotations"][0] = 2 * np.eye(3)

    err = _tamper_and_load(other, edit)
    assert err.where == "/meta/geometry" and "proper rotation" in str(err)


def test_truncated_and_non_hdf5_files(good_file, tmp_path):
    size = os.path.getsize(good_file)
    with open(good_file, "r+b") as fh:
        fh.truncate(size // 2)
    with pytest.raises(DatasetError, match="not a readable HDF5 file"):
        load_campaign(good_file)
    text = tmp_path / "notes.h5"
    text.write_text("this is not hdf5\n")
    with pytest.raises(DatasetError, match="not a readable HDF5 file"):
        load_campaign(text)
    with h5py.File(tmp_path / "empty.h5", "w"):
        pass
    with pytest.raises(DatasetError, match="attribute 'format' is missing"):
        load_campaign(tmp_path / "empty.h5")


def test_output_only_experiments_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    meta = _meta(has_truth=False, positions=(2,), phases=("ambient",))
    e = RovingExperiment(
        np.zeros((N, 0)), rng.standard_normal((N, 3)), rng.standard_normal((N, 3)),
        position=2, phase="ambient", sample_rate=1000.0,
    )  # fmt: skip
    c = load_campaign(write_campaign(tmp_path / "oo.h5", meta, [e]))
    (back,) = c.experiments()
    assert back.m == 0 and back.input_names == ()
    np.testing.assert_array_equal(back.y_rov, e.y_rov)


def test_experiment_sample_rate_must_match_meta(good_file):
    err = _tamper_and_load(
        good_file, lambda f: f["experiments/all/pos08"].attrs.__setitem__("sample_rate", 500.0)
    )
    assert err.where == "/experiments/all/pos08" and "500.0" in str(err)


def test_corrupt_partial_file_cannot_be_resumed(tmp_path):
    path = tmp_path / "c.h5"
    (tmp_path / ("c.h5" + PARTIAL_SUFFIX)).write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    with pytest.raises(DatasetError, match="delete the partial file"):
        CampaignWriter(path, _meta())


def test_nan_in_stored_data_is_named_when_read(good_file):
    with h5py.File(good_file, "r+") as f:
        f["experiments/all/pos03/y_ref"][5, 1] = np.nan
    c = load_campaign(good_file)  # metadata is fine; the bulk data is checked on reading
    with pytest.raises(DatasetError, match=r"/experiments/all/pos03: y_ref contains NaN"):
        c.experiments("all", [3])
    assert len(c.experiments("all", [2])) == 1


def test_failed_one_shot_write_leaves_no_file(tmp_path):
    rng = np.random.default_rng(6)
    meta = _meta(has_truth=False)
    exps = [_experiment(p, "all", rng) for p in POSITIONS]  # the 'piezo' phase is missing
    with pytest.raises(ValueError, match="missing experiment position 2, phase 'piezo'"):
        write_campaign(tmp_path / "c.h5", meta, exps)
    assert list(tmp_path.iterdir()) == []
