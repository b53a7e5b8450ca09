"""Reference cold-plate vibration process of a pulse-tube cryostat (thesis 2-1).

The thesis identified its noise-generating model from a 10 s, 20 kHz Kistler 8688A5
recording on the cold plate of a Montana cryostation (2-1-1). We have no cryostat, so this
module is the stand-in for that cryostat: a seeded generator of three-axis cold-plate
acceleration whose spectrum and pulse-tube envelope are known exactly, so that the
identification in :mod:`ident.noise_model` can be scored against the truth.

The process is

.. math::

    a(t) = G(q)\\,\\big(\\epsilon(t)\\,e(t)\\big) + a_0 + \\dot a_0 t,

with ``e`` three independent unit-variance white sequences, ``epsilon`` the periodic
pulse-tube envelope (common to the three inputs: one compressor drives all of it), ``G`` a
stable, minimum-phase 3x3 shaping filter at the recording rate, and a sensor offset and
drift that the pre-conditioning of 2-1-2 (detrend) has to remove.

Public API: :class:`ColdPlateParams` (frozen parameters with their derivation),
:func:`shaping_filter` (``G`` as a discrete ``control.StateSpace``; matrices from
:func:`shaping_matrices`, response from :func:`frequency_response`), :func:`true_csd`,
:func:`true_psd`, :func:`true_envelope`, :func:`simulate` (any length, seeded),
:func:`record` (a seeded 10 s "measurement") and :class:`ColdPlateRecording`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import signal

if TYPE_CHECKING:
    import control

AXES: tuple[str, str, str] = ("a_x", "a_y", "a_z")


@dataclass(frozen=True)
class ColdPlateParams:
    """Parameters of the reference cold-plate process.

    Parameters
    ----------
    sample_rate : float
        Recording rate [Hz]; 20 kHz as the Kistler recording of thesis 2-1-1.
    duration : float
        Recording length [s]; 10 s as in 2-1-1.
    mode_freqs : tuple of float
        Resonance frequencies ``f_k`` [Hz] of the cryostat structure seen at the cold plate.
    mode_damping : tuple of float
        Damping ratios ``zeta_k`` of those resonances.
    mode_gains : tuple of float
        Peak gains ``g_k`` [m/s^2 per unit noise] of the resonances.
    mode_shapes : tuple of 3-tuples
        Direction ``phi_k`` (x, y, z) of each resonance at the cold plate; normalised to
        unit length when the filter is built.
    floor_gain : 3-tuple of float
        Broadband (frequency-independent) gain ``d_i`` [m/s^2 per unit noise] per axis.
    floor_correlation : 3x3 tuple
        Correlation ``R`` of the broadband floor between axes (symmetric positive definite).
    shelf_zero_hz, shelf_pole_hz : 3-tuples of float
        Corner frequencies of the first-order high-frequency shelf per axis: gain 1 at DC
        rising to ``shelf_pole_hz / shelf_zero_hz`` above the pole.
    pulse_tube_hz : float
        Fundamental frequency of the pulse-tube envelope [Hz] (period ~0.7 s, Listing B.19
        line 502).
    envelope_harmonics : tuple of float
        Relative amplitudes of harmonics 1, 2, ... of the envelope (DC term is 1).
    envelope_phases : tuple of float
        Phases [rad] of those harmonics.
    offset : 3-tuple of float
        Sensor offset per axis [m/s^2] (removed by detrending, not part of the process).
    drift_rate : 3-tuple of float
        Linear sensor drift per axis [m/s^3] (removed by detrending).

    Notes
    -----
    **Structure.** The shaping filter is :math:`G(z) = S(z)\\,P(z)` with

    .. math::

        P(z) = D + \\sum_k g_k\\, \\phi_k \\phi_k^T\\, b_k(z), \\qquad
        b_k(s) = \\frac{2\\zeta_k\\omega_k s}{s^2 + 2\\zeta_k\\omega_k s + \\omega_k^2},

        D = \\operatorname{diag}(d)\\, R\\, \\operatorname{diag}(d)^{T}\\text{-scaled}
          \\;(D_{ij} = \\sqrt{d_i d_j} R_{ij}),\\qquad
        S_i(s) = \\frac{s/\\omega_{z,i} + 1}{s/\\omega_{p,i} + 1},

    each continuous section discretised with the bilinear (Tustin) map, prewarped at its
    own corner or resonance frequency so that every resonance sits exactly at ``f_k`` and
    peaks at exactly ``g_k``. A structural mode with shape ``phi_k`` excited by the
    compressor forces puts correlated motion in all axes it touches; that, plus the
    correlation ``R`` of the floor, gives the cross-axis correlation the thesis found in the
    input noise (Figure 2-4).

    **Stability and minimum phase (proof, checked by the tests).** Each ``b_k`` is positive
    real (PR), ``phi_k phi_k^T >= 0`` and ``D > 0``, so ``P`` is PR with a strictly
    positive Hermitian part :math:`P + P^H \\ge 2\\lambda_{min}(D) I` on the imaginary axis.
    The bilinear map sends the imaginary axis to the unit circle and the left half plane
    inside it, so the discrete ``P(z)`` keeps that property; if ``P(z)x = 0`` for some
    ``|z| >= 1`` then ``x^H (P + P^H) x = 0``, impossible (minimum principle for the
    harmonic function ``Re x^H P x`` on ``|z| >= 1``). Hence all transmission zeros of ``P``
    lie strictly inside the unit circle. ``S`` is diagonal with zeros at
    ``-omega_z < 0``, mapped inside the circle. So ``G = S P`` is stable, biproper and
    minimum phase, and its inverse (needed for thesis Eq. 2-2) is stable.

    **Spectrum.** The envelope is normalised so that its mean square over one period is 1;
    the time-averaged (one-sided) spectral density is then exactly that of ``G`` driven by
    unit white noise, :math:`\\Phi(f) = (2/f_s)\\, G(e^{j2\\pi f/f_s}) G^H(\\cdot)`, in
    (m/s^2)^2/Hz.

    **Numbers (derivation).** Figure 2-3 shows a spectrum with a minimum roughly between
    40 and 200 Hz, much more power at high frequencies and resonances into the kHz range.
    The defaults put

    - three low, well-damped cryostat/support modes (11, 16, 27 Hz; sway in x, y and
      bounce in z) about 20 dB above the floor, so the spectrum rises below 40 Hz;
    - a broadband floor of about 4e-6 m/s^2/sqrt(Hz) (``d = 4e-6 / sqrt(2/f_s)``) that is
      flat to ~150 Hz and shelves up by 20 dB towards 1.5 kHz (the minimum at 40-200 Hz);
    - four structural modes at 430, 840, 1320 and 1750 Hz, 10-20 dB above the shelved
      floor, and one at 4.2 kHz that only the 20 kHz recording contains.

    Assumption on the amplitude (the thesis gives no numbers besides plot limits): RMS of
    order 1e-3..1e-2 m/s^2 per axis, the broadband kHz content dominating it, and a
    low-frequency (<100 Hz) RMS of order 1e-4 m/s^2, typical of pulse-tube cold plates.
    The pulse tube runs at 1.4 Hz (period 0.714 s, near the 0.7 s estimate of Listing
    B.19); its envelope has four harmonics with decreasing amplitude so that the peaks of
    the modulation are about twice the mean, as Figure 2-6 shows.
    """

    sample_rate: float = 20_000.0
    duration: float = 10.0
    mode_freqs: tuple[float, ...] = (11.0, 16.0, 27.0, 430.0, 840.0, 1320.0, 1750.0, 4200.0)
    mode_damping: tuple[float, ...] = (0.08, 0.08, 0.06, 0.03, 0.025, 0.02, 0.02, 0.02)
    mode_gains: tuple[float, ...] = (4e-3, 3.5e-3, 4.5e-3, 4e-3, 5e-3, 3e-3, 3e-3, 2e-3)
    mode_shapes: tuple[tuple[float, float, float], ...] = (
        (1.0, 0.3, 0.1),
        (0.25, 1.0, 0.1),
        (0.15, 0.1, 1.0),
        (0.6, 0.5, 0.6),
        (1.0, 0.2, 0.4),
        (0.3, 0.8, 0.5),
        (0.4, 0.4, 1.0),
        (0.5, 0.5, 0.7),
    )
    floor_gain: tuple[float, float, float] = (4e-4, 3.5e-4, 4.5e-4)
    floor_correlation: tuple[tuple[float, float, float], ...] = (
        (1.0, 0.3, 0.2),
        (0.3, 1.0, 0.25),
        (0.2, 0.25, 1.0),
    )
    shelf_zero_hz: tuple[float, float, float] = (150.0, 170.0, 130.0)
    shelf_pole_hz: tuple[float, float, float] = (1500.0, 1600.0, 1400.0)
    pulse_tube_hz: float = 1.4
    envelope_harmonics: tuple[float, ...] = (0.5, 0.25, 0.12, 0.06)
    envelope_phases: tuple[float, ...] = (0.0, 0.8, 1.9, 2.7)
    offset: tuple[float, float, float] = (2e-3, -1e-3, 3e-3)
    drift_rate: tuple[float, float, float] = (1e-4, -5e-5, 2e-4)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sample_rate) and self.sample_rate > 0):
            raise ValueError(f"sample_rate must be positive, got {self.sample_rate}")
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be positive, got {self.duration}")
        n_modes = len(self.mode_freqs)
        for name in ("mode_damping", "mode_gains", "mode_shapes"):
            if len(getattr(self, name)) != n_modes:
                raise ValueError(
                    f"{name} has {len(getattr(self, name))} entries, mode_freqs has {n_modes}"
                )
        freqs = np.asarray(self.mode_freqs, dtype=float)
        if np.any(freqs <= 0) or np.any(freqs >= self.sample_rate / 2):
            raise ValueError(f"mode_freqs must lie in (0, {self.sample_rate / 2}) Hz, got {freqs}")
        if np.any(np.asarray(self.mode_damping) <= 0):
            raise ValueError(f"mode_damping must be positive, got {self.mode_damping}")
        if np.any(np.asarray(self.mode_gains) < 0):
            raise ValueError(f"mode_gains must be non-negative, got {self.mode_gains}")
        shapes = np.asarray(self.mode_shapes, dtype=float)
        if shapes.shape != (n_modes, 3) or np.any(np.linalg.norm(shapes, axis=1) == 0):
            raise ValueError("mode_shapes must be non-zero 3-vectors, one per mode")
        if np.any(np.asarray(self.floor_gain) <= 0) or len(self.floor_gain) != 3:
            raise ValueError(f"floor_gain must be 3 positive gains, got {self.floor_gain}")
        corr = np.asarray(self.floor_correlation, dtype=float)
        if corr.shape != (3, 3) or not np.allclose(corr, corr.T):
            raise ValueError("floor_correlation must be a symmetric 3x3 matrix")
        if np.linalg.eigvalsh(corr).min() <= 0:
            raise ValueError("floor_correlation must be positive definite")
        zeros, poles = np.asarray(self.shelf_zero_hz), np.asarray(self.shelf_pole_hz)
        if np.any(zeros <= 0) or np.any(poles <= 0):
            raise ValueError("shelf corner frequencies must be positive")
        if np.any(np.maximum(zeros, poles) >= self.sample_rate / 2):
            raise ValueError("shelf corner frequencies must lie below the Nyquist frequency")
        if len(self.envelope_harmonics) != len(self.envelope_phases):
            raise ValueError("envelope_harmonics and envelope_phases must have equal length")
        if not (np.isfinite(self.pulse_tube_hz) and self.pulse_tube_hz > 0):
            raise ValueError(f"pulse_tube_hz must be positive, got {self.pulse_tube_hz}")
        if np.sum(np.abs(self.envelope_harmonics)) >= 1.0:
            # Guarantees a strictly positive envelope (it multiplies a standard deviation).
            raise ValueError("the envelope harmonics must sum to less than 1 (DC term)")

    @property
    def n_samples(self) -> int:
        """Samples in one recording."""
        return round(self.duration * self.sample_rate)

    @property
    def envelope_period(self) -> float:
        """Period of the pulse-tube envelope [s]."""
        return 1.0 / self.pulse_tube_hz


DEFAULT_PARAMS = ColdPlateParams()


def _bilinear(b: list[float], a: list[float], fs: float) -> tuple[np.ndarray, np.ndarray]:
    return signal.bilinear(b, a, fs=fs)


def _prewarp(omega: float, fs: float) -> float:
    # The bilinear map sends analogue omega_a to 2 fs atan(omega_a / 2 fs); design at the
    # prewarped value so the discrete section has its corner exactly at omega.
    return 2.0 * fs * np.tan(omega / (2.0 * fs))


def _mode_sections(params: ColdPlateParams) -> list[tuple[np.ndarray, np.ndarray]]:
    fs = params.sample_rate
    sections = []
    for f, zeta in zip(params.mode_freqs, params.mode_damping, strict=True):
        w = _prewarp(2 * np.pi * f, fs)
        sections.append(_bilinear([2 * zeta * w, 0.0], [1.0, 2 * zeta * w, w * w], fs))
    return sections


def _shelf_sections(params: ColdPlateParams) -> list[tuple[np.ndarray, np.ndarray]]:
    fs = params.sample_rate
    sections = []
    for fz, fp in zip(params.shelf_zero_hz, params.shelf_pole_hz, strict=True):
        wz, wp = _prewarp(2 * np.pi * fz, fs), _prewarp(2 * np.pi * fp, fs)
        sections.append(_bilinear([1.0 / wz, 1.0], [1.0 / wp, 1.0], fs))
    return sections


def _unit_shapes(params: ColdPlateParams) -> np.ndarray:
    shapes = np.asarray(params.mode_shapes, dtype=float)
    return shapes / np.linalg.norm(shapes, axis=1, keepdims=True)


def _floor_matrix(params: ColdPlateParams) -> np.ndarray:
    d = np.sqrt(np.asarray(params.floor_gain, dtype=float))
    return np.outer(d, d) * np.asarray(params.floor_correlation, dtype=float)


def shaping_matrices(
    params: ColdPlateParams = DEFAULT_PARAMS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(A, B, C, D)`` of the discrete shaping filter ``G = S P``.

    See :class:`ColdPlateParams` for the structure; the state is the modal states of
    ``P`` (two per resonance) followed by one shelf state per axis.
    """
    shapes = _unit_shapes(params)
    blocks_a, blocks_b, blocks_c = [], [], []
    d_p = _floor_matrix(params)
    for (bz, az), g, phi in zip(_mode_sections(params), params.mode_gains, shapes, strict=True):
        a_k, b_k, c_k, d_k = signal.tf2ss(bz, az)
        blocks_a.append(a_k)
        blocks_b.append(b_k @ phi[None, :])
        blocks_c.append(g * phi[:, None] @ c_k)
        d_p = d_p + g * d_k.item() * np.outer(phi, phi)
    a_p = _block_diag(blocks_a)
    b_p = np.vstack(blocks_b)
    c_p = np.hstack(blocks_c)
    shelf = [signal.tf2ss(bz, az) for bz, az in _shelf_sections(params)]
    a_s = np.diag([s[0].item() for s in shelf])
    b_s = np.diag([s[1].item() for s in shelf])
    c_s = np.diag([s[2].item() for s in shelf])
    d_s = np.diag([s[3].item() for s in shelf])
    # Series P then S: x_s(k+1) = a_s x_s + b_s (c_p x_p + d_p u).
    n_p, n_s = a_p.shape[0], a_s.shape[0]
    a = np.block([[a_p, np.zeros((n_p, n_s))], [b_s @ c_p, a_s]])
    b = np.vstack([b_p, b_s @ d_p])
    c = np.hstack([d_s @ c_p, c_s])
    d = d_s @ d_p
    return a, b, c, d


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        k = b.shape[0]
        out[i : i + k, i : i + k] = b
        i += k
    return out


