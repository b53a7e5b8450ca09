"""Throughput of the rerun recorder on a campaign-sized run.

Run: ``python benchmarks/recording.py``. Logs one 60 s roving experiment at 1 kHz (15
bodies, 45 output channels, 6 inputs) through :class:`cvip_sim.viz.Recorder` and
compares the per-sample cost of its ``send_columns`` path with a baseline measured in the
same process: the same body transforms logged one ``log`` call per sample.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr

from cvip_sim.viz.recorder import Recorder

N_BODY = 15
SECONDS, RATE = 60.0, 1000.0
BASELINE_SAMPLES = 3000


def chain_model(nbody: int) -> mujoco.MjModel:
    """A stack of boxes on slide joints, one site each: the shape of the CVIP model."""
    xml = "<mujoco><worldbody>"
    for b in range(nbody):
        xml += (
            f'<body name="b{b}" pos="0 0 0.05"><joint type="slide" axis="0 0 1"/>'
            f'<geom type="box" size=".1 .1 .01"/><site name="s{b}"/>'
        )
    xml += "</body>" * nbody + "</worldbody></mujoco>"
    return mujoco.MjModel.from_xml_string(xml)


def main() -> None:
    rng = np.random.default_rng(0)
    model = chain_model(N_BODY)
    t = np.arange(int(SECONDS * RATE)) / RATE
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    pos = np.broadcast_to(data.xpos, (t.size, *data.xpos.shape)).copy()
    pos[..., 2] += 1e-6 * rng.standard_normal(pos.shape[:2])
    quat = np.broadcast_to(data.xquat, (t.size, *data.xquat.shape)).copy()
    y = rng.standard_normal((t.size, 45))
    u = rng.standard_normal((t.size, 6))

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        start = time.perf_counter()
        with Recorder(path) as rec:
            rec.log_model(model, magnification=1e4, active_site="s3")
            t_model = time.perf_counter()
            rec.log_trajectory(t, pos, quat)
            t_traj = time.perf_counter()
            rec.log_series("inputs", t, u, [f"u{k}" for k in range(6)], ["V"] * 6)
            rec.log_series("reference", t, y, [f"y{k}" for k in range(45)], ["m/s^2"] * 45)
            t_series = time.perf_counter()
        total = time.perf_counter() - start
        size = path.stat().st_size

        base_path = Path(tmp) / "baseline.rrd"
        stream = rr.RecordingStream("bench-baseline")
        stream.save(base_path)
        b0 = time.perf_counter()
        for k in range(BASELINE_SAMPLES):
            stream.set_time("time", duration=t[k])
            for b in range(1, N_BODY + 1):
                stream.log(
                    f"world/bodies/b{b}",
                    rr.Transform3D(translation=pos[k, b], quaternion=quat[k, b, [1, 2, 3, 0]]),
                )
        stream.flush()
        stream.disconnect()
        per_sample_loop = (time.perf_counter() - b0) / BASELINE_SAMPLES

    per_sample_cols = (t_traj - t_model) / t.size
    print(f"samples: {t.size} at {RATE:g} Hz, {N_BODY} bodies, 51 channels")
    print(f"log_model:            {t_model - start:8.3f} s")
    us_cols, us_loop = 1e6 * per_sample_cols, 1e6 * per_sample_loop
    print(f"log_trajectory:       {t_traj - t_model:8.3f} s  ({us_cols:.1f} us/sample)")
    print(f"log_series (51 ch):   {t_series - t_traj:8.3f} s")
    print(f"total incl. close:    {total:8.3f} s, file {size / 1e6:.1f} MB")
    print(f"baseline log() loop:  {us_loop:.1f} us/sample (first {BASELINE_SAMPLES})")
    print(f"speed-up of send_columns over the log loop: {per_sample_loop / per_sample_cols:.0f}x")


if __name__ == "__main__":
    main()
