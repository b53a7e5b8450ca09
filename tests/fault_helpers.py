"""Helpers of the fault-injection tests: read-only directories and left-over processes."""

import os
import shutil
import signal
import stat
import subprocess
import time
from contextlib import contextmanager, suppress
from pathlib import Path


@contextmanager
def read_only_dir(path: Path):
    """Make the directory ``path`` read-only for this process while the block runs.

    Permission bits do not stop root, so as root the directory is made immutable with
    ``chattr +i`` (which stops root too); the mode bits are enough for anyone else.
    """
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() == 0:
        if shutil.which("chattr") is None:
            import pytest

            pytest.skip("running as root without chattr: no directory can be made read-only")
        subprocess.run(["chattr", "+i", str(path)], check=True)
        try:
            yield path
        finally:
            subprocess.run(["chattr", "-i", str(path)], check=True)
    else:
        mode = path.stat().st_mode
        path.chmod(stat.S_IRUSR | stat.S_IXUSR)
        try:
            yield path
        finally:
            path.chmod(mode)


def session_processes(sid: int) -> list[tuple[int, str]]:
    """Live (not zombie) processes of session ``sid``, as (pid, command line)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue  # ended while we looked
        state, session = fields[0], int(fields[3])
        if session == sid and state != "Z":
            found.append((int(entry.name), cmd.strip()))
    return found


def wait_for_no_processes(sid: int, timeout: float) -> list[tuple[int, str]]:
    """Poll until session ``sid`` has no live process; return what is left at the timeout.

    What is left is then killed (by process id: they are the test's own), so that a
    failing test leaves no orphan behind either.
    """
    deadline = time.monotonic() + timeout
    left = session_processes(sid)
    while left and time.monotonic() < deadline:
        time.sleep(0.05)
        left = session_processes(sid)
    for pid, _ in left:
        with suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    return left
