"""The thesis' identification results on the rig, Tables 2-1 .. 2-10, as data.

Each :class:`ThesisTable` holds the validation VAFs the thesis printed (in percent, as
printed: whole numbers, clipped at 0 by the toolbox's ``vaf``) and the identification
runs behind its columns, with the settings of the thesis' scripts: Listing B.27
(``identification_step_by_step_pa.m``, Steps 1-5 of 2-2-9: piezo actuation, ``s = 150``,
``n = 60``, output weights ``[1 1 1 1 1 50]`` on the reference pool and ``[2 1 10]`` on
every roving triad, no input scaling) and Listing B.28
(``identification_proof_of_concept.m``, 2-2-10: voice coils, positions 2-7, ``s = 75``,
``n = 11``, weight 50 on the reference ``a_z`` only). :mod:`cvip_sim.experiments.calibration`
runs the same identifications on the simulator and compares them cell by cell.

Every cell of Tables 2-1 .. 2-10 is legible in the thesis text; a cell that were not
would be ``None`` here and left out of the comparison. Where the thesis contradicts
itself about which experiment a table comes from, the script (Listing B.27) is followed
and the table's ``notes`` say so.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

__all__ = [
    "OUTPUTS",
    "POC_POSITIONS",
    "ROW_LABELS",
    "STEP_POSITIONS",
    "TABLES",
    "IdentificationRun",
    "ThesisTable",
    "select_tables",
    "table_names",
]

#: Row labels of the thesis' tables, in its order (reference pool, then the roving triad).
ROW_LABELS: tuple[str, ...] = (
    "Piezo sensor 1",
    "Piezo sensor 2",
    "Piezo sensor 3",
    "Reference accelerometer x",
    "Reference accelerometer y",
    "Reference accelerometer z",
    "Roving accelerometer x",
    "Roving accelerometer y",
    "Roving accelerometer z",
)
_REF_ROWS = ROW_LABELS[:6]

#: Positions of Steps 2 and 5 (Listing B.27: ``experiment = 2:14``).
STEP_POSITIONS: tuple[int, ...] = tuple(range(2, 15))
#: Positions of the proof of concept (Listing B.28: ``experiment = 2:7``).
POC_POSITIONS: tuple[int, ...] = tuple(range(2, 8))

#: What a run identifies: the reference pool only (``l0 = 6, lj = 0``), every output of
#: the experiment as one ordinary PO-MOESP output (``l0 = 9, lj = 0``, Step 3), or the
#: reference pool and the roving triad by sensor roving (``l0 = 6, lj = 3``).
OUTPUTS: tuple[str, ...] = ("reference", "all_as_reference", "roving")

# Listing B.27, lines 51 and 62, 76: weights, s and n of Steps 1-5.
_STEP_S = 150
_STEP_ORDER = 60
_STEP_REF_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 50.0)
_STEP_ROV_WEIGHTS = (2.0, 1.0, 10.0)
# Listing B.28, lines 39-40, 49, 67/90.
_POC_S = 75
_POC_ORDER = 11
_POC_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 50.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class IdentificationRun:
    """One identification of the thesis, behind one or more columns of a table.

    Parameters
    ----------
    phase : str
        Campaign phase of the data: ``"piezo"`` (2-2-9) or ``"voice_coil"`` (2-2-10);
        only that phase's actuators are the model's inputs.
    positions : tuple of int
        Roving positions of the experiments identified together; each gives a column
        of validation VAFs.
    outputs : str
        One of :data:`OUTPUTS`.
    merge : str
        ``ident.identify_roving``'s ``merge`` (Ia/Ib/IIa/IIb).
    bd : str
        ``"compressed"`` (thesis Algorithm 1) or ``"regression"`` (Algorithm 2).
    order, s : int
        Model order and block rows.
    weights : tuple of float
        Static output weights per experiment's outputs (``l0 + lj`` values).
    base_position : int or None
        Base experiment of Algorithm Ia/Ib (its position), else ``None``.
    label : str or None
        The column label when the run gives one column of a table that is not laid out
        by position (Table 2-3); ``None`` labels columns by position.
    """

    phase: str
    positions: tuple[int, ...]
    outputs: str
    merge: str
    bd: str
    order: int
    s: int
    weights: tuple[float, ...]
    base_position: int | None = None
    label: str | None = None

    def __post_init__(self) -> None:
        if self.phase not in ("piezo", "voice_coil", "all"):
            raise ValueError(f"phase must be 'piezo', 'voice_coil' or 'all', got {self.phase!r}")
        if self.outputs not in OUTPUTS:
            raise ValueError(f"outputs must be one of {OUTPUTS}, got {self.outputs!r}")
        n_out = 6 if self.outputs == "reference" else 9
        if len(self.weights) != n_out:
            raise ValueError(f"weights: expected {n_out} values, got {len(self.weights)}")
        if self.base_position is not None and self.base_position not in self.positions:
            raise ValueError(f"base_position {self.base_position} not in {self.positions}")
        if self.label is not None and len(self.positions) != 1:
            raise ValueError("a labelled run must have exactly one position")

    @property
    def rows(self) -> tuple[str, ...]:
        """The table rows this run gives a value for."""
        return _REF_ROWS if self.outputs == "reference" else ROW_LABELS

    @property
    def columns(self) -> tuple[str, ...]:
        """The column labels of this run's validation VAFs."""
        return (self.label,) if self.label is not None else tuple(map(str, self.positions))


