"""Fault injection: a full disk, a crash inside HDF5, a kill at a random moment, read-only
outputs (issue 15).

What the tests check: nothing finished is lost (a resume simulates only what was not
stored), no worker outlives its parent, the resumed file equals the one an uninterrupted
run writes, and the command line reports the fault in one line.
"""

import contextlib
import errno
import fcntl
import os
import queue
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time

import h5py
import numpy as np
import pytest
from fault_helpers import read_only_dir, session_processes, wait_for_no_processes

import cvip_sim.experiments.campaign as campaign
import ident.campaign_resume as campaign_resume
import ident.campaign_writer as campaign_writer
from cvip_sim import cli
from cvip_sim.experiments.spec import CampaignSpec
from ident.atomic import check_writable
from ident.campaign_format import PARTIAL_SUFFIX
from ident.campaign_layout import experiment_path
from ident.campaign_writer import CampaignWriteError, CampaignWriter
from ident.data import iter_tree

SPEC = CampaignSpec(
    positions=(2, 9), phases=("all", "voice_coil"), seed=3, duration=0.3, settle=0.2
)
KEYS = SPEC.experiment_keys()


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The file of an uninterrupted run, which every resumed file must equal."""
    return campaign.run_campaign(SPEC, tmp_path_factory.mktemp("whole") / "w.h5", workers=1)


def _same_file(a, b, ignore=("@created",)):
    ta = [(k, v) for k, v in iter_tree(a) if not k.endswith(ignore)]
    tb = [(k, v) for k, v in iter_tree(b) if not k.endswith(ignore)]
    assert [k for k, _ in ta] == [k for k, _ in tb]
    for (k, va), (_, vb) in zip(ta, tb, strict=True):
        assert np.array_equal(np.asarray(va), np.asarray(vb)), k


def _partial(out):
    return out.with_name(out.name + PARTIAL_SUFFIX)


def _stored(out) -> set:
    """The experiments complete in ``out``'s partial file."""
    with CampaignWriter(out, campaign.campaign_meta(SPEC), overwrite=True) as w:
        return set(w.completed())


def _resume(out) -> set:
    """Finish the campaign at ``out``; return the experiments it had to simulate."""
    ran = set()

    def note(result):
        ran.add((result.experiment.position, result.experiment.phase))

    campaign.run_campaign(SPEC, out, workers=1, on_result=note)
    return ran


class _Stop(Exception):
    pass


def _stop_after(n):
    seen = []

    def on_result(result):
        seen.append(result)
        if len(seen) == n:
            raise _Stop

    return on_result


# -------------------------------------------------------------------------- full disk
def test_a_full_disk_stops_the_campaign_before_hdf5_writes(tmp_path, monkeypatch, capsys, whole):
    # The disk fills up after the first experiment. HDF5 never sees the failing write (it
    # would crash, see below); the command says so in one line, keeps what it had, and the
    # same command finishes the campaign once there is space again.
    spec_file = SPEC.save(tmp_path / "spec.json")
    out = tmp_path / "c.h5"
    argv = ["roving", "--spec", str(spec_file), "--out", str(out), "--workers", "1"]
    real_usage, real_store = campaign_resume.shutil.disk_usage, campaign._store
    stored = []

    def usage(path):
        return real_usage(path)._replace(free=0) if stored else real_usage(path)

    def store(writer, result, on_result):
        real_store(writer, result, on_result)
        stored.append((result.experiment.position, result.experiment.phase))

    monkeypatch.setattr(campaign_resume.shutil, "disk_usage", usage)
    monkeypatch.setattr(campaign, "_store", store)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    assert "0.0 MB free" in err[0], err
    assert f"the 1 finished experiments are kept in {_partial(out)}" in err[0], err
    assert _stored(out) == set(stored) and len(stored) == 1
    monkeypatch.undo()  # space freed
    assert cli.main(argv) == 0
    assert f"resuming 1 of {len(KEYS)} experiments" in capsys.readouterr().out
    _same_file(whole, out)


def test_a_write_error_inside_hdf5_is_reported_and_its_group_removed(tmp_path, monkeypatch, whole):
    out = tmp_path / "c.h5"
    real = campaign_writer._write_array
    calls = []

    def failing(group, name, *args, **kwargs):
        calls.append(name)
        if calls.count("u") == 2 and name == "y_rov":  # inside the second experiment
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(group, name, *args, **kwargs)

    monkeypatch.setattr(campaign_writer, "_write_array", failing)
    with pytest.raises(CampaignWriteError, match="No space left on device") as info:
        campaign.run_campaign(SPEC, out, workers=1)
    monkeypatch.undo()
    assert info.value.errno == errno.ENOSPC and info.value.hdf5_intact
    assert "\n" not in str(info.value)
    with h5py.File(_partial(out), "r") as f:  # the half-written group is gone
        assert experiment_path(KEYS[1][1], KEYS[1][0]) not in f
    assert _stored(out) == {KEYS[0]}
    assert _resume(out) == set(KEYS[1:])
    _same_file(whole, out)


