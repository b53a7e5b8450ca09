"""The envs' physics: :class:`cvip_sim.sim.batch.PlantBatch`, ``n`` copies of a plant stepped
one control sample at a time (the plant's own closed-loop path, bit for bit).

Kept as the envs' import point (dm_control's Physics side of the Physics/Task split);
the classes live in :mod:`cvip_sim.sim.batch` and the reconstruction matrix in
:mod:`cvip_sim.sim.batch_chain`; nothing is defined here.
"""

from __future__ import annotations

from cvip_sim.sim.batch import ROLLOUT_MIN_COPIES, PlantBatch, StepResult
from cvip_sim.sim.batch_chain import reconstruction_matrix

__all__ = ["ROLLOUT_MIN_COPIES", "PlantBatch", "StepResult", "reconstruction_matrix"]
