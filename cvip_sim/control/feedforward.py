"""Shaker-table feedforward ``C_vc`` (thesis 3-1, Eqs. 3-1 and 3-2).

The voice coils are driven by ``u_vc = C_vc s`` with ``s`` unit white noise, so that the
table (the pedestal bottom, "cold plate" point) moves like the cold plate of the noise
model ``G_n``: ``min ||P_st,vc C_vc - G_n||_2``. The causal solution is the Wiener filter
``C_vc = P_o^+ [P_i~ G_n]_+`` (Eq. 3-2); offline, the brackets can be dropped (remark in
3-1), see :func:`shaker_feedforward_noncausal`.

Two additions the thesis leaves implicit, both explicit parameters here:

* An effort weight ``W``: acceleration outputs have zeros at ``z = 1`` (no static
  acceleration from a bounded force), so ``P_st,vc`` has no outer factor with a stable
  inverse. We minimise ``||P C - G_n||^2 + ||W C||^2`` instead, i.e. stack ``W`` under
  ``P``, with (:func:`effort_filter`)

  .. math::

      W(z) = \\big(\\epsilon_0 L(z)^2 + \\epsilon_2 ((1 - z^{-1})/2)^2\\big)\\,
      \\max_\\omega \\sigma_{max}(P)\\; I , \\qquad L(z) = \\frac{1 - a}{z - a},

  a DC weight ``effort_weight`` (``epsilon_0``) confined by the low-pass ``L`` (corner
  ``effort_corner_hz``, unit DC gain) to below the band, and a second-difference term
  ``effort_weight_d2`` (``epsilon_2``; 0 at DC, 1 at Nyquist), the fields of
  :class:`FeedforwardOptions`. ``effort_weight_d2 = 0`` and ``effort_corner_hz = None``
  is the plain ``eps I`` of the previous design.
* ``delay``: only the *spectrum* of ``G_n s`` matters on the shaker (``s`` is a fictitious
  noise), and ``G_n z^-d`` has the same spectrum. Targeting it lets a causal filter
  absorb the input-output delay of the plant (a fixed-lag smoother); ``delay=0`` is
  Eq. 3-2 as written.

Defaults (:data:`EFFORT_WEIGHT`, :data:`EFFORT_CORNER_HZ`, :data:`EFFORT_WEIGHT_D2`,
:data:`DELAY`) are chosen on the true linearisation of the default plant (tightened
table, default chain, 1 kHz, ground truth the two-period triangular mean) against the
identified cold-plate model, for the acceptance of issue #6: the table's x, y, z
acceleration PSD within 3 dB of ``|G_n|^2`` over 5-400 Hz. With white ``s`` only
``|P C|`` matters, and per singular direction of ``P`` even the non-causal optimum
reproduces ``|G_n|^2 (sigma^2 / (sigma^2 + |w|^2))^2``.

* The table is stiff: over the whole band the smallest singular value of ``P_st,vc``
  follows the second difference, ``sigma_min ~ 0.021 sin^2(pi f T)`` of its peak gain
  (5e-6 of it at 5 Hz; 0.016-0.03 around the 224 Hz table pair; with the radially leaning
  coils and the stiffer non-horizontal table of issue 17, 0.057 before). A flat weight
  must therefore sit well below 1e-5 of the peak to leave 5 Hz alone (1e-4 flattens 5 Hz
  by more than 20 dB), and from about 3e-6 down the spectral factorisation's Riccati
  equation has no numerically stabilising solution any more (scipy's ordered QZ gives up
  at 1e-6 and 3e-6, not at 2e-6).
* The second-difference term has the plant's own shape: ``epsilon_2 = 3.2e-3`` (0.15 of
  the ``sigma_min`` coefficient, as 8.6e-3 was of the previous plant's 0.057) keeps the
  factorisation away from the cheap-control limit ``R = eps^2 I``; 8.6e-3 on this plant
  costs 2.3 dB on z at 241 Hz. The weights are relative to the peak gain, which is the
  224 Hz pair's resonance: with its x/y damping lowered from 0.02 to 0.004 (issue 17,
  :data:`cvip_sim.sim.params.shaker.TIGHTENED_DAMPING_RATIOS`) the peak gain doubles
  (23.2 -> 47.3) while ``sigma_min`` away from it does not, so the default is now
  ``epsilon_2 = 1.6e-3``, the same absolute weight (3.2e-3 on this plant flattens the
  pair: the pointwise optimum 0.72 / 0.65 / 1.41 dB, the non-causal filter 1.22 / 0.88 /
  1.41 dB; with 1.6e-3 0.19 / 0.17 / 0.37 and 0.32 / 0.23 / 0.37 dB; the causal C_vc
  0.66 / 0.42 / 1.38 dB, 91 / 86 / 86 mA). ``FeedforwardOptions(effort_weight_d2=3.2e-3)``
  is the previous default. The DC weight is 1e-5 at ``z = 1``, and behind ``L^2``
  with a 0.5 Hz corner it is down to 1e-7 at 5 Hz. Result on the linear model behind the
  default Butterworth chain, at the x/y damping 0.02 with 3.2e-3: 0.55 / 0.36 / 1.08 dB
  worst on x / y / z, the non-causal filter 0.18 / 0.14 / 0.36 dB, voice-coil currents
  121 / 114 / 113 mA RMS against the 2 A range; MuJoCo, 16 s: 1.19 / 1.05 / 1.40 dB.
  (The previous plant, 8.6e-3: 0.70 / 1.32 / 2.31 dB, 64 / 47 / 93 mA, MuJoCo 1.41 /
  1.55 / 2.27 dB.)
* The coils reach the table through about two samples of chain delay (reconstruction and
  anti-alias filters, DA latency) and a pair of transmission zeros outside the unit circle
  (``|z| = 1.46``, near 257 Hz). With ``delay = 0`` the first Markov parameters of ``G_n``
  cannot be reproduced causally (13.7 / 8.6 / 10.7 dB worst on x / y / z with the old
  weights); :data:`DELAY` = 16 samples of allowed lag let the anti-causal tail of
  ``P_i~ G_n`` decay (``1.46^-16 = 2e-3``). It is :func:`shaker_feedforward`'s default,
  so the CLI, the demo and the env replicate the spectrum; ``delay=0`` is Eq. 3-2 as
  written. The price is the lag's states: 48 more in ``C_vc`` (three channels x 16).
* Offline, :func:`shaker_feedforward_offline` advances the lag-``DELAY`` filter by its
  lag, which reproduces the realisation ``G_n s`` itself with the same spectrum.

The acceptance is tested on the linear model and in MuJoCo in
``tests/test_control_feedforward_plant.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg

from cvip_sim.control.statespace import (
    freqresp,
    gain,
    make_ss,
    matrices,
    negate,
    peak_gain,
    require_discrete,
    require_stable,
    select,
    series,
    stein,
    vstack,
)
from cvip_sim.control.twosided import TwoSided
from cvip_sim.control.wiener import causal_wiener, noncausal_wiener

__all__ = [
    "DELAY",
    "EFFORT_CORNER_HZ",
    "EFFORT_WEIGHT",
    "EFFORT_WEIGHT_D2",
    "FeedforwardOptions",
    "advance",
    "coil_rms",
    "delay_line",
    "effort_filter",
    "reproduction_db",
    "shaker_feedforward",
    "shaker_feedforward_noncausal",
    "shaker_feedforward_offline",
]

#: DC effort weight ``epsilon_0``, relative to the plant's peak gain (module docstring).
EFFORT_WEIGHT: float = 1e-5
#: Corner of the low-pass ``L`` that confines ``epsilon_0`` to below the band, Hz.
EFFORT_CORNER_HZ: float | None = 0.5
#: Second-difference effort weight ``epsilon_2``, relative to the plant's peak gain.
EFFORT_WEIGHT_D2: float = 1.6e-3
#: Samples of lag the causal filter needs to reproduce ``G_n``'s spectrum (the default
#: ``delay`` of :func:`shaker_feedforward`; 0 is Eq. 3-2 as written).
DELAY: int = 16


@dataclass(frozen=True)
class FeedforwardOptions:
    """The effort weight ``W`` of the shaker feedforward designs (module docstring).

    Shared by :func:`shaker_feedforward`, :func:`shaker_feedforward_noncausal` and
    :func:`shaker_feedforward_offline`; ``FeedforwardOptions()`` is their default (the
    weights for the default plant). The lag (``delay``, ``lag``) stays a keyword of each
    design: its default differs (:data:`DELAY` causal, 0 non-causal) and it chooses the
    target ``G_n z^-d``, not a weight. Not the options of the feedback designs
    (:class:`cvip_sim.control.feedback.FeedbackOptions`): there ``effort_weight`` is a
    flat weight relative to another plant block, with another default.

    Attributes
    ----------
    effort_weight, effort_weight_d2 : float
        DC and second-difference effort weights (``>= 0``) relative to the peak gain of
        the selected plant. With ``effort_weight = 0`` the zeros of acceleration at
        ``z = 1`` make the problem singular.
    effort_corner_hz : float or None
        Corner of the low-pass ``L`` on the DC weight; None: a flat ``effort_weight``
        (``effort_weight_d2 = 0`` and None is the thesis-style ``eps I``).
    """

    effort_weight: float = EFFORT_WEIGHT
    effort_weight_d2: float = EFFORT_WEIGHT_D2
    effort_corner_hz: float | None = EFFORT_CORNER_HZ


def _feedforward_options(options: FeedforwardOptions | None) -> FeedforwardOptions:
    if options is None:
        return FeedforwardOptions()
    if not isinstance(options, FeedforwardOptions):
        raise TypeError(f"options must be a FeedforwardOptions, got {type(options).__name__}")
    return options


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


def effort_filter(
    inputs: Sequence[str],
    dt: float,
    *,
    dc: float,
    d2: float,
    corner_hz: float | None = None,
) -> control.StateSpace:
    """The effort weight ``W(z) = (dc L(z)^2 + d2 ((1 - z^-1)/2)^2) I`` on the named inputs.

    Parameters
    ----------
    inputs : sequence of str
        The voice-coil names (inputs of ``W``); outputs are named ``effort:<name>``.
    dt : float
        Sampling time, s.
    dc, d2 : float
        Absolute weights (``>= 0``): ``W(1) = dc``, ``W(-1) = dc L(-1)^2 + d2``.
    corner_hz : float or None
        Corner of the first-order low-pass ``L(z) = (1 - a) / (z - a)``,
        ``a = exp(-2 pi corner_hz dt)`` (unit DC gain); None: ``L = 1`` (a flat ``dc``).

    Returns
    -------
    control.StateSpace
        Two states per input for each of ``L^2`` and the second difference that is used.

    Raises
    ------
    ValueError
        Negative or non-finite weights, a corner outside ``(0, Nyquist)``.
    """
    for value, label in ((dc, "dc"), (d2, "d2")):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"effort_filter: {label} must be finite and >= 0, got {value!r}")
    if corner_hz is not None and not (0 < corner_hz < 0.5 / dt):
        raise ValueError(
            f"effort_filter: corner_hz must lie in (0, {0.5 / dt:g}) Hz, got {corner_hz!r}"
        )
    names = list(inputs)
    m = len(names)
    outputs = [f"effort:{nm}" for nm in names]
    eye = np.eye(m)
    blocks: list[tuple[np.ndarray, ...]] = []  # per-channel (A, B, C, D) of the two terms
    if corner_hz is None:
        blocks.append((np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[dc]])))
    else:
        a = float(np.exp(-2 * np.pi * corner_hz * dt))
        # L^2 as two cascaded first-order sections, dc (1 - a)^2 / (z - a)^2.
        blocks.append(
            (
                np.array([[a, 0.0], [1 - a, a]]),
                np.array([[1.0], [0.0]]),
                np.array([[0.0, dc * (1 - a)]]),
                np.zeros((1, 1)),
            )
        )
    if d2:
        # (1 - z^-1)^2 / 4 = (1 - 2 z^-1 + z^-2) / 4: a two-tap shift register.
        blocks.append(
            (
                np.array([[0.0, 0.0], [1.0, 0.0]]),
                np.array([[1.0], [0.0]]),
                np.array([[-0.5 * d2, 0.25 * d2]]),
                np.array([[0.25 * d2]]),
            )
        )
    A1 = linalg.block_diag(*(b[0] for b in blocks))
    B1 = np.vstack([b[1] for b in blocks])
    C1 = np.hstack([b[2] for b in blocks])
    D1 = sum(b[3] for b in blocks)
    # the same scalar filter on every channel
    return make_ss(
        np.kron(A1, eye),
        np.kron(B1, eye),
        np.kron(C1, eye),
        np.kron(D1, eye),
        dt,
        inputs=names,
        outputs=outputs,
    )


def _check_weight(value: float, label: str) -> float:
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{label} must be finite and >= 0, got {value!r}")
    return float(value)


def _problem(plant, noise_model, u, y, effort_weight, effort_weight_d2, effort_corner_hz, delay):
    require_discrete(plant, noise_model, names=["plant", "noise_model"])
    if noise_model.noutputs != len(y):
        raise ValueError(
            f"noise_model has {noise_model.noutputs} outputs but y names {len(y)} signals"
        )
    require_stable(noise_model, "noise_model")
    p = select(plant, inputs=u, outputs=y)
    require_stable(p, "plant (voice coils to table)")
    effort_weight = _check_weight(effort_weight, "effort_weight")
    effort_weight_d2 = _check_weight(effort_weight_d2, "effort_weight_d2")
    dt = float(plant.dt)
    s_names = list(noise_model.input_labels)
    e_names = [*y, *[f"effort:{nm}" for nm in u]]
    scale = peak_gain(p)
    w = effort_filter(
        u, dt, dc=effort_weight * scale, d2=effort_weight_d2 * scale, corner_hz=effort_corner_hz
    )
    h_eu = vstack(p, w, outputs=e_names)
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
    delay: int = DELAY,
    options: FeedforwardOptions | None = None,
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
        outputs in the order of ``y`` (e.g. the filter of :mod:`cvip_sim.experiments.coldplate`
        resampled to the control rate, or one identified by :mod:`ident`).
    u, y : sequence of str
        Plant input names of the voice coils and output names of the table acceleration.
    delay : int
        Samples of lag allowed in the reproduction (module docstring). The default
        :data:`DELAY` meets the 3 dB spectrum acceptance of issue #6; 0 is Eq. 3-2 as
        written, with which the causal filter cannot follow the first samples of ``G_n``
        through the plant's delay (7-9 dB off on the default plant).
    options : FeedforwardOptions, optional
        The effort weights; default ``FeedforwardOptions()`` (the weights for the default
        plant).

    Returns
    -------
    control.StateSpace
        ``C_vc``: inputs named as the noise model's inputs, outputs named ``u``.

    Raises
    ------
    KeyError
        Unknown port names.
    ValueError
        Continuous-time or unstable models, dt mismatch, a bad effort weight or
        ``delay``, or a factorisation that fails (zeros on the unit circle, or weights so
        small that the Riccati equation is numerically singular).
    TypeError
        ``options`` not a :class:`FeedforwardOptions`.

    Notes
    -----
    ``min ||[P; W] C - [G_n z^-d; 0]||_2`` is the Wiener problem with
    ``H_eu = [P; W]``, ``H_es = -[G_n z^-d; 0]`` and ``H_ys = I``, whose solution is
    Eq. 3-2 with the inner-outer factorisation of the stacked plant.
    """
    opts = _feedforward_options(options)
    h_es, h_eu, h_ys = _problem(
        plant,
        noise_model,
        list(u),
        list(y),
        opts.effort_weight,
        opts.effort_weight_d2,
        opts.effort_corner_hz,
        delay,
    )
    return causal_wiener(h_es, h_eu, h_ys)


