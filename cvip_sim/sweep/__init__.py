"""Monte Carlo studies over campaigns and identification, locally or on Dask (issue 20).

- :mod:`~cvip_sim.sweep.spec`: the sweep spec (TOML/JSON) and its points;
- :mod:`~cvip_sim.sweep.stages`: the stages, their settings and figures;
- :mod:`~cvip_sim.sweep.pipeline`: one point, campaign -> identify -> design -> closed
  loop, a pure function of ``(spec, index)``; the last two in
  :mod:`~cvip_sim.sweep.loop_stages`;
- :mod:`~cvip_sim.sweep.table`: the results table (HDF5, or Parquet:
  :mod:`~cvip_sim.sweep.table_parquet`), incremental and resumable;
- :mod:`~cvip_sim.sweep.engines`: in-process, process pool, Dask.
"""

from cvip_sim.sweep.engines import ENGINES, SweepRun, run_sweep
from cvip_sim.sweep.pipeline import run_point
from cvip_sim.sweep.spec import METRICS, PIPELINE, Parameter, Point, SweepSpec
from cvip_sim.sweep.table import ResultsWriter, open_writer, read_table

__all__ = [
    "ENGINES",
    "METRICS",
    "PIPELINE",
    "Parameter",
    "Point",
    "ResultsWriter",
    "SweepRun",
    "SweepSpec",
    "open_writer",
    "read_table",
    "run_point",
    "run_sweep",
]
