"""Recorder: every recording is read back from the .rrd and compared with its source."""

from __future__ import annotations

import gc
import socket
import subprocess
from collections import defaultdict

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation

from cvip_sim.viz import layout as L
from cvip_sim.viz.pose import magnify_poses
from cvip_sim.viz.recorder import Recorder
from cvip_sim.viz.rerun_scene import ACTIVE_SITE_RGBA
from ident.experiment import RovingExperiment

XML = """
<mujoco>
  <asset><mesh name="tet" vertex="0 0 0  .02 0 0  0 .02 0  0 0 .02"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" rgba=".8 .8 .8 1"/>
    <body name="table" pos="0 0 0.1">
      <freejoint/>
      <geom name="top" type="box" size=".2 .15 .02" rgba=".2 .3 .8 1"/>
      <site name="s1" pos="0 0 .02" rgba="0 1 0 1"/>
      <site name="s2" pos=".1 0 .02" rgba="0 1 0 1"/>
      <body name="payload" pos="0 0 .1">
        <joint name="piston" type="slide" axis="0 0 1"/>
        <geom name="plate" type="cylinder" size=".1 .02" rgba=".9 .5 .1 1"/>
        <geom name="ball" type="sphere" size=".02" pos=".1 0 0"/>
        <geom name="rod" type="capsule" size=".01 .05" pos="0 .1 0" euler="90 0 0"/>
        <geom name="wedge" type="mesh" mesh="tet" pos="0 -.1 0"/>
        <site name="s8" pos="0 0 .02"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

T = 300
DT = 1e-3


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(XML)


@pytest.fixture(scope="module")
def trajectory(model):
    """Micrometre piston motion and micro-radian table tilt from MuJoCo kinematics."""
    data = mujoco.MjData(model)
    t = np.arange(T) * DT
    pos = np.empty((T, model.nbody, 3))
    quat = np.empty((T, model.nbody, 4))
    for k in range(T):
        data.qpos[:] = model.qpos0
        data.qpos[0] = 1e-6 * np.sin(2 * np.pi * 20 * t[k])
        tilt = 3e-6 * np.sin(2 * np.pi * 30 * t[k])
        data.qpos[3:7] = [np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0]
        data.qpos[7] = 2e-6 * np.cos(2 * np.pi * 16 * t[k])
        mujoco.mj_kinematics(model, data)
        pos[k] = data.xpos
        quat[k] = data.xquat
    return t, pos, quat


@pytest.fixture
def no_viewer(monkeypatch):
    """Fail loudly if anything tries to start a viewer or any child process."""

    def refuse(*args, **kwargs):
        raise AssertionError("a viewer or child process was started in headless mode")

    monkeypatch.setattr(rr, "spawn", refuse)
    monkeypatch.setattr(subprocess, "Popen", refuse)


def read(path):
    """Entity path -> list of (is_static, timeline -> int64 index, component -> values)."""
    out = defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        index, comps = {}, {}
        for name in batch.schema.names:
            col = batch.column(name)
            if name in chunk.timeline_names:
                index[name] = np.asarray(col.cast(pa.int64()))
            elif ":" in name:
                comps[name] = col.to_pylist()
        comps["row_id"] = batch.column("rerun.controls.RowId").to_pylist()
        out[chunk.entity_path].append((chunk.is_static, index, comps))
    return out


def temporal(rec, entity, component, timeline=L.TIME):
    """All temporal rows of one component, sorted as latest-at resolves them."""
    idx, vals, rows = [], [], []
    for is_static, index, comps in rec[entity]:
        if is_static or component not in comps:
            continue
        idx += list(index[timeline])
        vals += comps[component]
        rows += comps["row_id"]
    order = sorted(range(len(idx)), key=lambda i: (idx[i], rows[i]))
    return np.array([idx[i] for i in order]), [vals[i] for i in order]


def static(rec, entity, component):
    found = [c[component] for s, _, c in rec[entity] if s and component in c]
    assert found, f"no static {component} on {entity}; have {list(rec)}"
    return found[-1][0]


def tensor(value):
    """A rerun TensorData struct read back from arrow, as an ndarray."""
    (value,) = value  # one tensor per row
    return np.array(value["buffer"]).reshape(value["shape"])


def ns(t):
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


@pytest.fixture
def recorded(tmp_path, model, trajectory, no_viewer):
    t, pos, quat = trajectory
    path = tmp_path / "run.rrd"
    with Recorder(path) as rec:
        rec.log_model(model, magnification=1e4, active_site="s8")
        rec.log_trajectory(t, pos, quat)
    return path, read(path)


def test_headless_writes_only_the_final_file(recorded, tmp_path):
    path, _ = recorded
    assert path.is_file() and path.stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]


def test_trajectory_rows_times_and_values(recorded, trajectory, model):
    _, rec = recorded
    t, pos, quat = trajectory
    shown_p, shown_q = magnify_poses(pos, quat, pos[0], quat[0], 1e4)
    rest = mujoco.MjData(model)
    mujoco.mj_kinematics(model, rest)
    for b, name in [(1, "table"), (2, "payload")]:
        entity = "/" + L.body_path(name)
        idx, trans = temporal(rec, entity, "Transform3D:translation")
        _, rot = temporal(rec, entity, "Transform3D:quaternion")
        # rest pose at t=0 from log_model, then the T samples of the trajectory
        assert len(idx) == T + 1
        assert idx[0] == 0 and idx[-1] == ns(t[-1])
        np.testing.assert_array_equal(idx[1:], ns(t))
        got_p = np.array([v[0] for v in trans[1:]])
        got_q = np.array([v[0] for v in rot[1:]])
        np.testing.assert_allclose(got_p, shown_p[:, b], rtol=0, atol=1e-7)
        np.testing.assert_allclose(got_q, shown_q[:, b], rtol=0, atol=1e-6)
        np.testing.assert_allclose(trans[0][0], rest.xpos[b], atol=1e-7)
    # the world body does not move: its geoms are logged, but no pose
    assert "/" + L.geom_path("world", "plane") in rec
    assert "/" + L.body_path("world") not in rec


def test_magnification_scales_the_deviation(recorded, trajectory):
    """Independent of magnify_poses: piston and tilt show 1e4 times their size."""
    _, rec = recorded
    _t, pos, quat = trajectory
    _, trans = temporal(rec, "/" + L.body_path("payload"), "Transform3D:translation")
    z = np.array([v[0][2] for v in trans[1:]])
    true_dz = pos[:, 2, 2] - pos[0, 2, 2]
    assert np.ptp(true_dz) > 1e-6  # micrometres
    np.testing.assert_allclose(z - z[0], 1e4 * true_dz, atol=2e-7)
    _, rot = temporal(rec, "/" + L.body_path("table"), "Transform3D:quaternion")
    shown = Rotation.from_quat(np.array([v[0] for v in rot[1:]]))
    true = Rotation.from_quat(quat[:, 1], scalar_first=True)
    ref = true[0]
    np.testing.assert_allclose(
        (shown * shown[0].inv()).as_rotvec()[:, 0],
        1e4 * (true * ref.inv()).as_rotvec()[:, 0],
        atol=2e-5,
    )


def test_rest_options(tmp_path, model, trajectory, no_viewer):
    t, pos, quat = trajectory
    path = tmp_path / "rest.rrd"
    with Recorder(path) as rec:
        rec.log_model(model, magnification=10.0)
        with pytest.raises(ValueError, match="rest must be"):
            rec.log_trajectory(t, pos, quat, rest="firts")
        rec.log_trajectory(t, pos, quat, rest="model")
    model_rest = mujoco.MjData(model)
    mujoco.mj_kinematics(model, model_rest)
    _, trans = temporal(read(path), "/" + L.body_path("payload"), "Transform3D:translation")
    z = np.array([v[0][2] for v in trans[1:]])
    expected = model_rest.xpos[2, 2] + 10.0 * (pos[:, 2, 2] - model_rest.xpos[2, 2])
    np.testing.assert_allclose(z, expected, atol=1e-7)


def test_geometry_primitives(recorded, model):
    _, rec = recorded
    box = "/" + L.geom_path("table", "box")
    np.testing.assert_allclose(static(rec, box, "Boxes3D:half_sizes"), [[0.2, 0.15, 0.02]])
    assert static(rec, box, "Boxes3D:labels") == ["top"]
    assert static(rec, box, "Boxes3D:colors") == [int.from_bytes(bytes([51, 77, 204, 255]), "big")]
    cyl = "/" + L.geom_path("payload", "cylinder")
    assert static(rec, cyl, "Cylinders3D:lengths") == pytest.approx([0.04])
    assert static(rec, cyl, "Cylinders3D:radii") == pytest.approx([0.1])
    ell = "/" + L.geom_path("payload", "ellipsoid")
    np.testing.assert_allclose(static(rec, ell, "Ellipsoids3D:half_sizes"), [[0.02] * 3])
    np.testing.assert_allclose(static(rec, ell, "Ellipsoids3D:centers"), [[0.1, 0, 0]], atol=1e-7)
    cap = "/" + L.geom_path("payload", "capsule")
    assert static(rec, cap, "Capsules3D:lengths") == pytest.approx([0.1])
    # euler 90 deg about x turns the capsule axis to -y: its lower cap sits at y = .1 + .05
    np.testing.assert_allclose(
        static(rec, cap, "Capsules3D:translations"), [[0, 0.15, 0]], atol=1e-6
    )
    plane = "/" + L.geom_path("world", "plane")
    np.testing.assert_allclose(static(rec, plane, "Boxes3D:half_sizes"), [[1.0, 1.0, 0.0]])
    mesh = "/" + L.mesh_path("payload", "wedge")
    verts = np.array(static(rec, mesh, "Mesh3D:vertex_positions"))
    assert verts.shape == (4, 3)
    np.testing.assert_allclose(verts, model.mesh_vert[: model.mesh_vertnum[0]], rtol=0, atol=1e-7)
    assert len(static(rec, mesh, "Mesh3D:triangle_indices")) == 4


def test_active_site_is_highlighted(tmp_path, model, no_viewer):
    path = tmp_path / "sites.rrd"
    with Recorder(path) as rec:
        rec.log_model(model, active_site="s8", site_radius=0.005)
        rec.log_active_site([1.0, 2.0], ["s2", None])
        with pytest.raises(KeyError, match="unknown site 's9'"):
            rec.log_active_site([3.0], ["s9"])
    data = read(path)
    magenta = int.from_bytes(bytes(ACTIVE_SITE_RGBA), "big")
    green = int.from_bytes(bytes([0, 255, 0, 255]), "big")  # s2's rgba
    grey = int.from_bytes(bytes([128, 128, 128, 255]), "big")  # MuJoCo's default site rgba
    expect = {"s8": [magenta, grey, grey], "s2": [green, magenta, green]}
    for site, body in [("s8", "payload"), ("s2", "table")]:
        entity = "/" + L.site_path(body, site)
        idx, colors = temporal(data, entity, "Points3D:colors")
        _, radii = temporal(data, entity, "Points3D:radii")
        np.testing.assert_array_equal(idx, ns([0.0, 1.0, 2.0]))
        assert [c[0] for c in colors] == expect[site]
        on = [c[0] == magenta for c in colors]
        assert [r[0] for r in radii] == pytest.approx([0.015 if o else 0.005 for o in on])
        assert static(data, entity, "Points3D:labels") == [site]


def test_series_values_names_units_and_append(tmp_path, no_viewer):
    rng = np.random.default_rng(1)
    t1, t2 = np.arange(100) * DT, (100 + np.arange(50)) * DT
    u1, u2 = rng.standard_normal((100, 2)), rng.standard_normal((50, 2))
    poi = rng.standard_normal(100)
    path = tmp_path / "series.rrd"
    with Recorder(path) as rec:
        assert rec.log_series("inputs", t1, u1, ["piezo1", "vc1"], ["V", "A"]) == "series/inputs"
        rec.log_series("inputs", t2, u2, ["piezo1", "vc1"], ["V", "A"])
        rec.log_series("ground_truth", t1, poi, ["poi z"], ["m/s^2"], label="poi")
        with pytest.raises(ValueError, match="first logged with channels"):
            rec.log_series("inputs", t2 + 1, u2, ["piezo2", "vc1"], ["V", "A"])
        with pytest.raises(KeyError, match="group must be one of"):
            rec.log_series("input", t1, u1, ["a", "b"], ["V", "A"])
    data = read(path)
    idx, vals = temporal(data, "/series/inputs", "Scalars:scalars")
    np.testing.assert_array_equal(idx, ns(np.concatenate([t1, t2])))
    np.testing.assert_array_equal(np.array(vals), np.vstack([u1, u2]))
    assert static(data, "/series/inputs", "SeriesLines:names") == ["piezo1 [V]", "vc1 [A]"]
    _, gt = temporal(data, "/series/ground_truth/poi", "Scalars:scalars")
    np.testing.assert_array_equal(np.array(gt)[:, 0], poi)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"values": np.ones((9, 2))}, r"values must have shape \(10, channels\)"),
        ({"names": ["a"]}, "names must hold 2 strings"),
        ({"units": "V"}, "units must be a sequence of str"),
        ({"times": np.r_[0.0, np.arange(9)]}, "strictly increasing"),
        ({"values": np.full((10, 2), np.nan)}, "NaN"),
    ],
)
def test_series_bad_input(tmp_path, kwargs, match):
    args = {
        "times": np.arange(10) * DT,
        "values": np.ones((10, 2)),
        "names": ["a", "b"],
        "units": ["V", "A"],
    } | kwargs
    rec = Recorder(tmp_path / "bad.rrd")
    with pytest.raises((ValueError, TypeError), match=match):
        rec.log_series("inputs", **args)
    rec.abort()


def test_psd_and_transmissibility_in_db_on_frequency_timeline(tmp_path, no_viewer):
    f = np.linspace(0.0, 500.0, 2049)
    psd = np.column_stack([1e-6 / (1 + f), 1e-9 * (1 + f)])
    ol = 1.0 / (1 - (f / 16.0) ** 2 + 0.02j * f / 16.0)
    cl = ol / (1 + 5 * (f < 100))
    path = tmp_path / "psd.rrd"
    with Recorder(path) as rec:
        rec.log_psd(f, psd, ["x", "z"], ["m/s^2", "m/s^2"], source="model")
        rec.log_transmissibility(f, ol, cl, ["pedestal z -> POI z"])
        with pytest.raises(ValueError, match="psd must be > 0"):
            rec.log_psd(f, -psd, ["x", "z"], ["m/s^2", "m/s^2"])
        with pytest.raises(ValueError, match="1 mHz"):
            rec.log_psd(np.array([1.0, 1.0004]), np.ones(2), ["x"], ["m"])
    data = read(path)
    idx, vals = temporal(data, "/analysis/psd/model", "Scalars:scalars", L.FREQUENCY)
    np.testing.assert_array_equal(idx, np.round(f * 1000).astype(np.int64))
    np.testing.assert_allclose(np.array(vals), 10 * np.log10(psd), rtol=1e-12)
    names = static(data, "/analysis/psd/model", "SeriesLines:names")
    assert names == ["x (model) [dB re 1 (m/s^2)^2/Hz]", "z (model) [dB re 1 (m/s^2)^2/Hz]"]
    for loop, mag in [("open_loop", ol), ("closed_loop", cl)]:
        ent = f"/analysis/transmissibility/{loop}"
        _, v = temporal(data, ent, "Scalars:scalars", L.FREQUENCY)
        np.testing.assert_allclose(np.array(v)[:, 0], 20 * np.log10(np.abs(mag)), rtol=1e-12)


def test_singular_values_bar_charts(tmp_path, no_viewer):
    sv = np.logspace(2, -6, 40)
    path = tmp_path / "sv.rrd"
    with Recorder(path) as rec:
        rec.log_singular_values(sv, order=7)
        with pytest.raises(ValueError, match=r"order must be in 1\.\.40"):
            rec.log_singular_values(sv, order=41)
        with pytest.raises(ValueError, match="non-increasing"):
            rec.log_singular_values(sv[::-1])
    data = read(path)
    kept = tensor(static(data, "/analysis/singular_values/kept", "BarChart:values"))
    gone = tensor(static(data, "/analysis/singular_values/discarded", "BarChart:values"))
    assert kept.size == 7 and gone.size == 33
    np.testing.assert_allclose(np.concatenate([kept, gone]), np.log10(sv), rtol=1e-12)
    x = tensor(static(data, "/analysis/singular_values/discarded", "BarChart:abscissa"))
    np.testing.assert_array_equal(x, np.arange(8, 41))


def test_vaf_table_markdown(tmp_path, no_viewer):
    vaf = np.array([[100.0, 98.0], [91.0, 42.0]])
    path = tmp_path / "vaf.rrd"
    with Recorder(path) as rec:
        text = rec.log_vaf_table(
            vaf, row_labels=["Piezo sensor 1", "Ref acc z"], col_labels=["2", "3"], title="T 2-2"
        )
        with pytest.raises(ValueError, match="needs row_labels and col_labels"):
            rec.log_vaf_table(vaf)
        with pytest.raises(ValueError, match="row_labels must hold 2"):
            rec.log_vaf_table(vaf, row_labels=["a"], col_labels=["2", "3"])
    (doc,) = static(read(path), "/analysis/vaf/vaf", "TextDocument:text")
    assert doc == text
    assert "| Ref acc z | 91.0 % | 42.0 % |" in doc and doc.startswith("### T 2-2")


def blueprint_views(path):
    """Per blueprint store in the file: view title -> (view kind, origin)."""
    reader = RrdReader(path)
    out = []
    for store in reader.blueprints():
        views = {}
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:display_name" in batch.schema.names:
                (name,) = batch.column("ViewBlueprint:display_name").to_pylist()[0]
                (origin,) = batch.column("ViewBlueprint:space_origin").to_pylist()[0]
                (kind,) = batch.column("ViewBlueprint:class_identifier").to_pylist()[0]
                views[name] = (kind, origin)
        out.append(views)
    return out


def test_blueprint_is_in_the_recording(recorded):
    path, _ = recorded
    stores = blueprint_views(path)
    assert len(stores) == 1
    (views,) = stores
    assert views["3D, motion magnified x10000"] == ("3D", "world")
    for group, title in L.SERIES_GROUPS.items():
        assert views[title] == ("TimeSeries", f"series/{group}")
    assert views["log10 singular values"] == ("BarChart", "analysis/singular_values")
    assert views["VAF"] == ("TextDocument", "analysis/vaf")
    assert {v[1] for v in views.values()} >= {"analysis/psd", "analysis/transmissibility"}


def test_exception_leaves_no_file_and_keeps_old_one(tmp_path, model, trajectory):
    t, pos, quat = trajectory
    path = tmp_path / "run.rrd"
    path.write_bytes(b"previous recording")
    with pytest.raises(ZeroDivisionError), Recorder(path) as rec:
        rec.log_model(model)
        rec.log_trajectory(t, pos, quat)
        assert path.read_bytes() == b"previous recording"
        _ = 1 / 0
    assert path.read_bytes() == b"previous recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]


def test_failed_close_leaves_no_temporary_file(tmp_path, model):
    (tmp_path / "run.rrd").mkdir()  # os.replace onto a directory fails
    rec = Recorder(tmp_path / "run.rrd")
    rec.log_model(model)
    with pytest.raises(OSError):
        rec.close()
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]
    assert (tmp_path / "run.rrd").is_dir()


def test_dropped_recorder_leaves_no_temporary_file(tmp_path, model):
    rec = Recorder(tmp_path / "dropped.rrd")
    rec.log_model(model)
    assert len(list(tmp_path.iterdir())) == 1  # the temporary file while recording
    del rec
    gc.collect()
    assert list(tmp_path.iterdir()) == []


def test_log_experiment_places_campaign_experiments_in_sequence(tmp_path, model, no_viewer):
    rng = np.random.default_rng(4)
    kw = {
        "input_names": ("pz_1", "vc_1"),
        "input_units": ("V", "A"),
        "ref_names": ("acc_1 z",),
        "ref_units": ("m/s^2",),
        "rov_units": ("m/s^2",) * 3,
        "sample_rate": 1000.0,
    }
    exps = [
        RovingExperiment(
            u=rng.standard_normal((200, 2)),
            y_ref=rng.standard_normal(200),
            y_rov=rng.standard_normal((200, 3)),
            position=pos,
            rov_names=tuple(f"acc_{pos}_{a}" for a in "xyz"),  # named after the mount
            **kw,
        )
        for pos in (2, 8)
    ]
    path = tmp_path / "campaign.rrd"
    with Recorder(path) as rec:
        rec.log_model(model)
        t_a = rec.log_experiment(exps[0], t0=0.0, site="s2")
        t_b = rec.log_experiment(exps[1], t0=0.5, site="s8")
        with pytest.raises(TypeError, match="RovingExperiment"):
            rec.log_experiment(exps[0].u)
        with pytest.raises(KeyError, match="unknown site"):
            rec.log_experiment(exps[0], site="mount_99")
    np.testing.assert_allclose(t_b, 0.5 + np.arange(200) / 1000.0)
    got = read(path)
    # One entity per position: each mounted triad keeps its own channel names.
    for e, t in zip(exps, (t_a, t_b), strict=True):
        idx, rov = temporal(got, f"/series/roving/pos{e.position:02d}", "Scalars:scalars")
        np.testing.assert_array_equal(idx, ns(t))
        np.testing.assert_array_equal(np.array(rov), e.y_rov)
    assert static(got, "/series/inputs", "SeriesLines:names") == ["pz_1 [V]", "vc_1 [A]"]
    _, ref = temporal(got, "/series/reference", "Scalars:scalars")
    np.testing.assert_array_equal(
        np.array(ref)[:, 0], np.concatenate([e.y_ref[:, 0] for e in exps])
    )
    magenta = int.from_bytes(bytes(ACTIVE_SITE_RGBA), "big")
    idx, colors = temporal(got, "/" + L.site_path("payload", "s8"), "Points3D:colors")
    np.testing.assert_array_equal(idx, ns([0.0, 0.0, 0.5]))
    assert [c[0] == magenta for c in colors] == [False, False, True]


def test_spawn_calls_rerun_spawn_and_cleans_up_on_failure(tmp_path, monkeypatch):
    calls = []

    def fake_spawn(**kwargs):
        calls.append(kwargs)
        raise OSError("no viewer binary here")

    monkeypatch.setattr(rr, "spawn", fake_spawn)
    with pytest.raises(OSError, match="no viewer"):
        Recorder(tmp_path / "live.rrd", spawn=True, port=9999)
    assert calls == [{"port": 9999, "connect": False, "hide_welcome_screen": True}]
    assert list(tmp_path.iterdir()) == []


def test_serve_hosts_a_server_and_still_writes_the_file(tmp_path, model, no_viewer):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "served.rrd"
    with Recorder(path, serve=True, port=port) as rec:
        assert rec.server_uri is not None and str(port) in rec.server_uri
        rec.log_model(model)
    stores = blueprint_views(path)
    assert len(stores) == 2  # the live layout at start, the final one on close
    assert sorted(("3D" in v, "3D, motion magnified x1000" in v) for v in stores) == [
        (False, True),
        (True, False),
    ]
    assert "/" + L.geom_path("table", "box") in read(path)


@pytest.mark.parametrize(
    ("args", "kwargs", "exc", "match"),
    [
        (("x.txt",), {}, ValueError, r"must end in \.rrd"),
        (("missing_dir/x.rrd",), {}, FileNotFoundError, "does not exist"),
        ((None,), {}, ValueError, "path is None"),
        (("x.rrd",), {"spawn": True, "serve": True}, ValueError, "exclusive"),
    ],
)
def test_constructor_rejects_bad_options(tmp_path, monkeypatch, args, kwargs, exc, match):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(exc, match=match):
        Recorder(*args, **kwargs)


def test_order_and_state_errors(tmp_path, model, trajectory):
    t, pos, quat = trajectory
    rec = Recorder(tmp_path / "state.rrd")
    with pytest.raises(RuntimeError, match="call log_model"):
        rec.log_trajectory(t, pos, quat)
    rec.log_model(model)
    with pytest.raises(RuntimeError, match="already called"):
        rec.log_model(model)
    with pytest.raises(ValueError, match=r"body_pos must have shape \(300, 3, 3\)"):
        rec.log_trajectory(t, pos[:, :2], quat)
    with pytest.raises(ValueError, match="unit quaternions"):
        rec.log_trajectory(t, pos, 2 * quat)
    rec.close()
    with pytest.raises(RuntimeError, match="closed"):
        rec.log_series("inputs", t, pos[:, 1, 0], ["x"], ["m"])


def test_logs_the_cvip_model(tmp_path, no_viewer):
    """The real platform model: every body drawn and moving, the roving mount highlighted."""
    from cvip_sim.sim.model import build_model

    mj = build_model(roving_position=8)
    data = mujoco.MjData(mj)
    data.ctrl[mj.actuator("pz_1").id] = 10.0
    steps = 40
    t, pos, quat = np.empty(steps), np.empty((steps, mj.nbody, 3)), np.empty((steps, mj.nbody, 4))
    for k in range(steps):
        mujoco.mj_step(mj, data)
        t[k], pos[k], quat[k] = data.time, data.xpos, data.xquat
    path = tmp_path / "cvip.rrd"
    with Recorder(path) as rec:
        rec.log_model(mj, magnification=1e4, active_site="mount_8")
        rec.log_trajectory(t, pos, quat)
    got = read(path)
    names = [mj.body(b).name for b in range(1, mj.nbody)]
    assert {"table", "pedestal", "ring", "payload", "roving_sensor"} <= set(names)
    for name in names:
        idx, _ = temporal(got, "/" + L.body_path(name), "Transform3D:translation")
        assert len(idx) == steps + 1 and idx[-1] == ns(t[-1])
    labels = static(got, "/" + L.geom_path("payload", "cylinder"), "Cylinders3D:labels")
    assert labels == ["cvip_top", "dummy_1", "dummy_2"]
    _, colors = temporal(got, "/" + L.site_path("payload", "mount_8"), "Points3D:colors")
    assert colors[0][0] == int.from_bytes(bytes(ACTIVE_SITE_RGBA), "big")
