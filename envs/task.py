"""The isolation task: what is observed, what disturbs the platform, what is rewarded.

dm_control's split: :class:`envs.physics.PlantBatch` knows the physics and the signal
chain; this module knows the task on top of it (it never steps MuJoCo itself).

- Observation (:data:`OBSERVATIONS`): the three piezo sensor readings (the only feedback
  the real CVIP 2 has, thesis 3-2), optionally with the table triad ``acc_1`` or the full
  generalised state for research.
- Disturbance: voice-coil currents computed offline for a whole episode from the episode
  seed (:class:`VoiceCoilNoise`), or any callable with the same signature (the hook for the
  cold-plate replication of thesis 3-1: a cold-plate record passed through the shaker
  feedforward ``C_vc`` gives exactly such a current record).
- Reward: minus the power of the POI acceleration weighted by ``J`` (thesis 3-2, Figure
  3-2), divided by the power the uncontrolled platform shows under the same disturbance
  (:func:`calibrate_reward_scale`), so that doing nothing scores about -1 per step.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import control
import numpy as np
from scipy import signal

__all__ = [
    "OBSERVATIONS",
    "POI_NAMES",
    "Disturbance",
    "JFilter",
    "ShakerFeedforward",
    "VoiceCoilNoise",
    "calibrate_reward_scale",
    "check_disturbance",
    "load_coldplate_noise_model",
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

#: ``disturbance(rng, n, sample_rate) -> (n, 3)`` voice-coil currents in A.
Disturbance = Callable[[np.random.Generator, int, float], np.ndarray]


@dataclass(frozen=True)
class VoiceCoilNoise:
    """Band-limited Gaussian noise on the three voice-coil currents.

    Parameters
    ----------
    rms : float
        Standard deviation of each coil's current, A (default 0.2 A, a tenth of the 2 A
        range, so the clip below is never reached in practice).
    band : tuple of 2 float
        Pass band of the Butterworth band-pass shaping white noise, Hz. The default 5-200 Hz
        covers the passive modes (piston near 16 Hz, tilts near 30 Hz) and the table's
        horizontal modes near 225 Hz only in their skirt.
    order : int
        Butterworth order (per band edge).
    correlation : float
        Correlation of the three coils' currents, in [0, 1): 0 drives them independently,
        values near 1 drive mostly the table's piston mode.
    limit : float
        Currents are clipped to ``+-limit`` A (set by the env to the coil range divided by the
        reconstruction filter's peak gain, so the DA never exceeds the range).

    Notes
    -----
    ``e = sqrt(1 - c) n_i + sqrt(c) n_0`` with independent standard normal sequences
    ``n_0 .. n_3`` at the control rate, filtered by the band-pass (``sosfilt`` from rest) and
    scaled by ``rms / sqrt(sum h^2)``, ``h`` its impulse response, so that the stationary
    standard deviation is ``rms``.
    """

    rms: float = 0.2
    band: tuple[float, float] = (5.0, 200.0)
    order: int = 2
    correlation: float = 0.0
    limit: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rms) and self.rms >= 0):
            raise ValueError(f"VoiceCoilNoise.rms must be finite and >= 0 A, got {self.rms!r}")
        lo, hi = self.band
        if not 0 < lo < hi:
            raise ValueError(
                f"VoiceCoilNoise.band must be (low, high) with 0 < low < high, got {self.band!r}"
            )
        if not (isinstance(self.order, int) and self.order >= 1):
            raise ValueError(f"VoiceCoilNoise.order must be an int >= 1, got {self.order!r}")
        if not 0 <= self.correlation < 1:
            raise ValueError(
                f"VoiceCoilNoise.correlation must be in [0, 1), got {self.correlation!r}"
            )
        if not self.limit > 0:
            raise ValueError(f"VoiceCoilNoise.limit must be > 0 A, got {self.limit!r}")

    def _design(self, sample_rate: float) -> tuple[np.ndarray, float, np.ndarray]:
        lo, hi = self.band
        if not hi < sample_rate / 2:
            raise ValueError(
                f"VoiceCoilNoise.band upper edge {hi} Hz must be below Nyquist "
                f"({sample_rate / 2} Hz)"
            )
        sos = signal.butter(self.order, [lo, hi], btype="bandpass", fs=sample_rate, output="sos")
        impulse = np.zeros(int(20 * sample_rate / lo))
        impulse[0] = 1.0
        gain = math.sqrt(float(np.sum(signal.sosfilt(sos, impulse) ** 2)))
        c = self.correlation
        mix = np.hstack([np.full((3, 1), math.sqrt(c)), math.sqrt(1 - c) * np.eye(3)])
        return sos, self.rms / gain, mix

    def __call__(self, rng: np.random.Generator, n: int, sample_rate: float) -> np.ndarray:
        """Currents ``(n, 3)`` in A for one episode, drawn from ``rng``."""
        sos, scale, mix = self._design(sample_rate)
        white = rng.standard_normal((n, 4))
        out = signal.sosfilt(sos, white @ mix.T, axis=0) * scale
        return np.clip(out, -self.limit, self.limit)

    def shaping(self, sample_rate: float) -> tuple[np.ndarray, ...]:
        """``(A, B, C, D)`` from unit white noise (4 channels) to the currents (3), unclipped."""
        sos, scale, mix = self._design(sample_rate)
        b, a = signal.sos2tf(sos)
        a1, b1, c1, d1 = signal.tf2ss(b * scale, a)
        eye = np.eye(3)
        return np.kron(eye, a1), np.kron(eye, b1) @ mix, np.kron(eye, c1), np.kron(eye, d1) @ mix


class ShakerFeedforward:
    """Cold-plate vibration replicated on the table by a feedforward ``C_vc`` (thesis 3-1).

    Parameters
    ----------
    feedforward : control.StateSpace
        ``C_vc``: discrete at the control rate, from a unit-covariance white sequence ``s``
        (``m`` channels) to the three coil currents ``vc_1..3`` (A), synthesised so that
        ``P_st,vc C_vc`` approaches the cold-plate noise model ``G_n`` (thesis Eq. 3-1,
        Figure 3-1; e.g. the causal Wiener filter of ``cvip_sim.control``).
    envelope : bool
        Modulate ``s`` with the pulse-tube envelope of :mod:`cvip_sim.experiments.coldplate`
        (``true_envelope``, mean square 1), which makes the vibration cyclo-stationary as
        on the cryostat (thesis 2-1).
    coldplate : cvip_sim.experiments.coldplate.ColdPlateParams or None
        Envelope parameters (default: the module's defaults).
    burn_in : float
        Seconds simulated before the episode and dropped, so that it starts stationary.
    limit : float
        Currents are clipped to ``+-limit`` A (the env passes the range divided by the
        reconstruction filter's peak gain; a feedforward that reaches it is overdriven).
    envelope_model : ident.envelope.PeriodicEnvelope or None
        An identified envelope, one channel per input of ``C_vc`` (the ``envelope`` of an
        ``ident.noise_model.NoiseModel``), used instead of the pulse-tube envelope of
        :mod:`cvip_sim.experiments.coldplate` when ``envelope`` is True. :meth:`from_noise_model`
        passes the noise model's own.

    Raises
    ------
    TypeError, ValueError
        Not a discrete ``control.StateSpace`` with 3 outputs; negative ``burn_in``; an
        ``envelope_model`` that is not a PeriodicEnvelope with one channel per input.

    Notes
    -----
    Per episode: ``s`` drawn from the episode's generator over ``burn_in + T``, ``s_k <-
    epsilon(t_k) s_k``, ``i = C_vc s`` from rest, the first ``burn_in`` dropped. Because
    the envelope's mean square is 1, the time-averaged power equals that of the stationary
    process ``C_vc s``: :meth:`shaping` gives ``C_vc`` for the env's exact reward scale.
    With ``envelope_model`` channel ``j`` has the mean square ``m_j = Re(alpha_j0)^2 +
    sum_{k>=1} |alpha_jk|^2 / 2`` of its Fourier series (1 if it was normalised), and the
    time-averaged covariance of ``C_vc (epsilon s)`` for white ``s`` is exactly that of
    ``C_vc diag(sqrt(m)) s``, which :meth:`shaping` then returns.
    """

    def __init__(
        self,
        feedforward: control.StateSpace,
        *,
        envelope: bool = True,
        coldplate=None,
        burn_in: float = 2.0,
        limit: float = math.inf,
        envelope_model=None,
    ) -> None:
        if not isinstance(feedforward, control.StateSpace):
            raise TypeError(
                f"feedforward must be a control.StateSpace, got {type(feedforward).__name__}"
            )
        if feedforward.dt in (None, 0, True):
            raise ValueError("feedforward must be a discrete-time StateSpace (C_vc at 1 kHz)")
        if feedforward.noutputs != 3:
            raise ValueError(
                f"feedforward must output the 3 coil currents, got {feedforward.noutputs} outputs"
            )
        if not (math.isfinite(burn_in) and burn_in >= 0):
            raise ValueError(f"burn_in must be finite and >= 0 s, got {burn_in!r}")
        if not limit > 0:
            raise ValueError(f"limit must be > 0 A, got {limit!r}")
        if envelope_model is not None:
            from ident.envelope import PeriodicEnvelope

            if not isinstance(envelope_model, PeriodicEnvelope):
                raise TypeError(
                    "envelope_model must be an ident.envelope.PeriodicEnvelope, got "
                    f"{type(envelope_model).__name__}"
                )
            channels = envelope_model.coefficients.shape[0]
            if channels != feedforward.ninputs:
                raise ValueError(
                    f"envelope_model has {channels} channels, the feedforward "
                    f"{feedforward.ninputs} noise inputs"
                )
        self.envelope_model = envelope_model
        self.feedforward = feedforward
        self.envelope = bool(envelope)
        self.coldplate = coldplate
        self.burn_in = float(burn_in)
        self.limit = float(limit)

    def _check_rate(self, sample_rate: float) -> None:
        if not math.isclose(float(self.feedforward.dt), 1.0 / sample_rate):
            raise ValueError(
                f"feedforward has dt = {self.feedforward.dt} s, the env runs at "
                f"{1.0 / sample_rate} s"
            )

    @classmethod
    def from_noise_model(
        cls,
        plant,
        noise_model,
        *,
        effort_weight: float | None = None,
        delay: int | None = None,
        envelope: bool = True,
        burn_in: float = 2.0,
        limit: float = math.inf,
    ) -> ShakerFeedforward:
        """The replication of a saved cold-plate noise model ``G_n`` on ``plant``'s table.

        Parameters
        ----------
        plant : cvip_sim.sim.plant.Plant
            The plant whose voice coils replay the vibration.
        noise_model : str, os.PathLike or ident.noise_model.NoiseModel
            ``G_n`` and its envelope (thesis 2-1): a file written by
            :func:`ident.noise_model.save_noise_model` (``cvip-sim closed-loop
            --save-noise-model FILE``) or the model itself, at the plant's control rate.
        effort_weight, delay
            As :func:`cvip_sim.control.feedforward.shaker_feedforward`; None: its
            defaults (the design that meets the 3 dB spectrum acceptance).
        envelope, burn_in, limit
            As the class; the envelope is the noise model's identified one.

        Returns
        -------
        ShakerFeedforward
            ``C_vc`` synthesised as ``cvip-sim closed-loop --noise-model`` does (Eq. 3-2 on
            :func:`cvip_sim.sim.linearize.linearize` of ``plant``, voice coils to the cold-plate
            acceleration), modulated by the model's envelope.

        Raises
        ------
        TypeError
            ``noise_model`` neither a path nor a NoiseModel.
        FileNotFoundError, ValueError
            A missing or corrupt file (:func:`ident.noise_model.load_noise_model`); a model
            at another sample rate than the plant's control rate, or not 3 x 3.
        """
        from cvip_sim.control.disturbances import COLD_PLATE_OUTPUTS, noise_model_statespace
        from cvip_sim.control.feedforward import shaker_feedforward
        from cvip_sim.control.ports import VOICE_COIL_NAMES
        from cvip_sim.sim.linearize import linearize

        model = load_coldplate_noise_model(noise_model)
        g_n = noise_model_statespace(model, plant.control_rate)
        lin = linearize(plant, outputs=list(COLD_PLATE_OUTPUTS))
        # Only what the caller set: the design's own defaults are the ones that meet the
        # spectrum acceptance.
        options: dict[str, float] = {}
        if effort_weight is not None:
            options["effort_weight"] = effort_weight
        if delay is not None:
            options["delay"] = delay
        c_vc = shaker_feedforward(
            lin, g_n, u=list(VOICE_COIL_NAMES), y=list(COLD_PLATE_OUTPUTS), **options
        )
        return cls(
            c_vc,
            envelope=envelope,
            burn_in=burn_in,
            limit=limit,
            envelope_model=model.envelope,
        )

    def shaping(self, sample_rate: float) -> tuple[np.ndarray, ...]:
        """``(A, B, C, D)`` of ``C_vc``: unit white noise to the coil currents.

        With an ``envelope_model`` the input columns carry the root mean square of its
        channels (see Notes of the class).
        """
        self._check_rate(sample_rate)
        ff = self.feedforward
        a, b, c, d = (np.asarray(m, dtype=float) for m in (ff.A, ff.B, ff.C, ff.D))
        if self.envelope and self.envelope_model is not None:
            rms = np.sqrt(self.envelope_model.mean_square)
            b, d = b * rms, d * rms
        return a, b, c, d

    def __call__(self, rng: np.random.Generator, n: int, sample_rate: float) -> np.ndarray:
        """Currents ``(n, 3)`` in A for one episode, drawn from ``rng``."""
        from cvip_sim.experiments import coldplate

        self._check_rate(sample_rate)
        ff = self.feedforward
        a, b, c, d = (np.asarray(m, dtype=float) for m in (ff.A, ff.B, ff.C, ff.D))
        burn = round(self.burn_in * sample_rate)
        s = rng.standard_normal((burn + n, b.shape[1]))
        if self.envelope:
            t = (np.arange(burn + n) - burn) / sample_rate
            if self.envelope_model is not None:
                s *= self.envelope_model(t)
            else:
                params = coldplate.DEFAULT_PARAMS if self.coldplate is None else self.coldplate
                s *= coldplate.true_envelope(t, params)[:, None]
        _, out, _ = signal.dlsim((a, b, c, d, 1.0 / sample_rate), s)
        return np.clip(np.atleast_2d(out)[burn:], -self.limit, self.limit)


def load_coldplate_noise_model(noise_model: object):
    """A cold-plate noise model given as a file or as the model itself, checked.

    Parameters
    ----------
    noise_model : str, os.PathLike or ident.noise_model.NoiseModel
        A file written by :func:`ident.noise_model.save_noise_model`, or the model.

    Returns
    -------
    ident.noise_model.NoiseModel

    Raises
    ------
    TypeError
        Neither a path nor a NoiseModel.
    FileNotFoundError, ValueError
        From :func:`ident.noise_model.load_noise_model`: no such file, not a noise-model
        file, corrupt, another format version.
    """
    from ident.noise_model import NoiseModel, load_noise_model

    if isinstance(noise_model, NoiseModel):
        return noise_model
    if isinstance(noise_model, (str, os.PathLike)):
        return load_noise_model(noise_model)
    raise TypeError(
        "noise_model must be a path to a saved noise model (.npz) or an "
        f"ident.noise_model.NoiseModel, got {type(noise_model).__name__}"
    )


def check_disturbance(currents: object, n: int, limit: float) -> np.ndarray:
    """Validate a disturbance record: shape ``(n, 3)``, finite, inside ``+-limit`` A."""
    arr = np.asarray(currents, dtype=float)
    if arr.shape != (n, 3):
        raise ValueError(
            f"disturbance must return shape ({n}, 3) (currents of vc_1..3), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("disturbance returned NaN or inf currents")
    peak = float(np.max(np.abs(arr))) if arr.size else 0.0
    if peak > limit:
        raise ValueError(
            f"disturbance current {peak:.4g} A exceeds {limit:.4g} A, the voice-coil range "
            "divided by the reconstruction filter's peak gain (the DA would leave its range)"
        )
    return arr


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
        (a linear shaping filter of white noise, like :class:`VoiceCoilNoise`), the power is
        the exact stationary value of the linearised plant (:func:`stationary_power`);
        otherwise it is measured on an open-loop record.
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
        discrete Lyapunov equation ``P = A P A^T + B B^T`` (summed by doubling).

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
    p = _gramian(a_t, b_t)
    return float(np.trace(c_t @ p @ c_t.T + d_t @ d_t.T))


def _gramian(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``P = sum_k A^k B B^T A^kT`` (``P = A P A^T + B B^T``) by squared Smith doubling.

    ``P <- P + A P A^T``, ``A <- A^2``: after ``m`` rounds ``2^m`` terms are summed. Unlike
    ``solve_discrete_lyapunov``'s bilinear method (its default above 10 states), which
    loses everything on this plant's poles at ``|z| = 0.999`` next to the filters' many
    poles at 0 (rcond 1e-33), it only multiplies stable matrices.

    Raises
    ------
    ValueError
        ``A`` has a pole on or outside the unit circle (no stationary power).
    """
    if np.max(np.abs(np.linalg.eigvals(a))) >= 1.0:
        raise ValueError("the lifted plant is not stable: no stationary power")
    p = b @ b.T
    for _ in range(64):
        step = a @ p @ a.T
        p = p + step
        if np.max(np.abs(step)) <= 1e-16 * np.max(np.abs(p)):
            break
        a = a @ a
    return 0.5 * (p + p.T)
