"""Physical parameters of the CVIP 2 on its shaker table: the one source of truth.

Every number the MuJoCo model uses is a field of a frozen dataclass in this package; the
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
small functions next to the classes they feed (``_stack_derived`` and ``_passive_layer``
in :mod:`~cvip_sim.sim.params.isolator`, ``_suspension`` in
:mod:`~cvip_sim.sim.params.shaker`).
The derived stiffnesses are stored as the default field values, i.e. they describe the
hardware: changing a mass afterwards changes the frequencies, as it would on the bench
(that is what the roving-sensor mass study needs).

Frame: z up, origin at the centre of the shaker-table sensor plane (mount 1, thesis Eq.
2-78 frame Psi_s). SI throughout: lengths in m, masses in kg, angles in rad except the
fields named ``*_deg``.

The package holds one subsystem per module, each with the derivation of its numbers;
import the parameters from here (``from cvip_sim.sim.params import PlatformParams``):

- :mod:`~cvip_sim.sim.params.base`: standard gravity, the field checks and the formulas
  the derivations share (cylinder inertia, ``k = (2 pi f)^2 m``, ``c = 2 zeta sqrt(k m)``);
- :mod:`~cvip_sim.sim.params.bodies`: the rigid bodies (table top, pedestal, ring,
  payload);
- :mod:`~cvip_sim.sim.params.isolator`: the CVIP 2's two layers, the piezo stacks and the
  passive springs, derived from their mode targets;
- :mod:`~cvip_sim.sim.params.shaker`: the table's suspension in its configurations
  (derived from the mass it carries) and the voice coils;
- :mod:`~cvip_sim.sim.params.sensors`: accelerometers, piezo sensor elements, charge
  amplifier, the roving sensor's mass;
- :mod:`~cvip_sim.sim.params.simulation`: the physics integration settings;
- :mod:`~cvip_sim.sim.params.scatter`: seeded manufacturing deviations from symmetry;
- :mod:`~cvip_sim.sim.params.platform`: :class:`PlatformParams`, all of them together.
"""

from __future__ import annotations

from cvip_sim.sim.params.base import STANDARD_GRAVITY, cylinder_inertia
from cvip_sim.sim.params.bodies import PayloadParams, PedestalParams, RingParams, TableParams
from cvip_sim.sim.params.isolator import PassiveLayerParams, PiezoStackParams
from cvip_sim.sim.params.platform import PlatformParams
from cvip_sim.sim.params.scatter import ScatterParams
from cvip_sim.sim.params.sensors import (
    AccelerometerParams,
    ChargeAmplifierParams,
    PiezoSensorParams,
    RovingSensorParams,
)
from cvip_sim.sim.params.shaker import TABLE_CONFIGS, SuspensionParams, VoiceCoilParams
from cvip_sim.sim.params.simulation import SimulationParams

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
    "ScatterParams",
    "SimulationParams",
    "SuspensionParams",
    "TableParams",
    "VoiceCoilParams",
    "cylinder_inertia",
]
