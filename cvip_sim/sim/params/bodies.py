"""The rigid bodies of the set-up: shaker-table top, pedestal, intermediate ring, payload.

Masses and dimensions are assumptions of plausible laboratory hardware (each docstring
says so); the springs between the bodies are in :mod:`cvip_sim.sim.params.isolator` and
:mod:`cvip_sim.sim.params.shaker`.
"""

from __future__ import annotations

from dataclasses import dataclass

from cvip_sim.sim.params.base import (
    _check_finite,
    _check_nonnegative,
    _check_positive,
    cylinder_inertia,
)

__all__ = ["PayloadParams", "PedestalParams", "RingParams", "TableParams"]


@dataclass(frozen=True)
class TableParams:
    """The shaker-table top (the body the voice coils push), without its suspension.

    Attributes
    ----------
    mass : float
        2.5 kg. Assumption: a ribbed aluminium disc of radius 0.20 m (7.4 mm equivalent
        solid thickness: pi 0.2^2 0.0074 2700 = 2.5 kg); the thesis only says
        it "has little mass compared to the CVIP 2 and payload together" (4-1), which holds
        (2.5 kg against 5.4 kg on top of it).
    radius, thickness : float
        0.20 m and 0.02 m (visual size and inertia of the top as a solid disc; the CVIP 2
        with springs on a 0.19 m circle stands on it).
    surface_height : float
        -0.010 m: the top surface lies 10 mm below the sensor plane. The accelerometer
        mounts (thesis Figure 2-7) put the triad's measuring point about 10 mm above the
        surface (assumption: half the height of a ~20 mm triaxial cube); the sensor plane
        is the frame origin (mount 1).
    mount_radius : float
        r_s = 0.10 m, the centre-to-rim sensor distance of thesis Eq. 2-79 (assumption:
        the thesis gives r_s only as a symbol; 0.10 m fits a 0.40 m table top).
    """

    mass: float = 2.5
    radius: float = 0.20
    thickness: float = 0.02
    surface_height: float = -0.010
    mount_radius: float = 0.10

    def __post_init__(self) -> None:
        _check_positive(self, "mass", "radius", "thickness", "mount_radius")
        _check_finite(self, "surface_height")
        if self.mount_radius >= self.radius:
            raise ValueError(
                f"TableParams.mount_radius ({self.mount_radius}) must be smaller than the "
                f"table radius ({self.radius})"
            )

    @property
    def com_height(self) -> float:
        """Height of the table top's centre of mass (mid-plane of the disc), m."""
        return self.surface_height - 0.5 * self.thickness

    @property
    def inertia(self) -> tuple[float, float, float]:
        """Principal inertia about the centre of mass, kg m^2 (solid disc)."""
        return cylinder_inertia(self.mass, self.radius, self.thickness)


@dataclass(frozen=True)
class PedestalParams:
    """The pedestal: rigid on the table top; its bottom centre is the cold-plate point.

    Attributes
    ----------
    mass : float
        1.5 kg, assumption (an aluminium tube with flanges plus the CVIP 2 base frame
        that carries the passive springs, which is rigid on it).
    radius, height : float
        0.06 m and 0.10 m (assumption; the CVIP 2 base frame on top spans the springs).
        The bottom sits on the table surface, so the cold-plate point is at
        h_st = ``TableParams.surface_height`` = -0.010 m relative to the sensor plane
        (thesis Eq. 2-92; negative: below the plane).
    spring_plane_offset : float
        0.010 m: the passive-layer spring plane (elastic centre of the three springs) lies
        10 mm above the pedestal top (assumption).
    """

    mass: float = 1.5
    radius: float = 0.06
    height: float = 0.10
    spring_plane_offset: float = 0.010

    def __post_init__(self) -> None:
        _check_positive(self, "mass", "radius", "height")
        _check_nonnegative(self, "spring_plane_offset")

    @property
    def inertia(self) -> tuple[float, float, float]:
        """Principal inertia about the centre of mass (solid cylinder), kg m^2."""
        return cylinder_inertia(self.mass, self.radius, self.height)


