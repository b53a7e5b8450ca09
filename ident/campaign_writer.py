"""Writing a roving-campaign dataset: :class:`CampaignWriter` and :func:`write_campaign`.

:class:`CampaignWriter` writes a campaign experiment by experiment (the simulator's
campaign runner, :mod:`cvip_sim.experiments.campaign`) and resumes an interrupted one;
:func:`write_campaign` writes a whole campaign in one go (e.g. preprocessed data). Both
write the schema of :mod:`ident.campaign_format`, ground truth in
:data:`~ident.rigid_body.DOF_NAMES` column order; :func:`ident.data.load_campaign` reads it.

Atomicity
---------
A campaign is written under ``<path>.partial`` in the target directory. Each experiment
group is marked ``complete`` only after its datasets are written and the file is flushed,
so a resumed writer skips finished experiments and rewrites a half-written one.
:meth:`CampaignWriter.finalize` checks that every planned experiment (and, with truth,
every model) is there, sets the root ``complete`` attribute, flushes and fsyncs, and then
renames the file to ``<path>`` with :func:`os.replace`. A file without ``complete = True``
never loads; a partial file is never found under the final name.

Faults
------
Each finished experiment is flushed and fsynced before the writer returns, so a crash, a
kill or a full disk later never loses it. HDF5 itself cannot survive a failed write (with
HDF5 2.0 / h5py 3.16 a write that hits a full disk ends in a segmentation fault), so the
writer checks the free space (and the file-size limit) before each write and raises
:class:`CampaignWriteError` while HDF5 is still intact. Any other error while writing also
becomes a :class:`CampaignWriteError`, after the half-written group is removed. A resume
refuses metadata that differ from the file's and names what differs; a file a crash left
with a half-written group is repaired from its intact groups
(:mod:`ident.campaign_resume`).
"""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ident.campaign_format import (
    COMPRESSIONS,
    FORMAT_NAME,
    FORMAT_VERSION,
    PARTIAL_SUFFIX,
    CampaignMeta,
    DatasetError,
    ExperimentTruth,
    TrueModel,
)
from ident.campaign_layout import (
    SchemaReader,
    Widths,
    experiment_path,
    model_path,
    open_file,
    read_meta,
    truth_path,
)
from ident.campaign_resume import (
    CampaignWriteError,
    damaged_groups,
    describe_differences,
    fsync_path,
    meta_differences,
    salvage,
    space_shortfall,
)
from ident.experiment import RovingExperiment
from ident.rigid_body import DOF_NAMES, DOF_UNITS

__all__ = ["CampaignWriteError", "CampaignWriter", "write_campaign"]

_CHUNK_ROWS = 16384


def _str_array(values: Sequence[str]) -> np.ndarray:
    return np.array(list(values), dtype=h5py.string_dtype())


def _write_array(
    group: h5py.Group,
    name: str,
    data: np.ndarray,
    compression: str,
    names: Sequence[str] | None = None,
    units: Sequence[str] | None = None,
) -> None:
    if data.size == 0 or data.ndim == 0:
        ds = group.create_dataset(name, data=data)
    else:
        chunks = (min(data.shape[0], _CHUNK_ROWS), *data.shape[1:])
        opts: dict[str, Any] = {"compression": compression}
        if compression == "gzip":
            opts.update(compression_opts=4, shuffle=True)
        ds = group.create_dataset(name, data=data, chunks=chunks, **opts)
    if names is not None:
        ds.attrs["names"] = _str_array(names)
    if units is not None:
        ds.attrs["units"] = _str_array(units)


def _write_meta(f: h5py.File, meta: CampaignMeta, compression: str) -> None:
    f.attrs["format"] = FORMAT_NAME
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["complete"] = False
    g = f.create_group("meta")
    g.attrs["sample_rate"] = meta.sample_rate
    g.attrs["positions"] = np.array(meta.positions, dtype=np.int64)
    g.attrs["phases"] = _str_array(meta.phases)
    g.attrs["spec"] = meta.spec
    g.attrs["parameters"] = meta.parameters
    g.attrs["software_version"] = meta.software_version
    if meta.seed is not None:
        g.attrs["seed"] = np.int64(meta.seed)
    g.attrs["created"] = meta.created or ""
    g.attrs["has_truth"] = meta.has_truth
    g.attrs["history"] = meta.history
    geo = g.create_group("geometry")
    geo.attrs["frame"] = meta.frame
    geo.create_dataset("positions", data=np.array(meta.geometry.positions, dtype=np.int64))
    _write_array(geo, "origins", np.asarray(meta.geometry.origins), compression)
    _write_array(geo, "rotations", np.asarray(meta.geometry.rotations), compression)
    f.create_group("experiments")
    if meta.has_truth:
        f.create_group("truth/experiments")
        f.create_group("truth/models")


