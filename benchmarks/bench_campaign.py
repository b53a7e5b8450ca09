"""Wall time, peak memory and parallel speed-up of a roving campaign, same run.

Usage: ``python benchmarks/bench_campaign.py [--duration 60] [--positions 2-14]
[--speedup-experiments 4]``

1. Baseline for the speed-up: ``--speedup-experiments`` experiments of the campaign run
   with one worker, then the same experiments with one worker per core (a fresh file each).
2. The whole campaign (default: the thesis scale, 13 positions x 3 phases x 60 s) with one
   worker per core, into a fresh file.

Peak memory is the largest sum of resident set sizes over this process and its workers,
sampled every 50 ms (psutil, from the ``bench`` extra). Target: the thesis-scale campaign
in under 4 minutes and under 2 GiB on a 2-core machine.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import psutil

from cvip_sim.experiments.campaign import run_campaign
from cvip_sim.experiments.spec import CampaignSpec, parse_positions


class PeakRSS:
    """Sample the total RSS of this process tree in a background thread."""

    def __init__(self, period: float = 0.05) -> None:
        self.period = period
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        me = psutil.Process()
        while not self._stop.is_set():
            total = 0
            for p in [me, *me.children(recursive=True)]:
                with contextlib.suppress(psutil.Error):
                    total += p.memory_info().rss
            self.peak = max(self.peak, total)
            time.sleep(self.period)

    def __enter__(self) -> PeakRSS:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _timed_run(spec: CampaignSpec, workers: int, folder: Path, name: str) -> tuple[float, int]:
    with PeakRSS() as mem:
        t0 = time.perf_counter()
        run_campaign(spec, folder / name, workers=workers, progress=False)
        wall = time.perf_counter() - t0
    return wall, mem.peak


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="seconds per phase")
    parser.add_argument("--positions", default="2-14", help="roving positions")
    parser.add_argument("--speedup-experiments", type=int, default=4)
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    spec = CampaignSpec(positions=parse_positions(args.positions), duration=args.duration)
    n = len(spec.experiment_keys())
    simulated = n * (spec.duration + spec.settle)
    print(f"cores: {cores}; campaign: {n} experiments, {simulated:.0f} s simulated")

    k = max(1, min(args.speedup_experiments, n))
    # Whole positions, so the subset needs as few plant builds as the full campaign does.
    sub = replace(spec, positions=spec.positions[: max(1, k // len(spec.phases))])
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        w1, m1 = _timed_run(sub, 1, folder, "one.h5")
        wn, mn = _timed_run(sub, cores, folder, "many.h5")
        ns = len(sub.experiment_keys())
        print(f"speed-up subset ({ns} experiments): 1 worker {w1:.1f} s ({m1 / 2**20:.0f} MiB)")
        print(f"  {cores} workers {wn:.1f} s ({mn / 2**20:.0f} MiB); speed-up {w1 / wn:.2f}x")
        wall, peak = _timed_run(spec, cores, folder, "campaign.h5")
        size = (folder / "campaign.h5").stat().st_size
    print(f"full campaign, {cores} workers: {wall:.1f} s wall ({simulated / wall:.1f}x real time)")
    print(f"  peak RSS {peak / 2**30:.2f} GiB; file {size / 2**20:.0f} MiB")
    print(f"  ratio to target: time {wall / 240:.2f} of 4 min, memory {peak / 2**31:.2f} of 2 GiB")
    est = w1 / len(sub.experiment_keys()) * n
    print(f"  ratio to the 1-worker estimate of the same campaign ({est:.0f} s): {wall / est:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