@dataclass(frozen=True)
class RingParams:
    """The intermediate ring between the passive springs and the piezo stacks.

    Attributes
    ----------
    mass : float
        0.25 kg, assumption ("small mass between the layers", thesis ch. 1, which the
        thesis neglects in its ideal picture). It sets the stack modes (see
        :class:`PiezoStackParams`).
    radius, thickness : float
        0.12 m, 0.010 m: the ring's mass sits on a 0.12 m circle and carries the springs
        on three arms (their radius is derived in :class:`PassiveLayerParams`, 0.17 m;
        assumption). Inertia is that of a thin annulus of this radius (mass on the
        rim): Ixx = Iyy = m r^2 / 2, Izz = m r^2; the ring body's frame is the
        spring-plane centre, its centre of mass half a thickness above it.
    """

    mass: float = 0.25
    radius: float = 0.12
    thickness: float = 0.010

    def __post_init__(self) -> None:
        _check_positive(self, "mass", "radius", "thickness")

    @property
    def inertia(self) -> tuple[float, float, float]:
        """Principal inertia about the centre of mass (thin annulus), kg m^2."""
        m, r = self.mass, self.radius
        return (0.5 * m * r**2, 0.5 * m * r**2, m * r**2)


@dataclass(frozen=True)
class PayloadParams:
    """The payload body: CVIP 2 top plate plus two stacked dummy masses (one rigid body).

    Attributes
    ----------
    top_mass, top_radius, top_thickness : float
        CVIP 2 top plate, 0.4 kg, r = 0.09 m, 0.012 m thick (assumption; it spans the
        stack circle).
    dummy_mass, dummy_radius, dummy_thickness : float
        Each of the two dummy masses: a steel disc r = 0.05 m, 0.016 m thick:
        pi 0.05^2 0.016 7850 = 0.99 kg, so 1.0 kg (assumption; thesis 2-2-1 only says
        "two dummy masses stand in for the payload").
    mount_radius : float
        0.04 m: rim-mount radius of positions 9..14 on the top dummy mass (assumption; the
        thesis uses the same pattern as on the table, Eq. 2-79, with its own radius).
    mount_offset : float
        0.010 m: sensor plane of mounts 8..14 above the top surface of the top dummy mass
        (the same triad geometry as on the table).
    poi_height : float
        Height of the point of interest on the CVIP axis above the top surface of the
        CVIP 2 top plate, m (thesis 2-2-8 last paragraph: "a point of interest on the
        centre axis of the CVIP 2 top at some specified height"). Default 0.0: the top
        plate's upper surface, where a positioning stage would be mounted.
    """

    top_mass: float = 0.4
    top_radius: float = 0.09
    top_thickness: float = 0.012
    dummy_mass: float = 1.0
    dummy_radius: float = 0.05
    dummy_thickness: float = 0.016
    mount_radius: float = 0.04
    mount_offset: float = 0.010
    poi_height: float = 0.0

    def __post_init__(self) -> None:
        _check_positive(
            self,
            "top_mass",
            "top_radius",
            "top_thickness",
            "dummy_mass",
            "dummy_radius",
            "dummy_thickness",
            "mount_radius",
        )
        _check_nonnegative(self, "mount_offset")
        _check_finite(self, "poi_height")
        if self.mount_radius >= self.dummy_radius:
            raise ValueError(
                f"PayloadParams.mount_radius ({self.mount_radius}) must be smaller than "
                f"dummy_radius ({self.dummy_radius})"
            )

    @property
    def mass(self) -> float:
        """Total payload mass (top plate + two dummy masses), kg."""
        return self.top_mass + 2.0 * self.dummy_mass

    @property
    def height(self) -> float:
        """Height of the payload stack (plate + two dummies), m."""
        return self.top_thickness + 2.0 * self.dummy_thickness

    def parts(self) -> tuple[tuple[str, float, float, float, float], ...]:
        """(name, mass, radius, thickness, centre height above the payload frame) per part.

        The payload frame is the centre of the CVIP 2 top plate's lower face (the top
        plane of the piezo stacks).
        """
        t, d = self.top_thickness, self.dummy_thickness
        return (
            ("cvip_top", self.top_mass, self.top_radius, t, 0.5 * t),
            ("dummy_1", self.dummy_mass, self.dummy_radius, d, t + 0.5 * d),
            ("dummy_2", self.dummy_mass, self.dummy_radius, d, t + 1.5 * d),
        )

    @property
    def com_height(self) -> float:
        """Centre of mass above the payload frame, m."""
        return sum(m * z for _, m, _, _, z in self.parts()) / self.mass

    @property
    def inertia(self) -> tuple[float, float, float]:
        """Principal inertia about the payload centre of mass, kg m^2 (parallel axes)."""
        zc = self.com_height
        ixx = izz = 0.0
        for _, m, r, h, z in self.parts():
            i = cylinder_inertia(m, r, h)
            ixx += i[0] + m * (z - zc) ** 2
            izz += i[2]
        return (ixx, ixx, izz)
