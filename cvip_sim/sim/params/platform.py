"""All parameters of the set-up together: :class:`PlatformParams`."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from cvip_sim.sim.params.bodies import PayloadParams, PedestalParams, RingParams, TableParams
from cvip_sim.sim.params.isolator import PassiveLayerParams, PiezoStackParams, _heights
from cvip_sim.sim.params.scatter import ScatterParams
from cvip_sim.sim.params.sensors import (
    AccelerometerParams,
    ChargeAmplifierParams,
    PiezoSensorParams,
    RovingSensorParams,
)
from cvip_sim.sim.params.shaker import (
    LOOSE_SUSPENSION,
    TIGHTENED_SUSPENSION,
    SuspensionParams,
    VoiceCoilParams,
)
from cvip_sim.sim.params.simulation import SimulationParams

__all__ = ["PlatformParams"]

#: The default stacks: one shared (frozen) instance.
_STACK = PiezoStackParams()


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
    scatter : :class:`ScatterParams`
        Manufacturing deviations from the three-fold symmetry (default 1 % stiffness,
        0.3 mm, 0.5 deg, seed 0; ``ScatterParams.off()`` for the exactly symmetric rig).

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
    scatter: ScatterParams = field(default_factory=ScatterParams)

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
