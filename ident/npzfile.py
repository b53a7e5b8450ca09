"""The ``.npz`` plumbing the model files of ``ident`` share.

An atomic writer (through :func:`ident.atomic.atomic_target`, so a failed write never
leaves a half-written file nor touches the old one), a reader that names what it could
not read, and the shape check of a state-space quadruple ``(A, B, C, D)``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ident.atomic import atomic_target

__all__ = ["Matrices", "check_abcd", "npz_path", "read_npz", "write_npz_atomic"]

Matrices = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def npz_path(path: str | os.PathLike[str]) -> Path:
    """``path`` with ``.npz`` appended unless it already ends so (as ``numpy.savez`` does)."""
    path = Path(path)
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


def write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``arrays`` to ``path`` with ``numpy.savez``, atomically; returns ``path``."""
    with atomic_target(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)
    return path


def read_npz(path: str | os.PathLike[str], kind: str) -> dict[str, np.ndarray]:
    """Every member of the ``.npz`` file at ``path`` (no pickled objects).

    Raises
    ------
    FileNotFoundError
        No file at ``path``, named as a ``kind`` file.
    ValueError
        The file is not a readable archive (not a zip, truncated, pickled members).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{kind} file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except Exception as exc:  # BadZipFile, pickled-data ValueError, truncated members ...
        raise ValueError(f"{path} is not a readable {kind} file: {exc}") from exc


def check_abcd(a: object, b: object, c: object, d: object) -> Matrices:
    """``(A, B, C, D)`` as 2-D float arrays whose shapes fit together.

    Raises
    ------
    ValueError
        ``A`` not square, or ``B``, ``C``, ``D`` not ``n x m``, ``p x n``, ``p x m``.
    """
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (a, b, c, d))
    n = a.shape[0]
    if (
        a.shape != (n, n)
        or b.shape[0] != n
        or c.shape[1] != n
        or d.shape
        != (
            c.shape[0],
            b.shape[1],
        )
    ):
        raise ValueError(
            f"inconsistent state-space shapes A{a.shape} B{b.shape} C{c.shape} D{d.shape}"
        )
    return a, b, c, d
