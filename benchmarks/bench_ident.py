"""Speed and memory of ``ident`` PO-MOESP, next to SIPPY's MOESP (issue 3 targets).

Case 1: one experiment, n = 12, m = 6, l = 9, N = 40000, s = 75: ``ident.po_moesp`` next
to SIPPY's MOESP (package ``sippy_unipi``, imported only if installed; install it in a
separate venv, e.g. ``/work/venv-bench/bin/pip install sippy_unipi``, and run this
script with that venv's python). Target: >= 10x faster, <= 1/3 of the memory, equal or
better validation VAF.

Case 2: thesis scale, J = 13 roving experiments, n = 60, s = 150, m = 6, l0 = 6, lj = 3,
N = 40000 each: ``identify_roving`` with merge IIb and (B, D) by Algorithm 1 and by
Algorithm 2 (target < 60 s each, issue 14), peak memory < 4 GiB for both.

Case 3 (issue 14): Algorithm 2 (``bd="regression"``) against Algorithm 1
(``bd="compressed"``) in ``po_moesp`` on the system of case 1 at N = 10k / 40k / 160k
(``--quick``: 10k / 40k), and against the Algorithm 2 it replaced (one R factor per
output channel, regressors one sample at a time: ``tests/ident_reference.py``) run in the
same process. The three are interleaved and the best of ``--rounds`` rounds is kept, so
the ratios hold under load; peak memory comes from one extra traced run each. The
validation step (x0 estimate and simulation) is timed the same way against the
per-sample versions. Targets: Algorithm 2 within 1.5x of Algorithm 1, peak memory flat
in N.

Case 1 measures wall time without tracing and peak memory with ``tracemalloc`` (numpy
reports its buffers to it) in a second run; case 2 (minutes) does one traced run.
Validation uses the same x0 estimate and simulation (``ident.simulate``) for every model.

Usage::

    python benchmarks/bench_ident.py [--case 1|2|3|all] [--quick] [--rounds R]
                                     [--blas-threads K]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc
import warnings


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--case", choices=["1", "2", "3", "all"], default="all")
    p.add_argument("--quick", action="store_true", help="case 3 at N = 10k and 40k only")
    p.add_argument("--rounds", type=int, default=3, help="case 3: rounds, best kept")
    p.add_argument(
        "--blas-threads",
        type=int,
        default=None,
        help="set OPENBLAS/OMP/MKL thread counts before numpy is imported",
    )
    return p.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None and ARGS.blas_threads:
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(ARGS.blas_threads)

import numpy as np  # noqa: E402

try:
    import ident
except ImportError:  # run from a venv without the project installed
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import ident.pomoesp  # noqa: E402
from ident import RovingExperiment, identify_roving, po_moesp  # noqa: E402
from ident.simulate import estimate_x0, lsim, vaf  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from ident_reference import bd_regression_loop, estimate_x0_loop, lsim_loop  # noqa: E402

try:
    from sippy_unipi import system_identification as sippy_identification
except ImportError:
    sippy_identification = None


def random_system(n, m, l, rng, radius=(0.5, 0.97)):
    """Random stable (A, B, C, D): complex pairs and real poles, random basis."""
    a0 = np.zeros((n, n))
    k = 0
    while k < n:
        r = rng.uniform(*radius)
        if n - k >= 2:
            th = rng.uniform(0.05, 3.0)
            a0[k : k + 2, k : k + 2] = r * np.array(
                [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
            )
            k += 2
        else:
            a0[k, k] = r
            k += 1
    t = rng.standard_normal((n, n)) + 3 * np.eye(n)
    a = np.linalg.solve(t, a0 @ t)
    return a, rng.standard_normal((n, m)), rng.standard_normal((l, n)), rng.standard_normal((l, m))


def measure(fn, *args, separate: bool = True, **kwargs):
    """(result, wall seconds, peak traced MiB).

    ``separate``: one untraced run for the time and a traced run for the memory;
    otherwise a single traced run gives both (tracing costs little for code that
    allocates few, large arrays; the time is then a slight overestimate).
    """
    wall = None
    if separate:
        t0 = time.perf_counter()
        result = fn(*args, **kwargs)
        wall = time.perf_counter() - t0
        del result
    tracemalloc.start()
    t0, c0 = time.perf_counter(), time.process_time()
    result = fn(*args, **kwargs)
    traced_wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    print(
        f"    [{getattr(fn, '__name__', 'run')}: traced run {traced_wall:.1f} s wall, "
        f"{cpu:.1f} s CPU; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores]"
    )
    return result, (traced_wall if wall is None else wall), peak


def validation_vaf(a, b, c, d, u, y):
    x0 = estimate_x0(a, b, c, d, u, y)
    return vaf(y, lsim(a, b, c, d, u, x0))


def case_1() -> None:
    print("== Case 1: one experiment, n=12, m=6, l=9, N=40000, s=75 ==")
    rng = np.random.default_rng(2017)
    n, m, l, n_train, n_val, s = 12, 6, 9, 40000, 20000, 75
    a, b, c, d = random_system(n, m, l, rng)
    u = rng.standard_normal((n_train + n_val, m))
    y0 = lsim(a, b, c, d, u, rng.standard_normal(n))
    y = y0 + 0.05 * y0.std(axis=0) * rng.standard_normal(y0.shape)
    ut, yt, uv, yv = u[:n_train], y[:n_train], u[n_train:], y[n_train:]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, t_id, m_id = measure(po_moesp, ut, yt, s, n)
    v_id = validation_vaf(res.A, res.B, res.C, res.D, uv, yv)
    print(
        f"ident.po_moesp : {t_id:8.2f} s  peak {m_id:8.1f} MiB  VAF min/mean "
        f"{v_id.min():6.2f} / {v_id.mean():6.2f} %"
    )
    if sippy_identification is None:
        print(
            "SIPPY (sippy_unipi) is not installed in this environment: no baseline. "
            "Install it in a separate venv and run this script with that python."
        )
        return

    def run_sippy():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return sippy_identification(
                yt.T, ut.T, "MOESP", SS_fixed_order=n, SS_f=s, SS_D_required=True
            )

    sp, t_sp, m_sp = measure(run_sippy)
    v_sp = validation_vaf(
        np.asarray(sp.A), np.asarray(sp.B), np.asarray(sp.C), np.asarray(sp.D), uv, yv
    )
    print(
        f"SIPPY MOESP    : {t_sp:8.2f} s  peak {m_sp:8.1f} MiB  VAF min/mean "
        f"{v_sp.min():6.2f} / {v_sp.mean():6.2f} %"
    )
    print(
        f"ratios         : {t_sp / t_id:6.1f}x faster (target >= 10), memory "
        f"{m_id / m_sp:.3f} of SIPPY's (target <= 0.333), VAF mean "
        f"{v_id.mean() - v_sp.mean():+.2f} points"
    )


def case_2() -> None:
    print("== Case 2: thesis scale, J=13, n=60, s=150, m=6, l0=6, lj=3, N=40000 ==")
    rng = np.random.default_rng(2)
    n, m, l0, lj, n_exp, n_train, n_val, s = 60, 6, 6, 3, 13, 40000, 20000, 150
    lv = l0 + n_exp * lj
    a, b, c, d = random_system(n, m, lv, rng, radius=(0.6, 0.995))
    u = rng.standard_normal((n_train + n_val, m))
    train, valid = [], []
    for j in range(n_exp):
        rows = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
        y0 = lsim(a, b, c[rows], d[rows], u, rng.standard_normal(n))
        y = y0 + 0.02 * y0.std(axis=0) * rng.standard_normal(y0.shape)
        e = RovingExperiment(u=u, y_ref=y[:, :l0], y_rov=y[:, l0:], position=j + 2)
        train.append(e.segment(0, n_train))
        valid.append(e.segment(n_train, n_train + n_val))
    del y, y0
    limits = {"compressed": 60.0, "regression": 60.0}  # issue 14: both under a minute
    for bd in ("compressed", "regression"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model, wall, peak = measure(
                identify_roving, train, order=n, s=s, merge="IIb", bd=bd, separate=False
            )
        v = model.vaf(valid)
        ok_t = "ok" if wall < limits[bd] else "MISSED"
        ok_m = "ok" if peak < 4096 else "MISSED"
        print(
            f"IIb + bd={bd:<10}: {wall:7.1f} s (limit {limits[bd]:.0f} s, {ok_t})  peak "
            f"{peak:7.1f} MiB (limit 4096, {ok_m})  validation VAF min/mean "
            f"{v.min():6.2f} / {v.mean():6.2f} %  [{model.compression}]"
        )


def _peak(fn, *args, **kwargs) -> float:
    """Peak traced MiB of one run."""
    tracemalloc.start()
    fn(*args, **kwargs)
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return peak


def _old_algorithm_2(u, y, s, n):
    """``po_moesp(bd="regression")`` with the per-channel, per-sample Algorithm 2."""
    new = ident.pomoesp.bd_regression
    ident.pomoesp.bd_regression = bd_regression_loop
    try:
        return po_moesp(u, y, s, n, bd="regression")
    finally:
        ident.pomoesp.bd_regression = new


def _best_of(rounds: int, runs: dict) -> dict:
    """Best wall time of every run, the runs interleaved round by round."""
    best = dict.fromkeys(runs, np.inf)
    for _ in range(rounds):
        for name, fn in runs.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def _case_3_row(u, y, s, n, rounds) -> None:
    """One line of case 3: times, peaks and their ratios at ``N = len(u)``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = {
            "alg1": lambda: po_moesp(u, y, s, n, bd="compressed"),
            "alg2": lambda: po_moesp(u, y, s, n, bd="regression"),
            "old2": lambda: _old_algorithm_2(u, y, s, n),
        }
        best = _best_of(rounds, runs)
        peak = {name: _peak(fn) for name, fn in runs.items()}
        new, old = runs["alg2"](), runs["old2"]()
    a, b, c, d = new.A, new.B, new.C, new.D

    def old_validation(a, b, c, d):
        return vaf(y, lsim_loop(a, b, c, d, u, estimate_x0_loop(a, b, c, d, u, y)))

    # the replaced code on its own model: the validation VAF must agree to rounding
    v_diff = np.abs(
        validation_vaf(a, b, c, d, u, y) - old_validation(old.A, old.B, old.C, old.D)
    ).max()
    val = _best_of(
        rounds,
        {
            "new": lambda: validation_vaf(a, b, c, d, u, y),
            "old": lambda: old_validation(a, b, c, d),
        },
    )
    print(
        f"{u.shape[0]:>7} | {best['alg1']:7.2f} {best['alg2']:7.2f} {best['old2']:7.2f} | "
        f"{best['alg2'] / best['alg1']:5.2f} {best['alg2'] / best['old2']:6.3f} | "
        f"{peak['alg1']:8.1f} {peak['alg2']:8.1f} {peak['old2']:8.1f} | "
        f"{peak['alg2'] / peak['alg1']:5.2f} {peak['alg2'] / peak['old2']:6.3f} | "
        f"{v_diff:9.1e} | {val['new']:8.3f} {val['old']:7.3f} {val['new'] / val['old']:6.3f}",
        flush=True,
    )


