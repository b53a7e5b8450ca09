"""The plant: MuJoCo physics behind the rig's signal chain, sampled at the control rate.

:class:`Plant` holds one compiled model (platform on the shaker table, optionally with
the roving sensor's mass at one position), its loaded static equilibrium, and the signal
chain of :mod:`cvip_sim.signal_chain`. It offers two ways to drive it that give the same
numbers for the same inputs and seed:

- :meth:`Plant.run`: a whole open-loop record, ``u`` of shape ``(N, 6)`` at 1 kHz, through
  ``mujoco.rollout`` in chunks of about 60 000 physics steps, with every filter applied to
  whole arrays (their state carried from chunk to chunk). No Python loop over physics steps.
- :meth:`Plant.reset` / :meth:`Plant.step`: closed loop, one control sample per call:
  the one-copy case of :class:`cvip_sim.batch.PlantBatch` (``mj_forward`` and the
  integrator per physics step, the chain in a few numpy calls), with :meth:`run`'s checks.
  :meth:`Plant.batch` steps ``n`` copies together (what the Gymnasium envs use).

Timing (thesis 2-2-9, footnote 5). Control sample ``k`` lasts ``[t_k, t_{k+1})``,
``t_k = k T``. Converter sample ``n`` (``R = 10`` per control sample) lasts
``[n T_c, (n + 1) T_c)`` and ``S = T_c / dt`` physics steps. The reconstruction stage turns
``u_k`` into converter samples ``w[kR .. kR + R - 1]``; the DA converter writes ``w[n]``
one converter clock later, so physics steps ``nS .. nS + S - 1`` run with ctrl
``w[n - 1]``. The AD converter samples at ``t_n = n T_c`` the sensors of the state there,
under the ctrl then applied (``w[n - 1]``). The reading ``y_k`` is the anti-alias output
at converter sample ``kR``: it depends on ``u_0 .. u_{k-1}`` only (strictly proper), sees
``u_{k-1}`` only through the filters' skirts (a few percent) and responds from ``u_{k-2}``
on: the chain adds 1.99 samples of delay to the zero-order-hold sampled physics with the
default Butterworth and analogue filters, 1.95 with :meth:`SignalChainConfig.fir`, the
"2-sample delay" of the thesis (:meth:`SignalChainConfig.delay_samples`).

Timestep. The collocated piezo sensors read a small residue of the blocked force, so the
semi-implicit step's half-step lead of the stack extension under a held voltage used to
make the piezo -> piezo-sensor response differ by 170 % RMS between dt = 1e-4 s and
2.5e-5 s; the hold term of :func:`cvip_sim.model.stack_forces` (on by default) brings that
to 2.5-3 %. The acceleration sensors had the same half-step lead: ``sensordata`` of
physics step ``n`` (the state before it, under its ctrl), ``s_n``, holds, with
semi-implicit Euler, the step's average acceleration over ``[t_n, t_n + dt]``, the
converter's force step ``dF / m`` included. The plant therefore reads the 14 triads as
``(s_n + s_{n-1}) / 2``, the mean of the two steps either side of ``t_n`` (``s_{-1}``: the
equilibrium's reading), in :meth:`Plant.run`, :class:`cvip_sim.batch.PlantBatch` and
:func:`cvip_sim.linearize.linearize` alike; the stack forces are not averaged (their hold
term does that job). Voice coils -> acc_1 then differ by 0.9-2.0 % between dt = 1e-4 s and
2.5e-5 s (7-11 % read at ``s_n``), what is left being mostly the frequency warp at the
lightly damped table modes (tests/test_plant_timestep.py). ``run(u)`` returns
``y_0 .. y_{N-1}``; ``reset()`` returns ``y_0`` and ``step(u_k)`` returns ``y_{k+1}``.

Outputs (CONTRACT_MODEL.md): ``y_ref = [piezo_1, piezo_2, piezo_3, acc_1_x, acc_1_y,
acc_1_z]`` (the reference pool, l0 = 6, thesis Table 2-1 order) and ``y_rov =
[acc_j_x, acc_j_y, acc_j_z]`` of the roving position ``j``. The accelerometers read proper
acceleration in their mount frames, gravity included (a DC-coupled MEMS-like triad, as the
project issue asks; the Kistler 8688A5 of the rig is an IEPE, AC-coupled device with a
sub-Hz lower corner, which this plant does not model). Piezo sensors read the stack force
through the charge amplifier (static preload blocked). Ground truth, without any chain:
the 6-DOF acceleration ``[alpha_x, alpha_y, alpha_z, a_x, a_y, a_z]`` (thesis Eq. 2-102
order) of the cold plate (pedestal bottom) and of the POI in world axes (the linear part
is proper acceleration, reading +9.81 m/s^2 on z at rest, see :mod:`cvip_sim.model`), and
``qpos``, ``qvel`` at ``t_k``.

Ground truth. With ``L = R S`` physics steps per control period and ``vbar_k`` the mean
velocity over the period ending at ``t_k`` (of the states after its ``L`` steps), the
truth at ``t_k`` is

    ``a_k = (vbar_k - vbar_{k-1}) / T = sum_j w_j s_{(k-2) L + j} / L^2``,
    ``w_j = j`` for ``j = 0 .. L - 1`` (the period ending at ``t_{k-1}``),
    ``w_{L+i} = L - i`` for ``i = 0 .. L - 1`` (the period ending at ``t_k``),

a triangular mean of the ``2L - 1`` step readings of the two periods before ``t_k``:
each ``s_n`` is the acceleration over ``[t_n, t_n + dt]`` and the velocity after step
``n`` is ``v_{n+1} = v_n + dt s_n``, so those rows, with those weights, make the sum the
difference of the mean velocities. At ``t_0`` the truth is the equilibrium's reading, and
the steps before ``t_0`` count as at rest (``a_1`` weighs the rest reading in). The
sensors' ``s_n`` keeps the full rigid-body acceleration (gravity, world axes) and is what
the triads read; the price is implicitfast's detail: the sensors give the explicit
``M^-1 f``, the velocity advances with ``(M - dt D)^-1 f``, and under a slow coil sine the
truth reads 1.0 % above ``-w^2 x`` at dt = 1e-4 s (0.25 % at 2.5e-5 s), as the triads do.
In frequency the weights are ``sinc^2(f T)`` with a delay of one period: 0.97 at 100 Hz,
0.57 at 400 Hz, and :func:`cvip_sim.linearize.linearize` includes exactly that.

Why two periods. The stiff table (modes 228-400 Hz) rings at every step of the
converter's staircase, in step with it: the velocity sampled at ``t_k`` carries a ripple
proportional to the drive's slope, which aliases to the drive frequency. The point sample
(formerly at the hold's mid-point) read 1.6e-3 m/s^2 for the cold plate's a_z under a
0.2 A common-mode 2 Hz coil sine, at dt = 1e-4 s and 2.5e-5 s alike; the plain period
mean ``(v(t_k) - v(t_{k-1})) / T``, whose single zero at 1 kHz leaves the drive's
sidebands at 1 kHz +- 2 Hz attenuated only by 2e-3, read 2.20e-5 (-17 %; z
transmissibility 1.20 at 0.5 Hz); ``-w^2 x`` of the table is 2.65e-5, the triangular
mean's double zero gives 2.68e-5 and a transmissibility of 0.99-1.006 at 0.5-2 Hz
(tests/test_plant_truth.py). Against the 2 Hz, 20 Hz lines of the 10 kHz step readings,
the triangular mean reads 0.998-0.999 (delay removed) for coil and piezo drives, where
the point sample read 3.0 (piezo -> POI) to 9.9 (piezo -> cold plate) times the line. What
is left: the sidebands at ``n`` kHz +- ``f`` are attenuated by ``sinc^2(n +- f T)``, about
``(f T / n)^2``, so a line far below the staircase's ripple still reads off: at the
piezo -> POI anti-resonance near 50 Hz (5.4e-5 m/s^2 per V, 30 times less than at 20 Hz)
the truth reads 0.54 of the line (the point sample 227 times it).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import mujoco.rollout
import numpy as np

from cvip_sim.errors import PlantDivergedError
from cvip_sim.signal_chain import (
    AcquisitionStage,
    ChannelSpec,
    ReconstructionStage,
    SignalChainConfig,
)

if TYPE_CHECKING:
    from cvip_sim.batch import PlantBatch

__all__ = [
    "INPUT_NAMES",
    "INPUT_UNITS",
    "Plant",
    "PlantRecord",
    "PlantSample",
    "sensor_channels",
    "stack_force_map",
]

#: Plant inputs, in this order (the model's actuator order).
INPUT_NAMES: tuple[str, ...] = ("vc_1", "vc_2", "vc_3", "pz_1", "pz_2", "pz_3")
INPUT_UNITS: tuple[str, ...] = ("A", "A", "A", "V", "V", "V")
#: Ground-truth 6-DOF acceleration components (thesis Eq. 2-102 order).
TRUTH_COMPONENTS: tuple[str, ...] = ("alpha_x", "alpha_y", "alpha_z", "a_x", "a_y", "a_z")
TRUTH_UNITS: tuple[str, ...] = ("rad/s^2",) * 3 + ("m/s^2",) * 3
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_AXES = ("x", "y", "z")


def _model_api():
    # Imported late: the model module is the model engineer's and imports the MJCF.
    from cvip_sim import model as model_module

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
    """Affine form of :func:`cvip_sim.model.stack_forces` around ``(sensordata, ctrl)``.

    Returns ``(f0, J_s, J_c)`` with ``F(s, c) = f0 + J_s (s - s0) + J_c (c - c0)``, the
    Jacobians by central differences (exact for the affine spring-damper-actuator force
    of the model), and checks the form at a random point inside the actuator ranges.

    Raises
    ------
    ValueError
        ``stack_forces`` is not affine (the form misses by more than 1e-9 of the force).
    """
    from cvip_sim.model import stack_forces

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
            "cvip_sim.model.stack_forces is not affine in (sensordata, ctrl); the plant's "
            f"affine stack-force map misses by {np.max(np.abs(exact - affine)):.3g} N"
        )
    return f0, j_s, j_c


#: Values per physics step (copies x truth columns) up to which :func:`truth_moments`
#: accumulates in one numpy call; beyond, row by row (the same additions).
_FEW_VALUES = 256


def truth_moments(steps: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-period sums of the ground-truth readings of the physics steps.

    Parameters
    ----------
    steps : ndarray, shape (m, L, c)
        The readings ``s_{kL + i}`` of the ``L = R S`` physics steps of ``m`` control
        periods (the state before step ``kL + i`` under its ctrl).
    rest : ndarray, shape (c,)
        The equilibrium's reading (removed first: the sums hold small deviations).

    Returns
    -------
    P, Q : ndarray, shape (m, c)
        ``P_k = sum_i (s_{kL+i} - rest)``, ``Q_k = sum_i i (s_{kL+i} - rest)``.

    Notes
    -----
    Every path (:meth:`Plant.run`, :class:`cvip_sim.batch.PlantBatch`) forms the truth
    from these and :func:`truth_from_moments`, so they agree bit for bit: a cumulative sum
    adds the ``L`` rows strictly in order whatever the array's shape (``np.sum`` switches
    between sequential and pairwise order with the layout: measured, the paths then
    differed by 1 ulp). Both branches below do the same IEEE operations in the same order
    (``P = ((d_0 + d_1) + d_2) + ..``, ``Q = ((0 d_0 + 1 d_1) + 2 d_2) + ..``), so the
    choice between them, made for speed, does not change a bit. Columns are independent:
    their order does not matter.
    """
    m, n, c = steps.shape
    if m * c <= _FEW_VALUES:
        # A period of a few copies (PlantBatch): both sums in one cumulative pass over
        # [dev, i dev], the fewest numpy calls.
        both = np.empty((m, n, 2 * c))
        dev = np.subtract(steps, rest, out=both[:, :, :c])
        np.multiply(dev, np.arange(n, dtype=float)[:, None], out=both[:, :, c:])
        sums = np.add.accumulate(both, axis=1)[:, -1]
        return sums[:, :c], sums[:, c:]
    # Many periods (Plant.run's chunks; ``steps`` may be a strided view): the same
    # additions in the same order, row by row, 3x faster than accumulating along axis 1.
    dev = steps - rest
    p = dev[:, 0].copy()
    q = dev[:, 0] * 0.0
    for i in range(1, n):
        p += dev[:, i]
        q += dev[:, i] * float(i)
    return p, q


