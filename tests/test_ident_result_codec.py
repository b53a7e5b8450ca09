"""Frozen result dataclasses to npz members and JSON, and back (ident.result_codec)."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from ident.result_codec import decode_result, encode_result


@dataclass(frozen=True)
class Inner:
    values: np.ndarray
    label: str


@dataclass(frozen=True)
class Outer:
    orders: np.ndarray
    choice: int | None
    names: tuple[str, ...]
    choices: dict
    inner: Inner | None


def test_a_nested_result_round_trips_through_json_and_arrays():
    obj = Outer(
        orders=np.arange(4),
        choice=None,
        names=("a", "b"),
        choices={"vaf": 3, "bic": None},
        inner=Inner(values=np.array([[1.0, np.nan]]), label="x"),
    )
    arrays, meta = encode_result(obj, "scan")
    assert set(arrays) == {"scan.orders", "scan.inner.values"}
    back = decode_result(Outer, json.loads(json.dumps(meta)), arrays, {"inner": Inner})
    np.testing.assert_array_equal(back.orders, obj.orders)
    np.testing.assert_array_equal(back.inner.values, obj.inner.values)
    assert (back.choice, back.names, back.choices, back.inner.label) == (
        None,
        ("a", "b"),
        {"vaf": 3, "bic": None},
        "x",
    )


def test_what_needs_pickling_is_refused_with_the_field_name():
    obj = Outer(np.array([object()]), 1, (), {}, None)
    with pytest.raises(TypeError, match=r"scan\.orders"):
        encode_result(obj, "scan")
    with pytest.raises(TypeError, match=r"scan\.choices"):
        encode_result(Outer(np.arange(2), 1, (), {1: 2}, None), "scan")
    with pytest.raises(TypeError, match="dataclass instance"):
        encode_result(Outer, "scan")


def test_missing_fields_and_unknown_nested_classes_are_refused():
    obj = Outer(np.arange(2), 1, (), {}, Inner(np.zeros(1), "y"))
    arrays, meta = encode_result(obj, "s")
    with pytest.raises(ValueError, match="nested field 'inner'"):
        decode_result(Outer, meta, arrays)
    del meta["names"]
    with pytest.raises(ValueError, match=r"Outer\.names is missing"):
        decode_result(Outer, meta, arrays, {"inner": Inner})