# -------------------------------------------------------------------- damaged partials
def test_a_damaged_group_is_rewritten_and_the_rest_kept(tmp_path, whole):
    # A kill in the middle of HDF5's flush can leave a group whose object header is
    # garbage: h5py then raises KeyError on it and HDF5 cannot delete it. The resume
    # rebuilds the file from the intact groups and simulates the damaged one again.
    out = tmp_path / "c.h5"
    with pytest.raises(_Stop):
        campaign.run_campaign(SPEC, out, workers=1, on_result=_stop_after(2))
    with h5py.File(_partial(out), "r") as f:
        addr = h5py.h5o.get_info(f[experiment_path(KEYS[1][1], KEYS[1][0])].id).addr
    with open(_partial(out), "r+b") as fh:
        fh.seek(addr)
        fh.write(b"\xff" * 16)
    with CampaignWriter(out, campaign.campaign_meta(SPEC), overwrite=True) as w:
        assert w.repaired == (experiment_path(KEYS[1][1], KEYS[1][0]),)
        assert w.completed() == [KEYS[0]]
    assert _resume(out) == set(KEYS[1:])
    _same_file(whole, out)


# Lab-like data (no truth) for the writer on its own, shared by the test and its script.
_DATA = textwrap.dedent(
    """
    import numpy as np
    from ident.campaign_format import CampaignMeta
    from ident.experiment import RovingExperiment
    from ident.rigid_body import mount_frames

    META = CampaignMeta(sample_rate=1000.0, positions=(2, 3, 4), phases=("all",),
                        geometry=mount_frames(0.085, "table"), created="2026-01-01")

    def experiment(p):
        rng = np.random.default_rng(p)
        return RovingExperiment(
            u=rng.standard_normal((20000, 2)), y_ref=rng.standard_normal((20000, 3)),
            y_rov=rng.standard_normal((20000, 3)), position=p, phase="all")
    """
)
_CRASH = _DATA + textwrap.dedent(
    """
    import resource, signal, sys
    import ident.campaign_writer as cw

    cw.space_shortfall = lambda *args: None  # let HDF5 run into the limit itself
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), resource.RLIM_INFINITY))
    with cw.CampaignWriter(sys.argv[1], META) as w:
        for p in META.positions:
            w.write_experiment(experiment(p))
            print("stored", p, flush=True)
    """
)


@pytest.mark.slow
def test_a_crash_inside_an_hdf5_write_loses_nothing(tmp_path):
    # A write that fails inside HDF5 (the file-size limit here, with the writer's own
    # check switched off) takes h5py down (measured with HDF5 2.0 / h5py 3.16: SIGSEGV)
    # and leaves a link to an object never written. The resume keeps every experiment
    # stored before the crash and ends with the file of an uninterrupted write.
    script = tmp_path / "crash.py"
    script.write_text(_CRASH)
    out = tmp_path / "c.h5"
    run = subprocess.run(
        [sys.executable, str(script), str(out), "3000000"], capture_output=True, text=True
    )
    before = [int(line.split()[1]) for line in run.stdout.splitlines()]
    assert run.returncode != 0 and before and not out.exists(), run.stdout
    data: dict = {}
    exec(_DATA, data)
    with CampaignWriter(out, data["META"]) as w:
        assert [p for p, _ in w.completed()] == before
        for p in data["META"].positions:
            if not w.has(p, "all"):
                w.write_experiment(data["experiment"](p))
        w.finalize()
    reference = campaign_writer.write_campaign(
        tmp_path / "reference.h5",
        data["META"],
        [data["experiment"](p) for p in data["META"].positions],
    )
    _same_file(reference, out, ignore=())


def test_a_campaign_still_running_is_not_resumed_alongside(tmp_path):
    # HDF5 locks the file it writes; a second run must say so, not advise deleting it.
    data: dict = {}
    exec(_DATA, data)
    out = tmp_path / "c.h5"
    with CampaignWriter(out, data["META"]) as w:
        w.write_experiment(data["experiment"](2))
    with open(_partial(out), "rb") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # as the running writer holds it
        with pytest.raises(BlockingIOError, match="open in another process"):
            CampaignWriter(out, data["META"])
    with CampaignWriter(out, data["META"]) as w:
        assert w.completed() == [(2, "all")]


# ---------------------------------------------------------------- kills and processes
# Spawned workers import the parent's main module: keep it light (as the console script
# is), so that they reach their initializer, and its guards, within a fraction of a second.
_RUN = textwrap.dedent(
    """
    import sys

    def say(result):
        print("stored", result.experiment.position, result.experiment.phase, flush=True)

    if __name__ == "__main__":
        from cvip_sim.experiments.campaign import run_campaign
        from cvip_sim.experiments.spec import CampaignSpec

        spec = CampaignSpec.load(sys.argv[1])
        run_campaign(spec, sys.argv[2], workers=int(sys.argv[3]), on_result=say)
        print("done", flush=True)
    """
)


def _lines(stream, q):
    for line in stream:
        q.put(line.split())
    q.put(None)


