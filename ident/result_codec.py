"""Frozen result dataclasses to ``.npz`` members and JSON metadata, and back.

The identification results that explain a model (the order scan with its stabilisation
diagram, the reference-observability check) are nested frozen dataclasses of arrays,
numbers, strings, tuples and small dicts. A model file keeps them so that a report or a
figure made later (``cvip-sim report``, the stabilisation diagram) needs no campaign:
arrays become top-level ``.npz`` members named ``<prefix>.<field>`` (readable by a plain
``numpy.load``, no pickling), everything else one JSON object with markers for arrays,
tuples and nested dataclasses. Written here rather than with ``pickle`` so that a file
from an untrusted source cannot run code, and rather than with a schema library because
the result types are few, flat and already typed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["decode_result", "encode_result"]

_ARRAY, _TUPLE, _NESTED = "__array__", "__tuple__", "__dataclass__"


def _plain(value: Any, where: str) -> Any:
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, tuple):
        return {_TUPLE: [_plain(v, where) for v in value]}
    if isinstance(value, list):
        return [_plain(v, where) for v in value]
    if isinstance(value, Mapping):
        if not all(isinstance(k, str) for k in value):
            raise TypeError(f"{where}: only dicts with str keys can be stored")
        return {k: _plain(v, where) for k, v in value.items()}
    raise TypeError(f"{where}: a {type(value).__name__} cannot be stored")


def encode_result(obj: Any, prefix: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Split a (nested) frozen dataclass into ``.npz`` arrays and JSON-able metadata.

    Parameters
    ----------
    obj : dataclass instance
        Fields may be ndarrays, nested dataclasses, numbers, strings, None, tuples, lists
        and dicts with str keys of those.
    prefix : str
        Prefix of the array members (``"<prefix>.<field>"``, nested fields dotted).

    Returns
    -------
    arrays : dict of str to ndarray
    meta : dict
        Decoded by :func:`decode_result`.

    Raises
    ------
    TypeError
        ``obj`` is not a dataclass instance, or a field holds a type that cannot be
        stored without pickling.
    """
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        raise TypeError(f"obj must be a dataclass instance, got {type(obj).__name__}")
    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}.{f.name}"
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            sub_arrays, sub_meta = encode_result(value, key)
            arrays.update(sub_arrays)
            meta[f.name] = {_NESTED: sub_meta}
        elif isinstance(value, np.ndarray):
            if value.dtype == object:
                raise TypeError(f"{key}: object arrays cannot be stored without pickling")
            arrays[key] = value
            meta[f.name] = {_ARRAY: key}
        else:
            meta[f.name] = _plain(value, key)
    return arrays, meta


def _value(meta: Any, arrays: Mapping[str, np.ndarray]) -> Any:
    if isinstance(meta, list):
        return [_value(v, arrays) for v in meta]
    if not isinstance(meta, dict):
        return meta
    if set(meta) == {_ARRAY}:
        key = meta[_ARRAY]
        if key not in arrays:
            raise ValueError(f"array member {key!r} is missing")
        return np.asarray(arrays[key])
    if set(meta) == {_TUPLE}:
        return tuple(_value(v, arrays) for v in meta[_TUPLE])
    return {k: _value(v, arrays) for k, v in meta.items()}


def decode_result(
    cls: type,
    meta: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    nested: Mapping[str, type] | None = None,
) -> Any:
    """Rebuild a dataclass written by :func:`encode_result`.

    Parameters
    ----------
    cls : type
        The dataclass to build.
    meta : mapping
        The metadata :func:`encode_result` returned.
    arrays : mapping of str to ndarray
        The array members (a superset is fine).
    nested : mapping of str to type, optional
        The class of every nested dataclass field, by field name (at any depth).

    Raises
    ------
    ValueError
        A field or array member is missing, a nested field's class is not given, or the
        class refuses the values (its own validation).
    """
    nested = dict(nested or {})
    if not isinstance(meta, Mapping):
        raise ValueError(f"metadata of {cls.__name__} must be an object, got {meta!r}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in meta:
            raise ValueError(f"{cls.__name__}.{f.name} is missing")
        m = meta[f.name]
        if isinstance(m, dict) and set(m) == {_NESTED}:
            if f.name not in nested:
                raise ValueError(f"no class given for the nested field {f.name!r}")
            kwargs[f.name] = decode_result(nested[f.name], m[_NESTED], arrays, nested)
        else:
            kwargs[f.name] = _value(m, arrays)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{cls.__name__} refuses the stored values: {exc}") from exc
