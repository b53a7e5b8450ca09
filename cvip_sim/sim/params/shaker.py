"""The shaker table's suspension (tightened or loose nuts) and its voice coils.

The suspension stiffnesses are derived from uncoupled target frequencies
(:data:`TIGHTENED_TARGET_HZ`, :data:`LOOSE_TARGET_HZ`) and the mass that moves with the
table, so from the default bodies and stacks (``_suspension``); the voice coils' numbers
are assumptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cvip_sim.sim.params.base import _check_finite, _check_positive, _damping, _stiffness
from cvip_sim.sim.params.bodies import PayloadParams, PedestalParams, RingParams, TableParams
from cvip_sim.sim.params.isolator import PiezoStackParams, _heights

__all__ = [
    "LOOSE_SUSPENSION",
    "LOOSE_TARGET_HZ",
    "TABLE_CONFIGS",
    "TABLE_DAMPING_RATIO",
    "TIGHTENED_DAMPING_RATIOS",
    "TIGHTENED_SUSPENSION",
    "TIGHTENED_SUSPENSION_UNIFORM",
    "TIGHTENED_TARGET_HZ",
    "VOICE_COIL_LEANS",
    "SuspensionParams",
    "VoiceCoilParams",
]

#: Shaker-table configurations :func:`cvip_sim.sim.model.build_model` accepts.
TABLE_CONFIGS: tuple[str, ...] = ("tightened", "loose", "rigid")
#: Tightened table, uncoupled targets (x, y, z, rx, ry, rz), Hz. Thesis 2-2-9: at 1 kHz
#: sampling "a couple of severe shaker table modes near 225 Hz" are left in the model,
#: horizontal ones (their effect on payload z dominated), while the anti-alias filters
#: had to suppress "all resonant modes above the new Nyquist frequency": so the pair is
#: the only table modes below 500 Hz. The horizontal suspension couples with the table's
#: rocking (the supported mass sits above the elastic centre), which raises the coupled
#: horizontal pair from the uncoupled 198.7 Hz to 224.6 Hz (checked by the modal tests).
#: The others lie above the 500 Hz Nyquist frequency, inside the 5 kHz the thesis saw at
#: 20 kHz and below the 3.2 kHz stability limit of the 1e-4 s integrator: 800 Hz piston
#: and 650 Hz twist (641 Hz coupled) are assumptions; the 900 Hz rocking (823 / 825 Hz
#: coupled, 21 Hz above the piston) is calibrated on thesis Tables 2-2 and 2-6 (issue
#: 17). The rocking's stiffness line is what an n = 11 model of the voice-coil proof of
#: concept misses on the rim triads' z, and a rim-mounted roving mass couples rocking
#: and piston, so the reference z of the all-experiment fit depends on the position when
#: the two lie close. Measured (plain ``cvip-sim calibrate``, 60 s; thesis in brackets):
#: Table 2-6 roving z 74-94 % [84-92], Table 2-2 reference z on positions 2-7 34-64 %
#: [42-65]; with the earlier 700 Hz rocking (651 Hz coupled) 31-74 % and 55-62 %, with
#: 1000 Hz 97-98 % and 73-77 %, with 850 Hz 61-73 % and 3-55 % (20 s). Scatter seeds 1
#: and 2 and campaign seed 1 give 70-97 % and 28-64 %. Mean |difference| per table
#: (2-1 .. 2-10) went from 1.1, 5.7, 5.6, 28.7, 30.7, 5.9, 5.9, 9.1, 5.8, 9.0 to 1.1,
#: 6.5, 6.5, 25.7, 23.9, 2.7, 2.6, 6.8, 2.5, 6.4 points.
TIGHTENED_TARGET_HZ = (198.7, 198.7, 800.0, 900.0, 900.0, 650.0)
#: Loose table (leaf spring only), uncoupled targets (x, y, z, rx, ry, rz), Hz: "in the same
#: frequency band as those of the CVIP 2" (2-2-1); assumption inside 15-40 Hz. The table
#: and CVIP modes then couple strongly and the coupled modes spread over 14-55 Hz (the
#: rocking pair is pushed up to ~54 Hz by the payload tilting against the table).
LOOSE_TARGET_HZ = (18.0, 18.0, 30.0, 22.0, 22.0, 24.0)
#: Ways the voice coils can lean (:attr:`VoiceCoilParams.lean`).
VOICE_COIL_LEANS: tuple[str, ...] = ("radial", "tangential", "vertical")
#: Damping ratio of the table suspension modes (assumption: bolted rods / leaf spring).
TABLE_DAMPING_RATIO = 0.02
#: Damping ratios (x, y, z, rx, ry, rz) of the tightened table: the horizontal pair
#: lightly damped, the rest at :data:`TABLE_DAMPING_RATIO`. Calibrated on thesis Table 2-2
#: (issue 17): the all-experiment reference-only fit of the 13 piezo experiments loses
#: reference x/y (thesis 65-94 %, against 99 % for the single-experiment fit of Table
#: 2-1) because the roving triad shifts the "couple of severe shaker table modes near
#: 225 Hz" between experiments. The piezo stacks reach acc_1_x/y through that pair (0.67
#: of the band power; the 16-30 Hz CVIP modes carry none), and a table-mounted 66.5 g
#: triad lowers it by 0.7 % (1.6 Hz) at every rim position. At zeta 0.02 that is a sixth
#: of the pair's half-power bandwidth and the fit hardly notices (x/y 98-99 %). Measured
#: (20 s experiments, identified Table 2-2 x / y rows, with the 700 Hz rocking of
#: the time; 83-93 / 83-91 % at 60 s with the 900 Hz one): zeta_xy 0.004 (modal 0.005)
#: 84.5-94.2 / 83.1-93.4 % (table positions 83-85, payload 87-94), 0.005 88.8-95.5 /
#: 87.8-95.0, 0.006 91.8-96.3 / 90.9-96.0, 0.008 94.7-97.1 / 94.3-97.1; a massless triad
#: at 0.004 99.1-99.2 / 99.8 %; the frequencies unchanged. 0.004 is the one that keeps
#: every x/y row at or below the thesis' best (94 %; the share of each position's
#: response outside the 13 experiments' mean is 0.061-0.139, tests/
#: test_roving_mass_spoils_one_model.py; 0.043 at 0.005). The thesis gives no damping
#: value; "severe" modes, whose shift between experiments is visible in the PSDs,
#: support a light one. The above-band modes keep 0.02 so that they do not ring through
#: the anti-alias filters. The earlier uniform 0.02 is :data:`TIGHTENED_SUSPENSION_UNIFORM`.
TIGHTENED_DAMPING_RATIOS = (0.004, 0.004, 0.02, 0.02, 0.02, 0.02)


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
        45 deg between the vertical and each coil's line of action (ignored for
        ``lean="vertical"``).
    lean : {"radial", "tangential", "vertical"}
        Which way the coils lean: the horizontal part of coil j's line of action points
        along the outward radius r_j = (cos a_j, sin a_j, 0) ("radial"), along the
        tangent t_j = (-sin a_j, cos a_j, 0) ("tangential"), or the coils push straight up
        ("vertical"). Default "radial". Why: the thesis gives no coil geometry, only its
        consequences, and radial lean is the one that fits all three. (1) Correlated
        currents were needed to move z (2-2-9): with inclined coils, independent currents
        mostly drive the horizontal plane and only their common part lifts the table.
        (2) Horizontal table modes near 225 Hz dominate the payload's vertical response
        (2-2-9). (3) The proof of concept models roving x and y equally well at n = 11
        (Table 2-6, 96-97 %). Tangential lean fails (3): equal currents then twist the
        table, and its twist mode, which the centre triad and the axial stack sensors
        cannot see by the three-fold symmetry, carried 86-91 % of the rim y variance
        (roving y 16-17 % at n = 11, s = 75, 30 s records; radial: 95-96 %). Vertical
        coils cannot drive x or y at all, which contradicts (2) and the feedforward of
        thesis 3-1. The feedforward needs horizontal force; radial lean spans the
        horizontal plane as the tangential one does (the r_j, like the t_j, sum to zero
        and span the plane), so the 3x3 current-to-force map (F_x, F_y, F_z) has the
        same singular values sqrt(3/2) sin(b) (x, y) and sqrt(3) cos(b) (z): b = 45 deg
        gives condition number sqrt(2) for either lean (checked in
        tests/test_fidelity.py). The conditioning of the full current-to-cold-plate
        acceleration transfer over 5-400 Hz is tested in tests/test_model_modes.py.
    lean_azimuths_deg : tuple of 3 float or None
        Explicit per-coil azimuth of the horizontal part of the line of action, measured
        from coil j's outward radius towards its tangent (0: radial, 90: tangential);
        overrides ``lean`` when given (for a measured or deliberately skewed geometry).
    """

    force_constant: float = 10.0
    current_range: tuple[float, float] = (-2.0, 2.0)
    radius: float = 0.12
    attach_height: float = -0.030
    angles_deg: tuple[float, float, float] = (90.0, 210.0, 330.0)
    inclination_deg: float = 45.0
    lean: str = "radial"
    lean_azimuths_deg: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        _check_positive(self, "force_constant", "radius")
        if self.lean not in VOICE_COIL_LEANS:
            raise ValueError(
                f"VoiceCoilParams.lean must be one of {VOICE_COIL_LEANS}, got {self.lean!r}"
            )
        if self.lean_azimuths_deg is not None and not (
            len(self.lean_azimuths_deg) == 3
            and all(math.isfinite(v) for v in self.lean_azimuths_deg)
        ):
            raise ValueError(
                "VoiceCoilParams.lean_azimuths_deg must be None or 3 finite angles in deg, "
                f"got {self.lean_azimuths_deg!r}"
            )
        _check_finite(self, "attach_height", "inclination_deg")
        lo, hi = self.current_range
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0 < hi):
            raise ValueError(
                f"VoiceCoilParams.current_range must be (low < 0 < high), got "
                f"{self.current_range!r}"
            )
        if self.is_vertical:
            return
        if not 0.0 < self.inclination_deg < 90.0:
            raise ValueError(
                "VoiceCoilParams.inclination_deg must lie strictly between 0 (vertical) and "
                f"90 (horizontal) to drive x, y and z, got {self.inclination_deg!r}"
            )

    @property
    def is_vertical(self) -> bool:
        """True when the coils push straight up (``lean="vertical"``, no explicit azimuths)."""
        return self.lean == "vertical" and self.lean_azimuths_deg is None

    def lean_offsets_deg(self) -> tuple[float, float, float]:
        """Per-coil azimuth of the horizontal part, from the outward radius, deg."""
        if self.lean_azimuths_deg is not None:
            return tuple(float(v) for v in self.lean_azimuths_deg)
        return (90.0,) * 3 if self.lean == "tangential" else (0.0,) * 3

    def directions(self) -> tuple[tuple[float, float, float], ...]:
        """Unit line of action of each coil (world frame, positive current).

        Notes
        -----
        d_j = cos(b) e_z + sin(b) (cos p_j, sin p_j, 0), p_j = a_j + lean offset_j, with b
        the inclination (0 for vertical coils) and a_j the coil azimuth.
        """
        b = 0.0 if self.is_vertical else math.radians(self.inclination_deg)
        out = []
        for a_deg, off in zip(self.angles_deg, self.lean_offsets_deg(), strict=True):
            p = math.radians(a_deg + off)
            out.append((math.sin(b) * math.cos(p), math.sin(b) * math.sin(p), math.cos(b)))
        return tuple(out)


