"""Closed-loop runs: a piezo feedback controller against the MuJoCo plant (thesis 3-2).

The CVIP controller ``C_pa`` sees the three piezo sensors only (the real CVIP's sole
measurement) and drives the three piezo stacks; the shaker's voice coils carry the
disturbance, fixed before the run (thesis Figure 3-2: ``u_vc = C_vc s`` is computed
offline, 3-1). This module holds

- :class:`DiscreteController`: a discrete ``control.StateSpace`` at the control rate,
  checked, reordered by port name and frozen as contiguous numpy arrays, so the loop never
  calls python-control;
- :class:`Disturbance` and its makers :func:`noise_disturbance` (white or band-limited
  voice-coil noise) and :func:`feedforward_disturbance` (white noise through a shaker
  feedforward ``C_vc``, e.g. the cold-plate replication of Eq. 3-2);
- :func:`run_closed_loop` (one :meth:`cvip_sim.sim.plant.Plant.step` per control sample) and
  :func:`run_open_loop` (the same disturbance realisation with the piezo commands at zero,
  through :meth:`~cvip_sim.sim.plant.Plant.run`), both returning a :class:`LoopRecord`;
- :func:`save_runs` / :func:`load_runs`: the HDF5 layout below.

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
:func:`cvip_sim.sim.batch.reconstruction_matrix`): a command sequence inside ``(1 - m) L``
then peaks at ``1.304 (1 - m) L`` at worst, inside ``L`` for ``m >= 0.234`` (FIR: 0.178);
the default ``m = 0.25`` covers it. The record counts the clipped samples per channel.
The controller state evolves on the readings ``y_k`` whatever the clipping (no
anti-windup: a run that saturates a lot is reported, not rescued).

Why not the roving-campaign schema of :mod:`ident.data`: that file is keyed by roving
position ``pos02..pos14`` and phase, has no place for a controller or for the pairing of a
closed-loop run with its open-loop reference, and every ident reader would take a
closed-loop run for identification data (closed-loop data are biased for the open-loop
PO-MOESP there). A closed-loop run is therefore stored in its own small layout:

HDF5 layout (format ``"cvip-closed-loop-runs"``, version 1)
------------------------------------------------------------
=====================================  ========  ==========================================
path                                   kind      content
=====================================  ========  ==========================================
``/``                                  attrs     ``format``, ``format_version`` (int),
                                                 ``labels`` (str[R], the runs in order)
``/runs/<label>``                      attrs     ``sample_rate`` (Hz), ``seed`` (JSON),
                                                 ``saturation_limits`` (3, 2) (V),
                                                 ``saturated`` (int[3]), ``has_controller``,
                                                 ``divergence`` (str, "" if complete)
``/runs/<label>/<array>``              (N, 6)    ``u``, ``y_ref``, ``cold_plate_acc``,
                                                 ``poi_acc``; attrs ``names``, ``units``
``/runs/<label>/disturbance``          attrs     ``kind``, ``description``, ``seed`` (JSON);
                                                 the voice-coil signal is ``u[:, :3]``
``/runs/<label>/controller``           group     only if ``has_controller``: ``A``, ``B``,
                                                 ``C``, ``D``; attrs ``dt``, ``name``,
                                                 ``input_names``, ``output_names``
=====================================  ========  ==========================================

A label is letters, digits, ``_`` or ``-``. The file is written under a temporary name in
the target directory and renamed when complete.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import control
import numpy as np
from scipy import signal

from cvip_sim.control.ports import ACTUATOR_NAMES, SENSOR_NAMES, VOICE_COIL_NAMES
from cvip_sim.sim.errors import PlantDivergedError
from cvip_sim.sim.plant import INPUT_NAMES, INPUT_UNITS, TRUTH_COMPONENTS, TRUTH_UNITS, Plant
from ident.atomic import atomic_target

__all__ = [
    "ACTUATOR_NAMES",
    "SENSOR_NAMES",
    "VOICE_COIL_NAMES",
    "DiscreteController",
    "Disturbance",
    "LoopRecord",
    "feedforward_disturbance",
    "load_controller",
    "load_runs",
    "noise_disturbance",
    "run_closed_loop",
    "run_open_loop",
    "save_controller",
    "save_runs",
    "simulate_statespace",
]

FORMAT = "cvip-closed-loop-runs"
FORMAT_VERSION = 1
_LABEL = re.compile(r"^[A-Za-z0-9_-]+$")
_REF_UNITS = ("V", "V", "V", "m/s^2", "m/s^2", "m/s^2")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, order="C", copy=True)
    a.setflags(write=False)
    return a


def _dt_matches(dt: object, sample_rate: float) -> bool:
    if dt is None or isinstance(dt, bool) or not np.isfinite(float(dt)) or float(dt) <= 0:
        return False
    return abs(float(dt) * sample_rate - 1.0) < 1e-9


@dataclass(frozen=True)
class DiscreteController:
    """A discrete controller ``x+ = A x + B y``, ``u = C x + D y`` in port order.

    Attributes
    ----------
    a, b, c, d : ndarray
        Read-only, C-contiguous float64 matrices; inputs in :data:`SENSOR_NAMES` order,
        outputs in :data:`ACTUATOR_NAMES` order.
    dt : float
        Sampling time, s.
    name : str
        A label for reports.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float
    name: str = "controller"

    def __post_init__(self) -> None:
        n = np.shape(self.a)[0] if np.ndim(self.a) == 2 else -1
        m, p = len(SENSOR_NAMES), len(ACTUATOR_NAMES)
        expected = {"a": (n, n), "b": (n, m), "c": (p, n), "d": (p, m)}
        for key, shape in expected.items():
            arr = np.asarray(getattr(self, key), dtype=float)
            if arr.ndim != 2 or arr.shape != shape:
                raise ValueError(
                    f"DiscreteController.{key} must have shape {shape} (n = {n} states, "
                    f"{m} sensors, {p} actuators), got {arr.shape}"
                )
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"DiscreteController.{key} contains NaN or inf")
            object.__setattr__(self, key, _readonly(arr))
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(
                f"DiscreteController.dt must be a positive sampling time, got {self.dt!r}"
            )

    @property
    def n_states(self) -> int:
        """Controller order."""
        return self.a.shape[0]

    @property
    def input_names(self) -> tuple[str, ...]:
        return SENSOR_NAMES

    @property
    def output_names(self) -> tuple[str, ...]:
        return ACTUATOR_NAMES

    @classmethod
    def from_statespace(
        cls, sys: control.StateSpace, *, sample_rate: float = 1000.0, name: str | None = None
    ) -> DiscreteController:
        """Check a python-control model and reorder its ports by name.

        Parameters
        ----------
        sys : control.StateSpace
            Discrete, ``dt = 1 / sample_rate``, inputs named exactly the three
            :data:`SENSOR_NAMES` and outputs the three :data:`ACTUATOR_NAMES` (any order).
        sample_rate : float
            The plant's control rate, Hz.
        name : str, optional
            Report label (default: the model's own name).

        Raises
        ------
        TypeError
            ``sys`` is not a ``control.StateSpace``.
        ValueError
            Continuous time or another sampling time.
        KeyError
            Missing, unknown or repeated port names.
        """
        if not isinstance(sys, control.StateSpace):
            raise TypeError(f"controller must be a control.StateSpace, got {type(sys).__name__}")
        if not _dt_matches(sys.dt, sample_rate):
            raise ValueError(
                f"controller must be discrete with dt = {1 / sample_rate:g} s (the control "
                f"rate {sample_rate:g} Hz), got dt = {sys.dt!r}"
            )
        ins, outs = list(sys.input_labels), list(sys.output_labels)
        for label, names, want in (
            ("inputs", ins, SENSOR_NAMES),
            ("outputs", outs, ACTUATOR_NAMES),
        ):
            if sorted(names) != sorted(want):
                raise KeyError(
                    f"controller {label} must be named {list(want)} (any order), got {names}"
                )
        i_idx = [ins.index(nm) for nm in SENSOR_NAMES]
        o_idx = [outs.index(nm) for nm in ACTUATOR_NAMES]
        a, b, c, d = (np.asarray(x, dtype=float) for x in (sys.A, sys.B, sys.C, sys.D))
        n = a.shape[0]
        b = b[:, i_idx] if n else np.zeros((0, len(SENSOR_NAMES)))
        c = c[o_idx] if n else np.zeros((len(ACTUATOR_NAMES), 0))
        return cls(
            a=a.reshape(n, n),
            b=b,
            c=c,
            d=d[np.ix_(o_idx, i_idx)],
            dt=float(sys.dt),
            name=name if name is not None else (sys.name or "controller"),
        )

    def to_statespace(self) -> control.StateSpace:
        """This controller as a named ``control.StateSpace``."""
        return control.ss(
            self.a,
            self.b,
            self.c,
            self.d,
            self.dt,
            inputs=list(SENSOR_NAMES),
            outputs=list(ACTUATOR_NAMES),
            name=self.name,
        )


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
        w = rng.standard_normal((n, 3))
        desc = f"white voice-coil noise, {rms:g} A rms per coil"
    else:
        lo, hi = (float(x) for x in band)
        if not (0 < lo < hi < sample_rate / 2):
            raise ValueError(
                f"band must satisfy 0 < low < high < {sample_rate / 2:g} Hz, got {band!r}"
            )
        sos = signal.butter(4, [lo, hi], btype="bandpass", fs=sample_rate, output="sos")
        burn = round(sample_rate)
        w = signal.sosfilt(sos, rng.standard_normal((n + burn, 3)), axis=0)[burn:]
        desc = f"voice-coil noise band-limited to {lo:g}-{hi:g} Hz, {rms:g} A rms per coil"
    w = w * (rms / np.sqrt(np.mean(w**2, axis=0)))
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
        A bad controller (see :meth:`DiscreteController.from_statespace`) or disturbance
        (wrong rate, beyond the coil range).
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


