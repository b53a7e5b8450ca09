"""Run a sweep: in this process, on a local process pool, or on a Dask cluster (issue 20).

The engines only schedule :func:`cvip_sim.sweep.pipeline.run_point`, a pure function of
``(spec, index)``; this process is the only writer of the results table. The local pool
is :func:`cvip_sim.experiments.workers.make_pool` (workers end with this process, even
after a ``SIGKILL``); Dask (the optional ``sweep`` extra: ``pip install .[sweep]``) does
its own scheduling, retries and progress (its dashboard), on a ``LocalCluster`` or at a
scheduler address. Nothing here is a scheduler of its own.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cvip_sim.experiments.workers import make_pool, stop_pool
from cvip_sim.sweep.pipeline import run_point
from cvip_sim.sweep.spec import SweepSpec
from cvip_sim.sweep.table import open_writer

__all__ = ["ENGINES", "SweepRun", "run_sweep"]

ENGINES: tuple[str, ...] = ("inprocess", "process", "dask")


@dataclass(frozen=True)
class SweepRun:
    """What :func:`run_sweep` did: the table, points computed now and points resumed."""

    path: Path
    computed: int
    resumed: int
    failed: int


def _progress(total: int, initial: int, enabled: bool | None):
    from tqdm.auto import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, initial=initial, disable=not enabled, desc="sweep", unit="pt")


def _local(spec, todo, workers, store, artefacts) -> None:
    if workers == 1:
        for i in todo:
            store(run_point(spec, i, artefacts))
        return
    pool = make_pool(workers)
    try:
        futures = [pool.submit(run_point, spec, i, artefacts) for i in todo]
        for fut in cf.as_completed(futures):
            store(fut.result())
    except BaseException:
        stop_pool(pool)  # results still running would be thrown away
        raise
    pool.shutdown(wait=True)


def _dask(spec, todo, workers, scheduler, store, artefacts) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise ImportError(
            "the Dask engine needs the optional extra: pip install 'cvip-sim[sweep]'"
        ) from exc
    cluster = None
    if scheduler in (None, "local"):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        # pure=True: the key is a hash of (spec, index), the task's only inputs.
        n = len(todo)
        futures = client.map(run_point, [spec] * n, todo, [artefacts] * n, pure=True, retries=1)
        for fut in as_completed(futures):
            store(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_sweep(
    spec: SweepSpec,
    out: str | os.PathLike[str],
    *,
    engine: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    artefacts: str | os.PathLike[str] | None = None,
) -> SweepRun:
    """Run every point of ``spec`` not yet in ``out`` and write the table.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    out : path-like
        Final table (``.h5``, or ``.parquet`` with pyarrow); rows go to ``<out>.partial``
        while running, and a partial table of the same spec is resumed (its points are
        not run again).
    engine : {"inprocess", "process", "dask"}
        Where points run. ``"process"`` with ``workers=1`` runs in this process.
    workers : int, optional
        Worker processes (default: the number of cores); Dask ``LocalCluster`` workers.
    scheduler : str, optional
        With ``engine="dask"``: a scheduler address (``tcp://host:8786``), or ``None`` /
        ``"local"`` for a ``LocalCluster`` of ``workers`` processes.
    overwrite : bool
        Replace a finished table at ``out``.
    progress : bool, optional
        Progress bar (default: when stderr is a terminal).
    on_row : callable, optional
        Called with each row after it is written.
    artefacts : path-like, optional
        Folder for each point's identified model (:func:`~cvip_sim.sweep.pipeline.run_point`);
        on a Dask cluster a path the workers can write. Default: none kept.

    Returns
    -------
    SweepRun
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    workers = (os.cpu_count() or 1) if workers is None else workers
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if scheduler is not None and engine != "dask":
        raise ValueError(f"scheduler is for the dask engine, got engine={engine!r}")
    writer = open_writer(out, spec, overwrite=overwrite)
    counts = {"computed": 0, "failed": 0}
    try:
        done = writer.done()
        todo = [i for i in range(len(spec)) if i not in done]
        bar = _progress(len(spec), len(done), progress)

        def store(row: dict[str, Any]) -> None:
            writer.append(row)
            counts["computed"] += 1
            counts["failed"] += row["status"] != "ok"
            bar.update()
            if on_row is not None:
                on_row(row)

        try:
            if engine == "dask":
                _dask(spec, todo, workers, scheduler, store, artefacts)
            else:
                _local(
                    spec,
                    todo,
                    1 if engine == "inprocess" else min(workers, max(len(todo), 1)),
                    store,
                    artefacts,
                )
        finally:
            bar.close()
        path = writer.finalize()
    finally:
        writer.close()
    return SweepRun(path, counts["computed"], len(done), counts["failed"])
