"""CampaignSpec and the excitation it generates (thesis 2-2-2, 2-2-9)."""

import numpy as np
import pytest

from cvip_sim.experiments.excitation import WhiteNoiseExcitation
from cvip_sim.experiments.spec import CampaignSpec, parse_positions


def test_defaults_follow_the_thesis():
    spec = CampaignSpec()
    assert spec.positions == tuple(range(2, 15))
    assert spec.phases == ("all", "piezo", "voice_coil")
    assert spec.n_samples == 60_000
    assert len(spec.experiment_keys()) == 39


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_save_load_round_trip(tmp_path, suffix):
    spec = CampaignSpec(
        positions=(2, 8, 14),
        phases=("voice_coil",),
        duration=2.5,
        excitation=WhiteNoiseExcitation(rms_voice_coil=0.1, rms_piezo=5.0, correlation=0.3),
        table="loose",
        roving_mass=0.0,
        seed=7,
    )
    path = spec.save(tmp_path / f"spec{suffix}")
    assert CampaignSpec.load(path) == spec
    # None roving mass (realistic default) survives the round trip too.
    default = CampaignSpec(duration=1.0)
    assert CampaignSpec.load(default.save(tmp_path / f"d{suffix}")) == default


def test_same_input_for_every_position_and_seed_dependence():
    spec = CampaignSpec(duration=1.0, settle=0.0, seed=3)
    u = spec.input_record("all")
    assert u.shape == (1000, 6)
    np.testing.assert_array_equal(u, spec.input_record("all"))
    assert not np.array_equal(
        u, CampaignSpec(duration=1.0, settle=0.0, seed=4).input_record("all")
    )


def test_phases_silence_the_other_kind_and_share_sequences():
    spec = CampaignSpec(duration=20.0, settle=0.0)
    u_all, u_pz, u_vc = (spec.input_record(p) for p in ("all", "piezo", "voice_coil"))
    assert np.all(u_pz[:, :3] == 0) and np.all(u_vc[:, 3:] == 0)
    assert np.all(np.std(u_all, axis=0) > 0)


def test_correlation_and_rms_of_the_excitation():
    exc = WhiteNoiseExcitation(rms_voice_coil=0.2, rms_piezo=10.0, correlation=0.6)
    u = exc.generate(200_000, "all", np.random.default_rng(1))
    np.testing.assert_allclose(np.std(u[:, :3], axis=0), 0.2, rtol=0.01)
    np.testing.assert_allclose(np.std(u[:, 3:], axis=0), 10.0, rtol=0.01)
    c = np.corrcoef(u.T)
    assert abs(c[0, 1] - 0.6) < 0.01 and abs(c[3, 5] - 0.6) < 0.01
    assert abs(c[0, 3]) < 0.01  # kinds are independent


def test_parse_positions():
    assert parse_positions("2-7") == (2, 3, 4, 5, 6, 7)
    assert parse_positions("2, 8-9,14") == (2, 8, 9, 14)
    for bad in ("", "7-2", "a"):
        with pytest.raises(ValueError, match="positions"):
            parse_positions(bad)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"positions": (1,)}, "within 2..14"),
        ({"positions": (15,)}, "within 2..14"),
        ({"positions": (2, 2)}, "repeat"),
        ({"phases": ("both",)}, "phases"),
        ({"duration": float("nan")}, "duration"),
        ({"table": "wobbly"}, "table"),
        ({"roving_mass": -0.01}, "roving_mass"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_spec_names_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CampaignSpec(**kwargs)


def test_unknown_keys_and_corrupt_files(tmp_path):
    with pytest.raises(ValueError, match="unknown campaign spec keys"):
        CampaignSpec.from_dict({"positons": [2]})
    bad = tmp_path / "bad.toml"
    bad.write_text("positions = [2,\n")
    with pytest.raises(ValueError, match="not valid toml"):
        CampaignSpec.load(bad)
    with pytest.raises(ValueError, match=r"\.toml or \.json"):
        CampaignSpec().save(tmp_path / "spec.yaml")
    with pytest.raises(KeyError, match="unknown phase"):
        WhiteNoiseExcitation().generate(10, "shake", np.random.default_rng(0))
    with pytest.raises(ValueError, match="correlation"):
        WhiteNoiseExcitation(correlation=1.0)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        # each of these once passed as something else, or failed deep inside
        ({"positions": "23"}, r"'positions': expected a list of integers, got '23' \(str\)"),
        ({"sensor_noise": "no"}, r"'sensor_noise': expected true or false, got 'no' \(str\)"),
        ({"duration": "5"}, r"'duration': expected a number \(seconds\), got '5' \(str\)"),
        ({"positions": [2, 3.5]}, r"'positions': expected a list of integers"),
        ({"phases": "all"}, r"'phases': expected a list of strings, got 'all' \(str\)"),
        ({"seed": 1.5}, r"'seed': expected an integer, got 1.5 \(float\)"),
        ({"seed": True}, r"'seed': expected an integer, got True \(bool\)"),
        ({"table": 1}, r"'table': expected a string, got 1 \(int\)"),
        ({"roving_mass": "0"}, r"'roving_mass': expected a number \(kg\) or absent"),
        ({"signal_chain": 0}, r"'signal_chain': expected true or false, got 0 \(int\)"),
        ({"excitation": {"rms_piezo": "3"}}, r"'excitation.rms_piezo': expected a number"),
    ],
)
def test_spec_values_are_checked_by_type(data, match):
    with pytest.raises(TypeError, match=match):
        CampaignSpec.from_dict(data)


def test_spec_types_from_files_and_plain_numbers(tmp_path):
    # JSON and TOML give lists and ints where the spec has tuples and floats: both are fine.
    spec = CampaignSpec.from_dict({"positions": [2, 3], "duration": 5, "seed": 3})
    assert spec.positions == (2, 3) and spec.duration == 5
    path = tmp_path / "s.json"
    path.write_text('{"positions": "23"}')
    with pytest.raises(TypeError, match="'positions'"):
        CampaignSpec.load(path)
