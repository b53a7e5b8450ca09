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
from envs.core import IsolationCore
from envs.disturbances import Disturbance
from envs.edges import (
    CoreObservations,
    check_option_keys,
    check_reset_options,
    dict_space,
    generator_from_state,
    plant_record,
    rebuild_plant,
    ss_rebuild,
    ss_record,
)

__all__ = ["IsolationVectorEnv"]


class IsolationVectorEnv(CoreObservations, VectorEnv):
    """``num_envs`` copies of :class:`envs.isolation.IsolationEnv` in one batch.

    Same task, spaces, rewards and ``info`` keys as the single env (see its docstring),
    with a leading batch axis. The physics of all copies advance in one
    ``mujoco.rollout`` call on ``nthread`` threads and the signal chain, reward and
    observation are computed for the whole batch at once, which is what makes it faster
    than :class:`gymnasium.vector.SyncVectorEnv` (see ``benchmarks/bench_env.py``). Below
    :data:`envs.physics.ROLLOUT_MIN_COPIES` copies the rollout runs in the caller's
    thread (a thread hand-off costs more than it saves there).

    Parameters
    ----------
    num_envs : int
        Number of copies.
    nthread : int or None
        Rollout threads (default ``min(num_envs, 2)``).
    **kwargs
        As :class:`envs.isolation.IsolationEnv` (``observation``, ``disturbance``,
        ``weighting``, ``duration``, ``reward_scale``, ``ctrl_cost_weight``,
        ``stroke_margin``, ``clip_actions``, ``plant``, ``noise_model``, ``dtype``,
        ``dict_observation``); no rendering.
    max_episode_steps : int or None
        Truncate after this many steps if that comes before ``duration`` (what
        ``gym.make_vec`` passes from the registration, as ``TimeLimit`` does for one env).

    Notes
    -----
    ``reset(seed=s)`` seeds copy ``i`` with ``s + i`` (the convention of Gymnasium's
    vector envs), so copy ``i`` runs exactly the episodes of ``IsolationEnv`` reset with
    ``seed=s + i``. Autoreset is ``NEXT_STEP``: the step after an episode ends resets that
    copy, ignores its action and returns its first observation with reward 0.

    ``reset(options=...)`` takes the single env's options; a seed option may be one int
    for all copies or a list with one per copy, a ``disturbance`` array ``(steps, 3)`` or
    ``(num_envs, steps, 3)``.

    Pickling (and ``copy.deepcopy``) rebuilds the MuJoCo objects from the construction
    arguments; every copy of the new env starts its current episode again, as
    :class:`envs.isolation.IsolationEnv` does.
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
        dtype: type = np.float32,
        dict_observation: bool = False,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError("IsolationVectorEnv does not render; use IsolationEnv")
        dtype = np.dtype(dtype).type
        if dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype must be np.float32 or np.float64, got {dtype!r}")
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
            batched=True,
            max_episode_steps=max_episode_steps,
        )
        core = self.core
        self._init_kwargs = {
            "num_envs": num_envs,
            "nthread": nthread,
            "observation": observation,
            "disturbance": core.disturbance,
            "duration": duration,
            "reward_scale": core.reward_scale,
            "ctrl_cost_weight": ctrl_cost_weight,
            "stroke_margin": stroke_margin,
            "clip_actions": clip_actions,
            "dtype": dtype,
            "dict_observation": bool(dict_observation),
            "max_episode_steps": max_episode_steps,
        }
        self.dtype = dtype
        self.dict_observation = bool(dict_observation)
        self.render_mode = None
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=dtype)
        box = spaces.Box(core.obs_low.astype(dtype), core.obs_high.astype(dtype), dtype=dtype)
        self.single_observation_space = dict_space(core.groups, box) if dict_observation else box
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._started = False
        self._obs = np.zeros((num_envs, self.core.obs_size))
        self._episode_start: list[tuple[dict, dict] | None] = [None] * num_envs
        self._options: list[dict] = [{} for _ in range(num_envs)]

    @property
    def reward_scale(self) -> float:
        return self.core.reward_scale

    def __getstate__(self) -> dict[str, Any]:
        # As IsolationEnv: MuJoCo's Rollout and the filter closures are rebuilt on unpickle.
        return {
            "kwargs": {**self._init_kwargs, "weighting": ss_record(self.core.weighting)},
            "plant": plant_record(self.core.plant),
            "started": self._started,
            "episode_start": self._episode_start,
            "rngs": [r.bit_generator.state for r in self._rngs],
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        kwargs = {**state["kwargs"], "weighting": ss_rebuild(state["kwargs"]["weighting"])}
        self.__init__(plant=rebuild_plant(state["plant"]), **kwargs)
        if state["started"]:
            # Every copy starts its current episode again, from the generator state and
            # options its reset had.
            self._started = True
            for i, (rng_state, options) in enumerate(state["episode_start"]):
                self._rngs[i] = generator_from_state(rng_state)
                self._options[i] = options
            self._obs[:] = self._reset_copies(np.arange(self.num_envs))
        self._rngs = [generator_from_state(s) for s in state["rngs"]]

    def _copy_options(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        """The reset options of each copy: lists split per copy, the rest shared."""
        n = self.num_envs
        out: list[dict[str, Any]] = [{} for _ in range(n)]
        for key, value in check_option_keys(options).items():
            if key == "disturbance":
                arr = np.asarray(value, dtype=float)
                per_copy = arr.ndim == 3
                if per_copy and arr.shape[0] != n:
                    raise ValueError(
                        f"reset option 'disturbance' must be (steps, 3) or ({n}, steps, 3), "
                        f"got {arr.shape}"
                    )
                values = list(arr) if per_copy else [arr] * n
            elif isinstance(value, (list, tuple, np.ndarray)):
                if len(value) != n:
                    raise ValueError(
                        f"reset option {key!r} must be one int or {n} ints, got {len(value)}"
                    )
                values = [check_reset_options({key: v})[key] for v in value]
            else:
                values = [check_reset_options({key: value})[key]] * n
            for i, v in enumerate(values):
                out[i][key] = v
        return out

    def _new_episode(self, i: int) -> int:
        """Copy ``i``'s next episode from its generator and options; its noise seed."""
        self._episode_start[i] = (self._rngs[i].bit_generator.state, self._options[i])
        seed = self.core.new_episode(i, self._rngs[i], self._options[i])
        self._options[i] = {}  # options hold for the reset they came with only
        return seed

    def _reset_copies(self, idx: np.ndarray) -> np.ndarray:
        core = self.core
        seeds = [self._new_episode(int(i)) for i in idx]
        res = core.physics.reset(seeds, idx)
        if core.observation == "full":
            ph = core.physics
            return np.concatenate([res.y[:, :6], ph.qpos[idx] - ph.qpos_eq, ph.qvel[idx]], axis=1)
        return core.observe(res)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self._options = self._copy_options(options or {})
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
        return self._out(self._obs), {"time": np.zeros(self.num_envs)}

    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        return self._step_piezo(self.core.check_action(actions).reshape(self.num_envs, 3))

    def _step_piezo(self, a: np.ndarray):
        """The step of checked piezo actions ``a`` (num_envs, 3), autoreset included."""
        core = self.core
        restart = np.flatnonzero(self._autoreset)
        if restart.size:
            a = a.copy()
            a[restart] = 0.0
            # Put the ended copies somewhere sane (a diverged state may hold NaN) before the
            # batch step; their real reset, with their episode seed, follows it.
            core.physics.reset([0] * restart.size, restart)
        res = core.physics.step_arrays(core.plant_inputs(a))
        rewards, terminated, truncated, info = core.evaluate(a, res)
        obs = core.observe_y(res[0])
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
        masks = np.ones((len(info), self.num_envs), dtype=bool)  # one block, a row per key
        for key, mask in zip(info, masks, strict=True):
            infos[f"_{key}"] = mask
        self._obs[:] = obs
        return self._out(obs), rewards.astype(np.float64), terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        pass