def shaker_feedforward_noncausal(
    plant: control.StateSpace,
    noise_model: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    delay: int = 0,
    options: FeedforwardOptions | None = None,
) -> TwoSided:
    """Non-causal Wiener feedforward ``C_vc = P_o^+ P_i~ G_n`` for offline drive signals.

    Same problem and parameters as :func:`shaker_feedforward` without the causality
    constraint (thesis 3-1, remark): the voice-coil signal of a whole experiment can be
    computed before it starts, with :meth:`TwoSided.apply` on a white-noise record.
    Its error variance is lower than or equal to the causal filter's. No lag is needed
    (``delay = 0``): the anti-causal part reproduces the plant's delay.

    Returns
    -------
    TwoSided
        Causal part plus anti-causal part, ports as for :func:`shaker_feedforward`.

    Notes
    -----
    On the default plant's 3 x 3 voice-coil block it reproduces ``|G_n|^2`` within 0.18 /
    0.18 / 0.17 dB on x / y / z over 5-400 Hz, the pointwise non-causal optimum
    ``P (P^H P + W^H W)^-1 P^H G_n`` to 1e-6 dB (what is left is the effort weight), with
    96 causal and 85 anti-causal states in 0.3 s. The remainder used to be numerical, 2.9
    to 6.5 dB at the 228 Hz table resonance by BLAS thread count and machine: the Stein
    solves of the two-sided products and the evaluation of their parts balanced ``A``
    alone, which scaled the plant's output-only states by ``2^22``, where the parts are
    100 times larger than their sum (:func:`cvip_sim.control.realization.system_balance`);
    and the products left their shared states to
    :func:`cvip_sim.control.realization.minimal_realization`, which kept 362 + 1328 states
    and took a minute. Before that it was 57-61 dB off while ``minimal_realization`` used
    one rank threshold for a coupling matrix 1e8 times larger than ``A``.
    :func:`shaker_feedforward_offline` (the lagged causal filter advanced by its lag)
    meets 3 dB, is causal up to its lag and is the offline drive the acceptance tests use.
    """
    opts = _feedforward_options(options)
    h_es, h_eu, h_ys = _problem(
        plant,
        noise_model,
        list(u),
        list(y),
        opts.effort_weight,
        opts.effort_weight_d2,
        opts.effort_corner_hz,
        delay,
    )
    return noncausal_wiener(h_es, h_eu, h_ys)


