"""Running roving campaigns on the simulated rig and storing them (thesis 2-2-9)."""

import dataclasses
import json

import h5py
import numpy as np
import pytest
from scipy import signal

import cvip_sim.experiments.campaign as campaign
from cvip_sim.experiments.campaign import chain_config, run_campaign, run_experiment
from cvip_sim.experiments.spec import CampaignSpec
from cvip_sim.sim.params import PlatformParams
from cvip_sim.sim.plant import TRUTH_COMPONENTS, TRUTH_UNITS, Plant
from cvip_sim.sim.records import from_plain
from ident.campaign_format import PARTIAL_SUFFIX, DatasetError
from ident.campaign_layout import experiment_path, truth_path
from ident.data import iter_tree, load_campaign
from ident.rigid_body import DOF_NAMES, DOF_UNITS

SHORT = {"duration": 1.0, "settle": 0.2}


def _assert_same_reference(a, b, spec):
    # "Identical" up to the ADC: the ideal sensor is a 1e-9 kg body (the compiler refuses
    # a massless one), which shifts the modes by ~1e-10 and so the readings by ~1e-8 V
    # against a 2.6e-5 V step, enough to flip one quantisation level of a converter
    # sample now and then; the anti-alias filter spreads that flip at less than one step.
    # Measured: no flip with the table's x/y damping 0.02, 1.04e-3 of the samples (50,
    # all piezo_2) at 0.004, whose lightly damped pair responds 5x more to the shift. A
    # real mass (the 66.5 g triad) changes nearly every sample.
    lsb = np.array([c.lsb for c in Plant(table=spec.table, chain=chain_config(spec)).channels])
    assert np.all(np.abs(a.y_ref - b.y_ref) <= lsb[:6])
    assert np.mean(a.y_ref != b.y_ref) < 5e-3


def _tree(path):
    # The creation stamp differs between two runs by construction; nothing else may.
    return [(k, v) for k, v in iter_tree(path) if not k.endswith("@created")]


def _assert_same_tree(a, b):
    ta, tb = _tree(a), _tree(b)
    assert [k for k, _ in ta] == [k for k, _ in tb]
    for (k, va), (_, vb) in zip(ta, tb, strict=True):
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=k)
        else:
            assert va == vb, k


@pytest.fixture(scope="module")
def small_campaign(tmp_path_factory):
    spec = CampaignSpec(positions=(3, 9), phases=("all", "piezo"), seed=11, **SHORT)
    path = tmp_path_factory.mktemp("campaign") / "c.h5"
    run_campaign(spec, path, workers=1)
    return spec, path


def test_plant_truth_columns_are_the_dataset_order():
    # run_experiment stores the plant's truth columns as they come: one order (Eq. 2-102).
    assert TRUTH_COMPONENTS == DOF_NAMES and TRUTH_UNITS == DOF_UNITS


def test_round_trip_of_every_field(small_campaign):
    spec, path = small_campaign
    c = load_campaign(path)
    assert CampaignSpec.from_dict(json.loads(c.meta.spec)) == spec
    recorded = json.loads(c.meta.parameters)
    assert from_plain(PlatformParams, recorded["platform"]) == PlatformParams()
    assert c.meta.seed == 11 and c.meta.has_truth
    assert c.meta.software_version.startswith("cvip-sim ")
    assert c.meta.geometry.positions == tuple(range(1, 15))
    exps = c.experiments()
    assert [(e.phase, e.position) for e in exps] == [
        ("all", 3), ("all", 9), ("piezo", 3), ("piezo", 9)
    ]  # fmt: skip
    for e in exps:
        assert e.u.shape == (1000, 6) and e.y_ref.shape == (1000, 6) and e.y_rov.shape == (1000, 3)
        assert e.ref_names[:3] == ("piezo_1", "piezo_2", "piezo_3")
        assert e.rov_names == tuple(f"acc_{e.position}_{a}" for a in "xyz")
        assert e.ref_units == ("V", "V", "V", "m/s^2", "m/s^2", "m/s^2")
        np.testing.assert_array_equal(e.u, spec.input_record(e.phase)[spec.n_settle :])
    # Fresh simulation of one experiment equals the stored one (reproducible from the spec).
    again = run_experiment(spec, 9, "piezo")
    np.testing.assert_array_equal(again.experiment.y_rov, c.experiments("piezo", [9])[0].y_rov)
    for position in spec.positions:
        model = c.truth.models[position]
        assert model.dt == pytest.approx(1e-3)
        assert f"acc_{position}_z" in model.output_names and "poi_a_z" in model.output_names


