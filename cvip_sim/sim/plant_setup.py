"""What every way of driving the plant shares: the compiled model, its chain, its equilibrium.

:class:`PlantSetup` checks a compiled model against the rig (actuator order, physics
timestep against the converter period, input ranges), finds its sensor columns, loads its
static equilibrium and turns the stack tendons into an affine force map. :class:`Plant`
(:mod:`cvip_sim.sim.plant`) adds the open-loop record and the one-copy stepping;
:class:`~cvip_sim.sim.batch.PlantBatch` steps ``n`` copies of a set-up. Both read the
same attributes, so they give the same numbers for the same inputs and seed.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import mujoco.rollout
import numpy as np

from cvip_sim.sim.errors import PlantDivergedError
from cvip_sim.sim.signal_chain import ChannelSpec, SignalChainConfig
from ident.rigid_body import DOF_NAMES, DOF_UNITS

__all__ = [
    "INPUT_NAMES",
    "INPUT_UNITS",
    "TRUTH_COMPONENTS",
    "TRUTH_UNITS",
    "PlantSetup",
    "accelerometer_names",
    "sensor_channels",
    "stack_force_map",
]

#: Plant inputs, in this order (the model's actuator order).
INPUT_NAMES: tuple[str, ...] = ("vc_1", "vc_2", "vc_3", "pz_1", "pz_2", "pz_3")
INPUT_UNITS: tuple[str, ...] = ("A", "A", "A", "V", "V", "V")
#: Ground-truth 6-DOF acceleration components (thesis Eq. 2-102 order).
TRUTH_COMPONENTS: tuple[str, ...] = DOF_NAMES
TRUTH_UNITS: tuple[str, ...] = DOF_UNITS
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_AXES = ("x", "y", "z")


def _model_api():
    # Imported late: the model module is the model engineer's and imports the MJCF.
    from cvip_sim.sim import model as model_module

    return model_module


def accelerometer_names(position: int) -> tuple[str, str, str]:
    """Channel names of the triad at mount ``position``: ``acc_<j>_x, _y, _z``."""
    return tuple(f"acc_{position}_{a}" for a in _AXES)  # type: ignore[return-value]


def sensor_channels(
    params, config: SignalChainConfig, positions: Sequence[int]
) -> list[ChannelSpec]:
    """Channel specs of the three piezo sensors and the triads at ``positions``.

    Parameters
    ----------
    params : PlatformParams
        Sensor, charge-amplifier and accelerometer parameters.
    config : SignalChainConfig
        ADC resolution and range.
    positions : sequence of int
        Mount numbers whose triads are acquired (1 for the reference, then the roving one).

    Returns
    -------
    list of ChannelSpec
        ``piezo_1..3`` (V) then ``acc_<j>_x/y/z`` (m/s^2) per position.

    Notes
    -----
    Piezo sensor: charge ``q = d F`` (``d`` = ``piezo_sensor.charge_constant``), charge
    amplifier output ``-q / C_f`` with the high-pass corner of ``charge_amplifier``; range
    the smaller of the amplifier swing and the ADC range; step the ADC step.
    Accelerometer: read in m/s^2 (the thesis converts to m/s^2, 2-2-9), range the smaller of
    the sensor's ``range_g`` and the ADC range divided by the sensitivity; step the ADC step
    divided by the sensitivity; noise density of the sensor.
    """
    amp = params.charge_amplifier
    acc = params.accelerometer
    piezo_gain = -params.piezo_sensor.charge_constant / amp.feedback_capacitance
    piezo = [
        ChannelSpec(
            name=f"piezo_{i}",
            unit="V",
            gain=piezo_gain,
            highpass=amp.highpass_hz,
            noise_density=amp.noise_density,
            full_scale=min(amp.output_range, config.adc_volts),
            lsb=config.adc_lsb_volts,
        )
        for i in (1, 2, 3)
    ]
    triads = [
        ChannelSpec(
            name=name,
            unit="m/s^2",
            gain=1.0,
            noise_density=acc.noise_density,
            full_scale=min(acc.range, config.adc_volts / acc.sensitivity),
            lsb=config.adc_lsb_volts / acc.sensitivity,
        )
        for j in positions
        for name in accelerometer_names(j)
    ]
    return piezo + triads


def stack_force_map(
    model: mujoco.MjModel, sensordata: np.ndarray, ctrl: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Affine form of :func:`cvip_sim.sim.model.stack_forces` around ``(sensordata, ctrl)``.

    Returns ``(f0, J_s, J_c)`` with ``F(s, c) = f0 + J_s (s - s0) + J_c (c - c0)``, the
    Jacobians by central differences (exact for the affine spring-damper-actuator force
    of the model), and checks the form at a random point inside the actuator ranges.

    Raises
    ------
    ValueError
        ``stack_forces`` is not affine (the form misses by more than 1e-9 of the force).
    """
    from cvip_sim.sim.model import stack_forces

    s0 = np.asarray(sensordata, dtype=float)
    c0 = np.asarray(ctrl, dtype=float)
    f0 = np.asarray(stack_forces(model, s0[None], c0[None]), dtype=float)[0]

    def jac(base: np.ndarray, first: bool) -> np.ndarray:
        steps = 1e-3 * np.maximum(1.0, np.abs(base))
        idx = np.arange(base.size)
        pert = np.repeat(base[None], 2 * base.size, axis=0)
        pert[2 * idx, idx] += steps
        pert[2 * idx + 1, idx] -= steps
        s_arg = pert if first else np.repeat(s0[None], pert.shape[0], axis=0)
        c_arg = np.repeat(c0[None], pert.shape[0], axis=0) if first else pert
        f = np.asarray(stack_forces(model, s_arg, c_arg), dtype=float)
        return ((f[0::2] - f[1::2]) / (2 * steps[:, None])).T

    j_s, j_c = jac(s0, True), jac(c0, False)
    rng = np.random.default_rng(0)
    s1 = s0 + 1e-3 * rng.standard_normal(s0.shape) * np.maximum(1.0, np.abs(s0))
    lo = np.where(model.actuator_ctrllimited, model.actuator_ctrlrange[:, 0], -1.0)
    hi = np.where(model.actuator_ctrllimited, model.actuator_ctrlrange[:, 1], 1.0)
    c1 = rng.uniform(lo, hi)
    exact = np.asarray(stack_forces(model, s1[None], c1[None]), dtype=float)[0]
    affine = f0 + j_s @ (s1 - s0) + j_c @ (c1 - c0)
    scale = max(float(np.max(np.abs(exact))), float(np.max(np.abs(f0))), 1.0)
    if np.max(np.abs(exact - affine)) > 1e-9 * scale:
        raise ValueError(
            "cvip_sim.sim.model.stack_forces is not affine in (sensordata, ctrl); the plant's "
            f"affine stack-force map misses by {np.max(np.abs(exact - affine)):.3g} N"
        )
    return f0, j_s, j_c


