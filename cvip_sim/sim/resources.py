"""Locate the files shipped with the package (the MJCF in ``assets/``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def assets_dir() -> Path:
    """Return the directory that holds the MJCF assets.

    In a wheel the top-level ``assets/`` folder is installed as ``cvip_sim/assets``
    (see ``force-include`` in ``pyproject.toml``). In a source checkout or an editable
    install that folder does not exist inside the package, so the repository's
    ``assets/`` next to ``cvip_sim/`` is used instead.
    """
    packaged = Path(str(resources.files("cvip_sim") / "assets"))
    if packaged.is_dir():
        return packaged
    checkout = Path(__file__).resolve().parents[2] / "assets"
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(
        f"cvip_sim assets not found: looked in {packaged} and {checkout}; "
        "reinstall the package (pip install .)"
    )


def asset_path(name: str) -> Path:
    """Return the path of the asset file ``name`` (for example ``"cvip2.xml"``)."""
    path = assets_dir() / name
    if not path.is_file():
        known = sorted(p.name for p in assets_dir().iterdir())
        raise FileNotFoundError(f"asset {name!r} not found; known assets: {known}")
    return path
