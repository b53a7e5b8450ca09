"""``cvip/Isolation-v0``: active vibration isolation of the CVIP 2 on its shaker table.

The class docstring of :class:`IsolationEnv` is the env's manual (Gymnasium's layout);
the single env's ``step`` is written out for speed. :class:`IsolationCore` (what the
single and the vectorised env share) lives in :mod:`envs.core`.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import control
import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from cvip_sim.sim.plant import Plant
from envs import task_kernels
from envs.core import _COILS, _PIEZO, IsolationCore
from envs.disturbances import Disturbance
from envs.edges import (
    CoreObservations,
    check_reset_options,
    dict_space,
    generator_from_state,
    picklable_spec,
    plant_record,
    rebuild_plant,
    ss_rebuild,
    ss_record,
)

__all__ = ["IsolationCore", "IsolationEnv"]


class IsolationEnv(CoreObservations, gym.Env):
    """Active isolation of the CVIP 2 payload from shaker-table vibration (``cvip/Isolation-v0``).

    ## Description
    The CVIP 2 (thesis P.J. Prins, TU Delft 2017) stands on a pedestal on a shaker table.
    A passive layer carries a ring, three piezo stacks (actuator and force-sensor element in
    series) carry the payload. Three voice coils under the table replay a disturbance; the
    agent drives the three piezo actuators from the three piezo sensor readings (the only
    feedback the real platform has) to keep the payload quiet at the point of interest
    (POI). Physics: MuJoCo at 10 kHz (:class:`cvip_sim.sim.plant.Plant`, implicitfast) behind
    the rig's signal chain (reconstruction and anti-alias Butterworth and analogue filters,
    10 kHz converters, charge amplifiers, noise, 16-bit ADC); the agent acts at 1 kHz,
    with the rig's delay of about two samples between command and reading.

    ## Action Space
    ``Box(-1, 1, (3,), float32)``: the piezo voltages ``pz_1..3`` divided by
    ``voltage_scale`` (38.3 V by default: the 50 V range divided by the peak gain 1.304 of
    the reconstruction filters, so that no action sequence overdrives the DA converter;
    41.1 V behind the FIR chain, peak gain 1.217).

    | Num | Action | Min | Max | Unit |
    |-----|--------|-----|-----|------|
    | 0-2 | piezo actuator ``pz_1..3`` voltage / ``voltage_scale`` | -1 | 1 | - |

    NaN or inf raise ``ValueError``; so do values outside [-1, 1] unless
    ``clip_actions=True``, which clips them.

    ## Observation Space
    ``Box(low, high, (n,), float32)``, the readings ``y_{k+1}`` of the signal chain; the
    bounds are the ADC range times the anti-alias filter's peak gain (piezo 13.1 V, triad
    64 m/s^2; FIR chain 12.5 V, 61 m/s^2), ``plant.max_excursion`` for ``qpos`` and none
    for ``qvel``:

    | observation | n | content |
    |-------------|---|---------|
    | ``"piezo"`` (default) | 3 | ``piezo_1..3``, V (charge amplifier: no DC) |
    | ``"piezo_triad"`` | 6 | the above, table triad ``acc_1_x/y/z``, m/s^2 (+9.81 on z) |
    | ``"full"`` | 36 | the above 6, ``qpos - qpos_eq`` (15, m, rad), ``qvel`` (15) |

    ``env.unwrapped.observation_names`` names every entry (``piezo_1``, ``acc_1_z``,
    ``qpos_ring_z``, ``qvel_payload_rx``, ...). ``dict_observation=True`` gives the
    observation as a ``Dict`` of named groups in the dm_control manner: ``piezo`` (3),
    ``triad`` (3), ``qpos`` (15), ``qvel`` (15), as far as ``observation`` includes them.
    Spaces are float32 (``dtype=np.float64`` keeps the physics' own bits); the physics,
    the signal chain and the reward are float64 throughout, and actions of either dtype are
    taken.

    ## Rewards
    ``reward = reward_poi + reward_ctrl`` per step:

    | term | value |
    |------|-------|
    | ``reward_poi`` | ``-||J a_poi||^2 / reward_scale`` |
    | ``reward_ctrl`` | ``-ctrl_cost_weight * ||action||^2`` (0 by default) |

    ``a_poi`` is the true 6-DOF POI acceleration minus its static value, ``J`` the
    weighting (default :func:`envs.task.poi_weighting`: the designs' and the runner's
    band weighting, 10-40 Hz emphasis, on all six components).

    ``reward_scale`` defaults to the mean weighted power of the uncontrolled platform under
    the same disturbance (:func:`envs.task.calibrate_reward_scale`: for the default noise
    the exact stationary value of the linearised plant, 0.1 s at construction; for a
    custom disturbance a 10 s open-loop run), so doing nothing scores about -1 per step
    (less in magnitude over the first 0.3 s, while the platform starts from rest). ``info`` holds
    ``reward_poi``, ``reward_ctrl``, ``poi_power`` ((m/s^2)^2), ``poi_acc`` and ``table_acc``
    (true 6-DOF ``[alpha, a]`` of the POI and of the cold plate on the table, static value
    removed), ``piezo_voltage`` (V), ``piezo_stroke`` (stack length change, m),
    ``saturation`` (per piezo, ``|action| >= 1``), ``ctrl_peak`` (largest DA value per
    actuator in the period), ``disturbance`` (coil currents, A), ``stroke_violation``,
    ``diverged`` and ``time``.

    ## Starting State
    The loaded static equilibrium under gravity, at rest, with all filters in steady state.
    The randomness of an episode is the disturbance record and the sensor noise, both drawn
    from the episode seed: ``reset(seed=k)`` reproduces an episode bit for bit.

    ``reset(options=...)`` fixes parts of that draw (both seeds are drawn from the episode
    seed all the same, so the following episodes do not change):

    | option | value | effect |
    |--------|-------|--------|
    | ``"disturbance_seed"`` | int >= 0 | seed of the disturbance record |
    | ``"noise_seed"`` | int >= 0 | seed of the sensor noise |
    | ``"disturbance"`` | array ``(steps, 3)`` | coil currents (A) replayed this episode |

    Any other key raises ``ValueError`` naming it and the known keys
    (:data:`envs.edges.RESET_OPTIONS`); options hold for the reset they are passed to.

    ``pickle`` and ``copy.deepcopy`` work (process-based vector envs pickle their envs):
    the MuJoCo objects are rebuilt from the construction arguments and the plant's model
    and parameters, and the copy starts its current episode again, in exactly the state
    the original's reset of that episode gave (same generator state and options); a copy
    of an env that was not reset, or whose episode ended, must be reset. Mid-episode state
    is not carried over: it lives in MuJoCo data and in the signal chain's filter
    closures of :mod:`cvip_sim.sim`, which neither pickle nor expose their state.

    ## Episode End
    | end | when |
    |-----|------|
    | truncation | after ``duration`` seconds (10 s = 10 000 steps by default) |
    | termination | ``|stroke| > (1 + stroke_margin) * free stroke`` on any stack |
    | termination | the simulation diverges (NaN, ``|qpos - qpos_eq| > max_excursion``) |

    The free stroke is 3.25 um (50 V), so the default limit is 4.9 um;
    ``info["stroke_violation"]`` and ``info["diverged"]`` say which ended the episode.

    The voltage limit cannot be reached (see Action Space), so it never terminates.

    ## Arguments
    | argument | default | meaning |
    |----------|---------|---------|
    | ``observation`` | ``"piezo"`` | see Observation Space |
    | ``disturbance`` | ``None`` | coil currents per episode, see below |
    | ``weighting`` | ``None`` | ``J``: discrete ``control.StateSpace`` on POI inputs |
    | ``duration`` | ``10.0`` | episode length, s |
    | ``reward_scale`` | ``None`` | power that scores -1; None: calibrated |
    | ``ctrl_cost_weight`` | ``0.0`` | weight of ``reward_ctrl`` |
    | ``stroke_margin`` | ``0.5`` | see Episode End; > -1 |
    | ``clip_actions`` | ``False`` | clip actions outside [-1, 1] instead of raising |
    | ``plant`` | ``None`` | a :class:`cvip_sim.sim.plant.Plant`; None: ``Plant()`` |
    | ``noise_model`` | ``None`` | saved cold-plate noise model (path or ``NoiseModel``) |
    | ``dtype`` | ``np.float32`` | dtype of the action and observation spaces |
    | ``dict_observation`` | ``False`` | observations as a ``Dict`` of named groups |
    | ``render_mode`` | ``None`` | ``"rgb_array"``: ``mujoco.Renderer``, magnified |
    | ``magnification`` | ``1e4`` | displacement gain of the image (1 um -> 1 cm) |
    | ``width``, ``height`` | 480, 480 | image size |

    ``disturbance`` is ``callable(rng, n, rate) -> (n, 3)`` currents (A) of ``vc_1..3``,
    drawn once per episode; None is :class:`envs.disturbances.VoiceCoilNoise` (0.2 A rms,
    5-60 Hz, 4th order; 5-200 Hz, 2nd order before issue 17's table damping). The
    cold-plate replication of thesis 3-1 is
    :class:`envs.disturbances.ShakerFeedforward`: white noise (with the pulse-tube envelope)
    through a feedforward ``C_vc`` you synthesise (``disturbance=ShakerFeedforward(C_vc,
    limit=...)``); the reward scale is then again the exact stationary value.
    ``noise_model`` does that synthesis for you, as ``cvip-sim closed-loop --noise-model
    FILE`` does: a file written by :func:`ident.noise_model.save_noise_model` (or the
    ``NoiseModel`` itself) at the control rate gives ``disturbance =
    ShakerFeedforward.from_noise_model(plant, noise_model, limit=...)`` (``C_vc`` of Eq.
    3-2 on the linearised plant, the model's own envelope; a few seconds at construction).
    A missing or corrupt file, another sample rate, or passing ``disturbance`` too raise.

    ## Version History
    * v0: initial version (voice-coil noise or shaker-feedforward disturbance,
      band-emphasis ``J``). Since then, without changing the task: float32 spaces, the
      episode length in the registration (``max_episode_steps=10000``), ``render_fps`` =
      1 / dt = 1000 (one frame per step, so a recorded video plays at real time), named
      and ``Dict`` observations, reset options, pickling.
    """

    # One frame per control step: at 1 / dt a recorded video plays at real time.
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 1000}

    def __init__(
        self,
        *,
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
        render_mode: str | None = None,
        magnification: float = 1e4,
        width: int = 480,
        height: int = 480,
    ) -> None:
        dtype = np.dtype(dtype).type
        if dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype must be np.float32 or np.float64, got {dtype!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if not (math.isfinite(magnification) and magnification > 0):
            raise ValueError(f"magnification must be > 0, got {magnification!r}")
        self.core = IsolationCore(
            1,
            plant=plant,
            observation=observation,
            disturbance=disturbance,
            weighting=weighting,
            duration=duration,
            reward_scale=reward_scale,
            ctrl_cost_weight=ctrl_cost_weight,
            stroke_margin=stroke_margin,
            clip_actions=clip_actions,
            noise_model=noise_model,
        )
        core = self.core
        self.plant = core.plant
        # What rebuilds this env on unpickle: the resolved arguments (the calibrated reward
        # scale and the synthesised disturbance, so neither is computed again).
        self._init_kwargs = {
            "observation": observation,
            "disturbance": core.disturbance,
            "weighting": core.weighting,
            "duration": duration,
            "reward_scale": core.reward_scale,
            "ctrl_cost_weight": ctrl_cost_weight,
            "stroke_margin": stroke_margin,
            "clip_actions": clip_actions,
            "dtype": dtype,
            "dict_observation": bool(dict_observation),
            "render_mode": render_mode,
            "magnification": magnification,
            "width": width,
            "height": height,
        }
        self.dtype = dtype
        self.dict_observation = bool(dict_observation)
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / core.dt)}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=dtype)
        # Bounds cast here (rounding is monotonic: a reading inside the float64 bound stays
        # inside the float32 one), so Box does not warn about lowered precision.
        box = spaces.Box(core.obs_low.astype(dtype), core.obs_high.astype(dtype), dtype=dtype)
        self.flat_observation_space = box
        self.observation_space = dict_space(core.groups, box) if dict_observation else box
        self.render_mode = render_mode
        self.magnification = float(magnification)
        self.width, self.height = int(width), int(height)
        self._renderer: mujoco.Renderer | None = None
        self._render_data: mujoco.MjData | None = None
        self._needs_reset = True
        self._episode_start: tuple[dict, dict] | None = None

    def __getstate__(self) -> dict[str, Any]:
        # MuJoCo's Rollout and the signal chain's filter closures do not pickle: keep what
        # rebuilds them, and where the current episode started.
        return {
            "kwargs": {**self._init_kwargs, "weighting": ss_record(self.core.weighting)},
            "plant": plant_record(self.plant),
            "episode_start": None if self._needs_reset else self._episode_start,
            "np_random": self._np_random.bit_generator.state if self._np_random else None,
            "np_random_seed": self._np_random_seed,
            "spec": picklable_spec(self.spec),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        kwargs = {**state["kwargs"], "weighting": ss_rebuild(state["kwargs"]["weighting"])}
        self.__init__(plant=rebuild_plant(state["plant"]), **kwargs)
        start = state["episode_start"]
        if start is not None:
            # Replay the current episode's reset: the copy starts where that episode began.
            rng_state, options = start
            self._np_random = generator_from_state(rng_state)
            self._start_episode(options)
        if state["np_random"] is not None:
            self._np_random = generator_from_state(state["np_random"])
            self._np_random_seed = state["np_random_seed"]
        self.spec = state["spec"]

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self.core.dt

    @property
    def reward_scale(self) -> float:
        return self.core.reward_scale

    @property
    def disturbance_record(self) -> np.ndarray:
        """This episode's coil currents ``(steps, 3)``, A (read-only view)."""
        view = self.core.disturbance_record[0]
        view = view.view()
        view.setflags(write=False)
        return view

    @property
    def noise_seed(self) -> int:
        """This episode's sensor-noise seed (``Plant.run(u, seed=noise_seed)`` matches)."""
        return int(self.core.noise_seed[0])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = check_reset_options(options)
        return self._start_episode(options)

    def _start_episode(self, options: dict[str, Any]):
        self._episode_start = (self.np_random.bit_generator.state, options)
        noise_seed = self.core.new_episode(0, self.np_random, options)
        res = self.core.physics.reset([noise_seed])
        self._needs_reset = False
        return self._out(self.core.observe(res)[0]), {"time": 0.0}

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ended)")
        # IsolationCore.plant_inputs / evaluate / observe for the one copy, written out:
        # the same operations on the same operands (the batched env gives these bits,
        # tests/test_envs_vector.py), without the batch axis's gathers and dict pass.
        core = self.core
        ph = core.physics
        a = core.check_action(action)
        k = int(core.steps[0])
        if core._task_kernel and core.j_filter._compiled:
            # Plant inputs, then the task's arithmetic after the physics, each one compiled
            # call (envs.task_kernels): the same bits as the numpy form below.
            a2 = a.reshape(1, 3)
            task_kernels.fill_inputs(
                core._u, core.disturbance_record, core.steps, core.max_steps, a2,
                core.voltage_scale,
            )  # fmt: skip
            res = ph.step_arrays(core._u)
            vec, sat, scal, flags = core.task_arrays(a2, res)
            k += 1
            row = vec[0]
            over_stroke, diverged = flags[0, 0], flags[3, 0]
            reward = float(scal[0, 0])
            info = {
                "reward_poi": scal[1, 0],
                "reward_ctrl": scal[2, 0],
                "poi_power": scal[3, 0],
                "poi_acc": row[0:6],
                "table_acc": row[6:12],
                "piezo_voltage": row[12:15],
                "piezo_stroke": row[18:21],
                "saturation": sat[0],
                "ctrl_peak": row[21:27],
                "disturbance": row[15:18],
                "stroke_violation": over_stroke,
                "diverged": diverged,
                "time": k * core.dt,
            }
        else:
            u = core._u
            u[0, _COILS] = core.disturbance_record[0, min(k, core.max_steps - 1)]
            np.multiply(a, core.voltage_scale, out=u[0, _PIEZO])
            res = ph.step_arrays(u)
            k += 1
            info = self._evaluate_numpy(a, res, k)
            over_stroke, diverged = info["stroke_violation"], info["diverged"]
            reward = float(info["reward_poi"] + info["reward_ctrl"])
        y = res[0]
        term = bool(over_stroke or diverged)
        trunc = k >= core.max_steps
        obs = core.observe_y(y)[0] if core.observation == "full" else y[0, : core.obs_size]
        if term or trunc:
            self._needs_reset = True
        if term:
            # A diverged state is not worth observing: keep the observation in its space.
            obs = np.clip(np.nan_to_num(obs, nan=0.0), core.obs_low, core.obs_high)
        return self._out(obs), reward, term, trunc, info

    def _evaluate_numpy(self, a: np.ndarray, res: tuple, k: int) -> dict[str, Any]:
        """The step's info in numpy (no numba): IsolationCore.evaluate for the one copy,
        written out without the batch axis (the same bits)."""
        core = self.core
        ph, u = core.physics, core._u
        _, poi_acc, cold_acc, stroke, peak, diverged = res
        core.steps[0] = k
        poi = poi_acc - ph.poi_eq
        e = core.j_filter(poi)
        power = np.einsum("ij,ij->i", e, e)[0]
        reward_poi = power * core._neg_inv_scale
        if core.ctrl_cost_weight:
            a2 = a.reshape(1, 3)
            reward_ctrl = -core.ctrl_cost_weight * np.einsum("ij,ij->i", a2, a2)[0]
        else:
            reward_ctrl = np.float64(0.0)
        # |s|max > limit is (max > limit or min < -limit), NaN included (both False).
        over_stroke = np.abs(stroke[0]).max() > core.stroke_limit
        return {
            "reward_poi": reward_poi,
            "reward_ctrl": reward_ctrl,
            "poi_power": power,
            "poi_acc": poi[0],
            "table_acc": cold_acc[0] - ph.cold_plate_eq,
            "piezo_voltage": u[0, _PIEZO].copy(),
            "piezo_stroke": stroke[0].copy(),  # step_arrays' arrays may be buffers
            "saturation": np.abs(a) >= 1.0,
            "ctrl_peak": peak[0].copy(),
            "disturbance": u[0, _COILS].copy(),
            "stroke_violation": over_stroke,
            "diverged": diverged[0],
            "time": k * core.dt,
        }

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        model = self.plant.model
        if self._renderer is None:
            self._renderer = mujoco.Renderer(model, height=self.height, width=self.width)
            self._render_data = mujoco.MjData(model)
            self._camera = mujoco.MjvCamera()
            self._camera.lookat[:] = model.stat.center
            self._camera.distance = 1.4 * model.stat.extent
            self._camera.azimuth = 135.0
            self._camera.elevation = -20.0
        ph = self.core.physics
        d = self._render_data
        # Magnify the motion about the equilibrium so micrometres become visible.
        d.qpos[:] = ph.qpos_eq + self.magnification * (ph.qpos[0] - ph.qpos_eq)
        mujoco.mj_kinematics(model, d)
        self._renderer.update_scene(d, camera=self._camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
