"""Speed of the plant's open-loop path against raw MuJoCo on the same model, same run.

Usage: ``python benchmarks/bench_plant.py [--seconds 60] [--repeat 2]
[--filter-design fir|butterworth]``

Prints simulated seconds per wall second (and per CPU second) for

- ``Plant.run``: a white-noise record at 1 kHz with the full signal chain (reconstruction,
  DA latency, rollout in chunks, stack forces, charge amplifier, noise, ADC, anti-alias
  and decimation, divergence checks), with the next chunk's rollout overlapping the
  chain's work on the current one (default), and serially (``overlap_chunks=False``,
  one core: its CPU-time ratio is the chain's true cost);
- raw ``mujoco.rollout`` of the same model with the same held inputs, in the same chunks
  (the baseline: target ratio plant / raw <= 1.25);
- a raw Python loop over ``mj_step`` (what the rollout saves);
- closed-loop ``Plant.step`` (one control sample per call), on a shorter record, and
  ``Plant.batch(1).step`` (the same stepping without ``step``'s input, range and
  divergence checks), with their ratio to ``mj_step(nstep=R S)`` per control sample.

Each figure is the best of ``--repeat`` runs, interleaved, because the machine is shared.
The chain is the default one (``SignalChainConfig()``: Butterworth IIR sections at the
full converter rate, analogue filters on); ``--filter-design fir`` times
``SignalChainConfig.fir()`` instead.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import mujoco.rollout
import numpy as np

from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import FILTER_DESIGNS, SignalChainConfig


class _TimedRollout:
    """Wraps a ``mujoco.rollout.Rollout`` and adds up the wall time of its calls."""

    def __init__(self, inner: mujoco.rollout.Rollout) -> None:
        self.inner = inner
        self.wall = 0.0

    def rollout(self, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return self.inner.rollout(*args, **kwargs)
        finally:
            self.wall += time.perf_counter() - t0


def _timed(fn) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="record length, s")
    parser.add_argument("--repeat", type=int, default=2, help="runs per figure (best kept)")
    parser.add_argument(
        "--loop-seconds", type=float, default=10.0, help="record length of the mj_step loop"
    )
    parser.add_argument(
        "--step-seconds", type=float, default=5.0, help="record length of closed-loop stepping"
    )
    parser.add_argument(
        "--filter-design",
        choices=FILTER_DESIGNS,
        default="butterworth",
        help="digital filters of the chain (butterworth: the default chain; fir: .fir())",
    )
    args = parser.parse_args()

    chain = SignalChainConfig.fir() if args.filter_design == "fir" else SignalChainConfig()
    plant = Plant(roving_position=8, chain=chain)
    serial = Plant(roving_position=8, chain=chain, overlap_chunks=False)
    # Inside the serial run, time the rollout calls themselves: the rest is the chain's
    # cost, measured in the same call (robust against the load of a shared machine).
    timer = _TimedRollout(serial._rollout)
    serial._rollout = timer
    inside: list[tuple[float, float]] = []

    def serial_run() -> None:
        timer.wall = 0.0
        t0 = time.perf_counter()
        serial.run(u, seed=1)
        inside.append((time.perf_counter() - t0, timer.wall))

    model = plant.model
    n = round(args.seconds * plant.control_rate)
    rng = np.random.default_rng(0)
    u = np.column_stack(
        [
            np.clip(0.3 * rng.standard_normal((n, 3)), -1.0, 1.0),
            np.clip(12.0 * rng.standard_normal((n, 3)), -42.0, 42.0),
        ]
    )
    steps_per_sample = plant.steps_per_sample
    chunk = plant.chunk_samples
    print(
        f"model: nq={model.nq} nv={model.nv} nu={model.nu} nsensordata={model.nsensordata} "
        f"dt={model.opt.timestep:g} s ({model.opt.integrator=}); record {args.seconds:g} s = "
        f"{n * steps_per_sample} physics steps in chunks of {chunk * steps_per_sample}; "
        f"filter design {chain.filter_design} (analogue filters {chain.analog})"
    )

    runner = mujoco.rollout.Rollout(nthread=0)
    data = mujoco.MjData(model)
    x0 = plant._x0

    def raw_rollout() -> None:
        x = x0.copy()
        for k0 in range(0, n, chunk):
            ctrl = np.repeat(u[k0 : k0 + chunk], steps_per_sample, axis=0)
            state, _ = runner.rollout(model, data, x[None], ctrl[None])
            x = state[0, -1].copy()

    # The loop and the closed loop reuse the record's inputs: no longer than the record.
    n_loop = min(n, round(args.loop_seconds * plant.control_rate))

    def raw_loop() -> None:
        d = mujoco.MjData(model)
        mujoco.mj_setState(model, d, x0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        for k in range(n_loop):
            d.ctrl[:] = u[k]
            for _ in range(steps_per_sample):
                mujoco.mj_step(model, d)

    n_step = min(n, round(args.step_seconds * plant.control_rate))

    def closed_loop() -> None:
        plant.reset(seed=1)
        for k in range(n_step):
            plant.step(u[k])

    one = plant.batch(1)

    def batch_loop() -> None:
        one.reset([1])
        for k in range(n_step):
            one.step(u[k : k + 1])

    def nstep_loop() -> None:
        d = mujoco.MjData(model)
        mujoco.mj_setState(model, d, x0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        for k in range(n_step):
            d.ctrl[:] = u[k]
            mujoco.mj_step(model, d, nstep=steps_per_sample)

    best: dict[str, tuple[float, float]] = {}
    for _ in range(args.repeat):
        for name, fn in (
            ("raw mujoco.rollout", raw_rollout),
            ("Plant.run (full chain)", lambda: plant.run(u, seed=1)),
            ("Plant.run serial", serial_run),
        ):
            wall, cpu = _timed(fn)
            old = best.get(name, (np.inf, np.inf))
            best[name] = (min(old[0], wall), min(old[1], cpu))
    best["raw mj_step loop"] = _timed(raw_loop)
    for _ in range(args.repeat):
        for name, fn in (
            ("mj_step(nstep=R S) loop", nstep_loop),
            ("Plant.step (closed loop)", closed_loop),
            ("Plant.batch(1).step", batch_loop),
        ):
            wall, cpu = _timed(fn)
            old = best.get(name, (np.inf, np.inf))
            best[name] = (min(old[0], wall), min(old[1], cpu))
    lengths = {
        "raw mujoco.rollout": args.seconds,
        "Plant.run (full chain)": args.seconds,
        "Plant.run serial": args.seconds,
        "raw mj_step loop": n_loop / plant.control_rate,
        "mj_step(nstep=R S) loop": n_step / plant.control_rate,
        "Plant.step (closed loop)": n_step / plant.control_rate,
        "Plant.batch(1).step": n_step / plant.control_rate,
    }
    print(f"{'path':28s} {'sim s / wall s':>15s} {'sim s / CPU s':>15s} {'us / step':>10s}")
    for name, (wall, cpu) in best.items():
        sim = lengths[name]
        per_step = 1e6 * wall / (sim * plant.control_rate * steps_per_sample)
        print(f"{name:28s} {sim / wall:15.2f} {sim / cpu:15.2f} {per_step:10.2f}")
    ratios = (
        ("raw mujoco.rollout", ("Plant.run (full chain)", "Plant.run serial"), 1.25),
        ("mj_step(nstep=R S) loop", ("Plant.step (closed loop)", "Plant.batch(1).step"), 1.25),
    )
    for base, names, target in ratios:
        base_wall, base_cpu = best[base]
        for name in names:
            wall, cpu = best[name]
            verdict = "met" if wall / base_wall <= target else "NOT met"
            print(
                f"{name} / {base}: {wall / base_wall:.3f} (wall), {cpu / base_cpu:.3f} (CPU); "
                f"target <= {target} (wall): {verdict}"
            )
    print(f"Plant.step: {1e6 * best['Plant.step (closed loop)'][0] / n_step:.0f} us per sample")
    total, roll = min(inside, key=lambda x: x[0] / x[1])
    print(
        f"inside Plant.run serial: rollout {roll:.2f} s, chain and checks {total - roll:.2f} s, "
        f"total / rollout = {total / roll:.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
