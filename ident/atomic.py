"""Atomic file writes: a temporary name in the target's directory, then ``os.replace``.

Every writer that must never leave a half-written file under its final name writes
through :func:`atomic_target`: in ``ident`` the noise-model and roving-model files
(:mod:`ident.npzfile`), in ``cvip_sim`` spec files, closed-loop runs and controllers
(they import it from here). It lives in ``ident`` because ``ident`` must not
import ``cvip_sim``. Campaign datasets grow under ``<path>.partial`` instead, so that an
interrupted campaign can be resumed (:mod:`ident.campaign_writer`).

:func:`check_writable` is the check every command makes on its output paths before a
long computation, so that an unwritable path fails at once instead of after the work.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_target", "check_writable"]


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


def check_writable(
    path: str | os.PathLike[str], *, name: str = "output", overwrite: bool = True
) -> Path:
    """Check, before a long computation, that a file can be written at ``path``.

    A command that computes for minutes and then finds it cannot write its result loses
    the computation; every command calls this on its output paths first. The check
    creates and removes a temporary file in the target directory: permission bits alone
    do not tell (a read-only mount, an immutable directory, ACLs, root).

    Parameters
    ----------
    path : path-like
        The file to be written (it need not exist).
    name : str
        What the path is, for the message (``"--out"``).
    overwrite : bool
        Whether an existing file at ``path`` may be replaced.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    FileNotFoundError
        If the directory does not exist.
    NotADirectoryError, IsADirectoryError
        If the directory is a file, or ``path`` is a directory.
    FileExistsError
        If ``path`` exists and ``overwrite`` is False.
    PermissionError
        If no file can be created in the directory.
    """
    target = Path(path)
    parent = target.parent
    if target.is_dir():
        raise IsADirectoryError(f"{name} {target} is a directory, not a file")
    if not parent.exists():
        raise FileNotFoundError(f"{name} {target}: directory {parent} does not exist")
    if not parent.is_dir():
        raise NotADirectoryError(f"{name} {target}: {parent} is not a directory")
    if target.exists() and not overwrite:
        raise FileExistsError(f"{name} {target} exists")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".probe", dir=parent)
    except OSError as exc:
        raise PermissionError(
            f"{name} {target}: cannot write in {parent} ({exc.strerror or exc})"
        ) from None
    os.close(fd)
    os.unlink(probe)
    return target
