"""Closed-loop runs: a piezo feedback controller against the MuJoCo plant (thesis 3-2).

The CVIP controller ``C_pa`` sees the three piezo sensors only (the real CVIP's sole
measurement) and drives the three piezo stacks; the shaker's voice coils carry the
disturbance, fixed before the run (thesis Figure 3-2: ``u_vc = C_vc s`` is computed
offline, 3-1). This module holds

- :class:`Disturbance` and its makers :func:`noise_disturbance` (white or band-limited
  voice-coil noise, drawn by :func:`cvip_sim.control.coil_noise.coil_noise`) and
  :func:`feedforward_disturbance` (white noise through a shaker feedforward ``C_vc``, e.g.
  the cold-plate replication of Eq. 3-2), with :func:`simulate_statespace`;
- :func:`run_closed_loop` (one :meth:`cvip_sim.sim.plant.Plant.step` per control sample) and
  :func:`run_open_loop` (the same disturbance realisation with the piezo commands at zero,
  through :meth:`~cvip_sim.sim.plant.Plant.run`), both returning a :class:`LoopRecord`.

The controller is a :class:`cvip_sim.control.discrete_controller.DiscreteController` (or
the ``control.StateSpace`` it is made from); the runs are stored by
:func:`cvip_sim.control.runs_file.save_runs` and judged by
:func:`cvip_sim.control.evaluation.evaluate`.

Sign convention
---------------
``u_pa = C_pa y_ps`` with no implied minus sign (positive feedback), the convention of
thesis Eq. 3-9 (``C_pa = (I + W P_ps,pa)^{-1} W``) and of :mod:`cvip_sim.control`: a
controller that damps by negative feedback carries the minus sign in its own matrices.
Controller inputs are the plant readings ``piezo_1..3`` (V, charge-amplifier output),
outputs the commands ``pz_1..3`` (V), matched by name in any order.

Timing: at control sample ``k`` the controller reads ``y_k`` (the plant's reading at
``t_k``) and outputs ``u_k = C x_k + D y_k``, which :meth:`Plant.step` applies over
``[t_k, t_{k+1})``; the plant's chain already delays ``y`` by about two samples, so a
direct feedthrough ``D`` is allowed and adds no algebraic loop.

Saturation: each piezo command is clipped to ``(1 - saturation_margin)`` times the
actuator range before it is applied, because the plant refuses a reconstructed command
beyond the range and the reconstruction path has a peak gain ``sum |pulse response|`` of
1.304 with the default Butterworth and analogue filters (1.217 with the FIR design,
:func:`cvip_sim.sim.batch_chain.reconstruction_matrix`): a command sequence inside ``(1 - m) L``
then peaks at ``1.304 (1 - m) L`` at worst, inside ``L`` for ``m >= 0.234`` (FIR: 0.178);
the default ``m = 0.25`` covers it. The record counts the clipped samples per channel.
The controller state evolves on the readings ``y_k`` whatever the clipping (no
anti-windup: a run that saturates a lot is reported, not rescued).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import control
import numpy as np

from cvip_sim.control.coil_noise import coil_noise
from cvip_sim.control.discrete_controller import DiscreteController, _dt_matches, _readonly
from cvip_sim.control.ports import ACTUATOR_NAMES, SENSOR_NAMES, VOICE_COIL_NAMES
from cvip_sim.sim.errors import PlantDivergedError
from cvip_sim.sim.plant import INPUT_NAMES, INPUT_UNITS, TRUTH_COMPONENTS, TRUTH_UNITS, Plant

__all__ = [
    "ACTUATOR_NAMES",
    "SENSOR_NAMES",
    "VOICE_COIL_NAMES",
    "Disturbance",
    "LoopRecord",
    "feedforward_disturbance",
    "noise_disturbance",
    "run_closed_loop",
    "run_open_loop",
    "simulate_statespace",
]

_REF_UNITS = ("V", "V", "V", "m/s^2", "m/s^2", "m/s^2")


@dataclass(frozen=True)
class Disturbance:
    """Voice-coil currents for one run, fixed before it starts.

    Attributes
    ----------
    vc : ndarray, shape (N, 3)
        Currents ``vc_1..3``, A, at ``sample_rate`` (read-only).
    sample_rate : float
        Hz.
    kind : str
        ``"noise"``, ``"feedforward"`` or a user label.
    description : str
        Human-readable summary of how it was made.
    seed : object
        The seed of its random draw (as passed), for the record.
    """

    vc: np.ndarray
    sample_rate: float
    kind: str
    description: str = ""
    seed: object = None

    def __post_init__(self) -> None:
        vc = np.asarray(self.vc, dtype=float)
        if vc.ndim != 2 or vc.shape[1] != len(VOICE_COIL_NAMES) or vc.shape[0] < 1:
            raise ValueError(f"Disturbance.vc must have shape (N, 3) with N >= 1, got {vc.shape}")
        if not np.all(np.isfinite(vc)):
            raise ValueError("Disturbance.vc contains NaN or inf")
        if not (np.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ValueError(f"Disturbance.sample_rate must be > 0, got {self.sample_rate!r}")
        object.__setattr__(self, "vc", _readonly(vc))

    @property
    def n_samples(self) -> int:
        return self.vc.shape[0]


def _n_samples(duration: float, sample_rate: float) -> int:
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    n = round(duration * sample_rate)
    if n < 1:
        raise ValueError(f"duration {duration} s holds no sample at {sample_rate} Hz")
    return n


def noise_disturbance(
    duration: float,
    *,
    rms: float = 0.1,
    band: tuple[float, float] | None = None,
    sample_rate: float = 1000.0,
    seed: int | np.random.Generator | None = None,
) -> Disturbance:
    """Independent Gaussian noise on the three voice coils, white or band-limited.

    Parameters
    ----------
    duration : float
        Length, s.
    rms : float
        RMS current per coil, A (the sample RMS of each channel equals it exactly).
    band : (float, float), optional
        ``(low, high)`` Hz: coloured noise through a 4th-order Butterworth band-pass
        (forward filter, with a 1 s burn-in so the record starts stationary). None: white.
    sample_rate : float
        Hz.
    seed : int, Generator or None
        For ``np.random.default_rng``.

    Raises
    ------
    ValueError
        Non-positive duration or rms, a band not inside (0, Nyquist).
    """
    n = _n_samples(duration, sample_rate)
    if not (np.isfinite(rms) and rms > 0):
        raise ValueError(f"rms must be > 0 A, got {rms!r}")
    rng = np.random.default_rng(seed)
    if band is None:
        desc = f"white voice-coil noise, {rms:g} A rms per coil"
    else:
        lo, hi = (float(x) for x in band)
        if not (0 < lo < hi < sample_rate / 2):
            raise ValueError(
                f"band must satisfy 0 < low < high < {sample_rate / 2:g} Hz, got {band!r}"
            )
        band = (lo, hi)
        desc = f"voice-coil noise band-limited to {lo:g}-{hi:g} Hz, {rms:g} A rms per coil"
    w = coil_noise(rng, n, sample_rate, rms=rms, band=band, burn_in=round(sample_rate))
    return Disturbance(vc=w, sample_rate=sample_rate, kind="noise", description=desc, seed=seed)


def simulate_statespace(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """``y`` of ``x+ = A x + B u``, ``y = C x + D u`` from ``x_0 = 0`` (array in, array out).

    ``u`` has shape (N, m); returns (N, p). The state recursion runs through
    ``scipy.signal.dlsim`` (compiled loops are not available for MIMO state space).
    """
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (a, b, c, d))
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != d.shape[1]:
        raise ValueError(f"u must have shape (N, {d.shape[1]}), got {u.shape}")
    if a.size == 0:
        return u @ d.T
    x = np.zeros(a.shape[0])
    y = np.empty((u.shape[0], c.shape[0]))
    bu = u @ b.T
    for k in range(u.shape[0]):
        y[k] = c @ x
        x = a @ x + bu[k]
    return y + u @ d.T


def feedforward_disturbance(
    feedforward: control.StateSpace,
    duration: float,
    *,
    sample_rate: float = 1000.0,
    seed: int | np.random.Generator | None = None,
    burn_in: float = 2.0,
    description: str = "",
) -> Disturbance:
    """Voice-coil currents ``u_vc = C_vc s`` from unit white noise ``s`` (thesis 3-1).

    Parameters
    ----------
    feedforward : control.StateSpace
        ``C_vc``, discrete at ``sample_rate``, outputs named exactly ``vc_1..3`` (any
        order), one input per noise channel (e.g. the output of
        :func:`cvip_sim.control.feedforward.shaker_feedforward`).
    duration : float
        Length, s.
    sample_rate : float
        Hz.
    seed : int, Generator or None
        Seed of ``s``.
    burn_in : float
        Seconds simulated and dropped before the record, so it starts stationary.
    description : str
        Added to the record's description.

    Raises
    ------
    TypeError, ValueError, KeyError
        Not a StateSpace, wrong sampling time, unstable, wrong output names.
    """
    if not isinstance(feedforward, control.StateSpace):
        raise TypeError(
            f"feedforward must be a control.StateSpace, got {type(feedforward).__name__}"
        )
    if not _dt_matches(feedforward.dt, sample_rate):
        raise ValueError(
            f"feedforward must be discrete with dt = {1 / sample_rate:g} s, got {feedforward.dt!r}"
        )
    outs = list(feedforward.output_labels)
    if sorted(outs) != sorted(VOICE_COIL_NAMES):
        raise KeyError(f"feedforward outputs must be named {list(VOICE_COIL_NAMES)}, got {outs}")
    a = np.asarray(feedforward.A, dtype=float)
    if a.size and np.max(np.abs(np.linalg.eigvals(a))) >= 1.0:
        raise ValueError("feedforward is unstable (a pole on or outside the unit circle)")
    if not (np.isfinite(burn_in) and burn_in >= 0):
        raise ValueError(f"burn_in must be >= 0 s, got {burn_in!r}")
    n = _n_samples(duration, sample_rate)
    burn = round(burn_in * sample_rate)
    rng = np.random.default_rng(seed)
    s = rng.standard_normal((n + burn, feedforward.ninputs))
    idx = [outs.index(nm) for nm in VOICE_COIL_NAMES]
    vc = simulate_statespace(
        a, feedforward.B, np.asarray(feedforward.C)[idx], np.asarray(feedforward.D)[idx], s
    )[burn:]
    desc = "white noise through the shaker feedforward C_vc (thesis Eq. 3-2)"
    if description:
        desc += f"; {description}"
    return Disturbance(
        vc=vc, sample_rate=sample_rate, kind="feedforward", description=desc, seed=seed
    )


@dataclass(frozen=True)
class LoopRecord:
    """One run at the control rate, closed loop or its open-loop reference.

    Attributes
    ----------
    time : ndarray, shape (N,)
        ``t_k``, s.
    u : ndarray, shape (N, 6)
        Applied inputs ``vc_1..3`` (A) and ``pz_1..3`` (V, after clipping).
    y_ref : ndarray, shape (N, 6)
        Readings ``piezo_1..3`` (V), ``acc_1_x/y/z`` (m/s^2).
    cold_plate_acc, poi_acc : ndarray, shape (N, 6)
        Ground-truth 6-DOF accelerations, columns :attr:`truth_names`
        (``alpha_x, alpha_y, alpha_z`` rad/s^2 then ``a_x, a_y, a_z`` m/s^2, world axes,
        linear part proper acceleration: ``a_z`` reads +9.81 at rest).
    saturated : ndarray, shape (3,)
        Control samples at which ``pz_i`` was clipped.
    saturation_limits : ndarray, shape (3, 2)
        The clipping bounds of ``pz_1..3``, V.
    disturbance : Disturbance
        What drove the voice coils (its ``vc`` equals ``u[:, :3]``).
    controller : DiscreteController or None
        None for an open-loop run.
    sample_rate : float
    seed : object
        Seed of the plant's sensor noise.
    divergence : str or None
        Why a closed-loop run stopped early (``run_closed_loop(..., stop_on_divergence=
        True)``): the plant's message with the time; the arrays then end at the last good
        sample. None for a complete run.
    """

    time: np.ndarray
    u: np.ndarray
    y_ref: np.ndarray
    cold_plate_acc: np.ndarray
    poi_acc: np.ndarray
    saturated: np.ndarray
    saturation_limits: np.ndarray
    disturbance: Disturbance
    controller: DiscreteController | None
    sample_rate: float
    seed: object = None
    divergence: str | None = None
    input_names: tuple[str, ...] = INPUT_NAMES
    input_units: tuple[str, ...] = INPUT_UNITS
    ref_names: tuple[str, ...] = (*SENSOR_NAMES, "acc_1_x", "acc_1_y", "acc_1_z")
    ref_units: tuple[str, ...] = _REF_UNITS
    truth_names: tuple[str, ...] = TRUTH_COMPONENTS
    truth_units: tuple[str, ...] = TRUTH_UNITS

    @property
    def n_samples(self) -> int:
        return self.time.shape[0]

    @property
    def piezo_commands(self) -> np.ndarray:
        """``u[:, 3:]``: the applied ``pz_1..3``, V."""
        return self.u[:, 3:]

    def truth(self, body: str, component: str) -> np.ndarray:
        """Ground-truth column by name, e.g. ``truth("poi", "a_z")``."""
        arrays = {"poi": self.poi_acc, "cold_plate": self.cold_plate_acc}
        if body not in arrays:
            raise KeyError(f"body must be one of {sorted(arrays)}, got {body!r}")
        if component not in self.truth_names:
            raise KeyError(f"component must be one of {self.truth_names}, got {component!r}")
        return arrays[body][:, self.truth_names.index(component)]


def _limits(plant: Plant, saturation_margin: float) -> np.ndarray:
    if not (np.isfinite(saturation_margin) and 0 <= saturation_margin < 1):
        raise ValueError(f"saturation_margin must be in [0, 1), got {saturation_margin!r}")
    idx = [INPUT_NAMES.index(nm) for nm in ACTUATOR_NAMES]
    scale = 1.0 - saturation_margin
    return np.column_stack([plant.input_low[idx] * scale, plant.input_high[idx] * scale])


def _check_disturbance(plant: Plant, disturbance: Disturbance) -> None:
    if not isinstance(disturbance, Disturbance):
        raise TypeError(f"disturbance must be a Disturbance, got {type(disturbance).__name__}")
    if not _dt_matches(1.0 / disturbance.sample_rate, plant.control_rate):
        raise ValueError(
            f"disturbance sample_rate {disturbance.sample_rate:g} Hz differs from the plant's "
            f"control rate {plant.control_rate:g} Hz"
        )
    idx = [INPUT_NAMES.index(nm) for nm in VOICE_COIL_NAMES]
    lo, hi = plant.input_low[idx], plant.input_high[idx]
    peak_lo, peak_hi = disturbance.vc.min(axis=0), disturbance.vc.max(axis=0)
    if np.any(peak_lo < lo) or np.any(peak_hi > hi):
        raise ValueError(
            f"disturbance exceeds the voice-coil range [{lo[0]:g}, {hi[0]:g}] A "
            f"(min {peak_lo.min():.3g} A, max {peak_hi.max():.3g} A): scale it down"
        )


def run_closed_loop(
    plant: Plant,
    controller: DiscreteController | control.StateSpace,
    disturbance: Disturbance,
    *,
    seed: int | np.random.Generator | None = None,
    saturation_margin: float = 0.25,
    stop_on_divergence: bool = False,
) -> LoopRecord:
    """Run ``controller`` in feedback from the piezo sensors to the piezo stacks.

    Parameters
    ----------
    plant : Plant
        The plant; it is reset to its loaded equilibrium first.
    controller : DiscreteController or control.StateSpace
        ``u_pa = C y_ps`` (module docstring: sign convention, timing).
    disturbance : Disturbance
        Voice-coil currents, one row per control sample; its length sets the run's.
    seed : int, Generator or None
        Seed of the plant's sensor noise.
    saturation_margin : float
        Piezo commands are clipped to ``(1 - margin)`` times the actuator range.
    stop_on_divergence : bool
        If the plant diverges (an unstable loop): False raises; True returns the record up
        to the last good sample with :attr:`LoopRecord.divergence` set.

    Returns
    -------
    LoopRecord

    Raises
    ------
    TypeError, ValueError, KeyError
        A bad controller (see ``DiscreteController.from_statespace`` in
        :mod:`cvip_sim.control.discrete_controller`) or disturbance (wrong rate, beyond the
        coil range).
    cvip_sim.sim.errors.PlantDivergedError
        The loop went unstable (runaway motion, NaN), with the time.

    Notes
    -----
    Per sample the loop does one matrix-vector product with the stacked
    ``[[A, B], [C, D]]`` (precomputed, C-contiguous), a clip and one
    :meth:`Plant.step`; the plant's physics (10 converter samples of ``mj_step``) dominates
    the cost (see ``benchmarks/bench_closed_loop.py``).
    """
    rate = plant.control_rate
    if isinstance(controller, control.StateSpace):
        controller = DiscreteController.from_statespace(controller, sample_rate=rate)
    if not isinstance(controller, DiscreteController):
        raise TypeError(
            "controller must be a DiscreteController or control.StateSpace, got "
            f"{type(controller).__name__}"
        )
    if not _dt_matches(controller.dt, rate):
        raise ValueError(f"controller dt {controller.dt:g} s differs from 1/{rate:g} Hz")
    _check_disturbance(plant, disturbance)
    limits = _limits(plant, saturation_margin)
    lo, hi = limits[:, 0].copy(), limits[:, 1].copy()
    n_x = controller.n_states
    m_ctrl = np.ascontiguousarray(
        np.block([[controller.a, controller.b], [controller.c, controller.d]])
    )
    vc = disturbance.vc
    n = vc.shape[0]
    # The plant's input order is vc_1..3 then pz_1..3: slices, not index lists, in the loop.
    if (*VOICE_COIL_NAMES, *ACTUATOR_NAMES) != INPUT_NAMES:
        raise RuntimeError(f"unexpected plant input order {INPUT_NAMES}")
    y_ref = np.empty((n, 6))
    cold = np.empty((n, 6))
    poi = np.empty((n, 6))
    cmds = np.empty((n, 3))
    xy = np.zeros(n_x + 3)  # [controller state; piezo readings]
    u_k = np.zeros(len(INPUT_NAMES))
    pz = u_k[3:]
    divergence = None
    sample = plant.reset(seed=seed)
    # The piezo readings are the first three reference outputs (Plant docstring).
    for k in range(n):
        y = sample.y_ref
        y_ref[k] = y
        cold[k] = sample.cold_plate_acc
        poi[k] = sample.poi_acc
        xy[n_x:] = y[:3]
        out = m_ctrl @ xy
        if not np.isfinite(out.sum()):
            # An internal-model controller whose commands were clipped (windup) or an
            # unstable controller: its state overflows before the plant sees anything.
            exc = PlantDivergedError(
                k / rate,
                "controller state",
                "the controller's state or output overflowed to inf/NaN (an unstable "
                "controller, or windup of one that relies on its internal model while "
                "its commands are clipped)",
            )
            if not stop_on_divergence:
                raise exc
            divergence, n = str(exc), k
            break
        xy[:n_x] = out[:n_x]
        cmds[k] = out[n_x:]
        np.clip(out[n_x:], lo, hi, out=pz)
        u_k[:3] = vc[k]
        if k + 1 < n:
            try:
                sample = plant.step(u_k)
            except PlantDivergedError as exc:
                if not stop_on_divergence:
                    raise
                divergence = str(exc)
                n = k + 1
                break
    y_ref, cold, poi, cmds, vc = y_ref[:n], cold[:n], poi[:n], cmds[:n], vc[:n]
    u = np.empty((n, len(INPUT_NAMES)))
    u[:, :3] = vc
    np.clip(cmds, lo, hi, out=u[:, 3:])
    saturated = np.sum((cmds < lo) | (cmds > hi), axis=0).astype(np.int64)
    return LoopRecord(
        time=_readonly(np.arange(n) / rate),
        u=_readonly(u),
        y_ref=_readonly(y_ref),
        cold_plate_acc=_readonly(cold),
        poi_acc=_readonly(poi),
        saturated=saturated,
        saturation_limits=_readonly(limits),
        disturbance=disturbance
        if divergence is None
        else replace(disturbance, vc=disturbance.vc[:n]),
        controller=controller,
        sample_rate=rate,
        seed=seed,
        divergence=divergence,
        ref_names=tuple(plant.ref_names),
        ref_units=tuple(plant.ref_units),
    )


def run_open_loop(
    plant: Plant,
    disturbance: Disturbance,
    *,
    seed: int | np.random.Generator | None = None,
    saturation_margin: float = 0.25,
) -> LoopRecord:
    """The passive reference: the same disturbance with ``pz_1..3 = 0``.

    Through :meth:`Plant.run` (the fast open-loop path, the same numbers as stepping for
    the same inputs and seed). Parameters as for :func:`run_closed_loop`.
    """
    _check_disturbance(plant, disturbance)
    limits = _limits(plant, saturation_margin)
    u = np.zeros((disturbance.n_samples, len(INPUT_NAMES)))
    u[:, [INPUT_NAMES.index(nm) for nm in VOICE_COIL_NAMES]] = disturbance.vc
    rec = plant.run(u, seed=seed)
    return LoopRecord(
        time=_readonly(rec.time),
        u=_readonly(rec.u),
        y_ref=_readonly(rec.y_ref),
        cold_plate_acc=_readonly(rec.cold_plate_acc),
        poi_acc=_readonly(rec.poi_acc),
        saturated=np.zeros(3, dtype=np.int64),
        saturation_limits=_readonly(limits),
        disturbance=disturbance,
        controller=None,
        sample_rate=rec.sample_rate,
        seed=seed,
        ref_names=tuple(rec.ref_names),
        ref_units=tuple(rec.ref_units),
    )
