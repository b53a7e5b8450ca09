"""CVIP feedback ``C_pa`` from the piezo sensors to the piezo actuators (thesis 3-2).

Nominal Wiener/IMC controller (Eqs. 3-3 .. 3-9) and the cautious Wiener filter without
(Eqs. 3-10 .. 3-16) and with (Eqs. 3-17 .. 3-22) feedback uncertainty. All designs solve

.. math::

    W = \\arg\\min_W \\| H^{aug}_{es} + H^{aug}_{eu} W H^{aug}_{ys} \\|_2^2,
    \\qquad C_{pa} = (I + W P_{ps,pa})^{-1} W,

with, from top to bottom / left to right (each block optional),

.. math::

    H^{aug}_{eu} = \\begin{bmatrix} J \\bar P_{pl,pa} \\\\ (J\\Delta P_{pl,pa})^\\sim \\\\
        \\sqrt{\\rho_{pa}}\\, \\Delta P^\\sim_{ps,pa} \\\\ \\epsilon_u I \\end{bmatrix},\\quad
    H^{aug}_{ys} = \\begin{bmatrix} \\bar P_{ps,vc} C_{vc} & (\\Delta P_{ps,vc} C_{vc})^\\sim
        & \\sqrt{\\rho_{ps}}\\, \\Delta P^\\sim_{ps,pa} & \\epsilon_y I \\end{bmatrix},

and ``H_es^aug`` zero except ``J P_pl,vc C_vc`` in its top-left block. The last row and
column are not in the thesis: a control-effort weight and a sensor-noise term
(Fraanje 2004, 2.2.3/2.2.4) that make the factorisations regular. Acceleration outputs
and the charge-amplifier high-pass of the piezo sensors put zeros at ``z = 1`` in
``J P_pl,pa`` and ``P_ps,vc``, so without them no outer factor has a stable inverse.
The real measurement noise of the sensors enters as one more column of ``H_ys``
(``noise_model``, e.g. :func:`cvip_sim.control.design.sensor_noise_model`): on the
CVIP it is about ten times the RMS that the cold-plate disturbance leaves on the piezo
sensors (2.9e-4 V against 3e-5 V), and a filter designed without it is far too
aggressive (it saturated the stacks and diverged in MuJoCo).

With ``reduction_rtol`` (of :class:`FeedbackOptions`) the design runs on a balanced
truncation of the generalised plant (:func:`cvip_sim.control.problem.cvip_problem`,
:mod:`cvip_sim.control.reduction`), and ``W`` and the IMC model ``P_ps,pa`` are truncated
too, so the controller has tens of states instead of hundreds.

Sign convention: ``u = C_pa y`` (the controller output is the piezo command as it is, no
minus sign implied). Inputs are the sensor names ``y`` (e.g. ``"piezo_1".."piezo_3"``),
outputs the actuator names ``u`` (``"pz_1".."pz_3"``).

Any second-moment-equivalent factor serves as "spectral factor" ``(.)^~`` of an
uncertainty: the cost only depends on ``F^H F`` (right factors) or ``F F^H`` (left
factors), so the factors need not be minimum phase (see :class:`Uncertainty`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from cvip_sim.control.problem import CvipProblem, cvip_problem
from cvip_sim.control.reduction import BalancedReduction, balanced_truncation
from cvip_sim.control.statespace import (
    gain,
    hstack,
    parallel,
    peak_gain,
    relabel,
    require_discrete,
    require_stable,
    scaled,
    select,
    vstack,
)
from cvip_sim.control.wiener import causal_wiener, imc_controller, wiener_error, youla_parameter

__all__ = [
    "AugmentedProblem",
    "FeedbackOptions",
    "Uncertainty",
    "augmented_problem",
    "cautious_wiener",
    "nominal_wiener",
    "uncertainty_from_models",
]


@dataclass(frozen=True)
class Uncertainty:
    """Second-moment factors of the model uncertainty (thesis Eqs. 3-12 .. 3-15, 3-20 .. 3-22).

    Attributes
    ----------
    pl_pa : control.StateSpace or None
        ``(J Delta P_pl,pa)~``, ``r1 x m`` with ``F^H F = E[(J dP)^H (J dP)]`` (Eq. 3-15).
    ps_vc : control.StateSpace or None
        ``(Delta P_ps,vc C_vc)~``, ``l x c2`` with ``F F^H = E[dH dH^H]`` (Eq. 3-13).
    ps_pa_right : control.StateSpace or None
        ``Delta P_ps,pa~`` as a control-effort weight, ``r3 x m``, ``F^H F = E[dP^H dP]``
        (Eq. 3-22); scaled by ``sqrt(rho_pa)``.
    ps_pa_left : control.StateSpace or None
        ``Delta P_ps,pa~`` as a measurement-noise shaping filter, ``l x c4``,
        ``F F^H = E[dP dP^H]`` (Eq. 3-21); scaled by ``sqrt(rho_ps)``.
    """

    pl_pa: control.StateSpace | None = None
    ps_vc: control.StateSpace | None = None
    ps_pa_right: control.StateSpace | None = None
    ps_pa_left: control.StateSpace | None = None


@dataclass(frozen=True)
class FeedbackOptions:
    """Regularisation, sensor noise and reduction of the Wiener feedback designs.

    The options :func:`nominal_wiener`, :func:`cautious_wiener` and
    :func:`augmented_problem` share; ``FeedbackOptions()`` is their default. The
    uncertainty and its weights ``rho_pa``, ``rho_ps`` stay keywords of the cautious
    design, the ports ``u, y, z`` and the weighting ``J`` keywords of every design (they
    define the problem, as for :func:`cvip_problem`). The shaker feedforward has its own
    options (:class:`cvip_sim.control.feedforward.FeedforwardOptions`: its effort weight
    is another weight, with another default).

    Attributes
    ----------
    effort_weight, sensor_noise : float
        Relative regularisation ``>= 0`` (module docstring): ``eps_u = effort_weight *
        max sigma(J P_pl,pa)``, ``eps_y = sensor_noise * max sigma(P_ps,vc C_vc)``.
    noise_model : control.StateSpace, optional
        The sensor noise the plant adds to ``y``: a stable filter from its own unit white
        inputs to outputs named ``y`` (any order), in the units of ``y`` and per sample of
        the control rate, like ``C_vc`` for the disturbance (e.g.
        :func:`cvip_sim.control.design.sensor_noise_model`). It is one more column
        block of ``H_ys`` (Fraanje 2004, 2.2.4), so the filter weighs the disturbance
        against the real measurement noise; ``sensor_noise`` then only regularises.
    reduction_rtol : float, optional
        Design on the balanced truncation of the generalised plant with this relative
        error bound (:func:`cvip_problem`), then truncate the Youla parameter ``W`` with
        the same relative bound; the controller's IMC model is the reduced ``P_ps,pa``.
        The controller has the states of both. ``None`` keeps every state.
    """

    effort_weight: float = 1e-3
    sensor_noise: float = 1e-3
    noise_model: control.StateSpace | None = None
    reduction_rtol: float | None = None


def _feedback_options(options: FeedbackOptions | None) -> FeedbackOptions:
    if options is None:
        return FeedbackOptions()
    if not isinstance(options, FeedbackOptions):
        raise TypeError(f"options must be a FeedbackOptions, got {type(options).__name__}")
    return options


def uncertainty_from_models(
    nominal: control.StateSpace,
    variants: Sequence[control.StateSpace],
    disturbance: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    z: Sequence[str],
    weighting: control.StateSpace | None = None,
    reduction_rtol: float | None = None,
    nominal_problem: CvipProblem | None = None,
) -> Uncertainty:
    """Uncertainty factors from a set of plausible plants (e.g. payload mass +-x %).

    Parameters
    ----------
    nominal : control.StateSpace
        The design model ``P_bar``.
    variants : sequence of control.StateSpace
        ``K >= 1`` alternative models with the same ports (e.g. identified on other data
        or built with other parameters).
    disturbance, u, y, z, weighting, reduction_rtol
        As for :func:`cvip_problem`; with ``reduction_rtol`` every model is reduced
        (with its own scaling) before the differences are taken, and each stacked factor
        is truncated again with the same relative bound.
    nominal_problem : CvipProblem, optional
        ``cvip_problem`` of ``nominal`` with these arguments, if the caller has it
        (:func:`cvip_sim.control.design.design_controller` keeps one per bound).

    Returns
    -------
    Uncertainty
        All four factors.

    Notes
    -----
    With ``dP_k = P_k - P_bar`` the sample second moments are matched exactly by stacking:
    right factors ``F = [dP_1; ...; dP_K] / sqrt(K)`` (``F^H F = mean dP_k^H dP_k``), left
    factors ``F = [dP_1, ..., dP_K] / sqrt(K)`` (``F F^H = mean dP_k dP_k^H``).
    """
    if len(variants) == 0:
        raise ValueError("uncertainty_from_models: variants is empty")
    opts = {"u": u, "y": y, "z": z, "reduction_rtol": reduction_rtol}
    base = nominal_problem
    if base is None:
        base = cvip_problem(nominal, disturbance, weighting=weighting, **opts)
    probs = [cvip_problem(v, disturbance, weighting=base.weighting, **opts) for v in variants]
    k = len(probs)
    scale = 1.0 / np.sqrt(k)

    def diff(a, b):
        d = parallel(a, b, signs=[scale, -scale])
        return d

    d_eu = [diff(pr.h_eu, base.h_eu) for pr in probs]
    d_ys = [diff(pr.h_ys, base.h_ys) for pr in probs]
    d_yu = [diff(pr.p_yu, base.p_yu) for pr in probs]

    def rows(blocks, tag):
        names = [f"{tag}{i}:{nm}" for i, b in enumerate(blocks) for nm in b.output_labels]
        return vstack(*blocks, outputs=names)

    def cols(blocks, tag):
        names = [f"{tag}{i}:{nm}" for i, b in enumerate(blocks) for nm in b.input_labels]
        return hstack(*blocks, inputs=names)

    def reduced(factor):
        # The stacked differences carry the states of every model; their second moments
        # need far fewer (the models differ in a few modes).
        if reduction_rtol is None:
            return factor
        return balanced_truncation(factor, rtol=reduction_rtol).system

    return Uncertainty(
        pl_pa=reduced(rows(d_eu, "dJPpa")),
        ps_vc=reduced(cols(d_ys, "dPvc")),
        ps_pa_right=reduced(rows(d_yu, "dPpa")),
        ps_pa_left=reduced(cols(d_yu, "dPpa")),
    )


@dataclass(frozen=True)
class AugmentedProblem:
    """The stacked Wiener problem of Eq. 3-19 and the IMC feedback path.

    ``W = argmin ||h_es + h_eu W h_ys||_2`` and ``C_pa = (I + W p_yu)^{-1} W``;
    ``reduction`` is the balanced truncation of the generalised plant, if one was asked
    for (:func:`cvip_problem`).
    """

    h_es: control.StateSpace
    h_eu: control.StateSpace
    h_ys: control.StateSpace
    p_yu: control.StateSpace
    reduction: BalancedReduction | None = None

    def cost(self, controller: control.StateSpace) -> float:
        """The design cost ``||h_es + h_eu W h_ys||_2^2`` reached by any controller.

        ``W = C (I - P_ps,pa C)^{-1}``; a controller that does not stabilise the model
        gives an unstable ``W`` and raises ``ValueError``.
        """
        w = youla_parameter(controller, self.p_yu)
        require_stable(w, "Youla parameter of controller (it does not stabilise the model)")
        return wiener_error(self.h_es, self.h_eu, w, self.h_ys).h2_norm_squared()


def augmented_problem(
    plant: control.StateSpace,
    disturbance: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    z: Sequence[str],
    weighting: control.StateSpace | None = None,
    uncertainty: Uncertainty | None = None,
    rho_pa: float = 0.0,
    rho_ps: float = 0.0,
    options: FeedbackOptions | None = None,
    problem: CvipProblem | None = None,
) -> AugmentedProblem:
    """Stack the blocks of Eq. 3-19 (parameters as :func:`cautious_wiener`)."""
    u, y, z = list(u), list(y), list(z)
    options = _feedback_options(options)
    for label, val in (
        ("rho_pa", rho_pa),
        ("rho_ps", rho_ps),
        ("effort_weight", options.effort_weight),
        ("sensor_noise", options.sensor_noise),
    ):
        if not (np.isfinite(val) and val >= 0):
            raise ValueError(f"cautious_wiener: {label} must be finite and >= 0, got {val!r}")
    unc = uncertainty if uncertainty is not None else Uncertainty()
    if not isinstance(unc, Uncertainty):
        raise TypeError(f"uncertainty must be an Uncertainty, got {type(unc).__name__}")
    if rho_pa > 0 and unc.ps_pa_right is None:
        raise ValueError("cautious_wiener: rho_pa > 0 needs uncertainty.ps_pa_right")
    if rho_ps > 0 and unc.ps_pa_left is None:
        raise ValueError("cautious_wiener: rho_ps > 0 needs uncertainty.ps_pa_left")
    noise_block = None
    if options.noise_model is not None:
        noise_block = _noise_block(options.noise_model, y, float(plant.dt))
    prob = (
        problem
        if problem is not None
        else cvip_problem(
            plant,
            disturbance,
            u=u,
            y=y,
            z=z,
            weighting=weighting,
            reduction_rtol=options.reduction_rtol,
        )
    )
    dt = float(plant.dt)
    m, l = len(u), len(y)

    row_blocks = [prob.h_eu]
    if unc.pl_pa is not None:
        row_blocks.append(unc.pl_pa)
    if rho_pa > 0:
        row_blocks.append(scaled(unc.ps_pa_right, np.sqrt(rho_pa)))
    eps_u = options.effort_weight * peak_gain(prob.h_eu)
    if eps_u > 0:
        row_blocks.append(gain(eps_u * np.eye(m), dt, inputs=u))
    col_blocks = [prob.h_ys]
    if unc.ps_vc is not None:
        col_blocks.append(unc.ps_vc)
    if rho_ps > 0:
        col_blocks.append(scaled(unc.ps_pa_left, np.sqrt(rho_ps)))
    if noise_block is not None:
        col_blocks.append(noise_block)
    eps_y = options.sensor_noise * peak_gain(prob.h_ys)
    if eps_y > 0:
        col_blocks.append(gain(eps_y * np.eye(l), dt, outputs=y))
    for b in row_blocks:
        if b.ninputs != m:
            raise ValueError(f"uncertainty right factor has {b.ninputs} inputs, expected {m}")
    for b in col_blocks:
        if b.noutputs != l:
            raise ValueError(f"uncertainty left factor has {b.noutputs} outputs, expected {l}")
    require_discrete(*row_blocks, *col_blocks)
    for b in (*row_blocks, *col_blocks):
        require_stable(b, "uncertainty factor")

    n_rows = sum(b.noutputs for b in row_blocks)
    n_cols = sum(b.ninputs for b in col_blocks)
    e_names = [f"e{i}" for i in range(n_rows)]
    s_names = [f"s{i}" for i in range(n_cols)]
    h_eu = vstack(*[relabel(b, inputs=u) for b in row_blocks], outputs=e_names)
    h_ys = hstack(*[relabel(b, outputs=y) for b in col_blocks], inputs=s_names)
    ne, ns = prob.h_es.noutputs, prob.h_es.ninputs
    h_es = prob.h_es
    if n_cols > ns:
        h_es = hstack(h_es, gain(np.zeros((ne, n_cols - ns)), dt), inputs=s_names)
    if n_rows > ne:
        h_es = vstack(h_es, gain(np.zeros((n_rows - ne, n_cols)), dt), outputs=e_names)
    h_es = relabel(h_es, inputs=s_names, outputs=e_names)
    return AugmentedProblem(
        h_es=h_es, h_eu=h_eu, h_ys=h_ys, p_yu=prob.p_yu, reduction=prob.reduction
    )


def _noise_block(noise_model, y, dt) -> control.StateSpace:
    """The sensor-noise shaping filter with its outputs in the order of ``y``."""
    if not isinstance(noise_model, control.StateSpace):
        raise TypeError(
            f"noise_model must be a control.StateSpace, got {type(noise_model).__name__}"
        )
    require_discrete(noise_model, names=["noise_model"])
    if not np.isclose(float(noise_model.dt), dt):
        raise ValueError(f"noise_model has dt {noise_model.dt}, the plant {dt}")
    outs = list(noise_model.output_labels)
    if sorted(outs) != sorted(y):
        raise KeyError(f"noise_model outputs {outs} must be the sensor names y {list(y)}")
    require_stable(noise_model, "noise_model")
    return select(noise_model, outputs=list(y))


def cautious_wiener(
    plant: control.StateSpace,
    disturbance: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    z: Sequence[str],
    weighting: control.StateSpace | None = None,
    uncertainty: Uncertainty | None = None,
    rho_pa: float = 0.0,
    rho_ps: float = 0.0,
    options: FeedbackOptions | None = None,
    problem: CvipProblem | None = None,
) -> control.StateSpace:
    """Cautious Wiener filter via IMC (thesis Eqs. 3-11/3-16, and 3-19 with ``rho``).

    Parameters
    ----------
    plant, disturbance, u, y, z, weighting
        As for :func:`cvip_problem`.
    uncertainty : Uncertainty, optional
        Factors of the model uncertainty; ``None`` gives the nominal filter (Eq. 3-6).
        ``pl_pa`` and ``ps_vc`` enter as in Eq. 3-11 (no feedback uncertainty).
    rho_pa, rho_ps : float
        Weights ``>= 0`` of the artificial feedback-uncertainty paths of Eq. 3-19:
        ``Delta P_ps,pa~`` as a control-effort weight and as a measurement-noise shaping
        filter. Nonzero values need the matching factor in ``uncertainty``.
    options : FeedbackOptions, optional
        Effort weight, sensor-noise regularisation, the sensor noise model and the
        reduction bound; default ``FeedbackOptions()``.
    problem : CvipProblem, optional
        ``cvip_problem(plant, disturbance, u=u, y=y, z=z, weighting=weighting,
        reduction_rtol=options.reduction_rtol)``, if the caller has it: it does not depend
        on the effort weight, so an effort search computes it once
        (:func:`cvip_sim.control.design.design_controller`).

    Returns
    -------
    control.StateSpace
        ``C_pa`` with inputs ``y`` and outputs ``u``; ``u = C_pa y``.

    Raises
    ------
    KeyError, ValueError
        As for :func:`cvip_problem`; negative weights; a ``rho`` without its factor;
        uncertainty factors of the wrong size; singular factorisations.
    TypeError
        ``options`` not a :class:`FeedbackOptions`.
    """
    options = _feedback_options(options)
    prob = augmented_problem(
        plant,
        disturbance,
        u=u,
        y=y,
        z=z,
        weighting=weighting,
        uncertainty=uncertainty,
        rho_pa=rho_pa,
        rho_ps=rho_ps,
        options=options,
        problem=problem,
    )
    w = causal_wiener(prob.h_es, prob.h_eu, prob.h_ys)
    p_yu = prob.p_yu
    rtol = options.reduction_rtol
    if rtol is not None:
        # W is stable (a Youla parameter), so it is reduced like the plant; so is the IMC
        # model P_ps,pa, whose truncation error joins the model error the loop tolerates.
        w = balanced_truncation(w, rtol=rtol).system
        p_yu = balanced_truncation(p_yu, rtol=rtol).system
    return imc_controller(w, p_yu)


def nominal_wiener(
    plant: control.StateSpace,
    disturbance: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    z: Sequence[str],
    weighting: control.StateSpace | None = None,
    options: FeedbackOptions | None = None,
    problem: CvipProblem | None = None,
) -> control.StateSpace:
    """Nominal Wiener filter with IMC conversion, thesis Eqs. 3-3 .. 3-9.

    ``W = -H_eu,o^+ [H_eu,i~ H_es H_ys,ci~]_+ H_ys,co^+`` and
    ``C_pa = (I + W P_ps,pa)^{-1} W``; parameters as :func:`cautious_wiener` without
    uncertainty. H2-optimal over all controllers that stabilise the (stable) model, for
    the regularised cost ``E[|e|^2 + eps_u^2 |u|^2]`` with sensor noise of level
    ``eps_y``.
    """
    return cautious_wiener(
        plant, disturbance, u=u, y=y, z=z, weighting=weighting, options=options, problem=problem
    )