def shaping_filter(params: ColdPlateParams = DEFAULT_PARAMS) -> control.StateSpace:
    """Return the true shaping filter ``G`` as a discrete ``control.StateSpace``.

    Inputs ``e1..e3`` (unit-variance noise, before the envelope), outputs ``a_x, a_y,
    a_z`` in m/s^2, sample time ``1 / params.sample_rate``.
    """
    import control

    a, b, c, d = shaping_matrices(params)
    return control.ss(
        a,
        b,
        c,
        d,
        1.0 / params.sample_rate,
        inputs=["e1", "e2", "e3"],
        outputs=list(AXES),
        name="cold_plate_reference",
    )


def _as_freqs(f: object, params: ColdPlateParams) -> np.ndarray:
    f = np.asarray(f, dtype=float)
    if f.ndim > 1:
        raise ValueError(f"f must be a scalar or 1-D array of frequencies, got shape {f.shape}")
    f = np.atleast_1d(f)
    if not np.all(np.isfinite(f)) or np.any(f < 0) or np.any(f > params.sample_rate / 2):
        raise ValueError(f"f must lie in [0, {params.sample_rate / 2}] Hz (the recording band)")
    return f


def frequency_response(f: object, params: ColdPlateParams = DEFAULT_PARAMS) -> np.ndarray:
    """Return ``G(exp(j 2 pi f / fs))`` with shape ``(len(f), 3, 3)``."""
    f = _as_freqs(f, params)
    z = np.exp(2j * np.pi * f / params.sample_rate)
    shapes = _unit_shapes(params)
    resp = np.broadcast_to(_floor_matrix(params).astype(complex), (f.size, 3, 3)).copy()
    for (bz, az), g, phi in zip(_mode_sections(params), params.mode_gains, shapes, strict=True):
        h = np.polyval(bz, z) / np.polyval(az, z)
        resp += g * h[:, None, None] * np.outer(phi, phi)[None]
    for i, (bz, az) in enumerate(_shelf_sections(params)):
        resp[:, i, :] *= (np.polyval(bz, z) / np.polyval(az, z))[:, None]
    return resp


