"""The isolation task: what is observed and what is rewarded.

dm_control's split: :class:`envs.physics.PlantBatch` knows the physics and the signal
chain; this module knows the task on top of it (it never steps MuJoCo itself).

- Observation (:data:`OBSERVATIONS`): the three piezo sensor readings (the only feedback
  the real CVIP 2 has, thesis 3-2), optionally with the table triad ``acc_1`` or the full
  generalised state for research.
- Disturbance: voice-coil currents for a whole episode, in :mod:`envs.disturbances`.
- Reward: minus the power of the POI acceleration weighted by ``J`` (thesis 3-2, Figure
  3-2), divided by the power the uncontrolled platform shows under the same disturbance
  (:func:`calibrate_reward_scale`), so that doing nothing scores about -1 per step.
"""

from __future__ import annotations

import math

import control
import numpy as np
from scipy import signal

from cvip_sim.sim import chain_kernels
from envs.disturbances import Disturbance

__all__ = [
    "OBSERVATIONS",
    "POI_NAMES",
    "JFilter",
    "calibrate_reward_scale",
    "measured_power",
    "poi_weighting",
    "stationary_power",
    "weighting_inputs",
]

#: Observation choices: name -> what the vector holds.
OBSERVATIONS: dict[str, str] = {
    "piezo": "piezo_1..3 readings (V), the real CVIP's only feedback",
    "piezo_triad": "piezo_1..3 (V) then the table triad acc_1_x/y/z (m/s^2, gravity on z)",
    "full": "piezo_1..3, acc_1_x/y/z, then qpos - qpos_eq (m, rad) and qvel (m/s, rad/s)",
}
#: The 6-DOF POI acceleration the weighting ``J`` takes (thesis Eq. 2-102 order).
POI_NAMES: tuple[str, ...] = (
    "poi_alpha_x",
    "poi_alpha_y",
    "poi_alpha_z",
    "poi_a_x",
    "poi_a_y",
    "poi_a_z",
)


def poi_weighting(
    dt: float,
    *,
    low_hz: float = 10.0,
    high_hz: float = 40.0,
    floor: float = 0.01,
    lever_arm: float = 0.1,
) -> control.StateSpace:
    """Default objective weighting ``J`` on the 6-DOF POI acceleration (thesis 3-2).

    The band weighting of the controller designs and the closed-loop runner
    (:func:`cvip_sim.control.weighting.band_weighting`) on the six :data:`POI_NAMES`, with
    the angular inputs scaled by ``lever_arm``.

    Parameters
    ----------
    dt : float
        Sampling time, s (the control period).
    low_hz, high_hz, floor : float
        As :func:`cvip_sim.control.weighting.band_weighting`: the -3 dB edges of the
        emphasised band (around the passive modes, 16 and 30 Hz) and the broadband gain
        outside it relative to the peak gain 1.
    lever_arm : float
        Length, m, that turns the angular accelerations into m/s^2 (a tilt of the payload
        seen at ``lever_arm`` from the POI), so that the six outputs share one unit.

    Returns
    -------
    control.StateSpace
        Discrete, 6 inputs :data:`POI_NAMES`, 6 outputs ``"J:<name>"``.

    Raises
    ------
    ValueError
        ``lever_arm`` not a positive finite length; the band weighting's own checks
        (``dt``, band edges, ``floor``).

    Notes
    -----
    ``J = diag(J_b, .., J_b) diag(l, l, l, 1, 1, 1)`` with ``J_b(s) = f + (1 - f) w_b s /
    (s^2 + w_b s + w_0^2)`` (Tustin, prewarped at ``w_0 = 2 pi sqrt(f_l f_h)``).
    """
    from cvip_sim.control.statespace import make_ss, matrices
    from cvip_sim.control.weighting import band_weighting

    if not (math.isfinite(lever_arm) and lever_arm > 0):
        raise ValueError(f"lever_arm must be a positive length in m, got {lever_arm!r}")
    j = band_weighting(POI_NAMES, dt, low_hz=low_hz, high_hz=high_hz, floor=floor)
    a, b, c, d = matrices(j)
    scale = np.array([lever_arm] * 3 + [1.0] * 3)
    return make_ss(
        a,
        b * scale,
        c,
        d * scale,
        dt,
        inputs=list(POI_NAMES),
        outputs=[f"J:{n}" for n in POI_NAMES],
    )


def weighting_inputs(weighting: control.StateSpace) -> np.ndarray | None:
    """The POI components a weighting ``J`` takes: indices into :data:`POI_NAMES`.

    Returns None when ``J`` takes all six in :data:`POI_NAMES` order (named so, or six
    inputs with names that are not POI components, taken positionally).

    Raises
    ------
    ValueError
        Inputs named neither as distinct POI components nor six unnamed ones.
    """
    labels = list(weighting.input_labels)
    if labels == list(POI_NAMES) or (weighting.ninputs == 6 and not set(labels) & set(POI_NAMES)):
        return None
    if set(labels) <= set(POI_NAMES) and len(set(labels)) == len(labels):
        return np.array([POI_NAMES.index(name) for name in labels])
    raise ValueError(
        f"weighting inputs must be POI components {POI_NAMES} (any subset, by name) "
        f"or six unnamed inputs in that order, got {labels}"
    )


