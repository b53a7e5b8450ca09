"""Plain-data form of the frozen parameter dataclasses, for files and reproduction.

A run is reproducible from its recorded parameters only if every dataclass that configured
it (``PlatformParams``, ``SignalChainConfig``, ``CampaignSpec``...) can be written to JSON
and read back to an equal object. These two functions do that for nested frozen
dataclasses of numbers, strings, bools, ``None`` and tuples, checking field names on the
way back so that a misspelt or foreign key is an error, not a silently ignored value.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def to_plain(obj: Any) -> Any:
    """Return ``obj`` as JSON-ready data (dataclasses become dicts, tuples lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if hasattr(obj, "item") and getattr(obj, "shape", None) == ():
        return obj.item()  # numpy scalar
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    raise TypeError(f"cannot record a value of type {type(obj).__name__}: {obj!r}")


def from_plain(cls: type[T], data: Any, *, where: str = "") -> T:
    """Rebuild a dataclass ``cls`` from :func:`to_plain` output.

    Raises
    ------
    ValueError
        Unknown or missing keys (named with their path, e.g. ``stacks.stiffness``).
    """
    where = where or cls.__name__
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; known: {sorted(known)}")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(hints.get(name, Any), value, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def _convert(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return from_plain(hint, value, where=where)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        for arg in args:
            if dataclasses.is_dataclass(arg) and isinstance(value, dict):
                return from_plain(arg, value, where=where)
        return value
    if origin is tuple and isinstance(value, list):
        args = typing.get_args(hint)
        inner = args[0] if args else Any
        return tuple(_convert(inner, v, f"{where}[{i}]") for i, v in enumerate(value))
    if isinstance(value, list):
        return tuple(value)
    return value
