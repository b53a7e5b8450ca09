"""The roving-campaign dataset format: its schema, its identity and the records it stores.

One HDF5 file per campaign; the schema is owned by ``ident`` so that lab data in the same
layout can be identified without MuJoCo. This module holds what the reader
(:mod:`ident.data`) and the writer (:mod:`ident.campaign_writer`) agree on: the format's
name and version, :class:`DatasetError`, and the in-memory records :class:`CampaignMeta`,
:class:`ExperimentTruth`, :class:`TrueModel` and :class:`ExperimentRecord`. Where the
groups sit in the file is :mod:`ident.campaign_layout`.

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
                                                        acceleration ``[alpha_x, alpha_y,
                                                        alpha_z, a_x, a_y, a_z]``, attrs
                                                        ``names``, ``units`` (the column
                                                        order, see below)
``/truth/models/posNN``                      attrs      ``position``, ``dt`` (s, 0 =
                                                        continuous), ``input_names``,
                                                        ``output_names``, ``complete``
``/truth/models/posNN/A``, ``B``, ``C``,     arrays     linearised true model with the
``D``                                                   roving sensor at that position
===========================================  =========  =================================

Consistency rules the reader checks: ``u``, ``y_ref`` and ``y_rov`` of one experiment have
the same ``N``; ``m``, ``l0``, ``lj``, the input and reference names agree over all
experiments (the input *records* may differ: every experiment stores its own ``u``, which
is the phase's shared record in a thesis campaign and the experiment's own with the
campaign spec's ``excitation_per_experiment``); names/units match the column counts;
truth arrays have ``N`` rows and their ``names`` are the six of
:data:`~ident.rigid_body.DOF_NAMES`; model matrices have consistent shapes and name
counts; every planned ``(phase, position)`` is present and complete; the geometry holds
proper rotations.

Ground-truth column order: files are written in :data:`~ident.rigid_body.DOF_NAMES` order,
angular first as thesis Eq. 2-102. Files written before that change hold the linear
components first (``[a_x, a_y, a_z, alpha_x, alpha_y, alpha_z]``); their ``names``
attribute says so and the reader reorders the columns by name, so every truth array in
memory is in ``DOF_NAMES`` order. Names that are not a permutation of ``DOF_NAMES`` are
refused.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from ident.rigid_body import MountFrames

__all__ = [
    "COMPRESSIONS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "PARTIAL_SUFFIX",
    "CampaignMeta",
    "DatasetError",
    "ExperimentRecord",
    "ExperimentTruth",
    "TrueModel",
]

FORMAT_NAME = "cvip-roving-campaign"
FORMAT_VERSION = 1
#: Suffix of a campaign file while it is written (:mod:`ident.campaign_writer`).
PARTIAL_SUFFIX = ".partial"
#: Dataset compressions a campaign file may use.
COMPRESSIONS = ("gzip", "lzf")

_PHASE_RE = re.compile(r"^[A-Za-z0-9_-]+$")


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
    :data:`~ident.rigid_body.DOF_NAMES` order (``alpha_x, alpha_y, alpha_z, a_x, a_y,
    a_z``, thesis Eq. 2-102): of the pedestal bottom (the cold-plate point) and of the
    point of interest on the payload axis."""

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