def _statespace_matches(m: np.ndarray, nx: int, n: int) -> bool:
    """True when the compiled step gives the numpy step's bits on a random block."""
    if m.shape[1] > 128:  # numpy's pairwise sum splits longer rows; the kernel does not
        return False
    rng = np.random.default_rng(0)
    xa = rng.standard_normal((n, m.shape[1]))
    u = rng.standard_normal((n, m.shape[1] - nx))
    p = m.shape[0] - nx
    want_xa = xa.copy()
    want_xa[:, nx:] = u
    out = np.add.reduce(m * want_xa[:, None, :], axis=-1)
    want_xa[:, :nx] = out[:, p:]
    got_xa = xa.copy()
    got = chain_kernels.statespace_step(m, got_xa, u, nx, p)
    return np.array_equal(got, out[:, :p]) and np.array_equal(got_xa, want_xa)


class JFilter:
    """Streaming state-space filter ``J`` over a batch: ``e_k = C x_k + D a_k``.

    Parameters
    ----------
    weighting : control.StateSpace
        Discrete, sampling time ``dt``. Its inputs are POI components: named from
        :data:`POI_NAMES` (any subset, any order: e.g. the runner's
        ``band_weighting(["poi_a_x", "poi_a_y", "poi_a_z"], dt)``), or, unnamed, all six
        in :data:`POI_NAMES` order.
    dt : float
        Expected sampling time (the control period).
    n : int
        Batch size.

    Raises
    ------
    TypeError, ValueError
        Not a StateSpace; continuous or a different sampling time; inputs neither POI
        names nor six.

    Notes
    -----
    Where numba is installed, a step is one call of
    :func:`cvip_sim.sim.chain_kernels.statespace_step` (the same products and numpy's
    pairwise sums: the same bits, checked on a test block at construction).
    """

    def __init__(self, weighting: control.StateSpace, dt: float, n: int = 1) -> None:
        if not isinstance(weighting, control.StateSpace):
            raise TypeError(
                f"weighting must be a discrete control.StateSpace, got {type(weighting).__name__}"
            )
        if weighting.dt in (None, 0, True) or not math.isclose(float(weighting.dt), dt):
            raise ValueError(
                f"weighting must be discrete with dt = {dt} s (the control period), "
                f"got dt = {weighting.dt!r}"
            )
        #: Columns of the 6-DOF POI acceleration ``J`` takes; None: all six in order.
        self.inputs = weighting_inputs(weighting)
        self.a = np.asarray(weighting.A, dtype=float)
        self.b = np.asarray(weighting.B, dtype=float)
        self.c = np.asarray(weighting.C, dtype=float)
        self.d = np.asarray(weighting.D, dtype=float)
        nx, m = self.a.shape[0], self.b.shape[1]
        # [e; x'] = [[C, D], [A, B]] [x; a], one product per step; the state lives in the
        # first nx columns of the product's right-hand side.
        self._m = np.block([[self.c, self.d], [self.a, self.b]])
        self._p = self.c.shape[0]
        self._xa = np.zeros((n, nx + m))
        self._prod = np.empty((n, *self._m.shape))
        self._nx = nx
        #: Step through cvip_sim.sim.chain_kernels.statespace_step (numba installed and
        #: its sums equal to numpy's on a test block); False: the numpy form.
        self._compiled = chain_kernels.AVAILABLE and _statespace_matches(self._m, nx, n)

    @property
    def x(self) -> np.ndarray:
        """The filter state ``(n, nx)`` (a view)."""
        return self._xa[:, : self._nx]

    def reset(self, index: np.ndarray | slice = slice(None)) -> None:
        """Zero the state of the selected batch members."""
        self.x[index] = 0.0

    def __call__(self, a: np.ndarray) -> np.ndarray:
        """Advance one sample with input ``a`` (n, 6); return ``e`` (n, p)."""
        # Products reduced row by row (not a BLAS product, whose summation order depends on
        # the batch size): a copy gets the same bits alone or in a batch.
        xa = self._xa
        if self._compiled:
            # The same products and sums in one compiled call (numpy's pairwise order).
            u = a if self.inputs is None else a[:, self.inputs]
            return chain_kernels.statespace_step(self._m, xa, u, self._nx, self._p)
        xa[:, self._nx :] = a if self.inputs is None else a[:, self.inputs]
        prod = np.multiply(self._m, xa[:, None, :], out=self._prod)
        out = np.add.reduce(prod, axis=-1)
        xa[:, : self._nx] = out[:, self._p :]
        return out[:, : self._p]

    def filter(self, a: np.ndarray) -> np.ndarray:
        """Filter a whole record ``a`` (N, 6) from rest (state untouched); ``e`` (N, p)."""
        if self.inputs is not None:
            a = np.asarray(a)[:, self.inputs]
        _, e, _ = signal.dlsim((self.a, self.b, self.c, self.d, 1.0), a)
        return np.atleast_2d(e)