def truth_from_moments(
    q_prev: np.ndarray, p: np.ndarray, q: np.ndarray, rest: np.ndarray, steps: int
) -> np.ndarray:
    """The truth at the end of period ``k`` from :func:`truth_moments` of periods k-1, k.

    ``rest + (Q_{k-1} + L P_k - Q_k) / L^2``: the triangular mean of the ``2L - 1``
    physics steps ``s_{(k-1)L+1} .. s_{kL+L-1}`` (weight ``i`` for step ``i`` of period
    ``k - 1``, ``L - i`` for step ``i`` of period ``k``), i.e. the difference of the two
    periods' mean velocities over ``T`` (see the module's "Ground truth").
    """
    return rest + ((q_prev + steps * p) - q) / (steps * steps)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PlantSample:
    """The plant's outputs at one control instant ``t_k`` (closed-loop stepping).

    Attributes
    ----------
    time : float
        ``t_k``, s.
    y_ref : ndarray, shape (6,)
        Reference pool readings (piezo_1..3 in V, acc_1 x/y/z in m/s^2).
    y_rov : ndarray, shape (3,) or (0,)
        Roving triad readings, m/s^2 (empty without a roving position).
    cold_plate_acc, poi_acc : ndarray, shape (6,)
        Ground-truth 6-DOF accelerations, ``[alpha (rad/s^2), a (m/s^2)]``: the
        difference of the mean velocities of the two periods before ``t_k``, over ``T``
        (the module's "Ground truth").
    qpos, qvel : ndarray
        Ground-truth generalised positions and velocities.
    """

    time: float
    y_ref: np.ndarray
    y_rov: np.ndarray
    cold_plate_acc: np.ndarray
    poi_acc: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray


