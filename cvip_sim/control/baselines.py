"""Textbook baselines for collocated piezo pairs: integral force feedback and DVF.

Every CVIP controller is compared with what an engineer would try first on a piezo
stack that is both actuator and force sensor:

* **Integral force feedback (IFF)**, Preumont (2011) 7.2: ``u_i = -g y_i / (s + beta)``
  per stack, a leaky integrator of the measured stack force (the leak keeps the
  integrator from drifting on sensor offsets; the charge amplifier blocks DC anyway).
  For a collocated force sensor / displacement actuator pair the open-loop poles and
  zeros alternate, and the root locus of each mode leaves the pole into the left half
  plane: the damping of that mode rises to a maximum at a finite gain. Preumont's
  closed form for an isolated pole/zero pair ``w_z < w_p`` is
  ``g* = w_p sqrt(w_p / w_z)`` with ``zeta_max = (w_p - w_z) / (2 w_z)``; the CVIP stacks
  carry the payload in series with the passive springs, so ``w_z = 0`` (a free payload
  when the stack force vanishes) and that formula degenerates. :func:`tune_iff`
  therefore maximises the closed-loop damping of the chosen mode on the model itself
  and reports Preumont's prediction next to it.
* **Direct velocity feedback (DVF)**: ``u_i = -g v_i`` from a velocity (or integrated
  acceleration) signal at the actuator; with a displacement actuator in series with a
  stiff stack this is a skyhook damper. It needs an accelerometer on the payload, which
  the real CVIP does not have, so it is a reference, not a candidate.

Both return discrete ``control.StateSpace`` controllers in the package convention
``u = C y`` (positive feedback; the minus sign lives in the controller).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg, optimize

from cvip_sim.control.statespace import (
    block_diag,
    closed_loop_poles,
    freqresp,
    make_ss,
    require_stable,
    sampling_time,
    select,
)

__all__ = [
    "GainTuning",
    "iff_controller",
    "leaky_integrator",
    "tune_dvf",
    "tune_iff",
    "velocity_feedback_controller",
]


def leaky_integrator(
    dt: float, leak_hz: float, *, inputs: Sequence[str], outputs: Sequence[str]
) -> control.StateSpace:
    """Decentralised ``1/(s + beta)``, ``beta = 2 pi leak_hz``, exactly discretised.

    ``x[k+1] = a x[k] + b y[k]``, ``u[k] = x[k+1] = a x[k] + b y[k]`` with ``a = e^{-beta
    dt}`` and ``b = (1 - a)/beta`` (``b = dt`` for ``leak_hz = 0``): the current sample
    counts, so no extra delay enters the loop. Unit gain on each channel.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"leaky_integrator: dt must be > 0, got {dt!r}")
    if not (np.isfinite(leak_hz) and 0 <= leak_hz < 0.5 / dt):
        raise ValueError(f"leaky_integrator: leak_hz must be in [0, Nyquist), got {leak_hz!r}")
    if len(inputs) != len(outputs) or len(inputs) == 0:
        raise ValueError("leaky_integrator: need as many input as output names (>= 1)")
    beta = 2 * np.pi * leak_hz
    a = np.exp(-beta * dt)
    b = dt if beta == 0 else (1 - a) / beta
    blocks = [
        make_ss([[a]], [[b]], [[a]], [[b]], dt, inputs=[i], outputs=[o])
        for i, o in zip(inputs, outputs, strict=True)
    ]
    return blocks[0] if len(blocks) == 1 else block_diag(*blocks)


def _scaled(sys: control.StateSpace, k: float) -> control.StateSpace:
    return make_ss(
        sys.A,
        sys.B,
        k * sys.C,
        k * sys.D,
        sys.dt,
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
    )


def iff_controller(
    gain: float,
    *,
    dt: float,
    inputs: Sequence[str],
    outputs: Sequence[str],
    leak_hz: float,
    sign: float = -1.0,
) -> control.StateSpace:
    """Decentralised IFF ``u_i = sign * gain * y_i / (s + beta)`` (``u = C y``).

    ``gain`` has units [actuator unit * rad/s per sensor unit]; ``sign = -1`` for a pair
    whose force reading grows with the actuator command above the mode (see
    :func:`tune_iff`, which finds it from the plant).
    """
    if not (np.isfinite(gain) and gain >= 0):
        raise ValueError(f"iff_controller: gain must be finite and >= 0, got {gain!r}")
    if sign not in (-1.0, 1.0):
        raise ValueError(f"iff_controller: sign must be +1 or -1, got {sign!r}")
    li = leaky_integrator(dt, leak_hz, inputs=inputs, outputs=outputs)
    return _scaled(li, sign * gain)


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
    return _scaled(li, sign * gain)