def true_csd(f: object, params: ColdPlateParams = DEFAULT_PARAMS) -> np.ndarray:
    """One-sided cross-spectral density matrix of the process, (m/s^2)^2/Hz.

    Parameters
    ----------
    f : array_like
        Frequencies [Hz] in ``[0, sample_rate / 2]``.
    params : ColdPlateParams

    Returns
    -------
    ndarray, shape (len(f), 3, 3), complex
        :math:`\\Phi(f) = (2/f_s) G G^H`, time-averaged over the envelope period
        (the envelope has unit mean square). Element ``[k, i, j]`` is the cross-spectrum
        of axes ``i`` and ``j`` with the convention of ``scipy.signal.csd(x_i, x_j)``
        conjugated, i.e. ``E[a_i a_j^*]``.
    """
    g = frequency_response(f, params)
    return (2.0 / params.sample_rate) * g @ np.conj(np.swapaxes(g, 1, 2))


def true_psd(f: object, params: ColdPlateParams = DEFAULT_PARAMS) -> np.ndarray:
    """One-sided power spectral density per axis, (m/s^2)^2/Hz, shape ``(len(f), 3)``.

    The diagonal of :func:`true_csd`; compare with ``scipy.signal.welch`` of a recording.
    """
    return np.real(np.diagonal(true_csd(f, params), axis1=1, axis2=2)).copy()


