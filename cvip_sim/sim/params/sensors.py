"""The sensors: triaxial accelerometers, piezo sensor elements and their charge amplifier.

Also the roving accelerometer's own mass (thesis 2-2-9, Step 2). The reading chain these
feed (gains, noise, ranges) is built in :func:`cvip_sim.sim.plant_setup.sensor_channels`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from cvip_sim.sim.params.base import STANDARD_GRAVITY, _check_nonnegative, _check_positive

__all__ = [
    "AccelerometerParams",
    "ChargeAmplifierParams",
    "PiezoSensorParams",
    "RovingSensorParams",
]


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
    misalignment_deg : tuple of 3 float
        (-0.7, 0.9, 0.0) deg: rotation vector of the reference unit's (SN2155905, mount 1)
        measuring axes from its mount frame. A triad reads ``R(phi)^T a_mount``, so to
        first order its z element reads ``a_z + phi_y a_x - phi_x a_y``: a transverse
        sensitivity of ``sqrt(phi_x^2 + phi_y^2)`` = 1.99 % (1.14 deg), and the x, y
        elements pick up the same fraction of ``a_z``. Assumption, calibrated on thesis
        Table 2-1 (issue 17): IEPE datasheets of this class quote a transverse
        sensitivity of up to 5 %, and seating a triad on its mount adds a fraction of a
        degree; the 8688A5 datasheet could not be consulted here. Why it matters: the
        piezo stacks move the table centre in z about 200 times less than in x and y (the
        table's z mode is at 803 Hz, its horizontal pair at 224 Hz), so with aligned axes
        the reference z reading is at the sensor noise (signal-to-noise variance 1.2) and
        the single-experiment fit of Table 2-1 reaches 47 % on it, where the rig gave
        91 %. Two percent of the horizontal motion puts the 224 Hz pair into that
        reading, as the rig's triad must have had it. Measured (plain ``cvip-sim
        calibrate --tables 2-1,2-2``, 60 s experiments): aligned axes give the reference
        z 47 % and a mean |difference| of 7.8 / 8.6 points on Tables 2-1 / 2-2; 2 % gives
        94 % and 1.1 / 5.7 points, the Table 2-2 z row 55-62 % on the table positions
        (thesis 42-65 %) and 80-88 % on the payload (thesis 24-79 %), all below the
        single fit; with a massless triad the z row equals the single fit (93.6-94.0 %,
        20 s). 1.5 % gives 89.5 % and 6.5 points. A third of the noise density instead
        (1e-5) gives 79 % and leaves the z row at 0-45 % on positions 4-7.
    roving_misalignment_deg : tuple of 3 float
        (0.9, 0.7, 0.0) deg: the same for the roving unit (SN4973067), in the frame of
        whichever mount 2..14 holds it (one unit moved around: the same rotation in every
        mount frame). Also 1.99 %.

    Notes
    -----
    The misalignment is the sensor's, not the mount's: the rigid-body conversion of the
    readings (thesis Eq. 2-102, :func:`cvip_sim.sim.model.mount_geometry_of`) uses the
    nominal mount frames, as the thesis' processing did. :meth:`aligned` gives ideal axes.
    """

    sensitivity: float = 1.0 / STANDARD_GRAVITY
    range_g: float = 5.0
    highpass_hz: float = 0.5
    bandwidth_hz: float = 5000.0
    noise_density: float = 3.0e-5
    misalignment_deg: tuple[float, float, float] = (-0.7, 0.9, 0.0)
    roving_misalignment_deg: tuple[float, float, float] = (0.9, 0.7, 0.0)

    def __post_init__(self) -> None:
        _check_positive(self, "sensitivity", "range_g", "highpass_hz", "bandwidth_hz")
        _check_nonnegative(self, "noise_density")
        for name in ("misalignment_deg", "roving_misalignment_deg"):
            value = getattr(self, name)
            try:
                # A string is a sequence of characters, not of angles ("123" is no vector).
                angles = () if isinstance(value, str) else tuple(float(v) for v in value)
            except (TypeError, ValueError):
                angles = ()
            if len(angles) != 3 or not all(math.isfinite(a) and abs(a) <= 10.0 for a in angles):
                raise ValueError(
                    f"AccelerometerParams.{name} must be 3 finite angles in deg, each within "
                    f"+-10 (a small misalignment), got {value!r}"
                )
            # Hashable and exact whatever sequence was passed (a list from a JSON record).
            object.__setattr__(self, name, angles)

    def aligned(self) -> AccelerometerParams:
        """The same sensors with ideal axes (both units read exactly in the mount frame)."""
        return replace(
            self, misalignment_deg=(0.0, 0.0, 0.0), roving_misalignment_deg=(0.0, 0.0, 0.0)
        )

    def misalignment_of(self, position: int) -> tuple[float, float, float]:
        """Rotation vector (deg) of the unit at mount ``position`` (1: the reference unit)."""
        return self.misalignment_deg if position == 1 else self.roving_misalignment_deg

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
    """The roving accelerometer as the rig had it: its mass and its cable.

    The sensor is a body welded at its mount; its cable runs to the laboratory frame and
    is modelled as half its free length's mass riding on the sensor plus a spring-damper
    from the sensor's measuring point to the world (three spatial tendons along the world
    x, y and z axes, each 0.5 m long: a linear, isotropic spring-damper for small
    motion; tendon damping is integrated implicitly by ``implicitfast``, and the small
    stiffness is far from the explicit limit omega dt < 2). ``roving_mass=0`` in
    :func:`cvip_sim.sim.model.build_model` is the ideal sensor: massless *and*
    cable-free.

    Attributes
    ----------
    mass_fraction : float
        0.01: thesis 2-2-9 Step 2, the roving sensor weighs "in the order of magnitude of
        only one percent of the total moving mass"; the default mass is this fraction of
        :attr:`PlatformParams.moving_mass` (6.65 kg -> 0.067 kg, a triax with its mounting
        block; the cable is added by the fields below).
    mass : float or None
        Explicit mass in kg; None (default) uses ``mass_fraction``. 0 is the ideal case.
    size : float
        0.02 m edge of the sensor cube (its inertia, solid cube about its centre, which is
        placed at the mount's measuring point).
    cable_mass_per_length : float
        0.03 kg/m (assumption: a shielded four-core IEPE triax cable).
    cable_free_length : float
        0.5 m of cable hanging free between the sensor and its first clamp on the
        laboratory frame (assumption); half of its mass, 7.5 g, moves with the sensor.
    cable_stiffness : float
        200 N/m per direction, sensor to laboratory frame (assumption: a bent 0.5 m
        cable; 5 mm of motion, far more than any here, would pull with 1 N).
    cable_damping : float
        2 N s/m per direction (assumption: the cable's internal friction and rubbing).

    Notes
    -----
    Calibration against thesis Table 2-2 (all 13 piezo experiments, reference data only,
    PO-MOESP n = 60, s = 75, IIb, 20 s records, positions 2, 4, 6, 8, 10, 12; the
    single-experiment fit on each record in brackets). Default sensor: piezo 99-100 %
    (99-100), reference x 98-99 % (97-99), y 99 % (99-100), z 0-51 % (40-90; 2, 4, 6:
    39, 16, 0 against 90, 86, 71). Massless, cable-free sensor: piezo 99 %, x 97 %,
    y 98 %, z 41-44 %. Thesis: piezo 82-99 %, x 67-94 %, y 65-94 %, z 24-79 %. So the
    model reproduces the z degradation on the table positions, not the x/y one, and no
    cable of plausible size changes that: 10 N s/m and 500 N/m (five times the default
    damping) gave the same table to the percent. Why: on the payload (8-14) the sensor
    with its cable lowers the piston from 15.94 to 15.78 Hz and raises its damping ratio
    from 0.0100 to 0.0135 (tilts 0.0098 -> 0.013), but the centre triad sees those modes
    only weakly; on the table (2-7) it lowers the 224.5 Hz horizontal pair by 0.7 %,
    equally at every position (a translation mode does not feel where a point mass sits
    on the rim). Shifting that pair by a damping bandwidth (2.2 %) between positions
    would take a cable of ~3e5 N/m or ~400 N s/m, not a cable. The thesis' rig changed
    more between experiments than a 1 % point mass can explain (issue 17).
    """

    mass_fraction: float = 0.01
    mass: float | None = None
    size: float = 0.02
    cable_mass_per_length: float = 0.03
    cable_free_length: float = 0.5
    cable_stiffness: float = 200.0
    cable_damping: float = 2.0

    def __post_init__(self) -> None:
        _check_nonnegative(
            self,
            "mass_fraction",
            "cable_mass_per_length",
            "cable_free_length",
            "cable_stiffness",
            "cable_damping",
        )
        _check_positive(self, "size")
        if self.mass is not None:
            _check_nonnegative(self, "mass")

    @property
    def cable_mass(self) -> float:
        """Cable mass that moves with the sensor (half the free length), kg."""
        return 0.5 * self.cable_mass_per_length * self.cable_free_length

    @property
    def has_cable(self) -> bool:
        """True if the cable adds mass, stiffness or damping."""
        return max(self.cable_mass, self.cable_stiffness, self.cable_damping) > 0.0
