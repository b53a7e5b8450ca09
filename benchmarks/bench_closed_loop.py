"""Per-sample overhead of the closed-loop runner over bare ``Plant.step``.

Usage: ``python benchmarks/bench_closed_loop.py [--seconds 2] [--repeat 3] [--states 200]``

Prints the wall time per control sample of

- the baseline: a Python loop of ``Plant.step`` with fixed inputs (the plant's own cost:
  ten converter samples of ``mj_step`` and the streaming signal chain);
- :func:`cvip_sim.control.closed_loop.run_closed_loop` with a 3-state IFF controller;
- the same with a random stable ``--states``-state controller (the size of a Wiener
  design on the true linearisation);
- both again against a stub plant that returns a fixed sample: the runner's own cost per
  sample without physics (robust to the load of a shared machine);

and the runner's overhead per sample (runner minus baseline) and ratio to the baseline.
Target: overhead below 10 % of the plant's step. Each figure is the best of ``--repeat``
interleaved runs (the machine is shared).
"""

from __future__ import annotations

import argparse
import time

import control
import numpy as np

from cvip_sim.control import closed_loop as cl
from cvip_sim.control.iff import leaky_iff
from cvip_sim.sim.plant import Plant


def _random_controller(n: int, seed: int = 0) -> control.StateSpace:
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    a = q @ np.diag(rng.uniform(0.5, 0.99, n)) @ q.T
    b = 1e-3 * rng.standard_normal((n, 3))
    c = 1e-3 * rng.standard_normal((3, n))
    return control.ss(
        a,
        b,
        c,
        np.zeros((3, 3)),
        1e-3,
        inputs=list(cl.SENSOR_NAMES),
        outputs=list(cl.ACTUATOR_NAMES),
    )


class _StubPlant:
    """Answers like a Plant without physics: the runner's own per-sample cost alone."""

    def __init__(self, plant: Plant) -> None:
        self.control_rate = plant.control_rate
        self.input_low, self.input_high = plant.input_low, plant.input_high
        self.ref_names, self.ref_units = plant.ref_names, plant.ref_units
        self._sample = plant.reset(seed=0)

    def reset(self, seed=None):
        return self._sample

    def step(self, u):
        return self._sample


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--states", type=int, default=200)
    args = parser.parse_args()
    plant = Plant()
    dist = cl.noise_disturbance(args.seconds, rms=0.05, seed=0)
    n = dist.n_samples
    iff = leaky_iff(1e4)
    big = _random_controller(args.states)

    def baseline() -> float:
        plant.reset(seed=1)
        u = np.zeros(6)
        t = time.perf_counter()
        for k in range(n - 1):
            u[:3] = dist.vc[k]
            plant.step(u)
        return (time.perf_counter() - t) / (n - 1)

    def runner(k) -> float:
        t = time.perf_counter()
        cl.run_closed_loop(plant, k, dist, seed=1)
        return (time.perf_counter() - t) / (n - 1)

    stub = _StubPlant(plant)

    def loop_only(k) -> float:
        t = time.perf_counter()
        cl.run_closed_loop(stub, k, dist, seed=1)
        return (time.perf_counter() - t) / (n - 1)

    best = {
        "baseline": np.inf,
        "iff": np.inf,
        "big": np.inf,
        "stub_iff": np.inf,
        "stub_big": np.inf,
    }
    for _ in range(args.repeat):
        best["baseline"] = min(best["baseline"], baseline())
        best["iff"] = min(best["iff"], runner(iff))
        best["big"] = min(best["big"], runner(big))
        best["stub_iff"] = min(best["stub_iff"], loop_only(iff))
        best["stub_big"] = min(best["stub_big"], loop_only(big))
    base = best["baseline"]
    print(f"{n} control samples, best of {args.repeat}")
    print(f"Plant.step loop (baseline):       {1e6 * base:8.1f} us/sample")
    for label, key in (
        ("runner, 3-state IFF:", "iff"),
        (f"runner, {args.states}-state ctrl:", "big"),
    ):
        t = best[key]
        print(
            f"{label:33s} {1e6 * t:8.1f} us/sample, overhead {1e6 * (t - base):7.1f} us "
            f"({100 * (t - base) / base:5.1f} % of the baseline), ratio {t / base:.3f}"
        )
    for label, key in (
        ("loop alone, 3-state IFF:", "stub_iff"),
        (f"loop alone, {args.states}-state:", "stub_big"),
    ):
        t = best[key]
        print(
            f"{label:33s} {1e6 * t:8.1f} us/sample ({100 * t / base:5.2f} % of the baseline step)"
        )


if __name__ == "__main__":
    main()
