"""Physical parameters of the CVIP 2 on its shaker table: the one source of truth.

Every number the MuJoCo model uses is a field of a frozen dataclass in this module; the
MJCF in ``assets/`` only holds structure and names, and :func:`cvip_sim.sim.model.build_model`
overwrites every numeric value in it from a :class:`PlatformParams`.

Where the numbers come from
---------------------------
The thesis (P.J. Prins, "Control for a Cryo Vibration Isolation Platform", TU Delft 2017)
gives *frequencies*, not hardware data:

- passive CVIP 2 modes "between 15 Hz and 30 Hz" (ch. 1), piston near 16 Hz and tilts near
  30 Hz (2-2-10: "the resonances of the CVIP 2 (near 16 Hz and 30 Hz)");
- with the nuts tightened, "a couple of severe shaker table modes near 225 Hz" (2-2-9),
  horizontal ones (their effect on the payload z "was even higher than the effect of the
  vertical resonant mode of the CVIP 2 itself");
- with the nuts loose the table modes lie "in the same frequency band as those of the
  CVIP 2" (2-2-1), and the table top is light compared with CVIP 2 plus payload (3-1, 4-1);
- the roving accelerometer weighs "in the order of magnitude of only one percent of the
  total moving mass" (2-2-9, Step 2);
- the piezo layer works "in the kHz range" (ch. 1) and initial 20 kHz experiments showed
  "several resonant modes until about 5 kHz" (2-2-9).

Masses and dimensions are therefore *assumptions* of plausible laboratory hardware (each
docstring says so), and every stiffness and damping coefficient is *derived* from a
target frequency (the ``*_TARGET_HZ`` constants), a damping ratio and those masses by the
small functions next to the classes they feed (``_passive_layer``, ``_stack_derived``,
``_suspension``).
The derived stiffnesses are stored as the default field values, i.e. they describe the
hardware: changing a mass afterwards changes the frequencies, as it would on the bench
(that is what the roving-sensor mass study needs).

Frame: z up, origin at the centre of the shaker-table sensor plane (mount 1, thesis Eq.
2-78 frame Psi_s). SI throughout: lengths in m, masses in kg, angles in rad except the
fields named ``*_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

__all__ = [
    "STANDARD_GRAVITY",
    "TABLE_CONFIGS",
    "AccelerometerParams",
    "ChargeAmplifierParams",
    "PassiveLayerParams",
    "PayloadParams",
    "PedestalParams",
    "PiezoSensorParams",
    "PiezoStackParams",
    "PlatformParams",
    "RingParams",
    "RovingSensorParams",
    "SimulationParams",
    "SuspensionParams",
    "TableParams",
    "VoiceCoilParams",
    "cylinder_inertia",
]

#: Standard gravity, m/s^2 (also the accelerometer's "g").
STANDARD_GRAVITY = 9.80665

#: Shaker-table configurations :func:`cvip_sim.sim.model.build_model` accepts.
TABLE_CONFIGS: tuple[str, ...] = ("tightened", "loose", "rigid")


#: Target frequency of the passive piston mode (thesis 2-2-10: "near 16 Hz"), Hz.
PISTON_TARGET_HZ = 16.0
#: Target frequency of the passive tilt modes (thesis 2-2-10: "near 30 Hz"), Hz.
TILT_TARGET_HZ = 30.0
#: Tightened table, uncoupled targets (x, y, z, rx, ry, rz), Hz. Thesis 2-2-9: "a couple of
#: severe shaker table modes near 225 Hz", horizontal ones (their effect on payload z
#: dominated), the rest "higher". The horizontal suspension couples with the table's
#: rocking (the supported mass sits above the elastic centre), which lowers the coupled
#: horizontal pair from the uncoupled 240 Hz to 225 Hz (checked by the modal tests). The
#: others are assumptions: 400 Hz piston, 330 Hz rocking (372 Hz coupled), 300 Hz twist,
#: all below 500 Hz so that they appear in the 1 kHz data as the thesis found.
TIGHTENED_TARGET_HZ = (240.0, 240.0, 400.0, 330.0, 330.0, 300.0)
#: Loose table (leaf spring only), uncoupled targets (x, y, z, rx, ry, rz), Hz: "in the same
#: frequency band as those of the CVIP 2" (2-2-1); assumption inside 15-40 Hz. The table
#: and CVIP modes then couple strongly and the coupled modes spread over 14-55 Hz (the
#: rocking pair is pushed up to ~54 Hz by the payload tilting against the table).
LOOSE_TARGET_HZ = (18.0, 18.0, 30.0, 22.0, 22.0, 24.0)
#: Damping ratio of the table suspension modes (assumption: bolted rods / leaf spring).
TABLE_DAMPING_RATIO = 0.02


# --------------------------------------------------------------------------- validation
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


# --------------------------------------------------------------------------- bodies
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


# --------------------------------------------------------------------------- springs
@dataclass(frozen=True)
class SuspensionParams:
    """Diagonal 6-DOF suspension of the table top at its elastic centre.

    Attributes
    ----------
    stiffness : tuple of 6 float
        (k_x, k_y, k_z [N/m], k_rx, k_ry, k_rz [N m/rad]) about the elastic centre.
    damping : tuple of 6 float
        Matching viscous coefficients (N s/m, N m s/rad).
    target_hz : tuple of 6 float
        The frequencies the stiffnesses were derived from (documentation; the model reads
        only ``stiffness`` and ``damping``).

    Notes
    -----
    Derived by :func:`_suspension` as k_i = (2 pi f_i)^2 m_i, c_i = 2 zeta sqrt(k_i m_i),
    with m_i the mass (or inertia about the elastic centre) that moves with the table in
    direction i: see ``TIGHTENED_SUSPENSION`` and ``LOOSE_SUSPENSION``.
    """

    stiffness: tuple[float, float, float, float, float, float]
    damping: tuple[float, float, float, float, float, float]
    target_hz: tuple[float, float, float, float, float, float] = (0.0,) * 6

    def __post_init__(self) -> None:
        for name in ("stiffness", "damping"):
            value = getattr(self, name)
            if len(value) != 6 or not all(math.isfinite(v) and v >= 0 for v in value):
                raise ValueError(
                    f"SuspensionParams.{name} must be 6 finite numbers >= 0, got {value!r}"
                )
        if not all(v > 0 for v in self.stiffness):
            raise ValueError(
                f"SuspensionParams.stiffness must be > 0 in every direction, got "
                f"{self.stiffness!r} (use table='rigid' for a fixed table)"
            )


#: Damping ratio of the stack modes (assumption: PZT loss factor ~0.04 -> zeta = eta / 2).
STACK_DAMPING_RATIO = 0.02
#: Damping ratio of the passive modes (assumption: no damper exists in the cryogenic
#: design, the thesis calls the CVIP 2 resonances "sharp"; 1 % is typical structural
#: damping of metal flexures in air).
PASSIVE_DAMPING_RATIO = 0.01
#: Target of the payload's lateral modes on the stacks (see :class:`PiezoStackParams`), Hz.
PAYLOAD_LATERAL_TARGET_HZ = 1200.0
#: Series axial stiffness of one stack (see :class:`PiezoStackParams`), N/m.
STACK_STIFFNESS = 1.0e7


def _stack_derived(ring: RingParams, payload: PayloadParams) -> tuple[float, ...]:
    """Stack damping and lateral stiffness/damping from the targets above.

    Notes
    -----
    Axial: the stack mode is the ring bouncing between the stacks and the (much heavier,
    softly suspended) payload, w^2 = 3 k mu^-1 with mu = m_r m_p / (m_r + m_p); per stack
    c = 2 zeta sqrt(3 k mu) / 3. Lateral: k_xy = w_l^2 m_p, k_rz = w_l^2 Izz_p and
    c = 2 zeta sqrt(k m) with the same masses (w_l = 2 pi 1200 Hz).
    """
    mu = ring.mass * payload.mass / (ring.mass + payload.mass)
    c_axial = _damping(STACK_DAMPING_RATIO, 3.0 * STACK_STIFFNESS, mu) / 3.0
    k_xy = _stiffness(PAYLOAD_LATERAL_TARGET_HZ, payload.mass)
    k_rz = _stiffness(PAYLOAD_LATERAL_TARGET_HZ, payload.inertia[2])
    c_xy = _damping(STACK_DAMPING_RATIO, k_xy, payload.mass)
    c_rz = _damping(STACK_DAMPING_RATIO, k_rz, payload.inertia[2])
    return c_axial, k_xy, c_xy, k_rz, c_rz


_STACK_C, _LATERAL_K, _LATERAL_C, _TORSIONAL_K, _TORSIONAL_C = _stack_derived(
    RingParams(), PayloadParams()
)


@dataclass(frozen=True)
class PiezoStackParams:
    """Three piezo stacks at 120 deg between ring and payload.

    Each stack is one actuator element in series with one sensor element (thesis ch. 1:
    "three stacks of two piezo elements each, where one is used as a sensor and the other
    one as an actuator"); both carry the same axial force (massless series elements), so
    the pair is mechanically collocated. The model represents a stack as a spatial tendon
    between ring and payload with the series stiffness ``stiffness``; the actuator element
    changes the stack's natural length by ``free_stroke_per_volt * V``, i.e. it adds the
    force k d V along the tendon (gear = k d). The axial force in the stack (and in its
    sensor element), compression positive, is then

        F = k (L0 - L) - c dL/dt + k d V.

    Attributes
    ----------
    stiffness : float
        Series axial stiffness k of one stack, N/m: 1.0e7 (10 N/um). Assumption from
        PICMA-type multilayer elements of 3 x 2 x 9 mm (about 24 N/um each): two in series
        give 12 N/um, end caps and glue bring it to about 10 N/um. With the 0.25 kg ring
        this puts the stack modes near 2 kHz (thesis: modes "until about 5 kHz"); it also
        keeps them below the explicit-stiffness stability limit of the semi-implicit
        integrator at 1e-4 s (omega dt < 2 -> f < 3.2 kHz).
    damping : float
        Axial viscous coefficient of one stack, N s/m, derived for
        :data:`STACK_DAMPING_RATIO` = 0.02 on the stack mode (``_stack_derived``).
    lateral_stiffness, torsional_stiffness : float
        Shear stiffness of the three stacks together in x, y (N/m, payload x, y joints)
        and in twist (N m/rad, payload rz joint), derived from
        :data:`PAYLOAD_LATERAL_TARGET_HZ` = 1200 Hz with the payload mass and Izz:
        k = (2 pi 1200)^2 m_p (assumption, "stiff in x, y, rz": well above the 500 Hz
        band, so horizontal base motion passes to the payload, thesis 4-1).
    lateral_damping, torsional_damping : float
        Matching viscous coefficients (zeta = 0.02).
    radius : float
        0.080 m, stack circle radius (assumption). It sets the rocking stiffness of
        payload and ring on the stacks, (3/2) k r^2: at 0.035 m that rocking pair fell to
        590 Hz, at 0.080 m it sits near 1.5 kHz, with the other stack modes.
    angles_deg : tuple of 3 float
        60, 180, 300 deg: the stacks sit between the springs (assumption).
    length : float
        0.020 m natural length of a stack (two 9 mm elements plus end caps).
    free_stroke_per_volt : float
        d = 6.5e-8 m/V: free stroke of the actuator element (PICMA P-882-like, 6.5 um at
        100 V; assumption). Free stroke of the whole stack is the same; its blocked force
        is k d = 0.65 N/V (65 N at 100 V).
    voltage_range : tuple of 2 float
        (-50, 50) V around a 50 V bias: the element works 0..100 V (assumption). ``ctrl``
        of the pz actuators is this deviation from the bias.
    """

    stiffness: float = STACK_STIFFNESS
    damping: float = _STACK_C
    lateral_stiffness: float = _LATERAL_K
    lateral_damping: float = _LATERAL_C
    torsional_stiffness: float = _TORSIONAL_K
    torsional_damping: float = _TORSIONAL_C
    radius: float = 0.080
    angles_deg: tuple[float, float, float] = (60.0, 180.0, 300.0)
    length: float = 0.020
    free_stroke_per_volt: float = 6.5e-8
    voltage_range: tuple[float, float] = (-50.0, 50.0)

    def __post_init__(self) -> None:
        _check_positive(
            self,
            "stiffness",
            "lateral_stiffness",
            "torsional_stiffness",
            "radius",
            "length",
            "free_stroke_per_volt",
        )
        _check_nonnegative(self, "damping", "lateral_damping", "torsional_damping")
        lo, hi = self.voltage_range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0 < hi):
            raise ValueError(
                f"PiezoStackParams.voltage_range must be (low < 0 < high), got "
                f"{self.voltage_range!r}"
            )

    @property
    def force_per_volt(self) -> float:
        """Blocked force per volt of one stack, k d (N/V): the pz actuator gear."""
        return self.stiffness * self.free_stroke_per_volt


def _heights(
    table: TableParams, pedestal: PedestalParams, ring: RingParams, stack: PiezoStackParams
) -> dict[str, float]:
    """World heights of the body frames (z up, sensor plane at 0)."""
    pedestal_bottom = table.surface_height
    spring_plane = pedestal_bottom + pedestal.height + pedestal.spring_plane_offset
    payload_frame = spring_plane + ring.thickness + stack.length
    return {
        "pedestal_bottom": pedestal_bottom,
        "spring_plane": spring_plane,
        "ring_com": spring_plane + 0.5 * ring.thickness,
        "stack_bottom": spring_plane + ring.thickness,
        "payload_frame": payload_frame,
    }


def _passive_layer(
    table: TableParams,
    pedestal: PedestalParams,
    ring: RingParams,
    payload: PayloadParams,
    stack: PiezoStackParams,
) -> tuple[float, float, float, float]:
    """Spring stiffness, radius and damping from the piston and tilt targets (rigid base).

    Notes
    -----
    Piston: 3 k = w_p^2 (m_r + m_p). Tilt about the spring-plane centre O with the ring
    guided laterally and the stacks rigid: J_O w_t^2 = K_rx - g (m_r h_r + m_p h_p),
    J_O = I_r + m_r h_r^2 + I_p + m_p h_p^2, h_* heights of the centres of mass above O;
    then K_rx = 1.5 k r^2 gives r. Damping c = 2 zeta sqrt(K m) with K, m of each mode.
    """
    h = _heights(table, pedestal, ring, stack)
    m = ring.mass + payload.mass
    k = _stiffness(PISTON_TARGET_HZ, m) / 3.0
    h_r = h["ring_com"] - h["spring_plane"]
    h_p = h["payload_frame"] + payload.com_height - h["spring_plane"]
    j_o = ring.inertia[0] + ring.mass * h_r**2 + payload.inertia[0] + payload.mass * h_p**2
    k_tilt = _stiffness(TILT_TARGET_HZ, j_o) + STANDARD_GRAVITY * (
        ring.mass * h_r + payload.mass * h_p
    )
    c_z = _damping(PASSIVE_DAMPING_RATIO, 3.0 * k, m)
    c_tilt = _damping(PASSIVE_DAMPING_RATIO, k_tilt, j_o)
    return k, math.sqrt(k_tilt / (1.5 * k)), c_z, c_tilt


_PASSIVE_K, _PASSIVE_R, _PASSIVE_CZ, _PASSIVE_CT = _passive_layer(
    TableParams(), PedestalParams(), RingParams(), PayloadParams(), PiezoStackParams()
)


@dataclass(frozen=True)
class PassiveLayerParams:
    """The passive layer: three springs at 120 deg between pedestal and ring.

    Each spring is compliant along z (axial stiffness ``axial_stiffness``); lateral and
    torsional stiffness are so high that the ring is modelled as guided in x, y and rz
    (it keeps only z, rx, ry: the "joint with three degrees of freedom" of thesis ch. 1).
    The three springs at radius r give, about the spring-plane centre,

        K_z = 3 k,     K_rx = K_ry = (3/2) k r^2

    (sum over cos^2 of the three angles = 3/2), which the model applies as joint stiffness
    on the ring's z, rx, ry joints (exact for the symmetric layout, small motion).

    Attributes
    ----------
    axial_stiffness : float
        k per spring, N/m. Derived from the piston target (:data:`PISTON_TARGET_HZ` =
        16 Hz) with the payload and ring as the moving mass on a rigid base:
        3 k = (2 pi 16)^2 (m_ring + m_payload) -> k = 8.93e3 N/m (static sag 0.97 mm).
    radius : float
        r of the spring circle, m. Derived from the tilt target (:data:`TILT_TARGET_HZ`
        = 30 Hz): (3/2) k r^2 = (2 pi 30)^2 J + m g h, with J the inertia of ring and
        payload about the spring-plane centre and m g h the destabilising gravity moment
        of their centre of mass at height h above that plane; r = 0.173 m. (A 30 Hz tilt
        over a 16 Hz piston needs r^2 = 2 (30/16)^2 J / m: the payload's centre of mass
        54 mm above the spring plane makes J / m large, hence the wide spring circle.)
    angles_deg : tuple of 3 float
        Azimuths of the springs (0, 120, 240 deg; assumption).
    piston_damping, tilt_damping : float
        Viscous coefficients on the ring's z joint (N s/m) and rx, ry joints
        (N m s/rad), derived for :data:`PASSIVE_DAMPING_RATIO` = 0.01 on the piston and
        tilt modes (``_passive_layer``).
    """

    axial_stiffness: float = _PASSIVE_K
    radius: float = _PASSIVE_R
    angles_deg: tuple[float, float, float] = (0.0, 120.0, 240.0)
    piston_damping: float = _PASSIVE_CZ
    tilt_damping: float = _PASSIVE_CT

    def __post_init__(self) -> None:
        _check_positive(self, "axial_stiffness", "radius")
        _check_nonnegative(self, "piston_damping", "tilt_damping")

    @property
    def piston_stiffness(self) -> float:
        """K_z = 3 k, N/m."""
        return 3.0 * self.axial_stiffness

    @property
    def tilt_stiffness(self) -> float:
        """K_rx = K_ry = 1.5 k r^2, N m/rad."""
        return 1.5 * self.axial_stiffness * self.radius**2


@dataclass(frozen=True)
class VoiceCoilParams:
    """The three voice coils under the table top (the shaker's input, current in A).

    Attributes
    ----------
    force_constant : float
        10 N/A, assumption (a moving-coil actuator of the size that fits under a 0.3 m
        table; the thesis gives none).
    current_range : tuple of 2 float
        (-2, 2) A (assumption: amplifier limit; 20 N peak per coil).
    radius : float
        0.12 m: radius at which the coils push the table (assumption).
    attach_height : float
        -0.030 m: the coils push the table's lower face (``surface_height - thickness``).
    angles_deg : tuple of 3 float
        90, 210, 330 deg (assumption; any 120 deg pattern works).
    inclination_deg : float
        45 deg between vertical and tangential. Why: three parallel vertical forces can
        only produce z, rx and ry, never the horizontal acceleration of the cold plate that
        the feedforward of thesis 3-1 must reproduce. Tilting each coil towards the
        tangent t_j = (-sin a_j, cos a_j, 0) gives the force directions
        d_j = cos(b) e_z + sin(b) t_j; the three t_j span the horizontal plane (their
        only null combination is equal currents, which the vertical parts pick up), so
        the 3x3 map from currents to (F_x, F_y, F_z) is invertible, with equal singular
        values sqrt(3/2) sin(b) (x, y) and sqrt(3) cos(b) (z): b = 45 deg gives a force
        map of condition number sqrt(2). Equal currents also twist the table (rz), which
        the stiff suspension resists. The conditioning of the full current-to-cold-plate
        acceleration transfer over 5-400 Hz is tested in tests/test_model_modes.py.
    """

    force_constant: float = 10.0
    current_range: tuple[float, float] = (-2.0, 2.0)
    radius: float = 0.12
    attach_height: float = -0.030
    angles_deg: tuple[float, float, float] = (90.0, 210.0, 330.0)
    inclination_deg: float = 45.0

    def __post_init__(self) -> None:
        _check_positive(self, "force_constant", "radius")
        _check_finite(self, "attach_height", "inclination_deg")
        lo, hi = self.current_range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0 < hi):
            raise ValueError(
                f"VoiceCoilParams.current_range must be (low < 0 < high), got "
                f"{self.current_range!r}"
            )
        if not 0.0 < self.inclination_deg < 90.0:
            raise ValueError(
                "VoiceCoilParams.inclination_deg must lie strictly between 0 (vertical) and "
                f"90 (tangential) to drive x, y and z, got {self.inclination_deg!r}"
            )


# --------------------------------------------------------------------------- sensors
@dataclass(frozen=True)
class AccelerometerParams:
    """A Kistler 8688A5-like triaxial accelerometer (thesis 2-2-1: SN2155905, SN4973067).

    Attributes
    ----------
    sensitivity : float
        Nominal 1000 mV/g = 1.0 / 9.80665 V/(m/s^2). The thesis' own calibration
        (Listing B.10, lines 50-55) gives 0.935 .. 1.065 V/g per axis and unit.
    range_g : float
        +-5 g full scale (the "A5" of the type code: 5 g range; the 1 V/g sensitivity and a
        +-5 V IEPE output swing give the same number).
    highpass_hz : float
        0.5 Hz lower corner of the IEPE coupling (assumption: typical for this class; the
        datasheet could not be consulted here). The plant engineer's signal chain may use it.
    bandwidth_hz : float
        5000 Hz upper limit of the flat response (assumption, typical PiezoBeam value;
        far above the 500 Hz passband, so the model treats the sensor as ideal above DC).
    noise_density : float
        3e-5 (m/s^2)/sqrt(Hz), i.e. about 3 ug/sqrt(Hz), white (assumption for a 1 V/g
        IEPE accelerometer above 10 Hz).
    """

    sensitivity: float = 1.0 / STANDARD_GRAVITY
    range_g: float = 5.0
    highpass_hz: float = 0.5
    bandwidth_hz: float = 5000.0
    noise_density: float = 3.0e-5

    def __post_init__(self) -> None:
        _check_positive(self, "sensitivity", "range_g", "highpass_hz", "bandwidth_hz")
        _check_nonnegative(self, "noise_density")

    @property
    def range(self) -> float:
        """Full-scale acceleration, m/s^2."""
        return self.range_g * STANDARD_GRAVITY


@dataclass(frozen=True)
class PiezoSensorParams:
    """The sensor element of a piezo stack: charge proportional to the axial force.

    Attributes
    ----------
    charge_constant : float
        2.0e-8 C/N. Derivation (assumption): a 9 mm multilayer element with 200 um layers
        has n = 45 layers electrically in parallel; with d33 = 450 pC/N for soft PZT the
        charge per force is n d33 = 2.0e-8 C/N.
    """

    charge_constant: float = 2.0e-8

    def __post_init__(self) -> None:
        _check_positive(self, "charge_constant")


@dataclass(frozen=True)
class ChargeAmplifierParams:
    """Charge amplifier that reads a piezo sensor element (blocks DC).

    Attributes
    ----------
    feedback_capacitance : float
        C_f = 100 nF: output u = -q / C_f, so with :class:`PiezoSensorParams` the gain is
        0.2 V/N (assumption, sized so that the ~1 N dynamic force of a 20 N peak shaker
        drive stays inside +-10 V).
    highpass_hz : float
        0.1 Hz corner 1 / (2 pi R_f C_f) of the feedback resistor (sub-Hz: no static
        force reaches the output, DESIGN.md).
    output_range : float
        +-10 V.
    noise_density : float
        1e-5 V/sqrt(Hz) at the output (assumption).
    """

    feedback_capacitance: float = 100e-9
    highpass_hz: float = 0.1
    output_range: float = 10.0
    noise_density: float = 1.0e-5

    def __post_init__(self) -> None:
        _check_positive(self, "feedback_capacitance", "highpass_hz", "output_range")
        _check_nonnegative(self, "noise_density")


@dataclass(frozen=True)
class RovingSensorParams:
    """The roving accelerometer's own mass (a body at the mounted position).

    Attributes
    ----------
    mass_fraction : float
        0.01: thesis 2-2-9 Step 2, the roving sensor weighs "in the order of magnitude of
        only one percent of the total moving mass"; the default mass is this fraction of
        :attr:`PlatformParams.moving_mass` (6.65 kg -> 0.067 kg, a triax with its mounting
        block and cable).
    mass : float or None
        Explicit mass in kg; None (default) uses ``mass_fraction``. 0 is the ideal case.
    size : float
        0.02 m edge of the sensor cube (its inertia, solid cube about its centre, which is
        placed at the mount's measuring point).
    """

    mass_fraction: float = 0.01
    mass: float | None = None
    size: float = 0.02

    def __post_init__(self) -> None:
        _check_nonnegative(self, "mass_fraction")
        _check_positive(self, "size")
        if self.mass is not None:
            _check_nonnegative(self, "mass")


@dataclass(frozen=True)
class SimulationParams:
    """Physics integration settings.

    Attributes
    ----------
    timestep : float
        1e-4 s (10 kHz, the AD/DA rate of thesis 2-2-9 footnote 5).
    integrator : str
        "implicitfast". Why: MuJoCo's semi-implicit Euler treats the spring forces
        explicitly, which warps a mode at f upwards by about (omega dt)^2 / 24, while
        the implicit velocity (damping) treatment shifts it slightly down and keeps the
        damping of the lightly damped modes right ("rk4" is accepted here but slow, and
        mjd_transitionFD, hence :func:`cvip_sim.sim.model.physics_jacobians`, rejects it).
        Measured with ``cvip-sim modes`` at dt = 1e-4 s (tightened table): every mode
        below 500 Hz within 0.09 % of the continuous (M, C, K) analysis (-0.085 % at
        372 Hz, +0.010 % at 400 Hz), damping ratios within 0.6 %, so 1e-4 s meets the
        0.5 % budget at half the cost of 5e-5 s.
        Above the 500 Hz band the warp grows: +1.9 % at 1.25 kHz, +3.3 % at 1.5 kHz,
        +5.1 % at 1.83 kHz, +9 % at 2.4 kHz (stack modes; filtered away by the 500 Hz
        anti-alias passband). Stability needs omega dt < 2, i.e. every mode below
        3.2 kHz; the highest here is 2.4 kHz. At 2.5e-4 s the 400 Hz modes already miss
        the budget and the stack modes go unstable (tests/test_model_modes.py).
    piezo_hold_correction : bool
        True (default): :func:`cvip_sim.sim.model.stack_forces` adds k dt / 2 dL/dt to the
        tendon force k (L0 - L) - c dL/dt + k d V, the zero-order hold's half-step lag of
        the stack extension that the semi-implicit step misses (derivation there). Only
        the reading changes, not the dynamics. Why: below 400 Hz the collocated sensor
        reads 0.1-10 % of the blocked force, a small difference of two large terms, so
        the half-step lead of the computed extension was a reading error of order 1. With
        the term the piezo -> piezo readings converge: RMS error at 1e-4 s vs 2.5e-5 s
        3.0 % (Butterworth chain) and 2.5 % (FIR chain) instead of 75 % and 169 %; the
        2.5e-5 s reference is 0.08 % from 1.25e-5 s (9-14 % without). The tuned leaky IFF
        (tests/test_closed_loop_runner.py) adds 3.4-3.9x the passive damping with the
        term at both 1e-4 s and 2.5e-5 s; without it 7.3-8.3x at 1e-4 s but only
        4.0-4.3x at 2.5e-5 s: that surplus was the timestep error's. False gives the
        uncorrected reading (kept to reproduce older datasets).
    """

    timestep: float = 1.0e-4
    integrator: str = "implicitfast"
    piezo_hold_correction: bool = True

    def __post_init__(self) -> None:
        _check_positive(self, "timestep")
        if not isinstance(self.piezo_hold_correction, bool):
            raise TypeError(
                f"SimulationParams.piezo_hold_correction must be a bool, got "
                f"{self.piezo_hold_correction!r}"
            )
        allowed = ("euler", "implicit", "implicitfast", "rk4")
        if self.integrator not in allowed:
            raise ValueError(
                f"SimulationParams.integrator must be one of {allowed}, got {self.integrator!r}"
            )


# --------------------------------------------------------------------------- derivations
def _suspension(
    target_hz: tuple[float, ...],
    zeta: float,
    table: TableParams,
    pedestal: PedestalParams,
    ring: RingParams,
    payload: PayloadParams,
    stack: PiezoStackParams,
    *,
    isolated: bool,
) -> SuspensionParams:
    """Table suspension from uncoupled target frequencies and the mass it carries.

    Notes
    -----
    k_i = (2 pi f_i)^2 m_i, c_i = 2 zeta sqrt(k_i m_i). For x, y and rz the CVIP 2 is stiff
    (passive layer guided, stacks stiff laterally), so m_i is the whole set-up: table,
    pedestal, ring and payload (rz: their Izz). For z, rx, ry the passive layer is soft:
    above 16-30 Hz the payload and ring are isolated and do not load the table, so with
    ``isolated=True`` (tightened table, modes of hundreds of Hz) m_i is table plus
    pedestal only; with ``isolated=False`` (loose table, modes in the CVIP band) the
    whole set-up is counted, the best one can do for modes that strongly couple.
    Rotational m_i are inertias about the elastic centre, taken at the table's mid-plane.
    """
    h = _heights(table, pedestal, ring, stack)
    zc = table.com_height
    ped_com = h["pedestal_bottom"] + 0.5 * pedestal.height
    pay_com = h["payload_frame"] + payload.com_height
    bodies = [
        (table.mass, table.inertia, table.com_height),
        (pedestal.mass, pedestal.inertia, ped_com),
        (ring.mass, ring.inertia, h["ring_com"]),
        (payload.mass, payload.inertia, pay_com),
    ]

    def mass_inertia(parts: list) -> tuple[float, float, float]:
        m = sum(p[0] for p in parts)
        ixx = sum(p[1][0] + p[0] * (p[2] - zc) ** 2 for p in parts)
        izz = sum(p[1][2] for p in parts)
        return m, ixx, izz

    m_all, i_all, izz_all = mass_inertia(bodies)
    m_v, i_v, _ = mass_inertia(bodies[:2]) if isolated else (m_all, i_all, izz_all)
    masses = (m_all, m_all, m_v, i_v, i_v, izz_all)
    k = tuple(_stiffness(f, mi) for f, mi in zip(target_hz, masses, strict=True))
    c = tuple(_damping(zeta, ki, mi) for ki, mi in zip(k, masses, strict=True))
    return SuspensionParams(stiffness=k, damping=c, target_hz=tuple(target_hz))


_TABLE = TableParams()
_PEDESTAL = PedestalParams()
_RING = RingParams()
_PAYLOAD = PayloadParams()
_STACK = PiezoStackParams()
_BODIES = (_TABLE, _PEDESTAL, _RING, _PAYLOAD, _STACK)
#: Default tightened-nuts suspension (leaf spring plus three stiff rods).
TIGHTENED_SUSPENSION = _suspension(
    TIGHTENED_TARGET_HZ, TABLE_DAMPING_RATIO, *_BODIES, isolated=True
)
#: Default loose-nuts suspension (leaf spring only).
LOOSE_SUSPENSION = _suspension(LOOSE_TARGET_HZ, TABLE_DAMPING_RATIO, *_BODIES, isolated=False)


@dataclass(frozen=True)
class PlatformParams:
    """All parameters of the set-up; ``PlatformParams()`` is the realistic default.

    Attributes
    ----------
    table, pedestal, ring, payload : body parameters (:class:`TableParams` ...).
    tightened, loose : :class:`SuspensionParams` of the table top in the two nut settings.
    voice_coils : :class:`VoiceCoilParams`.
    passive_layer : :class:`PassiveLayerParams`.
    stacks : :class:`PiezoStackParams`.
    accelerometer, piezo_sensor, charge_amplifier : sensor parameters.
    roving : :class:`RovingSensorParams`.
    simulation : :class:`SimulationParams`.

    Examples
    --------
    >>> from dataclasses import replace
    >>> p = PlatformParams()
    >>> heavy = replace(p, payload=replace(p.payload, dummy_mass=1.5))
    """

    table: TableParams = field(default_factory=TableParams)
    tightened: SuspensionParams = field(default_factory=lambda: TIGHTENED_SUSPENSION)
    loose: SuspensionParams = field(default_factory=lambda: LOOSE_SUSPENSION)
    voice_coils: VoiceCoilParams = field(default_factory=VoiceCoilParams)
    pedestal: PedestalParams = field(default_factory=PedestalParams)
    passive_layer: PassiveLayerParams = field(default_factory=PassiveLayerParams)
    ring: RingParams = field(default_factory=RingParams)
    stacks: PiezoStackParams = _STACK
    payload: PayloadParams = field(default_factory=PayloadParams)
    accelerometer: AccelerometerParams = field(default_factory=AccelerometerParams)
    piezo_sensor: PiezoSensorParams = field(default_factory=PiezoSensorParams)
    charge_amplifier: ChargeAmplifierParams = field(default_factory=ChargeAmplifierParams)
    roving: RovingSensorParams = field(default_factory=RovingSensorParams)
    simulation: SimulationParams = field(default_factory=SimulationParams)

    def __post_init__(self) -> None:
        expected = {f.name: f.type for f in fields(self)}
        for f in fields(self):
            value = getattr(self, f.name)
            cls = globals()[str(expected[f.name])]
            if not isinstance(value, cls):
                raise TypeError(
                    f"PlatformParams.{f.name} must be a {cls.__name__}, got {type(value).__name__}"
                )

    @property
    def heights(self) -> dict[str, float]:
        """World heights of the body frames: pedestal bottom, spring plane, payload frame..."""
        h = _heights(self.table, self.pedestal, self.ring, self.stacks)
        top = h["payload_frame"] + self.payload.height
        h["payload_top"] = top
        h["payload_mounts"] = top + self.payload.mount_offset
        h["poi"] = h["payload_frame"] + self.payload.top_thickness + self.payload.poi_height
        return h

    @property
    def moving_mass(self) -> float:
        """Mass the voice coils move: table, pedestal, ring and payload, kg."""
        return self.table.mass + self.pedestal.mass + self.ring.mass + self.payload.mass

    @property
    def roving_mass(self) -> float:
        """Default mass of the roving accelerometer body, kg."""
        if self.roving.mass is not None:
            return self.roving.mass
        return self.roving.mass_fraction * self.moving_mass