def _suspension(
    target_hz: tuple[float, ...],
    zeta: float | tuple[float, ...],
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
    k_i = (2 pi f_i)^2 m_i, c_i = 2 zeta_i sqrt(k_i m_i) (``zeta`` one ratio for all six
    directions or one per direction, x, y, z, rx, ry, rz). For x, y and rz the CVIP 2 is stiff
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
    zetas = (float(zeta),) * 6 if isinstance(zeta, (int, float)) else tuple(map(float, zeta))
    if len(zetas) != 6:
        raise ValueError(f"zeta must be one ratio or six (x, y, z, rx, ry, rz), got {zeta!r}")
    c = tuple(_damping(z, ki, mi) for z, ki, mi in zip(zetas, k, masses, strict=True))
    return SuspensionParams(stiffness=k, damping=c, target_hz=tuple(target_hz))


_TABLE = TableParams()
_PEDESTAL = PedestalParams()
_RING = RingParams()
_PAYLOAD = PayloadParams()
_STACK = PiezoStackParams()
_BODIES = (_TABLE, _PEDESTAL, _RING, _PAYLOAD, _STACK)
#: Default tightened-nuts suspension (leaf spring plus three stiff rods).
TIGHTENED_SUSPENSION = _suspension(
    TIGHTENED_TARGET_HZ, TIGHTENED_DAMPING_RATIOS, *_BODIES, isolated=True
)
#: The default's targets with the earlier default damping, :data:`TABLE_DAMPING_RATIO` in
#: every direction (``replace(PlatformParams(), tightened=TIGHTENED_SUSPENSION_UNIFORM)``).
TIGHTENED_SUSPENSION_UNIFORM = _suspension(
    TIGHTENED_TARGET_HZ, TABLE_DAMPING_RATIO, *_BODIES, isolated=True
)
#: Default loose-nuts suspension (leaf spring only).
LOOSE_SUSPENSION = _suspension(LOOSE_TARGET_HZ, TABLE_DAMPING_RATIO, *_BODIES, isolated=False)
