"""The calibration report: the thesis' identification results against the simulator's.

The thesis identified its rig step by step (2-2-9, Steps 1-5, Tables 2-1 .. 2-5) and
then demonstrated sensor roving on the voice-coil experiments of the table top (2-2-10,
Tables 2-6 .. 2-10). :func:`calibrate` runs the same experiments on the simulator
(:func:`cvip_sim.experiments.campaign.run_experiment`, the thesis' 60 s per phase),
preprocesses them as the thesis did (detrend, 3 Hz high-pass, 2-sample delay, the first
two thirds to train, Listing B.27 lines 34-43), identifies them with
:func:`ident.identify_roving` at the thesis' settings
(:mod:`cvip_sim.experiments.thesis_tables`) and compares every validation VAF with the
thesis' value: a :class:`TableComparison` per table, with the mean absolute difference
over the cells the thesis gives. It judges a physics change by one number per table, for
whatever :class:`~cvip_sim.sim.params.PlatformParams` it is given.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import os
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cvip_sim._version import __version__
from cvip_sim.experiments.campaign import run_experiment
from cvip_sim.experiments.excitation import ACTUATOR_COLUMNS, PHASE_KINDS
from cvip_sim.experiments.spec import CampaignSpec
from cvip_sim.experiments.thesis_tables import (
    IdentificationRun,
    ThesisTable,
    select_tables,
)
from cvip_sim.experiments.workers import make_pool, stop_pool
from ident.experiment import RovingExperiment
from ident.preprocess import THESIS_STEPS, preprocess

__all__ = [
    "PREPROCESS_STEPS",
    "WEIGHTINGS",
    "CalibrationCell",
    "CalibrationRecords",
    "CalibrationReport",
    "TableComparison",
    "calibrate",
    "calibration_spec",
    "compare_table",
    "identify_calibration",
    "run_cells",
    "select_tables",
    "simulate_calibration",
    "simulator_row",
    "vaf_cells",
]

#: Output weighting of the identifications (:func:`run_cells`).
WEIGHTINGS: tuple[str, ...] = ("thesis", "rms")

#: The thesis' preprocessing before the split (2-2-9): detrend, 3 Hz high-pass, delay 2.
PREPROCESS_STEPS: tuple = tuple((s.name, dict(s.params)) for s in THESIS_STEPS[:-1])

#: Simulator channel -> thesis row label (:data:`~cvip_sim.experiments.thesis_tables.ROW_LABELS`).
_CHANNEL_ROWS: dict[str, str] = {
    "piezo_1": "Piezo sensor 1",
    "piezo_2": "Piezo sensor 2",
    "piezo_3": "Piezo sensor 3",
    "acc_1_x": "Reference accelerometer x",
    "acc_1_y": "Reference accelerometer y",
    "acc_1_z": "Reference accelerometer z",
    "roving_x": "Roving accelerometer x",
    "roving_y": "Roving accelerometer y",
    "roving_z": "Roving accelerometer z",
}
_ROVING = ("roving_x", "roving_y", "roving_z")


@dataclass(frozen=True)
class CalibrationCell:
    """One cell of a table: the thesis' VAF and the simulator's, in percent.

    ``thesis`` and ``difference`` (``simulator - thesis``) are ``None`` where the thesis
    gives no value.
    """

    table: str
    row: str
    column: str
    thesis: float | None
    simulator: float
    difference: float | None


@dataclass(frozen=True)
class TableComparison:
    """A thesis table next to the simulator's, cell by cell.

    Attributes
    ----------
    table : ThesisTable
    cells : tuple of CalibrationCell
        Row by row in the thesis' order.
    warnings : tuple of str
        Distinct warnings of the identifications (moved poles, unobservable modes).
    seconds : float
        Wall time of the identifications.
    """

    table: ThesisTable
    cells: tuple[CalibrationCell, ...]
    warnings: tuple[str, ...] = ()
    seconds: float = 0.0

    @property
    def compared(self) -> tuple[CalibrationCell, ...]:
        """Cells with a thesis value."""
        return tuple(c for c in self.cells if c.difference is not None)

    @property
    def mean_abs_difference(self) -> float:
        """Mean of ``|simulator - thesis|`` over :attr:`compared`, percentage points."""
        diffs = [abs(c.difference) for c in self.compared]
        return float(np.mean(diffs)) if diffs else float("nan")

    def simulator_values(self) -> np.ndarray:
        """The simulator's VAFs, shape ``(rows, columns)`` in the thesis' layout."""
        t = self.table
        return np.array([c.simulator for c in self.cells]).reshape(len(t.rows), len(t.columns))

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        mad = self.mean_abs_difference
        return {
            "table": self.table.name,
            "caption": self.table.caption,
            "source": self.table.source,
            "notes": self.table.notes,
            "mean_abs_difference": mad if np.isfinite(mad) else None,
            "n_compared": len(self.compared),
            "cells": [dataclasses.asdict(c) for c in self.cells],
            "warnings": list(self.warnings),
            "seconds": self.seconds,
        }


@dataclass(frozen=True)
class CalibrationReport:
    """The result of :func:`calibrate`: one :class:`TableComparison` per table."""

    tables: tuple[TableComparison, ...]
    spec: CampaignSpec
    simulation_seconds: float
    weighting: str = "thesis"
    software_version: str = f"cvip-sim {__version__}"
    # The physics the records were simulated with (a later physics change is judged
    # against the report of an earlier one).
    parameters: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        return {
            "software_version": self.software_version,
            "spec": self.spec.to_dict(),
            "weighting": self.weighting,
            "simulation_seconds": self.simulation_seconds,
            "tables": [t.to_dict() for t in self.tables],
            "parameters": self.parameters,
        }


def calibration_spec(
    tables: Sequence[ThesisTable], *, duration: float = 60.0, seed: int = 0
) -> CampaignSpec:
    """The campaign the tables need: their positions and phases, ``duration`` s each."""
    runs = [r for t in tables for r in t.runs]
    positions = sorted({p for r in runs for p in r.positions})
    phases = [ph for ph in PHASE_KINDS if any(r.phase == ph for r in runs)]
    return CampaignSpec(
        positions=tuple(positions), phases=tuple(phases), duration=duration, seed=seed
    )


def _needed(tables: Sequence[ThesisTable]) -> list[tuple[int, str]]:
    keys = {(p, r.phase) for t in tables for r in t.runs for p in r.positions}
    return sorted(keys, key=lambda k: (list(PHASE_KINDS).index(k[1]), k[0]))


def _simulate(spec, keys, params, workers, progress):
    from tqdm.auto import tqdm

    enabled = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(keys), disable=not enabled, desc="calibrate", unit="exp")
    out = {}
    try:
        if workers == 1 or len(keys) == 1:
            for key in keys:
                out[key] = run_experiment(spec, *key, params).experiment
                bar.update()
            return out
        pool = make_pool(workers)
        try:
            futures = {pool.submit(run_experiment, spec, *key, params): key for key in keys}
            for fut in cf.as_completed(futures):
                out[futures[fut]] = fut.result().experiment
                bar.update()
        except BaseException:
            stop_pool(pool)
            raise
        pool.shutdown(wait=True)
        return out
    finally:
        bar.close()


def _actuated(e: RovingExperiment) -> RovingExperiment:
    # Only the phase's actuators are inputs (Listing B.28: u(:, 4:6)); the others are
    # identically zero and would leave their (B, D) columns undetermined.
    idx = [c for kind in PHASE_KINDS[e.phase] for c in ACTUATOR_COLUMNS[kind]]
    return dataclasses.replace(
        e,
        u=e.u[:, idx],
        input_names=tuple(e.input_names[i] for i in idx),
        input_units=tuple(e.input_units[i] for i in idx),
    )


def _shaped(e: RovingExperiment, outputs: str) -> RovingExperiment:
    """The experiment with the outputs a run identifies (thesis ``l0``, ``lj``)."""
    if outputs == "reference":
        return dataclasses.replace(e, y_rov=e.y_rov[:, :0], rov_names=(), rov_units=())
    if outputs == "all_as_reference":
        return dataclasses.replace(
            e,
            y_ref=np.hstack([e.y_ref, e.y_rov]),
            y_rov=e.y_rov[:, :0],
            ref_names=(*e.ref_names, *_ROVING),
            ref_units=(*e.ref_units, *e.rov_units),
            rov_names=(),
            rov_units=(),
        )
    return dataclasses.replace(e, rov_names=tuple(r.split("_", 1)[1] for r in _ROVING))


def simulator_row(name: str) -> str:
    """The thesis row label of a model output name (``"piezo_1"``, ``"roving x"``).

    Raises
    ------
    KeyError
        On a name that is none of the thesis' rows.
    """
    key = name.replace(" ", "_")
    if key not in _CHANNEL_ROWS:
        raise KeyError(f"model output {name!r} is none of the thesis' rows {list(_CHANNEL_ROWS)}")
    return _CHANNEL_ROWS[key]


def run_cells(
    run: IdentificationRun,
    train: Mapping[int, RovingExperiment],
    valid: Mapping[int, RovingExperiment],
    *,
    weighting: str = "thesis",
) -> tuple[dict[tuple[str, str], float], tuple[str, ...]]:
    """Identify as ``run`` says and return its validation VAFs by (row, column) label.

    Parameters
    ----------
    run : IdentificationRun
    train, valid : mapping of position -> RovingExperiment
        Preprocessed training and validation parts of the run's phase, every channel.
    weighting : {"thesis", "rms"}
        ``"thesis"``: the run's static output weights and no input scaling (Listings
        B.27, B.28); ``"rms"``: every input and output scaled to unit RMS (the default of
        :func:`ident.identify_roving`), which does not depend on the signal levels.

    Returns
    -------
    cells : dict
        ``(thesis row label, column label) -> VAF %``.
    warnings : tuple of str
        Distinct warnings of the identification.
    """
    from ident import identify_roving

    tr = [_shaped(_actuated(train[p]), run.outputs) for p in run.positions]
    va = [_shaped(_actuated(valid[p]), run.outputs) for p in run.positions]
    base = 0 if run.base_position is None else run.positions.index(run.base_position)
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    thesis = weighting == "thesis"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = identify_roving(
            tr,
            order=run.order,
            s=run.s,
            merge=run.merge,
            bd=run.bd,
            weights=np.asarray(run.weights) if thesis else "rms",
            input_weights=None if thesis else "rms",
            base=base,
        )
        vaf = model.vaf(va)
    cells = vaf_cells(vaf, model.output_names(), run.columns)
    return cells, tuple(dict.fromkeys(str(w.message) for w in caught))


def vaf_cells(
    vaf: np.ndarray, output_names: Sequence[str], columns: Sequence[str]
) -> dict[tuple[str, str], float]:
    """A model's VAF array as ``(thesis row label, column label) -> VAF %``.

    Parameters
    ----------
    vaf : ndarray, shape (len(output_names), len(columns))
        As :meth:`ident.RovingModel.vaf` returns it.
    output_names : sequence of str
        The model's output names in row order (:meth:`ident.RovingModel.output_names`),
        each mapped by :func:`simulator_row`.
    columns : sequence of str
        The column labels, in column order.

    Raises
    ------
    ValueError
        If the shape does not match the names.
    """
    vaf = np.asarray(vaf, dtype=float)
    if vaf.shape != (len(output_names), len(columns)):
        raise ValueError(
            f"vaf has shape {vaf.shape}, expected ({len(output_names)}, {len(columns)})"
        )
    rows = [simulator_row(n) for n in output_names]
    return {
        (row, col): float(vaf[i, k]) for i, row in enumerate(rows) for k, col in enumerate(columns)
    }


def compare_table(
    table: ThesisTable,
    simulator: Mapping[tuple[str, str], float],
    *,
    warned: Sequence[str] = (),
    seconds: float = 0.0,
) -> TableComparison:
    """Align the simulator's VAFs with ``table`` by row and column label.

    Parameters
    ----------
    table : ThesisTable
    simulator : mapping
        ``(row label, column label) -> VAF %`` for every cell of ``table``, in any order.
    warned : sequence of str
        Warnings of the identifications, kept with the result.
    seconds : float
        Wall time of the identifications.

    Raises
    ------
    KeyError
        If a cell of ``table`` has no simulator value.
    """
    missing = [(r, c) for r in table.rows for c in table.columns if (r, c) not in simulator]
    if missing:
        raise KeyError(f"Table {table.name}: no simulator value for cells {missing}")
    cells = []
    for r in table.rows:
        for c in table.columns:
            sim = float(simulator[(r, c)])
            ref = table.value(r, c)
            diff = None if ref is None else sim - float(ref)
            cells.append(
                CalibrationCell(table.name, r, c, None if ref is None else float(ref), sim, diff)
            )
    return TableComparison(table, tuple(cells), tuple(warned), float(seconds))


@dataclass(frozen=True)
class CalibrationRecords:
    """The simulated experiments of a calibration (:func:`simulate_calibration`).

    Attributes
    ----------
    spec : CampaignSpec
        The campaign they come from.
    experiments : dict
        ``(position, phase) -> RovingExperiment``, every channel, unprocessed.
    seconds : float
        Wall time of the simulations.
    parameters : dict
        The platform parameters simulated, as plain data.
    """

    spec: CampaignSpec
    experiments: dict[tuple[int, str], RovingExperiment]
    seconds: float
    parameters: dict = dataclasses.field(default_factory=dict)


def simulate_calibration(
    tables: str | Sequence[str] | None = None,
    *,
    duration: float = 60.0,
    seed: int = 0,
    params=None,
    workers: int | None = None,
    progress: bool | None = None,
) -> CalibrationRecords:
    """Simulate the experiments ``tables`` need (:func:`calibration_spec`).

    Parameters are those of :func:`calibrate`.
    """
    chosen = select_tables(tables)
    spec = calibration_spec(chosen, duration=duration, seed=seed)
    workers = _workers(workers)
    n = spec.n_samples
    if not 0 < round(n * 2 / 3) < n:
        raise ValueError(f"duration {duration} s leaves no samples to train and validate")
    from cvip_sim.sim.params import PlatformParams
    from cvip_sim.sim.records import to_plain

    plain = to_plain(PlatformParams() if params is None else params)
    t0 = time.perf_counter()
    records = _simulate(spec, _needed(chosen), params, workers, progress)
    return CalibrationRecords(spec, records, time.perf_counter() - t0, plain)


def _workers(workers: int | None) -> int:
    workers = (os.cpu_count() or 1) if workers is None else workers
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return int(workers)


def _timed_run(run, train, valid, weighting, name):
    t0 = time.perf_counter()
    try:
        cells, warned = run_cells(run, train, valid, weighting=weighting)
    except ValueError as exc:
        raise ValueError(f"Table {name}: {exc}") from exc
    return cells, warned, time.perf_counter() - t0


def _identify_all(jobs, train, valid, weighting, workers):
    """:func:`run_cells` of every ``(table, run)`` job, in job order."""

    def args(job):
        table, run = job
        data = {p: train[run.phase][p] for p in run.positions}
        vdata = {p: valid[run.phase][p] for p in run.positions}
        return run, data, vdata, weighting, table.name

    if workers == 1 or len(jobs) == 1:
        return [_timed_run(*args(job)) for job in jobs]
    # Largest first (experiments x s^2): the long Step 5 runs must not start last.
    order = sorted(range(len(jobs)), key=lambda k: -len(jobs[k][1].positions) * jobs[k][1].s ** 2)
    pool = make_pool(min(workers, len(jobs)))
    try:
        futures = {k: pool.submit(_timed_run, *args(jobs[k])) for k in order}
        results = [futures[k].result() for k in range(len(jobs))]
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)
    return results


def identify_calibration(
    records: CalibrationRecords,
    tables: str | Sequence[str] | None = None,
    *,
    weighting: str = "thesis",
    preprocess_steps: Sequence = PREPROCESS_STEPS,
    workers: int | None = None,
) -> CalibrationReport:
    """Identify ``records`` as every table of ``tables`` says and compare with the thesis.

    Parameters are those of :func:`calibrate`; ``records`` must hold the experiments of
    ``tables`` (a :func:`simulate_calibration` of the same or more tables). The
    identifications run in ``workers`` processes, the largest first.

    Raises
    ------
    KeyError
        If ``records`` lacks an experiment a table needs.
    """
    chosen = select_tables(tables)
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    missing = [k for k in _needed(chosen) if k not in records.experiments]
    if missing:
        raise KeyError(f"records lack the experiments (position, phase) {missing}")
    spec = records.spec
    n_train = round(spec.n_samples * 2 / 3)
    steps = [*preprocess_steps, ("split", {"train_seconds": n_train / spec.sample_rate})]
    train: dict[str, dict[int, RovingExperiment]] = {}
    valid: dict[str, dict[int, RovingExperiment]] = {}
    for phase in spec.phases:
        keys = [k for k in _needed(chosen) if k[1] == phase]
        if not keys:
            continue
        prep = preprocess([records.experiments[k] for k in keys], steps)
        train[phase] = {k[0]: e for k, e in zip(keys, prep.experiments, strict=True)}
        valid[phase] = {k[0]: e for k, e in zip(keys, prep.validation, strict=True)}
    jobs = [(table, run) for table in chosen for run in table.runs]
    results = _identify_all(jobs, train, valid, weighting, _workers(workers))
    out = []
    for table in chosen:
        mine = [res for (t, _), res in zip(jobs, results, strict=True) if t is table]
        cells: dict[tuple[str, str], float] = {}
        for got, _, _ in mine:
            cells.update(got)
        caught = tuple(dict.fromkeys(w for _, warned, _ in mine for w in warned))
        seconds = sum(sec for _, _, sec in mine)
        out.append(compare_table(table, cells, warned=caught, seconds=seconds))
    return CalibrationReport(
        tuple(out), spec, records.seconds, weighting, parameters=records.parameters
    )


def calibrate(
    tables: str | Sequence[str] | None = None,
    *,
    duration: float = 60.0,
    seed: int = 0,
    weighting: str = "thesis",
    params=None,
    workers: int | None = None,
    preprocess_steps: Sequence = PREPROCESS_STEPS,
    progress: bool | None = None,
) -> CalibrationReport:
    """Run the thesis' identifications on the simulator and compare with its tables.

    :func:`simulate_calibration`, then :func:`identify_calibration`.

    Parameters
    ----------
    tables : str, sequence of str or None
        Which tables (:func:`select_tables`); default all of Tables 2-1 .. 2-10.
    duration : float
        Recorded seconds per experiment (the thesis' 60 s); the first two thirds train,
        the rest validates (Listing B.27, ``splitind = round(N 2/3)``).
    seed : int
        Campaign seed (excitation and sensor noise).
    weighting : {"thesis", "rms"}
        Weights of the identifications (:func:`run_cells`): the thesis' static output
        weights, tuned to the rig's signal levels, or unit RMS for every channel.
    params : PlatformParams, optional
        The physics (default ``PlatformParams()``).
    workers : int, optional
        Processes for the simulations and the identifications (default: the number of
        cores; 1 runs everything in this process).
    preprocess_steps : sequence
        Preprocessing before the split (:func:`ident.preprocess.preprocess` steps);
        default the thesis' (:data:`PREPROCESS_STEPS`).
    progress : bool, optional
        Progress bar of the simulations (default: when stderr is a terminal).

    Returns
    -------
    CalibrationReport

    Raises
    ------
    ValueError
        Unknown table names or weighting, a bad duration or seed, or an identification
        that fails (too short a record for the table's ``s``: the message names the
        table).
    """
    select_tables(tables)
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    records = simulate_calibration(
        tables, duration=duration, seed=seed, params=params, workers=workers, progress=progress
    )
    return identify_calibration(
        records, tables, weighting=weighting, preprocess_steps=preprocess_steps, workers=workers
    )
