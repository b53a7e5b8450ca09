"""The plant: MuJoCo physics behind the rig's signal chain, sampled at the control rate.

:class:`Plant` holds one compiled model (platform on the shaker table, optionally with
the roving sensor's mass at one position), its loaded static equilibrium, and the signal
chain of :mod:`cvip_sim.sim.signal_chain`. It offers two ways to drive it that give the same
numbers for the same inputs and seed:

- :meth:`Plant.run`: a whole open-loop record, ``u`` of shape ``(N, 6)`` at 1 kHz, through
  ``mujoco.rollout`` in chunks of about 60 000 physics steps, with every filter applied to
  whole arrays (their state carried from chunk to chunk). No Python loop over physics steps.
- :meth:`Plant.reset` / :meth:`Plant.step`: closed loop, one control sample per call:
  the one-copy case of :class:`cvip_sim.sim.batch.PlantBatch` (``mj_forward`` and the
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
2.5e-5 s; the hold term of :func:`cvip_sim.sim.model.stack_forces` (on by default) brings that
to 2.5-3 %. The acceleration sensors had the same half-step lead: ``sensordata`` of
physics step ``n`` (the state before it, under its ctrl), ``s_n``, holds, with
semi-implicit Euler, the step's average acceleration over ``[t_n, t_n + dt]``, the
converter's force step ``dF / m`` included. The plant therefore reads the 14 triads as
``(s_n + s_{n-1}) / 2``, the mean of the two steps either side of ``t_n`` (``s_{-1}``: the
equilibrium's reading), in :meth:`Plant.run`, :class:`cvip_sim.sim.batch.PlantBatch` and
:func:`cvip_sim.sim.linearize.linearize` alike; the stack forces are not averaged (their hold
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
is proper acceleration, reading +9.81 m/s^2 on z at rest, see :mod:`cvip_sim.sim.model`), and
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
0.57 at 400 Hz, and :func:`cvip_sim.sim.linearize.linearize` includes exactly that.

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

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import mujoco.rollout
import numpy as np

from cvip_sim.sim.chain_stages import AcquisitionStage, ReconstructionStage
from cvip_sim.sim.errors import PlantDivergedError
from cvip_sim.sim.plant_setup import (
    INPUT_NAMES,
    INPUT_UNITS,
    TRUTH_COMPONENTS,
    TRUTH_UNITS,
    PlantSetup,
    _model_api,
    accelerometer_names,
    sensor_channels,
    stack_force_map,
)
from cvip_sim.sim.signal_chain import SignalChainConfig
from cvip_sim.sim.truth import truth_from_moments, truth_moments

if TYPE_CHECKING:
    from cvip_sim.sim.batch import PlantBatch

# The set-up's vocabulary is re-exported: ``from cvip_sim.sim.plant import INPUT_NAMES``
# is what callers of the plant write.
__all__ = [
    "INPUT_NAMES",
    "INPUT_UNITS",
    "TRUTH_COMPONENTS",
    "TRUTH_UNITS",
    "Plant",
    "PlantRecord",
    "PlantSample",
    "accelerometer_names",
    "sensor_channels",
    "stack_force_map",
]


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


class Plant(PlantSetup):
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
        :class:`~cvip_sim.sim.errors.PlantDivergedError`. 5 mm is far beyond anything the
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
        and whatever :func:`cvip_sim.sim.model.build_model` rejects.

    Notes
    -----
    The physics model, its equilibrium and the stack-force map come from
    :mod:`cvip_sim.sim.model` (``build_model``, ``equilibrium_state``, ``stack_forces``,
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
            from cvip_sim.sim.params import PlatformParams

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
            from cvip_sim.sim.params import PlatformParams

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
            from cvip_sim.sim.batch import PlantBatch

            # One copy on the Python-loop physics path, every converter sample traced
            # for the divergence checks of step().
            self._stepper = PlantBatch(self, 1, use_rollout=False, trace=True)
            self._data = self._stepper._data[0]
        res = self._stepper.reset([seed])
        self._closed = {"k": 0}
        return self._sample(res.y[0], res.sensordata[0])

    def batch(self, n: int, **kwargs) -> PlantBatch:
        """``n`` independent copies of this plant stepped together (:class:`PlantBatch`).

        Keyword arguments go to :class:`cvip_sim.sim.batch.PlantBatch` (``nthread``,
        ``use_rollout``, ``trace``). Copy ``i`` reset with seed ``s`` and driven by
        ``u[:, i]`` gives what :meth:`reset` / :meth:`step` give, bit for bit.
        """
        from cvip_sim.sim.batch import PlantBatch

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
        The single-copy case of :class:`cvip_sim.sim.batch.PlantBatch` (``mj_forward`` and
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