@dataclass(frozen=True)
class PlantRecord:
    """An open-loop record at the control rate (the result of :meth:`Plant.run`).

    Attributes
    ----------
    time : ndarray, shape (N,)
        Sampling instants ``t_k = k / sample_rate``, s.
    u : ndarray, shape (N, 6)
        The inputs (a read-only copy).
    y_ref, y_rov : ndarray, shape (N, 6), (N, 3)
        Readings, see :class:`PlantSample`; ``y_rov`` has 0 columns without a roving
        position.
    cold_plate_acc, poi_acc : ndarray, shape (N, 6)
        Ground truth, see :class:`PlantSample` (row 0: the equilibrium's).
    qpos, qvel : ndarray, shape (N, nq), (N, nv)
        Ground-truth generalised coordinates at ``t_k``.
    clipped : dict
        Converter samples clipped by the ADC range, per reading channel.
    position : int or None
        Roving position.
    sample_rate : float
        Control rate, Hz.
    input_names, ref_names, rov_names, truth_names : tuple of str
    input_units, ref_units, rov_units, truth_units : tuple of str
    seed : object
        The seed the noise was drawn with (as passed).
    """

    time: np.ndarray
    u: np.ndarray
    y_ref: np.ndarray
    y_rov: np.ndarray
    cold_plate_acc: np.ndarray
    poi_acc: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    clipped: dict[str, int]
    position: int | None
    sample_rate: float
    input_names: tuple[str, ...] = INPUT_NAMES
    input_units: tuple[str, ...] = INPUT_UNITS
    ref_names: tuple[str, ...] = ()
    ref_units: tuple[str, ...] = ()
    rov_names: tuple[str, ...] = ()
    rov_units: tuple[str, ...] = ()
    truth_names: tuple[str, ...] = TRUTH_COMPONENTS
    truth_units: tuple[str, ...] = TRUTH_UNITS
    seed: object = field(default=None, repr=False)

    def to_experiment(self, phase: str = "all"):
        """This record as an :class:`ident.experiment.RovingExperiment` (copies the data)."""
        from ident.experiment import RovingExperiment

        return RovingExperiment(
            u=self.u,
            y_ref=self.y_ref,
            y_rov=self.y_rov,
            position=0 if self.position is None else self.position,
            phase=phase,
            sample_rate=self.sample_rate,
            input_names=self.input_names,
            ref_names=self.ref_names,
            rov_names=self.rov_names,
            input_units=self.input_units,
            ref_units=self.ref_units,
            rov_units=self.rov_units,
        )


