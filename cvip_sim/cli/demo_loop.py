"""The closed-loop stage of ``cvip-sim demo``: IFF and Wiener against cold-plate vibration.

The recipes are those of ``cvip-sim closed-loop`` (:mod:`cvip_sim.control.design`),
run once for both controllers on one disturbance realisation:

1. the plant (tightened table, no roving sensor) and its linearisation with the signal
   chain (:func:`cvip_sim.sim.linearize.linearize`);
2. the cold-plate noise model ``G_n`` identified from the reference process (thesis 2-1,
   :func:`~cvip_sim.control.disturbances.coldplate_noise_model`) and the shaker
   feedforward ``C_vc`` (Eq. 3-2) so the table replicates it; the voice coils get ``C_vc s``;
3. the passive run, then IFF (:func:`cvip_sim.control.iff.tune_leaky_iff`) and the nominal
   Wiener/IMC controller (Eqs. 3-3 .. 3-9, designed with the plant's piezo-sensor noise,
   :func:`~cvip_sim.control.design.sensor_noise_model`, on a balanced truncation of
   the generalised plant) in closed loop, each scored by
   :func:`cvip_sim.control.evaluation.evaluate` against the passive run: the reduction of the
   weighted POI acceleration ``e = J a_poi`` and of each POI component, in dB.

The controllers are designed on the linearised true plant, not on the demo's identified
model: the demo's campaign excites the voice coils only, so its model has no piezo inputs.

A controller fails the demo (:attr:`DemoLoop.failures`, :func:`verdict`) if its design
cannot be done (:data:`DESIGN_ERRORS`), its loop diverges on the MuJoCo plant, is
unstable on the linearised plant, or does not reduce the weighted payload acceleration
below the passive platform's; if ``C_vc`` cannot be designed, no controller runs.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cvip_sim.control import closed_loop as cl
from cvip_sim.control import evaluation
from cvip_sim.control.design import (
    CONTROLLER_LABELS,
    OBJECTIVE,
    design_controller,
    linear_outputs,
    sensor_noise_model,
)
from cvip_sim.control.disturbances import COLD_PLATE_OUTPUTS, coldplate_noise_model
from cvip_sim.control.feedforward import shaker_feedforward
from cvip_sim.control.runs_file import save_runs
from cvip_sim.control.weighting import band_weighting
from cvip_sim.sim.errors import PlantDivergedError

if TYPE_CHECKING:
    import control

    from cvip_sim.control.metrics.transmissibility import Transmissibility

__all__ = ["DemoLoop", "run", "verdict", "wideband_transmissibility"]


#: Errors of a synthesis that cannot be done (no stabilising Riccati solution, an unstable
#: factor, a singular problem): the design failed, which the demo reports and goes on.
#: Other exceptions (TypeError, KeyError, ...) are bugs and propagate.
DESIGN_ERRORS: tuple[type[Exception], ...] = (ValueError, np.linalg.LinAlgError)

#: Name of the disturbance design in :attr:`DemoLoop.failures`.
DISTURBANCE = "shaker feedforward C_vc"

#: Grid step of the exact transmissibility of :func:`cvip_sim.control.evaluation.evaluate` over
#: the passive bands: 0.05 Hz is a sixth of the piston mode's 0.32 Hz half-power band and a
#: fifth of the frequencies (and of the time) of evaluate's default 0.01 Hz.
EXACT_STEP_HZ = 0.05

#: Transmissibility paths shown: pedestal bottom -> POI, same component.
PATHS: tuple[str, ...] = ("a_z", "alpha_x", "alpha_y")

#: Log-spaced frequencies (1 Hz to 0.49 of the sample rate) of the linear model's exact
#: transmissibility outside the passive bands, so the figures show it over the whole band;
#: inside them the 0.05 Hz grid of :data:`EXACT_STEP_HZ` resolves the peaks.
WIDEBAND_POINTS = 150


@dataclass(frozen=True)
class DemoLoop:
    """The closed-loop runs of the demo and their figures.

    Attributes
    ----------
    runs : dict of str to LoopRecord
        ``"open_loop"`` and one per controller label.
    reports : dict of str to LoopReport
        Per controller label, against the open loop.
    transient : float
        Seconds dropped from the figures.
    wideband : dict of str to (Transmissibility, Transmissibility)
        Per controller label, the exact open- and closed-loop transmissibility of the
        linear model on the :data:`WIDEBAND_POINTS` log grid outside the passive bands
        (:func:`wideband_transmissibility`); empty if not computed.
    failures : dict of str to str
        Controllers that failed, with the reason: the design could not be done, the loop
        diverged on the plant, is unstable on the linear model, or made the payload worse
        (:func:`verdict`); :data:`DISTURBANCE` if ``C_vc`` could not be designed (then
        every controller is listed as not run and :attr:`runs` is empty).
    timings : dict of str to float
        Wall seconds of each part, in the order run: ``linearisation``, ``C_vc design``
        (the cold-plate model and the shaker feedforward), ``open-loop run``, then per
        controller ``<label> design``, ``<label> run`` (on the MuJoCo plant) and
        ``<label> evaluation`` (:func:`cvip_sim.control.evaluation.evaluate`; absent if the run
        diverged).
    """

    runs: dict
    reports: dict
    transient: float
    failures: dict
    timings: dict = field(default_factory=dict)
    wideband: dict = field(default_factory=dict)

    @property
    def reductions_db(self) -> dict[str, dict[str, float]]:
        """Per controller: ``"weighted"`` (``J a_poi``) and each POI component, dB."""
        out = {}
        for label, rep in self.reports.items():
            d = {"weighted": float(rep.weighted_reduction_db)}
            d.update(
                {n: float(v) for n, v in zip(rep.truth_names, rep.poi_reduction_db, strict=True)}
            )
            out[label] = d
        return out

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the runs with :func:`cvip_sim.control.runs_file.save_runs` (atomic)."""
        return save_runs(path, {k.lower(): v for k, v in self.runs.items()})

    def log(self, recorder, t0: float = 0.0, motion: int | None = None) -> None:
        """Log the runs from ``t0`` on: piezo commands per controller, POI per run, and
        the pedestal -> POI transmissibilities open against closed loop; with ``motion``
        (a decimation) also each run's animated motion, actuator commands and split POI
        truth, one run after another (:func:`cvip_sim.viz.rerun_runs.log_loop_runs`)."""
        if motion is not None and self.runs:
            from cvip_sim.viz.rerun_runs import log_loop_runs

            log_loop_runs(recorder, self.runs, t0=t0, decimation=motion)
        for label, rec in self.runs.items():
            t = t0 + rec.time
            key = label.lower()
            rec_names = tuple(rec.truth_names)
            recorder.log_series(
                "ground_truth", t, rec.poi_acc, rec_names, rec.truth_units, label=f"poi_{key}"
            )
            if rec.controller is not None:
                recorder.log_series(
                    "controller",
                    t,
                    rec.piezo_commands,
                    rec.input_names[3:],
                    rec.input_units[3:],
                    label=key,
                )
        if self.reports:
            # One call for every controller: the recorder keeps one entity per loop kind,
            # whose channel names are fixed by the first block logged to it.
            f, ol, clo, names = self._paths(*self.reports.values())
            labels = [f"{n} ({label})" for label in self.reports for n in names]
            recorder.log_transmissibility(f, np.hstack(ol), np.hstack(clo), labels)

    def plots(self, out_dir: str | os.PathLike[str]) -> list[Path]:
        """Per controller ``transmissibility_<controller>.png``, the H1 estimates of the
        MuJoCo runs, and ``transmissibility_<controller>_model.png``, the exact ones of the
        linearised loops (if the reports have them).

        The 1024-sample H1 estimate smears the passive peaks (half-power bands of about
        0.3 Hz against its 1.5 Hz resolution) and is noise where the controller feeds
        sensor noise to the payload: it is drawn only where its coherence is at least
        :data:`cvip_sim.viz.frequency_figures.MIN_COHERENCE`, with the coherence in a
        panel below and the linear model's exact curves overlaid. The exact figure covers
        the passive bands on their fine grid and, with :attr:`wideband`, the whole band.
        """
        from cvip_sim.viz.frequency_figures import plot_transmissibility
        from cvip_sim.viz.plots import save

        if not self.reports:
            return []
        written = []
        f, ols, clos, names, cos, ccs = self._paths(*self.reports.values(), coherence=True)
        for label, ol, clo, co, cc in zip(self.reports, ols, clos, cos, ccs, strict=True):
            fig = plot_transmissibility(
                f,
                ol,
                clo,
                names,
                coherence_open=co,
                coherence_closed=cc,
                model=self._model_paths(label),
                title=f"Pedestal -> POI transmissibility, {label}, simulated (H1)",
            )
            written.append(save(fig, Path(out_dir) / f"transmissibility_{label.lower()}.png"))
        if all(getattr(r, "exact_open", None) is not None for r in self.reports.values()):
            for label in self.reports:
                fm, ol, clo = self._model_paths(label)
                fig = plot_transmissibility(
                    fm,
                    ol,
                    clo,
                    names,
                    title=f"Pedestal -> POI transmissibility, {label}, linear model (exact)",
                )
                name = f"transmissibility_{label.lower()}_model.png"
                written.append(save(fig, Path(out_dir) / name))
        return written

    def _model_paths(self, label: str):
        """``(freqs, open, closed)`` of the linear model on :data:`PATHS` for ``label``:
        the passive-band grid of the report merged with :attr:`wideband`; None without
        exact transmissibilities."""
        rep = self.reports[label]
        parts = []
        if getattr(rep, "exact_open", None) is not None:
            parts.append((rep.exact_open, rep.exact_closed))
        if label in self.wideband:
            parts.append(self.wideband[label])
        if not parts:
            return None
        idx = [rep.truth_names.index(c) for c in PATHS]
        f = np.concatenate([t_o.freqs for t_o, _ in parts])
        ol = np.concatenate([t_o.h[:, idx, idx] for t_o, _ in parts])
        clo = np.concatenate([t_c.h[:, idx, idx] for _, t_c in parts])
        order = np.argsort(f, kind="stable")
        ok = np.all(np.abs(ol[order]) > 0, axis=1) & np.all(np.abs(clo[order]) > 0, axis=1)
        sel = order[ok & (f[order] > 0)]
        return f[sel], ol[sel], clo[sel]

    @staticmethod
    def _paths(*reports, exact: bool = False, coherence: bool = False):
        """Diagonal pedestal -> POI transmissibilities of :data:`PATHS` per report (the H1
        estimates, or the exact ones of the linear model), on the frequency bins where
        every one is nonzero (they are shown in dB); with ``coherence`` also the
        coherences of the POI components (None for a report without them)."""
        ols, clos, cos, ccs = [], [], [], []
        for rep in reports:
            if exact:
                t_o, t_c = rep.exact_open, rep.exact_closed
            else:
                t_o, t_c = rep.transmissibility_open, rep.transmissibility_closed
            idx = [rep.truth_names.index(c) for c in PATHS]
            ols.append(np.stack([t_o.h[:, i, i] for i in idx], axis=1))
            clos.append(np.stack([t_c.h[:, i, i] for i in idx], axis=1))
            for t, out in ((t_o, cos), (t_c, ccs)):
                c = getattr(t, "coherence", None)
                out.append(None if c is None else np.asarray(c)[:, idx])
        first = reports[0]
        freqs = (first.exact_open if exact else first.transmissibility_open).freqs
        # The H1 estimate is exactly zero where the excitation has no power (and at 0 Hz
        # after the mean is removed): those bins are left out rather than clipped.
        ok = freqs > 0
        for h in (*ols, *clos):
            ok &= np.all(np.abs(h) > 0, axis=1)
        names = [f"pedestal {c} -> POI {c}" for c in PATHS]
        out = freqs[ok], [h[ok] for h in ols], [h[ok] for h in clos], names
        if not coherence:
            return out
        # a report with only one of the two coherences is drawn without either
        both = [(o, c) if o is not None and c is not None else (None, None)
                for o, c in zip(cos, ccs, strict=True)]  # fmt: skip
        return (
            *out,
            [None if o is None else o[ok] for o, _ in both],
            [None if c is None else c[ok] for _, c in both],
        )


