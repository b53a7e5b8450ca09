"""The plant's ports a controller connects to, by name (see :mod:`cvip_sim.sim.plant`).

The CVIP's feedback reads the three piezo sensors and drives the three piezo stacks
(thesis 3-2); the shaker feedforward drives the three voice coils (thesis 3-1).
"""

from __future__ import annotations

from cvip_sim.sim.plant_setup import INPUT_NAMES

__all__ = ["ACTUATOR_NAMES", "SENSOR_NAMES", "VOICE_COIL_NAMES"]

#: Controller inputs (plant readings) of the CVIP feedback.
SENSOR_NAMES: tuple[str, ...] = ("piezo_1", "piezo_2", "piezo_3")
#: Controller outputs (plant inputs) of the CVIP feedback.
ACTUATOR_NAMES: tuple[str, ...] = INPUT_NAMES[3:]
#: The shaker's inputs, driven by the feedforward ``C_vc``.
VOICE_COIL_NAMES: tuple[str, ...] = INPUT_NAMES[:3]