def calibrate_reward_scale(
    plant,
    disturbance: Disturbance,
    weighting: control.StateSpace,
    *,
    duration: float = 10.0,
    settle: float = 0.5,
    seed: int = 0,
) -> float:
    """Mean J-weighted POI acceleration power of the uncontrolled platform.

    Parameters
    ----------
    plant : cvip_sim.sim.plant.Plant
    disturbance : callable
        As the env uses it (voice-coil currents, A). If it has a ``shaping(rate)`` method
        (a linear shaping filter of white noise, like
        :class:`envs.disturbances.VoiceCoilNoise`), the power is the exact stationary
        value of the linearised plant (:func:`stationary_power`); otherwise it is
        measured on an open-loop record.
    weighting : control.StateSpace
        ``J``.
    duration, settle, seed
        Only for the measured case: record length and start-up transient left out, s, and
        the seed of the record.

    Returns
    -------
    float
        ``E ||J a_poi||^2``, (m/s^2)^2.
    """
    shaping = getattr(disturbance, "shaping", None)
    if callable(shaping):
        scale = stationary_power(plant, shaping(plant.control_rate), weighting)
    else:
        scale = measured_power(
            plant, disturbance, weighting, duration=duration, settle=settle, seed=seed
        )
    if not scale > 0:
        raise ValueError("the uncontrolled POI power is zero: the disturbance does nothing")
    return scale


def measured_power(
    plant,
    disturbance: Disturbance,
    weighting: control.StateSpace,
    *,
    duration: float = 10.0,
    settle: float = 0.5,
    seed: int = 0,
) -> float:
    """``mean ||J a_poi||^2`` over ``[settle, duration)`` of one open-loop :meth:`Plant.run`.

    Zero piezo voltage, the disturbance on the coils, the POI acceleration minus its static
    value filtered by ``J`` from rest.
    """
    if not duration > settle >= 0:
        raise ValueError(f"need duration > settle >= 0, got {duration!r}, {settle!r}")
    rate = plant.control_rate
    n = round(duration * rate)
    rng = np.random.default_rng(seed)
    u = np.zeros((n, 6))
    u[:, :3] = disturbance(rng, n, rate)
    rec = plant.run(u, seed=rng)
    poi = rec.poi_acc - rec.poi_acc[0]
    e = JFilter(weighting, 1.0 / rate).filter(poi)
    return float(np.mean(np.sum(e**2, axis=1)[round(settle * rate) :]))


def stationary_power(
    plant, shaping: tuple[np.ndarray, ...], weighting: control.StateSpace
) -> float:
    """Stationary ``E ||J a_poi||^2`` under shaped white noise on the coils, linearised.

    Parameters
    ----------
    plant : cvip_sim.sim.plant.Plant
    shaping : tuple of ndarray
        ``(A, B, C, D)`` at the control rate from unit white noise to the three coil
        currents.
    weighting : control.StateSpace
        ``J`` on the 6 POI accelerations.

    Returns
    -------
    float
        ``trace(C P C^T + D D^T)`` of the cascade shaping -> plant -> ``J``, ``P`` from the
        discrete Lyapunov equation ``P = A P A^T + B B^T``
        (:func:`cvip_sim.control.statespace.stein`).

    Raises
    ------
    ValueError
        The lifted cascade is not stable.

    Notes
    -----
    The plant is :func:`cvip_sim.sim.linearize.linearize` with the signal chain (the
    reconstruction filter, the DA latency, the ground truth at ``t_{k+1}`` as the plant
    reads it), from the coils to the POI outputs :data:`POI_NAMES`, deviations from the
    equilibrium: the model of ``info["poi_acc"]`` under the coil currents.
    """
    from cvip_sim.control.statespace import stein
    from cvip_sim.sim.linearize import linearize

    lin = linearize(plant, outputs=list(POI_NAMES))
    lifted = control.ss(lin.A, lin.B[:, :3], lin.C, lin.D[:, :3], lin.dt)  # coils only
    columns = weighting_inputs(weighting)
    if columns is not None:
        lifted = control.ss(lifted.A, lifted.B, lifted.C[columns], lifted.D[columns], lifted.dt)
    a_f, b_f, c_f, d_f = shaping
    shaper = control.ss(a_f, b_f, c_f, d_f, 1.0 / plant.control_rate)
    total = control.series(shaper, lifted, weighting)
    matrices = (total.A, total.B, total.C, total.D)
    a_t, b_t, c_t, d_t = (np.asarray(m_, dtype=float) for m_ in matrices)
    if np.max(np.abs(np.linalg.eigvals(a_t))) >= 1.0:
        raise ValueError("the lifted plant is not stable: no stationary power")
    p = stein(a_t, a_t.T, b_t @ b_t.T)
    return float(np.trace(c_t @ p @ c_t.T + d_t @ d_t.T))