@dataclass(frozen=True)
class GainTuning:
    """Result of a damping-maximising gain tuning.

    Attributes
    ----------
    controller : the tuned controller (``u = C y``).
    gain : the chosen gain (>= 0) and ``sign`` (+1/-1) of the controller family.
    mode_hz : open-loop frequency of the targeted mode [Hz].
    open_loop_damping, damping : damping ratio of that mode without / with the controller.
    closed_loop_hz : frequency of the closed-loop pole tracked from that mode [Hz].
    preumont_zero_hz : nearest transmission zero of the collocated channel below the mode
        (continuous-time equivalent, Hz; 0 if the zero sits at DC).
    preumont_damping : Preumont's ``(w_p - w_z)/(2 w_z)`` for that pair (``inf`` if
        ``w_z = 0``), the isolated-pair prediction to compare ``damping`` with.
    """

    controller: control.StateSpace
    gain: float
    sign: float
    mode_hz: float
    open_loop_damping: float
    damping: float
    closed_loop_hz: float
    preumont_zero_hz: float
    preumont_damping: float


def _damping(z: complex, dt: float) -> tuple[float, float]:
    s = np.log(complex(z)) / dt
    wn = abs(s)
    return (float(-s.real / wn) if wn > 0 else 1.0), float(wn / (2 * np.pi))


def _cl_poles(loop: control.StateSpace, ctrl: control.StateSpace) -> np.ndarray:
    return closed_loop_poles(loop, ctrl)


