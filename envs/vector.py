"""``cvip/Isolation-v0`` vectorised: all copies stepped by one ``mujoco.rollout`` call."""

from __future__ import annotations

from typing import Any, ClassVar

import control
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from cvip_sim.sim.plant import Plant
from envs.disturbances import Disturbance
from envs.isolation import IsolationCore

__all__ = ["IsolationVectorEnv"]


class IsolationVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`envs.isolation.IsolationEnv` in one batch.

    Same task, spaces, rewards and ``info`` keys as the single env (see its docstring),
    with a leading batch axis. The physics of all copies advance in one
    ``mujoco.rollout`` call on ``nthread`` threads and the signal chain, reward and
    observation are computed for the whole batch at once, which is what makes it faster
    than :class:`gymnasium.vector.SyncVectorEnv` (see ``benchmarks/bench_env.py``). Below
    :data:`envs.physics.ROLLOUT_MIN_COPIES` copies the physics runs as a Python loop over
    the copies instead (the thread hand-off costs more than it saves there).

    Parameters
    ----------
    num_envs : int
        Number of copies.
    nthread : int or None
        Rollout threads (default ``min(num_envs, 2)``).
    **kwargs
        As :class:`envs.isolation.IsolationEnv` (``observation``, ``disturbance``,
        ``weighting``, ``duration``, ``reward_scale``, ``ctrl_cost_weight``,
        ``stroke_margin``, ``clip_actions``, ``plant``, ``noise_model``); no rendering.

    Notes
    -----
    ``reset(seed=s)`` seeds copy ``i`` with ``s + i`` (the convention of Gymnasium's
    vector envs), so copy ``i`` runs exactly the episodes of ``IsolationEnv`` reset with
    ``seed=s + i``. Autoreset is ``NEXT_STEP``: the step after an episode ends resets that
    copy, ignores its action and returns its first observation with reward 0.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        nthread: int | None = None,
        observation: str = "piezo",
        disturbance: Disturbance | None = None,
        weighting: control.StateSpace | None = None,
        duration: float = 10.0,
        reward_scale: float | None = None,
        ctrl_cost_weight: float = 0.0,
        stroke_margin: float = 0.5,
        clip_actions: bool = False,
        plant: Plant | None = None,
        noise_model: object = None,
        render_mode: str | None = None,
    ) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError("IsolationVectorEnv does not render; use IsolationEnv")
        self.num_envs = num_envs
        self.core = IsolationCore(
            num_envs,
            plant=plant,
            observation=observation,
            disturbance=disturbance,
            weighting=weighting,
            duration=duration,
            reward_scale=reward_scale,
            ctrl_cost_weight=ctrl_cost_weight,
            stroke_margin=stroke_margin,
            clip_actions=clip_actions,
            physics_kwargs={"nthread": nthread},
            noise_model=noise_model,
        )
        self.render_mode = None
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float64)
        self.single_observation_space = spaces.Box(
            self.core.obs_low, self.core.obs_high, dtype=np.float64
        )
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._started = False
        self._obs = np.zeros((num_envs, self.core.obs_size))

    @property
    def reward_scale(self) -> float:
        return self.core.reward_scale

    def _reset_copies(self, idx: np.ndarray) -> np.ndarray:
        core = self.core
        seeds = [core.new_episode(int(i), self._rngs[i]) for i in idx]
        res = core.physics.reset(seeds, idx)
        if core.observation == "full":
            ph = core.physics
            return np.concatenate([res.y[:, :6], ph.qpos[idx] - ph.qpos_eq, ph.qvel[idx]], axis=1)
        return core.observe(res)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have {self.num_envs} entries, got {len(seeds)}")
        for i, s in enumerate(seeds):
            if s is not None or not self._started:
                self._rngs[i] = seeding.np_random(s)[0]
        self._started = True
        self._obs[:] = self._reset_copies(np.arange(self.num_envs))
        self._autoreset[:] = False
        return self._obs.copy(), {"time": np.zeros(self.num_envs)}

    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        core = self.core
        a = core.check_action(actions).reshape(self.num_envs, 3)
        restart = np.flatnonzero(self._autoreset)
        if restart.size:
            a = a.copy()
            a[restart] = 0.0
            # Put the ended copies somewhere sane (a diverged state may hold NaN) before the
            # batch step; their real reset, with their episode seed, follows it.
            core.physics.reset([0] * restart.size, restart)
        res = core.physics.step(core.plant_inputs(a))
        rewards, terminated, truncated, info = core.evaluate(a, res)
        obs = core.observe(res)
        if restart.size:
            obs[restart] = self._reset_copies(restart)
            rewards[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
            for key in ("reward_poi", "reward_ctrl", "poi_power", "time"):
                info[key][restart] = 0.0
        done = terminated | truncated
        if terminated.any():
            obs[terminated] = np.clip(
                np.nan_to_num(obs[terminated], nan=0.0), core.obs_low, core.obs_high
            )
        self._autoreset = done
        infos = dict(info)
        for key in info:
            infos[f"_{key}"] = np.ones(self.num_envs, dtype=bool)
        self._obs[:] = obs
        return obs, rewards.astype(np.float64), terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        pass
