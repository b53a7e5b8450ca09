"""Worker processes that never outlive the process that started them.

A :class:`concurrent.futures.ProcessPoolExecutor` worker blocks on its task queue forever
once its parent is gone: after a ``SIGKILL`` of ``cvip-sim roving --workers 2`` the two
workers (about 300 MB each) and multiprocessing's resource tracker, which waits for their
end, stayed alive for more than ten minutes. :func:`make_pool` starts workers through
:func:`init_worker`, which ties each worker's life to its parent:

- on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` makes the kernel kill the worker the
  moment its parent dies (set through :mod:`ctypes`, no extra dependency);
- everywhere, a daemon thread waits on multiprocessing's parent sentinel (a pipe, or a
  process handle on Windows, that becomes ready when the parent ends) and ends the worker
  then: the portable fallback, and the only guard where ``prctl`` is missing.

Workers ignore ``SIGINT``: Ctrl-C reaches the whole process group, and the parent, which
owns the campaign file, decides what happens; :func:`stop_pool` then ends the workers
without waiting for their running experiments.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import signal
import sys
import threading

__all__ = ["init_worker", "make_pool", "stop_pool"]

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _set_parent_death_signal() -> bool:
    """Ask the Linux kernel to SIGKILL this process when its parent dies; False if unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent() -> None:
    from multiprocessing.connection import wait

    parent = multiprocessing.parent_process()
    if parent is None or parent.sentinel is None:
        return
    wait([parent.sentinel])  # returns once the parent has ended
    os._exit(1)


def init_worker(parent_pid: int, use_prctl: bool = True) -> None:
    """Initialise a pool worker: end with the parent, leave Ctrl-C to the parent.

    Parameters
    ----------
    parent_pid : int
        Process id of the parent (checked after ``prctl``: a parent that died before the
        call would otherwise go unnoticed).
    use_prctl : bool
        Use ``PR_SET_PDEATHSIG`` where available (False tests the portable fallback alone).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if use_prctl and _set_parent_death_signal() and os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=_watch_parent, name="parent-watch", daemon=True).start()


def make_pool(workers: int, *, use_prctl: bool = True) -> cf.ProcessPoolExecutor:
    """A spawn-context process pool whose workers end with this process.

    Parameters
    ----------
    workers : int
        Worker processes, >= 1.
    use_prctl : bool
        See :func:`init_worker`.
    """
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    # spawn: a clean interpreter per worker, no inherited MuJoCo or HDF5 state.
    return cf.ProcessPoolExecutor(
        max_workers=int(workers),
        mp_context=multiprocessing.get_context("spawn"),
        initializer=init_worker,
        initargs=(os.getpid(), use_prctl),
    )


def stop_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now, without waiting for them.

    Used when the parent gives up (an error, Ctrl-C): a running experiment's result would
    be thrown away anyway, and waiting for it can take as long as the experiment.
    """
    # The executor has no public way to end its workers before Python 3.14's
    # terminate_workers(); its process table is read before shutdown() clears it.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=10)