def _envelope_raw(t: np.ndarray, params: ColdPlateParams) -> np.ndarray:
    w0 = 2 * np.pi * params.pulse_tube_hz
    env = np.ones_like(t)
    for k, (amp, ph) in enumerate(
        zip(params.envelope_harmonics, params.envelope_phases, strict=True), start=1
    ):
        env += amp * np.cos(k * w0 * t + ph)
    return env


def envelope_mean_square_raw(params: ColdPlateParams = DEFAULT_PARAMS) -> float:
    """Mean square over one period of the unnormalised envelope ``1 + sum a_k cos(..)``."""
    return 1.0 + 0.5 * float(np.sum(np.square(params.envelope_harmonics)))


def true_envelope(t: object, params: ColdPlateParams = DEFAULT_PARAMS) -> np.ndarray:
    """The pulse-tube envelope ``epsilon(t)`` that multiplies the unit driving noise.

    Parameters
    ----------
    t : array_like
        Times [s] from the start of the recording (any real values).
    params : ColdPlateParams

    Returns
    -------
    ndarray, same shape as ``t``
        :math:`\\epsilon(t) = (1 + \\sum_k a_k\\cos(2\\pi k f_{pt} t + \\varphi_k)) / \\rho`
        with ``rho`` such that the mean square over one period is exactly 1; strictly
        positive because ``sum |a_k| < 1``.
    """
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError("t must be finite")
    return _envelope_raw(t, params) / np.sqrt(envelope_mean_square_raw(params))