@pytest.mark.slow
@pytest.mark.parametrize(("workers", "seed"), [(1, 1), (2, 2)])
def test_sigkill_at_a_random_moment_loses_nothing_and_leaves_no_process(
    tmp_path, whole, workers, seed
):
    rng = random.Random(seed)
    wait_for, delay = rng.randrange(len(KEYS)), rng.uniform(0.0, 0.5)
    script = tmp_path / "run.py"
    script.write_text(_RUN)
    out = tmp_path / "c.h5"
    proc = subprocess.Popen(
        [sys.executable, str(script), str(SPEC.save(tmp_path / "s.json")), str(out), str(workers)],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,  # the session id finds every process it starts
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(proc.stdout, lines), daemon=True).start()
    stored: set = set()
    try:
        while len(stored) < wait_for:
            line = lines.get(timeout=120)
            assert line is not None, "the campaign ended early"
            stored.add((int(line[1]), line[2]))
        # With a pool, kill only once its workers run (the parent, its workers, the
        # resource tracker): a kill before they start would test nothing.
        deadline = time.monotonic() + 120
        while workers > 1 and len(session_processes(proc.pid)) < workers + 2:
            assert time.monotonic() < deadline, session_processes(proc.pid)
            time.sleep(0.05)
        time.sleep(delay)
    finally:
        os.kill(proc.pid, signal.SIGKILL)  # the parent only: its workers must follow
        proc.wait()
        left = wait_for_no_processes(proc.pid, timeout=5)
    assert left == [], f"processes outlived the killed campaign: {left}"
    while (line := lines.get(timeout=10)) is not None:
        if line[0] == "stored":  # printed just before the kill
            stored.add((int(line[1]), line[2]))
    if out.exists():  # the kill came after the end
        _same_file(whole, out)
        return
    kept = _stored(out)
    assert stored <= kept, "a finished experiment was lost"
    assert _resume(out) == set(KEYS) - kept
    _same_file(whole, out)


_POOL = textwrap.dedent(
    """
    import sys, time

    if __name__ == "__main__":
        from cvip_sim.experiments.workers import make_pool

        pool = make_pool(2, use_prctl=sys.argv[1] == "1")
        futures = [pool.submit(time.sleep, 600) for _ in range(2)]
        print(" ".join(str(pid) for pid in pool._processes), flush=True)
        time.sleep(600)
    """
)


@pytest.mark.parametrize("use_prctl", [True, False], ids=["prctl-and-sentinel", "sentinel-only"])
def test_workers_end_with_their_parent(tmp_path, use_prctl):
    # Both guards on their own: PR_SET_PDEATHSIG, and the portable sentinel thread.
    script = tmp_path / "pool.py"
    script.write_text(_POOL)
    proc = subprocess.Popen(
        [sys.executable, str(script), "1" if use_prctl else "0"],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        workers = [int(pid) for pid in proc.stdout.readline().split()]
        assert len(workers) == 2
        time.sleep(1.0)  # the workers are busy in their task
        assert {pid for pid, _ in session_processes(proc.pid)} >= set(workers)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        left = wait_for_no_processes(proc.pid, timeout=5)
    assert left == [], f"workers outlived their parent: {left}"


def test_ctrl_c_in_the_workers_is_left_to_the_parent():
    from cvip_sim.experiments.workers import init_worker

    before = signal.getsignal(signal.SIGINT)
    try:
        init_worker(os.getppid(), use_prctl=False)  # no parent sentinel here: no thread
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


# ------------------------------------------------------------------ read-only outputs
def test_a_folder_made_read_only_at_the_end_keeps_everything(tmp_path, whole):
    # The final rename fails for real; every experiment is in the partial file, and the
    # next run, once the folder is writable, finishes without simulating anything.
    out = tmp_path / "out" / "c.h5"
    out.parent.mkdir()
    seen = []
    with contextlib.ExitStack() as stack:

        def last(result):
            seen.append(result)
            if len(seen) == len(KEYS):
                stack.enter_context(read_only_dir(out.parent))

        with pytest.raises(CampaignWriteError, match="every experiment is stored in"):
            campaign.run_campaign(SPEC, out, workers=1, on_result=last)
    assert _resume(out) == set()
    _same_file(whole, out)


def test_check_writable_names_the_problem(tmp_path):
    with (
        read_only_dir(tmp_path / "ro") as ro,
        pytest.raises(PermissionError, match=f"--out {ro}/x.h5: cannot write in {ro}"),
    ):
        check_writable(ro / "x.h5", name="--out")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        check_writable(tmp_path / "missing" / "x.h5")
    with pytest.raises(IsADirectoryError, match="is a directory"):
        check_writable(tmp_path)
    (tmp_path / "x.h5").write_bytes(b"")
    with pytest.raises(FileExistsError, match="exists"):
        check_writable(tmp_path / "x.h5", overwrite=False)
    assert check_writable(tmp_path / "x.h5") == tmp_path / "x.h5"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ro", "x.h5"]  # no probe left
