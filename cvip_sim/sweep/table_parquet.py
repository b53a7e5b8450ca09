"""The results table of a sweep as Parquet (pyarrow, the optional ``parquet`` extra).

The same columns as the HDF5 table (:func:`cvip_sim.sweep.columns.columns`: ``index``,
``seed``, the varied parameters, the metrics, ``status``, ``error``), with the spec
fingerprint and the software version in the schema metadata. A Parquet file cannot be
appended to in place, so while a sweep runs every finished row is its own small file
``row-<index>.parquet`` in the directory ``<out>.partial`` (written to a temporary name,
then renamed: a row cut short by a kill leaves no file and is run again on resume). The
directory's ``meta.json`` holds the fingerprint and version a resume must match. When
every point is in, the rows are read, sorted by index and written to ``out`` (temporary
name, then rename), and the directory is removed.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from cvip_sim._version import __version__
from cvip_sim.sweep.columns import _STR, PARTIAL_SUFFIX, columns
from cvip_sim.sweep.spec import SweepSpec

__all__ = ["ParquetWriter", "read_parquet_table"]

_META = "meta.json"


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise ImportError(
            "a .parquet results table needs pyarrow: pip install 'cvip-sim[parquet]' "
            "(or write .h5)"
        ) from exc
    return pa, pq


def _schema(cols: list[tuple[str, str]], meta: dict[str, str]):
    pa, _ = _pyarrow()
    kinds = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), _STR: pa.string()}
    return pa.schema([(name, kinds[kind]) for name, kind in cols], metadata=meta)


class ParquetWriter:
    """Rows of a sweep into ``<out>.partial/``; resume it; finalize it to ``out``.

    The interface of :class:`cvip_sim.sweep.table.ResultsWriter`.

    Parameters
    ----------
    out : path-like
        Final table (``.parquet``).
    spec : SweepSpec
        The sweep; a partial directory of another spec or version is refused.
    overwrite : bool
        Replace an existing finished table at ``out``.
    """

    def __init__(self, out: str | os.PathLike[str], spec: SweepSpec, *, overwrite: bool = False):
        _pyarrow()
        self.out = Path(out)
        self.partial = self.out.with_name(self.out.name + PARTIAL_SUFFIX)
        if self.out.exists() and not overwrite:
            raise FileExistsError(
                f"{self.out} exists: the sweep is finished; pass overwrite to run it again"
            )
        self.columns = columns(spec)
        meta = {"spec": spec.fingerprint(), "software_version": f"cvip-sim {__version__}"}
        meta_path = self.partial / _META
        if meta_path.exists():
            found = json.loads(meta_path.read_text())
            if found.get("spec") != meta["spec"]:
                raise ValueError(
                    f"{self.partial} belongs to a different sweep spec: refusing to mix "
                    "results; delete it or run its own spec"
                )
            if found.get("software_version") != meta["software_version"]:
                raise ValueError(
                    f"{self.partial} was written by {found.get('software_version')}, this is "
                    f"cvip-sim {__version__}: its points would not be reproduced; delete it"
                )
        else:
            self.partial.mkdir(parents=True, exist_ok=True)
            tmp = meta_path.with_name(_META + ".tmp")
            tmp.write_text(json.dumps(meta))
            os.replace(tmp, meta_path)
        self.schema = _schema(self.columns, meta)

    def _rows(self) -> list[Path]:
        return sorted(self.partial.glob("row-*.parquet"))

    def done(self) -> set[int]:
        """Indices of the points already in the table."""
        return {int(p.stem.removeprefix("row-")) for p in self._rows()}

    def append(self, row: dict[str, Any]) -> None:
        """Write one row as its own file (temporary name, then rename)."""
        pa, pq = _pyarrow()
        data = {
            name: [str(row[name]) if kind == _STR else row[name]] for name, kind in self.columns
        }
        table = pa.Table.from_pydict(data, schema=self.schema)
        path = self.partial / f"row-{int(row['index'])}.parquet"
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)

    def close(self) -> None:
        """Nothing is held open; the partial directory is kept for a resume."""

    def finalize(self) -> Path:
        """Sort the rows by index and write them to ``out``; remove the partial directory."""
        pa, pq = _pyarrow()
        from ident.atomic import atomic_target

        parts = [pq.read_table(p, schema=self.schema) for p in self._rows()]
        table = pa.concat_tables(parts) if parts else self.schema.empty_table()
        table = table.sort_by("index").replace_schema_metadata(self.schema.metadata)
        with atomic_target(self.out) as tmp:
            pq.write_table(table, tmp)
        shutil.rmtree(self.partial)
        return self.out

    def __enter__(self) -> ParquetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_parquet_table(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """The columns of a Parquet sweep table (finished, or its ``.partial`` directory) as
    numpy arrays by name: strings as object arrays, as :func:`cvip_sim.sweep.read_table`."""
    pa, pq = _pyarrow()
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("row-*.parquet"))
        table = pa.concat_tables([pq.read_table(p) for p in files])
    else:
        table = pq.read_table(path)
    out = {}
    for name in table.column_names:
        col = table[name]
        if pa.types.is_string(col.type):
            out[name] = np.asarray(col.to_pylist(), dtype=object)
        else:
            out[name] = col.to_numpy()
    return out
