"""The roving-campaign dataset: one HDF5 file per campaign (schema owned by ``ident``).

The simulator (``cvip_sim``) writes this format and lab data in the same layout can be
identified without MuJoCo. :class:`CampaignWriter` writes a campaign experiment by
experiment and can resume an interrupted run; :func:`load_campaign` validates a file and
returns a :class:`Campaign` whose :meth:`Campaign.experiments` are the
:class:`~ident.experiment.RovingExperiment` objects every ``ident`` function consumes.

Schema (format ``"cvip-roving-campaign"``, version 1)
-----------------------------------------------------
``<phase>`` is a phase name (letters, digits, ``_``, ``-``), ``posNN`` a roving position
with two digits (``pos02`` .. ``pos14``). Arrays are float64 unless noted; time runs
along the first axis. Every array with a non-empty shape is chunked and compressed
(gzip level 4 with shuffle by default, or lzf).

===========================================  =========  =================================
path                                         kind       content
===========================================  =========  =================================
``/``                                        attrs      ``format`` (str), ``format_version``
                                                        (int), ``complete`` (bool: set last)
``/meta``                                    attrs      ``sample_rate`` (Hz), ``positions``
                                                        (int[J], planned roving positions),
                                                        ``phases`` (str[P], planned phases),
                                                        ``spec`` (JSON), ``parameters``
                                                        (JSON), ``software_version`` (str),
                                                        ``seed`` (int, optional),
                                                        ``created`` (ISO 8601 UTC),
                                                        ``has_truth`` (bool), ``history``
                                                        (JSON list of preprocessing steps)
``/meta/geometry/positions``                 int[K]     mount numbers (all 14 on the rig)
``/meta/geometry/origins``                   (K, 3)     mount origins, m
``/meta/geometry/rotations``                 (K, 3, 3)  mount -> reference-frame rotations
``/meta/geometry``                           attrs      ``frame`` (str, the reference frame)
``/experiments/<phase>/posNN``               attrs      ``position`` (int), ``phase`` (str),
                                                        ``start_time`` (s), ``sample_rate``
                                                        (Hz, equal to /meta's), ``complete``
                                                        (bool: set after all data, truth
                                                        included, is written and flushed)
``/experiments/<phase>/posNN/u``             (N, m)     inputs
``/experiments/<phase>/posNN/y_ref``         (N, l0)    reference-pool outputs
``/experiments/<phase>/posNN/y_rov``         (N, lj)    roving outputs
(each of ``u``, ``y_ref``, ``y_rov``)        attrs      ``names``, ``units`` (str[columns])
``/truth``                                   group      present iff ``has_truth``
``/truth/experiments/<phase>/posNN/``        (N, 6)     ``pedestal_bottom``, ``poi``: 6-DOF
                                                        acceleration ``[a_x, a_y, a_z,
                                                        alpha_x, alpha_y, alpha_z]``,
                                                        attrs ``names``, ``units``
``/truth/models/posNN``                      attrs      ``position``, ``dt`` (s, 0 =
                                                        continuous), ``input_names``,
                                                        ``output_names``, ``complete``
``/truth/models/posNN/A``, ``B``, ``C``,     arrays     linearised true model with the
``D``                                                   roving sensor at that position
===========================================  =========  =================================

Consistency rules the reader checks: ``u``, ``y_ref`` and ``y_rov`` of one experiment have
the same ``N``; ``m``, ``l0``, ``lj``, the input and reference names agree over all
experiments; names/units match the column counts; truth arrays have ``N`` rows; model
matrices have consistent shapes and name counts; every planned ``(phase, position)`` is
present and complete; the geometry holds proper rotations.

Atomicity
---------
A campaign is written under ``<path>.partial`` in the target directory. Each experiment
group is marked ``complete`` only after its datasets are written and the file is flushed,
so a resumed writer skips finished experiments and rewrites a half-written one.
:meth:`CampaignWriter.finalize` checks that every planned experiment (and, with truth,
every model) is there, sets the root ``complete`` attribute, flushes and fsyncs, and then
renames the file to ``<path>`` with :func:`os.replace`. A file without ``complete = True``
never loads; a partial file is never found under the final name.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import h5py
import numpy as np

from ident.experiment import RovingExperiment
from ident.rigid_body import DOF_NAMES, DOF_UNITS, MountFrames

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "PARTIAL_SUFFIX",
    "Campaign",
    "CampaignMeta",
    "CampaignTruth",
    "CampaignWriter",
    "DatasetError",
    "ExperimentRecord",
    "ExperimentTruth",
    "TrueModel",
    "iter_tree",
    "load_campaign",
    "write_campaign",
]

FORMAT_NAME = "cvip-roving-campaign"
FORMAT_VERSION = 1
PARTIAL_SUFFIX = ".partial"
COMPRESSIONS = ("gzip", "lzf")

_PHASE_RE = re.compile(r"^[A-Za-z0-9_-]+$")
_CHUNK_ROWS = 16384


class DatasetError(ValueError):
    """A file is not a valid campaign dataset.

    Attributes
    ----------
    file : str
        The file on disk.
    where : str
        The HDF5 path inside the file where the problem is (``"/"`` for the file itself).
    """

    def __init__(self, file: str | os.PathLike[str], where: str, what: str) -> None:
        self.file = str(file)
        self.where = where
        super().__init__(f"{self.file}: {where}: {what}")


# --------------------------------------------------------------------------- records


def _json_text(name: str, value: Any) -> str:
    if isinstance(value, str):
        try:
            json.loads(value)
        except json.JSONDecodeError as exc:
            raise ValueError(
                f"{name} must be JSON text or a JSON-serialisable value: {exc}"
            ) from None
        return value
    try:
        return json.dumps(value, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not JSON-serialisable: {exc}") from None


@dataclass(frozen=True)
class CampaignMeta:
    """Campaign-level metadata.

    Parameters
    ----------
    sample_rate : float
        Experiment sample rate, Hz; every experiment must have it.
    positions : sequence of int
        Roving positions the campaign is planned to visit.
    phases : sequence of str
        Phases run at every position (e.g. ``("all", "piezo", "voice_coil")``).
    geometry : MountFrames
        Positions and frames of all sensor mounts (the rig's 14), in the reference frame
        named by ``frame``.
    spec, parameters : str or JSON-serialisable value
        The campaign specification and the full parameter set. A mapping is stored as
        canonical JSON (sorted keys); a string must already be JSON and is kept verbatim.
    software_version : str
        Version of the software that produced the data.
    seed : int or None
        Seed of the campaign, ``None`` for lab data.
    created : str or None
        ISO 8601 UTC creation time; ``None`` lets the writer stamp the time the file is
        first created (a resumed file keeps its stamp).
    has_truth : bool
        Whether ground truth (6-DOF accelerations, true models) is stored.
    history : str or list
        Preprocessing steps applied to the stored data (JSON list; ``ident.preprocess``
        records), ``"[]"`` for raw data.
    frame : str
        Name of the geometry's reference frame.
    """

    sample_rate: float
    positions: tuple[int, ...]
    phases: tuple[str, ...]
    geometry: MountFrames
    spec: str = "{}"
    parameters: str = "{}"
    software_version: str = ""
    seed: int | None = None
    created: str | None = None
    has_truth: bool = False
    history: str = "[]"
    frame: str = "world"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ValueError(f"sample_rate must be a positive number, got {self.sample_rate}")
        positions = tuple(int(p) for p in self.positions)
        if not positions or len(set(positions)) != len(positions):
            raise ValueError(f"positions must be non-empty and unique, got {positions}")
        if any(not 0 <= p <= 99 for p in positions):
            raise ValueError(f"positions must be in 0..99, got {positions}")
        phases = tuple(str(p) for p in self.phases)
        if not phases or len(set(phases)) != len(phases):
            raise ValueError(f"phases must be non-empty and unique, got {phases}")
        bad = [p for p in phases if not _PHASE_RE.match(p)]
        if bad:
            raise ValueError(f"phases {bad} must use only letters, digits, '_' and '-'")
        if not isinstance(self.geometry, MountFrames):
            raise TypeError(f"geometry must be a MountFrames, got {type(self.geometry).__name__}")
        if self.seed is not None and (isinstance(self.seed, bool) or int(self.seed) != self.seed):
            raise ValueError(f"seed must be an int or None, got {self.seed!r}")
        history = _json_text("history", self.history)
        if not isinstance(json.loads(history), list):
            raise ValueError(f"history must be a JSON list of preprocessing steps, got {history}")
        object.__setattr__(self, "sample_rate", float(self.sample_rate))
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "phases", phases)
        object.__setattr__(self, "spec", _json_text("spec", self.spec))
        object.__setattr__(self, "parameters", _json_text("parameters", self.parameters))
        object.__setattr__(self, "history", history)
        object.__setattr__(self, "seed", None if self.seed is None else int(self.seed))
        object.__setattr__(self, "has_truth", bool(self.has_truth))

    def spec_dict(self) -> Any:
        """The spec, parsed (a fresh object on every call)."""
        return json.loads(self.spec)

    def parameters_dict(self) -> Any:
        """The parameter set, parsed (a fresh object on every call)."""
        return json.loads(self.parameters)

    def history_list(self) -> list[Any]:
        """The preprocessing history, parsed."""
        return json.loads(self.history)


def _float_array(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    arr = np.array(value, dtype=float, copy=True)
    if arr.ndim != len(shape) or any(
        s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)
    ):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ExperimentTruth:
    """Ground-truth 6-DOF accelerations of one experiment, each (N, 6) in
    :data:`~ident.rigid_body.DOF_NAMES` order: of the pedestal bottom (the cold-plate
    point) and of the point of interest on the payload axis."""

    pedestal_bottom: np.ndarray
    poi: np.ndarray

    def __post_init__(self) -> None:
        pb = _float_array("pedestal_bottom", self.pedestal_bottom, (None, 6))
        poi = _float_array("poi", self.poi, (None, 6))
        if pb.shape != poi.shape:
            raise ValueError(f"pedestal_bottom {pb.shape} and poi {poi.shape} differ in shape")
        object.__setattr__(self, "pedestal_bottom", pb)
        object.__setattr__(self, "poi", poi)


@dataclass(frozen=True)
class TrueModel:
    """A linearised true model ``x+ = A x + B u, y = C x + D u`` with named channels.

    ``dt`` is the sample time in seconds (0 for continuous time).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]

    def __post_init__(self) -> None:
        a = np.array(self.A, dtype=float, copy=True)
        if a.ndim != 2 or a.shape[0] != a.shape[1]:
            raise ValueError(f"A must be square, got shape {a.shape}")
        n = a.shape[0]
        b = _float_array("B", self.B, (n, None))
        c = _float_array("C", self.C, (None, n))
        d = _float_array("D", self.D, (c.shape[0], b.shape[1]))
        a = _float_array("A", a, (n, n))
        if not (np.isfinite(self.dt) and self.dt >= 0):
            raise ValueError(f"dt must be a non-negative number of seconds, got {self.dt}")
        inputs = tuple(str(s) for s in self.input_names)
        outputs = tuple(str(s) for s in self.output_names)
        if len(inputs) != b.shape[1]:
            raise ValueError(f"input_names has {len(inputs)} names for {b.shape[1]} inputs")
        if len(outputs) != c.shape[0]:
            raise ValueError(f"output_names has {len(outputs)} names for {c.shape[0]} outputs")
        for attr, val in (("A", a), ("B", b), ("C", c), ("D", d)):
            object.__setattr__(self, attr, val)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "input_names", inputs)
        object.__setattr__(self, "output_names", outputs)

    @classmethod
    def from_statespace(cls, sys: Any) -> TrueModel:
        """Build from a ``control.StateSpace`` (its labels become the names)."""
        dt = 0.0 if not sys.dt else float(sys.dt)
        return cls(
            sys.A, sys.B, sys.C, sys.D, dt, tuple(sys.input_labels), tuple(sys.output_labels)
        )

    def to_statespace(self) -> Any:
        """Return the model as a ``control.StateSpace`` with named inputs and outputs."""
        import control

        return control.ss(
            self.A,
            self.B,
            self.C,
            self.D,
            self.dt,
            inputs=list(self.input_names),
            outputs=list(self.output_names),
        )


