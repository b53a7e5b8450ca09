"""Throughput of ``cvip/Isolation-v0``, single and batched, against baselines in this process.

Run: ``python benchmarks/bench_env.py [--steps N] [--repeat R]``. The machine is shared,
so every comparison is interleaved (chunks of the two contenders alternate, ``R`` rounds)
and timed twice: wall clock and the process's CPU time (``time.process_time``, all
threads; less disturbed by other processes than the wall clock, which the targets
mean). Prints:

- one env with the default task (voice-coil noise, piezo observation), random actions,
  against raw ``mj_step(model, data, nstep=R S)`` of the same model (``R S = 10``
  physics steps per control step) under the same inputs (the episode's coil currents,
  the same piezo voltages, one ctrl per control step): the physics without signal
  chain, task or Python loop. Target: env within 1.6x (moonshot 1.25x). In the same
  rounds: the per-substep reference path (``PlantBatch(_reference=True)``, numpy
  ``J``: the implementation before issue 18's item 4, what runs without numba; the
  same bits);
- Gymnasium's ``InvertedPendulum-v5`` (a MuJoCo env, 2 physics steps per env step) in
  the same run ("skipped" without ``gymnasium[mujoco]``'s imageio);
- where one env step's time goes, in microseconds: reconstruction (one compiled call),
  physics (one ``mujoco.rollout`` call, and its ratio to raw ``mj_step``), the period's
  bookkeeping and AD side (triads, truth, stack forces, converters, anti-alias filters:
  one compiled call), the task kernel
  (``J``, reward, info arrays) and the rest in Python (action check, plant inputs, the
  info dict, the observation); each timed piece carries ~1 us of timer overhead;
- 2 and 8 envs: ``gym.make_vec(..., vectorization_mode="sync")`` (``SyncVectorEnv``)
  against the batched ``IsolationVectorEnv``. Target: 8 copies >= 2.5x.

The two targets pull against each other where threads bring little parallel speed-up
(this VM's 2 vCPUs run two busy threads at about the speed of one): with ``P`` the
physics of one copy, ``O`` the rest of an env step and ``s`` the rollout threads'
speed-up, ``n`` synchronous envs cost ``n (P + O)`` and the batch about ``n P / s + O'``
(``O'`` shared by the copies), so the batch gains at most ``s (1 + O / P)``: with one
env within 1.6x of raw MuJoCo (``O <= 0.6 P``), 8 copies reach 2.5x only if ``s >=
1.56``. Every microsecond taken off ``O`` speeds up both contenders.

Single-threaded, 2.5x needs one copy's physics below about 0.66 of a raw ``mj_step``
(``8 x 1.65 / 2.5`` raw steps for 8 copies). Measured ceilings of the two ways to get
there (issue 18, scripts not kept, best of 5-7 interleaved rounds on this machine):
the sensors are 22-25 % of a raw step (11.5 us against 8.6-9.1 us with
``mjDSBL_SENSOR``), and one ``MjModel`` holding the 8 copies (``MjSpec.attach``, contact
disabled as in the plant) steps in one ``rollout`` call 1.13-1.22x faster than the 8
separate models, and not bit-identical to them (1.6e-12 relative in ``qpos`` after 500
steps). The sensors cannot go (the triads, the stack forces and the truth are
read from them), and the shared model alone reaches 0.82-0.88: the batch stays on
per-copy models.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np

import envs  # noqa: F401  (registers cvip/Isolation-v0)
from cvip_sim.sim import chain_kernels
from cvip_sim.sim.plant import Plant
from envs.isolation import IsolationEnv
from envs.physics import PlantBatch
from envs.vector import IsolationVectorEnv

Runner = Callable[[int], None]


def interleaved(runners: dict[str, Runner], steps: int, repeat: int) -> dict[str, tuple]:
    """Best ``(wall, cpu)`` seconds per step of each runner, their chunks alternating."""
    best = {name: [np.inf, np.inf] for name in runners}
    for _ in range(repeat):
        for name, run in runners.items():
            w0, c0 = time.perf_counter(), time.process_time()
            run(steps)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            best[name][0] = min(best[name][0], wall / steps)
            best[name][1] = min(best[name][1], cpu / steps)
    return {name: tuple(v) for name, v in best.items()}


def env_runner(env, actions: np.ndarray) -> Runner:
    env.reset(seed=0)
    state = {"k": 0}

    def run(steps: int) -> None:
        k = state["k"]
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(actions[k % len(actions)])
            k += 1
            if term or trunc:
                env.reset()
        state["k"] = k

    return run


def vec_runner(vec, actions: np.ndarray) -> Runner:
    vec.reset(seed=0)
    state = {"k": 0}

    def run(steps: int) -> None:
        k = state["k"]
        for _ in range(steps):
            vec.step(actions[k % len(actions)])
            k += 1
        state["k"] = k

    return run


def raw_runner(plant: Plant, coils: np.ndarray, volts: np.ndarray) -> Runner:
    """``mj_step(nstep=R S)`` per control step from the plant's equilibrium."""
    model = plant.model
    data = mujoco.MjData(model)
    data.qpos[:] = plant.equilibrium_qpos
    mujoco.mj_forward(model, data)
    nstep = plant.steps_per_sample
    state = {"k": 0}

    def run(steps: int) -> None:
        ctrl, k = data.ctrl, state["k"]
        for _ in range(steps):
            ctrl[:3] = coils[k % len(coils)]
            ctrl[3:] = volts[k % len(volts)]
            mujoco.mj_step(model, data, nstep=nstep)
            k += 1
        state["k"] = k
        if not np.all(np.isfinite(data.qpos)):
            raise RuntimeError("the raw MuJoCo baseline diverged: its timing is meaningless")

    return run


