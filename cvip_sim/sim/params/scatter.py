"""Manufacturing scatter: seeded small deviations from the ideal three-fold symmetry.

A real rig is never exactly C3-symmetric: rods, springs and stacks differ by a few
percent, holes sit a fraction of a millimetre off, coils are mounted a fraction of a
degree askew. The ideal model has exactly degenerate mode pairs (table x/y, the tilts)
and exactly zero observability of some modes from the centre triad (the table twist);
the thesis' rig had neither (Table 2-3, Step 4: a mode at position 8 the reference pool
misses, but weakly, not exactly). :class:`ScatterParams` draws the deviations from one
seed, so a scattered rig is as reproducible as the ideal one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cvip_sim.sim.params.base import _check_nonnegative

__all__ = ["ScatterDraws", "ScatterParams"]


@dataclass(frozen=True)
class ScatterDraws:
    """The deviations one :class:`ScatterParams` gives (all zero when scatter is off).

    Attributes
    ----------
    suspension_factors : ndarray (6,)
        Multipliers of the table suspension stiffness and damping (x, y, z, rx, ry, rz).
    elastic_centre : ndarray (2,)
        (x, y) offset of the table suspension's elastic centre, m.
    passive_factors : ndarray (3,)
        Multipliers of the passive layer's z, rx, ry stiffness and damping.
    stack_factors : ndarray (3,)
        Multipliers of each stack's axial stiffness and damping.
    stack_angles_deg, stack_radii : ndarray (3,)
        Azimuth (deg) and radius (m) offsets of each stack's mounting points.
    coil_angles_deg, coil_inclinations_deg : ndarray (3,)
        Azimuth and inclination offsets of each voice coil, deg.
    coil_radii : ndarray (3,)
        Radius offset of each voice coil's attachment point, m.
    coil_factors : ndarray (3,)
        Multipliers of each coil's force constant.
    """

    suspension_factors: np.ndarray
    elastic_centre: np.ndarray
    passive_factors: np.ndarray
    stack_factors: np.ndarray
    stack_angles_deg: np.ndarray
    stack_radii: np.ndarray
    coil_angles_deg: np.ndarray
    coil_inclinations_deg: np.ndarray
    coil_radii: np.ndarray
    coil_factors: np.ndarray


@dataclass(frozen=True)
class ScatterParams:
    """Seeded manufacturing deviations of stiffnesses, mount positions and angles.

    Each deviation is an independent Gaussian draw with the standard deviation below;
    ``ScatterParams.off()`` (all zero) gives the exactly symmetric rig for symmetry
    studies. The draws come from ``numpy.random.default_rng(seed)`` in a fixed order, so
    a given seed always gives the same rig, whatever the magnitudes.

    Attributes
    ----------
    seed : int
        0 (the default rig).
    relative : float
        0.01: relative standard deviation of every stiffness (table suspension per
        direction, passive layer per direction, each stack) and of each coil's force
        constant (assumption: 1 % is a usual tolerance of machined flexures, rods and
        PZT stacks of one batch). Damping scales with the stiffness.
    position : float
        0.3e-3 m: standard deviation of the stack and coil mounting points (radius) and
        of the table's elastic centre (x, y) (assumption: drilled holes and bolted rods).
    angle_deg : float
        0.5 deg: standard deviation of the stack and coil azimuths and of the coils'
        inclination (assumption).

    Notes
    -----
    Why on by default: the simulator should reproduce the rig's identification results
    (issue 17), and the rig's mode pairs were split and its weakly observable modes weak
    rather than exactly invisible. The accelerometer mounts are not scattered: the
    identification's rigid-body geometry (:func:`cvip_sim.sim.model.mount_geometry_of`)
    would no longer describe the model, which is a separate study. The physical targets
    (piston, tilt, stack and table modes) are derived for the nominal rig; with the
    default scatter they move by about ``relative / 2`` (0.5 %), inside every tolerance
    of tests/test_model_*.py, which also check them with scatter off.
    """

    seed: int = 0
    relative: float = 0.01
    position: float = 0.3e-3
    angle_deg: float = 0.5

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"ScatterParams.seed must be an int >= 0, got {self.seed!r}")
        _check_nonnegative(self, "relative", "position", "angle_deg")
        if self.relative >= 0.2:
            raise ValueError(
                f"ScatterParams.relative must be < 0.2 (small deviations), got {self.relative!r}"
            )

    @classmethod
    def off(cls) -> ScatterParams:
        """No scatter: the exactly three-fold symmetric rig."""
        return cls(relative=0.0, position=0.0, angle_deg=0.0)

    @property
    def active(self) -> bool:
        """True if any deviation is non-zero."""
        return max(self.relative, self.position, self.angle_deg) > 0.0

    def draws(self) -> ScatterDraws:
        """The deviations of this seed and these magnitudes (see :class:`ScatterDraws`)."""
        z = np.random.default_rng(self.seed).standard_normal(32)
        rel, pos, ang = self.relative, self.position, self.angle_deg

        def factors(v: np.ndarray) -> np.ndarray:
            # Clipped at 3 sigma so that a stiffness can never reach zero.
            return 1.0 + rel * np.clip(v, -3.0, 3.0)

        out = ScatterDraws(
            suspension_factors=factors(z[0:6]),
            elastic_centre=pos * z[6:8],
            passive_factors=factors(z[8:11]),
            stack_factors=factors(z[11:14]),
            stack_angles_deg=ang * z[14:17],
            stack_radii=pos * z[17:20],
            coil_angles_deg=ang * z[20:23],
            coil_inclinations_deg=ang * z[23:26],
            coil_radii=pos * z[26:29],
            coil_factors=factors(z[29:32]),
        )
        for value in vars(out).values():
            value.setflags(write=False)
        return out