# ---------------------------------------------------------------------------------- files
_ARRAYS = ("u", "y_ref", "cold_plate_acc", "poi_acc")


def _names_units(rec: LoopRecord, key: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    if key == "u":
        return rec.input_names, rec.input_units
    if key == "y_ref":
        return rec.ref_names, rec.ref_units
    return rec.truth_names, rec.truth_units


def _seed_json(seed: object) -> str:
    if seed is None or isinstance(seed, (int, np.integer)):
        return json.dumps(None if seed is None else int(seed))
    return json.dumps(repr(seed))


def save_runs(path: str | os.PathLike, runs: Mapping[str, LoopRecord]) -> Path:
    """Write labelled runs (e.g. ``{"open_loop": ..., "iff": ...}``) to one HDF5 file.

    Parameters
    ----------
    path : path-like
        Target file; replaced atomically.
    runs : mapping of str to LoopRecord
        At least one run; labels of letters, digits, ``_`` and ``-``.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        No runs, a bad label; TypeError for a value that is not a LoopRecord.
    """
    import h5py

    if not runs:
        raise ValueError("runs is empty: nothing to save")
    for label, rec in runs.items():
        if not isinstance(label, str) or not _LABEL.match(label):
            raise ValueError(f"run label {label!r} must be letters, digits, '_' or '-'")
        if not isinstance(rec, LoopRecord):
            raise TypeError(f"runs[{label!r}] must be a LoopRecord, got {type(rec).__name__}")
    target = Path(path)
    with atomic_target(target) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["labels"] = np.array(list(runs), dtype=h5py.string_dtype())
        for label, rec in runs.items():
            g = f.create_group(f"runs/{label}")
            g.attrs["sample_rate"] = rec.sample_rate
            g.attrs["seed"] = _seed_json(rec.seed)
            g.attrs["saturation_limits"] = rec.saturation_limits
            g.attrs["saturated"] = rec.saturated
            g.attrs["has_controller"] = rec.controller is not None
            g.attrs["divergence"] = rec.divergence or ""
            for key in _ARRAYS:
                ds = g.create_dataset(key, data=getattr(rec, key), compression="gzip")
                names, units = _names_units(rec, key)
                ds.attrs["names"] = np.array(names, dtype=h5py.string_dtype())
                ds.attrs["units"] = np.array(units, dtype=h5py.string_dtype())
            dg = g.create_group("disturbance")
            dg.attrs["kind"] = rec.disturbance.kind
            dg.attrs["description"] = rec.disturbance.description
            dg.attrs["seed"] = _seed_json(rec.disturbance.seed)
            if rec.controller is not None:
                cg = g.create_group("controller")
                for key in ("a", "b", "c", "d"):
                    cg.create_dataset(key.upper(), data=getattr(rec.controller, key))
                cg.attrs["dt"] = rec.controller.dt
                cg.attrs["name"] = rec.controller.name
                cg.attrs["input_names"] = np.array(SENSOR_NAMES, dtype=h5py.string_dtype())
                cg.attrs["output_names"] = np.array(ACTUATOR_NAMES, dtype=h5py.string_dtype())
    return target


def _strs(values) -> tuple[str, ...]:
    return tuple(v.decode() if isinstance(v, bytes) else str(v) for v in values)


def load_runs(path: str | os.PathLike) -> dict[str, LoopRecord]:
    """Read a file written by :func:`save_runs`; runs in their saved order.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not this format (or another version), a missing group or array, inconsistent
        shapes or names (the message names the path inside the file).
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no closed-loop run file at {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path}: not a readable HDF5 file ({exc})") from exc

    def bad(where: str, what: str) -> ValueError:
        return ValueError(f"{path}: {where}: {what}")

    with f:
        if f.attrs.get("format") != FORMAT:
            raise bad("/", f"format attribute is {f.attrs.get('format')!r}, expected {FORMAT!r}")
        if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
            raise bad(
                "/", f"format_version {f.attrs.get('format_version')!r} is not {FORMAT_VERSION}"
            )
        out: dict[str, LoopRecord] = {}
        for label in _strs(f.attrs["labels"]):
            where = f"/runs/{label}"
            if where not in f:
                raise bad(where, "group missing")
            g = f[where]
            arrays = {}
            for key in _ARRAYS:
                if key not in g:
                    raise bad(f"{where}/{key}", "dataset missing")
                arr = np.asarray(g[key], dtype=float)
                if arr.ndim != 2 or arr.shape[1] != 6:
                    raise bad(f"{where}/{key}", f"shape {arr.shape}, expected (N, 6)")
                if not np.all(np.isfinite(arr)):
                    raise bad(f"{where}/{key}", "contains NaN or inf")
                arrays[key] = arr
                names = _strs(g[key].attrs.get("names", ()))
                if len(names) != 6:
                    raise bad(f"{where}/{key}", f"names attribute {names} does not name 6 columns")
            lengths = {a.shape[0] for a in arrays.values()}
            if len(lengths) != 1:
                raise bad(where, f"arrays of different lengths {sorted(lengths)}")
            rate = float(g.attrs["sample_rate"])
            u_names = _strs(g["u"].attrs["names"])
            if u_names != INPUT_NAMES:
                raise bad(f"{where}/u", f"names {u_names}, expected {INPUT_NAMES}")
            dg = g["disturbance"]
            vc = arrays["u"][:, [u_names.index(nm) for nm in VOICE_COIL_NAMES]]
            dist = Disturbance(
                vc=vc,
                sample_rate=rate,
                kind=str(dg.attrs["kind"]),
                description=str(dg.attrs["description"]),
                seed=json.loads(dg.attrs["seed"]),
            )
            ctrl = None
            if bool(g.attrs["has_controller"]):
                if "controller" not in g:
                    raise bad(f"{where}/controller", "group missing")
                cg = g["controller"]
                try:
                    ctrl = DiscreteController(
                        *(np.asarray(cg[k], dtype=float) for k in ("A", "B", "C", "D")),
                        dt=float(cg.attrs["dt"]),
                        name=str(cg.attrs["name"]),
                    )
                except (KeyError, ValueError) as exc:
                    raise bad(f"{where}/controller", str(exc)) from exc
            out[label] = LoopRecord(
                time=_readonly(np.arange(arrays["u"].shape[0]) / rate),
                u=_readonly(arrays["u"]),
                y_ref=_readonly(arrays["y_ref"]),
                cold_plate_acc=_readonly(arrays["cold_plate_acc"]),
                poi_acc=_readonly(arrays["poi_acc"]),
                saturated=np.asarray(g.attrs["saturated"], dtype=np.int64),
                saturation_limits=_readonly(np.asarray(g.attrs["saturation_limits"])),
                disturbance=dist,
                controller=ctrl,
                sample_rate=rate,
                seed=json.loads(g.attrs["seed"]),
                divergence=str(g.attrs.get("divergence", "")) or None,
                ref_names=_strs(g["y_ref"].attrs["names"]),
                ref_units=_strs(g["y_ref"].attrs["units"]),
                truth_names=_strs(g["poi_acc"].attrs["names"]),
                truth_units=_strs(g["poi_acc"].attrs["units"]),
            )
        return out


def save_controller(path: str | os.PathLike, controller: control.StateSpace) -> Path:
    """Write a controller to ``.npz``: arrays ``A, B, C, D``, ``dt``, ``inputs``, ``outputs``,
    ``name`` (atomically). :func:`load_controller` reads it back; ``cvip-sim closed-loop
    --controller FILE`` runs it."""
    if not isinstance(controller, control.StateSpace):
        raise TypeError(
            f"controller must be a control.StateSpace, got {type(controller).__name__}"
        )
    target = Path(path)
    if target.suffix != ".npz":
        raise ValueError(f"controller file must end in .npz, got {target.name!r}")
    with atomic_target(target, suffix=".npz") as tmp:
        np.savez(
            tmp,
            A=np.asarray(controller.A, dtype=float),
            B=np.asarray(controller.B, dtype=float),
            C=np.asarray(controller.C, dtype=float),
            D=np.asarray(controller.D, dtype=float),
            dt=np.float64(controller.dt),
            inputs=np.array(controller.input_labels, dtype=str),
            outputs=np.array(controller.output_labels, dtype=str),
            name=np.array(controller.name or "controller"),
        )
    return target


def load_controller(path: str | os.PathLike) -> control.StateSpace:
    """Read a controller written by :func:`save_controller` (or by hand, same keys).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Missing keys or matrices of inconsistent shapes.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no controller file at {path}")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable .npz controller file ({exc})") from exc
    with data:
        missing = [k for k in ("A", "B", "C", "D", "dt", "inputs", "outputs") if k not in data]
        if missing:
            raise ValueError(f"{path}: controller file lacks {missing}")
        a, b, c, d = (np.atleast_2d(np.asarray(data[k], dtype=float)) for k in "ABCD")
        ins = [str(x) for x in data["inputs"]]
        outs = [str(x) for x in data["outputs"]]
        name = str(data["name"]) if "name" in data else path.stem
        dt = float(data["dt"])
    n = a.shape[0] if a.size else 0
    a = a.reshape(n, n)
    b = b.reshape(n, len(ins))
    c = c.reshape(len(outs), n)
    if d.shape != (len(outs), len(ins)):
        raise ValueError(f"{path}: D has shape {d.shape}, expected {(len(outs), len(ins))}")
    return control.ss(a, b, c, d, dt, inputs=ins, outputs=outs, name=name)


