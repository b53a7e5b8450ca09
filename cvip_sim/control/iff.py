"""Integral force feedback (IFF) on the collocated piezo pairs: controllers and tuners.

IFF (Preumont 2011, 7.2) is the first thing an engineer would try on a piezo stack that
is both actuator and force sensor, and the baseline every CVIP feedback ``C_pa`` (thesis
3-2) is compared with: ``u_i = g y_i / (s + beta)`` per stack, a leaky integrator of the
measured stack force (the leak keeps the integrator from drifting on sensor offsets; the
charge amplifier blocks DC anyway). For a collocated force sensor / displacement actuator
pair the open-loop poles and zeros alternate, and the root locus of each mode leaves the
pole into the left half plane: the damping of that mode rises to a maximum at a finite
gain. Preumont's closed form for an isolated pole/zero pair ``w_z < w_p`` is
``g* = w_p sqrt(w_p / w_z)`` with ``zeta_max = (w_p - w_z) / (2 w_z)``; the CVIP stacks
carry the payload in series with the passive springs, so ``w_z = 0`` (a free payload
when the stack force vanishes) and that formula degenerates: both tuners below therefore
work on the model itself.

Controllers
-----------
:func:`leaky_integrator`
    ``1 / (s + beta)`` per channel, exactly discretised: the one discretisation under
    both IFF controllers (and under the accelerometer DVF of
    :mod:`cvip_sim.control.baselines`).
:func:`iff_controller`
    ``sign * gain`` times it, on any named ports (``gain >= 0``, ``sign = +-1``).
:func:`leaky_iff`
    A signed ``gain`` times it on the CVIP ports ``piezo_1..3 -> pz_1..3``, named ``"iff"``
    (what the closed-loop runs and ``cvip-sim closed-loop --controller iff`` use).

The two tuning objectives (they maximise different things)
----------------------------------------------------------
:func:`tune_iff` (with :func:`maximise_mode_damping`) -> :class:`GainTuning`
    maximises the damping ratio of **one** mode: the open-loop pole nearest ``mode_hz``
    is followed along the root locus over a log grid of gains that keep every closed-loop
    pole stable (no margin), the sign from the root-locus departure; an interior maximum
    is refined by a bounded scalar search in ``log(gain)``, and on a plateau the smallest
    gain reaching 99 % of the attainable increase is taken. Any collocated pair, any
    port names; Preumont's isolated-pair prediction is reported next to the result.
:func:`tune_leaky_iff` -> :class:`IffTuning`
    maximises the **smallest** damping ratio of several passive modes (the CVIP piston
    and tilts, ``modes_hz``) over the gains of either sign that stay a factor
    ``gain_margin`` below the stability limit, which it bisects: on the CVIP the damping
    rises monotonically up to that limit, so the margin, not a maximum, decides the gain.
    The CVIP ports, :func:`leaky_iff`.

Both take the closed-loop poles from :func:`cvip_sim.control.interconnect.closed_loop_poles`,
their damping ratios and frequencies from
:func:`cvip_sim.control.metrics.loops.pole_frequency_damping`, the open-loop pole of a mode
from ``_mode_poles`` and follow the locus with ``_follow``. Every controller is a discrete
``control.StateSpace`` in the package convention ``u = C y`` (positive feedback; the minus
sign lives in the controller). Reference: A. Preumont, *Vibration Control of Active
Structures*, 3rd ed., Springer, 2011, ch. 7.

Length: the two tuners share the locus helpers (``_mode_poles``, ``_follow``), and
:func:`tune_leaky_iff`'s measured reasons for its margin and roll-off defaults are long.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg, optimize, signal

from cvip_sim.control.interconnect import closed_loop_poles
from cvip_sim.control.metrics.loops import pole_frequency_damping
from cvip_sim.control.ports import ACTUATOR_NAMES, SENSOR_NAMES
from cvip_sim.control.statespace import (
    block_diag,
    freqresp,
    make_ss,
    require_stable,
    sampling_time,
    scaled,
    select,
    series,
)

__all__ = [
    "ROLLOFF_HZ",
    "GainTuning",
    "IffTuning",
    "iff_controller",
    "leaky_iff",
    "leaky_integrator",
    "maximise_mode_damping",
    "tune_iff",
    "tune_leaky_iff",
]

#: Corner of :func:`tune_leaky_iff`'s default IFF roll-off, Hz (its docstring: it keeps the
#: delayed loop off the lightly damped 224 Hz table pair).
ROLLOFF_HZ: float | None = 150.0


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
    return scaled(li, sign * gain)


def leaky_iff(
    gain: float, *, leak_hz: float = 1.6, dt: float = 1e-3, rolloff_hz: float | None = None
) -> control.StateSpace:
    """Decentralised integral force feedback ``u_i = gain * y_i / (s + beta)`` (``u = C y``).

    Parameters
    ----------
    gain : float
        Loop gain, V of command per V of piezo reading per second; its sign is part of it
        (the sign that damps follows from the plant, see :func:`tune_leaky_iff`).
    leak_hz : float
        ``beta = 2 pi leak_hz``: the leak keeps the integrator from winding up on offsets
        (the charge amplifier's high-pass already removes DC).
    dt : float
        Sampling time, s.
    rolloff_hz : float or None
        Corner of a second-order Butterworth low-pass in series (``scipy.signal.butter``,
        digital, unit DC gain; :func:`tune_leaky_iff` explains why); None: none.

    Returns
    -------
    control.StateSpace
        Inputs ``piezo_1..3``, outputs ``pz_1..3``, 3 states (9 with the roll-off).

    Notes
    -----
    ``gain`` times :func:`leaky_integrator`, the exact discretisation of
    ``x' = -beta x + y`` with ``y`` held: ``x_{k+1} = a x_k + b y_k``, ``a = e^{-beta dt}``,
    ``b = (1 - a) / beta``, and the output ``u_k = gain x_{k+1} = gain (a x_k + b y_k)`` uses
    the current sample (no extra delay in the loop). Preumont, *Vibration Control of Active
    Structures*, 3rd ed., 2011, 7.2.
    """
    if not np.isfinite(gain):
        raise ValueError(f"gain must be finite, got {gain!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    if not (np.isfinite(leak_hz) and 0 < leak_hz < 0.5 / dt):
        raise ValueError(f"leak_hz must be in (0, Nyquist), got {leak_hz!r}")
    li = leaky_integrator(dt, leak_hz, inputs=SENSOR_NAMES, outputs=ACTUATOR_NAMES)
    if rolloff_hz is not None:
        if not (np.isfinite(rolloff_hz) and 0 < rolloff_hz < 0.5 / dt):
            raise ValueError(f"rolloff_hz must be None or in (0, Nyquist), got {rolloff_hz!r}")
        a, b, c, d = signal.tf2ss(*signal.butter(2, rolloff_hz, fs=1.0 / dt))
        lp = block_diag(*(make_ss(a, b, c, d, dt, inputs=[n], outputs=[n]) for n in SENSOR_NAMES))
        li = series(li, lp)
    return scaled(li, gain, name="iff")


# ------------------------------------------------------- shared by both tuners (and DVF)
def _zeta_hz(z: complex, dt: float) -> tuple[float, float]:
    """Damping ratio and frequency (Hz) of one discrete pole (metrics' ``s = log(z)/dt``)."""
    f, zeta = pole_frequency_damping(np.array([z]), dt)
    return float(zeta[0]), float(f[0])


def _mode_poles(loop: control.StateSpace, modes_hz: Sequence[float], dt: float) -> np.ndarray:
    """For each frequency in ``modes_hz``, the open-loop pole of ``loop`` (upper half
    plane) nearest to it in frequency: where a tracked mode starts on the root locus."""
    ol = linalg.eigvals(np.asarray(loop.A, dtype=float))
    up = ol[ol.imag > 0]
    if up.size == 0:
        raise ValueError("plant loop has no oscillatory mode to damp")
    f_up, _ = pole_frequency_damping(up, dt)
    return np.array([up[np.argmin(np.abs(f_up - f0))] for f0 in modes_hz])


def _follow(poles: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Root-locus continuation: for each of ``previous``, the nearest of ``poles``."""
    return np.array([poles[np.argmin(np.abs(poles - p))] for p in previous])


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


def _channel_zeros(sys: control.StateSpace) -> np.ndarray:
    """Finite transmission zeros of a SISO discrete system (generalised eigenvalues)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    M = np.block([[A, B], [C, D]])
    N = linalg.block_diag(np.eye(n), np.zeros((1, 1)))
    w = linalg.eigvals(M, N)
    return w[np.isfinite(w)]


def maximise_mode_damping(
    plant: control.StateSpace,
    u: Sequence[str],
    y: Sequence[str],
    mode_hz: float,
    family: Callable[[float, float], control.StateSpace],
    gain_span: float,
) -> GainTuning:
    """The gain and sign of ``family`` that maximise the damping ratio of one mode.

    The objective of :func:`tune_iff` (and of
    :func:`cvip_sim.control.baselines.tune_dvf`): ``family(gain, sign)`` is the controller
    (``u = C y``, inputs ``y``, outputs ``u``) and the mode is the open-loop pole of the
    ``u -> y`` block nearest ``mode_hz``; see :func:`tune_iff` for the search. Raises
    as :func:`tune_iff` does.
    """
    dt = sampling_time(plant, "plant")
    u, y = list(u), list(y)
    if len(u) != len(y) or not u:
        raise ValueError(f"need one sensor per actuator, got u={u}, y={y}")
    loop = select(plant, inputs=u, outputs=y)
    require_stable(loop, "plant loop block")
    if not (np.isfinite(mode_hz) and 0 < mode_hz < 0.5 / dt):
        raise ValueError(f"mode_hz must be in (0, Nyquist), got {mode_hz!r}")
    z0 = _mode_poles(loop, [mode_hz], dt)[0]
    zeta0, f0 = _zeta_hz(z0, dt)

    # Scale of the gain: unit loop gain at the mode frequency, away from the peak.
    probe = freqresp(family(1.0, 1.0), [f0])[0]
    grid = freqresp(loop, np.geomspace(0.3 * f0, 3 * f0, 31))
    typical = np.median(np.abs(np.diagonal(grid, axis1=1, axis2=2)))
    g_ref = 1.0 / max(np.max(np.abs(np.diagonal(probe))) * typical, 1e-300)

    def track(g: float, sign: float, start: complex) -> tuple[complex, bool]:
        poles = closed_loop_poles(loop, family(g, sign))
        stable = bool(np.max(np.abs(poles)) < 1.0)
        return _follow(poles[poles.imag >= 0], [start])[0], stable

    # Sign from the root-locus departure: the right sign moves the pole inwards.
    small = 1e-4 * g_ref
    departures = {}
    for sign in (-1.0, 1.0):
        p, stable = track(small, sign, z0)
        departures[sign] = _zeta_hz(p, dt)[0] - zeta0 if stable else -np.inf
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
        zetas.append(_zeta_hz(cur, dt)[0])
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
            return -_zeta_hz(p, dt)[0] if stable else 1.0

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
            0.0 if abs(zz - 1) < 1e-8 else _zeta_hz(zz, dt)[1]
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
        closed_loop_hz=_zeta_hz(pole, dt)[1],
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

    return maximise_mode_damping(plant, u, y, mode_hz, family, gain_span)


@dataclass(frozen=True)
class IffTuning:
    """Result of :func:`tune_leaky_iff`.

    Attributes
    ----------
    controller : control.StateSpace
        The chosen :func:`leaky_iff`.
    gain : float
        Its signed gain.
    modes_hz : ndarray
        Open-loop frequencies of the tracked passive modes, Hz.
    open_loop_damping, damping : ndarray
        Their damping ratios without and with the controller.
    closed_loop_hz : ndarray
        Frequencies of the tracked closed-loop poles, Hz.
    stability_limit : float
        Smallest ``|gain|`` of the chosen sign at which a closed-loop pole reaches the
        unit circle (bisected to 0.1 %); ``inf`` if none does inside ``gain_range``.
    limit_hz : float
        Frequency of that pole, Hz (nan without a limit).
    gain_margin : float
        The margin asked for: ``|gain| <= stability_limit / gain_margin``.
    rolloff_hz : float or None
        The controller's low-pass corner (:func:`leaky_iff`), Hz; None: none.
    """

    controller: control.StateSpace
    gain: float
    modes_hz: np.ndarray
    open_loop_damping: np.ndarray
    damping: np.ndarray
    closed_loop_hz: np.ndarray
    stability_limit: float = float("inf")
    limit_hz: float = float("nan")
    gain_margin: float = 1.0
    rolloff_hz: float | None = None


def tune_leaky_iff(
    linear_plant: control.StateSpace,
    *,
    modes_hz: Sequence[float] = (16.0, 29.7),
    leak_hz: float = 5.0,
    gain_range: tuple[float, float] = (1e2, 1e7),
    n_gains: int = 41,
    gain_margin: float = 1.5,
    rolloff_hz: float | None = ROLLOFF_HZ,
) -> IffTuning:
    """Pick the IFF gain that maximises the smallest damping of the passive modes.

    Parameters
    ----------
    linear_plant : control.StateSpace
        Discrete model with inputs ``pz_1..3`` and outputs ``piezo_1..3`` (other ports are
        ignored), e.g. :func:`cvip_sim.sim.linearize.linearize` of the plant.
    modes_hz : sequence of float
        Approximate frequencies of the modes to damp; each tracks the open-loop pole
        nearest to it (and so, with a pair of equal frequency, one pole of the pair).
    leak_hz : float
        Integrator leak. 5 Hz, a third of the piston frequency: it costs 2 % of the
        piston damping against 1.6 Hz, and it divides the loop gain near DC by three.
        There a model identified from 30 s records is least accurate (12 % off at 5 Hz,
        worse below), and with a 1.6 Hz leak an identified model puts the stability
        limit at a real pole crossing z = 1 at half the true limit, halving the tuned
        gain; with 5 Hz the identified and the true model give the same limit (1.19e5,
        233 Hz) and gain.
    gain_range : (float, float)
        Smallest and largest ``|gain|`` of the log grid.
    n_gains : int
        Grid points per sign.
    gain_margin : float
        ``>= 1``: the chosen gain stays this factor below the gain at which the loop on
        ``linear_plant`` goes unstable (1.5 = 3.5 dB), so that a model error (an
        identified model, a payload change) does not turn the design unstable. It also
        keeps the closed-loop table pole near 232 Hz damped: at the limit the piezo
        sensor noise (1e-5 V/sqrt(Hz)) rings it, and a 12 s cold-plate run with the
        default chain's noise had every POI component 14-16 dB worse than passive
        (gain 1.18e5), against +1.7 .. +3.2 dB better on a_x, a_y, a_z at the margin
        1.5 (weighted objective +5.6 dB, +5.7 dB without noise).
    rolloff_hz : float or None
        Corner of the second-order low-pass of :func:`leaky_iff` (default
        :data:`ROLLOFF_HZ`); None: the plain leaky IFF of the earlier default. Why: the
        piezo loop gain stays near 0.6 from 100 Hz up to Nyquist (the collocated sensor
        reads the stack force directly), and the two-sample chain delay turns it into
        positive feedback at the 224 Hz table pair (loop phase +30 deg, ``|L|`` 0.62-0.87,
        ``|1 - L|`` < 1). With the pair's x/y damping 0.004 (issue 17) the plain IFF
        amplifies it: on the shaker task of ``cvip/Isolation-v1`` (whose weighted POI
        power is 99 % the pair, 97 % at the damping 0.02) by 9 % in power (stationary,
        linear model; IFF -1294 vs zero -1161 over 1 s; at the damping 0.02 it damped it,
        -9 %), and under 5-60 Hz coil noise (unweighted a_x/y/z, MuJoCo, 8 s) the
        150-300 Hz power by 15-17 %, so the reduction fell from 3.84 to 2.85 dB. The
        roll-off at 150 Hz (phase lag 9 / 16 deg at 16 / 30 Hz) leaves the pair alone
        (0.97-0.98 of its a_x/a_y power), moves the stability limit to the roll-off's own
        loop pole (2.06e5 at 144 Hz) and lets the margin 1.5 take a higher gain (1.37e5):
        piston / tilt damping 0.044 / 0.035, 3.45 dB under the coil noise, -1134 on the
        shaker task (a 100 Hz corner: 3.6 dB, -1133; 200 Hz is closer to the pair).

    Returns
    -------
    IffTuning

    Raises
    ------
    KeyError
        ``linear_plant`` lacks a piezo port.
    ValueError
        Bad ``gain_range``, ``n_gains`` or ``gain_margin``; no gain of either sign raises
        the smallest damping within the margin.

    Notes
    -----
    For each sign the poles are followed along the root locus by continuation (nearest
    closed-loop eigenvalue to the previous one, gains increasing); the first unstable grid
    gain is bisected (in ``log |gain|``) against the last stable one to the stability
    limit ``g_lim``, and the objective ``min_i zeta_i`` of the tracked poles is maximised
    over the grid gains up to ``g_lim / gain_margin`` and that bound itself.

    The rest of these notes are for the plain IFF (``rolloff_hz=None``; with the roll-off
    the limit is its own loop pole near 144 Hz, ``rolloff_hz`` above).
    On the CVIP the passive-mode damping rises monotonically with the gain all the way to
    ``g_lim``: the IFF locus of a stack in series with a soft spring ends in a zero at
    DC, so it has no interior maximum, and the limit is set by a table mode near 230 Hz
    that the two-sample delay of the signal chain (164 deg at 228 Hz) destabilises. The
    margin therefore decides the damping. With the true linearisation (ideal sensors,
    leak 1.6 Hz) ``g_lim`` = 1.19e5 (a pole at 232 Hz); the piston / tilt damping is
    0.041 / 0.036 there (passive 0.010), 0.034 / 0.030 at ``g_lim / 1.5`` and
    0.030 / 0.026 at ``g_lim / 2``, for exact 16 Hz a_z-transmissibility reductions of
    12.3, 10.7 and 9.6 dB: -10 dB at 16 Hz needs a margin below about 1.7. With the
    5 Hz leak and the margin 1.5: damping 0.034 / 0.030, -10.5 dB at 16 Hz and -15.5 dB
    at 30 Hz (a_x, a_y). Since the radially leaning coils and the stiffer table of
    issue 17 (default scatter on): ``g_lim`` = 1.36e5 (a pole at 274 Hz), damping
    0.036 / 0.030 at the margin 1.5, -11.2 dB at 16 Hz and -9.4 dB at 30 Hz; the tilt
    peak is now a plain resonance, lowered by the damping ratio alone (9.6 dB), and
    -10 dB there would take a margin near 1.25 (9.9 dB at 1.3).
    """
    dt = float(linear_plant.dt)
    ins, outs = list(linear_plant.input_labels), list(linear_plant.output_labels)
    for nm in ACTUATOR_NAMES:
        if nm not in ins:
            raise KeyError(f"linear_plant has no input {nm!r}; inputs: {ins}")
    for nm in SENSOR_NAMES:
        if nm not in outs:
            raise KeyError(f"linear_plant has no output {nm!r}; outputs: {outs}")
    if not (np.isfinite(gain_margin) and gain_margin >= 1.0):
        raise ValueError(f"gain_margin must be a finite number >= 1, got {gain_margin!r}")
    loop = select(linear_plant, inputs=list(ACTUATOR_NAMES), outputs=list(SENSOR_NAMES))
    lo, hi = gain_range
    if not (0 < lo < hi) or n_gains < 2:
        raise ValueError(
            f"need 0 < gain_range[0] < gain_range[1] and n_gains >= 2, got {gain_range}, {n_gains}"
        )
    starts = _mode_poles(loop, modes_hz, dt)
    f_start, zeta_start = pole_frequency_damping(starts, dt)

    def poles_at(g: float) -> np.ndarray:
        return closed_loop_poles(loop, leaky_iff(g, leak_hz=leak_hz, dt=dt, rolloff_hz=rolloff_hz))

    best = None
    for sign in (1.0, -1.0):
        # Scan up to the first unstable gain, keeping the tracked poles per grid gain.
        tracked: list[tuple[float, np.ndarray]] = []
        cur, g_bad = starts.copy(), None
        for g in np.geomspace(lo, hi, n_gains):
            poles = poles_at(sign * g)
            if np.max(np.abs(poles)) >= 1.0:
                g_bad = float(g)
                break
            cur = _follow(poles, cur)
            tracked.append((float(g), cur))
        limit, limit_hz = float("inf"), float("nan")
        if g_bad is not None:
            g_ok = tracked[-1][0] if tracked else 0.0
            a, b = (np.log(g_ok) if g_ok > 0 else np.log(lo) - 10.0), np.log(g_bad)
            while b - a > 1e-3:
                mid = 0.5 * (a + b)
                if np.max(np.abs(poles_at(sign * np.exp(mid)))) >= 1.0:
                    b = mid
                else:
                    a = mid
            limit = float(np.exp(b))
            poles = poles_at(sign * limit)
            limit_hz = float(pole_frequency_damping(poles[[np.argmax(np.abs(poles))]], dt)[0][0])
        allowed = limit / gain_margin
        candidates = [(g, p) for g, p in tracked if g <= allowed]
        if np.isfinite(allowed) and allowed >= lo:
            prev = candidates[-1][1] if candidates else starts
            candidates.append((allowed, _follow(poles_at(sign * allowed), prev)))
        for g, cur in candidates:
            freqs, zetas = pole_frequency_damping(cur, dt)
            score = float(np.min(zetas))  # the objective: the least-damped tracked mode
            if score > np.min(zeta_start) and (best is None or score > best[0]):
                best = (score, sign * g, zetas, freqs, limit, limit_hz)
    if best is None:
        raise ValueError(
            f"no IFF gain in gain_range adds damping to the passive modes within a gain "
            f"margin of {gain_margin:g}"
        )
    _, g, zetas, freqs, limit, limit_hz = best
    return IffTuning(
        controller=leaky_iff(g, leak_hz=leak_hz, dt=dt, rolloff_hz=rolloff_hz),
        gain=float(g),
        modes_hz=f_start,
        open_loop_damping=zeta_start,
        damping=zetas,
        closed_loop_hz=freqs,
        stability_limit=limit,
        limit_hz=limit_hz,
        gain_margin=float(gain_margin),
        rolloff_hz=rolloff_hz,
    )
