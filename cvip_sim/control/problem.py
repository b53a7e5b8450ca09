"""The generalised plant of the CVIP feedback designs (thesis Eqs. 3-3 .. 3-5, 3-9).

:func:`cvip_problem` selects the four plant blocks the Wiener designs of
:mod:`cvip_sim.control.feedback` need (``J P_pl,vc C_vc``, ``P_ps,vc C_vc``, ``J P_pl,pa``
and the IMC path ``P_ps,pa``) from one plant with named ports, and optionally replaces them
by a balanced truncation of the scaled generalised plant, so that the reduced blocks share
their states.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from cvip_sim.control.reduction import BalancedReduction, balanced_truncation
from cvip_sim.control.statespace import (
    block_diag,
    gain,
    peak_gain,
    relabel,
    require_discrete,
    require_stable,
    scaled,
    select,
    series,
)
from cvip_sim.control.weighting import band_weighting

__all__ = ["CvipProblem", "cvip_problem"]


@dataclass(frozen=True)
class CvipProblem:
    """The blocks of thesis Eqs. 3-3 .. 3-5 for one plant model.

    Attributes
    ----------
    h_es : ``J P_pl,vc C_vc`` (Eq. 3-3).
    h_ys : ``P_ps,vc C_vc`` (Eq. 3-4).
    h_eu : ``J P_pl,pa`` (Eq. 3-5).
    p_yu : ``P_ps,pa``, the feedback path of the IMC conversion (Eq. 3-9).
    weighting : ``J``.
    """

    h_es: control.StateSpace
    h_ys: control.StateSpace
    h_eu: control.StateSpace
    p_yu: control.StateSpace
    weighting: control.StateSpace
    reduction: BalancedReduction | None = None


def cvip_problem(
    plant: control.StateSpace,
    disturbance: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    z: Sequence[str],
    weighting: control.StateSpace | None = None,
    reduction_rtol: float | None = None,
) -> CvipProblem:
    """Assemble ``H_es, H_ys, H_eu, P_ps,pa`` (Eqs. 3-3 .. 3-5) from a plant with named ports.

    Parameters
    ----------
    plant : control.StateSpace
        Discrete plant; must contain inputs ``u`` and the disturbance's outputs, outputs
        ``y`` and ``z``. Selected blocks must be stable.
    disturbance : control.StateSpace
        From unit white noise ``s`` to plant inputs (its output names are plant input
        names), e.g. the shaker feedforward ``C_vc``.
    u, y, z : sequence of str
        Piezo actuator inputs, piezo sensor outputs, payload (performance) outputs.
    weighting : control.StateSpace, optional
        ``J`` with inputs named ``z``; default :func:`band_weighting` (10-40 Hz).
    reduction_rtol : float, optional
        Reduce the generalised plant (Notes) by balanced truncation with this relative
        error bound (:func:`cvip_sim.control.reduction.balanced_truncation`); ``None``
        keeps every state.

    Returns
    -------
    CvipProblem
        With ``reduction`` set to the :class:`BalancedReduction` of the scaled generalised
        plant when ``reduction_rtol`` is given.

    Raises
    ------
    KeyError
        Unknown names, or a ``weighting`` whose inputs are not ``z``.
    ValueError
        Continuous-time or unstable models, dt mismatch, a non-positive ``reduction_rtol``.

    Notes
    -----
    The reduction acts on the generalised plant

    .. math::

        G = \\begin{bmatrix} S_e^{-1} & \\\\ & S_y^{-1} \\end{bmatrix}
            \\begin{bmatrix} J P_{pl,vc} C_{vc} & J P_{pl,pa} \\\\
                P_{ps,vc} C_{vc} & P_{ps,pa} \\end{bmatrix}
            \\begin{bmatrix} I & \\\\ & S_u \\end{bmatrix},

    one realisation whose four blocks share the states of ``J``, the plant and
    ``C_vc`` (so the reduced blocks share theirs too, and the IMC controller carries
    them once). The static scalings make the sizes of three blocks one:
    ``S_e = max sigma(H_es)``, ``S_y = max sigma(H_ys)`` and ``S_u = S_e / max
    sigma(H_eu)`` (peak gains on a frequency grid, which can miss a lightly damped peak:
    27 % below the piston mode's on the 1.2-payload test plant). The fourth,
    ``P_ps,pa S_u / S_y``, is then fixed (13.8 on the test plant) and sets ``sigma_1``
    (7.7), so the bound ``error_bound = 2 sum_{i>r} sigma_i <= rtol sigma_1`` is not
    ``rtol`` of every block: what holds is that no block's error exceeds ``error_bound``
    times its scale (``S_e``, ``S_y``, ``S_e / S_u``, ``S_y / S_u``). The reduced blocks
    are scaled back.
    """
    u, y, z = list(u), list(y), list(z)
    dt = require_discrete(plant, disturbance, names=["plant", "disturbance"])
    require_stable(disturbance, "disturbance")
    d_names = list(disturbance.output_labels)
    overlap = set(d_names) & set(u)
    if overlap:
        raise ValueError(f"disturbance drives the actuator inputs {sorted(overlap)}")
    if weighting is None:
        weighting = band_weighting(z, dt)
    require_discrete(plant, weighting, names=["plant", "weighting"])
    if list(weighting.input_labels) != z:
        raise KeyError(f"weighting inputs {list(weighting.input_labels)} must be the z names {z}")
    require_stable(weighting, "weighting")
    p_zd = select(plant, inputs=d_names, outputs=z)
    p_zu = select(plant, inputs=u, outputs=z)
    p_yd = select(plant, inputs=d_names, outputs=y)
    p_yu = select(plant, inputs=u, outputs=y)
    for sys, label in ((p_zd, "P_pl,vc"), (p_zu, "P_pl,pa"), (p_yd, "P_ps,vc"), (p_yu, "P_ps,pa")):
        require_stable(sys, f"plant block {label}")
    full = CvipProblem(
        h_es=series(weighting, p_zd, disturbance),
        h_ys=series(p_yd, disturbance),
        h_eu=series(weighting, p_zu),
        p_yu=p_yu,
        weighting=weighting,
    )
    if reduction_rtol is None:
        return full
    if not (np.isfinite(reduction_rtol) and reduction_rtol > 0):
        raise ValueError(f"reduction_rtol must be finite and > 0, got {reduction_rtol!r}")
    return _reduced_problem(full, plant, disturbance, u=u, y=y, z=z, rtol=reduction_rtol)


def _reduced_problem(full, plant, disturbance, *, u, y, z, rtol) -> CvipProblem:
    dt = float(plant.dt)
    d_names = list(disturbance.output_labels)
    s_names = list(disturbance.input_labels)
    weighting = full.weighting
    e_names = list(weighting.output_labels)
    s_e = peak_gain(full.h_es)
    s_y = peak_gain(full.h_ys)
    g_eu = peak_gain(full.h_eu)
    if min(s_e, s_y, g_eu) <= 0:
        raise ValueError(
            "reduction: a block of the generalised plant is zero (H_es, H_ys or H_eu); "
            "nothing to design"
        )
    s_u = s_e / g_eu
    core = select(plant, inputs=[*d_names, *u], outputs=[*z, *y])
    left = block_diag(
        scaled(weighting, 1.0 / s_e), gain(np.eye(len(y)) / s_y, dt, inputs=y, outputs=y)
    )
    right = block_diag(disturbance, gain(s_u * np.eye(len(u)), dt, inputs=u, outputs=u))
    g = relabel(series(left, core, right), inputs=[*s_names, *u], outputs=[*e_names, *y])
    red = balanced_truncation(g, rtol=rtol)
    g_r = red.system
    unscale_e = gain(s_e * np.eye(len(e_names)), dt, inputs=e_names, outputs=e_names)
    unscale_y = gain(s_y * np.eye(len(y)), dt, inputs=y, outputs=y)
    unscale_u = gain(np.eye(len(u)) / s_u, dt, inputs=u, outputs=u)

    def block(outs, ins):
        return select(g_r, inputs=ins, outputs=outs)

    return CvipProblem(
        h_es=series(unscale_e, block(e_names, s_names)),
        h_ys=series(unscale_y, block(y, s_names)),
        h_eu=series(unscale_e, block(e_names, u), unscale_u),
        p_yu=series(unscale_y, block(y, u), unscale_u),
        weighting=weighting,
        reduction=red,
    )
