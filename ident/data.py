"""Reading a roving-campaign dataset: :func:`load_campaign` and the :class:`Campaign` it returns.

:func:`load_campaign` opens a campaign file, checks it against the schema of
:mod:`ident.campaign_format` (every planned experiment present and complete, shapes and
names consistent, truth and true models where ``has_truth``) and returns a
:class:`Campaign`: the metadata and an index of the experiments, with the bulk data left
on disk. :meth:`Campaign.experiments` reads them as the
:class:`~ident.experiment.RovingExperiment` objects every ``ident`` function consumes;
:attr:`Campaign.truth` (a :class:`CampaignTruth`) holds the true models and reads the
ground-truth accelerations on demand, in :data:`~ident.rigid_body.DOF_NAMES` column order
whatever order the file stores them in. :func:`iter_tree` lists a file's content for
comparisons. Files are written by :mod:`ident.campaign_writer`.

Examples
--------
>>> from ident.data import load_campaign                    # doctest: +SKIP
>>> campaign = load_campaign("campaign.h5")                 # doctest: +SKIP
>>> experiments = campaign.experiments("voice_coil")        # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import h5py

from ident.campaign_format import (
    CampaignMeta,
    DatasetError,
    ExperimentRecord,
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
from ident.experiment import RovingExperiment
from ident.rigid_body import DOF_NAMES

__all__ = [
    "Campaign",
    "CampaignTruth",
    "iter_tree",
    "load_campaign",
]

_TRUTH_ARRAYS = ("pedestal_bottom", "poi")
# What h5py raises when stored bytes do not decode (a corrupted chunk, a damaged object).
_READ_ERRORS = (OSError, KeyError, RuntimeError)


def _unreadable(file: str | os.PathLike[str], where: str, exc: BaseException) -> DatasetError:
    """A read that HDF5 failed, as a :class:`DatasetError` naming the file and the group."""
    detail = " ".join(str(exc.args[0] if isinstance(exc, KeyError) else exc).split())
    return DatasetError(file, where, f"stored data cannot be read, the file is damaged ({detail})")


def _truth_columns(names: Sequence[str]) -> list[int]:
    """The stored column of each :data:`DOF_NAMES` entry, for truth columns ``names``.

    Files written before the thesis' angular-first order (Eq. 2-102) became
    :data:`DOF_NAMES` store ``a_x .. alpha_z``; the recorded names say which.

    Raises
    ------
    ValueError
        If ``names`` are not the six of :data:`DOF_NAMES` in some order.
    """
    names = list(names)
    if sorted(names) != sorted(DOF_NAMES):
        unknown = sorted(set(names) - set(DOF_NAMES))
        what = f"unknown column names {unknown}" if unknown else f"columns {names}"
        raise ValueError(f"{what}: the columns must be {DOF_NAMES} in any order")
    return [names.index(n) for n in DOF_NAMES]


def _check_experiment(
    r: SchemaReader, meta: CampaignMeta, phase: str, position: int, widths: Widths | None
) -> tuple[ExperimentRecord, Widths]:
    path = experiment_path(phase, position)
    r.group(path)
    if r.attr(path, "position", int) != position:
        raise r.error(path, f"attribute 'position' is not {position}")
    if r.attr(path, "phase", str) != phase:
        raise r.error(path, f"attribute 'phase' is not {phase!r}")
    start = r.attr(path, "start_time", float)
    rate = r.attr(path, "sample_rate", float)
    if rate != meta.sample_rate:
        raise r.error(
            path, f"sample_rate {rate} differs from /meta sample_rate {meta.sample_rate}"
        )
    if not r.attr(path, "complete", bool):
        raise r.error(path, "experiment is incomplete (interrupted write)")
    shapes = {}
    for name in ("u", "y_ref", "y_rov"):
        ds = r.dataset(f"{path}/{name}", 2)
        r.names(ds.name, "names", ds.shape[1])
        r.names(ds.name, "units", ds.shape[1])
        shapes[name] = ds.shape
    n = shapes["y_ref"][0]
    for name in ("u", "y_rov"):
        if shapes[name][0] != n:
            raise r.error(f"{path}/{name}", f"has {shapes[name][0]} samples but y_ref has {n}")
    here = Widths(
        shapes["u"][1],
        shapes["y_ref"][1],
        shapes["y_rov"][1],
        r.names(f"{path}/u", "names", shapes["u"][1]),
        r.names(f"{path}/y_ref", "names", shapes["y_ref"][1]),
    )
    if widths is not None:
        for what in ("m", "l0", "lj", "input_names", "ref_names"):
            if getattr(here, what) != getattr(widths, what):
                raise r.error(
                    path,
                    f"{what} is {getattr(here, what)} but earlier experiments have "
                    f"{getattr(widths, what)}",
                )
    if meta.has_truth:
        tpath = truth_path(phase, position)
        r.group(tpath)
        for name in _TRUTH_ARRAYS:
            ds = r.dataset(f"{tpath}/{name}", 2)
            if ds.shape != (n, 6):
                raise r.error(ds.name, f"expected shape ({n}, 6), got {ds.shape}")
            try:
                _truth_columns(r.names(ds.name, "names", 6))
            except ValueError as exc:
                raise r.error(ds.name, str(exc)) from None
    return ExperimentRecord(position, phase, start, n), here


def _check_model(r: SchemaReader, position: int) -> TrueModel:
    path = model_path(position)
    r.group(path)
    if not r.attr(path, "complete", bool):
        raise r.error(path, "model is incomplete (interrupted write)")
    try:
        mats = {name: r.dataset(f"{path}/{name}", 2)[()] for name in "ABCD"}
    except _READ_ERRORS as exc:
        raise _unreadable(r.file, path, exc) from None
    try:
        return TrueModel(
            mats["A"],
            mats["B"],
            mats["C"],
            mats["D"],
            r.attr(path, "dt", float),
            tuple(r.attr(path, "input_names", list)),
            tuple(r.attr(path, "output_names", list)),
        )
    except ValueError as exc:
        raise r.error(path, str(exc)) from None


@dataclass(frozen=True)
class CampaignTruth:
    """Ground truth of a campaign: true models per roving position (loaded) and the
    per-experiment 6-DOF accelerations (read on demand with :meth:`experiment`)."""

    path: Path
    models: Mapping[int, TrueModel]

    def experiment(self, position: int, phase: str) -> ExperimentTruth:
        """Read the ground-truth accelerations of one experiment.

        The columns come in :data:`~ident.rigid_body.DOF_NAMES` order, reordered by the
        names the file records (files of the linear-first order read the same).

        Raises
        ------
        KeyError
            If the campaign has no truth for ``(position, phase)``.
        DatasetError
            If the recorded column names are not those of ``DOF_NAMES``.
        """
        tpath = truth_path(phase, position)
        with open_file(self.path, "r") as f:
            if tpath not in f:
                raise KeyError(f"no ground truth for position {position}, phase {phase!r}")
            r = SchemaReader(f, self.path)
            arrays = {}
            for name in _TRUTH_ARRAYS:
                ds = r.dataset(f"{tpath}/{name}", 2)
                try:
                    columns = _truth_columns(r.names(ds.name, "names", 6))
                except ValueError as exc:
                    raise r.error(ds.name, str(exc)) from None
                try:
                    arrays[name] = ds[()][:, columns]
                except _READ_ERRORS as exc:
                    raise _unreadable(self.path, ds.name, exc) from None
            return ExperimentTruth(**arrays)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file. Bulk data stays on disk until asked for.

    Attributes
    ----------
    path : Path
        The file.
    meta : CampaignMeta
        Campaign metadata.
    records : tuple of ExperimentRecord
        Every experiment, phase-major in the order of ``meta.phases`` and
        ``meta.positions``.
    truth : CampaignTruth or None
        Ground truth, ``None`` when the file has none (lab data).
    """

    path: Path
    meta: CampaignMeta
    records: tuple[ExperimentRecord, ...]
    truth: CampaignTruth | None = field(default=None)

    def record(self, position: int, phase: str) -> ExperimentRecord:
        """The index entry of one experiment (KeyError if absent)."""
        for rec in self.records:
            if rec.position == position and rec.phase == phase:
                return rec
        raise KeyError(f"no experiment at position {position}, phase {phase!r}")

    def experiments(
        self, phase: str | None = None, positions: Sequence[int] | None = None
    ) -> list[RovingExperiment]:
        """Read experiments as :class:`~ident.experiment.RovingExperiment`.

        Parameters
        ----------
        phase : str or None
            One phase, or ``None`` for every phase (phase-major order).
        positions : sequence of int or None
            Roving positions in the order wanted, or ``None`` for all (``meta`` order).

        Raises
        ------
        KeyError
            If the phase or a position is not in the campaign.
        """
        phases = self.meta.phases if phase is None else (phase,)
        for ph in phases:
            if ph not in self.meta.phases:
                raise KeyError(f"phase {ph!r} is not in the campaign {self.meta.phases}")
        wanted = self.meta.positions if positions is None else tuple(positions)
        for p in wanted:
            if p not in self.meta.positions:
                raise KeyError(f"position {p} is not in the campaign {self.meta.positions}")
        out = []
        with open_file(self.path, "r") as f:
            for ph in phases:
                for p in wanted:
                    out.append(self._read(f, ph, p))
        return out

    def _read(self, f: h5py.File, phase: str, position: int) -> RovingExperiment:
        where = experiment_path(phase, position)
        try:
            return self._build(f[where], phase, position)
        except ValueError as exc:
            raise DatasetError(self.path, where, str(exc)) from None
        except _READ_ERRORS as exc:
            raise _unreadable(self.path, where, exc) from None

    def _build(self, g: h5py.Group, phase: str, position: int) -> RovingExperiment:
        def labels(name: str, attr: str) -> tuple[str, ...]:
            return tuple(v.decode() if isinstance(v, bytes) else v for v in g[name].attrs[attr])

        return RovingExperiment(
            u=g["u"][()],
            y_ref=g["y_ref"][()],
            y_rov=g["y_rov"][()],
            position=position,
            phase=phase,
            sample_rate=self.meta.sample_rate,
            input_names=labels("u", "names"),
            ref_names=labels("y_ref", "names"),
            rov_names=labels("y_rov", "names"),
            input_units=labels("u", "units"),
            ref_units=labels("y_ref", "units"),
            rov_units=labels("y_rov", "units"),
        )


