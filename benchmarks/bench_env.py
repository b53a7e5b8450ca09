"""Throughput of ``cvip/Isolation-v0``, single and batched, against baselines in this process.

Run: ``python benchmarks/bench_env.py [--steps N] [--repeat R]``. Prints, best of ``R``
repeats each (the machine is shared; the best run is the least disturbed one):

- one env with the default task (voice-coil noise, piezo observation), random actions;
- raw ``mj_step(model, data, nstep=10)`` of the same model under the same kind of
  inputs (the episode's coil currents, the same random piezo voltages, one ctrl per
  control step): the physics without signal chain, task or Python loop (the target is
  the env within 1.25x);
- Gymnasium's ``InvertedPendulum-v5`` (a MuJoCo env with 2 physics steps per env step;
  "skipped" when ``gymnasium[mujoco]``'s imageio is missing);
- batches of 2 and 8 envs: ``gym.make_vec(..., vectorization_mode="sync")``
  (``SyncVectorEnv``) against the batched ``IsolationVectorEnv`` (one ``mujoco.rollout``
  call on 2 threads; the target is 1.6x on 2 cores).
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import mujoco
import numpy as np

import envs  # noqa: F401  (registers cvip/Isolation-v0)
from cvip_sim.plant import Plant
from envs.isolation import IsolationEnv
from envs.vector import IsolationVectorEnv


def best_rate(run, steps: int, repeat: int) -> float:
    """Largest ``steps / seconds`` over ``repeat`` timed calls of ``run(steps)``."""
    best = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        run(steps)
        best = max(best, steps / (time.perf_counter() - t0))
    return best


def env_runner(env, actions: np.ndarray):
    env.reset(seed=0)

    def run(steps: int) -> None:
        for k in range(steps):
            _, _, term, trunc, _ = env.step(actions[k % len(actions)])
            if term or trunc:
                env.reset()

    return run


def vec_runner(vec, actions: np.ndarray):
    vec.reset(seed=0)

    def run(steps: int) -> None:
        for k in range(steps):
            vec.step(actions[k % len(actions)])

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="control steps per timing")
    parser.add_argument("--repeat", type=int, default=5, help="timings per figure (best kept)")
    args = parser.parse_args()
    steps, repeat = args.steps, args.repeat
    rng = np.random.default_rng(0)
    print(f"cpus: {os.cpu_count()}, steps per timing: {steps}, best of {repeat}")

    plant = Plant()
    env = IsolationEnv(plant=plant)
    physics_per_step = plant.steps_per_sample
    actions = rng.uniform(-1, 1, (1000, 3))
    env_rate = best_rate(env_runner(env, actions), steps, repeat)

    model = plant.model
    data = mujoco.MjData(model)
    data.qpos[:] = env.core.physics.qpos_eq
    # The same physics as the env: coils driven by the default noise, piezos by the
    # actions (one ctrl per control step: no reconstruction filter, no readings).
    coils = env.disturbance_record
    volts = actions * env.core.voltage_scale

    def raw(n: int) -> None:
        ctrl = data.ctrl
        for k in range(n):
            ctrl[:3] = coils[k % len(coils)]
            ctrl[3:] = volts[k % len(volts)]
            mujoco.mj_step(model, data, nstep=physics_per_step)

    raw_rate = best_rate(raw, steps, repeat)
    print(
        f"Isolation-v0, 1 env        : {env_rate:8.0f} env steps/s "
        f"({env_rate * physics_per_step:7.0f} physics steps/s)"
    )
    print(
        f"raw mj_step(nstep={physics_per_step})      : {raw_rate:8.0f} calls/s     "
        f"({raw_rate * physics_per_step:7.0f} physics steps/s)"
    )
    print(f"  env / raw time ratio     : {raw_rate / env_rate:8.2f}x (target <= 1.25x)")

    try:
        pendulum = gym.make("InvertedPendulum-v5")
    except Exception as exc:  # gymnasium[mujoco] (imageio) missing
        print(f"InvertedPendulum-v5        : skipped ({type(exc).__name__}: {exc})")
    else:
        pend_actions = rng.uniform(-3, 3, (1000, 1))
        pend_rate = best_rate(env_runner(pendulum, pend_actions), steps, repeat)
        print(
            f"InvertedPendulum-v5        : {pend_rate:8.0f} env steps/s "
            f"(frame_skip {pendulum.unwrapped.frame_skip})"
        )
        pendulum.close()

    for n in (2, 8):
        batch_actions = rng.uniform(-1, 1, (200, n, 3))
        sync = gym.make_vec(
            "cvip/Isolation-v0",
            num_envs=n,
            vectorization_mode="sync",
            plant=plant,
            reward_scale=env.reward_scale,
        )
        sync_rate = n * best_rate(vec_runner(sync, batch_actions), steps // n, repeat)
        sync.close()
        batched = IsolationVectorEnv(n, plant=plant, reward_scale=env.reward_scale)
        batch_rate = n * best_rate(vec_runner(batched, batch_actions), steps // n, repeat)
        batched.close()
        print(
            f"{n} envs: SyncVectorEnv {sync_rate:7.0f} env steps/s, IsolationVectorEnv "
            f"{batch_rate:7.0f} env steps/s: {batch_rate / sync_rate:5.2f}x (target >= 1.6x)"
        )


if __name__ == "__main__":
    main()
