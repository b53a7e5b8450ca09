"""Domain randomisation of the isolation tasks: payload mass, roving mass, table (thesis 3).

Per episode a :class:`PlantVariant` is drawn from the episode's generator (dm_control's
``task.random`` manner: the same episode seed gives the same plant) by
:class:`Randomisation`, and the plant of that variant is built (or taken from a small
cache, :class:`PlantCache`). What is randomised:

- the payload mass, scaled by ``U(0.8, 1.2)`` (thesis chapter 3: a controller must stay
  stable for payloads 20 % lighter or heavier than the one it was designed for); the
  top plate and both dummy masses scale together, their geometry kept (density changes,
  so the inertia scales with the mass);
- the mass of the roving accelerometer and its cable, welded at a payload mount
  (``roving_position``, mount 9 by default), ``U(0, 2 m_r)`` with ``m_r`` the thesis'
  one-percent estimate (2-2-9 Step 2: 0.067 kg): from the ideal massless sensor to a
  heavy sensor with its cable;
- the table suspension, ``"tightened"`` or ``"loose"`` with equal probability (the two
  nut settings of :class:`cvip_sim.sim.params.PlatformParams`). ``"rigid"`` is not
  offered: a rigid table is welded to the world, the voice coils cannot move it, so
  there is nothing to isolate (and the ``"full"`` observation would lose 6 joints).

Cost (``benchmarks/bench_task_reset.py``, this machine under load): a reset that builds a
new variant takes 22 ms against 3 ms for the nominal task's reset (``Plant`` about 5.5 ms,
``PlantBatch`` 8.5 ms, the rest their first steps' set-up), 0.4 % of a default 10 s
episode's stepping (5 s); a cached variant resets in 3.1 ms. So every distinct variant
is built when it is first drawn and kept in a small LRU cache (repeated seeds and fixed
options hit it); a fixed grid of pre-built variants would have coarsened the payload
range for no measurable gain.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from cvip_sim.sim.plant import Plant
from envs.physics import PlantBatch

__all__ = [
    "RANDOMISATION_OPTIONS",
    "PlantCache",
    "PlantVariant",
    "Randomisation",
    "build_variant_plant",
    "check_variant_options",
]

#: Reset options of a randomised task: key -> what it fixes.
RANDOMISATION_OPTIONS: dict[str, str] = {
    "payload_scale": "float > 0: payload mass / nominal payload mass this episode",
    "roving_mass": "float >= 0: mass of the roving sensor and its cable, kg",
    "table": "'tightened' or 'loose': table suspension this episode",
}
#: Table suspensions a variant may have (``"rigid"`` cannot be shaken, see the module).
VARIANT_TABLES: tuple[str, ...] = ("tightened", "loose")


@dataclass(frozen=True)
class PlantVariant:
    """One episode's plant parameters (hashable: the plant cache's key).

    Attributes
    ----------
    payload_scale : float
        Payload mass over the nominal payload mass (top plate and both dummies scaled).
    roving_mass : float
        Roving sensor plus cable mass at the randomisation's mount, kg.
    table : str
        ``"tightened"`` or ``"loose"``.
    """

    payload_scale: float = 1.0
    roving_mass: float = 0.0
    table: str = "tightened"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.payload_scale) and self.payload_scale > 0):
            raise ValueError(f"payload_scale must be finite and > 0, got {self.payload_scale!r}")
        if not (math.isfinite(self.roving_mass) and self.roving_mass >= 0):
            raise ValueError(f"roving_mass must be finite and >= 0 kg, got {self.roving_mass!r}")
        if self.table not in VARIANT_TABLES:
            raise ValueError(
                f"table must be one of {VARIANT_TABLES} (a rigid table cannot be shaken), "
                f"got {self.table!r}"
            )

    def as_dict(self) -> dict[str, Any]:
        """The variant as ``info`` carries it."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Randomisation:
    """What is drawn per episode, and from which ranges (see the module docstring).

    Parameters
    ----------
    payload_scale : tuple of 2 float
        Uniform range of the payload-mass factor (default 0.8 .. 1.2, thesis chapter 3).
    roving_mass : tuple of 2 float
        Uniform range of the roving sensor and cable mass, kg (default 0 .. 0.133 kg,
        twice the one-percent estimate of thesis 2-2-9 for the default platform).
    tables : tuple of str
        Table suspensions drawn with equal probability (subset of tightened, loose).
    roving_position : int
        Mount (2..14) carrying the roving mass; 8..14 are on the payload.

    Raises
    ------
    ValueError
        A range with low > high or outside the variant's limits; an empty or unknown
        table set.
    """

    payload_scale: tuple[float, float] = (0.8, 1.2)
    roving_mass: tuple[float, float] = (0.0, 0.133)
    tables: tuple[str, ...] = VARIANT_TABLES
    roving_position: int = 9

    def __post_init__(self) -> None:
        for name in ("payload_scale", "roving_mass"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"Randomisation.{name} must be (low, high), low <= high")
        # The variant's own checks on the range ends (payload > 0, mass >= 0).
        PlantVariant(self.payload_scale[0], self.roving_mass[0])
        if not self.tables or any(t not in VARIANT_TABLES for t in self.tables):
            raise ValueError(
                f"Randomisation.tables must be a non-empty subset of {VARIANT_TABLES}, "
                f"got {self.tables!r}"
            )
        if not (isinstance(self.roving_position, int) and 2 <= self.roving_position <= 14):
            raise ValueError(
                "Randomisation.roving_position must be a mount 2..14, got "
                f"{self.roving_position!r}"
            )

    def draw(self, rng: np.random.Generator, fixed: dict[str, Any] | None = None) -> PlantVariant:
        """This episode's variant: drawn from ``rng``, entries in ``fixed`` replacing draws.

        All three values are drawn whatever ``fixed`` holds, so fixing one leaves the
        generator's stream (the following episodes) unchanged.
        """
        drawn = {
            "payload_scale": float(rng.uniform(*self.payload_scale)),
            "roving_mass": float(rng.uniform(*self.roving_mass)),
            "table": self.tables[int(rng.integers(len(self.tables)))],
        }
        drawn.update({k: v for k, v in (fixed or {}).items() if k in RANDOMISATION_OPTIONS})
        return PlantVariant(**drawn)