@dataclass(frozen=True)
class ColdPlateRecording:
    """A synthetic cold-plate "measurement" (the stand-in for the Kistler record).

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times [s].
    acceleration : ndarray, shape (N, 3)
        Cold-plate acceleration x, y, z [m/s^2], including sensor offset and drift.
    sample_rate : float
    seed : int
    names, units : tuple of str
    """

    t: np.ndarray
    acceleration: np.ndarray
    sample_rate: float
    seed: int
    names: tuple[str, ...] = AXES
    units: tuple[str, ...] = ("m/s^2",) * 3


def _burn_in_samples(params: ColdPlateParams) -> int:
    # Long enough for the slowest pole to decay to 1e-9 of its initial value, so the
    # recording is a sample of the stationary (cyclo-stationary) process.
    zeta, f = np.asarray(params.mode_damping), np.asarray(params.mode_freqs)
    rates = np.concatenate([zeta * 2 * np.pi * f, 2 * np.pi * np.asarray(params.shelf_pole_hz)])
    slowest = np.min(rates)
    return int(np.ceil(np.log(1e9) / slowest * params.sample_rate))


def simulate(
    params: ColdPlateParams, n_samples: int, *, seed: int, start_time: float = 0.0
) -> np.ndarray:
    """Return ``n_samples`` of the process without offset and drift, shape (N, 3).

    The filter starts a burn-in before ``start_time`` so the output is stationary apart
    from the envelope; the envelope phase is referenced to ``t = 0``. Each section of
    ``G = S P`` is run with ``scipy.signal.lfilter`` (exactly the discrete sections of
    :func:`shaping_matrices`).
    """
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples}")
    n_samples = int(n_samples)
    burn = _burn_in_samples(params)
    rng = np.random.default_rng(seed)
    t = start_time + (np.arange(-burn, n_samples) / params.sample_rate)
    u = rng.standard_normal((t.size, 3)) * true_envelope(t, params)[:, None]
    y = u @ _floor_matrix(params).T
    for (bz, az), g, phi in zip(
        _mode_sections(params), params.mode_gains, _unit_shapes(params), strict=True
    ):
        y += g * signal.lfilter(bz, az, u @ phi)[:, None] * phi[None, :]
    for i, (bz, az) in enumerate(_shelf_sections(params)):
        y[:, i] = signal.lfilter(bz, az, y[:, i])
    return y[burn:]


def record(params: ColdPlateParams = DEFAULT_PARAMS, *, seed: int) -> ColdPlateRecording:
    """Return one seeded synthetic recording of ``params.duration`` s (thesis 2-1-1).

    Parameters
    ----------
    params : ColdPlateParams
    seed : int
        Seed of ``numpy.random.default_rng``; the same seed gives the same recording.

    Returns
    -------
    ColdPlateRecording
        Acceleration including the sensor offset and linear drift.
    """
    n = params.n_samples
    t = np.arange(n) / params.sample_rate
    acc = simulate(params, n, seed=seed)
    acc += np.asarray(params.offset)[None, :] + t[:, None] * np.asarray(params.drift_rate)[None, :]
    t.setflags(write=False)
    acc.setflags(write=False)
    return ColdPlateRecording(
        t=t, acceleration=acc, sample_rate=params.sample_rate, seed=int(seed)
    )