def case_3(quick: bool, rounds: int) -> None:
    sizes = (10_000, 40_000) if quick else (10_000, 40_000, 160_000)
    print(
        f"== Case 3: Algorithm 2 vs 1, n=12, m=6, l=9, s=75, N={sizes}, best of {rounds} "
        "interleaved rounds ==",
        flush=True,
    )
    rng = np.random.default_rng(2017)
    n, m, l, s = 12, 6, 9, 75
    a, b, c, d = random_system(n, m, l, rng)
    u_all = rng.standard_normal((max(sizes), m))
    y_all = lsim(a, b, c, d, u_all, rng.standard_normal(n))
    y_all += 0.05 * y_all.std(axis=0) * rng.standard_normal(y_all.shape)
    head = (
        f"{'N':>7} | {'alg1 s':>7} {'alg2 s':>7} {'old2 s':>7} | {'2/1':>5} {'2/old':>6} | "
        f"{'alg1 MiB':>8} {'alg2 MiB':>8} {'old2 MiB':>8} | {'2/1':>5} {'2/old':>6} | "
        f"{'VAF 2-old':>9} | {'valid. s':>8} {'old':>7} {'ratio':>6}"
    )
    print(head)
    for size in sizes:
        _case_3_row(u_all[:size], y_all[:size], s, n, rounds)
    print(
        "ratios: 2/1 = new Algorithm 2 over Algorithm 1 (target <= 1.5), 2/old = new over "
        "the replaced Algorithm 2; 'valid.' = x0 estimate + simulation, new vs per-sample"
    )


if __name__ == "__main__":
    print(
        f"numpy {np.__version__}, BLAS threads env: "
        f"{os.environ.get('OPENBLAS_NUM_THREADS', 'default')}, cpus {os.cpu_count()}"
    )
    if ARGS.case in ("1", "all"):
        case_1()
    if ARGS.case in ("3", "all"):
        case_3(ARGS.quick, ARGS.rounds)
    if ARGS.case in ("2", "all"):
        case_2()