def check_variant_options(options: dict[str, Any]) -> dict[str, Any]:
    """The randomisation entries of reset ``options``, type-checked (values as floats/str).

    Raises
    ------
    ValueError
        A ``payload_scale`` or ``roving_mass`` that is not a real number, or a value the
        :class:`PlantVariant` rejects (named).
    """
    out = {}
    for key in ("payload_scale", "roving_mass"):
        if key in options:
            value = options[key]
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ValueError(f"reset option {key!r} must be a number, got {value!r}")
            out[key] = float(value)
    if "table" in options:
        out["table"] = options["table"]
    PlantVariant(**out)  # range checks with the variant's messages
    return out


def build_variant_plant(nominal: Plant, variant: PlantVariant, roving_position: int) -> Plant:
    """``nominal``'s plant (parameters, chain, runaway bound) with ``variant`` applied.

    The payload's top plate and both dummy masses are scaled by ``payload_scale`` (their
    inertia follows, :class:`cvip_sim.sim.params.PayloadParams`); the roving body of
    ``roving_mass`` is welded at ``roving_position``.
    """
    p = nominal.params
    payload = dataclasses.replace(
        p.payload,
        top_mass=p.payload.top_mass * variant.payload_scale,
        dummy_mass=p.payload.dummy_mass * variant.payload_scale,
    )
    return Plant(
        dataclasses.replace(p, payload=payload),
        table=variant.table,
        roving_position=roving_position,
        roving_mass=variant.roving_mass,
        chain=nominal.chain,
        max_excursion=nominal.max_excursion,
    )


class PlantCache:
    """Plants and their one-copy physics per variant, least recently used dropped first.

    Parameters
    ----------
    nominal : Plant
        The plant whose parameters the variants change.
    roving_position : int
        Mount of the roving mass.
    size : int
        Variants kept (each holds an ``MjModel`` and its data, some 100 kB).
    """

    def __init__(self, nominal: Plant, roving_position: int, size: int = 8) -> None:
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f"size must be an int >= 1, got {size!r}")
        self.nominal = nominal
        self.roving_position = roving_position
        self.size = size
        self._store: OrderedDict[PlantVariant, tuple[Plant, PlantBatch]] = OrderedDict()
        self.builds = 0  # variants built so far (what a test or benchmark counts)

    def get(self, variant: PlantVariant) -> tuple[Plant, PlantBatch]:
        """The plant and physics of ``variant``, built on first use."""
        hit = self._store.get(variant)
        if hit is not None:
            self._store.move_to_end(variant)
            return hit
        plant = build_variant_plant(self.nominal, variant, self.roving_position)
        entry = (plant, PlantBatch(plant, 1))
        self.builds += 1
        self._store[variant] = entry
        if len(self._store) > self.size:
            self._store.popitem(last=False)
        return entry
