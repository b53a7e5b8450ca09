"""Spec files: a mapping written as TOML or JSON (chosen by the suffix), and read back.

The campaign spec (:mod:`cvip_sim.experiments.spec`) and the sweep spec
(:mod:`cvip_sim.sweep.spec`) are both plain mappings on disk; this is the one reader and
writer, so both accept the same files and report a broken one the same way.
"""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ident.atomic import atomic_target

__all__ = ["read_spec_file", "write_spec_file"]


def write_spec_file(path: str | os.PathLike[str], data: Mapping[str, Any]) -> Path:
    """Write ``data`` as TOML (``.toml``) or JSON (``.json``), atomically.

    Raises
    ------
    ValueError
        Another suffix.
    """
    path = Path(path)
    if path.suffix == ".toml":
        import tomli_w

        text = tomli_w.dumps(dict(data))
    elif path.suffix == ".json":
        text = json.dumps(dict(data), indent=2) + "\n"
    else:
        raise ValueError(f"path must end in .toml or .json, got {path.name!r}")
    with atomic_target(path) as tmp:
        tmp.write_text(text)
    return path


def read_spec_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a TOML or JSON file (by suffix) into a dict.

    Raises
    ------
    ValueError
        Another suffix, or a file that does not parse (the parser's message is kept).
    FileNotFoundError
        No such file.
    """
    path = Path(path)
    try:
        if path.suffix == ".toml":
            return tomllib.loads(path.read_text())
        if path.suffix == ".json":
            return json.loads(path.read_text())
        raise ValueError(f"spec file must end in .toml or .json, got {path.name!r}")
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"spec file {path} is not valid {path.suffix[1:]}: {exc}") from exc
