"""RovingExperiment: validation, copying and segmentation of one roving experiment."""

import numpy as np
import pytest

from ident.experiment import RovingExperiment, check_campaign


def _exp(n=100, m=2, l0=3, lj=3, **kw):
    rng = np.random.default_rng(0)
    return RovingExperiment(
        rng.standard_normal((n, m)),
        rng.standard_normal((n, l0)),
        rng.standard_normal((n, lj)),
        **kw,
    )


def test_arrays_are_copied_and_read_only():
    u = np.ones((10, 1))
    e = RovingExperiment(u, np.ones((10, 2)), np.ones((10, 1)))
    u[0, 0] = 5.0
    assert e.u[0, 0] == 1.0
    with pytest.raises(ValueError):
        e.u[0, 0] = 2.0


def test_default_names_and_units():
    e = _exp(m=2, l0=3, lj=1)
    assert e.input_names == ("u1", "u2")
    assert e.ref_names == ("ref1", "ref2", "ref3")
    assert e.rov_units == ("",)
    assert (e.n_samples, e.m, e.l0, e.lj) == (100, 2, 3, 1)


def test_output_only_experiment_has_zero_inputs():
    e = RovingExperiment(np.zeros((0, 0)), np.ones((20, 2)), np.ones((20, 1)))
    assert e.u.shape == (20, 0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"u": np.ones((9, 1))}, "u has 9 samples"),
        ({"y_rov": np.ones((9, 1))}, "y_rov has 9 samples"),
        ({"y_ref": np.full((10, 2), np.nan)}, "y_ref contains NaN"),
        ({"y_ref": np.ones((10, 2, 1))}, "y_ref must be an"),
        ({"sample_rate": -1.0}, "sample_rate"),
        ({"ref_names": ("a",)}, "ref_names has 1 names for 2 channels"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match):
    args = {"u": np.ones((10, 1)), "y_ref": np.ones((10, 2)), "y_rov": np.ones((10, 1))}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        RovingExperiment(**args)


def test_segment_keeps_metadata():
    e = _exp(position=5, phase="piezo", sample_rate=500.0)
    s = e.segment(10, 30)
    assert s.n_samples == 20
    assert (s.position, s.phase, s.sample_rate) == (5, "piezo", 500.0)
    np.testing.assert_array_equal(s.y_ref, e.y_ref[10:30])
    with pytest.raises(ValueError, match="segment"):
        e.segment(50, 200)


def test_check_campaign_rejects_mismatched_channel_counts():
    assert check_campaign([_exp(), _exp()]) == (2, 3, 3)
    with pytest.raises(ValueError, match=r"experiments\[1\] has lj=2"):
        check_campaign([_exp(), _exp(lj=2)])
    with pytest.raises(ValueError, match="at least one"):
        check_campaign([])
    with pytest.raises(TypeError, match="expected RovingExperiment"):
        check_campaign([_exp(), "nope"])