# ------------------------------------------------------------------ minimal IFF baseline
def leaky_iff(gain: float, *, leak_hz: float = 1.6, dt: float = 1e-3) -> control.StateSpace:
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

    Returns
    -------
    control.StateSpace
        Inputs ``piezo_1..3``, outputs ``pz_1..3``, 3 states.

    Notes
    -----
    Exact discretisation of ``x' = -beta x + y`` with ``y`` held:
    ``x_{k+1} = a x_k + b y_k``, ``a = e^{-beta dt}``, ``b = (1 - a) / beta``, and the
    output ``u_k = gain x_{k+1} = gain (a x_k + b y_k)`` uses the current sample (no extra
    delay in the loop). Preumont, *Vibration Control of Active Structures*, 3rd ed., 2011,
    7.2.
    """
    if not np.isfinite(gain):
        raise ValueError(f"gain must be finite, got {gain!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt!r}")
    if not (np.isfinite(leak_hz) and 0 < leak_hz < 0.5 / dt):
        raise ValueError(f"leak_hz must be in (0, Nyquist), got {leak_hz!r}")
    beta = 2 * np.pi * leak_hz
    a = np.exp(-beta * dt)
    b = (1 - a) / beta
    eye = np.eye(len(SENSOR_NAMES))
    return control.ss(
        a * eye,
        b * eye,
        gain * a * eye,
        gain * b * eye,
        dt,
        inputs=list(SENSOR_NAMES),
        outputs=list(ACTUATOR_NAMES),
        name="iff",
    )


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


def tune_leaky_iff(
    linear_plant: control.StateSpace,
    *,
    modes_hz: Sequence[float] = (16.0, 29.7),
    leak_hz: float = 5.0,
    gain_range: tuple[float, float] = (1e2, 1e7),
    n_gains: int = 41,
    gain_margin: float = 1.5,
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
    at 30 Hz (a_x, a_y).
    """
    from cvip_sim.control.metrics import feedback_interconnection, pole_frequency_damping
    from cvip_sim.control.statespace import select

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
    ol = np.linalg.eigvals(np.asarray(loop.A, dtype=float))
    f_ol, _ = pole_frequency_damping(ol, dt)
    up = np.flatnonzero(ol.imag > 0)
    starts = []
    for f0 in modes_hz:
        k = up[np.argmin(np.abs(f_ol[up] - f0))]
        starts.append(ol[k])
    starts = np.array(starts)
    f_start, zeta_start = pole_frequency_damping(starts, dt)

    def poles_at(g: float) -> np.ndarray:
        k_ss = leaky_iff(g, leak_hz=leak_hz, dt=dt)
        return np.linalg.eigvals(np.asarray(feedback_interconnection(loop, k_ss).A))

    def follow(poles: np.ndarray, prev: np.ndarray) -> np.ndarray:
        return np.array([poles[np.argmin(np.abs(poles - p))] for p in prev])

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
            cur = follow(poles, cur)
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
            candidates.append((allowed, follow(poles_at(sign * allowed), prev)))
        for g, cur in candidates:
            freqs, zetas = pole_frequency_damping(cur, dt)
            score = float(np.min(zetas))
            if score > np.min(zeta_start) and (best is None or score > best[0]):
                best = (score, sign * g, zetas, freqs, limit, limit_hz)
    if best is None:
        raise ValueError(
            f"no IFF gain in gain_range adds damping to the passive modes within a gain "
            f"margin of {gain_margin:g}"
        )
    _, g, zetas, freqs, limit, limit_hz = best
    return IffTuning(
        controller=leaky_iff(g, leak_hz=leak_hz, dt=dt),
        gain=float(g),
        modes_hz=f_start,
        open_loop_damping=zeta_start,
        damping=zetas,
        closed_loop_hz=freqs,
        stability_limit=limit,
        limit_hz=limit_hz,
        gain_margin=float(gain_margin),
    )