def test_ideal_sensor_gives_identical_reference_outputs():
    # Mass 0 and no noise: same input, same dynamics, so the same reference readings
    # wherever the roving triad sits (the assumption behind Eq. 2-4).
    spec = CampaignSpec(
        positions=(4, 12), phases=("voice_coil",), roving_mass=0.0, sensor_noise=False, **SHORT
    )
    a, b = (run_experiment(spec, p, "voice_coil").experiment for p in spec.positions)
    _assert_same_reference(a, b, spec)
    assert not np.allclose(a.y_rov, b.y_rov)


def test_every_position_draws_its_own_noise():
    # Mass 0: the noise-free reference readings are the same at every position (test
    # above), so what differs is the sensor noise alone. With one noise stream for all
    # positions the readings would be equal sample for sample (measured: 100 % equal).
    spec = CampaignSpec(
        positions=(4, 12), phases=("voice_coil",), roving_mass=0.0, duration=0.3, settle=0.2
    )
    a, b = (run_experiment(spec, p, "voice_coil").experiment for p in spec.positions)
    assert np.mean(a.y_ref == b.y_ref, axis=0).max() < 0.01


@pytest.mark.slow
def test_roving_mass_changes_the_reference_outputs_near_the_payload_modes():
    # The thesis' violated assumption 1 (2-2-9, Step 2): a 1 % sensor mass on the payload
    # shifts its modes, so the reference readings differ between positions, and most of
    # the difference sits in the band of the passive modes, not elsewhere.
    spec = CampaignSpec(
        positions=(2, 12), phases=("all",), sensor_noise=False, duration=8.0, settle=1.0
    )
    a, b = (run_experiment(spec, p, "all").experiment for p in spec.positions)
    ch = 5  # reference accelerometer z
    f, paa = signal.welch(a.y_ref[:, ch], fs=1000.0, nperseg=2048)
    _, pdd = signal.welch(a.y_ref[:, ch] - b.y_ref[:, ch], fs=1000.0, nperseg=2048)
    rel = pdd / paa
    passive = (f > 12) & (f < 36)
    elsewhere = (f > 60) & (f < 150)
    assert rel[passive].max() > 1e-3
    assert rel[passive].max() > 10 * np.median(rel[elsewhere])
    # An ideal sensor leaves them identical (same check, mass 0).
    ideal = CampaignSpec.from_dict({**spec.to_dict(), "roving_mass": 0.0})
    c, d = (run_experiment(ideal, p, "all").experiment for p in ideal.positions)
    _assert_same_reference(c, d, ideal)


@pytest.mark.slow
def test_payload_z_psd_of_an_all_actuator_phase_shows_the_passive_modes():
    spec = CampaignSpec(positions=(10,), phases=("all",), duration=16.0, settle=1.0)
    e = run_experiment(spec, 10, "all").experiment
    f, p = signal.welch(e.y_rov[:, 2], fs=1000.0, nperseg=4096)
    for lo, hi in ((13.0, 19.0), (26.0, 34.0)):
        band = (f >= lo) & (f <= hi)
        shoulders = ((f >= lo - 6) & (f < lo - 2)) | ((f > hi + 2) & (f <= hi + 6))
        assert p[band].max() > 3 * np.median(p[shoulders]), (lo, hi)


def test_resume_after_interruption_gives_the_same_file(tmp_path):
    spec = CampaignSpec(positions=(2, 8), phases=("voice_coil",), seed=5, **SHORT)
    whole = run_campaign(spec, tmp_path / "whole.h5", workers=1)

    class Interrupted(Exception):
        pass

    def interrupt(result):
        raise Interrupted

    out = tmp_path / "resumed.h5"
    with pytest.raises(Interrupted):
        run_campaign(spec, out, workers=1, on_result=interrupt)
    assert not out.exists() and (tmp_path / "resumed.h5.partial").exists()
    seen = []
    run_campaign(spec, out, workers=1, on_result=lambda r: seen.append(r.experiment.position))
    assert seen == [8]  # the completed experiment was kept and skipped
    _assert_same_tree(whole, out)


