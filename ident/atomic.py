"""Atomic file writes: a temporary name in the target's directory, then ``os.replace``.

Every writer that must never leave a half-written file under its final name writes
through :func:`atomic_target`: in ``ident`` the noise-model and roving-model files
(:mod:`ident.npzfile`), in ``cvip_sim`` spec files, closed-loop runs and controllers
(they import it from here). It lives in ``ident`` because ``ident`` must not
import ``cvip_sim``. Campaign datasets grow under ``<path>.partial`` instead, so that an
interrupted campaign can be resumed (:mod:`ident.campaign_writer`).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_target"]


@contextmanager
def atomic_target(path: str | os.PathLike[str], *, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path``.

    Parameters
    ----------
    path : path-like
        The final file name.
    suffix : str
        Suffix of the temporary name (``".npz"`` for ``numpy.savez``, which would
        otherwise append one).

    On any exception inside the block the temporary file is removed and ``path`` is left
    as it was.
    """
    target = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