@dataclass(frozen=True)
class ExperimentRecord:
    """Index entry of one stored experiment."""

    position: int
    phase: str
    start_time: float
    n_samples: int


# --------------------------------------------------------------------------- HDF5 helpers


def _exp_path(phase: str, position: int) -> str:
    return f"/experiments/{phase}/pos{position:02d}"


def _truth_path(phase: str, position: int) -> str:
    return f"/truth/experiments/{phase}/pos{position:02d}"


def _model_path(position: int) -> str:
    return f"/truth/models/pos{position:02d}"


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


class _Reader:
    """Schema checks that name the offending path."""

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


def _read_meta(r: _Reader) -> CampaignMeta:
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
class _Widths:
    m: int
    l0: int
    lj: int
    input_names: tuple[str, ...]
    ref_names: tuple[str, ...]


def _check_experiment(
    r: _Reader, meta: CampaignMeta, phase: str, position: int, widths: _Widths | None
) -> tuple[ExperimentRecord, _Widths]:
    path = _exp_path(phase, position)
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
    here = _Widths(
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
        tpath = _truth_path(phase, position)
        r.group(tpath)
        for name in ("pedestal_bottom", "poi"):
            ds = r.dataset(f"{tpath}/{name}", 2)
            if ds.shape != (n, 6):
                raise r.error(ds.name, f"expected shape ({n}, 6), got {ds.shape}")
            if r.names(ds.name, "names", 6) != DOF_NAMES:
                raise r.error(ds.name, f"columns must be {DOF_NAMES}")
    return ExperimentRecord(position, phase, start, n), here


def _check_model(r: _Reader, position: int) -> TrueModel:
    path = _model_path(position)
    r.group(path)
    if not r.attr(path, "complete", bool):
        raise r.error(path, "model is incomplete (interrupted write)")
    mats = {name: r.dataset(f"{path}/{name}", 2)[()] for name in "ABCD"}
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


def _open(path: str | os.PathLike[str], mode: str) -> h5py.File:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no campaign file at {p}")
    try:
        return h5py.File(p, mode)
    except OSError as exc:
        raise DatasetError(p, "/", f"not a readable HDF5 file ({exc})") from None


# --------------------------------------------------------------------------- reader


@dataclass(frozen=True)
class CampaignTruth:
    """Ground truth of a campaign: true models per roving position (loaded) and the
    per-experiment 6-DOF accelerations (read on demand with :meth:`experiment`)."""

    path: Path
    models: Mapping[int, TrueModel]

    def experiment(self, position: int, phase: str) -> ExperimentTruth:
        """Read the ground-truth accelerations of one experiment."""
        tpath = _truth_path(phase, position)
        with _open(self.path, "r") as f:
            if tpath not in f:
                raise KeyError(f"no ground truth for position {position}, phase {phase!r}")
            return ExperimentTruth(f[tpath]["pedestal_bottom"][()], f[tpath]["poi"][()])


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
        with _open(self.path, "r") as f:
            for ph in phases:
                for p in wanted:
                    out.append(self._read(f, ph, p))
        return out

    def _read(self, f: h5py.File, phase: str, position: int) -> RovingExperiment:
        g = f[_exp_path(phase, position)]
        try:
            return self._build(g, phase, position)
        except ValueError as exc:
            raise DatasetError(self.path, g.name, str(exc)) from None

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
    with _open(p, "r") as f:
        r = _Reader(f, p)
        meta = _read_meta(r)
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


# --------------------------------------------------------------------------- writer


def _meta_differences(a: CampaignMeta, b: CampaignMeta) -> list[str]:
    diffs = []
    for name in (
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
    ):
        if getattr(a, name) != getattr(b, name):
            diffs.append(name)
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


def _fsync(path: Path) -> None:
    with open(path, "rb") as fh:
        os.fsync(fh.fileno())
    try:  # the rename itself is durable only once the directory is synced
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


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
        If the partial file is unreadable or its metadata differs from ``meta``.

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
        if self.partial_path.exists():
            try:
                self._file = _open(self.partial_path, "r+")
            except DatasetError as exc:
                raise DatasetError(
                    self.partial_path,
                    "/",
                    f"cannot resume ({exc}); delete the partial file to start over",
                ) from None
            try:
                stored = _read_meta(_Reader(self._file, self.partial_path))
                diffs = _meta_differences(stored, meta)
                if diffs:
                    raise DatasetError(
                        self.partial_path,
                        "/meta",
                        f"cannot resume: {', '.join(diffs)} differ from the requested meta",
                    )
            except BaseException:
                self._file.close()
                raise
            self.meta = stored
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

    # context manager -------------------------------------------------------------------
    def __enter__(self) -> CampaignWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the file; a campaign not finalized stays at :attr:`partial_path`."""
        if self._file.id.valid:
            self._file.close()

    def _require_open(self) -> h5py.File:
        if self._finalized or not self._file.id.valid:
            raise ValueError(f"writer for {self.path} is closed")
        return self._file

    # queries ----------------------------------------------------------------------------
    def has(self, position: int, phase: str) -> bool:
        """Whether experiment ``(position, phase)`` is stored and complete."""
        f = self._require_open()
        path = _exp_path(phase, position)
        return path in f and bool(f[path].attrs.get("complete", False))

    def has_model(self, position: int) -> bool:
        """Whether the true model for ``position`` is stored and complete."""
        f = self._require_open()
        path = _model_path(position)
        return path in f and bool(f[path].attrs.get("complete", False))

    def completed(self) -> list[tuple[int, str]]:
        """The complete experiments as ``(position, phase)``, in meta order."""
        return [(p, ph) for ph in self.meta.phases for p in self.meta.positions if self.has(p, ph)]

    def _widths(self) -> _Widths | None:
        for p, ph in self.completed():
            g = self._file[_exp_path(ph, p)]
            names = {
                k: tuple(v.decode() if isinstance(v, bytes) else v for v in g[k].attrs["names"])
                for k in ("u", "y_ref")
            }
            return _Widths(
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

        path = _exp_path(e.phase, e.position)
        tpath = _truth_path(e.phase, e.position)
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
        f.flush()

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
        path = _model_path(position)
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
        f.flush()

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
        """
        f = self._require_open()
        missing = self.missing()
        if missing:
            raise ValueError(f"cannot finalize {self.path}: missing {'; '.join(missing)}")
        if self.path.exists() and not self.overwrite:
            raise FileExistsError(f"{self.path} exists (pass overwrite=True to replace it)")
        f.attrs["complete"] = True
        f.flush()
        f.close()
        _fsync(self.partial_path)
        os.replace(self.partial_path, self.path)
        _fsync(self.path)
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


def iter_tree(path: str | os.PathLike[str]) -> Iterator[tuple[str, Any]]:
    """Yield ``(hdf5_path, value)`` for every attribute and dataset of a file, sorted.

    Values are numpy arrays or Python scalars/strings: a logical view of the content that
    does not depend on how the bytes are laid out (used to compare a resumed file with an
    uninterrupted one).
    """
    items: list[tuple[str, Any]] = []
    with _open(path, "r") as f:

        def visit(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                items.append((f"/{name}", obj[()]))
            for key, val in obj.attrs.items():
                items.append((f"/{name}@{key}", val))

        for key, val in f.attrs.items():
            items.append((f"/@{key}", val))
        f.visititems(visit)
    yield from sorted(items, key=lambda kv: kv[0])