def shaker_feedforward_offline(
    plant: control.StateSpace,
    noise_model: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    lag: int = DELAY,
    options: FeedforwardOptions | None = None,
) -> TwoSided:
    """Offline (non-causal) ``C_vc``: the causal filter for ``G_n z^-lag``, advanced by ``lag``.

    The fixed-lag form of the non-causal Wiener filter (thesis 3-1, remark): ``z^lag
    C_lag`` with ``C_lag`` = :func:`shaker_feedforward` ``(..., delay=lag)``. It tends to
    ``P_o^+ P_i~ G_n`` as ``lag`` grows, and unlike the causal filter it reproduces the
    realisation ``G_n s`` itself, not ``G_n s`` delayed by ``lag`` samples; the PSD is
    that of ``C_lag`` (``|z^lag| = 1``). Apply it with :meth:`TwoSided.apply`.

    Returns
    -------
    TwoSided
        Ports as for :func:`shaker_feedforward`; the anti-causal part holds the first
        ``lag`` Markov parameters of ``C_lag`` (a shift register of ``lag`` steps).
    """
    causal = shaker_feedforward(plant, noise_model, u=u, y=y, delay=lag, options=options)
    return advance(causal, lag)


def advance(sys: control.StateSpace, lag: int) -> TwoSided:
    """``z^lag G`` of a stable causal ``G`` as a two-sided system.

    With Markov parameters ``g_k`` (``g_0 = D``, ``g_k = C A^(k-1) B``), ``z^lag G =
    sum_{j >= 0} g_(j+lag) z^-j + sum_{k=1}^{lag} g_(lag-k) z^k``: the causal part is
    ``(A, A^lag B, C, g_lag)`` and the anti-causal part is ``N~`` with ``N = sum_k
    g_(lag-k)^T z^-k``, a shift register on the outputs of ``G``.

    Raises
    ------
    ValueError
        Negative or non-integer ``lag``, an unstable or continuous-time ``G``.
    """
    dt = require_discrete(sys, names=["sys"])
    require_stable(sys, "advance: sys")
    if lag < 0 or int(lag) != lag:
        raise ValueError(f"lag must be a non-negative integer number of samples, got {lag!r}")
    lag = int(lag)
    ins, outs = list(sys.input_labels), list(sys.output_labels)
    if lag == 0:
        return TwoSided.from_causal(sys)
    A, B, C, D = matrices(sys)
    p, m = D.shape
    markov = [D]
    x = B
    for _ in range(lag):
        markov.append(C @ x)
        x = A @ x
    causal = make_ss(A, x, C, markov[lag], dt, inputs=ins, outputs=outs)  # x = A^lag B
    # N: inputs = outputs of G (p), outputs = inputs of G (m), N_k = g_(lag-k)^T.
    shift = delay_line(p, lag, dt, outs)
    As, Bs = matrices(shift)[:2]
    # state block j (0-based) holds the input delayed by j + 1 samples
    Cs = np.hstack([markov[lag - (j + 1)].T for j in range(lag)])
    anti = make_ss(As, Bs, Cs, np.zeros((m, p)), dt, inputs=outs, outputs=ins)
    return TwoSided(causal, anti)