def run(
    duration: float,
    *,
    controllers: tuple[str, ...] = tuple(CONTROLLER_LABELS),
    seed: int = 0,
    say: Callable[[str], None] = print,
    transient: float = 0.5,
) -> DemoLoop:
    """Design IFF and Wiener, run them and the passive loop ``duration`` s each.

    Parameters
    ----------
    duration : float
        Seconds per run; must exceed ``transient + 1``.
    controllers : tuple of str
        Recipes to run, from :data:`CONTROLLER_LABELS`.
    seed : int
        Seed of the cold-plate recording, the feedforward noise and the sensor noise.
    say : callable
        Receives the progress and result lines.
    transient : float
        Seconds dropped from the figures.

    Returns
    -------
    DemoLoop

    Raises
    ------
    ValueError
        If ``duration <= transient + 1`` or a controller is not in :data:`CONTROLLER_LABELS`.

    Notes
    -----
    A controller whose loop diverges on the MuJoCo plant (runaway motion or a command the
    piezo range refuses, :class:`cvip_sim.sim.errors.PlantDivergedError`; a non-finite command,
    ``ValueError`` from the plant) is a result, not a crash of the demo: it is listed in
    :attr:`DemoLoop.failures` with the error, and the other controllers still run. A run
    that completes but fails :func:`verdict` is kept (report, figures, recording) and
    listed there too.
    """
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant

    unknown = [c for c in controllers if c not in CONTROLLER_LABELS]
    if unknown or not controllers:
        raise ValueError(f"controllers must be a non-empty subset of {tuple(CONTROLLER_LABELS)}")
    if not (np.isfinite(duration) and duration > transient + 1.0):
        raise ValueError(f"duration must exceed transient + 1 s, got {duration} and {transient}")
    start = time.perf_counter()
    timings: dict[str, float] = {}
    mark = [start]

    def lap(part: str) -> float:
        now = time.perf_counter()
        timings[part] = now - mark[0]
        mark[0] = now
        return now

    def step(msg: str, part: str) -> None:
        say(f"      {msg} ({lap(part) - start:.1f} s)")

    plant = Plant(table="tightened")
    rate = plant.control_rate
    lin = linearize(plant, outputs=linear_outputs())
    step(f"linearised plant: {lin.nstates} states", "linearisation")
    try:
        g_n = coldplate_noise_model(seed=seed, sample_rate=rate)
        c_vc = shaker_feedforward(
            lin, g_n, u=list(cl.VOICE_COIL_NAMES), y=list(COLD_PLATE_OUTPUTS)
        )
    except DESIGN_ERRORS as exc:
        # Without C_vc there is no disturbance to run against: no controller can run.
        failures = {DISTURBANCE: f"design failed: {exc}"}
        failures.update({CONTROLLER_LABELS[k]: f"not run: no {DISTURBANCE}" for k in controllers})
        step(f"{DISTURBANCE}: FAILED: {failures[DISTURBANCE]}", "C_vc design")
        return DemoLoop(
            runs={}, reports={}, transient=transient, failures=failures, timings=timings
        )
    step(f"cold-plate model G_n ({g_n.nstates} states) and shaker feedforward C_vc", "C_vc design")
    dist = cl.feedforward_disturbance(c_vc, duration, sample_rate=rate, seed=seed)
    runs = {"open_loop": cl.run_open_loop(plant, dist, seed=seed + 1)}
    step(f"passive platform run ({duration:g} s)", "open-loop run")
    weighting = band_weighting([f"poi_{c}" for c in OBJECTIVE], 1.0 / rate)
    # The designs see the sensor noise of the plant they run on (its chain's charge
    # amplifier and ADC): without it the Wiener filter saturates and diverges.
    noise = sensor_noise_model(plant)
    reports, failures, wideband = {}, {}, {}
    for kind in controllers:
        label = CONTROLLER_LABELS[kind]
        try:
            k = design_controller(kind, lin, c_vc, noise_model=noise)
        except DESIGN_ERRORS as exc:
            failures[label] = f"design failed: {exc}"
            step(f"{label}: FAILED: {failures[label]}", f"{label} design")
            continue
        step(f"{label} designed ({k.nstates} states)", f"{label} design")
        try:
            runs[label] = cl.run_closed_loop(plant, k, dist, seed=seed + 1)
        except (PlantDivergedError, ValueError) as exc:
            # The disturbance and the controller were checked before the run, so an error
            # inside it is the loop's: runaway motion, a command beyond the piezo range, or
            # a non-finite command (the plant refuses NaN input) from a growing state.
            failures[label] = f"closed loop diverged: {exc}"
            step(f"{label}: FAILED: {failures[label]}", f"{label} run")
            continue
        lap(f"{label} run")
        reports[label] = evaluation.evaluate(
            runs[label],
            runs["open_loop"],
            weighting=weighting,
            linear_plant=lin,
            objective=OBJECTIVE,
            transient=transient,
            exact_step_hz=EXACT_STEP_HZ,
        )
        rep = reports[label]
        if getattr(rep, "exact_open", None) is not None:
            # the passive-band curves extended to the whole band (the figures' model line)
            wideband[label] = wideband_transmissibility(
                lin, runs["open_loop"], runs[label], transient=transient, skip=rep.exact_open
            )
        comps = ", ".join(
            f"{n} {v:+.1f}"
            for n, v in zip(rep.truth_names, rep.poi_reduction_db, strict=True)
            if n in OBJECTIVE
        )
        step(
            f"{label}: weighted POI acceleration reduction {rep.weighted_reduction_db:+.1f} dB "
            f"(POI {comps} dB)",
            f"{label} evaluation",
        )
        problem = verdict(rep)
        if problem:
            # The run is kept (figures, recording), but the demo must not call it a success.
            failures[label] = problem
            say(f"      {label}: FAILED: {problem}")
    return DemoLoop(
        runs=runs,
        reports=reports,
        transient=transient,
        failures=failures,
        timings=timings,
        wideband={k: v for k, v in wideband.items() if v is not None},
    )


