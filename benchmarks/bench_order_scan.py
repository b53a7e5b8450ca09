"""Cost of the order scan (issue 14 item 3): one compression and one SVD for all orders.

Two ratios against in-process baselines, interleaved, best of ``--rounds``:

1. Merging at every order 1..K: :class:`ident.merge_scan.MergeBasis` (SVD once, sliced per
   order) next to :func:`ident.merge.merge` called per order (SVD per order).
2. The whole scan, :func:`ident.order_selection.scan_orders` over 1..K, next to the naive
   loop a user would write: ``identify_roving(train, order=k)`` for every ``k`` and a
   validation on the held-out part (compression, merge and (B, D) per order).

Case: random system n = 8, m = 2, l0 = 3, lj = 2, J = 4 experiments of 6000 samples,
s = 15, Algorithm 1 for (B, D), orders 1..K (K = 20 by default).

Usage::

    python benchmarks/bench_order_scan.py [--orders K] [--rounds R]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

# One BLAS thread unless the caller says otherwise: on a shared 2-core machine threaded
# BLAS on these small matrices oversubscribes and is 10-100x slower (measured).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402 (after the thread settings)


def _best(fn, rounds: int) -> float:
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--orders", type=int, default=20)
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from ident_systems import campaign

    from ident import identify_roving
    from ident.compress import compress
    from ident.merge import merge
    from ident.merge_scan import MergeBasis
    from ident.order_selection import scan_orders

    warnings.simplefilter("ignore")
    rng = np.random.default_rng(0)
    _, exps = campaign(8, 2, 3, 2, 4, 6000, rng, noise=0.02)
    s, orders = 15, list(range(1, args.orders + 1))
    ys = [np.hstack([e.y_ref, e.y_rov]) for e in exps]
    data = compress(exps[0].u, ys, s, 3)

    def per_order() -> None:
        for k in orders:
            merge(data, k, "IIb")

    def sliced() -> None:
        basis = MergeBasis(data, "IIb")
        for k in orders:
            basis.os_ord(k)

    n_fit = 6000 - round(0.25 * 6000)
    train = [e.segment(0, n_fit) for e in exps]
    held = [e.segment(n_fit, 6000) for e in exps]

    def naive() -> None:
        for k in orders:
            identify_roving(train, order=k, s=s, bd="compressed", weights=None).vaf(held)

    def scan() -> None:
        scan_orders(exps[0].u, ys, 3, s=s, positions=[2, 3, 4, 5], bd="compressed", orders=orders)

    t_per, t_sliced, t_naive, t_scan = [], [], [], []
    for _ in range(args.rounds):  # interleaved, so that load changes hit both sides
        t_per.append(_best(per_order, 1))
        t_sliced.append(_best(sliced, 1))
        t_naive.append(_best(naive, 1))
        t_scan.append(_best(scan, 1))
    a, b, c, d = min(t_per), min(t_sliced), min(t_naive), min(t_scan)
    print(f"merge at orders 1..{orders[-1]}: per order {a:.3f} s, one SVD {b:.3f} s, {a / b:.1f}x")
    print(f"order scan 1..{orders[-1]}: naive loop {c:.2f} s, scan_orders {d:.2f} s, {c / d:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
