"""Causal and non-causal Wiener filters and the internal-model-control (IMC) conversion.

The one problem behind every controller of thesis chapter 3 (Eqs. 3-1, 3-6, 3-11, 3-19):

.. math::

    W = \\arg\\min_W \\| H_{es} + H_{eu} W H_{ys} \\|_2^2 ,

``s`` unit-variance white noise, ``H_es`` its path to the error, ``H_eu`` the path from the
filter output to the error, ``H_ys`` the path from ``s`` to the filter input. Over stable
causal ``W`` the solution is (Fraanje 2004, Thm 2.1; thesis Eq. 3-6)

.. math::

    W = -H_{eu,o}^{\\dagger} [H_{eu,i}^\\sim H_{es} H_{ys,ci}^\\sim]_+ H_{ys,co}^{\\dagger},

with ``H_eu = H_eu,i H_eu,o`` inner-outer and ``H_ys = H_ys,co H_ys,ci`` outer-inner.
Without the causality constraint the brackets go away.
"""

from __future__ import annotations

import control
import numpy as np

from cvip_sim.control.factorization import inner_outer, outer_inner, pinv
from cvip_sim.control.interconnect import close_loop
from cvip_sim.control.realization import balance_states, minimal_realization
from cvip_sim.control.statespace import (
    gain,
    hstack,
    make_ss,
    matrices,
    negate,
    parallel,
    require_discrete,
    require_stable,
    select,
    series,
)
from cvip_sim.control.twosided import TwoSided, adjoint, causal_adleft, causal_adright

__all__ = [
    "causal_wiener",
    "imc_controller",
    "noncausal_wiener",
    "wiener_error",
    "youla_parameter",
]


def _check_problem(h_es, h_eu, h_ys) -> None:
    require_discrete(h_es, h_eu, h_ys, names=["h_es", "h_eu", "h_ys"])
    for sys, label in ((h_es, "h_es"), (h_eu, "h_eu"), (h_ys, "h_ys")):
        require_stable(sys, label)
    if h_es.noutputs != h_eu.noutputs:
        raise ValueError(f"h_es has {h_es.noutputs} error outputs but h_eu has {h_eu.noutputs}")
    if h_es.ninputs != h_ys.ninputs:
        raise ValueError(f"h_es has {h_es.ninputs} noise inputs but h_ys has {h_ys.ninputs}")


def _relabel(sys: control.StateSpace, inputs, outputs) -> control.StateSpace:
    A, B, C, D = matrices(sys)
    return make_ss(A, B, C, D, sys.dt, inputs=list(inputs), outputs=list(outputs))


def causal_wiener(
    h_es: control.StateSpace, h_eu: control.StateSpace, h_ys: control.StateSpace
) -> control.StateSpace:
    """Stable causal ``W`` minimising ``||H_es + H_eu W H_ys||_2`` (thesis Eq. 3-6).

    Parameters
    ----------
    h_es : control.StateSpace
        ``n_e x n_s``, stable: noise to error.
    h_eu : control.StateSpace
        ``n_e x m``, stable, tall, full column rank on the unit circle: filter output to
        error. Its input names become the names of the outputs of ``W``.
    h_ys : control.StateSpace
        ``l x n_s``, stable, wide, full row rank on the unit circle: noise to filter input.
        Its output names become the names of the inputs of ``W``.

    Returns
    -------
    control.StateSpace
        ``W`` (m x l); states: those of ``h_eu``, ``h_es`` and ``h_ys``.

    Raises
    ------
    ValueError
        Continuous-time or unstable data, mismatched dimensions or sampling times, or
        factors with zeros on the unit circle (regularise: stack an effort weight under
        ``h_eu`` and a noise term beside ``h_ys``).

    Notes
    -----
    ``[H_i~ H_es H_ci~]_+ = [H_i~ [H_es H_ci~]_+]_+`` because ``H_i~`` times a strictly
    anti-causal system is strictly anti-causal; so Listing B.15 and then Listing B.14 give
    the bracket with the states of ``H_es`` only.
    """
    _check_problem(h_es, h_eu, h_ys)
    h_es, h_eu, h_ys = (minimal_realization(h) for h in (h_es, h_eu, h_ys))
    hi, ho = inner_outer(h_eu, name="eu_o")
    hco, hci = outer_inner(h_ys, name="ys_co")
    bracket = causal_adleft(hi, causal_adright(h_es, hci))
    w = minimal_realization(negate(series(pinv(ho), bracket, pinv(hco))))
    return _relabel(w, h_ys.output_labels, h_eu.input_labels)