def load_campaign(path: str | os.PathLike[str]) -> Campaign:
    """Open and validate a campaign file.

    Parameters
    ----------
    path : path-like
        The final (complete) campaign file.

    Returns
    -------
    Campaign

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    DatasetError
        If the file is not HDF5, not this format or version, incomplete (interrupted), or
        violates the schema; the message names the HDF5 path and what is wrong.
    """
    p = Path(path)
    with open_file(p, "r") as f:
        r = SchemaReader(f, p)
        meta = read_meta(r)
        if not r.attr("/", "complete", bool):
            raise r.error("/", "campaign is incomplete (interrupted or not finalized)")
        records = []
        widths = None
        for phase in meta.phases:
            for position in meta.positions:
                rec, widths = _check_experiment(r, meta, phase, position, widths)
                records.append(rec)
        truth = None
        if meta.has_truth:
            models = {pos: _check_model(r, pos) for pos in meta.positions}
            truth = CampaignTruth(p, MappingProxyType(models))
        elif "truth" in f:
            raise r.error("/truth", "present although /meta has_truth is False")
    return Campaign(p, meta, tuple(records), truth)


def iter_tree(path: str | os.PathLike[str]) -> Iterator[tuple[str, Any]]:
    """Yield ``(hdf5_path, value)`` for every attribute and dataset of a file, sorted.

    Values are numpy arrays or Python scalars/strings: a logical view of the content that
    does not depend on how the bytes are laid out (used to compare a resumed file with an
    uninterrupted one).
    """
    items: list[tuple[str, Any]] = []
    with open_file(path, "r") as f:

        def visit(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                try:
                    items.append((f"/{name}", obj[()]))
                except _READ_ERRORS as exc:
                    raise _unreadable(path, f"/{name}", exc) from None
            for key, val in obj.attrs.items():
                items.append((f"/{name}@{key}", val))

        for key, val in f.attrs.items():
            items.append((f"/@{key}", val))
        f.visititems(visit)
    yield from sorted(items, key=lambda kv: kv[0])