def reproduction_db(
    plant: control.StateSpace,
    feedforward: control.StateSpace | TwoSided,
    noise_model: control.StateSpace,
    freqs_hz: np.ndarray,
    *,
    u: Sequence[str],
    y: Sequence[str],
) -> np.ndarray:
    """Reproduced over target PSD, ``10 log10 diag(P C C^H P^H) / diag(G_n G_n^H)``.

    Parameters
    ----------
    plant, noise_model : control.StateSpace
        As for :func:`shaker_feedforward`.
    feedforward : control.StateSpace or TwoSided
        ``C_vc`` (causal or two-sided), inputs the noise channels, outputs ``u``.
    freqs_hz : array_like
        Frequencies, Hz (``0 < f <`` Nyquist).
    u, y : sequence of str
        Voice-coil and table-acceleration names.

    Returns
    -------
    ndarray, shape (n_freqs, len(y))
        dB per frequency and output; 0 is a perfect reproduction of the spectrum.

    Raises
    ------
    KeyError, ValueError
        Unknown names, mismatched shapes or sampling times, a target PSD of zero.
    """
    f = np.asarray(freqs_hz, dtype=float).ravel()
    if f.size == 0 or not np.all(np.isfinite(f)):
        raise ValueError(f"freqs_hz must be finite frequencies, got {freqs_hz!r}")
    p = select(plant, inputs=list(u), outputs=list(y))
    c = feedforward if isinstance(feedforward, TwoSided) else TwoSided.from_causal(feedforward)
    if c.shape != (len(u), noise_model.ninputs):
        raise ValueError(
            f"feedforward is {c.shape[0]}x{c.shape[1]}, expected {len(u)}x{noise_model.ninputs}"
        )
    if list(c.output_labels) != list(u):
        raise KeyError(f"feedforward outputs {c.output_labels} are not u = {list(u)}")
    require_discrete(plant, noise_model, c.causal, names=["plant", "noise_model", "feedforward"])
    got = freqresp(p, f) @ c.freqresp(f)
    want = freqresp(noise_model, f)
    num = np.einsum("fij,fij->fi", got, got.conj()).real
    den = np.einsum("fij,fij->fi", want, want.conj()).real
    if np.any(den <= 0):
        raise ValueError("noise_model has a zero PSD on the grid: the ratio is undefined")
    return 10 * np.log10(num / den)


def coil_rms(feedforward: control.StateSpace | TwoSided) -> np.ndarray:
    """RMS of each output of ``C_vc`` for unit white noise at its inputs.

    For a two-sided filter the parts are orthogonal in L2, so their variances add:
    ``diag(C X C^T + D D^T)`` with ``X = A X A^T + B B^T`` for the causal part and
    ``diag(B^T Y B)`` with ``Y = A^T Y A + C^T C`` for the anti-causal ``N~``.
    """
    c = feedforward if isinstance(feedforward, TwoSided) else TwoSided.from_causal(feedforward)
    A, B, C, D = matrices(c.causal)
    var = np.sum(D * D, axis=1)
    if A.shape[0]:
        X = stein(A, A.T, B @ B.T)
        var = var + np.einsum("ij,jk,ik->i", C, X, C)
    A, B, C, _ = matrices(c.anticausal)
    if A.shape[0]:
        Y = stein(A.T, A, C.T @ C)
        var = var + np.einsum("ji,jk,ki->i", B, Y, B)
    return np.sqrt(np.maximum(var, 0.0))
