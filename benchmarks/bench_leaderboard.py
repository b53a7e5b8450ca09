"""The leaderboard's cold run (`cvip-sim env-bench`, issue 18: under 3 minutes), by stage.

Usage::

    .venv/bin/python benchmarks/bench_leaderboard.py                 # the default table
    .venv/bin/python benchmarks/bench_leaderboard.py --tasks cvip/Isolation-v1 --rounds 2

What it prints:

1. A cold :func:`envs.leaderboard.run_leaderboard` (no disk cache, the process memos
   cleared): wall and CPU time, and the stages (designs, episodes, loop radii), against
   the 180 s target of issue 18.
2. The in-process baseline of the cautious budget search on the first task's design
   plant, interleaved, best of ``--rounds``: one
   :func:`cvip_sim.control.design.design_controller` call per command budget without a
   shared memo (what :func:`envs.baselines._design` did before it kept one), against
   ``_design`` itself (one memo across the budgets), with their controllers compared bit
   for bit. Absolute times swing 2-3x with the machine's load; the ratio is the figure.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET_S = 180.0


def _clear_memos() -> None:
    from envs import baselines

    for f in (baselines._design, baselines._linear_memo, baselines._radius_memo):
        f.cache_clear()


def _repeated_budget_search(key):
    """The cautious budget search without a memo shared across budgets (the baseline)."""
    from cvip_sim.control.design import design_controller, payload_variant, sensor_noise_model
    from cvip_sim.control.interconnect import closed_loop_poles
    from cvip_sim.sim.plant import Plant
    from envs import baselines

    plant = key.plant
    lin = baselines._linear(plant)
    variants = [
        baselines._linear(
            Plant(
                payload_variant(plant.params, s),
                table=plant.table,
                roving_position=plant.roving_position,
                chain=plant.chain,
            )
        )
        for s in baselines.CAUTIOUS_PAYLOADS
    ]
    dist = baselines._disturbance_model(key.shaping, float(lin.dt))
    noise = sensor_noise_model(plant)
    grid = baselines._stability_grid(plant)
    for budget in baselines.CAUTIOUS_COMMAND_BUDGETS:
        k = design_controller(
            "cautious", lin, dist, variants=variants, noise_model=noise, command_limit=budget
        )
        radius = max(float(np.max(np.abs(closed_loop_poles(g, k)), initial=0.0)) for g in grid)
        if radius < 1.0:
            return k
    return None


def main() -> int:
    import gymnasium as gym

    import envs  # noqa: F401  (registers the ids)
    from envs import baselines
    from envs.leaderboard import CONTROLLERS, run_leaderboard

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=None)
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()

    _clear_memos()
    t0, c0 = time.perf_counter(), time.process_time()
    board = run_leaderboard(args.tasks, args.controllers, design_cache=None)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"cold leaderboard: {len(board.tasks)} rows, {len(board.episodes)} episodes")
    print(
        f"  wall {wall:.1f} s (target {TARGET_S:.0f} s: {wall / TARGET_S:.2f}x), CPU {cpu:.1f} s"
    )
    print(
        f"  designs {board.design_seconds:.1f} s, episodes {board.episode_seconds:.1f} s, "
        f"loop radii {board.radius_seconds:.1f} s"
    )
    if "cautious_wiener" not in args.controllers:
        return 0
    task = board.tasks[0]
    env = gym.make(task, duration=0.01, max_episode_steps=10)
    plant = baselines._nominal_plant(env)
    shaping = env.unwrapped.core.disturbance.shaping(plant.control_rate)
    key = baselines._DesignKey(plant, tuple(np.asarray(m, float) for m in shaping))
    best = {"repeated": np.inf, "memo": np.inf}
    results = {}
    for _ in range(args.rounds):
        for name, run in (
            ("repeated", lambda: _repeated_budget_search(key)),
            ("memo", lambda: baselines._design.__wrapped__("cautious", key)),
        ):
            t0 = time.perf_counter()
            results[name] = run()
            best[name] = min(best[name], time.perf_counter() - t0)
    same = all(
        np.array_equal(getattr(results["repeated"], m), getattr(results["memo"], m))
        for m in "ABCD"
    )
    print(f"cautious budget search on {task} (best of {args.rounds}):")
    print(
        f"  one design per budget {best['repeated']:.1f} s, shared memo {best['memo']:.1f} s: "
        f"{best['repeated'] / best['memo']:.2f}x; same controller bit for bit: {same}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