class Plant:
    """The CVIP 2 on its shaker table behind the rig's signal chain.

    Parameters
    ----------
    params : PlatformParams, optional
        Physical parameters; ``PlatformParams()`` (realistic defaults) if None.
    table : {"tightened", "loose", "rigid"}
        Shaker-table configuration.
    roving_position : int or None
        Mount (2..14) carrying the roving triad and its mass, or None (reference only).
    roving_mass : float or None
        The roving sensor's mass, kg (None: the params default, about 1 % of the moving
        mass; 0: the ideal massless sensor).
    chain : SignalChainConfig, optional
        Signal-chain rates, filters and stage switches (default: everything on).
    max_excursion : float
        Runaway bound on ``|qpos - qpos_eq|`` (m or rad); beyond it the run stops with
        :class:`~cvip_sim.errors.PlantDivergedError`. 5 mm is far beyond anything the
        platform's springs allow under in-range inputs. ``inf`` disables the bound (NaN and
        MuJoCo's own resets are still caught).
    chunk_steps : int
        Physics steps per ``mujoco.rollout`` call in :meth:`run`.
    overlap_chunks : bool
        In :meth:`run`, roll out chunk ``c + 1`` in a worker thread (MuJoCo releases the
        GIL) while the signal chain processes chunk ``c``. The numbers do not change; the
        wall time drops to about that of the rollout alone when a second core is free.

    Raises
    ------
    ValueError
        A physics timestep that does not divide the converter period, a chunk size < 1,
        and whatever :func:`cvip_sim.model.build_model` rejects.

    Notes
    -----
    The physics model, its equilibrium and the stack-force map come from
    :mod:`cvip_sim.model` (``build_model``, ``equilibrium_state``, ``stack_forces``,
    ``sensor_slices``). Use :meth:`from_model` to wrap an already built (or edited) model.
    """

    def __init__(
        self,
        params=None,
        *,
        table: str = "tightened",
        roving_position: int | None = None,
        roving_mass: float | None = None,
        chain: SignalChainConfig | None = None,
        max_excursion: float = 5e-3,
        chunk_steps: int = 60_000,
        overlap_chunks: bool = True,
    ) -> None:
        api = _model_api()
        if params is None:
            from cvip_sim.params import PlatformParams

            params = PlatformParams()
        model = api.build_model(
            params, table=table, roving_position=roving_position, roving_mass=roving_mass
        )
        self._setup(
            model, params, roving_position, chain, max_excursion, chunk_steps, overlap_chunks
        )
        self.table = table

    @classmethod
    def from_model(
        cls,
        model: mujoco.MjModel,
        params=None,
        *,
        roving_position: int | None = None,
        chain: SignalChainConfig | None = None,
        equilibrium: mujoco.MjData | None = None,
        max_excursion: float = 5e-3,
        chunk_steps: int = 60_000,
        overlap_chunks: bool = True,
    ) -> Plant:
        """Wrap an already compiled model (built by ``build_model``, possibly edited).

        ``equilibrium`` is the initial state (default: ``equilibrium_state(model)``);
        ``params`` supplies the sensor parameters (default ``PlatformParams()``).
        """
        if params is None:
            from cvip_sim.params import PlatformParams

            params = PlatformParams()
        plant = cls.__new__(cls)
        plant._setup(
            model,
            params,
            roving_position,
            chain,
            max_excursion,
            chunk_steps,
            overlap_chunks,
            equilibrium,
        )
        plant.table = None
        return plant

    # ------------------------------------------------------------------ set-up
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
    def run(self, u: np.ndarray, *, seed: int | np.random.Generator | None = None) -> PlantRecord:
        """Simulate a whole open-loop record from the loaded equilibrium.

        Parameters
        ----------
        u : array_like, shape (N, 6)
            Inputs at the control rate, columns :data:`INPUT_NAMES` (A, A, A, V, V, V).
        seed : int, Generator or None
            Seed of the sensor noise (``np.random.default_rng(seed)``); None draws fresh
            entropy, i.e. a non-reproducible record.

        Returns
        -------
        PlantRecord
            ``y_0 .. y_{N-1}`` and the ground truth at ``t_0 .. t_{N-1}``.

        Raises
        ------
        ValueError
            ``u`` of the wrong shape, with NaN/inf, or outside an actuator's range.
        PlantDivergedError
            NaN, runaway motion or an overdriven actuator during the run (with the time).
        """
        u = self._check_inputs(u)
        rng = np.random.default_rng(seed)
        model, s = self.model, self.substeps
        n_total = u.shape[0]
        recon = ReconstructionStage(self.chain, np.zeros(model.nu))
        acq = AcquisitionStage(self.chain, self.channels, self._physical_eq, rng)
        y = np.empty((n_total, len(self.channels)))
        truth = np.empty((n_total, 12))
        qpos = np.empty((n_total, model.nq))
        qvel = np.empty((n_total, model.nv))
        nstate = self._x0.size
        cap = min(self.chunk_samples, n_total) * self.steps_per_sample
        # Two buffer sets: MuJoCo fills one while the chain processes the other.
        bufs = [
            (np.empty((1, cap, nstate)), np.empty((1, cap, model.nsensordata)))
            for _ in range(2 if self.overlap_chunks else 1)
        ]
        bounds = [
            (k0, min(k0 + self.chunk_samples, n_total))
            for k0 in range(0, n_total, self.chunk_samples)
        ]
        w_prev = np.zeros((1, model.nu))
        acc, tc, order = self._acc_cols, self._truth_cols, self._truth_order
        # Triad sensors of the physics step before the next chunk's first one (s_{-1}:
        # the equilibrium's); the truth at the next chunk's first sample (at t_0 the
        # equilibrium's) and Q of this chunk's last period (before t_0: at rest).
        acc_prev = self._sensor_eq[acc]
        rest = self._sensor_eq[tc]
        truth_next = rest.copy()
        q_last = np.zeros(tc.size)

        def prepare(k0: int, k1: int):
            """Commands of one chunk; a range violation is returned, raised in time order."""
            nonlocal w_prev
            w = recon.process(u[k0:k1])
            ctrl_conv = np.concatenate([w_prev, w[:-1]])  # DA latency: one converter clock
            w_prev = w[-1:]
            try:
                self._check_ctrl(ctrl_conv, k0 / self.control_rate)
            except PlantDivergedError as exc:
                return ctrl_conv, None, exc
            ctrl = np.repeat(ctrl_conv, s, axis=0) if s > 1 else ctrl_conv
            return ctrl_conv, ctrl, None

        def simulate(x_start: np.ndarray, ctrl: np.ndarray, c: int):
            nstep = ctrl.shape[0]
            state_buf, sens_buf = bufs[c % len(bufs)]
            state, sens = state_buf[:, :nstep], sens_buf[:, :nstep]
            self._rollout.rollout(
                model,
                self._rollout_data,
                x_start[None],
                ctrl[None],
                state=state,
                sensordata=sens,
            )
            return state[0], sens[0]

        dt = model.opt.timestep
        rs = self.steps_per_sample
        q = slice(1, 1 + model.nq)
        v = slice(1 + model.nq, 1 + model.nq + model.nv)
        with ThreadPoolExecutor(max_workers=1) as pool:
            x_start = self._x0.copy()
            ctrl_conv, ctrl, pending = prepare(*bounds[0])
            if pending is not None:
                raise pending
            job = pool.submit(simulate, x_start, ctrl, 0) if self.overlap_chunks else None
            for c, (k0, k1) in enumerate(bounds):
                state, sens = job.result() if job is not None else simulate(x_start, ctrl, c)
                # Start the next chunk's physics before processing this one.
                x_next = state[-1].copy()
                job, nxt = None, None
                if c + 1 < len(bounds):
                    nxt = prepare(*bounds[c + 1])
                    if nxt[2] is None and self.overlap_chunks:
                        job = pool.submit(simulate, x_next, nxt[1], c + 1)
                t0 = k0 / self.control_rate
                nstep = state.shape[0]
                # sensordata[i] belongs to the state before step i; state[i] to the state
                # after it.
                qpos_before = np.concatenate([x_start[None, q], state[:-1, q]])
                times = t0 + np.arange(nstep) * dt
                sim_times = np.concatenate([x_start[:1], state[:-1, 0]])
                self._check_physics(qpos_before, sens, times, sim_times)
                # The triads at t_n: the mean of the steps either side of it,
                # (s_n + s_{n-1}) / 2 (row n S - 1 is the step before row n S).
                sens_conv = sens[::s].copy()
                prev = np.concatenate([acc_prev[None], sens[s - 1 :: s][:-1][:, acc]])
                sens_conv[:, acc] = 0.5 * (sens_conv[:, acc] + prev)
                acc_prev = sens[-1, acc]
                y[k0:k1] = acq.process(self._physical(sens_conv, ctrl_conv))
                # The truth at t_{k+1}: from the steps of periods k - 1 and k.
                block = sens[:, self._truth_span].reshape(k1 - k0, rs, tc.size)
                p_k, q_k = truth_moments(block, rest)
                q_prev = np.concatenate([q_last[None], q_k[:-1]])
                after = truth_from_moments(q_prev, p_k, q_k, rest, rs)
                truth[k0] = truth_next[order]
                truth[k0 + 1 : k1] = after[:-1, order]
                truth_next, q_last = after[-1], q_k[-1]
                starts = np.concatenate([x_start[None], state[rs - 1 : -1 : rs]])
                qpos[k0:k1] = starts[:, q]
                qvel[k0:k1] = starts[:, v]
                if nxt is not None:
                    ctrl_conv, ctrl, pending = nxt
                    if pending is not None:
                        raise pending
                x_start = x_next
        return PlantRecord(
            time=_readonly(np.arange(n_total) / self.control_rate),
            u=_readonly(u.copy()),
            y_ref=_readonly(y[:, :6]),
            y_rov=_readonly(y[:, 6:]),
            cold_plate_acc=_readonly(truth[:, :6]),
            poi_acc=_readonly(truth[:, 6:]),
            qpos=_readonly(qpos),
            qvel=_readonly(qvel),
            clipped={c.name: int(n) for c, n in zip(self.channels, acq.clipped, strict=True)},
            position=self.roving_position,
            sample_rate=self.control_rate,
            ref_names=self.ref_names,
            ref_units=self.ref_units,
            rov_names=self.rov_names,
            rov_units=self.rov_units,
            seed=seed,
        )

    # ------------------------------------------------------------------ closed loop
    def reset(self, *, seed: int | np.random.Generator | None = None) -> PlantSample:
        """Return to the loaded equilibrium and read ``y_0`` (closed-loop stepping).

        ``seed`` seeds the sensor noise as in :meth:`run`; the same seed and the same
        inputs give the same readings as :meth:`run`.
        """
        if self._stepper is None:
            from cvip_sim.batch import PlantBatch

            # One copy on the Python-loop physics path, every converter sample traced
            # for the divergence checks of step().
            self._stepper = PlantBatch(self, 1, use_rollout=False, trace=True)
            self._data = self._stepper._data[0]
        res = self._stepper.reset([seed])
        self._closed = {"k": 0}
        return self._sample(res.y[0], res.sensordata[0])

    def batch(self, n: int, **kwargs) -> PlantBatch:
        """``n`` independent copies of this plant stepped together (:class:`PlantBatch`).

        Keyword arguments go to :class:`cvip_sim.batch.PlantBatch` (``nthread``,
        ``use_rollout``, ``trace``). Copy ``i`` reset with seed ``s`` and driven by
        ``u[:, i]`` gives what :meth:`reset` / :meth:`step` give, bit for bit.
        """
        from cvip_sim.batch import PlantBatch

        return PlantBatch(self, n, **kwargs)

    def step(self, u_k: np.ndarray) -> PlantSample:
        """Apply ``u_k`` over one control period and read ``y_{k+1}``.

        Parameters
        ----------
        u_k : array_like, shape (6,)
            Inputs for ``[t_k, t_{k+1})``.

        Returns
        -------
        PlantSample
            Readings and ground truth at ``t_{k+1}``.

        Raises
        ------
        RuntimeError
            Called before :meth:`reset`.
        ValueError, PlantDivergedError
            As in :meth:`run`.

        Notes
        -----
        The single-copy case of :class:`cvip_sim.batch.PlantBatch` (``mj_forward`` and
        the integrator per physics step, the chain in a few numpy calls), with the
        checks of :meth:`run`: inputs, the reconstructed command's range, and NaN,
        runaway or a MuJoCo reset at every converter sample.
        """
        if self._closed is None:
            raise RuntimeError("call Plant.reset() before Plant.step()")
        u_k = np.asarray(u_k, dtype=float)
        if u_k.shape != (self.model.nu,):
            raise ValueError(f"u_k must have shape ({self.model.nu},), got {u_k.shape}")
        cl, b = self._closed, self._stepper
        t0 = cl["k"] / self.control_rate
        # One comparison per side decides; NaN and inf fail it (the bounds are finite).
        if not ((u_k >= self._input_floor).all() and (u_k <= self._input_ceiling).all()):
            self._check_inputs(u_k[None], name="u_k", first=cl["k"])
        w = b.reconstruct(u_k[None])
        ctrl = b.command(w)[0]
        if (ctrl < self.input_low).any() or (ctrl > self.input_high).any():
            self._check_ctrl(ctrl, t0)
        b.simulate(w)
        # The same fast path as _check_physics: NaN propagates through the sum and the
        # max; a MuJoCo reset restarts the clock, which then misses the period's end.
        t1 = (cl["k"] + 1) / self.control_rate
        trace, sensed, clock = b.qpos_trace[0], b.sensed[0], b.time_trace[0]
        if not (
            np.abs(trace - self._qpos_eq).max() <= self.max_excursion
            and np.isfinite(sensed.sum())
            and abs(clock[-1] - t1) <= 1e-6 * max(1.0, t1)
        ):
            times = t0 + np.arange(1, self.decimation + 1) / self.chain.converter_rate
            self._check_physics(trace, sensed, times, clock)
        res = b.read(w)
        cl["k"] += 1
        return self._sample(res.y[0], res.sensordata[0])

    def _sample(self, y: np.ndarray, sensordata: np.ndarray) -> PlantSample:
        b = self._stepper
        return PlantSample(
            time=float(self._closed["k"]) / self.control_rate,
            y_ref=_readonly(y[:6].copy()),
            y_rov=_readonly(y[6:].copy()),
            cold_plate_acc=_readonly(sensordata[self._truth_index["cold_plate"]]),
            poi_acc=_readonly(sensordata[self._truth_index["poi"]]),
            qpos=_readonly(b.qpos[0].copy()),
            qvel=_readonly(b.qvel[0].copy()),
        )


def _qpos_name(model: mujoco.MjModel, index: int) -> str:
    """The joint that owns ``qpos[index]``, for error messages."""
    adr = model.jnt_qposadr
    j = int(np.searchsorted(adr, index, side="right") - 1)
    name = model.joint(j).name or f"joint{j}"
    offset = index - adr[j]
    return name if model.jnt_type[j] in (2, 3) else f"{name}[{offset}]"
