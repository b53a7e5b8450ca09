"""``.ci/floors.txt`` pins exactly the floors that ``pyproject.toml`` declares.

CI installs the floors file into a second venv and runs the fast tests there; a floor
raised or lowered in one file and not the other would test versions nobody declared.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _declared() -> dict[str, str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    floors = {}
    for req in [*project["dependencies"], *project["optional-dependencies"]["test"]]:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)>=([0-9][0-9.]*)", req)
        assert m, f"dependency {req!r} of pyproject.toml is not of the form name>=floor"
        floors[m[1].lower()] = m[2]
    return floors


def _pinned() -> dict[str, str]:
    pins = {}
    for line in (ROOT / ".ci" / "floors.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[name.lower()] = version
    return pins


def _release(version: str) -> tuple[int, ...]:
    parts = [int(p) for p in version.split(".")]
    return tuple(parts + [0] * (3 - len(parts)))


def test_every_declared_floor_is_pinned_at_that_version():
    declared, pinned = _declared(), _pinned()
    assert sorted(pinned) == sorted(declared)
    for name, floor in declared.items():
        assert _release(pinned[name]) == _release(floor), name