@dataclass(frozen=True)
class ThesisTable:
    """A VAF table of the thesis and the runs that reproduce its columns.

    Parameters
    ----------
    name : str
        ``"2-1"`` .. ``"2-10"``.
    caption : str
        What the table shows, short.
    source : str
        Where the values and the settings are in the thesis.
    column_title : str
        What the columns are.
    columns : tuple of str
        Column labels (positions as text, or Table 2-3's step and algorithm).
    values : tuple of tuple of (int or None)
        ``values[row][column]`` in percent, rows as :attr:`rows`; ``None`` where the
        thesis gives no legible value.
    runs : tuple of IdentificationRun
        Their columns, concatenated, are :attr:`columns`.
    notes : str
        Discrepancies in the thesis and how they were resolved.
    """

    name: str
    caption: str
    source: str
    column_title: str
    columns: tuple[str, ...]
    values: tuple[tuple[int | None, ...], ...]
    runs: tuple[IdentificationRun, ...]
    notes: str = ""

    def __post_init__(self) -> None:
        from_runs = tuple(c for r in self.runs for c in r.columns)
        if from_runs != self.columns:
            raise ValueError(
                f"Table {self.name}: runs give columns {from_runs}, not {self.columns}"
            )
        if len({r.rows for r in self.runs}) != 1:
            raise ValueError(f"Table {self.name}: runs give different rows")
        if len(self.values) != len(self.rows):
            raise ValueError(f"Table {self.name}: {len(self.values)} rows of values")
        for label, row in zip(self.rows, self.values, strict=True):
            if len(row) != len(self.columns):
                raise ValueError(f"Table {self.name}, {label}: {len(row)} values")
            if any(v is not None and not 0 <= v <= 100 for v in row):
                raise ValueError(f"Table {self.name}, {label}: a VAF outside [0, 100] %")

    @property
    def rows(self) -> tuple[str, ...]:
        """Row labels (:data:`ROW_LABELS` or its first six)."""
        return self.runs[0].rows

    def value(self, row: str, column: str) -> int | None:
        """The thesis' VAF at ``(row, column)``, ``None`` if not given."""
        return self.values[self.rows.index(row)][self.columns.index(column)]


