"""The columns of a sweep's results table, whatever its format (issue 20)."""

from __future__ import annotations

from cvip_sim.sweep.spec import SweepSpec

__all__ = ["PARQUET_SUFFIX", "PARTIAL_SUFFIX", "columns"]

#: Suffix of the table being written (a file for HDF5, a directory for Parquet).
PARTIAL_SUFFIX = ".partial"
#: An ``out`` with this suffix is written as Parquet.
PARQUET_SUFFIX = ".parquet"
_STR = "str"


def columns(spec: SweepSpec) -> list[tuple[str, str]]:
    """The table's ``(name, kind)`` columns (kind: int, float, bool or str)."""
    out = [("index", "int"), ("seed", "int")]
    for p in spec.parameters:
        vals = p.values
        if not vals:
            kind = "int" if p.integer else "float"
        elif all(isinstance(v, bool) for v in vals):
            kind = "bool"
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            kind = "int"
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            kind = "float"
        else:
            kind = _STR  # mixed or strings: stored as text (e.g. "auto" next to 12)
        out.append((p.name, kind))
    out += [(m, "float") for m in spec.metrics]
    out += [("status", _STR), ("error", _STR)]
    return out