# ------------------------------------------------------------------------------ report
#: Bands (Hz) around the passive modes: the piston near 16 Hz, the tilt/sway pairs near 30 Hz.
PASSIVE_BANDS: tuple[tuple[float, float], ...] = ((5.0, 22.0), (22.0, 45.0))


@dataclass(frozen=True)
class LoopReport:
    """The figures of one closed-loop run against its open-loop reference.

    Attributes
    ----------
    name : str
        Controller label.
    truth_names : tuple of str
        Column order of the 6-DOF arrays (``alpha_x .. a_z``).
    poi_rms_open, poi_rms_closed, poi_reduction_db : ndarray, shape (6,)
        POI acceleration RMS (mean removed, after ``transient``) and ``20 log10(open /
        closed)``.
    weighted_rms_open, weighted_rms_closed, weighted_reduction_db : float
        RMS (root of the summed mean squares) of ``e = J a_poi`` over the objective
        components, and its reduction.
    psd_freqs : ndarray
        Hz.
    poi_psd_open, poi_psd_closed : ndarray, shape (F, 6)
        POI acceleration PSDs.
    transmissibility_open, transmissibility_closed : metrics.Transmissibility
        H1 from the 6-DOF pedestal bottom to the 6-DOF POI (at most three directions:
        the voice coils are the only independent sources).
    exact_open, exact_closed : metrics.Transmissibility or None
        The same quantity from the linear model on a fine grid
        (:func:`cvip_sim.control.metrics.transmissibility_exact`, with each record's own input
        scaling, so it is what the H1 estimate converges to); None without a linear
        model.
    actuator : metrics.ActuatorUsage
        Piezo command RMS, peak, saturation (against the clipping bounds).
    stability : metrics.Stability or None
        From the loop's eigenvalues on the linear model (None without one).
    modes_open, modes_closed : list of metrics.ModeEstimate
        Dominant pole per passive band on the voice-coil -> POI path (empty without a
        linear model).
    objective : tuple of str
        The POI components weighted by ``J``.
    transient : float
        Seconds dropped from the start of both records.
    """

    name: str
    truth_names: tuple[str, ...]
    poi_rms_open: np.ndarray
    poi_rms_closed: np.ndarray
    poi_reduction_db: np.ndarray
    weighted_rms_open: float
    weighted_rms_closed: float
    weighted_reduction_db: float
    psd_freqs: np.ndarray
    poi_psd_open: np.ndarray
    poi_psd_closed: np.ndarray
    transmissibility_open: object
    transmissibility_closed: object
    actuator: object
    stability: object
    modes_open: list
    modes_closed: list
    objective: tuple[str, ...]
    transient: float
    exact_open: object = None
    exact_closed: object = None

    def transmissibility_peak_db(
        self, component: str, band: tuple[float, float], *, exact: bool = False
    ) -> tuple[float, float]:
        """Peak ``|T|`` (dB) of the diagonal entry ``component -> component`` in ``band``,
        open loop then closed loop; ``exact=True`` from the linear model's
        :attr:`exact_open` / :attr:`exact_closed` instead of the H1 estimate.

        Raises
        ------
        KeyError
            Unknown component.
        ValueError
            ``exact=True`` on a report made without a linear model.
        """
        from cvip_sim.control.metrics import band_peak_db

        if component not in self.truth_names:
            raise KeyError(f"component must be one of {self.truth_names}, got {component!r}")
        i = self.truth_names.index(component)
        if exact:
            if self.exact_open is None:
                raise ValueError("this report has no exact transmissibility (no linear model)")
            t_o, t_c = self.exact_open, self.exact_closed
        else:
            t_o, t_c = self.transmissibility_open, self.transmissibility_closed
        return (
            band_peak_db(t_o.freqs, t_o.h[:, i, i], band)[0],
            band_peak_db(t_c.freqs, t_c.h[:, i, i], band)[0],
        )

    def format(self) -> str:
        """A plain-text table of the figures."""
        lines = [f"controller: {self.name}  (first {self.transient:g} s dropped)"]
        if self.stability is not None:
            st = self.stability
            verdict = "stable" if st.stable else f"UNSTABLE ({st.unstable_poles} poles)"
            lines.append(
                f"linear-model loop: {verdict}, spectral radius {st.spectral_radius:.6f} "
                f"(pole at {st.worst_frequency_hz:.1f} Hz, zeta {st.worst_damping:.2e})"
            )
        lines.append(f"{'POI':>10} {'open rms':>12} {'closed rms':>12} {'reduction':>10}")
        units = dict(zip(TRUTH_COMPONENTS, TRUTH_UNITS, strict=True))
        for i, nm in enumerate(self.truth_names):
            lines.append(
                f"{nm:>10} {self.poi_rms_open[i]:12.4e} {self.poi_rms_closed[i]:12.4e} "
                f"{self.poi_reduction_db[i]:8.2f} dB  [{units.get(nm, '')}]"
            )
        lines.append(
            f"weighted J a_poi ({', '.join(self.objective)}): open {self.weighted_rms_open:.4e}, "
            f"closed {self.weighted_rms_closed:.4e}, reduction {self.weighted_reduction_db:.2f} dB"
        )
        for comp, band in (
            ("a_z", (5.0, 22.0)),
            ("alpha_x", (22.0, 45.0)),
            ("alpha_y", (22.0, 45.0)),
        ):
            o, c = self.transmissibility_peak_db(comp, band)
            text = (
                f"transmissibility {comp}->{comp} peak {band[0]:g}-{band[1]:g} Hz: "
                f"open {o:.1f} dB, closed {c:.1f} dB ({o - c:+.1f} dB)"
            )
            if self.exact_open is not None:
                eo, ec = self.transmissibility_peak_db(comp, band, exact=True)
                text += f"; linear model {eo:.1f} -> {ec:.1f} dB ({eo - ec:+.1f} dB)"
            lines.append(text)
        for mo, mc in zip(self.modes_open, self.modes_closed, strict=True):
            lines.append(
                f"passive band {mo.band[0]:g}-{mo.band[1]:g} Hz: open {mo.frequency_hz:.2f} Hz "
                f"zeta {mo.damping:.4f} -> closed {mc.frequency_hz:.2f} Hz zeta {mc.damping:.4f}"
            )
        a = self.actuator
        lines.append(
            "piezo commands rms [V]: "
            + ", ".join(f"{x:.3g}" for x in a.rms)
            + "; peak [V]: "
            + ", ".join(f"{x:.3g}" for x in a.peak)
            + "; saturated: "
            + ", ".join(f"{100 * x:.2f} %" for x in a.saturated_fraction)
        )
        return "\n".join(lines)