class CampaignWriter:
    """Write a campaign experiment by experiment; resume an interrupted one.

    Parameters
    ----------
    path : path-like
        Final file name. Data goes to ``path + ".partial"`` until :meth:`finalize`.
    meta : CampaignMeta
        Campaign metadata. When a partial file exists it is reopened and its metadata must
        equal ``meta`` (apart from ``created``, which the file keeps).
    compression : {"gzip", "lzf"}
        Dataset compression.
    overwrite : bool
        Allow :meth:`finalize` to replace an existing complete file at ``path``.

    Raises
    ------
    FileExistsError
        If ``path`` exists and ``overwrite`` is False.
    DatasetError
        If the partial file is unreadable or its metadata differs from ``meta`` (the
        message names the differing fields and values). A partial file with groups a
        crash left damaged is repaired instead (:attr:`repaired`).
    BlockingIOError
        If another process is writing the partial file.

    Examples
    --------
    >>> with CampaignWriter("out.h5", meta) as w:           # doctest: +SKIP
    ...     for pos in meta.positions:
    ...         for phase in meta.phases:
    ...             if not w.has(pos, phase):
    ...                 w.write_experiment(run(pos, phase), start_time=0.0)
    ...     w.finalize()
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        meta: CampaignMeta,
        *,
        compression: str = "gzip",
        overwrite: bool = False,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        if not isinstance(meta, CampaignMeta):
            raise TypeError(f"meta must be a CampaignMeta, got {type(meta).__name__}")
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.compression = compression
        self.overwrite = overwrite
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path} exists (pass overwrite=True to replace it)")
        self._finalized = False
        #: Planned groups a crash had left damaged and :meth:`__init__` dropped (rewritten
        #: like any missing experiment).
        self.repaired: tuple[str, ...] = ()
        self._intact = True
        #: Whether an existing partial file was reopened.
        self.resumed = self.partial_path.exists()
        if self.resumed:
            self._file, self.meta = self._reopen(meta)
        else:
            created = meta.created or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
            self.meta = CampaignMeta(**{**_meta_fields(meta), "created": created})
            self._file = h5py.File(self.partial_path, "w-")
            try:
                _write_meta(self._file, self.meta, compression)
                self._file.flush()
            except BaseException:
                self._file.close()
                os.remove(self.partial_path)
                raise

    def _reopen(self, meta: CampaignMeta) -> tuple[h5py.File, CampaignMeta]:
        """Open the partial file for a resume: same metadata, damaged groups repaired."""
        where = self.partial_path
        try:
            f = open_file(where, "r+")
        except DatasetError as exc:
            raise DatasetError(
                where, "/", f"cannot resume ({exc}); delete the partial file to start over"
            ) from None
        try:
            try:
                stored = read_meta(SchemaReader(f, where))
            except (DatasetError, KeyError, OSError, RuntimeError) as exc:  # a damaged /meta
                raise DatasetError(
                    where,
                    "/meta",
                    f"cannot resume ({' '.join(str(exc).split())}); delete the partial file "
                    "to start over",
                ) from None
            diffs = meta_differences(stored, meta)
            if diffs:
                raise DatasetError(
                    where,
                    "/meta",
                    f"cannot resume: {', '.join(diffs)} differ from the requested meta "
                    f"({describe_differences(stored, meta, diffs)}); resume with the "
                    "settings it was started with, or delete the partial file to start over",
                )
            damaged = damaged_groups(f, stored)
        except BaseException:
            f.close()
            raise
        if damaged:
            f.close()
            _, dropped = salvage(where, stored)
            self.repaired = tuple(dropped)
            f = open_file(where, "r+")
        return f, stored

    # context manager -------------------------------------------------------------------
    def __enter__(self) -> CampaignWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file; a campaign not finalized stays at :attr:`partial_path`.

        After a :class:`CampaignWriteError` from inside HDF5 the file is left alone: closing
        it would make HDF5 write its broken state (a resume repairs the file instead).
        """
        if self._intact and self._file.id.valid:
            self._file.close()

    def _require_open(self) -> h5py.File:
        if self._finalized or not self._intact or not self._file.id.valid:
            raise ValueError(f"writer for {self.path} is closed")
        return self._file

    # queries ----------------------------------------------------------------------------
    def has(self, position: int, phase: str) -> bool:
        """Whether experiment ``(position, phase)`` is stored and complete."""
        f = self._require_open()
        path = experiment_path(phase, position)
        return path in f and bool(f[path].attrs.get("complete", False))

    def has_model(self, position: int) -> bool:
        """Whether the true model for ``position`` is stored and complete."""
        f = self._require_open()
        path = model_path(position)
        return path in f and bool(f[path].attrs.get("complete", False))

    def completed(self) -> list[tuple[int, str]]:
        """The complete experiments as ``(position, phase)``, in meta order."""
        return [(p, ph) for ph in self.meta.phases for p in self.meta.positions if self.has(p, ph)]

    def _widths(self) -> Widths | None:
        for p, ph in self.completed():
            g = self._file[experiment_path(ph, p)]
            names = {
                k: tuple(v.decode() if isinstance(v, bytes) else v for v in g[k].attrs["names"])
                for k in ("u", "y_ref")
            }
            return Widths(
                g["u"].shape[1], g["y_ref"].shape[1], g["y_rov"].shape[1],
                names["u"], names["y_ref"],
            )  # fmt: skip
        return None

    # writing ----------------------------------------------------------------------------
    def write_experiment(
        self,
        experiment: RovingExperiment,
        *,
        start_time: float = 0.0,
        truth: ExperimentTruth | None = None,
    ) -> None:
        """Store one experiment, then mark it complete and flush.

        Parameters
        ----------
        experiment : RovingExperiment
            Its ``position``/``phase`` must be planned in ``meta`` and its sample rate equal
            ``meta.sample_rate``.
        start_time : float
            Time of the first sample since the start of the campaign, s.
        truth : ExperimentTruth or None
            Required iff ``meta.has_truth``; N rows like the experiment.

        Raises
        ------
        ValueError
            If the experiment is already complete, not planned, inconsistent with the
            experiments already written, or the truth is missing/unexpected/mis-shaped.
        CampaignWriteError
            If the disk (or the file-size limit) has no room for it, checked before
            writing, or the write fails; the half-written group is removed and every
            experiment stored before is kept.
        """
        f = self._require_open()
        if not isinstance(experiment, RovingExperiment):
            raise TypeError(f"experiment must be a RovingExperiment, got {type(experiment)}")
        e = experiment
        if e.position not in self.meta.positions:
            raise ValueError(f"position {e.position} is not planned ({self.meta.positions})")
        if e.phase not in self.meta.phases:
            raise ValueError(f"phase {e.phase!r} is not planned ({self.meta.phases})")
        if e.sample_rate != self.meta.sample_rate:
            raise ValueError(
                f"experiment sample_rate {e.sample_rate} differs from the campaign's "
                f"{self.meta.sample_rate}"
            )
        if not np.isfinite(start_time):
            raise ValueError(f"start_time must be finite, got {start_time}")
        if self.has(e.position, e.phase):
            raise ValueError(f"experiment position {e.position}, phase {e.phase!r} is complete")
        widths = self._widths()
        if widths is not None:
            for what, have, want in (
                ("m", e.m, widths.m),
                ("l0", e.l0, widths.l0),
                ("lj", e.lj, widths.lj),
                ("input_names", e.input_names, widths.input_names),
                ("ref_names", e.ref_names, widths.ref_names),
            ):
                if have != want:
                    raise ValueError(f"{what} is {have}, but the stored experiments have {want}")
        if self.meta.has_truth:
            if not isinstance(truth, ExperimentTruth):
                raise ValueError("meta.has_truth is True: pass truth=ExperimentTruth(...)")
            if truth.poi.shape[0] != e.n_samples:
                raise ValueError(
                    f"truth has {truth.poi.shape[0]} samples, the experiment {e.n_samples}"
                )
        elif truth is not None:
            raise ValueError("meta.has_truth is False: the campaign stores no truth")

        path = experiment_path(e.phase, e.position)
        tpath = truth_path(e.phase, e.position)
        arrays = [e.u, e.y_ref, e.y_rov]
        if truth is not None:
            arrays += [truth.pedestal_bottom, truth.poi]
        what = f"experiment position {e.position}, phase {e.phase!r}"
        self._reserve(sum(np.asarray(a).nbytes for a in arrays), what)
        try:
            self._write_experiment(f, e, path, tpath, start_time, truth)
        except Exception as exc:
            raise self._failed(what, exc, (path, tpath)) from exc

    def _write_experiment(self, f, e, path, tpath, start_time, truth) -> None:
        for stale in (path, tpath):  # a half-written group from an interrupted run
            if stale in f:
                del f[stale]
        g = f.create_group(path)
        g.attrs["position"] = np.int64(e.position)
        g.attrs["phase"] = e.phase
        g.attrs["start_time"] = float(start_time)
        g.attrs["sample_rate"] = e.sample_rate
        g.attrs["complete"] = False
        c = self.compression
        _write_array(g, "u", np.asarray(e.u), c, e.input_names, e.input_units)
        _write_array(g, "y_ref", np.asarray(e.y_ref), c, e.ref_names, e.ref_units)
        _write_array(g, "y_rov", np.asarray(e.y_rov), c, e.rov_names, e.rov_units)
        if truth is not None:
            tg = f.create_group(tpath)
            for name in ("pedestal_bottom", "poi"):
                _write_array(tg, name, np.asarray(getattr(truth, name)), c, DOF_NAMES, DOF_UNITS)
        f.flush()
        g.attrs["complete"] = True
        self._sync(f)

    def _sync(self, f: h5py.File) -> None:
        # flush hands the data to the OS (enough if this process dies); fsync puts them on
        # disk (enough if the machine does).
        f.flush()
        os.fsync(f.id.get_vfd_handle())

    def _reserve(self, nbytes: int, what: str) -> None:
        """Refuse, before HDF5 starts, a write the disk or the file-size limit cannot take."""
        short = space_shortfall(self.partial_path, nbytes)
        if short is not None:
            raise self._error(f"cannot store {what}: {short[0]}", short[1])

    def _error(self, text: str, code: int | None, *, intact: bool = True) -> CampaignWriteError:
        done = f"the {len(self.completed())}" if intact else "all"
        return CampaignWriteError(
            f"{text}; {done} finished experiments are kept in {self.partial_path}: fix "
            "the cause and run again with the same settings to resume",
            self.partial_path,
            code=code,
            hdf5_intact=intact,
        )

    def _failed(self, what: str, exc: Exception, groups: Sequence[str]) -> CampaignWriteError:
        """The error for a failed write, after removing its half-written groups."""
        detail = " ".join(str(exc).split()) or type(exc).__name__
        try:
            for path in groups:
                if path in self._file:
                    del self._file[path]
            self._file.flush()
        except Exception:  # HDF5's own state is broken: do not touch the file again
            self._intact = False
        return self._error(
            f"cannot store {what}: {detail}",
            getattr(exc, "errno", None),
            intact=self._intact,
        )

    def write_true_model(self, position: int, model: TrueModel) -> None:
        """Store the linearised true model for one roving position (needs ``has_truth``)."""
        f = self._require_open()
        if not self.meta.has_truth:
            raise ValueError("meta.has_truth is False: the campaign stores no truth")
        if position not in self.meta.positions:
            raise ValueError(f"position {position} is not planned ({self.meta.positions})")
        if not isinstance(model, TrueModel):
            raise TypeError(f"model must be a TrueModel, got {type(model).__name__}")
        if self.has_model(position):
            raise ValueError(f"the model for position {position} is already stored")
        path = model_path(position)
        what = f"the true model of position {position}"
        self._reserve(sum(np.asarray(getattr(model, n)).nbytes for n in "ABCD"), what)
        try:
            self._write_model(f, position, model, path)
        except Exception as exc:
            raise self._failed(what, exc, (path,)) from exc

    def _write_model(self, f: h5py.File, position: int, model: TrueModel, path: str) -> None:
        if path in f:
            del f[path]
        g = f.create_group(path)
        g.attrs["position"] = np.int64(position)
        g.attrs["dt"] = model.dt
        g.attrs["input_names"] = _str_array(model.input_names)
        g.attrs["output_names"] = _str_array(model.output_names)
        g.attrs["complete"] = False
        for name in "ABCD":
            _write_array(g, name, np.asarray(getattr(model, name)), self.compression)
        f.flush()
        g.attrs["complete"] = True
        self._sync(f)

    def missing(self) -> list[str]:
        """What :meth:`finalize` still needs, as readable strings."""
        out = [
            f"experiment position {p}, phase {ph!r}"
            for ph in self.meta.phases
            for p in self.meta.positions
            if not self.has(p, ph)
        ]
        if self.meta.has_truth:
            out += [f"model position {p}" for p in self.meta.positions if not self.has_model(p)]
        return out

    def finalize(self) -> Path:
        """Mark the campaign complete and move it to its final name atomically.

        Returns
        -------
        Path
            The final file.

        Raises
        ------
        ValueError
            If planned experiments or models are missing (listed in the message).
        CampaignWriteError
            If the rename fails (e.g. the directory became read-only); the complete file
            stays at :attr:`partial_path` and a resumed writer finalizes it.
        """
        f = self._require_open()
        missing = self.missing()
        if missing:
            raise ValueError(f"cannot finalize {self.path}: missing {'; '.join(missing)}")
        if self.path.exists() and not self.overwrite:
            raise FileExistsError(f"{self.path} exists (pass overwrite=True to replace it)")
        try:
            f.attrs["complete"] = True
            f.flush()
        except Exception as exc:
            raise self._failed("the finished campaign", exc, ()) from exc
        f.close()
        try:
            fsync_path(self.partial_path)
            os.replace(self.partial_path, self.path)
        except OSError as exc:
            raise CampaignWriteError(
                f"cannot move the finished campaign {self.partial_path} to {self.path}: "
                f"{exc.strerror or exc}; every experiment is stored in {self.partial_path}: "
                "fix the cause and run again with the same settings to finish without "
                "recomputing",
                self.partial_path,
                code=exc.errno,
                hdf5_intact=True,
            ) from exc
        fsync_path(self.path)
        self._finalized = True
        return self.path