def noncausal_wiener(
    h_es: control.StateSpace, h_eu: control.StateSpace, h_ys: control.StateSpace
) -> TwoSided:
    """The unconstrained (two-sided) minimiser ``-H_eu,o^+ H_eu,i~ H_es H_ys,ci~ H_ys,co^+``.

    For offline signals (thesis 3-1 remark); apply it with :meth:`TwoSided.apply`. Its
    error variance is never above the causal one: the causal filter solves the same
    problem on a smaller set.

    Raises
    ------
    ValueError
        As :func:`causal_wiener`.
    """
    _check_problem(h_es, h_eu, h_ys)
    h_es, h_eu, h_ys = (minimal_realization(h) for h in (h_es, h_eu, h_ys))
    hi, ho = inner_outer(h_eu, name="eu_o")
    hco, hci = outer_inner(h_ys, name="ys_co")
    w = -(TwoSided.from_causal(pinv(ho)) @ adjoint(hi) @ h_es @ adjoint(hci) @ pinv(hco))
    return TwoSided(
        _relabel(w.causal, h_ys.output_labels, h_eu.input_labels),
        _relabel(w.anticausal, h_eu.input_labels, h_ys.output_labels),
    )


def wiener_error(
    h_es: control.StateSpace,
    h_eu: control.StateSpace,
    w: control.StateSpace | TwoSided,
    h_ys: control.StateSpace,
) -> TwoSided:
    """The error system ``H_es + H_eu W H_ys``; ``.h2_norm_squared()`` is its variance."""
    _check_problem(h_es, h_eu, h_ys)
    if isinstance(w, TwoSided):
        return TwoSided.from_causal(h_es) + TwoSided.from_causal(h_eu) @ w @ h_ys
    return TwoSided.from_causal(parallel(h_es, series(h_eu, w, h_ys)))


def imc_controller(w: control.StateSpace, p_yu: control.StateSpace) -> control.StateSpace:
    """Feedback controller ``C = (I + W P)^{-1} W`` of an IMC design (thesis Eq. 3-9).

    Parameters
    ----------
    w : control.StateSpace
        Youla/IMC parameter (m x l), acting on the disturbance estimate ``y - P u``.
    p_yu : control.StateSpace
        Model of the feedback path, actuators to sensors (l x m). Its input names become
        the controller's output names, its output names the controller's input names.

    Returns
    -------
    control.StateSpace
        ``C`` with ``u = C y`` (positive feedback: no minus sign is implied). States:
        those of ``w`` then those of ``p_yu``.

    Raises
    ------
    ValueError
        Dimension or sampling-time mismatch, or an ill-posed loop.

    Notes
    -----
    ``u = W (y - P u)``. With the exact model the closed loop from any disturbance is
    affine in ``W`` (``u = W d``), so it is stable for every stable ``W`` and stable ``P``.
    """
    dt = require_discrete(w, p_yu, names=["w", "p_yu"])
    if (w.ninputs, w.noutputs) != (p_yu.noutputs, p_yu.ninputs):
        raise ValueError(
            f"imc_controller: w is {w.noutputs}x{w.ninputs} but p_yu is "
            f"{p_yu.noutputs}x{p_yu.ninputs}; expected w m x l for p_yu l x m"
        )
    y_names = list(p_yu.output_labels)
    u_names = list(p_yu.input_labels)
    r_names = [f"{nm}:in" for nm in y_names]
    d_names = [f"{nm}:dhat" for nm in y_names]
    # Generalised plant: inputs (y_in, u), output dhat = y_in - P u.
    ident = gain(np.eye(len(y_names)), dt, inputs=r_names, outputs=d_names)
    gp = hstack(ident, negate(_relabel(p_yu, u_names, d_names)), inputs=[*r_names, *u_names])
    loop = close_loop(gp, _relabel(w, d_names, u_names), u=u_names, y=d_names)
    c = select(loop, outputs=[f"{nm}:cmd" for nm in u_names])
    return balance_states(_relabel(c, y_names, u_names))


def youla_parameter(
    controller: control.StateSpace, p_yu: control.StateSpace
) -> control.StateSpace:
    """``W = C (I - P C)^{-1}``: the IMC parameter of a positive-feedback controller.

    It maps the disturbance part of the sensor signal to the actuators; ``C`` stabilises
    the stable loop ``(P, C)`` iff ``W`` is stable. Inverse of :func:`imc_controller`.
    """
    dt = require_discrete(controller, p_yu, names=["controller", "p_yu"])
    y_names = list(p_yu.output_labels)
    u_names = list(p_yu.input_labels)
    d_names = [f"{nm}:d" for nm in y_names]
    ident = gain(np.eye(len(y_names)), dt, inputs=d_names, outputs=y_names)
    gp = hstack(ident, p_yu, inputs=[*d_names, *u_names])
    loop = close_loop(gp, _relabel(controller, y_names, u_names), u=u_names, y=y_names)
    w = select(loop, outputs=[f"{nm}:cmd" for nm in u_names])
    return balance_states(_relabel(w, y_names, u_names))
