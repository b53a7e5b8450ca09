"""ident.arrays.as_2d: the one check of 2-D data arrays (shape, numbers, finiteness, copy)."""

import numpy as np
import pytest

from ident.arrays import as_2d


def test_two_d_input_comes_back_as_a_float_copy():
    x = np.arange(6).reshape(3, 2)
    out = as_2d(x, "x")
    assert out.dtype == float and out.shape == (3, 2)
    np.testing.assert_array_equal(out, x)
    assert not np.shares_memory(out, x)


def test_one_d_input_becomes_one_column_unless_promotion_is_off():
    assert as_2d([1.0, 2.0, 3.0], "u").shape == (3, 1)
    assert as_2d(np.ones(4), "u", rows=4).shape == (4, 1)
    with pytest.raises(ValueError, match=r"vaf must be an \(outputs, positions\) 2-D array"):
        as_2d(np.ones(3), "vaf", promote=False, axes=("outputs", "positions"))


@pytest.mark.parametrize(
    ("value", "kwargs", "match"),
    [
        (np.ones((2, 2, 1)), {}, r"y_ref must be an \(N, channels\) 2-D array or an \(N,\) 1-D"),
        (np.float64(1.0), {}, r"y_ref must be an \(N, channels\) 2-D array.*got shape \(\)"),
        (np.ones((4, 2)), {"rows": 5}, r"y_ref must have shape \(5, channels\) or \(5,\), got"),
        (np.ones((5, 2, 1)), {"rows": 5}, r"y_ref must have shape \(5, channels\)"),
    ],
)
def test_wrong_dimensions_or_rows_name_the_argument_and_the_shape(value, kwargs, match):
    with pytest.raises(ValueError, match=match):
        as_2d(value, "y_ref", **kwargs)


def test_wrong_column_count():
    assert as_2d(np.ones((4, 3)), "a", columns=3).shape == (4, 3)
    with pytest.raises(
        ValueError, match=r"a must have 3 columns \(channels\), got shape \(4, 2\)"
    ):
        as_2d(np.ones((4, 2)), "a", columns=3)
    with pytest.raises(ValueError, match=r"a must have 3 columns"):
        as_2d(np.ones(4), "a", columns=3)


def test_empty_axes_follow_min_rows_and_min_columns():
    with pytest.raises(ValueError, match=r"y must have at least 1 column \(channels\)"):
        as_2d(np.ones((10, 0)), "y")
    assert as_2d(np.ones((10, 0)), "u", min_columns=0).shape == (10, 0)
    assert as_2d(np.zeros((0, 0)), "u", min_columns=0).shape == (0, 0)
    assert as_2d(np.ones((0, 2)), "y").shape == (0, 2)
    with pytest.raises(ValueError, match=r"vaf must have at least 1 row \(outputs\)"):
        as_2d(np.ones((0, 2)), "vaf", min_rows=1, axes=("outputs", "positions"))
    with pytest.raises(ValueError, match="at least 2 columns"):
        as_2d(np.ones((3, 1)), "y", min_columns=2)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_and_inf_are_refused_with_their_first_position(bad):
    x = np.ones((4, 3))
    x[2, 1] = bad
    x[3, 0] = bad
    with pytest.raises(ValueError, match=r"y contains NaN or inf \(first at row 2, column 1\)"):
        as_2d(x, "y")
    assert np.isnan(as_2d(x, "y", finite=False)[2, 1]) == np.isnan(bad)


def test_complex_values():
    z = np.array([1 + 2j, 3j])
    out = as_2d(z, "open_loop", rows=2, dtype=complex)
    assert out.dtype == complex and out.shape == (2, 1)
    with pytest.raises(ValueError, match="open_loop contains NaN or inf"):
        as_2d([1.0, complex(np.nan, 0)], "open_loop", dtype=complex)
    with pytest.raises(TypeError, match="open_loop must be an array of float numbers"):
        as_2d([1 + 2j, 3j], "open_loop")


@pytest.mark.parametrize(
    ("value", "exc"),
    [
        (["a", "b"], ValueError),
        ("abc", ValueError),
        ([[1.0, 2.0], [3.0]], ValueError),
        ([object(), object()], TypeError),
        ({"a": 1}, TypeError),
    ],
)
def test_non_numeric_input_names_the_argument(value, exc):
    with pytest.raises(exc, match=r"^psd must be an array of float numbers, got"):
        as_2d(value, "psd")


def test_the_callers_array_is_not_changed_nor_aliased():
    x = np.array([[1.0, 2.0], [3.0, 4.0]])
    before = x.copy()
    out = as_2d(x, "x")
    out[0, 0] = 99.0
    np.testing.assert_array_equal(x, before)
    assert x.flags.writeable
    one = np.array([1.0, 2.0])
    as_2d(one, "x")[0, 0] = 5.0
    np.testing.assert_array_equal(one, [1.0, 2.0])


def test_read_only_result():
    x = np.ones((3, 2))
    out = as_2d(x, "u", read_only=True)
    assert not out.flags.writeable and x.flags.writeable
    with pytest.raises(ValueError):
        out[0, 0] = 2.0
    assert as_2d(x, "u").flags.writeable
