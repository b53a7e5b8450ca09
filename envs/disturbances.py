"""The disturbances of the isolation task: voice-coil current records for one episode.

The shaker's voice coils are driven by a record computed offline for a whole episode from
the episode seed, so an episode is reproduced from its seed alone (thesis 3-1):

- :class:`VoiceCoilNoise`: band-limited Gaussian currents (the default disturbance);
- :class:`ShakerFeedforward`: white noise, optionally with the pulse-tube envelope, through
  the shaker feedforward ``C_vc`` (thesis Eq. 3-2), which replicates the cold-plate
  acceleration on the table;
- any callable with the signature :data:`Disturbance`, checked by
  :func:`check_disturbance`.

The task (observation and reward) is :mod:`envs.task`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import control
import numpy as np
from scipy import signal

from envs.edges import ss_rebuild, ss_record

__all__ = [
    "Disturbance",
    "ShakerFeedforward",
    "VoiceCoilNoise",
    "check_disturbance",
    "load_coldplate_noise_model",
]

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
        Pass band of the Butterworth band-pass shaping white noise, Hz. The default 5-60 Hz
        covers the passive modes (piston near 16 Hz, tilts near 30 Hz), the CVIP's job,
        and with the default order leaves the shaker table's horizontal pair near 224 Hz
        alone. The earlier 5-200 Hz at order 2 (``VoiceCoilNoise(band=(5.0, 200.0),
        order=2)``) passes 0.62 of the coil current at 224 Hz, and the pair, lightly
        damped (issue 17), then carried 99.3 % of the weighted POI power of the
        shaker-noise task (0.2 % below 60 Hz): the task scored the shaker table's mode,
        which the isolator's collocated IFF cannot damp through the chain's two-sample
        delay, rather than isolation (IFF lost to zero action on 4 of 16 leaderboard
        rows). At 5-60 Hz, order 4: 0.5 % in the pair, 97 % below 60 Hz (linear model,
        band weighting of :mod:`cvip_sim.control.weighting`).
    order : int
        Butterworth order (per band edge); default 4.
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
    band: tuple[float, float] = (5.0, 60.0)
    order: int = 4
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

    def _check_rate(self, sample_rate: float) -> None:
        if not self.band[1] < sample_rate / 2:
            raise ValueError(
                f"VoiceCoilNoise.band upper edge {self.band[1]} Hz must be below Nyquist "
                f"({sample_rate / 2} Hz)"
            )

    def _design(self, sample_rate: float) -> tuple[np.ndarray, float, np.ndarray]:
        from cvip_sim.control.coil_noise import bandpass_sos, coil_mixing, stationary_gain

        self._check_rate(sample_rate)
        sos = bandpass_sos(self.band, sample_rate, self.order)
        gain = stationary_gain(sos, sample_rate, self.band[0])
        return sos, self.rms / gain, coil_mixing(self.correlation)

    def __call__(self, rng: np.random.Generator, n: int, sample_rate: float) -> np.ndarray:
        """Currents ``(n, 3)`` in A for one episode, drawn from ``rng``
        (:func:`cvip_sim.control.coil_noise.coil_noise`, stationary scaling)."""
        from cvip_sim.control.coil_noise import coil_noise

        self._check_rate(sample_rate)
        out = coil_noise(
            rng,
            n,
            sample_rate,
            rms=self.rms,
            band=self.band,
            order=self.order,
            correlation=self.correlation,
            scale="stationary",
        )
        return np.clip(out, -self.limit, self.limit)

    def shaping(self, sample_rate: float) -> tuple[np.ndarray, ...]:
        """``(A, B, C, D)`` from unit white noise (4 channels) to the currents (3), unclipped."""
        sos, scale, mix = self._design(sample_rate)
        a1, b1, c1, d1 = _cascade(sos)
        c1, d1 = c1 * scale, d1 * scale
        eye = np.eye(3)
        return np.kron(eye, a1), np.kron(eye, b1) @ mix, np.kron(eye, c1), np.kron(eye, d1) @ mix


def _cascade(sos: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(A, B, C, D)`` of second-order sections in series (``sosfilt``'s filter).

    Section by section rather than through ``sos2tf``: the 4th-order band-pass's
    polynomial of degree 8, with poles near 5 Hz at 1 kHz, loses 7e-4 of the response to
    rounding in ``tf2ss`` (the sections: 2e-14 of the largest current).
    """
    import control

    # dt=True: a discrete system whose period the caller knows (the sections share it).
    sections = [control.ss(*signal.tf2ss(s[:3], s[3:]), True) for s in sos]
    cascade = control.series(*sections)
    return tuple(np.asarray(m, dtype=float) for m in (cascade.A, cascade.B, cascade.C, cascade.D))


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

    def __getstate__(self) -> dict:
        # control.StateSpace holds lambdas that do not pickle: keep its matrices instead.
        return {**self.__dict__, "feedforward": ss_record(self.feedforward)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update({**state, "feedforward": ss_rebuild(state["feedforward"])})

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
            As the ``effort_weight`` of :class:`cvip_sim.control.feedforward.FeedforwardOptions`
            and the ``delay`` of :func:`cvip_sim.control.feedforward.shaker_feedforward`;
            None: their defaults (the design that meets the 3 dB spectrum acceptance).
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
        from cvip_sim.control.feedforward import FeedforwardOptions, shaker_feedforward
        from cvip_sim.control.ports import VOICE_COIL_NAMES
        from cvip_sim.sim.linearize import linearize

        model = load_coldplate_noise_model(noise_model)
        g_n = noise_model_statespace(model, plant.control_rate)
        lin = linearize(plant, outputs=list(COLD_PLATE_OUTPUTS))
        # Only what the caller set: the design's own defaults are the ones that meet the
        # spectrum acceptance.
        options = FeedforwardOptions()
        if effort_weight is not None:
            options = FeedforwardOptions(effort_weight=effort_weight)
        lag = {} if delay is None else {"delay": delay}
        c_vc = shaker_feedforward(
            lin, g_n, u=list(VOICE_COIL_NAMES), y=list(COLD_PLATE_OUTPUTS), options=options, **lag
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
