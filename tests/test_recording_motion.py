"""Issue 19, recordings: animated motion, log-axis spectra, split ground truth, blueprint."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from test_demo_campaign_rrd import blueprint_origins, read_rrd, scalars, static, temporal

from cvip_sim.experiments.campaign import run_experiment
from cvip_sim.experiments.spec import CampaignSpec
from cvip_sim.sim.model import build_model
from cvip_sim.viz import layout as L
from cvip_sim.viz.campaign import CampaignLogger
from cvip_sim.viz.recorder import Recorder
from cvip_sim.viz.rerun_runs import log_loop_runs
from ident.rigid_body import DOF_NAMES, DOF_UNITS

SPEC = CampaignSpec(positions=(2,), phases=("voice_coil",), duration=1.0, settle=0.1)
DECIMATION = 20


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("motion") / "motion.rrd"
    result = run_experiment(SPEC, 2, "voice_coil")
    n = 1000
    t = np.arange(n) / 1000.0
    u = np.zeros((n, 6))
    u[:, 0] = 0.2 * np.sin(2 * np.pi * 16 * t)
    u[:, 3] = 2.0 * np.sin(2 * np.pi * 30 * t)
    rng = np.random.default_rng(0)
    poi = rng.standard_normal((n, 6)) + np.array([0, 0, 0, 0, 0, 9.81])
    run = SimpleNamespace(
        u=u,
        time=t,
        poi_acc=poi,
        truth_names=DOF_NAMES,
        truth_units=DOF_UNITS,
        input_names=("vc_1", "vc_2", "vc_3", "pz_1", "pz_2", "pz_3"),
        input_units=("A",) * 3 + ("V",) * 3,
        sample_rate=1000.0,
    )
    with Recorder(path) as rec:
        rec.log_model(build_model(table=SPEC.table), magnification=1000.0)
        logger = CampaignLogger(SPEC, rec, motion=DECIMATION)
        logger(result)
        logger.finish()
        t_loop = logger.t0(2, "voice_coil") + SPEC.duration + logger.gap
        end = log_loop_runs(rec, {"IFF": run}, t0=t_loop, decimation=DECIMATION)
    return path, read_rrd(path), result, t_loop, end


def test_body_poses_change_over_time_in_campaign_and_closed_loop(recorded):
    _, rec, _, t_loop, end = recorded
    t, trans = temporal(rec, L.body_path("payload"), "Transform3D:translation")
    trans = np.array(trans, dtype=float).reshape(len(t), 3)
    camp = (t > 0) & (t < t_loop * 1e9)
    loop = t >= t_loop * 1e9
    # 1 s at 1 kHz, every 20th sample, in each span (plus the rest pose at t = 0).
    assert camp.sum() == 1000 // DECIMATION - 1 and loop.sum() == 1000 // DECIMATION
    assert t[-1] < end * 1e9
    for span in (camp, loop):
        # magnified x1000, micrometre motion -> millimetres on screen
        assert np.ptp(trans[span], axis=0).max() > 1e-4


def test_active_mount_lit_in_its_experiment_and_dark_in_the_closed_loop(recorded):
    from cvip_sim.viz.rerun_scene import ACTIVE_SITE_RGBA

    _, rec, _, t_loop, _ = recorded
    t, colors = temporal(rec, L.site_path("table", "mount_2"), "Points3D:colors")
    lit = [c[0] == int.from_bytes(bytes(ACTIVE_SITE_RGBA), "big") for c in colors]
    # rest style at 0, lit by its experiment at 0, dark from the closed loop on
    assert list(t) == [0, 0, round(t_loop * 1e9)]
    assert lit == [False, True, False]


def test_actuator_commands_are_arrows_over_time(recorded):
    _, rec, _, t_loop, _ = recorded
    entity = L.body_path("ring") + "/actuators/pz_1"
    t, vec = temporal(rec, entity, "Arrows3D:vectors")
    vec = np.array(vec, dtype=float).reshape(len(t), 3)
    assert np.ptp(vec[t >= t_loop * 1e9, 2]) > 0.05
    assert "pz_1 [V]" in static(rec, entity, "Arrows3D:labels")


def test_spectra_on_log_timeline_and_as_static_bars(recorded):
    _, rec, *_ = recorded
    idx, v = scalars(rec, L.log_spectrum_path("psd", "reference_voice_coil"), L.FREQUENCY_LOG)
    np.testing.assert_array_equal(np.diff(idx), 1)
    f = 10.0 ** (idx / 100)
    assert f[0] < 2.0 and f[-1] > 400.0 and v.shape[1] == 6
    bars = [e for e in rec if e.startswith("/analysis/bars/psd/reference_voice_coil/")]
    assert len(bars) == 6
    # Per-position roving spectra stay in the spectra tab, out of the overview's bars.
    assert "/" + L.log_spectrum_path("psd", "roving_pos02_voice_coil") in rec
    assert not [e for e in rec if e.startswith("/analysis/bars/psd/roving")]
    (tensor,) = static(rec, bars[0].lstrip("/"), "BarChart:abscissa")
    x = np.array(tensor["buffer"], dtype=float).reshape(tensor["shape"])
    assert x.size == idx.size
    np.testing.assert_allclose(np.diff(x), 0.01, atol=1e-9)


def test_translational_and_rotational_truth_split_without_gravity(recorded):
    _, rec, result, *_ = recorded
    _, a = scalars(rec, L.series_path("acceleration", "poi"))
    _, alpha = scalars(rec, L.series_path("angular_acceleration", "poi"))
    assert a.shape[1] == 3 and alpha.shape[1] == 3
    names = static(rec, L.series_path("acceleration", "poi"), "SeriesLines:names")
    assert all(n.endswith("[m/s^2]") for n in names)
    assert abs(result.truth.poi[:, 5].mean()) > 9.0
    assert abs(a[:, 2].mean()) < 1e-9
    _, loop_a = scalars(rec, L.series_path("acceleration", "poi_iff"))
    assert abs(loop_a[:, 2].mean()) < 1e-9


def test_blueprint_opens_on_motion_poi_and_spectra(recorded):
    path, *_ = recorded
    stores, origins = blueprint_origins(path)
    assert stores
    assert {"world", "series/acceleration", "series/angular_acceleration"} <= origins
    assert {"analysis/bars/psd", "analysis/log/psd", "analysis/log/transmissibility"} <= origins


def test_rrd_verify_passes(recorded):
    path, *_ = recorded
    exe = Path(sys.executable).with_name("rerun")
    out = subprocess.run([str(exe), "rrd", "verify", str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_replayed_motion_is_the_runs_own():
    """The replay behind the animation reproduces the record's ground truth exactly: the
    campaign experiment from its spec, a closed loop from its applied inputs."""
    import control

    from cvip_sim.control import closed_loop as cl
    from cvip_sim.sim.plant import Plant
    from cvip_sim.viz.rerun_motion import experiment_qpos, loop_qpos

    spec = CampaignSpec(positions=(3,), phases=("voice_coil",), duration=0.3, settle=0.1)
    result = run_experiment(spec, 3, "voice_coil")
    plant, qpos = experiment_qpos(spec, 3, "voice_coil")
    assert qpos.shape == (result.experiment.n_samples, plant.model.nq)
    replay = plant.run(spec.input_record("voice_coil"), seed=5)
    np.testing.assert_array_equal(replay.poi_acc[spec.n_settle :], result.truth.poi)
    # With an input record of its own per experiment, the replay uses that record.
    own = CampaignSpec(
        positions=(2, 3),
        phases=("voice_coil",),
        duration=0.3,
        settle=0.1,
        excitation_per_experiment=True,
    )
    plant3, qpos3 = experiment_qpos(own, 3, "voice_coil")
    truth3 = run_experiment(own, 3, "voice_coil").truth.poi
    again = plant3.run(own.input_record("voice_coil", 3), seed=5).poi_acc[own.n_settle :]
    np.testing.assert_array_equal(again, truth3)
    assert not np.array_equal(qpos3, qpos)

    plant = Plant(table="tightened")
    rng = np.random.default_rng(1)
    dist = cl.Disturbance(vc=0.05 * rng.standard_normal((300, 3)), sample_rate=1000.0, kind="x")
    gain = control.ss(
        [],
        [],
        [],
        -0.2 * np.eye(3),
        dt=1e-3,
        inputs=["piezo_1", "piezo_2", "piezo_3"],
        outputs=["pz_1", "pz_2", "pz_3"],
    )
    run = cl.run_closed_loop(plant, gain, dist, seed=2)
    assert np.ptp(run.piezo_commands) > 0
    plant, qpos = loop_qpos(run.u, plant)
    np.testing.assert_allclose(plant.run(run.u, seed=0).poi_acc, run.poi_acc, rtol=0, atol=1e-9)
    assert qpos.shape == (300, plant.model.nq)


def test_decimation_must_be_a_positive_int():
    from cvip_sim.viz.rerun_motion import check_decimation

    for bad in (0, -3, 2.5, True, "10"):
        with pytest.raises(ValueError, match="decimation"):
            check_decimation(bad)
    with pytest.raises(ValueError, match="decimation"):
        CampaignLogger(SPEC, None, motion=0)


def test_log_spectrum_keeps_levels_and_band_power():
    from cvip_sim.viz.rerun_spectra import log_spectrum

    f = np.arange(0, 501) * 1.0
    p = np.ones((f.size, 2))
    p[225, 1] = 1e4  # a sharp peak between grid points keeps its band's mean power
    centres, index, banded = log_spectrum(f, p)
    np.testing.assert_array_equal(index, np.arange(0, 270))
    np.testing.assert_allclose(centres, 10.0 ** (index / 100))
    np.testing.assert_allclose(banded[:, 0], 1.0)
    band = np.abs(np.log10(centres / 225.0)) <= 0.005
    assert band.sum() == 1
    inside = (np.abs(np.log10(f[1:] / centres[band][0])) <= 0.005).sum()
    np.testing.assert_allclose(banded[band, 1], (1e4 + inside - 1) / inside)