def _step_run(positions, outputs, merge, bd, label=None) -> IdentificationRun:
    weights = _STEP_REF_WEIGHTS + (_STEP_ROV_WEIGHTS if outputs != "reference" else ())
    return IdentificationRun(
        "piezo", tuple(positions), outputs, merge, bd, _STEP_ORDER, _STEP_S, weights, None, label
    )


def _poc_run(merge, bd, base=None) -> IdentificationRun:
    return IdentificationRun(
        "voice_coil", POC_POSITIONS, "roving", merge, bd, _POC_ORDER, _POC_S, _POC_WEIGHTS, base
    )


_POS = "Roving sensor position"
_B27 = "thesis 2-2-9 and Listing B.27"
_B28 = "thesis 2-2-10 and Listing B.28"
_POC_NOTE = "Voice coils only, positions 2-7, s = 75, n = 11."
_STEP_COLS = tuple(map(str, STEP_POSITIONS))
_POC_COLS = tuple(map(str, POC_POSITIONS))

#: The thesis' tables by name, in its order.
TABLES: dict[str, ThesisTable] = {
    t.name: t
    for t in (
        ThesisTable(
            "2-1",
            "Step 1: one experiment, reference data only, ordinary PO-MOESP, (B,D) Algorithm 1",
            f"Table 2-1, {_B27} (step = 1)",
            _POS,
            ("8",),
            ((100,), (100,), (99,), (99,), (99,), (91,)),
            (_step_run((8,), "reference", "IIb", "compressed"),),
            "The table's column header reads 2; its caption, the text of Step 1 and "
            "Listing B.27 (experiment = 8) say position 8, which is used.",
        ),
        ThesisTable(
            "2-2",
            "Step 2: all experiments, reference data only, ordinary PO-MOESP, (B,D) Algorithm 1",
            f"Table 2-2, {_B27} (step = 2)",
            _POS,
            _STEP_COLS,
            (
                (98, 98, 98, 98, 98, 96, 98, 99, 99, 97, 98, 99, 99),
                (97, 97, 98, 97, 97, 90, 98, 99, 97, 98, 97, 98, 99),
                (93, 95, 96, 94, 94, 82, 98, 96, 95, 97, 91, 97, 98),
                (88, 88, 86, 86, 87, 93, 67, 85, 76, 94, 83, 82, 93),
                (92, 88, 86, 84, 86, 91, 65, 78, 81, 94, 78, 84, 92),
                (42, 65, 55, 65, 59, 59, 79, 70, 67, 66, 24, 69, 77),
            ),
            (_step_run(STEP_POSITIONS, "reference", "IIb", "compressed"),),
            "The text says experiments 3 till 14 were added; the table and Listing B.27 "
            "(experiment = 2:14) include position 2, which is used.",
        ),
        ThesisTable(
            "2-3",
            "Steps 3 (ordinary PO-MOESP, all outputs) and 4 (sensor roving IIb), position 8",
            f"Table 2-3, {_B27} (step = 3, 4; BD_alg = 1, 2)",
            "Step / (B,D) algorithm",
            ("3/1", "3/2", "4/1", "4/2"),
            (
                (100, 100, 99, 100),
                (100, 100, 99, 99),
                (99, 99, 98, 99),
                (99, 99, 96, 98),
                (99, 99, 98, 99),
                (90, 90, 28, 89),
                (97, 97, 89, 91),
                (96, 96, 92, 92),
                (90, 89, 63, 82),
            ),
            (
                _step_run((8,), "all_as_reference", "IIb", "compressed", "3/1"),
                _step_run((8,), "all_as_reference", "IIb", "regression", "3/2"),
                _step_run((8,), "roving", "IIb", "compressed", "4/1"),
                _step_run((8,), "roving", "IIb", "regression", "4/2"),
            ),
            "The text of Step 3 says experiment 2; the caption and Listing B.27 "
            "(experiment = 8) say position 8, which is used.",
        ),
        ThesisTable(
            "2-4",
            "Step 5: all experiments, sensor roving IIb, (B,D) Algorithm 1",
            f"Table 2-4, {_B27} (step = 5, BD_alg = 1)",
            _POS,
            _STEP_COLS,
            (
                (93, 93, 93, 93, 92, 90, 94, 94, 94, 94, 92, 94, 93),
                (92, 93, 93, 92, 92, 85, 94, 94, 93, 94, 92, 93, 94),
                (90, 91, 92, 91, 90, 78, 94, 92, 94, 94, 88, 93, 94),
                (49, 52, 54, 52, 52, 53, 54, 58, 53, 54, 56, 54, 58),
                (62, 60, 63, 61, 61, 61, 62, 64, 62, 68, 63, 62, 69),
                (0, 6, 6, 40, 0, 31, 10, 29, 25, 12, 0, 39, 39),
                (30, 40, 43, 59, 51, 5, 0, 27, 16, 42, 29, 42, 55),
                (0, 36, 37, 59, 10, 0, 19, 65, 54, 58, 15, 2, 63),
                (0, 28, 13, 61, 28, 25, 15, 58, 69, 66, 50, 49, 67),
            ),
            (_step_run(STEP_POSITIONS, "roving", "IIb", "compressed"),),
        ),
        ThesisTable(
            "2-5",
            "Step 5: all experiments, sensor roving IIb, (B,D) Algorithm 2",
            f"Table 2-5, {_B27} (step = 5, BD_alg = 2)",
            _POS,
            _STEP_COLS,
            (
                (95, 95, 95, 95, 95, 92, 96, 96, 96, 95, 95, 96, 96),
                (94, 94, 95, 94, 94, 87, 96, 96, 95, 95, 94, 96, 96),
                (92, 93, 94, 92, 91, 79, 96, 94, 94, 96, 90, 94, 96),
                (30, 29, 31, 30, 29, 30, 34, 35, 30, 33, 35, 30, 35),
                (25, 22, 22, 21, 21, 24, 28, 28, 24, 28, 27, 23, 30),
                (41, 51, 47, 60, 50, 45, 63, 63, 66, 61, 26, 64, 71),
                (20, 12, 7, 0, 34, 30, 0, 0, 0, 0, 0, 5, 6),
                (26, 18, 0, 0, 0, 0, 0, 0, 4, 0, 0, 0, 42),
                (37, 0, 0, 0, 0, 0, 0, 13, 32, 14, 0, 3, 46),
            ),
            (_step_run(STEP_POSITIONS, "roving", "IIb", "regression"),),
        ),
        ThesisTable(
            "2-6",
            "Proof of concept: Algorithm Ia (base position 2), (B,D) Algorithm 1",
            f"Table 2-6, {_B28} (AC_alg = 1, BD_alg = 1, baseexperiment = 2)",
            _POS,
            _POC_COLS,
            (
                (97, 97, 97, 97, 97, 97),
                (97, 96, 96, 96, 97, 97),
                (98, 97, 97, 97, 98, 98),
                (97, 97, 97, 97, 97, 97),
                (97, 97, 97, 97, 97, 97),
                (100, 100, 100, 100, 100, 100),
                (97, 97, 96, 97, 97, 97),
                (97, 97, 97, 97, 97, 97),
                (92, 86, 88, 84, 90, 86),
            ),
            (_poc_run("Ia", "compressed", 2),),
            _POC_NOTE,
        ),
        ThesisTable(
            "2-7",
            "Proof of concept: Algorithm Ia (base position 3), (B,D) Algorithm 1",
            f"Table 2-7, {_B28} (AC_alg = 1, BD_alg = 1, baseexperiment = 3)",
            _POS,
            _POC_COLS,
            (
                (97, 97, 97, 97, 97, 97),
                (96, 97, 97, 97, 97, 96),
                (97, 98, 98, 98, 98, 97),
                (96, 97, 97, 97, 97, 97),
                (96, 97, 97, 97, 97, 97),
                (100, 100, 100, 100, 100, 100),
                (96, 98, 97, 97, 97, 96),
                (96, 97, 97, 97, 97, 97),
                (91, 86, 89, 85, 91, 86),
            ),
            (_poc_run("Ia", "compressed", 3),),
            _POC_NOTE,
        ),
        ThesisTable(
            "2-8",
            "Proof of concept: Algorithm Ia (base position 2), (B,D) Algorithm 2",
            f"Table 2-8, {_B28} (AC_alg = 1, BD_alg = 2, baseexperiment = 2)",
            _POS,
            _POC_COLS,
            (
                (92, 92, 92, 92, 93, 92),
                (91, 91, 91, 91, 91, 91),
                (92, 92, 93, 92, 93, 92),
                (92, 91, 92, 92, 92, 92),
                (92, 92, 92, 92, 93, 92),
                (99, 99, 99, 99, 99, 99),
                (91, 92, 92, 92, 93, 92),
                (92, 92, 92, 92, 92, 92),
                (87, 83, 85, 81, 88, 82),
            ),
            (_poc_run("Ia", "regression", 2),),
            _POC_NOTE,
        ),
        ThesisTable(
            "2-9",
            "Proof of concept: Algorithm IIb, (B,D) Algorithm 1",
            f"Table 2-9, {_B28} (AC_alg = 2, BD_alg = 1)",
            _POS,
            _POC_COLS,
            (
                (97, 97, 97, 97, 97, 97),
                (96, 97, 97, 97, 97, 97),
                (97, 98, 98, 98, 98, 98),
                (97, 97, 97, 97, 97, 97),
                (97, 97, 97, 97, 97, 97),
                (100, 100, 100, 100, 100, 100),
                (96, 98, 97, 97, 97, 97),
                (96, 97, 97, 97, 97, 97),
                (91, 86, 88, 85, 91, 86),
            ),
            (_poc_run("IIb", "compressed"),),
            _POC_NOTE,
        ),
        ThesisTable(
            "2-10",
            "Proof of concept: Algorithm IIb, (B,D) Algorithm 2",
            f"Table 2-10, {_B28} (AC_alg = 2, BD_alg = 2)",
            _POS,
            _POC_COLS,
            (
                (92, 92, 93, 93, 93, 92),
                (91, 91, 92, 91, 92, 92),
                (92, 92, 93, 92, 93, 92),
                (92, 92, 93, 92, 93, 92),
                (92, 92, 92, 92, 93, 92),
                (99, 99, 99, 99, 99, 99),
                (91, 92, 92, 92, 93, 91),
                (91, 92, 93, 92, 92, 92),
                (87, 83, 85, 81, 88, 82),
            ),
            (_poc_run("IIb", "regression"),),
            _POC_NOTE,
        ),
    )
}


def table_names() -> tuple[str, ...]:
    """Names of :data:`TABLES`, in the thesis' order."""
    return tuple(TABLES)


def select_tables(names: str | Sequence[str] | None = None) -> tuple[ThesisTable, ...]:
    """The thesis tables named, in the thesis' order.

    Parameters
    ----------
    names : str, sequence of str or None
        ``None`` or ``"all"``: every table; else names like ``"2-6"`` (or ``"2-1,2-6"``).

    Raises
    ------
    ValueError
        On a name that is not one of the tables, or none at all.
    """
    if names is None or names == "all":
        return tuple(TABLES.values())
    if isinstance(names, str):
        names = names.split(",")
    wanted = [n.strip() for n in names if n.strip()]
    unknown = [n for n in wanted if n not in TABLES]
    if unknown or not wanted:
        raise ValueError(
            f"tables: unknown table name(s) {unknown or names!r}; choose from "
            f"{', '.join(TABLES)} or 'all'"
        )
    return tuple(t for name, t in TABLES.items() if name in wanted)
