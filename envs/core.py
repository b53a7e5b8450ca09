"""What the single and the vectorised ``cvip/Isolation-v0`` share: :class:`IsolationCore`
(set-up, action check, plant inputs, reward and info, observation) over ``n`` copies.

:class:`envs.isolation.IsolationEnv` uses it with one copy, :class:`envs.vector.IsolationVectorEnv`
with many. Where numba is installed the step's arithmetic around the physics runs in
:mod:`envs.task_kernels` (the same bits as the numpy form here).
"""

from __future__ import annotations

import math
from typing import Any

import control
import numpy as np

from cvip_sim.sim.plant import Plant
from envs import task_kernels
from envs.disturbances import (
    Disturbance,
    ShakerFeedforward,
    VoiceCoilNoise,
    check_disturbance,
)
from envs.edges import observation_groups, observation_names
from envs.physics import PlantBatch, StepResult
from envs.task import OBSERVATIONS, JFilter, calibrate_reward_scale, poi_weighting

__all__ = ["IsolationCore"]

_PIEZO = slice(3, 6)  # plant inputs pz_1..3
_COILS = slice(0, 3)  # plant inputs vc_1..3


class IsolationCore:
    """What the single and the vectorised env share: set-up, action map, reward, info.

    Not an env itself; :class:`IsolationEnv` uses it with one copy,
    :class:`envs.vector.IsolationVectorEnv` with many.
    """

    def __init__(
        self,
        n: int,
        *,
        plant: Plant | None,
        observation: str,
        disturbance: Disturbance | None,
        weighting: control.StateSpace | None,
        duration: float,
        reward_scale: float | None,
        ctrl_cost_weight: float,
        stroke_margin: float,
        clip_actions: bool,
        physics_kwargs: dict[str, Any] | None = None,
        noise_model: object = None,
        batched: bool = False,
        max_episode_steps: int | None = None,
    ) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(
                f"observation must be one of {sorted(OBSERVATIONS)}, got {observation!r}"
            )
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        if not (math.isfinite(ctrl_cost_weight) and ctrl_cost_weight >= 0):
            raise ValueError(f"ctrl_cost_weight must be finite and >= 0, got {ctrl_cost_weight!r}")
        if not (math.isfinite(stroke_margin) and stroke_margin > -1):
            raise ValueError(f"stroke_margin must be finite and > -1, got {stroke_margin!r}")
        self.plant = Plant() if plant is None else plant
        if not isinstance(self.plant, Plant):
            raise TypeError(
                f"plant must be a cvip_sim.sim.plant.Plant, got {type(plant).__name__}"
            )
        self.physics = PlantBatch(self.plant, n, **(physics_kwargs or {}))
        ph = self.physics
        self.n = n
        self.rate = ph.control_rate
        self.dt = 1.0 / self.rate
        self.max_steps = round(duration * self.rate)
        if self.max_steps < 1:
            raise ValueError(f"duration must last at least one control period, got {duration!r}")
        if max_episode_steps is not None:
            if isinstance(max_episode_steps, bool) or not (
                isinstance(max_episode_steps, (int, np.integer)) and max_episode_steps >= 1
            ):
                raise ValueError(
                    f"max_episode_steps must be None or an int >= 1, got {max_episode_steps!r}"
                )
            # TimeLimit's semantics: the episode ends at whichever limit comes first.
            self.max_steps = min(self.max_steps, int(max_episode_steps))
        self.observation = observation
        # Commands scaled by the reconstruction filter's peak gain can never drive the DA
        # converter past an actuator's range, whatever the action sequence.
        lo, hi = ph.input_low, ph.input_high
        half_range = np.minimum(-lo, hi)
        self.voltage_scale = half_range[_PIEZO] / ph.recon_gain
        self.coil_limit = float(np.min(half_range[_COILS]) / ph.recon_gain)
        if noise_model is not None:
            if disturbance is not None:
                raise ValueError(
                    "pass either disturbance or noise_model (which builds the "
                    "ShakerFeedforward disturbance), not both"
                )
            disturbance = ShakerFeedforward.from_noise_model(
                self.plant, noise_model, limit=self.coil_limit
            )
        self.disturbance = (
            VoiceCoilNoise(limit=self.coil_limit) if disturbance is None else disturbance
        )
        if not callable(self.disturbance):
            raise TypeError("disturbance must be callable(rng, n, sample_rate) -> (n, 3) currents")
        self.weighting = poi_weighting(self.dt) if weighting is None else weighting
        self.j_filter = JFilter(self.weighting, self.dt, n)
        jf = self.j_filter
        # The task's step in one compiled call (envs.task_kernels) where it is exact here.
        self._task_kernel = (
            task_kernels.AVAILABLE
            and jf._compiled
            and task_kernels.sum_squares_matches(n, (jf._p, 3))
        )
        self._j_inputs = np.ascontiguousarray(np.arange(6) if jf.inputs is None else jf.inputs)
        self._eq_of: object = None  # the physics whose equilibria _eq_rows holds
        if reward_scale is None:
            reward_scale = calibrate_reward_scale(self.plant, self.disturbance, self.weighting)
        if not (math.isfinite(reward_scale) and reward_scale > 0):
            raise ValueError(f"reward_scale must be finite and > 0, got {reward_scale!r}")
        self.reward_scale = float(reward_scale)
        self._neg_inv_scale = -1.0 / self.reward_scale
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        params = self.plant.params.stacks
        self.free_stroke = params.free_stroke_per_volt * float(np.max(half_range[_PIEZO]))
        self.stroke_limit = (1.0 + stroke_margin) * self.free_stroke
        self.clip_actions = bool(clip_actions)

        nobs = {"piezo": 3, "piezo_triad": 6, "full": 6 + ph.model.nq + ph.model.nv}[observation]
        self.obs_size = nobs
        self.groups = observation_groups(observation, ph.model)
        self.observation_names = observation_names(self.groups)
        assert len(self.observation_names) == nobs
        # Readings cannot leave the ADC range (times the anti-alias filter's peak gain); qpos
        # cannot leave the runaway bound without ending the episode; qvel has no bound.
        bound = np.concatenate(
            [
                ph.reading_bound[:6],
                np.full(ph.model.nq, ph.max_excursion),
                np.full(ph.model.nv, np.inf),
            ]
        )[:nobs]
        self.obs_low, self.obs_high = -bound, bound
        self.disturbance_record = np.zeros((n, self.max_steps, 3))
        self.noise_seed = np.zeros(n, dtype=np.uint64)
        self.steps = np.zeros(n, dtype=np.int64)
        self._u = np.zeros((n, 6))
        # A vector env takes (n, 3) even for n = 1 (what make_vec hands it).
        self._action_shape = (n, 3) if batched or n > 1 else (3,)
        self._copies = np.arange(n)

    # ------------------------------------------------------------------ pieces
    def check_action(self, action: object) -> np.ndarray:
        if self.n == 1 and type(action) is np.ndarray and action.shape == (3,):
            # One env's hot path: three Python comparisons instead of two reductions.
            a = action if action.dtype == np.float64 else action.astype(float)
            a0, a1, a2 = a.tolist()
            if -1.0 <= a0 <= 1.0 and -1.0 <= a1 <= 1.0 and -1.0 <= a2 <= 1.0:  # False for NaN
                return a
        a = np.asarray(action, dtype=float)
        if a.shape != self._action_shape:
            raise ValueError(
                f"action must have shape {self._action_shape} (pz_1..3 in [-1, 1]), got {a.shape}"
            )
        lo, hi = a.min(), a.max()
        if lo >= -1.0 and hi <= 1.0:  # also False for NaN
            return a
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite (no NaN or inf), got {a}")
        if self.clip_actions:
            return np.clip(a, -1.0, 1.0)
        raise ValueError(
            f"action must lie in [-1, 1] (normalised pz_1..3 voltage), got {a}; "
            "pass clip_actions=True to clip instead"
        )

    def new_episode(
        self, index: int, rng: np.random.Generator, options: dict[str, Any] | None = None
    ) -> int:
        """Draw copy ``index``'s disturbance record and noise seed; return the noise seed.

        ``options`` (checked by :func:`envs.edges.check_reset_options`) fix either draw.
        """
        # Both seeds are drawn whatever the options, so an option changes only its own part
        # and the generator's stream (the next episodes) stays the same.
        dist_seed, noise_seed = (int(s) for s in rng.integers(0, 2**63 - 1, size=2))
        options = options or {}
        dist_seed = options.get("disturbance_seed", dist_seed)
        noise_seed = options.get("noise_seed", noise_seed)
        if "disturbance" in options:
            currents = options["disturbance"]
        else:
            currents = self.disturbance(
                np.random.default_rng(dist_seed), self.max_steps, self.rate
            )
        self.disturbance_record[index] = check_disturbance(
            currents, self.max_steps, self.coil_limit
        )
        self.noise_seed[index] = noise_seed
        self.steps[index] = 0
        self.j_filter.reset(index)
        return noise_seed

    def observe(self, res: StepResult) -> np.ndarray:
        return self.observe_y(res.y)

    def observe_y(self, y: np.ndarray) -> np.ndarray:
        """The observation (n, obs_size) from the readings ``y`` and the physics state."""
        if self.observation == "full":
            ph = self.physics
            return np.concatenate([y[:, :6], ph.qpos - ph.qpos_eq, ph.qvel], axis=1)
        return y[:, : self.obs_size].copy()

    def plant_inputs(self, action: np.ndarray) -> np.ndarray:
        u = self._u
        if self._task_kernel:
            a = action if action.flags.c_contiguous else np.ascontiguousarray(action)
            task_kernels.fill_inputs(
                u, self.disturbance_record, self.steps, self.max_steps, a, self.voltage_scale
            )
            return u
        if self.n == 1:
            u[0, _COILS] = self.disturbance_record[0, min(int(self.steps[0]), self.max_steps - 1)]
        else:
            idx = np.minimum(self.steps, self.max_steps - 1)
            u[:, _COILS] = self.disturbance_record[self._copies, idx]
        u[:, _PIEZO] = action * self.voltage_scale
        return u

    def task_arrays(self, action: np.ndarray, res: tuple) -> tuple[np.ndarray, ...]:
        """:func:`envs.task_kernels.task_step` after a physics step: fresh ``vec``,
        ``sat``, ``scal``, ``flags`` (see there); ``steps`` advanced."""
        _, poi_acc, cold_acc, stroke, _, diverged = res
        n, jf, ph = self.n, self.j_filter, self.physics
        if ph is not self._eq_of:
            # The equilibria as (1 or n, 6) rows: views, which follow CopyPhysics.set.
            self._eq_of = ph
            self._eq_rows = (np.atleast_2d(ph.poi_eq), np.atleast_2d(ph.cold_plate_eq))
        vec = np.empty((n, 27))
        sat = np.empty((n, 3), dtype=bool)
        scal = np.empty((5, n))
        flags = np.empty((4, n), dtype=bool)
        task_kernels.task_step(
            poi_acc, cold_acc, stroke, *self._eq_rows, jf._m, jf._xa,
            self._j_inputs, jf._nx, jf._p, self._neg_inv_scale, self.ctrl_cost_weight,
            action, self._u, res[4], self.stroke_limit, diverged, self.steps, self.max_steps,
            self.dt, vec, sat, scal, flags,
        )  # fmt: skip
        return vec, sat, scal, flags

    def evaluate(self, action: np.ndarray, res: tuple):
        """Reward, terminated, truncated and the info arrays after a physics step.

        ``res`` is :meth:`cvip_sim.sim.batch.PlantBatch.step_arrays`'s tuple.
        """
        if self._task_kernel and self.j_filter._compiled:
            vec, sat, scal, flags = self.task_arrays(action, res)
            info = {
                "reward_poi": scal[1],
                "reward_ctrl": scal[2],
                "poi_power": scal[3],
                "poi_acc": vec[:, 0:6],
                "table_acc": vec[:, 6:12],
                "piezo_voltage": vec[:, 12:15],
                "piezo_stroke": vec[:, 18:21],
                "saturation": sat,
                "ctrl_peak": vec[:, 21:27],
                "disturbance": vec[:, 15:18],
                "stroke_violation": flags[0],
                "diverged": flags[3],
                "time": scal[4],
            }
            return scal[0], flags[1], flags[2], info
        # The numpy form (the same operations; what runs without numba).
        # step_arrays' arrays may be the physics' buffers: copies into info.
        _, poi_acc, cold_acc, stroke, ctrl_peak, diverged = res
        stroke, ctrl_peak, diverged = stroke.copy(), ctrl_peak.copy(), diverged.copy()
        ph = self.physics
        self.steps += 1
        poi = poi_acc - ph.poi_eq
        e = self.j_filter(poi)
        power = np.einsum("ij,ij->i", e, e)
        a = action.reshape(self.n, 3)
        reward_poi = power * self._neg_inv_scale
        reward_ctrl = (
            -self.ctrl_cost_weight * np.einsum("ij,ij->i", a, a)
            if self.ctrl_cost_weight
            else np.zeros(self.n)
        )
        over_stroke = (stroke.max(axis=1) > self.stroke_limit) | (
            stroke.min(axis=1) < -self.stroke_limit
        )
        terminated = over_stroke | diverged
        truncated = self.steps >= self.max_steps
        info = {
            "reward_poi": reward_poi,
            "reward_ctrl": reward_ctrl,
            "poi_power": power,
            "poi_acc": poi,
            "table_acc": cold_acc - ph.cold_plate_eq,
            "piezo_voltage": a * self.voltage_scale,
            "piezo_stroke": stroke,  # fresh arrays: StepResult computes them per step
            "saturation": np.abs(a) >= 1.0,
            "ctrl_peak": ctrl_peak,
            "disturbance": self._u[:, _COILS].copy(),
            "stroke_violation": over_stroke,
            "diverged": diverged,
            "time": self.steps * self.dt,
        }
        return reward_poi + reward_ctrl, terminated, truncated, info
