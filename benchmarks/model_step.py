"""Physics cost of the CVIP 2 model: microseconds per step and real-time factor.

Run ``python benchmarks/model_step.py``. Prints, for the default model (tightened table,
roving sensor mounted) and the rigid-table model, the cost of ``mj_step`` (nstep loop) and
of an open-loop ``mujoco.rollout`` of 1 s of simulated time with random controls, the
real-time factor at the 1e-4 s physics step, and the ratio to a one-joint baseline model
measured in the same process (the machine's speed varies a lot with load; the ratio does
not). The plant's target is ~18x real time for raw rollout.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
from mujoco import rollout

from cvip_sim.sim.model import build_model, equilibrium_state

_BASELINE = """<mujoco><option timestep="1e-4"/><worldbody><body>
<joint type="slide" stiffness="100"/><geom size=".1" mass="1"/></body></worldbody></mujoco>"""


def _step_cost(model: mujoco.MjModel, data: mujoco.MjData, nstep: int, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        mujoco.mj_step(model, data, nstep=nstep)
        best = min(best, (time.perf_counter() - t) / nstep)
    return best


def _rollout_cost(model: mujoco.MjModel, data: mujoco.MjData, nstep: int) -> float:
    state = np.zeros(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ctrl = np.random.default_rng(0).normal(size=(1, nstep, model.nu)) * 0.1
    t = time.perf_counter()
    rollout.rollout(model, data, state[None], ctrl)
    return (time.perf_counter() - t) / nstep


def main() -> None:
    base = mujoco.MjModel.from_xml_string(_BASELINE)
    base_cost = _step_cost(base, mujoco.MjData(base), 20000)
    print(f"baseline 1-joint model: {base_cost * 1e6:.2f} us/step")
    for label, kwargs in (
        ("tightened + roving sensor", {"roving_position": 5}),
        ("rigid table", {"table": "rigid"}),
    ):
        model = build_model(**kwargs)
        data = equilibrium_state(model)
        step = _step_cost(model, data, 20000)
        roll = _rollout_cost(model, equilibrium_state(model), int(1.0 / model.opt.timestep))
        dt = model.opt.timestep
        print(
            f"{label:28s} nv={model.nv:2d} nsensordata={model.nsensordata}: "
            f"mj_step {step * 1e6:6.2f} us ({dt / step:5.1f}x real time, "
            f"{step / base_cost:4.1f}x baseline); rollout {roll * 1e6:6.2f} us "
            f"({dt / roll:5.1f}x real time)"
        )


if __name__ == "__main__":
    main()