def wideband_transmissibility(
    lin: control.StateSpace,
    open_run: cl.LoopRecord,
    closed_run: cl.LoopRecord,
    *,
    transient: float,
    skip: Transmissibility | None = None,
) -> tuple[Transmissibility, Transmissibility] | None:
    """Exact pedestal -> POI transmissibility of the linear open and closed loop over
    the whole band, on :data:`WIDEBAND_POINTS` log-spaced frequencies from 1 Hz to 0.49
    of the sample rate (without those inside ``skip``'s grid, which already has them).

    Parameters
    ----------
    lin : control.StateSpace
        The linearised plant (with the ``cold_plate_*`` and ``poi_*`` outputs).
    open_run, closed_run : LoopRecord
        The loop is closed with ``closed_run.controller.to_statespace()``, as in
        :func:`cvip_sim.control.evaluation.evaluate`; their pedestal-bottom RMS scales
        the minimum-norm solution, as in the H1 estimate of the same records
        (``transmissibility_exact`` of :mod:`cvip_sim.control.metrics.transmissibility`).
    transient : float
        Seconds dropped from the records for that RMS.
    skip : Transmissibility, optional
        A finer grid over the passive bands (``LoopReport.exact_open``).

    Returns
    -------
    (Transmissibility, Transmissibility) or None
        Open and closed loop; None if ``lin`` lacks a port.
    """
    from cvip_sim.control.metrics import loops, transmissibility

    x_names = [f"cold_plate_{c}" for c in closed_run.truth_names]
    y_names = [f"poi_{c}" for c in closed_run.truth_names]
    if not set(x_names + y_names) <= set(lin.output_labels):
        return None
    rate = closed_run.sample_rate
    grid = np.logspace(0.0, np.log10(0.49 * rate), WIDEBAND_POINTS)
    if skip is not None:
        grid = grid[(grid < skip.freqs[0]) | (grid > skip.freqs[-1])]
    k0 = round(transient * rate)
    loop = loops.feedback_interconnection(lin, closed_run.controller.to_statespace())
    out = []
    for sys_, rec in ((lin, open_run), (loop, closed_run)):
        x = rec.cold_plate_acc[k0:]
        scale = np.sqrt(np.mean((x - x.mean(axis=0)) ** 2, axis=0))
        out.append(
            transmissibility.transmissibility_exact(
                sys_,
                grid,
                inputs=list(cl.VOICE_COIL_NAMES),
                x_outputs=x_names,
                y_outputs=y_names,
                x_scale=np.where(scale > 0, scale, 1.0),
            )
        )
    return out[0], out[1]


def verdict(report) -> str:
    """Why a completed closed-loop run is not a working controller, or ``""`` if it is.

    A controller fails the demo if its loop on the linearised plant is unstable (a 6 s
    run may end before a slow divergence shows) or if it does not reduce the weighted
    payload acceleration ``e = J a_poi`` below the passive platform's (a reduction of
    0 dB or less).

    Parameters
    ----------
    report : cvip_sim.control.evaluation.LoopReport

    Returns
    -------
    str
    """
    stab = report.stability
    if stab is not None and not stab.stable:
        return (
            f"the loop on the linearised plant is unstable ({stab.unstable_poles} poles on or "
            f"outside the unit circle, spectral radius {stab.spectral_radius:.6f} at "
            f"{stab.worst_frequency_hz:.1f} Hz)"
        )
    if not report.weighted_reduction_db > 0:
        return (
            f"WORSE than the passive platform: weighted POI acceleration reduction "
            f"{report.weighted_reduction_db:+.1f} dB"
        )
    return ""
