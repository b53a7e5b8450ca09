"""Refinement (:func:`ident.refine.refine_roving`) next to the unrefined identification.

Issue 16's acceptance: a thesis-scale model (J = 13, n = 60, m = 6, l0 = 6, lj = 3,
40 s per experiment) refined in under 5 minutes on 2 cores. The defaults are that size
and ``--method gauss-newton`` (analytic normal equations, :mod:`ident.refine_gn`,
memory ``p^2``). With ``--method trf`` the finite-difference Jacobian is held as a
sparse matrix whose ``A`` and ``B`` columns are dense, so its memory is printed first
and a run above ``--max-gb`` is refused (15.7 GB at thesis scale).

    .venv/bin/python benchmarks/bench_refine.py                       # thesis scale
    .venv/bin/python benchmarks/bench_refine.py -J 4 -n 12 -m 3 --l0 3 --lj 2 --seconds 4
    .venv/bin/python benchmarks/bench_refine.py -J 4 -n 12 -m 3 --l0 3 --lj 2 --seconds 4 \
        --method both       # both methods on the same data, times and costs side by side

Prints the time of ``identify_roving`` (the baseline, same process), of the refinement,
their ratio, and the lowest/mean validation VAF before and after.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from ident import RovingExperiment, identify_roving, lsim
from ident.refine import refine_roving


def _system(n: int, m: int, lv: int, rng: np.random.Generator):
    """A random stable modal system, lightly damped pairs (a structure's dynamics)."""
    a = np.zeros((n, n))
    for k in range(0, n - 1, 2):
        rho, th = rng.uniform(0.95, 0.995), rng.uniform(0.05, 2.5)
        a[k : k + 2, k : k + 2] = rho * np.array(
            [[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]]
        )
    if n % 2:
        a[-1, -1] = 0.9
    t = rng.standard_normal((n, n)) + 3 * np.eye(n)
    a = np.linalg.solve(t, a @ t)
    return a, rng.standard_normal((n, m)), rng.standard_normal((lv, n)), np.zeros((lv, m))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-J", type=int, default=13, help="experiments (roving positions)")
    p.add_argument("-n", type=int, default=60, help="model order")
    p.add_argument("-m", type=int, default=6, help="inputs")
    p.add_argument("--l0", type=int, default=6, help="reference outputs")
    p.add_argument("--lj", type=int, default=3, help="roving outputs per experiment")
    p.add_argument("--seconds", type=float, default=40.0, help="record length")
    p.add_argument("--fs", type=float, default=1000.0, help="sample rate, Hz")
    p.add_argument("-s", type=int, default=0, help="block rows (default: 2 n / l0 + 2)")
    p.add_argument("--noise", type=float, default=0.01, help="output noise, relative")
    p.add_argument("--max-nfev", type=int, default=10)
    p.add_argument("--max-gb", type=float, default=4.0, help="refuse larger Jacobians")
    p.add_argument("--method", choices=["gauss-newton", "trf", "both"], default="gauss-newton")
    p.add_argument(
        "--weighting",
        choices=["output", "channel"],
        default="output",
        help="refine_roving's weighting (default output: every virtual output weighs the same)",
    )
    args = p.parse_args()
    rng = np.random.default_rng(0)
    lv = args.l0 + args.J * args.lj
    a, b, c, d = _system(args.n, args.m, lv, rng)
    n_samples = int(args.seconds * args.fs)
    n_train = 2 * n_samples // 3
    rows = n_train * args.J * (args.l0 + args.lj)
    dense = args.n + args.n * args.m
    gb = rows * dense * 12 / 1e9  # CSR: 8-byte value + 4-byte index per entry
    print(
        f"J = {args.J}, n = {args.n}, m = {args.m}, l0 = {args.l0}, lj = {args.lj}, "
        f"{n_samples} samples ({n_train} training): Jacobian {rows} x >= {dense} dense "
        f"columns, >= {gb:.2f} GB"
    )
    methods = ["gauss-newton", "trf"] if args.method == "both" else [args.method]
    if "trf" in methods and gb > args.max_gb:
        raise SystemExit(
            f"the sparse finite-difference Jacobian needs >= {gb:.1f} GB (> --max-gb "
            f"{args.max_gb}): not run (see ident/refine.py, Jacobian)"
        )
    u = rng.standard_normal((n_samples, args.m))
    exps = []
    for j in range(args.J):
        r = np.r_[0 : args.l0, args.l0 + j * args.lj : args.l0 + (j + 1) * args.lj]
        y = lsim(a, b, c[r], d[r], u, rng.standard_normal(args.n))
        y = y + args.noise * y.std(axis=0) * rng.standard_normal(y.shape)
        exps.append(
            RovingExperiment(
                u=u,
                y_ref=y[:, : args.l0],
                y_rov=y[:, args.l0 :],
                position=j + 2,
                sample_rate=args.fs,
            )
        )
    train = [e.segment(0, n_train) for e in exps]
    valid = [e.segment(n_train, n_samples) for e in exps]
    s = args.s or 2 * args.n // args.l0 + 2
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = identify_roving(train, order=args.n, s=s)
    t_ident = time.perf_counter() - t0
    print(f"identify_roving (baseline): {t_ident:.2f} s")
    for method in methods:
        t0 = time.perf_counter()
        result = refine_roving(
            model, train, valid, max_nfev=args.max_nfev, method=method, weighting=args.weighting
        )
        t_refine = time.perf_counter() - t0
        print(
            f"refine_roving ({method}, {args.weighting} weighting): {t_refine:.2f} s = "
            f"{t_refine / t_ident:.1f} x the baseline, {result.n_parameters} parameters, "
            f"{result.iterations} iterations, "
            f"{result.n_evaluations} evaluations ({result.message}), training cost "
            f"{result.cost_history[0]:.6g} -> {result.cost_history[-1]:.6g}"
        )
        print(
            f"  validation VAF lowest {result.start_vaf.min():.2f} -> "
            f"{np.nanmin(result.refined_vaf):.2f} %, mean {result.start_vaf.mean():.2f} -> "
            f"{np.nanmean(result.refined_vaf):.2f} %; returned {result.returned}: "
            f"{result.reason}"
        )


if __name__ == "__main__":
    main()
