"""Record ``cvip/Isolation-v0`` episodes to rerun ``.rrd`` files (:mod:`cvip_sim.viz`)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

from cvip_sim.sim.plant import TRUTH_COMPONENTS, TRUTH_UNITS
from cvip_sim.viz.recorder import Recorder
from envs.isolation import IsolationEnv

__all__ = ["RerunRecording"]


class RerunRecording(gym.Wrapper):
    """Write every episode of an :class:`envs.isolation.IsolationEnv` to an ``.rrd`` file.

    Parameters
    ----------
    env : gymnasium.Env
        ``cvip/Isolation-v0`` (possibly wrapped).
    directory : str or Path
        Existing directory; episode ``i`` (counted from 0) goes to
        ``<directory>/<prefix>_<i:04d>.rrd``, written atomically when the episode ends
        (termination, truncation, the next ``reset`` or ``close``).
    prefix : str
        File name prefix.
    magnification : float
        Motion magnification of the 3D view (1e4: a micrometre shows as a centimetre).
    every : int
        Record one episode in ``every`` (1: all).

    Raises
    ------
    TypeError
        ``env`` is not an IsolationEnv underneath.
    FileNotFoundError
        ``directory`` does not exist.
    ValueError
        ``every < 1`` or a non-positive magnification.

    Notes
    -----
    Logged per control step (``time`` timeline, the env's time ``t_{k+1}``): body poses
    (``log_trajectory``, magnified about the equilibrium), ``inputs`` (coil currents,
    piezo voltages), ``reference`` (the observation's piezo readings), ``ground_truth``
    ``poi`` and ``table`` (true 6-DOF accelerations), ``controller`` (reward terms and
    piezo stroke). Poses come from ``mj_kinematics`` on a scratch ``MjData``; the env's
    own state is not touched.
    """

    def __init__(
        self,
        env: gym.Env,
        directory: str | os.PathLike[str],
        *,
        prefix: str = "episode",
        magnification: float = 1e4,
        every: int = 1,
    ) -> None:
        super().__init__(env)
        if not isinstance(env.unwrapped, IsolationEnv):
            raise TypeError(
                f"RerunRecording needs an IsolationEnv, got {type(env.unwrapped).__name__}"
            )
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise FileNotFoundError(f"directory does not exist: {self.directory}")
        if not (isinstance(every, int) and every >= 1):
            raise ValueError(f"every must be an int >= 1, got {every!r}")
        if not (math.isfinite(magnification) and magnification > 0):
            raise ValueError(f"magnification must be > 0, got {magnification!r}")
        self.prefix = prefix
        self.magnification = float(magnification)
        self.every = every
        self.episode = -1
        self._buf: dict[str, list] | None = None
        self._model = env.unwrapped.plant.model
        self._scratch = mujoco.MjData(self._model)
        self.paths: list[Path] = []

    def _pose(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self._scratch
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self._model, d)
        return d.xpos.copy(), d.xquat.copy()

    def reset(self, **kwargs):
        self._flush()
        obs, info = self.env.reset(**kwargs)
        self.episode += 1
        if self.episode % self.every == 0:
            core = self.env.unwrapped.core
            pos, quat = self._pose(core.physics.qpos[0])
            self._buf = {"t": [0.0], "pos": [pos], "quat": [quat], "obs": [obs[:3].copy()]}
            for key in ("u", "poi", "table", "reward", "stroke"):
                self._buf[key] = []
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._buf is not None:
            b = self._buf
            core = self.env.unwrapped.core
            pos, quat = self._pose(core.physics.qpos[0])
            b["t"].append(info["time"])
            b["pos"].append(pos)
            b["quat"].append(quat)
            b["obs"].append(obs[:3].copy())
            b["u"].append(np.concatenate([info["disturbance"], info["piezo_voltage"]]))
            b["poi"].append(info["poi_acc"].copy())
            b["table"].append(info["table_acc"].copy())
            b["reward"].append([reward, info["reward_poi"], info["reward_ctrl"]])
            b["stroke"].append(info["piezo_stroke"].copy())
            if terminated or truncated:
                self._flush()
        return obs, reward, terminated, truncated, info

    def _flush(self) -> None:
        """Write the buffered episode (if any) and forget it."""
        b, self._buf = self._buf, None
        if b is None:
            return
        path = self.directory / f"{self.prefix}_{self.episode:04d}.rrd"
        t = np.asarray(b["t"])
        with Recorder(path, app_id="cvip-isolation") as rec:
            rec.log_model(self._model, magnification=self.magnification)
            rec.log_trajectory(t, np.array(b["pos"]), np.array(b["quat"]), rest="first")
            rec.log_series(
                "reference", t, np.array(b["obs"]), ["piezo_1", "piezo_2", "piezo_3"], ["V"] * 3
            )
            if len(t) > 1:
                ts = t[1:]
                rec.log_series(
                    "inputs",
                    ts,
                    np.array(b["u"]),
                    ["vc_1", "vc_2", "vc_3", "pz_1", "pz_2", "pz_3"],
                    ["A"] * 3 + ["V"] * 3,
                )
                rec.log_series(
                    "ground_truth",
                    ts,
                    np.array(b["poi"]),
                    TRUTH_COMPONENTS,
                    TRUTH_UNITS,
                    label="poi",
                )
                rec.log_series(
                    "ground_truth",
                    ts,
                    np.array(b["table"]),
                    TRUTH_COMPONENTS,
                    TRUTH_UNITS,
                    label="table",
                )
                rec.log_series(
                    "controller",
                    ts,
                    np.array(b["reward"]),
                    ["reward", "reward_poi", "reward_ctrl"],
                    ["", "", ""],
                    label="reward",
                )
                rec.log_series(
                    "controller",
                    ts,
                    np.array(b["stroke"]),
                    ["stroke_1", "stroke_2", "stroke_3"],
                    ["m"] * 3,
                    label="stroke",
                )
        self.paths.append(path)

    def close(self):
        self._flush()
        super().close()
