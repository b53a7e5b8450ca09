"""The sweep spec (issue 20): type checks naming the key, refused names and ranges,
grid / random / Latin-hypercube points, seeds derived from (spec seed, index)."""

import itertools

import numpy as np
import pytest

from cvip_sim.sweep import SweepSpec

BASE = {
    "campaign": {"positions": [2], "phases": ["all"], "duration": 1.0, "settle": 0.1},
    "identify": {"order": 4, "s": 8},
}


def _spec(**kw):
    return SweepSpec.from_dict({**BASE, **kw})


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"seed": "1"}, r"key 'seed': expected an integer, got '1' \(str\)"),
        ({"replicates": 2.0}, r"key 'replicates': expected an integer, got 2.0"),
        ({"pipeline": "campaign"}, r"key 'pipeline': expected a list of strings"),
        ({"identify": {"s": 1.5}}, r"key 'identify.s': expected an integer, got 1.5"),
        ({"identify": {"order": "big"}}, r"key 'identify.order': expected an integer or 'auto'"),
        (
            {"parameters": [{"name": "campaign.duration", "low": "1", "high": 2}]},
            r"key 'parameters\[0\].low': expected a number, got '1'",
        ),
        ({"campaign": {"duration": "5"}}, r"campaign spec key 'duration': expected a number"),
        ({"figure": {"x": 1, "y": "vaf_min"}}, r"key 'figure.x': expected a string, got 1"),
    ],
)
def test_a_value_of_the_wrong_type_is_named(data, match):
    with pytest.raises(TypeError, match=match):
        SweepSpec.from_dict({**BASE, **data})


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"colour": 1}, r"unknown sweep spec keys \['colour'\]"),
        ({"parameters": [{"name": "campaign.durtion", "values": [1.0]}]}, "unknown parameter"),
        ({"parameters": [{"name": "campaign.seed", "values": [1, 2]}]}, "seed is derived"),
        ({"parameters": [{"name": "identify.ordr", "values": [4]}]}, "unknown parameter"),
        ({"parameters": [{"name": "params.payload.nope", "values": [1.0]}]}, "no field 'nope'"),
        ({"parameters": [{"name": "mass", "values": [1.0]}]}, "names start with"),
        (
            {
                "sampling": "lhs",
                "n_points": 3,
                "parameters": [{"name": "campaign.duration", "low": 2.0, "high": 1.0}],
            },
            "bad range",
        ),
        (
            {
                "sampling": "lhs",
                "n_points": 3,
                "parameters": [
                    {"name": "campaign.roving_mass", "low": 0.0, "high": 1.0, "log": True}
                ],
            },
            "log range needs low > 0",
        ),
        (
            {"parameters": [{"name": "campaign.duration", "low": 1.0, "high": 2.0}]},
            "a grid needs values",
        ),
        ({"sampling": "random", "n_points": 0}, "n_points must be >= 1"),
        (
            {"parameters": [{"name": "campaign.duration", "values": [1.0, -1.0]}]},
            "duration must be a positive",
        ),
        ({"parameters": [{"name": "campaign.positions", "values": [[2], [1]]}]}, "within 2..14"),
        ({"pipeline": ["identify"]}, "needs the .campaign. stage"),
        ({"pipeline": ["campaign"], "metrics": ["vaf_min"]}, "needs the 'identify' stage"),
        ({"metrics": ["vaff"]}, "unknown metric 'vaff'"),
        ({"figure": {"x": "identify.order", "y": "vaf_min"}}, "not a parameter"),
        (
            {
                "figure": {"x": "identify.order", "y": "fit_median"},
                "parameters": [{"name": "identify.order", "values": [4]}],
            },
            "not a kept metric",
        ),
        ({"figure": {"y": "vaf_min"}}, "figure needs x"),
    ],
)
def test_an_unknown_name_or_bad_range_is_refused_before_anything_runs(data, match):
    with pytest.raises(ValueError, match=match):
        SweepSpec.from_dict({**BASE, **data})


def test_a_grid_is_the_product_of_the_values_times_the_replicates():
    spec = _spec(
        replicates=2,
        parameters=[
            {"name": "campaign.duration", "values": [1.0, 2.0]},
            {"name": "identify.order", "values": [4, 6, 8]},
        ],
    )
    pts = spec.points()
    assert len(pts) == 12
    combos = [(p.values["campaign.duration"], p.values["identify.order"]) for p in pts]
    assert combos[::2] == list(itertools.product([1.0, 2.0], [4, 6, 8]))
    assert combos[::2] == combos[1::2]
    assert len({p.seed for p in pts}) == 12  # replicates differ only by their seed


def test_seeds_derive_from_spec_seed_and_index_never_drawn(tmp_path):
    spec = _spec(seed=7, parameters=[{"name": "identify.order", "values": [4, 6]}])
    for i in range(2):
        want = int(np.random.SeedSequence([7, i]).generate_state(1)[0])
        assert spec.point(i).seed == want
        assert spec.campaign_spec(spec.point(i)).seed == want
    # The same spec read back from TOML gives the same points.
    again = SweepSpec.load(spec.save(tmp_path / "s.toml"))
    assert again.points() == spec.points()
    assert SweepSpec.load(spec.save(tmp_path / "s.json")).points() == spec.points()


def test_random_points_lie_in_range_and_do_not_depend_on_n_points():
    par = [
        {"name": "campaign.duration", "low": 1.0, "high": 2.0},
        {"name": "identify.merge", "values": ["Ia", "IIb"]},
        {"name": "identify.s", "low": 6, "high": 12, "integer": True},
    ]
    few = _spec(sampling="random", n_points=5, parameters=par)
    many = _spec(sampling="random", n_points=40, parameters=par)
    assert few.points() == many.points()[:5]
    d = np.array([p.values["campaign.duration"] for p in many.points()])
    assert np.all((d >= 1.0) & (d < 2.0)) and np.unique(d).size == 40
    assert {p.values["identify.merge"] for p in many.points()} == {"Ia", "IIb"}
    assert all(isinstance(p.values["identify.s"], int) for p in many.points())


def test_a_latin_hypercube_puts_one_point_in_every_stratum():
    n = 8
    spec = _spec(
        sampling="lhs",
        n_points=n,
        parameters=[
            {"name": "campaign.duration", "low": 1.0, "high": 3.0},
            {"name": "campaign.roving_mass", "low": 0.001, "high": 0.1, "log": True},
        ],
    )
    pts = spec.points()
    d = np.array([p.values["campaign.duration"] for p in pts])
    m = np.array([p.values["campaign.roving_mass"] for p in pts])
    for u in ((d - 1.0) / 2.0, (np.log10(m) + 3) / 2):
        assert sorted(np.floor(u * n).astype(int)) == list(range(n))


def test_params_fields_vary_by_dotted_name():
    spec = _spec(
        params={"payload.dummy_mass": 1.5},
        parameters=[{"name": "params.stacks.damping", "values": [0.01, 0.02]}],
    )
    p = spec.platform_params(spec.point(1))
    assert p.payload.dummy_mass == 1.5
    assert p.stacks.damping == 0.02
