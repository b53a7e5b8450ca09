"""What every parameter module uses: standard gravity, field checks, shared formulas.

The checks raise ``ValueError`` naming the class and field; the formulas are those of
every derivation: the inertia of a solid cylinder, the stiffness ``k = (2 pi f)^2 m`` that
puts a mode of mass ``m`` at ``f`` and the damping ``c = 2 zeta sqrt(k m)`` that gives it
the ratio ``zeta``.
"""

from __future__ import annotations

import math

__all__ = ["STANDARD_GRAVITY", "cylinder_inertia"]

#: Standard gravity, m/s^2 (also the accelerometer's "g").
STANDARD_GRAVITY = 9.80665


def _check_positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(
                f"{type(obj).__name__}.{name} must be a finite number > 0, got {value!r}"
            )


def _check_nonnegative(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise ValueError(
                f"{type(obj).__name__}.{name} must be a finite number >= 0, got {value!r}"
            )


def _check_finite(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, int | float) and math.isfinite(value)):
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite number, got {value!r}")


def cylinder_inertia(mass: float, radius: float, height: float) -> tuple[float, float, float]:
    """Principal inertia (Ixx, Iyy, Izz) of a solid cylinder about its centre, kg m^2.

    Notes
    -----
    Ixx = Iyy = m (3 r^2 + h^2) / 12, Izz = m r^2 / 2 (axis along z).
    """
    ixx = mass * (3.0 * radius**2 + height**2) / 12.0
    return (ixx, ixx, 0.5 * mass * radius**2)


def _stiffness(freq_hz: float, mass: float) -> float:
    """k = (2 pi f)^2 m."""
    return (2.0 * math.pi * freq_hz) ** 2 * mass


def _damping(zeta: float, stiffness: float, mass: float) -> float:
    """c = 2 zeta sqrt(k m)."""
    return 2.0 * zeta * math.sqrt(stiffness * mass)
