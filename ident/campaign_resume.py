"""Reopening an interrupted campaign file: what differs, what a crash damaged, and salvage.

:class:`~ident.campaign_writer.CampaignWriter` resumes ``<path>.partial`` only when its
metadata equal the run asked for (:func:`meta_differences`; :func:`describe_differences`
says in one line what changed: a parameter, the geometry, the software version, ...), so
two parameter sets never mix in one file.

A process killed, or a disk that filled up, while HDF5 was writing can leave the group
being written with a link to an object that was never stored (h5py then raises
``KeyError: Unable to synchronously open object``, and HDF5 cannot even delete the link).
The experiments finished before are intact: each was flushed and marked ``complete``
before the next began. :func:`damaged_groups` finds such links; :func:`salvage` copies
every intact, complete experiment, truth and model into a fresh file and puts it in place
of the damaged one, so nothing finished is lost and the half-written group is rewritten.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ident.campaign_format import CampaignMeta
from ident.campaign_layout import experiment_path, model_path, truth_path

__all__ = [
    "CampaignWriteError",
    "damaged_groups",
    "describe_differences",
    "fsync_path",
    "meta_differences",
    "salvage",
    "space_shortfall",
]

# Room asked for on top of an experiment's raw size before writing it: HDF5 metadata, and
# a margin so the disk is not filled to the last block (compression only shrinks data).
_SPACE_MARGIN = 1.1
_SPACE_EXTRA = 4 << 20


class CampaignWriteError(OSError):
    """A campaign could not be written; what was finished before is kept.

    Attributes
    ----------
    partial : pathlib.Path
        The partial file holding every experiment finished so far.
    hdf5_intact : bool
        False when the error came from inside HDF5 and its state can no longer be trusted:
        the process should end without closing the file (a resume repairs it).
    """

    def __init__(self, message: str, partial: Path, *, code: int | None, hdf5_intact: bool):
        super().__init__(message)
        self.errno = code
        self.partial = partial
        self.hdf5_intact = hdf5_intact


def _file_size_limit() -> int | None:
    if sys.platform == "win32":
        return None
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    return None if soft == resource.RLIM_INFINITY else soft


def space_shortfall(file: str | os.PathLike[str], nbytes: int) -> tuple[str, int] | None:
    """Why ``nbytes`` more raw data cannot go into ``file``, or ``None`` if they can.

    Checks the free space of the file's disk (as this user may use it) and the process's
    file-size limit, with a margin for HDF5's metadata. Returns ``(reason, errno)``.
    """
    file = Path(file)
    need = int(nbytes * _SPACE_MARGIN) + _SPACE_EXTRA
    free = shutil.disk_usage(file.parent).free
    if free < need:
        return (
            f"the disk holding {file.parent} has {free / 1e6:.1f} MB free, about "
            f"{need / 1e6:.1f} MB are needed",
            errno.ENOSPC,
        )
    limit = _file_size_limit()
    size = file.stat().st_size if file.exists() else 0
    if limit is not None and size + need > limit:
        return (
            f"{file} would exceed the file-size limit of {limit / 1e6:.1f} MB (ulimit -f)",
            errno.EFBIG,
        )
    return None


def fsync_path(path: Path) -> None:
    """fsync a file, then its directory (a rename is durable only once that is synced)."""
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


_COMPARED = (
    "sample_rate",
    "positions",
    "phases",
    "spec",
    "parameters",
    "software_version",
    "seed",
    "has_truth",
    "history",
    "frame",
)
_JSON_FIELDS = ("spec", "parameters", "history")
_SHOWN = 3  # differing leaves named per field; the rest are counted


def meta_differences(a: CampaignMeta, b: CampaignMeta) -> list[str]:
    """Names of the :class:`~ident.campaign_format.CampaignMeta` fields that differ.

    ``created`` counts only when both are set (a resumed run keeps the file's stamp).
    """
    diffs = [name for name in _COMPARED if getattr(a, name) != getattr(b, name)]
    ga, gb = a.geometry, b.geometry
    if (
        ga.positions != gb.positions
        or not np.array_equal(ga.origins, gb.origins)
        or not np.array_equal(ga.rotations, gb.rotations)
    ):
        diffs.append("geometry")
    if a.created is not None and b.created is not None and a.created != b.created:
        diffs.append("created")
    return diffs


def _leaves(value: Any, prefix: str = "") -> dict[str, Any]:
    # Flatten JSON into {"platform.payload.mass": 12.5, ...} so a change is named by path.
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for key, sub in value.items():
            out.update(_leaves(sub, f"{prefix}.{key}" if prefix else str(key)))
        return out
    if isinstance(value, list) and value and all(isinstance(v, (dict, list)) for v in value):
        out = {}
        for k, sub in enumerate(value):
            out.update(_leaves(sub, f"{prefix}[{k}]"))
        return out
    return {prefix or "(value)": value}


_ABSENT = object()


def _short(value: Any, width: int = 40) -> str:
    text = "absent" if value is _ABSENT else repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def describe_differences(stored: CampaignMeta, wanted: CampaignMeta, names: list[str]) -> str:
    """One line naming, for each field in ``names``, what the file has and what is asked.

    JSON fields (``spec``, ``parameters``, ``history``) are compared leaf by leaf and the
    differing leaves are named by their path (``platform.payload.mass: 12.5 -> 13.0``).
    """
    parts = []
    for name in names:
        if name in _JSON_FIELDS:
            a = _leaves(json.loads(getattr(stored, name)))
            b = _leaves(json.loads(getattr(wanted, name)))
            keys = sorted(k for k in a.keys() | b.keys() if a.get(k, _ABSENT) != b.get(k, _ABSENT))
            shown = ", ".join(
                f"{k}: {_short(a.get(k, _ABSENT))} -> {_short(b.get(k, _ABSENT))}"
                for k in keys[:_SHOWN]
            )
            more = f" and {len(keys) - _SHOWN} more" if len(keys) > _SHOWN else ""
            parts.append(f"{name} {shown}{more}")
        elif name == "geometry":
            ga, gb = stored.geometry, wanted.geometry
            if ga.positions != gb.positions:
                parts.append(f"geometry mount positions {ga.positions} -> {gb.positions}")
            else:
                d_o = float(np.max(np.abs(np.asarray(ga.origins) - np.asarray(gb.origins))))
                d_r = float(np.max(np.abs(np.asarray(ga.rotations) - np.asarray(gb.rotations))))
                parts.append(f"geometry mount origins by up to {d_o:.3g} m, rotations {d_r:.3g}")
        else:
            parts.append(
                f"{name} {_short(getattr(stored, name))} -> {_short(getattr(wanted, name))}"
            )
    return "; ".join(parts)


def _intact(f: h5py.File, path: str, *, read: bool, complete: bool) -> bool:
    """Whether the group at ``path`` and everything in it opens (and reads, if ``read``)."""
    try:
        g = f[path]
        if complete and not bool(g.attrs.get("complete", False)):
            return False
        dict(g.attrs)
        for name in g:
            obj = g[name]
            dict(obj.attrs)
            if read and isinstance(obj, h5py.Dataset):
                obj[()]  # every chunk decompresses
    except (KeyError, OSError, RuntimeError, ValueError):
        return False
    return True


def _planned_paths(meta: CampaignMeta) -> list[str]:
    paths = []
    for phase in meta.phases:
        for position in meta.positions:
            paths.append(experiment_path(phase, position))
            if meta.has_truth:
                paths.append(truth_path(phase, position))
    if meta.has_truth:
        paths += [model_path(p) for p in meta.positions]
    return paths


def _linked(f: h5py.File, path: str) -> bool:
    parent, _, name = path.rpartition("/")
    try:
        return parent in f and name in f[parent]
    except (KeyError, OSError, RuntimeError, ValueError):
        return True  # the parent itself does not open


def damaged_groups(f: h5py.File, meta: CampaignMeta) -> list[str]:
    """Planned groups whose link exists but whose object (or a member) does not open.

    Only metadata are read, so the check is cheap enough for every resume.
    """
    return [
        path
        for path in _planned_paths(meta)
        if _linked(f, path) and not _intact(f, path, read=False, complete=False)
    ]


def salvage(partial: str | os.PathLike[str], meta: CampaignMeta) -> tuple[int, list[str]]:
    """Rebuild a damaged partial campaign file from its intact, complete groups.

    Every experiment whose group (and truth group, with truth) is complete and reads in
    full, and every such true model, is copied into a fresh file beside ``partial``,
    which then replaces it (:func:`os.replace`, after an fsync).

    Parameters
    ----------
    partial : path-like
        The damaged ``<path>.partial`` file; its ``/meta`` must be readable.
    meta : CampaignMeta
        Its metadata (as read from it).

    Returns
    -------
    (int, list of str)
        The number of experiments kept, and the groups present but not kept (damaged or
        incomplete; they are rewritten like any missing experiment).
    """
    partial = Path(partial)
    tmp = partial.with_name(partial.name + ".salvage")
    kept, dropped = 0, []
    try:
        with h5py.File(partial, "r") as old, h5py.File(tmp, "w") as new:
            for key, value in old.attrs.items():
                new.attrs[key] = value
            new.attrs["complete"] = False
            old.copy(old["meta"], new, "meta")
            new.create_group("experiments")
            if meta.has_truth:
                new.create_group("truth/experiments")
                new.create_group("truth/models")

            def copy(path: str) -> None:
                parent, _, name = path.rpartition("/")
                old.copy(old[path], new.require_group(parent), name)

            for phase in meta.phases:
                for position in meta.positions:
                    e, t = experiment_path(phase, position), truth_path(phase, position)
                    if _intact(old, e, read=True, complete=True) and (
                        not meta.has_truth or _intact(old, t, read=True, complete=False)
                    ):
                        copy(e)
                        if meta.has_truth:
                            copy(t)
                        kept += 1
                    elif _linked(old, e) or _linked(old, t):
                        dropped.append(e)
            if meta.has_truth:
                for position in meta.positions:
                    m = model_path(position)
                    if _intact(old, m, read=True, complete=True):
                        copy(m)
                    elif _linked(old, m):
                        dropped.append(m)
            new.flush()
            os.fsync(new.id.get_vfd_handle())
        os.replace(tmp, partial)
    finally:
        tmp.unlink(missing_ok=True)
    return kept, dropped