def _channel_zeros(sys: control.StateSpace) -> np.ndarray:
    """Finite transmission zeros of a SISO discrete system (generalised eigenvalues)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    M = np.block([[A, B], [C, D]])
    N = linalg.block_diag(np.eye(n), np.zeros((1, 1)))
    w = linalg.eigvals(M, N)
    return w[np.isfinite(w)]


def _tune(
    plant: control.StateSpace,
    u: Sequence[str],
    y: Sequence[str],
    mode_hz: float,
    family: Callable[[float, float], control.StateSpace],
    gain_span: float,
) -> GainTuning:
    dt = sampling_time(plant, "plant")
    u, y = list(u), list(y)
    if len(u) != len(y) or not u:
        raise ValueError(f"need one sensor per actuator, got u={u}, y={y}")
    loop = select(plant, inputs=u, outputs=y)
    require_stable(loop, "plant loop block")
    if not (np.isfinite(mode_hz) and 0 < mode_hz < 0.5 / dt):
        raise ValueError(f"mode_hz must be in (0, Nyquist), got {mode_hz!r}")
    ol = linalg.eigvals(loop.A)
    ol_up = ol[ol.imag > 0]
    if ol_up.size == 0:
        raise ValueError("plant loop has no oscillatory mode to damp")
    freqs = np.array([_damping(p, dt)[1] for p in ol_up])
    z0 = ol_up[np.argmin(np.abs(freqs - mode_hz))]
    zeta0, f0 = _damping(z0, dt)

    # Scale of the gain: unit loop gain at the mode frequency, away from the peak.
    probe = freqresp(family(1.0, 1.0), [f0])[0]
    grid = freqresp(loop, np.geomspace(0.3 * f0, 3 * f0, 31))
    typical = np.median(np.abs(np.diagonal(grid, axis1=1, axis2=2)))
    g_ref = 1.0 / max(np.max(np.abs(np.diagonal(probe))) * typical, 1e-300)

    def track(g: float, sign: float, start: complex) -> tuple[complex, bool]:
        poles = _cl_poles(loop, family(g, sign))
        stable = bool(np.max(np.abs(poles)) < 1.0)
        up = poles[poles.imag >= 0]
        return up[np.argmin(np.abs(up - start))], stable

    # Sign from the root-locus departure: the right sign moves the pole inwards.
    small = 1e-4 * g_ref
    departures = {}
    for sign in (-1.0, 1.0):
        p, stable = track(small, sign, z0)
        departures[sign] = _damping(p, dt)[0] - zeta0 if stable else -np.inf
    sign = max(departures, key=departures.get)
    if not departures[sign] > 0:
        raise ValueError(
            f"neither sign of this controller adds damping to the {f0:.3g} Hz mode: the "
            "actuator/sensor pair does not look collocated"
        )
    gains = g_ref * np.geomspace(1e-4, gain_span, 81)
    cur = z0
    tracked, zetas = [], []
    for g in gains:
        cur, stable = track(g, sign, cur)
        if not stable:
            break
        tracked.append(cur)
        zetas.append(_damping(cur, dt)[0])
    if not zetas or max(zetas) <= zeta0 + 1e-9:
        raise ValueError("no gain in the search range increases the damping")
    zetas_arr = np.array(zetas)
    k_max = int(np.argmax(zetas_arr))
    # On a plateau (the locus ends in a well-damped zero) take the smallest gain that
    # reaches 99 % of the attainable increase instead of an absurdly high one.
    target = zeta0 + 0.99 * (zetas_arr[k_max] - zeta0)
    k = int(np.argmax(zetas_arr >= target))
    best = (float(zetas_arr[k]), float(gains[k]), tracked[k])
    if k == k_max and 0 < k < len(tracked) - 1:
        # an interior maximum: refine it with a bounded scalar search in log(gain)
        lo, hi = np.log(gains[k - 1]), np.log(gains[k + 1])
        anchor = tracked[k]

        def neg_damping(logg: float) -> float:
            p, stable = track(float(np.exp(logg)), sign, anchor)
            return -_damping(p, dt)[0] if stable else 1.0

        res = optimize.minimize_scalar(
            neg_damping, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3}
        )
        if -res.fun > best[0]:
            g = float(np.exp(res.x))
            best = (-res.fun, g, track(g, sign, anchor)[0])
    zeta, g, pole = best
    ctrl = family(g, sign)

    # Preumont's isolated-pair prediction from the collocated channel's zeros.
    zeros = _channel_zeros(select(loop, inputs=[u[0]], outputs=[y[0]]))
    zf = np.array(
        [
            0.0 if abs(zz - 1) < 1e-8 else _damping(zz, dt)[1]
            for zz in zeros
            if abs(zz) > 1e-10 and abs(zz) < 1.5
        ]
    )
    below = zf[zf < f0]
    wz = float(below.max()) if below.size else 0.0
    pre = (f0 - wz) / (2 * wz) if wz > 0 else np.inf
    return GainTuning(
        controller=ctrl,
        gain=float(g),
        sign=float(sign),
        mode_hz=float(f0),
        open_loop_damping=float(zeta0),
        damping=float(zeta),
        closed_loop_hz=_damping(pole, dt)[1],
        preumont_zero_hz=wz,
        preumont_damping=float(pre),
    )


def tune_iff(
    plant: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    mode_hz: float,
    leak_hz: float | None = None,
    gain_span: float = 1e4,
) -> GainTuning:
    """Tune decentralised IFF for maximal closed-loop damping of one mode.

    Parameters
    ----------
    plant : control.StateSpace
        Discrete model with the collocated actuator inputs ``u`` and force-sensor outputs
        ``y`` (same count, paired in order); only the ``u -> y`` block is used.
    u, y : sequence of str
        Actuator and sensor names, e.g. ``["pz_1", ...]`` and ``["piezo_1", ...]``.
    mode_hz : float
        Approximate frequency of the mode to damp; the open-loop pole nearest to it is
        followed along the root locus.
    leak_hz : float, optional
        Leak corner of the integrator; default a tenth of ``mode_hz``.
    gain_span : float
        Upper end of the gain search relative to the unit-loop-gain scale.

    Returns
    -------
    GainTuning

    Raises
    ------
    KeyError
        Unknown names.
    ValueError
        Continuous-time or unstable loop block, no mode near ``mode_hz``, or a pair that
        neither sign of IFF can damp.

    Notes
    -----
    The sign follows from the root-locus departure (at a gain 1e-4 of the scale, the
    correct sign moves the pole inwards); the gain maximises the tracked pole's damping
    ratio over a log grid of gains that keep every closed-loop pole stable, refined by a
    bounded scalar search. When the locus ends in a well-damped zero (damping rising
    monotonically to a plateau) the smallest gain reaching 99 % of the attainable increase
    is taken.

    References
    ----------
    A. Preumont, *Vibration Control of Active Structures*, 3rd ed., Springer, 2011,
    ch. 7 (active damping with collocated pairs, integral force feedback).
    """
    dt = sampling_time(plant, "plant")
    leak = 0.1 * mode_hz if leak_hz is None else leak_hz
    names = {"inputs": list(y), "outputs": list(u)}

    def family(g: float, sign: float) -> control.StateSpace:
        return iff_controller(g, dt=dt, leak_hz=leak, sign=sign, **names)

    return _tune(plant, u, y, mode_hz, family, gain_span)


def tune_dvf(
    plant: control.StateSpace,
    *,
    u: Sequence[str],
    y: Sequence[str],
    mode_hz: float,
    integrate_leak_hz: float | None = None,
    gain_span: float = 1e4,
) -> GainTuning:
    """Tune direct velocity feedback for maximal damping of one mode (as :func:`tune_iff`).

    ``y`` are velocity sensors, or accelerometers when ``integrate_leak_hz`` is given
    (a leaky integrator then makes velocity).
    """
    dt = sampling_time(plant, "plant")
    names = {"inputs": list(y), "outputs": list(u)}

    def family(g: float, sign: float) -> control.StateSpace:
        return velocity_feedback_controller(
            g, dt=dt, sign=sign, integrate_leak_hz=integrate_leak_hz, **names
        )

    return _tune(plant, u, y, mode_hz, family, gain_span)
