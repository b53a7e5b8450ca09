"""Exceptions raised by the simulator when a run stops making physical sense."""

from __future__ import annotations

__all__ = ["PlantDivergedError"]


class PlantDivergedError(ValueError):
    """The simulation left its valid range: NaN, runaway motion or an actuator overdriven.

    Parameters
    ----------
    time : float
        Simulated time at which the problem was first seen, s.
    quantity : str
        What went wrong, by name (``"qpos[payload_z]"``, ``"ctrl[vc_2]"``, ...).
    detail : str
        The value and the limit, in words.

    It subclasses ``ValueError`` because the usual cause is an input (too large, or a
    parameter set that makes the model unstable), never a bug to be retried.
    """

    def __init__(self, time: float, quantity: str, detail: str) -> None:
        self.time = float(time)
        self.quantity = quantity
        self.detail = detail
        super().__init__(f"plant diverged at t = {self.time:.6f} s: {quantity}: {detail}")
