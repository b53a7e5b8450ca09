"""Design time of the non-causal shaker feedforward against the causal one (thesis 3-1).

Usage: ``python benchmarks/bench_noncausal_feedforward.py [--repeat 3] [--previous]``

On the default plant's voice-coil -> cold-plate linearisation (78 states) and the
identified cold-plate model ``G_n`` (11 states), prints the wall time of

- the baseline: the causal ``C_vc`` of :func:`shaker_feedforward` (Eq. 3-2 with the lag
  :data:`DELAY`: the same factorisations, one Stein solve for the bracket);
- the non-causal ``C_vc`` of :func:`shaker_feedforward_noncausal` (four two-sided
  products);
- with ``--previous``, the non-causal design with the previous product, which summed the
  four terms of each product and left the shared states to ``minimal_realization`` (about
  a minute on a loaded 2-core machine);

with the ratio to the baseline, the state counts and the worst reproduction error per
axis over 5-400 Hz (the pointwise optimum is 0.18 / 0.18 / 0.17 dB). Target: the
non-causal design within 3x the causal one. Measured with one BLAS thread: 0.22 s
against 0.21 s (x1.1, 96 + 85 states, 0.18 / 0.18 / 0.17 dB); the previous products
47 s (x222, 354 + 1328 states, 0.64 / 0.96 / 0.31 dB). Each figure is the best of
``--repeat`` interleaved runs (the machine is shared).
"""

from __future__ import annotations

import argparse
import time
from contextlib import contextmanager

import numpy as np

import cvip_sim.control.twosided as twosided
from cvip_sim.control import closed_loop as cl
from cvip_sim.control.disturbances import COLD_PLATE_OUTPUTS, coldplate_noise_model
from cvip_sim.control.feedforward import (
    reproduction_db,
    shaker_feedforward,
    shaker_feedforward_noncausal,
)
from cvip_sim.control.realization import minimal_realization
from cvip_sim.control.statespace import parallel, select, series
from cvip_sim.sim.linearize import linearize
from cvip_sim.sim.plant import Plant

U, Y = list(cl.VOICE_COIL_NAMES), list(COLD_PLATE_OUTPUTS)


def _previous_multiply(left, right):
    """The product before the states were merged: sum the terms, then minimal_realization."""
    p1, n1, p2, n2 = left.causal, left.anticausal, right.causal, right.anticausal
    a, b = twosided.split_adright(p1, n2), twosided.split_adleft(n1, p2)
    causal = minimal_realization(parallel(series(p1, p2), a.causal, b.causal))
    anti = minimal_realization(parallel(series(n2, n1), a.anticausal, b.anticausal))
    return twosided.TwoSided(
        twosided._rename(causal, right.input_labels, left.output_labels),
        twosided._rename(anti, left.output_labels, right.input_labels),
    )


@contextmanager
def _previous_products():
    current = twosided._multiply
    twosided._multiply = _previous_multiply
    try:
        yield
    finally:
        twosided._multiply = current


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--previous", action="store_true", help="also time the old product")
    args = parser.parse_args()
    plant = Plant()
    lin = select(linearize(plant, outputs=Y), inputs=U, outputs=Y)
    g_n = coldplate_noise_model(seed=0, sample_rate=plant.control_rate)
    f = np.geomspace(5.0, 400.0, 400)

    def causal():
        return shaker_feedforward(lin, g_n, u=U, y=Y)

    def noncausal():
        return shaker_feedforward_noncausal(lin, g_n, u=U, y=Y)

    def previous():
        with _previous_products():
            return noncausal()

    cases = {"causal (baseline)": causal, "non-causal": noncausal}
    if args.previous:
        cases["non-causal, previous products"] = previous
    best = dict.fromkeys(cases, np.inf)
    result = {}
    for _ in range(args.repeat):
        for name, run in cases.items():
            t0 = time.perf_counter()
            result[name] = run()
            best[name] = min(best[name], time.perf_counter() - t0)
    base = best["causal (baseline)"]
    for name, design in result.items():
        worst = np.max(np.abs(reproduction_db(lin, design, g_n, f, u=U, y=Y)), axis=0)
        if hasattr(design, "anticausal"):
            states = f"{design.causal.nstates} + {design.anticausal.nstates}"
        else:
            states = f"{design.nstates}"
        print(
            f"{name:32s} {best[name]:7.2f} s  x{best[name] / base:5.1f}  states {states:>11s}"
            f"  worst dB x/y/z {worst[0]:.2f} / {worst[1]:.2f} / {worst[2]:.2f}"
        )


if __name__ == "__main__":
    main()
