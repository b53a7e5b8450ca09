"""Run a discrete ``control.StateSpace`` controller as a policy of ``cvip/Isolation-v0``.

The same controller object can be scored in the env loop (:class:`StateSpacePolicy`), in a
direct closed loop on :class:`cvip_sim.sim.plant.Plant` (``Plant.step``, with
:meth:`StateSpacePolicy.voltage`: the same bits) and in
:func:`cvip_sim.control.closed_loop.run_closed_loop` (same sign convention ``u_pa = C y_ps``, same
stacked ``[[A, B], [C, D]]`` product; its objective RMS agrees to 1e-9, see
``tests/test_envs_policy.py``): the adapter only rescales volts to the env's normalised
action.
"""

from __future__ import annotations

import math

import control
import numpy as np

__all__ = ["StateSpacePolicy"]


class StateSpacePolicy:
    """A discrete LTI controller from the piezo sensor readings to the piezo voltages.

    Parameters
    ----------
    controller : control.StateSpace
        Discrete, sampling time ``dt``; inputs: the three piezo sensor readings ``piezo_1..3``
        in V (the env's ``"piezo"`` observation, or its first three entries); outputs: the
        three piezo voltages ``pz_1..3`` in V. ``u_k = C x_k + D y_k``, ``x_{k+1} = A x_k
        + B y_k``: the sign convention is the controller's own (no negation is added).
    voltage_scale : float or array_like of 3
        Volts per unit action (``env.unwrapped.core.voltage_scale``, 38.3 V by default).
    dt : float
        The env's control period (``env.unwrapped.dt``); must equal the controller's.
    clip : bool
        Clip the action to [-1, 1] (the voltage saturates) instead of raising.

    Raises
    ------
    TypeError
        ``controller`` is not a ``control.StateSpace``.
    ValueError
        Continuous controller, another sampling time, not 3 inputs and 3 outputs,
        non-finite matrices, a non-positive voltage scale.

    Notes
    -----
    Use :meth:`reset` at every episode start (zero controller state); :meth:`__call__`
    maps one observation to one action; :meth:`voltage` gives the volts for a direct
    ``Plant.step`` loop (the same numbers the env applies, so both loops agree bit for bit:
    the true POI accelerations are sensitive to the last bit of the inputs).
    """

    def __init__(
        self,
        controller: control.StateSpace,
        *,
        voltage_scale: float | np.ndarray,
        dt: float = 1e-3,
        clip: bool = False,
    ) -> None:
        if not isinstance(controller, control.StateSpace):
            raise TypeError(
                f"controller must be a control.StateSpace, got {type(controller).__name__}"
            )
        if controller.dt in (None, 0, True) or not math.isclose(float(controller.dt), dt):
            raise ValueError(
                f"controller must be discrete with dt = {dt} s, got dt = {controller.dt!r}"
            )
        if controller.ninputs != 3 or controller.noutputs != 3:
            raise ValueError(
                "controller must map the 3 piezo sensor readings to the 3 piezo voltages, got "
                f"{controller.ninputs} inputs and {controller.noutputs} outputs"
            )
        matrices = (controller.A, controller.B, controller.C, controller.D)
        self.a, self.b, self.c, self.d = (np.asarray(m, dtype=float) for m in matrices)
        if not all(np.all(np.isfinite(m)) for m in (self.a, self.b, self.c, self.d)):
            raise ValueError("controller matrices must be finite")
        scale = np.broadcast_to(np.asarray(voltage_scale, dtype=float), (3,)).copy()
        if not np.all(np.isfinite(scale) & (scale > 0)):
            raise ValueError(f"voltage_scale must be finite and > 0, got {voltage_scale!r}")
        self.voltage_scale = scale
        self.clip = bool(clip)
        self.controller = controller
        self._nx = self.a.shape[0]
        self._m = np.ascontiguousarray(np.block([[self.a, self.b], [self.c, self.d]]))
        self._xy = np.zeros(self._nx + 3)

    @property
    def x(self) -> np.ndarray:
        """The controller state (a copy)."""
        return self._xy[: self._nx].copy()

    def reset(self) -> None:
        """Zero the controller state (call at every episode start)."""
        self._xy[:] = 0.0

    def voltage(self, y: np.ndarray) -> np.ndarray:
        """Advance one sample on the readings ``y``; the voltages (3,) the env would apply.

        For a direct ``Plant.step`` loop: these are ``action * voltage_scale`` with the
        action of :meth:`__call__`, i.e. the same volts to the last bit (the round trip
        through the normalised action is part of the path).
        """
        return self(y) * self.voltage_scale

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """Advance one sample; the env action (3,) (the first three entries are used)."""
        obs = np.asarray(observation, dtype=float)
        if obs.ndim != 1 or obs.size < 3 or not np.all(np.isfinite(obs[:3])):
            raise ValueError(
                f"observation must be a finite vector starting with piezo_1..3, got {obs!r}"
            )
        # One product with [[A, B], [C, D]] on [x; y], as cvip_sim.control.closed_loop does, so
        # both loops compute the controller with the same arithmetic.
        xy = self._xy
        xy[self._nx :] = obs[:3]
        out = self._m @ xy
        xy[: self._nx] = out[: self._nx]
        u = out[self._nx :]
        a = u / self.voltage_scale
        if self.clip:
            return np.clip(a, -1.0, 1.0)
        if np.any(np.abs(a) > 1.0):
            raise ValueError(
                f"controller asks for {u} V, beyond +-{self.voltage_scale} V; lower its gain "
                "or pass clip=True"
            )
        return a