def _meta_fields(meta: CampaignMeta) -> dict[str, Any]:
    return {name: getattr(meta, name) for name in CampaignMeta.__dataclass_fields__}


def write_campaign(
    path: str | os.PathLike[str],
    meta: CampaignMeta,
    experiments: Sequence[RovingExperiment],
    *,
    start_times: Sequence[float] | None = None,
    truths: Sequence[ExperimentTruth] | None = None,
    models: Mapping[int, TrueModel] | None = None,
    compression: str = "gzip",
    overwrite: bool = False,
) -> Path:
    """Write a whole campaign in one go (e.g. preprocessed data); atomic like the writer.

    ``experiments`` must cover every planned ``(position, phase)`` of ``meta``;
    ``start_times`` and ``truths`` are parallel to it. Returns the final path. On any
    error the partial file is removed and nothing appears under ``path``.
    """
    n = len(experiments)
    for name, seq in (("start_times", start_times), ("truths", truths)):
        if seq is not None and len(seq) != n:
            raise ValueError(f"{name} has {len(seq)} entries for {n} experiments")
    partial = Path(str(path) + PARTIAL_SUFFIX)
    if partial.exists():
        raise FileExistsError(f"{partial} exists: resume it with CampaignWriter or delete it")
    writer = CampaignWriter(path, meta, compression=compression, overwrite=overwrite)
    try:
        for k, e in enumerate(experiments):
            writer.write_experiment(
                e,
                start_time=0.0 if start_times is None else float(start_times[k]),
                truth=None if truths is None else truths[k],
            )
        for pos, model in (models or {}).items():
            writer.write_true_model(pos, model)
        return writer.finalize()
    except BaseException:
        # A one-shot write has nothing to resume: leave no partial file behind.
        writer.close()
        partial.unlink(missing_ok=True)
        raise
