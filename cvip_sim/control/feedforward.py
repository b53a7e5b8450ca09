"""Shaker-table feedforward ``C_vc`` (thesis 3-1, Eqs. 3-1 and 3-2).

The voice coils are driven by ``u_vc = C_vc s`` with ``s`` unit white noise, so that the
table (the pedestal bottom, "cold plate" point) moves like the cold plate of the noise
model ``G_n``: ``min ||P_st,vc C_vc - G_n||_2``. The causal solution is the Wiener filter
``C_vc = P_o^+ [P_i~ G_n]_+`` (Eq. 3-2); offline, the brackets can be dropped (remark in
3-1), see :func:`shaker_feedforward_noncausal`.

Two additions the thesis leaves implicit, both explicit parameters here:

* ``effort_weight``: acceleration outputs have zeros at ``z = 1`` (no static
  acceleration from a bounded force), so ``P_st,vc`` has no outer factor with a stable
  inverse. We minimise ``||P C - G_n||^2 + eps^2 ||C||^2`` instead, i.e. stack
  ``eps I`` under ``P``, with ``eps = effort_weight * max_w sigma_max(P)``.
* ``delay``: only the *spectrum* of ``G_n s`` matters on the shaker (``s`` is a fictitious
  noise), and ``G_n z^-d`` has the same spectrum. Targeting it lets a causal filter
  absorb the input-output delay of the plant (a fixed-lag smoother); ``delay=0`` is
  Eq. 3-2 as written.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np

from cvip_sim.control.statespace import (
    gain,
    make_ss,
    matrices,
    negate,
    peak_gain,
    require_discrete,
    require_stable,
    select,
    series,
    vstack,
)
from cvip_sim.control.twosided import TwoSided
from cvip_sim.control.wiener import causal_wiener, noncausal_wiener

__all__ = ["delay_line", "shaker_feedforward", "shaker_feedforward_noncausal"]


def delay_line(n_channels: int, delay: int, dt: float, names: Sequence[str]) -> control.StateSpace:
    """``z^-delay I`` on ``n_channels`` channels (a shift register), ports named ``names``."""
    if delay < 0 or int(delay) != delay:
        raise ValueError(f"delay must be a non-negative integer number of samples, got {delay!r}")
    delay = int(delay)
    if delay == 0:
        return gain(np.eye(n_channels), dt, inputs=names, outputs=names)
    n = n_channels * delay
    A = np.zeros((n, n))
    A[n_channels:, :-n_channels] = np.eye(n - n_channels)
    B = np.zeros((n, n_channels))
    B[:n_channels] = np.eye(n_channels)
    C = np.zeros((n_channels, n))
    C[:, -n_channels:] = np.eye(n_channels)
    return make_ss(A, B, C, np.zeros((n_channels, n_channels)), dt, inputs=names, outputs=names)


def _problem(plant, noise_model, u, y, effort_weight, delay):
    require_discrete(plant, noise_model, names=["plant", "noise_model"])
    if noise_model.noutputs != len(y):
        raise ValueError(
            f"noise_model has {noise_model.noutputs} outputs but y names {len(y)} signals"
        )
    require_stable(noise_model, "noise_model")
    p = select(plant, inputs=u, outputs=y)
    require_stable(p, "plant (voice coils to table)")
    if not (np.isfinite(effort_weight) and effort_weight >= 0):
        raise ValueError(f"effort_weight must be finite and >= 0, got {effort_weight!r}")
    dt = float(plant.dt)
    s_names = list(noise_model.input_labels)
    e_names = [*y, *[f"effort:{nm}" for nm in u]]
    eps = effort_weight * peak_gain(p)
    h_eu = vstack(p, gain(eps * np.eye(len(u)), dt, inputs=list(u)), outputs=e_names)
    target = series(noise_model, delay_line(len(s_names), delay, dt, s_names))
    A, B, C, D = matrices(target)
    target = make_ss(A, B, C, D, dt, inputs=s_names, outputs=list(y))
    h_es = vstack(
        negate(target),
        gain(np.zeros((len(u), len(s_names))), dt, inputs=s_names),
        outputs=e_names,
    )
    h_ys = gain(np.eye(len(s_names)), dt, inputs=s_names, outputs=s_names)
    return h_es, h_eu, h_ys


def shaker_feedforward(
    plant: control.StateSpace,
    noise_model: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    effort_weight: float = 1e-4,
    delay: int = 0,
) -> control.StateSpace:
    """Causal Wiener feedforward ``C_vc`` from white noise to the voice coils (Eq. 3-2).

    Parameters
    ----------
    plant : control.StateSpace
        Discrete plant model containing the path from the voice coils (inputs ``u``) to
        the table/cold-plate acceleration (outputs ``y``); other ports are ignored.
        The selected block must be stable.
    noise_model : control.StateSpace
        ``G_n``: stable, from unit white noise ``s`` to the cold-plate acceleration, its
        outputs in the order of ``y`` (e.g. the filter of :mod:`cvip_sim.coldplate`
        resampled to the control rate, or one identified by :mod:`ident`).
    u, y : sequence of str
        Plant input names of the voice coils and output names of the table acceleration.
    effort_weight : float
        Relative regularisation ``eps / max sigma(P)`` of the voice-coil effort (module
        docstring). ``0`` is allowed only when ``P`` has no zeros on the unit circle.
    delay : int
        Samples of lag allowed in the reproduction (module docstring); 0 is Eq. 3-2.

    Returns
    -------
    control.StateSpace
        ``C_vc``: inputs named as the noise model's inputs, outputs named ``u``.

    Raises
    ------
    KeyError
        Unknown port names.
    ValueError
        Continuous-time or unstable models, dt mismatch, a bad ``effort_weight`` or
        ``delay``, or a factorisation that fails (zeros on the unit circle).

    Notes
    -----
    ``min ||[P; eps I] C - [G_n z^-d; 0]||_2`` is the Wiener problem with
    ``H_eu = [P; eps I]``, ``H_es = -[G_n z^-d; 0]`` and ``H_ys = I``, whose solution is
    Eq. 3-2 with the inner-outer factorisation of the stacked plant.
    """
    h_es, h_eu, h_ys = _problem(plant, noise_model, list(u), list(y), effort_weight, delay)
    return causal_wiener(h_es, h_eu, h_ys)


def shaker_feedforward_noncausal(
    plant: control.StateSpace,
    noise_model: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    effort_weight: float = 1e-4,
    delay: int = 0,
) -> TwoSided:
    """Non-causal Wiener feedforward ``C_vc = P_o^+ P_i~ G_n`` for offline drive signals.

    Same problem and parameters as :func:`shaker_feedforward` without the causality
    constraint (thesis 3-1, remark): the voice-coil signal of a whole experiment can be
    computed before it starts, with :meth:`TwoSided.apply` on a white-noise record.
    Its error variance is lower than or equal to the causal filter's.

    Returns
    -------
    TwoSided
        Causal part plus anti-causal part, ports as for :func:`shaker_feedforward`.
    """
    h_es, h_eu, h_ys = _problem(plant, noise_model, list(u), list(y), effort_weight, delay)
    return noncausal_wiener(h_es, h_eu, h_ys)
