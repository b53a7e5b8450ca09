"""The results table of a sweep: one row per point, written as points finish (issue 20).

The table is an HDF5 file (:mod:`h5py`, already a dependency) with one dataset per column
in the group ``/table``: ``index``, ``seed``, every varied parameter (named as in the
spec, e.g. ``campaign.duration``), every metric, ``status`` and ``error``. While a sweep
runs, rows go to ``<out>.partial`` in the order points finish; the attribute ``n_rows`` is
written after a row's columns, so a row cut short by a kill is ignored and overwritten on
resume. A resumed sweep skips every point already in the file, and only the same spec
(:meth:`~cvip_sim.sweep.spec.SweepSpec.fingerprint`) may resume it. When every point is
in, the rows are sorted by index and written to ``out`` (temporary name, then rename), so
the final table does not depend on the engine or the order points finished in.

An ``out`` ending in ``.parquet`` is written as Parquet instead, same columns, also
incremental and resumable (:mod:`cvip_sim.sweep.table_parquet`, pyarrow, the optional
``parquet`` extra): :func:`open_writer` chooses by the suffix. :func:`read_table` gives
the columns of either as numpy arrays, ready for ``pandas.DataFrame``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from cvip_sim._version import __version__
from cvip_sim.sweep.columns import _STR, PARQUET_SUFFIX, PARTIAL_SUFFIX, columns
from cvip_sim.sweep.spec import SweepSpec

__all__ = [
    "PARQUET_SUFFIX",
    "PARTIAL_SUFFIX",
    "ResultsWriter",
    "columns",
    "open_writer",
    "read_table",
]

_GROUP = "table"


def _dtype(kind: str):
    import h5py

    return {
        "int": np.int64,
        "float": np.float64,
        "bool": np.bool_,
        _STR: h5py.string_dtype("utf-8"),
    }[kind]


def _cell(value: Any, kind: str) -> Any:
    return str(value) if kind == _STR else value


class ResultsWriter:
    """Append rows of a sweep to ``<out>.partial``; resume it; finalize it to ``out``.

    Parameters
    ----------
    out : path-like
        Final table (``.h5``).
    spec : SweepSpec
        The sweep; a partial file of another spec is refused (``ValueError``).
    overwrite : bool
        Replace an existing finished table at ``out``.
    """

    def __init__(self, out: str | os.PathLike[str], spec: SweepSpec, *, overwrite: bool = False):
        import h5py

        self.out = Path(out)
        self.partial = self.out.with_name(self.out.name + PARTIAL_SUFFIX)
        if self.out.exists() and not overwrite:
            raise FileExistsError(
                f"{self.out} exists: the sweep is finished; pass overwrite to run it again"
            )
        self.columns = columns(spec)
        fingerprint = spec.fingerprint()
        if self.partial.exists():
            self._file = h5py.File(self.partial, "a")
            if self._file.attrs.get("spec") != fingerprint:
                self._file.close()
                raise ValueError(
                    f"{self.partial} belongs to a different sweep spec: refusing to mix "
                    "results; delete it or run its own spec"
                )
            version = self._file.attrs.get("software_version")
            if version != f"cvip-sim {__version__}":
                self._file.close()
                raise ValueError(
                    f"{self.partial} was written by {version}, this is cvip-sim "
                    f"{__version__}: its points would not be reproduced; delete it"
                )
        else:
            self.partial.parent.mkdir(parents=True, exist_ok=True)
            self._file = h5py.File(self.partial, "w")
            self._file.attrs["spec"] = fingerprint
            self._file.attrs["software_version"] = f"cvip-sim {__version__}"
            self._file.attrs["n_rows"] = 0
            group = self._file.create_group(_GROUP)
            for name, kind in self.columns:
                group.create_dataset(
                    name, shape=(0,), maxshape=(None,), dtype=_dtype(kind), chunks=(64,)
                )
            self._file.flush()
        self.n_rows = int(self._file.attrs["n_rows"])

    def done(self) -> set[int]:
        """Indices of the points already in the table."""
        return {int(i) for i in self._file[_GROUP]["index"][: self.n_rows]}

    def append(self, row: dict[str, Any]) -> None:
        """Write one row (every column) and only then count it."""
        group = self._file[_GROUP]
        n = self.n_rows
        for name, kind in self.columns:
            ds = group[name]
            if ds.shape[0] < n + 1:
                ds.resize((n + 1,))
            ds[n] = _cell(row[name], kind)
        self._file.flush()
        self._file.attrs["n_rows"] = n + 1
        self._file.flush()
        self.n_rows = n + 1

    def close(self) -> None:
        """Close the partial file (what is in it is kept for a resume)."""
        if self._file.id.valid:
            self._file.close()

    def finalize(self) -> Path:
        """Sort the rows by index and write them to ``out``; remove the partial file."""
        import h5py

        from ident.atomic import atomic_target

        table = _read_group(self._file, self.columns, self.n_rows)
        attrs = dict(self._file.attrs)
        self.close()
        order = np.argsort(table["index"], kind="stable")
        with atomic_target(self.out) as tmp, h5py.File(tmp, "w") as f:
            for k, v in attrs.items():
                f.attrs[k] = v
            group = f.create_group(_GROUP)
            for name, kind in self.columns:
                group.create_dataset(name, data=table[name][order], dtype=_dtype(kind))
        self.partial.unlink()
        return self.out

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read_group(f, cols, n_rows: int) -> dict[str, np.ndarray]:
    group = f[_GROUP]
    out = {}
    for name, kind in cols:
        ds = group[name]
        out[name] = ds.asstr()[:n_rows] if kind == _STR else ds[:n_rows]
        if kind == _STR:
            out[name] = np.asarray(out[name], dtype=object)
    return out


def _is_parquet(path: Path) -> bool:
    name = path.name.removesuffix(PARTIAL_SUFFIX)
    return name.endswith(PARQUET_SUFFIX)


def open_writer(out: str | os.PathLike[str], spec: SweepSpec, *, overwrite: bool = False):
    """The writer for ``out``: Parquet for a ``.parquet`` name, else HDF5 (same interface:
    ``done``, ``append``, ``finalize``, ``close``)."""
    if _is_parquet(Path(out)):
        from cvip_sim.sweep.table_parquet import ParquetWriter

        return ParquetWriter(out, spec, overwrite=overwrite)
    return ResultsWriter(out, spec, overwrite=overwrite)


def read_table(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """The columns of a sweep table (HDF5 or Parquet by the name; finished or
    ``.partial``) as numpy arrays, by name."""
    import h5py

    if _is_parquet(Path(path)):
        from cvip_sim.sweep.table_parquet import read_parquet_table

        return read_parquet_table(path)

    with h5py.File(path, "r") as f:
        group = f[_GROUP]
        cols = [(n, _STR if group[n].dtype.kind == "O" else "num") for n in group]
        return _read_group(f, cols, int(f.attrs["n_rows"]))
