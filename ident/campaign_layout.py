"""Where a campaign file keeps what, and checked access to it, for reader and writer alike.

The group paths of an experiment, its ground truth and a true model
(:func:`experiment_path`, :func:`truth_path`, :func:`model_path`); :func:`open_file`, which
turns an unreadable file into a :class:`~ident.campaign_format.DatasetError`;
:class:`SchemaReader`, whose group, dataset and attribute reads name the offending HDF5
path when the schema is violated; :func:`read_meta`, the ``/meta`` group as a
:class:`~ident.campaign_format.CampaignMeta`; and :class:`Widths`, the column counts and
names every experiment of a campaign shares. The reader (:mod:`ident.data`) validates a
file with these, the writer (:mod:`ident.campaign_writer`) reopens a partial file with
them. The schema itself is documented in :mod:`ident.campaign_format`.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ident.campaign_format import FORMAT_NAME, FORMAT_VERSION, CampaignMeta, DatasetError
from ident.rigid_body import MountFrames

__all__ = [
    "SchemaReader",
    "Widths",
    "experiment_path",
    "model_path",
    "open_file",
    "read_meta",
    "truth_path",
]


def experiment_path(phase: str, position: int) -> str:
    """Group of experiment ``(position, phase)``."""
    return f"/experiments/{phase}/pos{position:02d}"


def truth_path(phase: str, position: int) -> str:
    """Group of the ground-truth accelerations of experiment ``(position, phase)``."""
    return f"/truth/experiments/{phase}/pos{position:02d}"


def model_path(position: int) -> str:
    """Group of the true model at roving position ``position``."""
    return f"/truth/models/pos{position:02d}"


def open_file(path: str | os.PathLike[str], mode: str) -> h5py.File:
    """Open a campaign file with :class:`h5py.File`.

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    BlockingIOError
        If another process has the file open for writing (HDF5's file lock): a campaign
        still running, which must not be resumed or read at the same time.
    PermissionError
        If this user may not open the file.
    DatasetError
        If the file is not readable HDF5.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no campaign file at {p}")
    try:
        return h5py.File(p, mode)
    except OSError as exc:
        if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK) or "unable to lock" in str(exc):
            raise BlockingIOError(
                errno.EAGAIN,
                f"{p} is open in another process (a campaign still running?): wait for it "
                "to end or stop it first",
            ) from None
        if exc.errno in (errno.EACCES, errno.EPERM):
            raise PermissionError(exc.errno, f"{p}: permission denied") from None
        raise DatasetError(
            p, "/", f"not a readable HDF5 file ({' '.join(str(exc).split())})"
        ) from None


class SchemaReader:
    """Schema checks on an open file that name the offending path."""

    def __init__(self, f: h5py.File, file: str | os.PathLike[str]) -> None:
        self.f = f
        self.file = file

    def error(self, where: str, what: str) -> DatasetError:
        return DatasetError(self.file, where, what)

    def group(self, path: str) -> h5py.Group:
        obj = self.f.get(path)
        if obj is None:
            raise self.error(path, "required group is missing")
        if not isinstance(obj, h5py.Group):
            raise self.error(path, "expected a group, found a dataset")
        return obj

    def dataset(self, path: str, ndim: int, dtype_kind: str = "f") -> h5py.Dataset:
        obj = self.f.get(path)
        if obj is None:
            raise self.error(path, "required dataset is missing")
        if not isinstance(obj, h5py.Dataset):
            raise self.error(path, "expected a dataset, found a group")
        if obj.ndim != ndim:
            raise self.error(path, f"expected a {ndim}-D array, got shape {obj.shape}")
        allowed = "f" if dtype_kind == "f" else "iu"
        if obj.dtype.kind not in allowed:
            raise self.error(path, f"unexpected dtype {obj.dtype}")
        return obj

    def attr(self, path: str, name: str, kind: type | tuple[type, ...]) -> Any:
        obj = self.f[path]
        if name not in obj.attrs:
            raise self.error(path, f"required attribute {name!r} is missing")
        value = obj.attrs[name]
        if isinstance(value, bytes):
            value = value.decode()
        if kind is str:
            ok = isinstance(value, str)
        elif kind is bool:
            ok = isinstance(value, (bool, np.bool_))
            value = bool(value) if ok else value
        elif kind is int:
            ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
            value = int(value) if ok else value
        elif kind is float:
            ok = isinstance(value, (float, int, np.floating, np.integer)) and not isinstance(
                value, (bool, np.bool_)
            )
            value = float(value) if ok else value
        elif kind is list:
            ok = isinstance(value, np.ndarray) and value.ndim == 1
            if ok:
                value = [v.decode() if isinstance(v, bytes) else v for v in value.tolist()]
        else:  # pragma: no cover - internal misuse
            raise TypeError(kind)
        if not ok:
            raise self.error(path, f"attribute {name!r} has the wrong type ({value!r})")
        return value

    def names(self, path: str, name: str, width: int) -> tuple[str, ...]:
        values = self.attr(path, name, list)
        if len(values) != width or not all(isinstance(v, str) for v in values):
            raise self.error(path, f"attribute {name!r} must list {width} strings, got {values}")
        return tuple(values)


def read_meta(r: SchemaReader) -> CampaignMeta:
    """Read and check ``/`` (format and version) and ``/meta`` (metadata, geometry)."""
    if r.attr("/", "format", str) != FORMAT_NAME:
        raise r.error("/", f"format is {r.f.attrs['format']!r}, expected {FORMAT_NAME!r}")
    version = r.attr("/", "format_version", int)
    if version != FORMAT_VERSION:
        raise r.error("/", f"format_version {version} is not supported (want {FORMAT_VERSION})")
    r.group("/meta")
    geo_pos = r.dataset("/meta/geometry/positions", 1, "i")[()]
    k = geo_pos.shape[0]
    origins = r.dataset("/meta/geometry/origins", 2)[()]
    rotations = r.dataset("/meta/geometry/rotations", 3)[()]
    if origins.shape != (k, 3):
        raise r.error("/meta/geometry/origins", f"expected shape ({k}, 3), got {origins.shape}")
    if rotations.shape != (k, 3, 3):
        raise r.error(
            "/meta/geometry/rotations", f"expected shape ({k}, 3, 3), got {rotations.shape}"
        )
    try:
        geometry = MountFrames(tuple(int(p) for p in geo_pos), origins, rotations)
    except ValueError as exc:
        raise r.error("/meta/geometry", str(exc)) from None
    positions = r.attr("/meta", "positions", list)
    seed = r.attr("/meta", "seed", int) if "seed" in r.f["/meta"].attrs else None
    try:
        return CampaignMeta(
            sample_rate=r.attr("/meta", "sample_rate", float),
            positions=tuple(int(p) for p in positions),
            phases=tuple(r.attr("/meta", "phases", list)),
            geometry=geometry,
            spec=r.attr("/meta", "spec", str),
            parameters=r.attr("/meta", "parameters", str),
            software_version=r.attr("/meta", "software_version", str),
            seed=seed,
            created=r.attr("/meta", "created", str) or None,
            has_truth=r.attr("/meta", "has_truth", bool),
            history=r.attr("/meta", "history", str),
            frame=r.attr("/meta/geometry", "frame", str),
        )
    except (ValueError, TypeError) as exc:
        raise r.error("/meta", str(exc)) from None


@dataclass(frozen=True)
class Widths:
    """Column counts ``m``, ``l0``, ``lj`` and the input and reference names of an experiment."""

    m: int
    l0: int
    lj: int
    input_names: tuple[str, ...]
    ref_names: tuple[str, ...]