#: Values per physics step (copies x truth columns) up to which :func:`truth_moments`


class PlantSetup:
    """A compiled model behind the rig's signal chain, at its loaded equilibrium.

    The shared base of :class:`~cvip_sim.sim.plant.Plant`, which builds or wraps the
    model and drives it; a set-up is never made on its own. The attributes it sets
    (sensor columns, equilibrium state and readings, the stack-force map, input ranges)
    are what :class:`~cvip_sim.sim.batch.PlantBatch` copies.
    """

    def _setup(
        self,
        model: mujoco.MjModel,
        params,
        roving_position: int | None,
        chain: SignalChainConfig | None,
        max_excursion: float,
        chunk_steps: int,
        overlap_chunks: bool,
        equilibrium: mujoco.MjData | None = None,
    ) -> None:
        api = _model_api()
        chain = SignalChainConfig() if chain is None else chain
        if not isinstance(chain, SignalChainConfig):
            raise TypeError(f"chain must be a SignalChainConfig, got {type(chain).__name__}")
        if roving_position is not None and roving_position not in range(2, 15):
            raise ValueError(f"roving_position must be in 2..14 or None, got {roving_position!r}")
        if not max_excursion > 0:  # inf allowed: no runaway bound (NaN still caught)
            raise ValueError(f"max_excursion must be > 0, got {max_excursion!r}")
        if not (isinstance(chunk_steps, int) and chunk_steps >= 1):
            raise ValueError(f"chunk_steps must be an int >= 1, got {chunk_steps!r}")
        self.model = model
        self.params = params
        self.chain = chain
        self.roving_position = roving_position
        self.max_excursion = float(max_excursion)
        self.overlap_chunks = bool(overlap_chunks)
        names = tuple(model.actuator(i).name for i in range(model.nu))
        if names != INPUT_NAMES:
            raise ValueError(f"model actuators must be {INPUT_NAMES}, got {names}")
        converter_dt = 1.0 / chain.converter_rate
        steps = converter_dt / model.opt.timestep
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise ValueError(
                f"the physics timestep {model.opt.timestep} s must divide the converter "
                f"period {converter_dt} s"
            )
        self.substeps = round(steps)  # S
        self.decimation = chain.decimation  # R
        self.steps_per_sample = self.substeps * self.decimation
        self.chunk_samples = max(1, chunk_steps // self.steps_per_sample)

        # Actuator ranges: the model's ctrlrange where limited (MuJoCo would clamp there
        # silently, so the plant raises instead).
        lo = np.full(model.nu, -np.inf)
        hi = np.full(model.nu, np.inf)
        limited = model.actuator_ctrllimited.astype(bool)
        lo[limited] = model.actuator_ctrlrange[limited, 0]
        hi[limited] = model.actuator_ctrlrange[limited, 1]
        self.input_low, self.input_high = lo, hi

        slices = api.sensor_slices(model)
        self._slices = slices
        positions = [1] if roving_position is None else [1, roving_position]
        self._acc_index = np.concatenate(
            [np.arange(model.nsensordata)[slices[f"acc_{j}"]] for j in positions]
        )
        sl = np.arange(model.nsensordata)
        self._truth_index = {
            "cold_plate": np.concatenate(
                [sl[slices["cold_plate_angacc"]], sl[slices["cold_plate_linacc"]]]
            ),
            "poi": np.concatenate([sl[slices["poi_angacc"]], sl[slices["poi_linacc"]]]),
        }
        # The 14 triads' columns: read as the mean of the current and previous physics
        # step (the module's "Timestep"). The ground truth's: the triangular mean over two
        # control periods (the module's "Ground truth").
        self._acc_cols = np.sort(
            np.concatenate([sl[slices[key]] for key in slices if key.startswith("acc_")])
        )
        # The truth columns in sensordata order (a slice when contiguous: Plant.run then
        # reads them as a view), and where each truth component (cold plate, then POI)
        # sits among them.
        record = np.concatenate([self._truth_index["cold_plate"], self._truth_index["poi"]])
        self._truth_cols = np.sort(record)
        self._truth_order = np.searchsorted(self._truth_cols, record)
        lo = int(self._truth_cols[0])
        contiguous = np.array_equal(self._truth_cols, np.arange(lo, lo + record.size))
        self._truth_span = slice(lo, lo + record.size) if contiguous else self._truth_cols
        self.channels = tuple(sensor_channels(params, chain, positions))
        self.ref_names = tuple(c.name for c in self.channels[:6])
        self.ref_units = tuple(c.unit for c in self.channels[:6])
        self.rov_names = tuple(c.name for c in self.channels[6:])
        self.rov_units = tuple(c.unit for c in self.channels[6:])

        data = api.equilibrium_state(model) if equilibrium is None else equilibrium
        eq = mujoco.MjData(model)
        eq.qpos[:] = data.qpos
        eq.qvel[:] = data.qvel
        if model.na:
            eq.act[:] = data.act
        eq.ctrl[:] = 0.0
        eq.time = 0.0
        mujoco.mj_forward(model, eq)
        self._x0 = np.empty(mujoco.mj_stateSize(model, _STATE_SPEC))
        mujoco.mj_getState(model, eq, self._x0, _STATE_SPEC)
        self._qpos_eq = eq.qpos.copy()
        self._sensor_eq = eq.sensordata.copy()
        # The stack forces as an affine map of (sensordata, ctrl): stack_forces itself
        # looks its constants up by name on every call (0.7 ms), too slow per control
        # sample; the map is checked against it at set-up (see stack_force_map).
        f0, j_s, j_c = stack_force_map(model, self._sensor_eq, np.zeros(model.nu))
        self._force_offset = f0 - j_s @ self._sensor_eq
        self._force_js = np.ascontiguousarray(j_s.T)
        self._force_jc = np.ascontiguousarray(j_c.T)
        # Only a few sensordata columns (the stack tendons) enter the forces.
        self._force_cols = np.flatnonzero(np.any(j_s != 0.0, axis=0))
        self._force_js_used = np.ascontiguousarray(j_s[:, self._force_cols].T)
        self._used_cols = np.concatenate([self._force_cols, self._acc_index])
        self._physical_eq = self._physical(self._sensor_eq[None], np.zeros((1, model.nu)))[0]
        self._stepper = None  # PlantBatch of one copy, made by reset()
        self._data: mujoco.MjData | None = None  # its MjData
        # Finite stand-ins for open ranges: inf and NaN inputs fail the comparison.
        self._input_floor = np.nan_to_num(lo)
        self._input_ceiling = np.nan_to_num(hi)
        self._rollout_data = mujoco.MjData(model)  # scratch of mujoco.rollout
        self._rollout = mujoco.rollout.Rollout(nthread=0)
        self._closed: dict | None = None

    # ------------------------------------------------------------------ helpers
    @property
    def control_rate(self) -> float:
        """Samples per second of ``u`` and of the readings."""
        return self.chain.control_rate

    @property
    def equilibrium_qpos(self) -> np.ndarray:
        """``qpos`` of the loaded static equilibrium (a copy)."""
        return self._qpos_eq.copy()

    def _physical(self, sensordata: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """What the AD side senses: stack forces (N) then the triads (m/s^2)."""
        # One gather of the few columns used (the tendons, then the triads) into the
        # output block; the triad columns are the readings' physical values already.
        nf = self._force_cols.size
        sub = sensordata[:, self._used_cols]
        out = np.empty((sensordata.shape[0], 3 + self._acc_index.size))
        np.matmul(sub[:, :nf], self._force_js_used, out=out[:, :3])
        out[:, :3] += ctrl @ self._force_jc
        out[:, :3] += self._force_offset
        out[:, 3:] = sub[:, nf:]
        return out

    def _check_inputs(self, u: object, *, name: str = "u", first: int = 0) -> np.ndarray:
        """Validate an (N, 6) input block; ``first`` is the index of its first sample."""
        arr = np.asarray(u, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != self.model.nu or arr.shape[0] < 1:
            raise ValueError(
                f"{name} must have shape (N, {self.model.nu}) with N >= 1 "
                f"(columns {INPUT_NAMES}), got {arr.shape}"
            )
        bad = ~np.isfinite(arr)
        if bad.any():
            k, i = np.argwhere(bad)[0]
            raise ValueError(
                f"{name} contains NaN or inf (first at sample {k}, "
                f"t = {(first + k) / self.control_rate} s, input {INPUT_NAMES[i]})"
            )
        for lim, side, cmp in (
            (self.input_low, "below", np.less),
            (self.input_high, "above", np.greater),
        ):
            over = cmp(arr, lim[None, :])
            if over.any():
                k, i = np.argwhere(over)[0]
                raise ValueError(
                    f"{name}[{k}, {i}] = {arr[k, i]:g} {INPUT_UNITS[i]} is {side} the range "
                    f"[{self.input_low[i]:g}, {self.input_high[i]:g}] of actuator {INPUT_NAMES[i]}"
                    f" (t = {(first + k) / self.control_rate} s)"
                )
        return arr

    def _check_ctrl(self, ctrl: np.ndarray, t0: float) -> None:
        """Raise if the reconstructed command leaves an actuator's range."""
        over = (ctrl < self.input_low) | (ctrl > self.input_high)
        if over.any():
            n, i = np.argwhere(over)[0]
            raise PlantDivergedError(
                t0 + n / self.chain.converter_rate,
                f"ctrl[{INPUT_NAMES[i]}]",
                f"the reconstructed command {ctrl[n, i]:g} {INPUT_UNITS[i]} leaves the "
                f"actuator range [{self.input_low[i]:g}, {self.input_high[i]:g}] (the "
                "reconstruction filter overshoots steps, by 6 % with the FIR and 11 % with "
                "the Butterworth design: keep a margin)",
            )

    def _check_physics(
        self,
        qpos: np.ndarray,
        sensordata: np.ndarray,
        times: np.ndarray,
        sim_times: np.ndarray,
    ) -> None:
        """Raise on the earliest NaN, runaway motion or MuJoCo reset in a block.

        Row ``n`` of ``qpos`` and ``sensordata`` belongs to the expected time ``times[n]``;
        ``sim_times[n]`` is MuJoCo's own clock there. MuJoCo resets the state to ``qpos0``
        (and its clock to 0) when the accelerations blow up, so a clock that disagrees
        with the expected time is a divergence, not a result.
        """
        tol = 1e-6 * max(1.0, float(times[-1]))
        # Fast path: one reduction per check; the search below only runs on failure.
        finite = np.isfinite(qpos.sum()) and np.isfinite(sensordata.sum())
        clock = np.abs(sim_times - times).max() <= tol
        dev = max(
            float(np.max(qpos.max(axis=0) - self._qpos_eq)),
            float(np.max(self._qpos_eq - qpos.min(axis=0))),
        )
        if finite and clock and dev <= self.max_excursion:
            return
        problems = []
        for label, arr in (("qpos", qpos), ("sensordata", sensordata)):
            bad = ~np.isfinite(arr)
            if bad.any():
                n, i = np.argwhere(bad)[0]
                problems.append((n, f"{label}[{i}]", "NaN or inf"))
        reset = np.abs(sim_times - times) > tol
        if reset.any():
            n = int(np.argmax(reset))
            problems.append(
                (n, "qacc", "MuJoCo found NaN/inf or huge accelerations and reset the state")
            )
        excursion = np.abs(qpos - self._qpos_eq)
        with np.errstate(invalid="ignore"):
            runaway = excursion > self.max_excursion
        if runaway.any():
            n, i = np.argwhere(runaway)[0]
            problems.append(
                (
                    n,
                    f"qpos[{_qpos_name(self.model, i)}]",
                    f"|qpos - qpos_eq| = {excursion[n, i]:.3g} exceeds max_excursion = "
                    f"{self.max_excursion:g} (runaway amplitude)",
                )
            )
        n, quantity, detail = min(problems, key=lambda p: p[0])
        raise PlantDivergedError(float(times[n]), quantity, detail)

    # ------------------------------------------------------------------ open loop


def _qpos_name(model: mujoco.MjModel, index: int) -> str:
    """The joint that owns ``qpos[index]``, for error messages."""
    adr = model.jnt_qposadr
    j = int(np.searchsorted(adr, index, side="right") - 1)
    name = model.joint(j).name or f"joint{j}"
    offset = index - adr[j]
    return name if model.jnt_type[j] in (2, 3) else f"{name}[{offset}]"
