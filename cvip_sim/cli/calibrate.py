"""``cvip-sim calibrate``: the thesis' identification tables against the simulator's.

Runs the thesis' identification steps (2-2-9, Steps 1-5, Tables 2-1 .. 2-5: piezo
actuation, s = 150, n = 60) and its proof of concept (2-2-10, Tables 2-6 .. 2-10: voice
coils, positions 2-7, s = 75, n = 11) on the simulated rig, with the thesis' processing
(:data:`cvip_sim.cli.demo_identify.PREPROCESS_STEPS`, the first two thirds to train), and
prints every table cell by cell, thesis next to simulator, with the mean absolute
difference per table (:mod:`cvip_sim.experiments.calibration`).

Examples
--------
::

    cvip-sim calibrate                           # every table, 60 s per experiment
    cvip-sim calibrate --tables 2-6,2-9          # the proof of concept only
    cvip-sim calibrate --weighting rms --json calibration.json
"""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from cvip_sim.experiments.thesis_tables import table_names

if TYPE_CHECKING:
    from cvip_sim.experiments.calibration import CalibrationReport, TableComparison

__all__ = ["DEFAULT_DURATION", "register", "render_report", "render_table", "run"]

#: Seconds per experiment by default: the thesis' one minute per phase (2-2-9).
DEFAULT_DURATION = 60.0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``calibrate`` subcommand."""
    p = subparsers.add_parser(
        "calibrate",
        help="thesis Tables 2-1 .. 2-10 next to the simulator's, cell by cell",
        description=(
            "Run the thesis' identification steps 1-5 (Tables 2-1 .. 2-5) and its proof of "
            "concept (Tables 2-6 .. 2-10) on the simulator with the thesis' settings and "
            "processing, and print each table's thesis and simulator VAFs side by side "
            "with the mean absolute difference per table."
        ),
    )
    p.add_argument(
        "--tables",
        default="all",
        metavar="LIST",
        help=f"tables to run, comma-separated from {', '.join(table_names())} (default all)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION,
        metavar="S",
        help=f"recorded seconds per experiment (default {DEFAULT_DURATION:g}, the thesis')",
    )
    p.add_argument(
        "--weighting",
        choices=("thesis", "rms"),
        default="thesis",
        help="output weights of the identifications: the thesis' listings (default) or "
        "unit RMS for every channel",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="campaign seed")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: cores)")
    p.add_argument("--json", metavar="OUT", help="also write the comparison as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the calibration, print it and write ``--json``."""
    from cvip_sim.cli.demo_identify import PREPROCESS_STEPS
    from cvip_sim.experiments.calibration import calibrate, select_tables
    from ident.atomic import atomic_target, check_writable

    # Everything the user typed is checked before minutes of simulation.
    select_tables(args.tables)
    if args.json:
        check_writable(args.json, name="--json")
    report = calibrate(
        args.tables,
        duration=args.duration,
        seed=args.seed,
        weighting=args.weighting,
        workers=args.workers,
        preprocess_steps=PREPROCESS_STEPS,
    )
    print(render_report(report))
    if args.json:
        with atomic_target(args.json) as tmp:
            tmp.write_text(json.dumps(report.to_dict(), indent=1, allow_nan=False) + "\n")
    return 0


def _cell(thesis: float | None, simulator: float) -> str:
    # "thesis/simulator", the thesis' value as it printed it (a whole percent).
    left = "--" if thesis is None else f"{thesis:.0f}"
    return f"{left:>4}/{simulator:<3.0f}"


def render_table(comp: TableComparison, *, max_columns: int = 7) -> str:
    """One table as text: every cell ``thesis sim``, then the mean absolute difference.

    Wide tables are split into blocks of ``max_columns`` columns, as Table 2-2 is.
    """
    t = comp.table
    by_cell = {(c.row, c.column): c for c in comp.cells}
    name_w = max(len("Sensor output"), *map(len, t.rows))
    cell_w = 8
    lines = [f"Table {t.name}: {t.caption}", f"  source: {t.source}"]
    if t.notes:
        lines.append(f"  note: {t.notes}")
    lines.append("  cells: thesis/simulator, validation VAF in %; '--': the thesis gives none")
    for start in range(0, len(t.columns), max_columns):
        cols = t.columns[start : start + max_columns]
        lines.append("")
        lines.append(f"{'Sensor output':<{name_w}} | {t.column_title}")
        lines.append(f"{'':<{name_w}} | " + " ".join(f"{c:>{cell_w}}" for c in cols))
        lines.append("-" * (name_w + 3 + len(cols) * (cell_w + 1) - 1))
        for r in t.rows:
            cells = (by_cell[(r, c)] for c in cols)
            text = " ".join(_cell(c.thesis, c.simulator) for c in cells)
            lines.append(f"{r:<{name_w}} | {text}".rstrip())
    compared = comp.compared
    lines.append("")
    lines.append(
        f"mean |simulator - thesis| = {comp.mean_abs_difference:.1f} points over "
        f"{len(compared)} of {len(comp.cells)} cells"
    )
    if compared:
        worst = max(compared, key=lambda c: abs(c.difference))
        lines.append(
            f"largest: {worst.row} at {worst.column}: thesis {worst.thesis:.0f}, "
            f"simulator {worst.simulator:.1f} ({worst.difference:+.1f})"
        )
    for w in comp.warnings:
        lines.append(f"warning: {' '.join(w.split())}")
    return "\n".join(lines)


def render_report(report: CalibrationReport) -> str:
    """Every table (:func:`render_table`) and a summary line per table."""
    spec = report.spec
    head = (
        f"Calibration against the thesis (P.J. Prins 2017, 2-2-9 and 2-2-10), "
        f"{report.software_version}: {spec.duration:g} s per experiment, seed {spec.seed}, "
        f"table {spec.table!r}, {report.weighting} weighting; "
        f"simulation {report.simulation_seconds:.0f} s"
    )
    summary = ["Summary: mean |simulator - thesis| per table, percentage points"]
    for comp in report.tables:
        summary.append(
            f"  Table {comp.table.name:<5} {comp.mean_abs_difference:6.1f}  "
            f"({len(comp.compared)} cells, identification {comp.seconds:.0f} s)"
        )
    blocks = [head, *(render_table(c) for c in report.tables), "\n".join(summary)]
    return "\n\n".join(blocks)