def evaluate(
    closed: LoopRecord,
    open_loop: LoopRecord,
    *,
    weighting: control.StateSpace | None = None,
    linear_plant: control.StateSpace | None = None,
    objective: Sequence[str] = ("a_x", "a_y", "a_z"),
    transient: float = 0.5,
    nperseg: int = 1024,
    passive_bands: Sequence[tuple[float, float]] = PASSIVE_BANDS,
    exact_step_hz: float = 0.01,
) -> LoopReport:
    """Compute the figures of a closed-loop run against the open loop (same disturbance).

    Parameters
    ----------
    closed, open_loop : LoopRecord
        From :func:`run_closed_loop` and :func:`run_open_loop` with the same disturbance.
    weighting : control.StateSpace, optional
        ``J`` with ``len(objective)`` inputs at the control rate; default the identity
        (plain RMS).
    linear_plant : control.StateSpace, optional
        Linear model with inputs ``vc_1..3, pz_1..3`` and outputs including ``piezo_1..3``
        and ``poi_<component>`` (:func:`cvip_sim.sim.linearize.linearize`): gives the stability
        verdict and the passive-mode damping. Skipped if None.
    objective : sequence of str
        POI components that ``J`` weights (default the linear ones, m/s^2; the angular
        ones are in other units).
    transient : float
        Seconds dropped at the start (the charge-amplifier high-pass and the controller
        settle).
    nperseg : int
        Welch segment length of the PSDs and the transmissibility. The H1 estimate
        resolves a passive peak only if the segment is long against the mode's
        half-power band ``2 zeta f`` (0.32 Hz for the piston mode at 16 Hz, zeta 0.01):
        1024 samples at 1 kHz (Hann, 1.5 Hz noise bandwidth) lose most of the peak;
        8192 or more are needed, and records of several such segments.
    passive_bands : sequence of (low, high)
        Bands of the passive modes, Hz.
    exact_step_hz : float
        Grid step of the exact transmissibility over the span of ``passive_bands``
        (with ``linear_plant``); 0.01 Hz is 1/30 of the piston's half-power band.

    Raises
    ------
    ValueError
        Records of different length, rate or disturbance; a run without a controller
        passed as ``closed``; too little data after ``transient``.
    """
    from cvip_sim.control import metrics

    if closed.controller is None:
        raise ValueError("closed has no controller: pass the open-loop run as open_loop")
    if closed.divergence is not None:
        raise ValueError(f"closed did not complete: {closed.divergence}")
    if closed.n_samples != open_loop.n_samples or closed.sample_rate != open_loop.sample_rate:
        raise ValueError(
            f"closed ({closed.n_samples} samples at {closed.sample_rate} Hz) and open_loop "
            f"({open_loop.n_samples} at {open_loop.sample_rate} Hz) differ"
        )
    if not np.array_equal(closed.disturbance.vc, open_loop.disturbance.vc):
        raise ValueError("closed and open_loop were driven by different disturbance realisations")
    fs = closed.sample_rate
    k0 = round(transient * fs)
    if not (0 <= k0 < closed.n_samples - 16):
        raise ValueError(f"transient {transient} s leaves too few of {closed.n_samples} samples")
    for comp in objective:
        if comp not in closed.truth_names:
            raise KeyError(f"objective component {comp!r} not in {closed.truth_names}")
    obj_idx = [closed.truth_names.index(c) for c in objective]
    poi_o, poi_c = open_loop.poi_acc[k0:], closed.poi_acc[k0:]
    rms_o, rms_c = metrics.rms(poi_o), metrics.rms(poi_c)
    if weighting is None:
        weighting = control.ss([], [], [], np.eye(len(obj_idx)), 1.0 / fs)

    def weighted(poi_full: np.ndarray) -> float:
        z = poi_full[:, obj_idx] - poi_full[:, obj_idx].mean(axis=0)
        e = metrics.weighted_signal(weighting, z, fs)[k0:]
        return float(np.sqrt(np.sum(np.mean(e**2, axis=0))))

    w_o, w_c = weighted(open_loop.poi_acc), weighted(closed.poi_acc)
    f, p_o = metrics.psd(poi_o, fs, nperseg=nperseg)
    _, p_c = metrics.psd(poi_c, fs, nperseg=nperseg)
    nper = int(min(nperseg, poi_o.shape[0] // 2))
    n_src = len(VOICE_COIL_NAMES)
    t_o = metrics.transmissibility_h1(
        open_loop.cold_plate_acc[k0:], poi_o, fs, nperseg=nper, max_rank=n_src
    )
    t_c = metrics.transmissibility_h1(
        closed.cold_plate_acc[k0:], poi_c, fs, nperseg=nper, max_rank=n_src
    )
    limits = closed.saturation_limits
    usage = metrics.actuator_usage(closed.piezo_commands[k0:], limits[:, 0], limits[:, 1])
    stab, modes_o, modes_c, exact_o, exact_c = None, [], [], None, None
    if linear_plant is not None:
        k_ss = closed.controller.to_statespace()
        loop = metrics.feedback_interconnection(linear_plant, k_ss)
        stab = metrics.stability(np.linalg.eigvals(np.asarray(loop.A)), float(loop.dt))
        poi_names = [
            f"poi_{c}" for c in closed.truth_names if f"poi_{c}" in linear_plant.output_labels
        ]
        modes_o = metrics.dominant_modes(
            linear_plant, passive_bands, inputs=list(VOICE_COIL_NAMES), outputs=poi_names
        )
        modes_c = metrics.dominant_modes(
            loop, passive_bands, inputs=list(VOICE_COIL_NAMES), outputs=poi_names
        )
        exact_o, exact_c = _exact_transmissibilities(
            linear_plant, loop, open_loop, closed, k0, passive_bands, exact_step_hz
        )
    return LoopReport(
        name=closed.controller.name,
        truth_names=closed.truth_names,
        poi_rms_open=rms_o,
        poi_rms_closed=rms_c,
        poi_reduction_db=metrics.reduction_db(rms_o, rms_c),
        weighted_rms_open=w_o,
        weighted_rms_closed=w_c,
        weighted_reduction_db=float(20 * np.log10(w_o / w_c)),
        psd_freqs=f,
        poi_psd_open=p_o,
        poi_psd_closed=p_c,
        transmissibility_open=t_o,
        transmissibility_closed=t_c,
        actuator=usage,
        stability=stab,
        modes_open=modes_o,
        modes_closed=modes_c,
        objective=tuple(objective),
        transient=float(transient),
        exact_open=exact_o,
        exact_closed=exact_c,
    )


def _exact_transmissibilities(
    linear_plant: control.StateSpace,
    loop: control.StateSpace,
    open_loop: LoopRecord,
    closed: LoopRecord,
    k0: int,
    bands: Sequence[tuple[float, float]],
    step_hz: float,
):
    """The exact pedestal-bottom -> POI transmissibility of open and closed loop on a grid
    over ``bands``, each with its record's input scaling; None if the model lacks a port."""
    from cvip_sim.control import metrics

    if not (np.isfinite(step_hz) and step_hz > 0):
        raise ValueError(f"exact_step_hz must be > 0 Hz, got {step_hz!r}")
    x_names = [f"cold_plate_{c}" for c in closed.truth_names]
    y_names = [f"poi_{c}" for c in closed.truth_names]
    outs = set(linear_plant.output_labels)
    if not all(nm in outs for nm in x_names + y_names):
        return None, None
    lo = min(b[0] for b in bands)
    hi = min(max(b[1] for b in bands), 0.5 * closed.sample_rate)
    freqs = np.arange(lo, hi + 0.5 * step_hz, step_hz)
    freqs = freqs[freqs <= hi]
    out = []
    for sys_, rec in ((linear_plant, open_loop), (loop, closed)):
        x = rec.cold_plate_acc[k0:]
        scale = np.sqrt(np.mean((x - x.mean(axis=0)) ** 2, axis=0))
        out.append(
            metrics.transmissibility_exact(
                sys_,
                freqs,
                inputs=list(VOICE_COIL_NAMES),
                x_outputs=x_names,
                y_outputs=y_names,
                x_scale=np.where(scale > 0, scale, 1.0),
            )
        )
    return out[0], out[1]