@pytest.mark.slow
def test_parallel_workers_give_the_same_file_as_one(tmp_path):
    spec = CampaignSpec(positions=(5, 13), phases=("all", "voice_coil"), seed=2, **SHORT)
    one = run_campaign(spec, tmp_path / "one.h5", workers=1)
    two = run_campaign(spec, tmp_path / "two.h5", workers=2)
    _assert_same_tree(one, two)


def test_refuses_to_clobber_or_mix(tmp_path):
    spec = CampaignSpec(positions=(2,), phases=("piezo",), **SHORT)
    out = run_campaign(spec, tmp_path / "c.h5", workers=1)
    with pytest.raises(FileExistsError, match="overwrite"):
        run_campaign(spec, out, workers=1)
    with pytest.raises(ValueError, match="workers"):
        run_campaign(spec, tmp_path / "d.h5", workers=0)

    def stop(result):
        raise KeyboardInterrupt

    other = tmp_path / "e.h5"
    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, other, workers=1, on_result=stop)
    different = CampaignSpec(positions=(2,), phases=("piezo",), seed=99, **SHORT)
    with pytest.raises(DatasetError, match=r"cannot resume: spec, seed differ .*seed 0 -> 99"):
        run_campaign(different, other, workers=1)
    with pytest.raises(KeyError, match="not part of the campaign"):
        run_experiment(spec, 7, "piezo")


def test_spec_switches_reach_the_signal_chain():
    chain = chain_config(CampaignSpec(signal_chain=False, sensor_noise=False))
    assert not any(
        getattr(chain, s)
        for s in ("reconstruction", "anti_alias", "analog", "adc_range", "quantisation", "noise")
    )
    assert chain.charge_amplifier  # the sensor itself stays
    full = chain_config(CampaignSpec())
    assert full.reconstruction and full.anti_alias and full.noise and full.quantisation


class _Stop(Exception):
    pass


def _stop(result):
    raise _Stop


def test_resume_refuses_changed_parameters_geometry_or_version(tmp_path, monkeypatch):
    # A partial file holds experiments of one parameter set; finishing it with another
    # would silently mix two plants in one dataset.
    spec = CampaignSpec(positions=(2, 9), phases=("voice_coil",), **SHORT)
    out = tmp_path / "c.h5"
    with pytest.raises(_Stop):
        run_campaign(spec, out, workers=1, on_result=_stop)
    base = PlatformParams()
    heavier = dataclasses.replace(base, payload=dataclasses.replace(base.payload, dummy_mass=1.5))
    with pytest.raises(
        DatasetError, match=r"cannot resume: parameters differ .*payload.dummy_mass: 1.0 -> 1.5"
    ):
        run_campaign(spec, out, params=heavier, workers=1)
    wider = dataclasses.replace(base, table=dataclasses.replace(base.table, mount_radius=0.12))
    with pytest.raises(DatasetError, match=r"parameters, geometry differ .*mount origins"):
        run_campaign(spec, out, params=wider, workers=1)
    monkeypatch.setattr(campaign, "__version__", "99.0")
    with pytest.raises(DatasetError, match=r"software_version .* -> 'cvip-sim 99.0'"):
        run_campaign(spec, out, workers=1)
    monkeypatch.undo()
    seen = []
    run_campaign(spec, out, workers=1, on_result=lambda r: seen.append(r.experiment.position))
    assert seen == [9]  # the refusals left the finished experiment in place


def test_resume_rewrites_a_stale_truth_group(tmp_path):
    # An interrupted write can leave ground truth for an experiment that never completed
    # (here: garbage in it, as a full disk would leave); the resume must replace it, not
    # keep it next to the newly simulated experiment.
    spec = CampaignSpec(positions=(3, 10), phases=("piezo",), seed=4, **SHORT)
    whole = run_campaign(spec, tmp_path / "whole.h5", workers=1)
    out = tmp_path / "c.h5"
    with pytest.raises(_Stop):
        run_campaign(spec, out, workers=1, on_result=_stop)
    with h5py.File(tmp_path / ("c.h5" + PARTIAL_SUFFIX), "r+") as f:
        g = f.create_group(experiment_path("piezo", 10))
        g.attrs["complete"] = False
        stale = f.create_group(truth_path("piezo", 10))
        for name in ("pedestal_bottom", "poi"):
            stale.create_dataset(name, data=np.full((3, 6), 7.0))
    run_campaign(spec, out, workers=1)
    _assert_same_tree(whole, out)
