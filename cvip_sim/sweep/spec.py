"""The specification of a sweep: which settings vary, how, through which pipeline (issue 20).

A :class:`SweepSpec` names a base campaign (:class:`~cvip_sim.experiments.spec.CampaignSpec`
fields), base identification settings (:data:`IDENTIFY_DEFAULTS`), fixed overrides of the
physical parameters (dotted :class:`~cvip_sim.sim.params.PlatformParams` paths), the
parameters to vary (a grid, uniform random draws or a Latin hypercube), the pipeline per
point (a prefix of :data:`PIPELINE`) and the figures to keep (:data:`METRICS`). It is read
from TOML or JSON and validated like the campaign spec: every key type-checked, naming the
key, the value and the expected type, before anything runs.

Every point is a pure function of the spec and its index: its campaign seed comes from
``numpy.random.SeedSequence([seed, index])``, its random draw from a seed sequence of its
own, and a Latin hypercube design from one seed sequence of the spec, so point ``i`` is
the same whether it runs first, last, alone or on another machine.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cvip_sim.experiments.excitation import WhiteNoiseExcitation
from cvip_sim.experiments.spec import CampaignSpec, _is_int, _is_real
from cvip_sim.experiments.spec_file import read_spec_file, write_spec_file
from cvip_sim.sweep.stages import (
    IDENTIFY_DEFAULTS,
    METRICS,
    PIPELINE,
    STAGE_DEFAULTS,
    STAGE_TYPES,
    check_pipeline,
)

__all__ = [
    "IDENTIFY_DEFAULTS",
    "METRICS",
    "PIPELINE",
    "SAMPLINGS",
    "Parameter",
    "Point",
    "SweepSpec",
]

SAMPLINGS: tuple[str, ...] = ("grid", "random", "lhs")


def _is_str(v: object) -> bool:
    return isinstance(v, str)


def _is_bool(v: object) -> bool:
    return isinstance(v, (bool, np.bool_))


def _is_list_of(test):
    return lambda v: isinstance(v, (list, tuple)) and all(test(x) for x in v)


def _type_error(key: str, value: object, expected: str) -> TypeError:
    return TypeError(
        f"sweep spec key {key!r}: expected {expected}, got {value!r} ({type(value).__name__})"
    )


_TOP_TYPES: dict[str, tuple] = {
    "seed": (_is_int, "an integer"),
    "sampling": (_is_str, "a string"),
    "n_points": (_is_int, "an integer"),
    "replicates": (_is_int, "an integer"),
    "pipeline": (_is_list_of(_is_str), "a list of strings"),
    "metrics": (_is_list_of(_is_str), "a list of strings"),
    "campaign": (lambda v: isinstance(v, Mapping), "a table"),
    "identify": (lambda v: isinstance(v, Mapping), "a table"),
    "design": (lambda v: isinstance(v, Mapping), "a table"),
    "closed_loop": (lambda v: isinstance(v, Mapping), "a table"),
    "params": (lambda v: isinstance(v, Mapping), "a table"),
    "parameters": (_is_list_of(lambda x: isinstance(x, Mapping)), "a list of tables"),
    "figure": (lambda v: isinstance(v, Mapping), "a table"),
}
_FIGURE_TYPES: dict[str, tuple] = {
    "x": (_is_str, "a string"),
    "y": (
        lambda v: _is_str(v) or (_is_list_of(_is_str)(v) and len(v) > 0),
        "a string or a list of strings",
    ),
    "group": (_is_str, "a string"),
    "ylabel": (_is_str, "a string"),
}
_SCALAR = (lambda v: _is_real(v) or _is_str(v) or _is_bool(v), "a number, string or boolean")
_PARAMETER_TYPES: dict[str, tuple] = {
    "name": (_is_str, "a string"),
    "values": (
        _is_list_of(lambda v: _SCALAR[0](v) or _is_list_of(_SCALAR[0])(v)),
        "a list of numbers, strings, booleans or lists of them",
    ),
    "low": (_is_real, "a number"),
    "high": (_is_real, "a number"),
    "log": (_is_bool, "true or false"),
    "integer": (_is_bool, "true or false"),
    "relative": (_is_bool, "true or false"),
}


def _check_types(data: Mapping, types: dict[str, tuple], where: str) -> None:
    unknown = sorted(set(data) - set(types))
    if unknown:
        raise ValueError(f"unknown {where} keys {unknown}; known: {sorted(types)}")
    for key, value in data.items():
        ok, expected = types[key]
        if not ok(value):
            prefix = f"{where}." if where != "sweep spec" else ""
            raise _type_error(prefix + key, value, expected)


def _params_leaf(path: str) -> object:
    """The default value at a dotted :class:`PlatformParams` path (``ValueError`` if none)."""
    from cvip_sim.sim.params import PlatformParams

    obj: object = PlatformParams()
    for part in path.split("."):
        if not is_dataclass(obj) or part not in {f.name for f in fields(obj)}:
            raise ValueError(f"params path {path!r}: no field {part!r} there")
        obj = getattr(obj, part)
    if not (_is_real(obj) or _is_bool(obj) or _is_str(obj)):
        raise ValueError(f"params path {path!r} is not a scalar field ({type(obj).__name__})")
    return obj


def replace_path(obj: Any, path: str, value: object) -> Any:
    """A copy of the frozen dataclass ``obj`` with the field at dotted ``path`` set."""
    head, _, rest = path.partition(".")
    return replace(obj, **{head: replace_path(getattr(obj, head), rest, value) if rest else value})


def _check_name(name: str) -> None:
    """Refuse a parameter name the pipeline would not understand."""
    group, _, rest = name.partition(".")
    if group == "campaign":
        known = {f.name for f in fields(CampaignSpec)} - {"seed", "excitation"}
        exc = {f"excitation.{f.name}" for f in fields(WhiteNoiseExcitation)}
        if rest not in known | exc:
            raise ValueError(
                f"unknown parameter {name!r}: campaign fields are {sorted(known | exc)} "
                "(the seed is derived per point, never varied)"
            )
    elif group in STAGE_DEFAULTS:
        if rest not in STAGE_DEFAULTS[group]:
            raise ValueError(
                f"unknown parameter {name!r}: {group} settings are {sorted(STAGE_DEFAULTS[group])}"
            )
    elif group == "params":
        _params_leaf(rest)
    else:
        raise ValueError(
            f"unknown parameter {name!r}: names start with campaign., identify., design., "
            "closed_loop. or params."
        )


@dataclass(frozen=True)
class Parameter:
    """One varied setting: a list of ``values`` or a range ``[low, high)``.

    A grid takes every value; random and Latin-hypercube sampling map a uniform number
    ``u`` in ``[0, 1)`` to ``values[floor(u k)]`` or to ``low + u (high - low)`` (in
    ``log10`` when ``log``; rounded when ``integer``). With ``relative`` (``params.``
    numbers only) a value is a factor of the field's default: the sweep follows a changed
    default instead of restating it (``params.roving.mass_fraction`` at 0 .. 3x).
    """

    name: str
    values: tuple = ()
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    relative: bool = False

    def __post_init__(self) -> None:
        _check_name(self.name)
        if self.relative:
            base = (
                _params_leaf(self.name.removeprefix("params."))
                if self.name.startswith("params.")
                else None
            )
            if base is None or not _is_real(base) or _is_bool(base):
                raise ValueError(
                    f"parameter {self.name!r}: relative values need a params. field with a "
                    f"numeric default, got default {base!r}"
                )
            if self.integer:
                raise ValueError(
                    f"parameter {self.name!r}: relative and integer exclude each other"
                )
        object.__setattr__(self, "values", tuple(self.values))
        has_range = self.low is not None or self.high is not None
        if bool(self.values) == has_range:
            raise ValueError(f"parameter {self.name!r}: give either values or low and high")
        if has_range:
            if self.low is None or self.high is None:
                raise ValueError(f"parameter {self.name!r}: a range needs both low and high")
            if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
                raise ValueError(
                    f"parameter {self.name!r}: bad range, need finite low < high, "
                    f"got low={self.low}, high={self.high}"
                )
            if self.log and self.low <= 0:
                raise ValueError(
                    f"parameter {self.name!r}: log range needs low > 0, got {self.low}"
                )
        elif len({json.dumps(v) for v in self.values}) != len(self.values):
            raise ValueError(f"parameter {self.name!r}: values repeat: {list(self.values)}")

    def at(self, u: float) -> object:
        """The value at the uniform coordinate ``u`` in ``[0, 1)``."""
        if self.values:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        lo, hi = (
            (math.log10(self.low), math.log10(self.high)) if self.log else (self.low, self.high)
        )
        x = lo + u * (hi - lo)
        x = 10.0**x if self.log else x
        return round(x) if self.integer else float(x)


@dataclass(frozen=True)
class Point:
    """One point of a sweep: its index, its campaign seed and the varied values."""

    index: int
    seed: int
    values: dict[str, object]


@dataclass(frozen=True)
class SweepSpec:
    """A sweep over campaign fields, identification settings and physical parameters.

    Parameters
    ----------
    parameters : tuple of Parameter
        The varied settings (``campaign.FIELD``, ``identify.SETTING``,
        ``design.SETTING``, ``closed_loop.SETTING``, ``params.PATH``).
    sampling : {"grid", "random", "lhs"}
        Cartesian product of the values, independent uniform draws, or a Latin hypercube
        (:class:`scipy.stats.qmc.LatinHypercube`).
    n_points : int
        Points of a random or Latin-hypercube sweep (a grid has one per combination).
    replicates : int
        Repeats of every grid combination or draw, each with its own derived seed
        (Monte Carlo over noise and excitation).
    pipeline : tuple of str
        Stages of :data:`PIPELINE` in its order, each with what it needs
        (:func:`~cvip_sim.sweep.stages.check_pipeline`); default campaign -> identify.
    metrics : tuple of str
        Figures to keep, from :data:`METRICS`, each produced by a stage in ``pipeline``.
    campaign, identify, params : dict
        Base campaign fields, identification settings, fixed parameter overrides.
    design, closed_loop : dict
        Base settings of those stages (:data:`~cvip_sim.sweep.stages.DESIGN_DEFAULTS`,
        :data:`~cvip_sim.sweep.stages.CLOSED_LOOP_DEFAULTS`).
    seed : int
        The sweep seed; point ``i``'s seeds derive from ``(seed, i)``.
    figure : dict
        ``{"x": PARAMETER, "y": METRIC or [METRIC, ...], "group": PARAMETER}`` (group
        optional; several metrics are drawn as curves on one axis; ``ylabel`` optional):
        the figure
        ``cvip-sim sweep`` writes next to the table; empty for none.
    """

    parameters: tuple[Parameter, ...] = ()
    sampling: str = "grid"
    n_points: int = 0
    replicates: int = 1
    pipeline: tuple[str, ...] = PIPELINE[:2]
    metrics: tuple[str, ...] = ("vaf_min", "vaf_median")
    campaign: dict[str, Any] | None = None  # a dict after __post_init__
    identify: dict[str, Any] | None = None  # a dict after __post_init__
    params: dict[str, Any] | None = None  # a dict after __post_init__
    seed: int = 0
    figure: dict[str, Any] | None = None  # a dict after __post_init__
    design: dict[str, Any] | None = None  # a dict after __post_init__
    closed_loop: dict[str, Any] | None = None  # a dict after __post_init__

    def __post_init__(self) -> None:
        for key in ("campaign", "identify", "params", "figure", "design", "closed_loop"):
            object.__setattr__(self, key, dict(getattr(self, key) or {}))
        object.__setattr__(self, "parameters", tuple(self.parameters))
        object.__setattr__(self, "pipeline", tuple(self.pipeline))
        object.__setattr__(self, "metrics", tuple(self.metrics))
        if self.sampling not in SAMPLINGS:
            raise ValueError(f"sampling must be one of {SAMPLINGS}, got {self.sampling!r}")
        for stage in STAGE_DEFAULTS:
            _check_types(getattr(self, stage), STAGE_TYPES[stage], stage)
        check_pipeline(self.pipeline, {**STAGE_DEFAULTS["design"], **self.design}["model"])
        for m in self.metrics:
            if m not in METRICS:
                raise ValueError(f"unknown metric {m!r}; known: {sorted(METRICS)}")
            if METRICS[m] not in self.pipeline:
                raise ValueError(f"metric {m!r} needs the {METRICS[m]!r} stage in the pipeline")
        names = [p.name for p in self.parameters]
        if len(set(names)) != len(names):
            raise ValueError(f"parameters repeat: {names}")
        if self.sampling == "grid":
            ranged = [p.name for p in self.parameters if not p.values]
            if ranged:
                raise ValueError(f"a grid needs values, not ranges, for {ranged}")
        elif self.n_points < 1:
            raise ValueError(
                f"n_points must be >= 1 for {self.sampling} sampling, got {self.n_points}"
            )
        if self.replicates < 1:
            raise ValueError(f"replicates must be >= 1, got {self.replicates}")
        if self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed}")
        _check_types(self.figure, _FIGURE_TYPES, "figure")
        if self.figure:
            if not {"x", "y"} <= set(self.figure):
                raise ValueError("figure needs x (a parameter) and y (a metric)")
            for key in ("x", "group"):
                if key in self.figure and self.figure[key] not in names:
                    raise ValueError(
                        f"figure.{key} {self.figure[key]!r} is not a parameter: {names}"
                    )
            ys = [self.figure["y"]] if _is_str(self.figure["y"]) else self.figure["y"]
            for y in ys:
                if y not in self.metrics:
                    raise ValueError(f"figure.y {y!r} is not a kept metric: {list(self.metrics)}")
        if "seed" in self.campaign:
            raise ValueError(
                "campaign.seed is derived per point from the sweep seed; leave it out"
            )
        for path in self.params:
            _params_leaf(path)
        # Every point's campaign spec and parameter set must build: a bad value in a
        # varied field (a position out of range, a negative duration) is refused now,
        # not as a failed point after hours.
        for i in range(len(self)):
            pt = self.point(i)
            self.campaign_spec(pt)
            self.platform_params(pt)
            check_pipeline(self.pipeline, self.settings(pt, "design")["model"])
            for stage in ("identify", "closed_loop"):
                self.settings(pt, stage)

    # -- points ----------------------------------------------------------------------
    def _n_designs(self) -> int:
        if self.sampling == "grid":
            return math.prod(len(p.values) for p in self.parameters)
        return self.n_points

    def __len__(self) -> int:
        return self._n_designs() * self.replicates

    def _unit(self, design: int) -> np.ndarray:
        d = len(self.parameters)
        if self.sampling == "random":
            # One seed sequence per design point: point i never depends on n_points.
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, design, 1]))
            return rng.random(d)
        from scipy.stats import qmc

        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 2]))
        return qmc.LatinHypercube(d=d, seed=rng).random(self.n_points)[design]

    def point(self, index: int) -> Point:
        """Point ``index`` (``0 <= index < len(self)``): a pure function of the spec."""
        if not (_is_int(index) and 0 <= index < len(self)):
            raise IndexError(f"point index must be in 0..{len(self) - 1}, got {index!r}")
        design = int(index) // self.replicates
        if self.sampling == "grid":
            combo = next(
                itertools.islice(
                    itertools.product(*(p.values for p in self.parameters)), design, None
                )
            )
            values = dict(zip((p.name for p in self.parameters), combo, strict=True))
        else:
            u = self._unit(design) if self.parameters else np.empty(0)
            values = {p.name: p.at(float(x)) for p, x in zip(self.parameters, u, strict=True)}
        seed = int(np.random.SeedSequence([self.seed, int(index)]).generate_state(1)[0])
        return Point(int(index), seed, values)

    def points(self) -> list[Point]:
        """Every point, in index order."""
        return [self.point(i) for i in range(len(self))]

    def campaign_spec(self, point: Point) -> CampaignSpec:
        """The campaign of ``point``: base fields, varied fields, derived seed."""
        data = {k: v for k, v in self.campaign.items()}
        exc = dict(data.pop("excitation", {}) or {})
        for name, value in point.values.items():
            group, _, rest = name.partition(".")
            if group != "campaign":
                continue
            if rest.startswith("excitation."):
                exc[rest.removeprefix("excitation.")] = value
            else:
                data[rest] = value
        if exc:
            data["excitation"] = exc
        return CampaignSpec.from_dict({**data, "seed": point.seed})

    def settings(self, point: Point, stage: str) -> dict[str, Any]:
        """The settings of ``stage`` (identify, design, closed_loop) at ``point``:
        defaults, then the spec's base table, then the varied values."""
        if stage not in STAGE_DEFAULTS:
            raise ValueError(f"stage must be one of {sorted(STAGE_DEFAULTS)}, got {stage!r}")
        out = {**STAGE_DEFAULTS[stage], **getattr(self, stage)}
        for name, value in point.values.items():
            if name.startswith(f"{stage}."):
                out[name.removeprefix(f"{stage}.")] = value
        _check_types(out, STAGE_TYPES[stage], stage)
        return out

    def identify_settings(self, point: Point) -> dict[str, Any]:
        """The identification settings of ``point`` (defaults, base, varied)."""
        return self.settings(point, "identify")

    def platform_params(self, point: Point):
        """The :class:`~cvip_sim.sim.params.PlatformParams` of ``point``, or ``None`` (default)."""
        overrides = dict(self.params)
        relative = {p.name for p in self.parameters if p.relative}
        for n, v in point.values.items():
            if n.startswith("params."):
                path = n.removeprefix("params.")
                overrides[path] = v * _params_leaf(path) if n in relative else v
        if not overrides:
            return None
        from cvip_sim.sim.params import PlatformParams

        params = PlatformParams()
        for path, value in overrides.items():
            params = replace_path(params, path, value)
        return params

    # -- files -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (TOML/JSON-ready); :meth:`from_dict` reads it back."""
        params = []
        for p in self.parameters:
            d: dict[str, Any] = {"name": p.name}
            if p.values:
                d["values"] = list(p.values)
            else:
                d.update(low=p.low, high=p.high, log=p.log, integer=p.integer)
            if p.relative:
                d["relative"] = True
            params.append(d)
        return {
            "seed": self.seed,
            "sampling": self.sampling,
            "n_points": self.n_points,
            "replicates": self.replicates,
            "pipeline": list(self.pipeline),
            "metrics": list(self.metrics),
            "campaign": dict(self.campaign),
            "identify": dict(self.identify),
            "params": dict(self.params),
            "parameters": params,
            "figure": dict(self.figure),
            "design": dict(self.design),
            "closed_loop": dict(self.closed_loop),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SweepSpec:
        """Build a spec from plain data, checking every key's type first.

        Raises
        ------
        TypeError
            A value of the wrong type; the message names the key, the value and the type.
        ValueError
            An unknown key or parameter name, a bad range, an empty or repeating list.
        """
        if not isinstance(data, Mapping):
            raise TypeError(f"sweep spec must be a mapping, got {type(data).__name__}")
        _check_types(data, _TOP_TYPES, "sweep spec")
        data = dict(data)
        if "campaign" in data:
            known = {f.name for f in fields(CampaignSpec)}
            unknown = sorted(set(data["campaign"]) - known)
            if unknown:
                raise ValueError(f"unknown campaign keys {unknown}; known: {sorted(known)}")
        params = []
        for i, p in enumerate(data.pop("parameters", [])):
            _check_types(p, _PARAMETER_TYPES, f"parameters[{i}]")
            if "name" not in p:
                raise ValueError(f"parameters[{i}] needs a name")
            params.append(Parameter(**p))
        return cls(parameters=tuple(params), **data)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the spec as TOML or JSON (by suffix), atomically."""
        return write_spec_file(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SweepSpec:
        """Read a spec from TOML or JSON (by suffix)."""
        return cls.from_dict(read_spec_file(path))

    def fingerprint(self) -> str:
        """Canonical JSON of the spec: a results file resumes only with the same one."""
        return json.dumps(self.to_dict(), sort_keys=True)
