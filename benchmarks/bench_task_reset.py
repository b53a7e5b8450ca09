"""Cost of a randomised reset (``cvip/IsolationRandomised-v1``) against the nominal task's.

Run: ``python benchmarks/bench_task_reset.py [--resets N] [--repeat R]``. Interleaved
rounds (the machine is shared), best of ``R``; prints milliseconds per reset for

- the nominal task (``cvip/Isolation-v1``): disturbance record, filters, physics reset;
- the randomised task with a new variant every reset (a plant and its physics built);
- the randomised task on cached variants (seeds repeated: no build);

the ratios to the nominal reset, and the extra cost of a new variant as a share of a
default 10 s episode's stepping (measured here on 500 steps, scaled to 10 000).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the ids)


def per_reset(env, seeds) -> float:
    t = time.perf_counter()
    for s in seeds:
        env.reset(seed=int(s))
    return (time.perf_counter() - t) / len(seeds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resets", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    kw = {"reward_scale": 1.0}
    nominal = gym.make("cvip/Isolation-v1", **kw).unwrapped
    rand = gym.make("cvip/IsolationRandomised-v1", **kw).unwrapped
    best = {"nominal": np.inf, "new variant": np.inf, "cached variant": np.inf}
    base = 1_000_000
    for r in range(args.repeat):
        fresh = np.arange(args.resets) + base + r * args.resets  # never seen before
        best["nominal"] = min(best["nominal"], per_reset(nominal, fresh))
        best["new variant"] = min(best["new variant"], per_reset(rand, fresh))
        # A cache of 8 holds these 4 variants: every reset after the first 4 is a hit.
        cached = np.tile(np.arange(4), args.resets // 4 + 1)[: args.resets]
        per_reset(rand, cached[:4])
        best["cached variant"] = min(best["cached variant"], per_reset(rand, cached))
    nominal.reset(seed=0)
    zero = np.zeros(3)
    t = time.perf_counter()
    for _ in range(500):
        nominal.step(zero)
    episode = (time.perf_counter() - t) / 500 * 10_000
    for name, value in best.items():
        print(f"{name:>15}: {value * 1e3:7.2f} ms/reset  ({value / best['nominal']:.2f}x nominal)")
    extra = best["new variant"] - best["nominal"]
    print(
        f"a default episode steps in {episode:.2f} s; a new variant adds "
        f"{extra * 1e3:.1f} ms = {100 * extra / episode:.2f} % of it"
    )


if __name__ == "__main__":
    main()
