"""Closing a feedback loop ``u = K y`` around a discrete plant with named ports.

The synthesis and the recipes close loops to check stability (``closed_loop_poles``)
and to evaluate designs (``close_loop``); the loop keeps the names a user will look the
ports up by. No sign is implied: a controller designed for negative feedback is passed
as :func:`cvip_sim.control.statespace.negate` of itself.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np
from scipy import linalg

from cvip_sim.control.statespace import make_ss, matrices, require_discrete, select

__all__ = ["close_loop", "closed_loop_poles"]


def _loop_matrices(plant, controller, u, y):
    dt = require_discrete(plant, controller, names=["plant", "controller"])
    u = list(controller.output_labels) if u is None else list(u)
    y = list(controller.input_labels) if y is None else list(y)
    K = select(controller, inputs=y, outputs=u)
    in_labels = list(plant.input_labels)
    out_labels = list(plant.output_labels)
    for nm in u:
        if nm not in in_labels:
            raise KeyError(f"close_loop: u name {nm!r} is not a plant input; inputs: {in_labels}")
    for nm in y:
        if nm not in out_labels:
            raise KeyError(
                f"close_loop: y name {nm!r} is not a plant output; outputs: {out_labels}"
            )
    w = [nm for nm in in_labels if nm not in u]
    iw = [in_labels.index(nm) for nm in w]
    iu = [in_labels.index(nm) for nm in u]
    iy = [out_labels.index(nm) for nm in y]
    A, B, C, D = matrices(plant)
    Bw, Bu, Dw, Du = B[:, iw], B[:, iu], D[:, iw], D[:, iu]
    Ak, Bk, Ck, Dk = matrices(K)
    Cy, Dyw, Dyu = C[iy], Dw[iy], Du[iy]
    M = np.eye(len(y)) - Dyu @ Dk
    if np.linalg.cond(M) > 1e12:
        raise ValueError("close_loop: the loop is ill-posed (I - D_yu D_k is singular)")
    # y = M^{-1}(Cy x + Dyu Ck xk + Dyw w);  u = Ck xk + Dk y
    Yx = np.linalg.solve(M, Cy)
    Yk = np.linalg.solve(M, Dyu @ Ck)
    Yw = np.linalg.solve(M, Dyw)
    Ux, Uk, Uw = Dk @ Yx, Ck + Dk @ Yk, Dk @ Yw
    Acl = np.block([[A + Bu @ Ux, Bu @ Uk], [Bk @ Yx, Ak + Bk @ Yk]])
    Bcl = np.vstack([Bw + Bu @ Uw, Bk @ Yw])
    Ccl = np.vstack([np.hstack([C + Du @ Ux, Du @ Uk]), np.hstack([Ux, Uk])])
    Dcl = np.vstack([Dw + Du @ Uw, Uw])
    outputs = [*out_labels, *[f"{nm}:cmd" for nm in u]]
    return (Acl, Bcl, Ccl, Dcl), dt, w, outputs


def closed_loop_poles(
    plant: control.StateSpace,
    controller: control.StateSpace,
    *,
    u: Sequence[str] | None = None,
    y: Sequence[str] | None = None,
) -> np.ndarray:
    """Poles of the loop ``u = K y`` (as :func:`close_loop`, also when no input remains)."""
    (Acl, _, _, _), _, _, _ = _loop_matrices(plant, controller, u, y)
    return linalg.eigvals(Acl) if Acl.size else np.zeros(0, dtype=complex)


def close_loop(
    plant: control.StateSpace,
    controller: control.StateSpace,
    *,
    u: Sequence[str] | None = None,
    y: Sequence[str] | None = None,
) -> control.StateSpace:
    """Close ``u = K y`` (positive feedback: the controller output is the actuator command).

    Parameters
    ----------
    plant : control.StateSpace
        Generalised plant; its inputs named ``u`` are driven by the controller, the rest
        remain closed-loop inputs (at least one must remain; see
        :func:`closed_loop_poles` otherwise).
    controller : control.StateSpace
        ``K`` with inputs ``y`` (plant output names) and outputs ``u`` (plant input names).
    u, y : sequence of str, optional
        Defaults: the controller's output and input names.

    Returns
    -------
    control.StateSpace
        From the remaining plant inputs to all plant outputs followed by the actuator
        commands (named ``"<u>:cmd"``). States: plant states, then controller states.

    Raises
    ------
    KeyError
        Unknown port names.
    ValueError
        Sampling-time mismatch, no remaining input, or an ill-posed algebraic loop
        (``I - D_yu D_k`` singular).

    Notes
    -----
    No sign is implied: ``u = K y``. A controller designed for negative feedback
    ``u = -K y`` is passed as ``negate(K)``.
    """
    (Acl, Bcl, Ccl, Dcl), dt, w, outputs = _loop_matrices(plant, controller, u, y)
    if not w:
        raise ValueError(
            "close_loop: every plant input is driven by the controller, so the closed loop "
            "has no input (python-control cannot hold such a system); use closed_loop_poles"
        )
    return make_ss(Acl, Bcl, Ccl, Dcl, dt, inputs=w, outputs=outputs)
