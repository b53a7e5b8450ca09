"""The ``cvip/...-v1`` task family batched: the ``vector_entry_point`` of every v1 id.

:class:`IsolationTaskVectorEnv` is :class:`envs.vector.IsolationVectorEnv` plus what
:class:`envs.tasks.IsolationTaskEnv` adds to the single env (disturbance source, sensor
model, voice-coil action, domain randomisation), so that
``gym.make_vec(id, num_envs=n, vectorization_mode="vector_entry_point")`` works for every
id of :data:`envs.tasks.TASKS`, copy ``i`` giving the episodes of ``gym.make(id)`` reset
with ``seed + i`` bit for bit (``tests/test_envs_task_vector.py``).

A randomised task gives each copy its own plant per episode, so its copies cannot share
one MuJoCo model: :class:`CopyPhysics` steps one :class:`envs.physics.PlantBatch` per
copy (a loop over the copies, each one ``mujoco.rollout`` call); the signal chain of a
copy, the reward and the observation stay batched. The nominal tasks keep the one
batched physics of :class:`~envs.vector.IsolationVectorEnv`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from cvip_sim.sim.plant import Plant
from envs.edges import RESET_OPTIONS
from envs.physics import PlantBatch, StepResult
from envs.randomisation import (
    RANDOMISATION_OPTIONS,
    PlantVariant,
    Randomisation,
    build_variant_plant,
    check_variant_options,
)
from envs.tasks import apply_task, check_task_options, resolve_task
from envs.vector import IsolationVectorEnv

__all__ = ["CopyPhysics", "IsolationTaskVectorEnv"]


class CopyPhysics:
    """``n`` one-copy :class:`~envs.physics.PlantBatch` es behind the batch interface.

    What :class:`envs.core.IsolationCore` and the vector env read of their physics
    (``reset``, ``step``, the equilibria and the state), per copy; each copy's physics may
    be of another plant (:meth:`set`). The :class:`~envs.physics.StepResult` holds the
    first six readings (piezo, table triad: what an observation takes; a roving triad,
    where a variant's plant has one, is left out) and no ``sensordata``.

    Parameters
    ----------
    copies : list of PlantBatch
        One single-copy physics per copy.
    """

    def __init__(self, copies: list[PlantBatch]) -> None:
        if not copies or any(c.n != 1 for c in copies):
            raise ValueError("copies must be a non-empty list of one-copy PlantBatch")
        self.copies = list(copies)
        self.n = len(copies)
        self.poi_eq = np.stack([c.poi_eq for c in copies])
        self.cold_plate_eq = np.stack([c.cold_plate_eq for c in copies])
        self.qpos_eq = np.stack([c.qpos_eq for c in copies])

    def set(self, index: int, physics: PlantBatch) -> None:
        """Copy ``index`` runs on ``physics`` from its next reset."""
        self.copies[index] = physics
        self.poi_eq[index] = physics.poi_eq
        self.cold_plate_eq[index] = physics.cold_plate_eq
        self.qpos_eq[index] = physics.qpos_eq

    @property
    def qpos(self) -> np.ndarray:
        return np.concatenate([c.qpos for c in self.copies])

    @property
    def qvel(self) -> np.ndarray:
        return np.concatenate([c.qvel for c in self.copies])

    @staticmethod
    def _stack(results: list[StepResult]) -> StepResult:
        def cat(name: str) -> np.ndarray:
            return np.concatenate([getattr(r, name) for r in results])

        return StepResult(
            y=np.concatenate([r.y[:, :6] for r in results]),
            poi_acc=cat("poi_acc"),
            cold_plate_acc=cat("cold_plate_acc"),
            stroke=cat("stroke"),
            ctrl_peak=cat("ctrl_peak"),
            diverged=cat("diverged"),
            sensordata=np.zeros((len(results), 0)),
        )

    def reset(self, seeds, index=None) -> StepResult:
        """As :meth:`PlantBatch.reset`: the listed copies (default all) at equilibrium."""
        idx = np.arange(self.n) if index is None else np.asarray(index, dtype=int).reshape(-1)
        if len(seeds) != idx.size:
            raise ValueError(f"seeds must have {idx.size} entries, got {len(seeds)}")
        return self._stack(
            [self.copies[i].reset([s]) for i, s in zip(idx.tolist(), seeds, strict=True)]
        )

    def step(self, u: np.ndarray) -> StepResult:
        """As :meth:`PlantBatch.step`, copy by copy."""
        return self._stack([c.step(u[i : i + 1]) for i, c in enumerate(self.copies)])

    def step_arrays(self, u: np.ndarray) -> tuple[np.ndarray, ...]:
        """As :meth:`PlantBatch.step_arrays`, copy by copy (each part stacked)."""
        parts = [c.step_arrays(u[i : i + 1]) for i, c in enumerate(self.copies)]
        y, *rest = (np.concatenate(field) for field in zip(*parts, strict=True))
        return (y[:, :6], *rest)  # as _stack: the first six readings


class IsolationTaskVectorEnv(IsolationVectorEnv):
    """``num_envs`` copies of a v1 task (:class:`envs.tasks.IsolationTaskEnv`) in one batch.

    The task arguments (``disturbance_source``, ``sensors``, ``coil_action``,
    ``randomise``) are :class:`~envs.tasks.IsolationTaskEnv`'s, everything else
    :class:`~envs.vector.IsolationVectorEnv`'s. Batched as the single task is built:

    - ``coil_action=True``: actions ``(num_envs, 6)``; ``info`` has ``coil_current`` and
      ``coil_saturation`` per copy, ``disturbance`` is the drawn record;
    - ``randomise``: each copy draws its variant per episode from its own generator
      (after its disturbance and noise seeds, as the single task); the reset ``info``
      holds ``payload_scale``, ``roving_mass`` and ``table`` per copy and
      :attr:`variants` the copies' variants. Reset options ``payload_scale``,
      ``roving_mass``, ``table`` take one value for all copies or a list with one per copy.
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        disturbance_source: str = "shaker_noise",
        sensors: str = "rig",
        coil_action: bool = False,
        randomise: bool | Randomisation = False,
        plant: Plant | None = None,
        disturbance: Any = None,
        noise_model: object = None,
        **kwargs: Any,
    ) -> None:
        plant, randomisation, cold, calibrate, kwargs = resolve_task(
            disturbance_source, sensors, randomise, plant, disturbance, noise_model, kwargs
        )
        super().__init__(
            num_envs, plant=plant, disturbance=disturbance, noise_model=noise_model, **kwargs
        )
        apply_task(
            self, plant, cold, calibrate, disturbance_source, sensors, coil_action,
            randomise, randomisation,
        )  # fmt: skip
        core = self.core
        self.variants: list[PlantVariant | None] = [None] * num_envs
        if randomisation is not None:
            # Plants per variant are shared by the copies (an MjModel is read-only), the
            # physics (MuJoCo data, filter states) is each copy's own.
            self._variant_plants: dict[PlantVariant, Plant] = {}
            self._copy_physics: list[tuple[PlantVariant | None, PlantBatch]] = [
                (None, PlantBatch(plant, 1)) for _ in range(num_envs)
            ]
            core.physics = CopyPhysics([ph for _, ph in self._copy_physics])
        if self.coil_action:
            core._action_shape = (num_envs, 6)
            self.single_action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=self.dtype)
            self.action_space = batch_space(self.single_action_space, num_envs)
            self._drawn = np.zeros((num_envs, core.max_steps, 3))

    # ------------------------------------------------------------------ episodes
    def _variant_physics(self, i: int, variant: PlantVariant) -> PlantBatch:
        last, physics = self._copy_physics[i]
        if last == variant:
            return physics
        plant = self._variant_plants.get(variant)
        if plant is None:
            if len(self._variant_plants) >= 2 * self.num_envs:
                self._variant_plants.pop(next(iter(self._variant_plants)))
            plant = build_variant_plant(
                self.core.plant, variant, self.randomisation.roving_position
            )
            self._variant_plants[variant] = plant
        physics = PlantBatch(plant, 1)
        self._copy_physics[i] = (variant, physics)
        return physics

    def _new_episode(self, i: int) -> int:
        options = self._options[i]
        self._episode_start[i] = (self._rngs[i].bit_generator.state, options)
        base = {k: v for k, v in options.items() if k in RESET_OPTIONS}
        seed = self.core.new_episode(i, self._rngs[i], base)
        if self.randomisation is not None:
            variant = self.randomisation.draw(self._rngs[i], options)
            self.variants[i] = variant
            self.core.physics.set(i, self._variant_physics(i, variant))
        if self.coil_action:
            self._drawn[i] = self.core.disturbance_record[i]
        self._options[i] = {}
        return seed

    def _copy_options(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        options = dict(options)
        randomised = self.randomisation is not None
        known = set(RESET_OPTIONS) | (set(RANDOMISATION_OPTIONS) if randomised else set())
        unknown = sorted(set(options) - known, key=str)
        if unknown:
            check_task_options({unknown[0]: None}, randomised)  # raises, naming the known keys
        variant = {k: options.pop(k) for k in list(options) if k in RANDOMISATION_OPTIONS}
        out = super()._copy_options(options)
        n = self.num_envs
        for key, value in variant.items():
            if isinstance(value, (list, tuple, np.ndarray)):
                if len(value) != n:
                    raise ValueError(
                        f"reset option {key!r} must be one value or {n} values, got {len(value)}"
                    )
                values = list(value)
            else:
                values = [value] * n
            for i, v in enumerate(values):
                out[i].update(check_variant_options({key: v}))
        return out

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        if self.randomisation is not None:
            fields = [dataclasses.asdict(v) for v in self.variants]
            for key in ("payload_scale", "roving_mass"):
                info[key] = np.array([f[key] for f in fields])
            info["table"] = np.array([f["table"] for f in fields], dtype=object)
        return obs, info

    def step(self, actions):
        if not self.coil_action:
            return super().step(actions)
        if not self._started:
            raise RuntimeError("call reset() before step()")
        core, n = self.core, self.num_envs
        a = core.check_action(actions).reshape(n, 6)
        k = np.minimum(core.steps, core.max_steps - 1)
        lim = core.coil_limit
        copies = np.arange(n)
        drawn = self._drawn[copies, k]
        wanted = drawn + a[:, 3:] * lim
        current = np.clip(wanted, -lim, lim)
        # The base step replays the record at step k: put this step's coil current there.
        core.disturbance_record[copies, k] = current
        restarting = self._autoreset.copy()
        obs, rewards, term, trunc, info = self._step_piezo(np.ascontiguousarray(a[:, :3]))
        if core.ctrl_cost_weight:
            for i in np.flatnonzero(~restarting):
                # Per copy, as the single task charges it (the same bits).
                extra = -core.ctrl_cost_weight * float(a[i, 3:] @ a[i, 3:])
                info["reward_ctrl"][i] = info["reward_ctrl"][i] + extra
                rewards[i] = rewards[i] + extra
        info["disturbance"] = drawn
        info["coil_current"] = current
        info["coil_saturation"] = np.abs(wanted) > lim
        info["saturation"] = np.abs(a) >= 1.0
        for key in ("coil_current", "coil_saturation"):
            info[f"_{key}"] = np.ones(n, dtype=bool)
        return obs, rewards, term, trunc, info
