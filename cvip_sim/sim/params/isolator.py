"""The CVIP 2's two layers: the piezo stacks and the passive springs, with their derivation.

Stacks: the axial stiffness is an assumption, the damping and the lateral and torsional
stiffness are derived from :data:`STACK_DAMPING_RATIO` and
:data:`PAYLOAD_LATERAL_TARGET_HZ` (``_stack_derived``). Passive layer: the spring stiffness
and circle radius are derived from the piston and tilt targets :data:`PISTON_TARGET_HZ`
and :data:`TILT_TARGET_HZ` (``_passive_layer``), on the default bodies of
:mod:`cvip_sim.sim.params.bodies`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cvip_sim.sim.params.base import (
    STANDARD_GRAVITY,
    _check_nonnegative,
    _check_positive,
    _damping,
    _stiffness,
)
from cvip_sim.sim.params.bodies import PayloadParams, PedestalParams, RingParams, TableParams

__all__ = [
    "PASSIVE_DAMPING_RATIO",
    "PAYLOAD_LATERAL_TARGET_HZ",
    "PISTON_TARGET_HZ",
    "STACK_DAMPING_RATIO",
    "STACK_STIFFNESS",
    "TILT_TARGET_HZ",
    "PassiveLayerParams",
    "PiezoStackParams",
]

#: Target frequency of the passive piston mode (thesis 2-2-10: "near 16 Hz"), Hz.
PISTON_TARGET_HZ = 16.0
#: Target frequency of the passive tilt modes (thesis 2-2-10: "near 30 Hz"), Hz.
TILT_TARGET_HZ = 30.0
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
