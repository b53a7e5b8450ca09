"""Cost of the cold-plate noise model: identification and artificial vibration, same run.

Usage: ``python benchmarks/bench_noise_model.py [--seed 0] [--minutes 10]``

1. Identification of the noise-generating model from one 10 s, 20 kHz synthetic recording
   (``ident.noise_model.identify_noise_model``, thesis Listing B.19).
2. ``--minutes`` of artificial vibration at the model rate (Listing B.20) with the modal
   ``lfilter`` simulation of ``ident.statespace.simulate``, against the baseline of the
   same model run by ``scipy.signal.dlsim`` (a per-sample Python loop) on a 10 s slice,
   scaled to the same length; the ratio is printed.

Target: an hour of artificial vibration in under a minute on one core, so that long
shaker-table and closed-loop runs are never limited by the disturbance generator.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import signal

from cvip_sim.experiments import coldplate
from ident import noise_model as nm


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args()

    rec = coldplate.record(seed=args.seed)
    t0 = time.perf_counter()
    model = nm.identify_noise_model(rec.acceleration, rec.sample_rate)
    t_ident = time.perf_counter() - t0
    print(f"identification of 10 s at 20 kHz: {t_ident:.2f} s (G_n order {model.order})")

    n = round(args.minutes * 60 * model.sample_rate)
    t0 = time.perf_counter()
    x = model.generate(n, seed=args.seed + 1)
    t_gen = time.perf_counter() - t0
    assert x.shape == (n, 3)

    n_base = round(10 * model.sample_rate)
    u = np.random.default_rng(args.seed).standard_normal((n_base, 3))
    t0 = time.perf_counter()
    signal.dlsim((model.a, model.b, model.c, model.d, 1 / model.sample_rate), u)
    t_base = (time.perf_counter() - t0) * n / n_base

    per_hour = t_gen * 60 / args.minutes
    print(f"artificial vibration, {args.minutes:g} min at {model.sample_rate:g} Hz: {t_gen:.2f} s")
    print(f"  -> {per_hour:.1f} s per simulated hour (target < 60 s)")
    print(f"baseline scipy.signal.dlsim, same length (extrapolated from 10 s): {t_base:.2f} s")
    print(f"speed-up over the baseline: {t_base / t_gen:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