def rate(seconds_per_step: float) -> str:
    return f"{1.0 / seconds_per_step:8.0f}/s"


class PieceTimer:
    """Accumulated CPU time of wrapped callables (instance attributes), per name."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}

    def wrap(self, obj, attr: str, name: str) -> None:
        inner = getattr(obj, attr)
        total = self.total
        total[name] = 0.0

        def timed(*args, **kwargs):
            t0 = time.thread_time()
            out = inner(*args, **kwargs)
            total[name] += time.thread_time() - t0
            return out

        setattr(obj, attr, timed)

    def wrap_callable_object(self, obj, attr: str, name: str) -> None:
        """Time ``obj.attr(...)`` where ``obj.attr`` is an object with ``__call__``."""
        inner = getattr(obj, attr)
        total = self.total
        total[name] = 0.0

        class Timed:
            def __call__(self, *args, **kwargs):
                t0 = time.thread_time()
                out = inner(*args, **kwargs)
                total[name] += time.thread_time() - t0
                return out

            def __getattr__(self, key):
                return getattr(inner, key)

        setattr(obj, attr, Timed())


def breakdown(plant: Plant, steps: int, repeat: int) -> None:
    """Where one env step's CPU time goes (thread time; wrappers add ~0.3 us each)."""
    env = IsolationEnv(plant=plant)
    ph, core = env.core.physics, env.core
    timer = PieceTimer()
    timer.wrap(ph._reconstruction, "process_into", "reconstruction (10 kHz)")
    timer.wrap(ph, "_roll", "physics: one mujoco.rollout call")
    timer.wrap(chain_kernels, "finish_acquire", "period bookkeeping + AD side (1 call)")
    timer.wrap(ph, "_finish", "  bookkeeping (3-call path)")
    timer.wrap(ph._acquisition, "process_physical", "  stack forces, AD side (3-call path)")
    timer.wrap(core, "task_arrays", "task kernel: J, reward, info arrays")
    total = timer.total
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, 3))
    model, data = plant.model, mujoco.MjData(plant.model)
    data.qpos[:] = plant.equilibrium_qpos
    mujoco.mj_forward(model, data)
    best: dict[str, float] = {}
    finish_acquire = chain_kernels.finish_acquire
    try:
        for _ in range(repeat):
            env.reset(seed=0)
            for key in total:
                total[key] = 0.0
            t0 = time.thread_time()
            for k in range(steps):
                env.step(actions[k])
            whole = time.thread_time() - t0
            t1 = time.thread_time()
            for _ in range(steps):
                mujoco.mj_step(model, data, nstep=plant.steps_per_sample)
            raw = time.thread_time() - t1
            pieces = {"env.step": whole, **total, "raw mj_step(nstep=10)": raw}
            for key, value in pieces.items():
                best[key] = min(best.get(key, np.inf), value / steps)
    finally:
        chain_kernels.finish_acquire = finish_acquire
    top = [k for k in total if not k.startswith("  ")]
    best["rest: action check, plant inputs, info dict, obs"] = best["env.step"] - sum(
        best[k] for k in top
    )
    print("one env step, CPU us (best of rounds; pieces not run on this path show 0):")
    for key, value in best.items():
        print(f"  {key:48s} {value * 1e6:7.1f}")
    ratio = best["physics: one mujoco.rollout call"] / best["raw mj_step(nstep=10)"]
    print(f"  rollout / raw mj_step(nstep=10): {ratio:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="control steps per chunk")
    parser.add_argument("--repeat", type=int, default=5, help="interleaved rounds (best kept)")
    args = parser.parse_args()
    steps, repeat = args.steps, args.repeat
    rng = np.random.default_rng(0)
    print(f"cpus: {os.cpu_count()}, steps per chunk: {steps}, best of {repeat} interleaved rounds")

    plant = Plant()
    env = IsolationEnv(plant=plant)
    per_step = plant.steps_per_sample
    actions = rng.uniform(-1, 1, (1000, 3))
    runners = {"env": env_runner(env, actions)}
    runners["raw"] = raw_runner(plant, env.disturbance_record, actions * env.core.voltage_scale)
    reference = IsolationEnv(plant=plant, reward_scale=env.reward_scale)
    reference.core.physics = PlantBatch(plant, 1, _reference=True)
    reference.core.j_filter._compiled = False
    runners["reference"] = env_runner(reference, actions)
    try:
        pendulum = gym.make("InvertedPendulum-v5")
    except Exception as exc:  # gymnasium[mujoco] (imageio) missing
        print(f"InvertedPendulum-v5: skipped ({type(exc).__name__}: {exc})")
        pendulum = None
    else:
        runners["pendulum"] = env_runner(pendulum, rng.uniform(-3, 3, (1000, 1)))
    t = interleaved(runners, steps, repeat)
    print(f"Isolation-v0, 1 env      : {rate(t['env'][0])} wall, {rate(t['env'][1])} CPU")
    print(
        f"raw mj_step(nstep={per_step})    : {rate(t['raw'][0])} wall, {rate(t['raw'][1])} CPU "
        f"({per_step} physics steps each)"
    )
    if pendulum is not None:
        print(
            f"InvertedPendulum-v5      : {rate(t['pendulum'][0])} wall, "
            f"{rate(t['pendulum'][1])} CPU (frame_skip {pendulum.unwrapped.frame_skip})"
        )
        pendulum.close()
    labels = {"env": "env / raw time ratio   ", "reference": "  reference, no numba  "}
    for name, label in labels.items():
        target = " (target <= 1.6x, moonshot 1.25x)" if name == "env" else ""
        print(
            f"{label}: {t[name][0] / t['raw'][0]:5.2f}x wall, "
            f"{t[name][1] / t['raw'][1]:5.2f}x CPU{target}"
        )
    breakdown(plant, steps, repeat)

    for n in (2, 8):
        batch_actions = rng.uniform(-1, 1, (200, n, 3))
        sync = gym.make_vec(
            "cvip/Isolation-v0",
            num_envs=n,
            vectorization_mode="sync",
            plant=plant,
            reward_scale=env.reward_scale,
        )
        batched = IsolationVectorEnv(n, plant=plant, reward_scale=env.reward_scale)
        threads = batched.core.physics._nthread
        path = f"mujoco.rollout, {threads} threads" if threads else "mujoco.rollout, no pool"
        contenders = {
            "sync": vec_runner(sync, batch_actions),
            "batched": vec_runner(batched, batch_actions),
        }
        t = interleaved(contenders, max(1, steps // n), repeat)
        sync.close()
        batched.close()
        print(
            f"{n} envs: SyncVectorEnv {n / t['sync'][0]:6.0f} env steps/s, IsolationVectorEnv "
            f"({path}) {n / t['batched'][0]:6.0f}/s wall: {t['sync'][0] / t['batched'][0]:4.2f}x "
            f"wall, {t['sync'][1] / t['batched'][1]:4.2f}x CPU (target >= 2.5x at 8)"
        )


if __name__ == "__main__":
    main()
