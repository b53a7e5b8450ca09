"""The specification of a roving-sensor campaign (thesis 2-2-1, 2-2-2, 2-2-9).

A :class:`CampaignSpec` says everything needed to reproduce a campaign: which positions
the roving triad visits, which phases run at each position, for how long, with which
excitation, on which table configuration, with which roving-sensor mass, sensor noise and
seed. It is saved to and loaded from TOML or JSON, and stored verbatim in the dataset.
"""

from __future__ import annotations

import numbers
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from cvip_sim.experiments.excitation import PHASE_KINDS, WhiteNoiseExcitation
from cvip_sim.experiments.spec_file import read_spec_file, write_spec_file

#: Roving positions of the rig (Figure 2-7): 2..7 on the table top, 8..14 on the payload.
ROVING_POSITIONS: tuple[int, ...] = tuple(range(2, 15))
TABLE_CONFIGS: tuple[str, ...] = ("tightened", "loose", "rigid")


def _is_int(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _is_sequence_of(value: object, test) -> bool:
    # A string is a sequence of characters: {"positions": "23"} must not become (2, 3).
    return isinstance(value, (list, tuple)) and all(test(v) for v in value)


#: What every spec key must be, as (test, description); checked before any value is used.
_SPEC_TYPES: dict[str, tuple] = {
    "positions": (lambda v: _is_sequence_of(v, _is_int), "a list of integers"),
    "phases": (lambda v: _is_sequence_of(v, lambda x: isinstance(x, str)), "a list of strings"),
    "duration": (_is_real, "a number (seconds)"),
    "settle": (_is_real, "a number (seconds)"),
    "sample_rate": (_is_real, "a number (Hz)"),
    "table": (lambda v: isinstance(v, str), "a string"),
    "roving_mass": (lambda v: v is None or _is_real(v), "a number (kg) or absent"),
    "sensor_noise": (lambda v: isinstance(v, (bool, np.bool_)), "true or false"),
    "signal_chain": (lambda v: isinstance(v, (bool, np.bool_)), "true or false"),
    "seed": (_is_int, "an integer"),
    "excitation_per_experiment": (lambda v: isinstance(v, (bool, np.bool_)), "true or false"),
}
_EXCITATION_TYPE = (_is_real, "a number")


def _type_error(key: str, value: object, expected: str) -> TypeError:
    return TypeError(
        f"campaign spec key {key!r}: expected {expected}, got {value!r} ({type(value).__name__})"
    )


def parse_positions(text: str) -> tuple[int, ...]:
    """Parse ``"2-7"``, ``"2,5,8-10"`` or ``"8"`` into a tuple of positions."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            start = int(lo)
            stop = int(hi) if sep else start
        except ValueError:
            raise ValueError(f"positions: cannot parse {part!r} in {text!r}") from None
        if stop < start:
            raise ValueError(f"positions: range {part!r} runs backwards")
        out.extend(range(start, stop + 1))
    if not out:
        raise ValueError(f"positions: {text!r} names no position")
    return tuple(out)


@dataclass(frozen=True)
class CampaignSpec:
    """A roving-sensor identification campaign.

    Parameters
    ----------
    positions : tuple of int
        Roving positions visited, each in 2..14 (default all 13, thesis J = 13).
    phases : tuple of str
        Phases run at every position, from ``"all"``, ``"piezo"``, ``"voice_coil"``
        (default the thesis' three, 2-2-9).
    duration : float
        Recorded seconds per phase (default 60 s: 40 s train, 20 s validation).
    settle : float
        Seconds simulated and discarded before each record, so filter and charge-amplifier
        transients have died out (the thesis waited "a few minutes" for the same reason).
    sample_rate : float
        Experiment data rate, Hz (1 kHz in the thesis).
    excitation : WhiteNoiseExcitation
        White noise per actuator kind, partly correlated within a kind.
    table : str
        Shaker-table configuration: ``"tightened"`` (thesis default), ``"loose"``, ``"rigid"``.
    roving_mass : float or None
        Mass of the roving triad, kg; ``None`` takes the parameter set's realistic default,
        ``0`` is the ideal case of an unchanged plant (thesis 2-2-9, Step 2).
    sensor_noise : bool
        Add sensor and ADC noise (False gives noise-free data).
    signal_chain : bool
        Pass inputs and outputs through the AD/DA chain (filters, delay, quantisation).
    seed : int
        Seed of the excitation and of the noise; the same seed reproduces the campaign.
    excitation_per_experiment : bool
        Give every experiment an input record of its own (default False: one record per
        phase for every position, the thesis' campaign). Each record's seed is derived
        from ``seed``, the position and the phase, never drawn, so the campaign stays
        reproducible from ``seed``; ``ident`` identifies such campaigns as well.

    Notes
    -----
    By default the input record of a phase depends only on ``seed`` and the phase, never
    on the position: the thesis assumes the same input sequence for every experiment
    (2-2-2) and notes that it is not necessary, hence ``excitation_per_experiment``.
    """

    positions: tuple[int, ...] = ROVING_POSITIONS
    phases: tuple[str, ...] = ("all", "piezo", "voice_coil")
    duration: float = 60.0
    settle: float = 1.0
    sample_rate: float = 1000.0
    excitation: WhiteNoiseExcitation = field(default_factory=WhiteNoiseExcitation)
    table: str = "tightened"
    roving_mass: float | None = None
    sensor_noise: bool = True
    signal_chain: bool = True
    seed: int = 0
    excitation_per_experiment: bool = False

    def __post_init__(self) -> None:
        for key, (ok, expected) in _SPEC_TYPES.items():
            value = getattr(self, key)
            if not ok(value):
                raise _type_error(key, value, expected)
        positions = tuple(int(p) for p in self.positions)
        bad = [p for p in positions if p not in ROVING_POSITIONS]
        if bad or not positions:
            raise ValueError(f"positions must be non-empty and within 2..14, got {positions}")
        if len(set(positions)) != len(positions):
            raise ValueError(f"positions must not repeat, got {positions}")
        object.__setattr__(self, "positions", positions)
        phases = tuple(self.phases)
        unknown = [p for p in phases if p not in PHASE_KINDS]
        if unknown or not phases:
            raise ValueError(f"phases must be a non-empty subset of {sorted(PHASE_KINDS)}")
        if len(set(phases)) != len(phases):
            raise ValueError(f"phases must not repeat, got {phases}")
        object.__setattr__(self, "phases", phases)
        for name in ("duration", "sample_rate"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not (np.isfinite(self.settle) and self.settle >= 0):
            raise ValueError(f"settle must be a number >= 0, got {self.settle}")
        if round(self.duration * self.sample_rate) < 1:
            raise ValueError("duration * sample_rate must give at least one sample")
        if not isinstance(self.excitation, WhiteNoiseExcitation):
            raise TypeError("excitation must be a WhiteNoiseExcitation")
        if self.table not in TABLE_CONFIGS:
            raise ValueError(f"table must be one of {TABLE_CONFIGS}, got {self.table!r}")
        if self.roving_mass is not None and not (
            np.isfinite(self.roving_mass) and self.roving_mass >= 0
        ):
            raise ValueError(f"roving_mass must be None or >= 0 kg, got {self.roving_mass}")
        if self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed}")

    @property
    def n_samples(self) -> int:
        """Samples per recorded phase."""
        return round(self.duration * self.sample_rate)

    @property
    def n_settle(self) -> int:
        """Samples simulated and discarded before each record."""
        return round(self.settle * self.sample_rate)

    def experiment_keys(self) -> list[tuple[int, str]]:
        """All ``(position, phase)`` pairs of the campaign, in run order."""
        return [(p, ph) for p in self.positions for ph in self.phases]

    def input_record(self, phase: str, position: int | None = None) -> np.ndarray:
        """Return the ``(n_settle + n_samples, 6)`` input of ``phase`` (at ``position``).

        By default the record depends on ``seed`` and ``phase`` only (one child seed per
        phase), so every position gets the same input (thesis 2-2-2) and ``position``
        is not needed. With ``excitation_per_experiment`` it depends on the position too
        (seed ``[seed, position, phase, 2]``; the noise of :mod:`.campaign` uses
        ``[..., 1]``), and ``position`` is required.

        Raises
        ------
        KeyError
            If ``phase`` or ``position`` is not in the campaign.
        ValueError
            If ``position`` is missing with ``excitation_per_experiment``.
        """
        if phase not in self.phases:
            raise KeyError(f"phase {phase!r} is not in this campaign's phases {self.phases}")
        if position is not None and position not in self.positions:
            raise KeyError(f"position {position} is not in this campaign's {self.positions}")
        child = list(PHASE_KINDS).index(phase)
        if not self.excitation_per_experiment:
            rng = np.random.default_rng([self.seed, child])
        elif position is None:
            raise ValueError(
                "position is required: with excitation_per_experiment every experiment "
                "has an input record of its own"
            )
        else:
            # Never 0 in the last word: SeedSequence ignores trailing zeros, so the tag
            # keeps this stream apart from the shared one and from the noise (tag 1).
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, position, child, 2]))
        return self.excitation.generate(self.n_settle + self.n_samples, phase, rng)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (TOML/JSON-ready; ``roving_mass=None`` and
        ``excitation_per_experiment=False`` are left out)."""
        d = asdict(self)
        d["positions"] = list(self.positions)
        d["phases"] = list(self.phases)
        if d["roving_mass"] is None:
            del d["roving_mass"]
        if not d["excitation_per_experiment"]:
            # Left out when off, so the spec (and the files that store it) of a thesis
            # campaign reads as it did before the option existed: resumes still match.
            del d["excitation_per_experiment"]
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CampaignSpec:
        """Build a spec from :meth:`to_dict` output.

        Raises
        ------
        ValueError
            On unknown keys, or a value of the right type out of range.
        TypeError
            On a value of the wrong type (``{"positions": "23"}``, ``{"duration": "5"}``,
            ``{"sensor_noise": "no"}``); the message names the key, the value and the
            expected type.
        """
        if not isinstance(data, dict):
            raise TypeError(f"campaign spec must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown campaign spec keys {unknown}; known: {sorted(known)}")
        data = dict(data)
        if "excitation" in data:
            exc = data["excitation"]
            exc_known = {f.name for f in fields(WhiteNoiseExcitation)}
            if not isinstance(exc, dict) or set(exc) - exc_known:
                raise ValueError(f"excitation must be a table with keys from {sorted(exc_known)}")
            ok, expected = _EXCITATION_TYPE
            for key, value in exc.items():
                if not ok(value):
                    raise _type_error(f"excitation.{key}", value, expected)
            data["excitation"] = WhiteNoiseExcitation(**exc)
        return cls(**data)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the spec as TOML (``.toml``) or JSON (``.json``), atomically."""
        return write_spec_file(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> CampaignSpec:
        """Read a spec written by :meth:`save` (TOML or JSON, by suffix)."""
        return cls.from_dict(read_spec_file(path))
