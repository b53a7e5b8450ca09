"""Textbook baselines for the CVIP feedback besides IFF: direct velocity feedback (DVF).

Every CVIP controller ``C_pa`` (thesis 3-2) is compared with what an engineer would try
first. Integral force feedback, the baseline on the piezo stacks themselves, is in
:mod:`cvip_sim.control.iff` with both of its tuners. This module holds

* **Direct velocity feedback (DVF)**: ``u_i = -g v_i`` from a velocity (or integrated
  acceleration) signal at the actuator; with a displacement actuator in series with a
  stiff stack this is a skyhook damper. It needs an accelerometer on the payload, which
  the real CVIP does not have, so it is a reference, not a candidate.
  :func:`velocity_feedback_controller` builds it (accelerations are integrated by the
  same :func:`~cvip_sim.control.iff.leaky_integrator` as IFF), :func:`tune_dvf` tunes it
  with the single-mode objective of :func:`~cvip_sim.control.iff.tune_iff`
  (:func:`~cvip_sim.control.iff.maximise_mode_damping`: the damping ratio of one mode).

Controllers are discrete ``control.StateSpace`` in the package convention ``u = C y``
(positive feedback; the minus sign lives in the controller).
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np

from cvip_sim.control.iff import GainTuning, leaky_integrator, maximise_mode_damping
from cvip_sim.control.statespace import make_ss, sampling_time, scaled

__all__ = ["tune_dvf", "velocity_feedback_controller"]


def velocity_feedback_controller(
    gain: float,
    *,
    dt: float,
    inputs: Sequence[str],
    outputs: Sequence[str],
    sign: float = -1.0,
    integrate_leak_hz: float | None = None,
) -> control.StateSpace:
    """DVF ``u = sign * gain * v``; with ``integrate_leak_hz`` the inputs are accelerations.

    ``integrate_leak_hz=None``: the sensors give velocity (a static gain). Otherwise a
    leaky integrator with that corner turns acceleration into velocity.
    """
    if not (np.isfinite(gain) and gain >= 0):
        raise ValueError(f"velocity_feedback_controller: gain must be >= 0, got {gain!r}")
    if sign not in (-1.0, 1.0):
        raise ValueError(f"velocity_feedback_controller: sign must be +1 or -1, got {sign!r}")
    if integrate_leak_hz is None:
        n = len(inputs)
        if n != len(outputs):
            raise ValueError("velocity_feedback_controller: need as many inputs as outputs")
        return make_ss(
            np.zeros((0, 0)),
            np.zeros((0, n)),
            np.zeros((n, 0)),
            sign * gain * np.eye(n),
            dt,
            inputs=inputs,
            outputs=outputs,
        )
    li = leaky_integrator(dt, integrate_leak_hz, inputs=inputs, outputs=outputs)
    return scaled(li, sign * gain)


def tune_dvf(
    plant: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    mode_hz: float,
    integrate_leak_hz: float | None = None,
    gain_span: float = 1e4,
) -> GainTuning:
    """Tune direct velocity feedback for maximal damping of one mode (as IFF).

    The objective is that of :func:`cvip_sim.control.iff.tune_iff`: the damping ratio of the
    one mode nearest ``mode_hz`` (:func:`~cvip_sim.control.iff.maximise_mode_damping`).

    ``y`` are velocity sensors, or accelerometers when ``integrate_leak_hz`` is given
    (a leaky integrator then makes velocity).
    """
    dt = sampling_time(plant, "plant")
    names = {"inputs": list(y), "outputs": list(u)}

    def family(g: float, sign: float) -> control.StateSpace:
        return velocity_feedback_controller(
            g, dt=dt, sign=sign, integrate_leak_hz=integrate_leak_hz, **names
        )

    return maximise_mode_damping(plant, u, y, mode_hz, family, gain_span)
