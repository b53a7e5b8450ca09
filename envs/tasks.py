"""The registered task family: isolation against shaker noise or cold-plate vibration, with
rig or ideal sensors, with or without a voice-coil action, nominal or randomised.

One table, :data:`TASKS`, registers the family (dm_control suite's registry manner): each
row is a Gymnasium id and the :class:`IsolationTaskEnv` arguments that make the task.
``cvip/Isolation-v0`` (:class:`envs.isolation.IsolationEnv`) stays registered unchanged.
Every id's ``vector_entry_point`` is :class:`envs.task_vector.IsolationTaskVectorEnv`, so
``gym.make_vec(id, n, vectorization_mode="vector_entry_point")`` batches the task.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import SignalChainConfig
from envs.disturbances import ShakerFeedforward
from envs.edges import RESET_OPTIONS, check_reset_options, plant_record
from envs.isolation import IsolationEnv
from envs.randomisation import (
    RANDOMISATION_OPTIONS,
    PlantCache,
    PlantVariant,
    Randomisation,
    check_variant_options,
)

__all__ = [
    "DISTURBANCE_SOURCES",
    "SENSORS",
    "TASKS",
    "IsolationTaskEnv",
    "check_task_options",
    "coldplate_core",
    "coldplate_disturbance",
    "register_tasks",
    "resolve_task",
]

#: Disturbance sources: name -> what the voice coils replay.
DISTURBANCE_SOURCES: dict[str, str] = {
    "shaker_noise": "band-limited voice-coil noise (envs.disturbances.VoiceCoilNoise), v0's",
    "cold_plate": "the cold-plate noise model G_n replicated on the table by C_vc (3-1)",
}
#: Sensor models: name -> signal chain.
SENSORS: dict[str, str] = {
    "rig": "the rig's chain: sensor noise and 16-bit quantisation on",
    "ideal": "the same chain without sensor noise and quantisation",
}
#: Steps of a default episode (10 s at 1 kHz), as for v0.
MAX_EPISODE_STEPS = 10_000

_BASE = {
    "Isolation": {},
    "IsolationColdPlate": {"disturbance_source": "cold_plate"},
    "IsolationIdealSensors": {"sensors": "ideal"},
    "IsolationFeedforward": {"coil_action": True},
}
#: The family: Gymnasium id -> :class:`IsolationTaskEnv` keyword arguments. Every task
#: comes nominal and randomised (``...Randomised-v1``, ``randomise=True``).
TASKS: dict[str, dict[str, Any]] = {
    **{f"cvip/{name}-v1": kwargs for name, kwargs in _BASE.items()},
    **{f"cvip/{name}Randomised-v1": {**kw, "randomise": True} for name, kw in _BASE.items()},
}


def register_tasks() -> None:
    """Register every id of :data:`TASKS` (once; importing :mod:`envs` calls this)."""
    for env_id, kwargs in TASKS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="envs.tasks:IsolationTaskEnv",
                vector_entry_point="envs.task_vector:IsolationTaskVectorEnv",
                kwargs=dict(kwargs),
                max_episode_steps=MAX_EPISODE_STEPS,
            )


@lru_cache(maxsize=2)
def _coldplate_model(sample_rate: float):
    # The reference cold-plate recording's identified G_n (3 s): one per rate and process.
    from cvip_sim.control.disturbances import identify_coldplate_model

    return identify_coldplate_model(seed=0, sample_rate=sample_rate)


@lru_cache(maxsize=4)
def _coldplate_design(params, table: str, chain: SignalChainConfig) -> ShakerFeedforward:
    # C_vc of Eq. 3-2 on the plant of these (hashable, frozen) parameters: 3 s, so kept
    # per parameter set for the process (a memo of a pure function, not shared state).
    plant = Plant(params, table=table, chain=chain)
    return ShakerFeedforward.from_noise_model(plant, _coldplate_model(plant.control_rate))


def coldplate_disturbance(plant: Plant, limit: float) -> ShakerFeedforward:
    """The cold-plate vibration replayed by ``plant``'s shaker (thesis 3-1, Eq. 3-2).

    ``G_n`` is identified from the reference cold-plate recording
    (:func:`cvip_sim.control.disturbances.identify_coldplate_model`, seed 0) and ``C_vc``
    synthesised on ``plant``'s linearisation by
    :meth:`envs.disturbances.ShakerFeedforward.from_noise_model`, with the model's
    envelope; both are memoised per parameter set (6 s the first time, then free).

    Parameters
    ----------
    plant : Plant
        The plant whose coils replay the vibration.
    limit : float
        Current clip, A (the env's coil limit).
    """
    if plant.table is None or plant.roving_position is not None:
        # An edited model or a mounted roving mass: its parameters do not describe it.
        design = ShakerFeedforward.from_noise_model(plant, _coldplate_model(plant.control_rate))
    else:
        design = _coldplate_design(plant.params, plant.table, plant.chain)
    return ShakerFeedforward(
        design.feedforward,
        envelope=design.envelope,
        burn_in=design.burn_in,
        limit=limit,
        envelope_model=design.envelope_model,
    )


def check_task_options(options: dict | None, randomised: bool) -> dict[str, Any]:
    """Reset options of a task: v0's (:data:`envs.edges.RESET_OPTIONS`) and, when the task
    randomises, :data:`envs.randomisation.RANDOMISATION_OPTIONS`; any other key raises
    ``ValueError`` naming it and the known keys."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
    known = set(RESET_OPTIONS) | (set(RANDOMISATION_OPTIONS) if randomised else set())
    unknown = sorted(set(options) - known, key=str)
    if unknown:
        hint = (
            " (randomisation options need a randomised task: randomise=True)"
            if unknown[0] in RANDOMISATION_OPTIONS
            else ""
        )
        raise ValueError(
            f"unknown reset option {unknown[0]!r}{hint}; known options are {sorted(known)}"
        )
    out = check_reset_options({k: v for k, v in options.items() if k in RESET_OPTIONS})
    out.update(check_variant_options(options))
    return out


def resolve_task(
    disturbance_source: str,
    sensors: str,
    randomise: bool | Randomisation,
    plant: Plant | None,
    disturbance: Any,
    noise_model: object,
    kwargs: dict[str, Any],
) -> tuple[Plant, Randomisation | None, bool, bool, dict[str, Any]]:
    """Check a task's arguments: its plant, randomisation, whether the cold-plate source is
    built here and its reward scale calibrated (:func:`coldplate_core`), and the env's
    keyword arguments.

    What :class:`IsolationTaskEnv` and :class:`envs.task_vector.IsolationTaskVectorEnv`
    share; see the former's docstring for the arguments.
    """
    if disturbance_source not in DISTURBANCE_SOURCES:
        raise ValueError(
            f"disturbance_source must be one of {sorted(DISTURBANCE_SOURCES)}, "
            f"got {disturbance_source!r}"
        )
    if sensors not in SENSORS:
        raise ValueError(f"sensors must be one of {sorted(SENSORS)}, got {sensors!r}")
    if isinstance(randomise, Randomisation):
        randomisation = randomise
    elif randomise is True or randomise is False:
        randomisation = Randomisation() if randomise else None
    else:
        raise TypeError(
            f"randomise must be a bool or an envs.randomisation.Randomisation, got "
            f"{type(randomise).__name__}"
        )
    ideal = SignalChainConfig(noise=False, quantisation=False)
    if plant is None:
        plant = Plant(chain=ideal) if sensors == "ideal" else Plant()
    elif sensors == "ideal" and (plant.chain.noise or plant.chain.quantisation):
        raise ValueError(
            "sensors='ideal' needs a plant whose chain has noise=False and "
            "quantisation=False (or pass no plant)"
        )
    if randomisation is not None and plant.table is None:
        raise ValueError("randomise needs a plant built by Plant(...), not Plant.from_model")
    cold = disturbance_source == "cold_plate" and disturbance is None and noise_model is None
    calibrate = cold and kwargs.get("reward_scale") is None
    if calibrate:
        # Calibrated by coldplate_core once the source exists (it needs the coil limit,
        # which the env's physics knows): the env is built with a stand-in scale.
        kwargs = {**kwargs, "reward_scale": 1.0}
    return plant, randomisation, cold, calibrate, kwargs


def coldplate_core(core: Any, plant: Plant, calibrate: bool) -> None:
    """Give an :class:`envs.core.IsolationCore` the cold-plate source (and, with
    ``calibrate``, the reward scale of that source on the nominal plant)."""
    from envs.task import calibrate_reward_scale

    core.disturbance = coldplate_disturbance(plant, core.coil_limit)
    if calibrate:
        core.reward_scale = float(calibrate_reward_scale(plant, core.disturbance, core.weighting))
        core._neg_inv_scale = -1.0 / core.reward_scale


def apply_task(
    env: Any,
    plant: Plant,
    cold: bool,
    calibrate: bool,
    disturbance_source: str,
    sensors: str,
    coil_action: bool,
    randomise: bool | Randomisation,
    randomisation: Randomisation | None,
) -> None:
    """The task's part of an env's construction, the same for one env and a batch: the
    cold-plate source, the task's settings (recorded for pickling) and its attributes."""
    core = env.core
    if cold:
        coldplate_core(core, plant, calibrate)
        env._init_kwargs.update(disturbance=core.disturbance, reward_scale=core.reward_scale)
    env._init_kwargs.update(
        disturbance_source=disturbance_source,
        sensors=sensors,
        coil_action=bool(coil_action),
        randomise=randomise if randomisation is None else randomisation,
    )
    env.disturbance_source = disturbance_source
    env.sensors = sensors
    env.coil_action = bool(coil_action)
    env.randomisation = randomisation


class IsolationTaskEnv(IsolationEnv):
    """A task of the ``cvip/...-v1`` family: :class:`envs.isolation.IsolationEnv` plus the
    disturbance source, the sensor model, a voice-coil action and domain randomisation.

    Everything not listed here (spaces, reward, episode end, pickling, ``info``) is
    :class:`~envs.isolation.IsolationEnv`'s; read its docstring first.

    ## Tasks (:data:`TASKS`)
    | id | task |
    |----|------|
    | ``cvip/Isolation-v1`` | v0's task: isolation against voice-coil (shaker) noise |
    | ``cvip/IsolationColdPlate-v1`` | against the cold-plate vibration, replayed by the shaker |
    | ``cvip/IsolationIdealSensors-v1`` | shaker noise, sensors without noise and quantisation |
    | ``cvip/IsolationFeedforward-v1`` | shaker noise, the three voice coils as extra actions |
    | ``cvip/<task>Randomised-v1`` | each of the above with domain randomisation |

    ## Arguments (beyond IsolationEnv's)
    | argument | default | meaning |
    |----------|---------|---------|
    | ``disturbance_source`` | ``"shaker_noise"`` | :data:`DISTURBANCE_SOURCES` |
    | ``sensors`` | ``"rig"`` | :data:`SENSORS` |
    | ``coil_action`` | ``False`` | three more actions that drive the voice coils |
    | ``randomise`` | ``False`` | True or an :class:`envs.randomisation.Randomisation` |

    ``"cold_plate"``: ``disturbance = coldplate_disturbance(plant, coil_limit)``, the
    reference cold-plate model ``G_n`` through ``C_vc`` designed on the nominal plant
    (6 s at the first construction in a process, memoised after); a ``disturbance`` or
    ``noise_model`` passed explicitly is used instead. ``"ideal"`` builds the plant with
    ``SignalChainConfig(noise=False, quantisation=False)`` (filters, delay, charge
    amplifier and ADC range kept); a ``plant`` passed with it must have that chain.

    ## Voice-coil action (``coil_action=True``, thesis C_vc task)
    ``Box(-1, 1, (6,))``: ``pz_1..3`` as in v0, then ``vc_1..3``. The coil currents are
    the episode's disturbance plus ``action[3:6] * coil_limit``, clipped to
    ``+-coil_limit`` (the coil range over the reconstruction filter's peak gain, 1.53 A,
    so the DA converter never leaves its range). ``info["disturbance"]`` stays the drawn
    record; ``info["coil_current"]`` is what the coils got, ``info["coil_saturation"]``
    where the clip acted; ``reward_ctrl`` weighs all six actions.

    ## Domain randomisation (``randomise``)
    Per episode a :class:`envs.randomisation.PlantVariant` is drawn from the episode's
    generator after the disturbance and noise seeds (so the same seed gives the same
    disturbance record as the nominal task, and the same plant): payload mass x
    ``U(0.8, 1.2)``, roving sensor and cable mass ``U(0, 0.133)`` kg at payload mount 9,
    table ``"tightened"`` or ``"loose"``. The reward scale and the cold-plate ``C_vc``
    stay those of the nominal plant (a design does not know the payload it meets), so
    rewards compare across variants. The variant is ``env.unwrapped.variant`` and in the
    reset ``info`` (``payload_scale``, ``roving_mass``, ``table``). A reset with a new
    variant costs about 20 ms more than a nominal one (0.4 % of a 10 s episode,
    ``benchmarks/bench_task_reset.py``); the last 8 variants are cached.

    Reset options of a randomised task, beyond v0's (a non-randomised task rejects them):

    | option | value | effect |
    |--------|-------|--------|
    | ``"payload_scale"`` | float > 0 | payload mass / nominal this episode |
    | ``"roving_mass"`` | float >= 0 | roving sensor and cable mass, kg |
    | ``"table"`` | ``"tightened"``, ``"loose"`` | table suspension |

    The values are drawn all the same (the following episodes do not change); unknown
    keys raise ``ValueError`` naming the known ones.

    ## Version History
    * v1: the family (cold-plate, ideal-sensor, voice-coil and randomised tasks);
      ``cvip/Isolation-v1`` is ``cvip/Isolation-v0``'s task.
    """

    def __init__(
        self,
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
        super().__init__(plant=plant, disturbance=disturbance, noise_model=noise_model, **kwargs)
        apply_task(
            self, plant, cold, calibrate, disturbance_source, sensors, coil_action,
            randomise, randomisation,
        )  # fmt: skip
        core = self.core
        self._nominal = plant
        self._plants = (
            None if randomisation is None else PlantCache(plant, randomisation.roving_position)
        )
        self.variant: PlantVariant | None = None
        if self.coil_action:
            core._action_shape = (6,)
            self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=self.dtype)
            self._drawn = np.zeros((core.max_steps, 3))

    # ------------------------------------------------------------------ episodes
    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        # The nominal plant rebuilds the env; the episode's variant is drawn again on replay.
        state["plant"] = plant_record(self._nominal)
        return state

    @property
    def disturbance_record(self) -> np.ndarray:
        """This episode's drawn coil currents ``(steps, 3)``, A (read-only view)."""
        if not self.coil_action:
            return super().disturbance_record
        view = self._drawn.view()
        view.setflags(write=False)
        return view

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        gym.Env.reset(self, seed=seed)
        options = check_task_options(options, randomised=self.randomisation is not None)
        return self._start_episode(options)

    def _start_episode(self, options: dict[str, Any]):
        core = self.core
        self._episode_start = (self.np_random.bit_generator.state, options)
        base = {k: v for k, v in options.items() if k in RESET_OPTIONS}
        noise_seed = core.new_episode(0, self.np_random, base)
        info: dict[str, Any] = {"time": 0.0}
        if self.randomisation is not None:
            self.variant = self.randomisation.draw(self.np_random, options)
            plant, physics = self._plants.get(self.variant)
            if plant is not self.plant and self._renderer is not None:
                self.close()  # the renderer holds the previous variant's model
            core.plant, core.physics, self.plant = plant, physics, plant
            info.update(self.variant.as_dict())
        if self.coil_action:
            self._drawn[:] = core.disturbance_record[0]
        res = core.physics.reset([noise_seed])
        self._needs_reset = False
        return self._out(core.observe(res)[0]), info

    def step(self, action):
        if not self.coil_action:
            return super().step(action)
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ended)")
        core = self.core
        a = core.check_action(action)
        if a.shape != (6,):  # check_action's one-env fast path takes any (3,) array
            raise ValueError(
                f"action must have shape (6,) (pz_1..3, vc_1..3 in [-1, 1]), got {a.shape}"
            )
        k = min(int(core.steps[0]), core.max_steps - 1)
        lim = core.coil_limit
        drawn = self._drawn[k]
        wanted = drawn + a[3:] * lim
        current = np.clip(wanted, -lim, lim)
        # The base step replays the record at step k: put this step's coil current there.
        core.disturbance_record[0, k] = current
        obs, reward, term, trunc, info = super().step(a[:3])
        if core.ctrl_cost_weight:
            extra = -core.ctrl_cost_weight * float(a[3:] @ a[3:])
            info["reward_ctrl"] = info["reward_ctrl"] + extra
            reward += extra
        info["disturbance"] = drawn.copy()
        info["coil_current"] = current
        info["coil_saturation"] = np.abs(wanted) > lim
        info["saturation"] = np.abs(a) >= 1.0
        return obs, reward, term, trunc, info
