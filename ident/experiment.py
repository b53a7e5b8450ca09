"""The in-memory form of one sensor-roving experiment (thesis 2-2-2, Eq. 2-4).

Every function in ``ident`` that consumes measured data takes a sequence of
:class:`RovingExperiment`. The dataset reader (``ident.data``) returns them, the simulator
produces them, and lab data can be wrapped in them directly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ident.arrays import as_2d


@dataclass(frozen=True)
class RovingExperiment:
    """One experiment of a roving campaign: the data of thesis Eq. (2-4) for one ``j``.

    Parameters
    ----------
    u : array_like, shape (N, m)
        Input sequence: in the thesis the same for every experiment of a campaign phase
        (2-2-2); ``ident`` also takes an input record per experiment (issue 16, item 5).
        Use ``m = 0`` columns for an output-only experiment.
    y_ref : array_like, shape (N, l0)
        Reference-pool outputs ``y_0`` (fixed sensors, present in every experiment).
    y_rov : array_like, shape (N, lj)
        Roving outputs ``y_j`` of the sensor mounted during this experiment.
    position : int
        Roving sensor position (thesis Figure 2-7 numbering, 2..14 on the rig).
    phase : str
        Which actuators were excited, e.g. ``"all"``, ``"piezo"``, ``"voice_coil"``.
    sample_rate : float
        Samples per second.
    input_names, ref_names, rov_names : tuple of str
        Channel names; default ``u1..``, ``ref1..``, ``rov1..``.
    input_units, ref_units, rov_units : tuple of str
        SI units per channel; default empty strings.

    The arrays are copied and made read-only, so the caller's arrays are never aliased.
    """

    u: np.ndarray
    y_ref: np.ndarray
    y_rov: np.ndarray
    position: int = 0
    phase: str = "all"
    sample_rate: float = 1000.0
    input_names: tuple[str, ...] = field(default=())
    ref_names: tuple[str, ...] = field(default=())
    rov_names: tuple[str, ...] = field(default=())
    input_units: tuple[str, ...] = field(default=())
    ref_units: tuple[str, ...] = field(default=())
    rov_units: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        u = as_2d(self.u, "u", min_columns=0, read_only=True)
        y_ref = as_2d(self.y_ref, "y_ref", read_only=True)
        y_rov = as_2d(self.y_rov, "y_rov", min_columns=0, read_only=True)
        n = y_ref.shape[0]
        if u.shape[0] != n and not (u.shape[1] == 0 and u.shape[0] in (0, n)):
            raise ValueError(f"u has {u.shape[0]} samples but y_ref has {n}")
        if u.shape[1] == 0:
            u = np.zeros((n, 0))
            u.setflags(write=False)
        if y_rov.shape[0] != n:
            raise ValueError(f"y_rov has {y_rov.shape[0]} samples but y_ref has {n}")
        if not (np.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ValueError(f"sample_rate must be a positive number, got {self.sample_rate}")
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "y_ref", y_ref)
        object.__setattr__(self, "y_rov", y_rov)
        for attr, prefix, width in (
            ("input_names", "u", u.shape[1]),
            ("ref_names", "ref", y_ref.shape[1]),
            ("rov_names", "rov", y_rov.shape[1]),
        ):
            names = tuple(getattr(self, attr)) or tuple(f"{prefix}{i + 1}" for i in range(width))
            if len(names) != width:
                raise ValueError(f"{attr} has {len(names)} names for {width} channels")
            object.__setattr__(self, attr, names)
        for attr, width in (
            ("input_units", u.shape[1]),
            ("ref_units", y_ref.shape[1]),
            ("rov_units", y_rov.shape[1]),
        ):
            units = tuple(getattr(self, attr)) or ("",) * width
            if len(units) != width:
                raise ValueError(f"{attr} has {len(units)} units for {width} channels")
            object.__setattr__(self, attr, units)

    @property
    def n_samples(self) -> int:
        """Number of samples ``N``."""
        return self.y_ref.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.u.shape[1]

    @property
    def l0(self) -> int:
        """Number of reference outputs."""
        return self.y_ref.shape[1]

    @property
    def lj(self) -> int:
        """Number of roving outputs."""
        return self.y_rov.shape[1]

    def segment(self, start: int, stop: int) -> RovingExperiment:
        """Return samples ``start:stop`` as a new experiment (e.g. train/validation split)."""
        if not 0 <= start < stop <= self.n_samples:
            raise ValueError(
                f"segment [{start}, {stop}) is not inside [0, {self.n_samples}) samples"
            )
        return RovingExperiment(
            u=self.u[start:stop],
            y_ref=self.y_ref[start:stop],
            y_rov=self.y_rov[start:stop],
            position=self.position,
            phase=self.phase,
            sample_rate=self.sample_rate,
            input_names=self.input_names,
            ref_names=self.ref_names,
            rov_names=self.rov_names,
            input_units=self.input_units,
            ref_units=self.ref_units,
            rov_units=self.rov_units,
        )


def check_campaign(experiments: Sequence[RovingExperiment]) -> tuple[int, int, int]:
    """Check that experiments can be merged; return ``(m, l0, lj)``.

    All experiments must share the input and reference channel counts and the roving
    channel count (thesis 2-2-2 assumes equal ``lj``).
    """
    if len(experiments) == 0:
        raise ValueError("experiments must hold at least one RovingExperiment")
    for k, e in enumerate(experiments):
        if not isinstance(e, RovingExperiment):
            raise TypeError(f"experiments[{k}] is {type(e).__name__}, expected RovingExperiment")
    first = experiments[0]
    for k, e in enumerate(experiments[1:], start=1):
        for what in ("m", "l0", "lj"):
            if getattr(e, what) != getattr(first, what):
                raise ValueError(
                    f"experiments[{k}] has {what}={getattr(e, what)}, "
                    f"but experiments[0] has {what}={getattr(first, what)}"
                )
    return first.m, first.l0, first.lj
