"""The noise-generating model ``G_n`` and the vibration it generates (thesis 2-1, B.20).

``a = G_n (env * s)``: independent unit-variance white noise ``s``, modulated by the
periodic pulse-tube envelope (thesis 2-1-3), drives ``G_n = G_n,s_corr M`` (Eq. 2-3) and
gives artificial cold-plate acceleration with the spectrum and the modulation of the
record it was identified from.

Classes
-------
NoiseModelSettings
    The settings of :func:`ident.noise_model.identify_noise_model` (defaults:
    Listing B.19); a model records the settings it was identified with.
NoiseModel
    ``G_n`` as ``(A, B, C, D)`` at the model rate, the envelope, ``M``, the identified
    order and singular values; poles, zeros, frequency response, PSD, a
    ``control.StateSpace``, and :meth:`NoiseModel.generate`.

Functions
---------
generate
    Artificial vibration of any length and rate from a seed (Listing B.20).

The identification is in :mod:`ident.noise_model`, the file format in
:mod:`ident.noise_model_file`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
from scipy import linalg, signal

from ident.checks import positive
from ident.envelope import PeriodicEnvelope, evaluate_envelope
from ident.npzfile import check_abcd
from ident.statespace import decay_samples, invert, simulate

__all__ = ["AXES", "NoiseModel", "NoiseModelSettings", "generate"]

#: Output names of the model: cold-plate acceleration along x, y, z.
AXES: tuple[str, str, str] = ("a_x", "a_y", "a_z")


@dataclass(frozen=True)
class NoiseModelSettings:
    """Settings of :func:`ident.noise_model.identify_noise_model` (defaults: Listing B.19).

    Attributes
    ----------
    target_rate : float
        Resampling rate [Hz] (5 kHz); 0 keeps the record's rate.
    weighting : bool
        Apply the output weighting ``W`` (``b.weighting``).
    weight_pole_hz, weight_attenuation_db : float
        ``W`` passband edge (100 Hz) and high-frequency attenuation (25 dB).
    block_rows : int
        PO-MOESP block rows ``s``. The thesis used 75; the default is 250 (50 ms at
        5 kHz) because the innovation predictor must remember the low-frequency
        resonances: the slowest transmission zeros of the reference process decay at
        ~56 1/s (time constant 18 ms = 90 samples), and with ``s = 75`` the finite-past
        Kalman estimate leaves 6-7 dB errors in the 10-12 Hz third-octave bands, against
        about 2 dB with ``s = 250``.
    order : int or None
        Order of ``G_id``; ``None`` selects it from the singular values.
    max_order : int
        Largest automatic order.
    order_gap_ratio : float
        See :func:`ident.pomoesp.select_order`.
    hp_order, hp_cutoff : int, float
        Envelope high-pass (8th order, 30 Hz).
    hilbert_transition, hilbert_ripple_db : float
        Hilbert FIR (6 Hz, 1 dB).
    cycle_estimate, min_peak_width : float
        Envelope period search (0.7 s, 0.05 s).
    train_fraction : float
        Envelope training fraction (2/3).
    max_envelope_terms : int
        Largest number of Fourier terms tried (200).
    normalise_envelope : bool
        Scale the envelope to unit mean square (see
        :func:`ident.envelope.fit_periodic_envelope`).
    """

    target_rate: float = 5e3
    weighting: bool = True
    weight_pole_hz: float = 100.0
    weight_attenuation_db: float = 25.0
    block_rows: int = 250
    order: int | None = None
    max_order: int = 40
    order_gap_ratio: float = 0.7
    hp_order: int = 8
    hp_cutoff: float = 30.0
    hilbert_transition: float = 6.0
    hilbert_ripple_db: float = 1.0
    cycle_estimate: float = 0.7
    min_peak_width: float = 0.05
    train_fraction: float = 2 / 3
    max_envelope_terms: int = 200
    normalise_envelope: bool = True

    def __post_init__(self) -> None:
        for name in (
            "weight_pole_hz",
            "weight_attenuation_db",
            "hp_cutoff",
            "hilbert_transition",
            "hilbert_ripple_db",
            "cycle_estimate",
            "min_peak_width",
            "order_gap_ratio",
        ):
            positive(name, getattr(self, name))
        if not (np.isfinite(self.target_rate) and self.target_rate >= 0):
            raise ValueError(
                f"target_rate must be >= 0 (0 keeps the rate), got {self.target_rate}"
            )
        for name in ("block_rows", "max_order", "hp_order", "max_envelope_terms"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
        if self.order is not None and (int(self.order) != self.order or self.order < 1):
            raise ValueError(f"order must be None or a positive integer, got {self.order}")
        if not 0 < self.train_fraction < 1:
            raise ValueError(f"train_fraction must lie in (0, 1), got {self.train_fraction}")
        for name in ("weighting", "normalise_envelope"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name} must be a bool, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class NoiseModel:
    """The identified noise-generating model ``G_n`` and the periodic envelope.

    ``a = G_n (env * s)`` with ``s`` independent unit-variance white noise: the
    artificial cold-plate vibration of Listing B.20 (:meth:`generate`).

    Attributes
    ----------
    a, b, c, d : ndarray
        Discrete state-space matrices of ``G_n = G_n,s_corr M`` (Eq. 2-3); inputs
        ``s1..s3``, outputs ``a_x, a_y, a_z`` [m/s^2].
    sample_rate : float
        Rate of the model [Hz].
    envelope : PeriodicEnvelope
        Envelope per input channel of ``s``.
    mixing : ndarray, shape (3, 3)
        ``M`` of Eq. (2-3).
    id_order : int
        Order of ``G_id`` (PO-MOESP); the order of ``G_n`` adds the states of ``W``.
    singular_values : ndarray
        Singular values the order was selected from (thesis Figure 2-2).
    settings : NoiseModelSettings
    output_names, output_units : tuple of str
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    sample_rate: float
    envelope: PeriodicEnvelope
    mixing: np.ndarray
    id_order: int
    singular_values: np.ndarray
    settings: NoiseModelSettings = field(default_factory=NoiseModelSettings)
    output_names: tuple[str, ...] = AXES
    output_units: tuple[str, ...] = ("m/s^2",) * 3

    def __post_init__(self) -> None:
        a, b, c, d = check_abcd(self.a, self.b, self.c, self.d)
        if b.shape[1] != c.shape[0]:
            raise ValueError(f"G_n must be square, got {c.shape[0]} outputs, {b.shape[1]} inputs")
        if self.envelope.coefficients.shape[0] != b.shape[1]:
            raise ValueError("the envelope needs one channel per model input")
        positive("sample_rate", self.sample_rate)
        arrays = {"a": a, "b": b, "c": c, "d": d}
        arrays["mixing"] = np.array(self.mixing, dtype=float)
        arrays["singular_values"] = np.array(self.singular_values, dtype=float)
        for name, value in arrays.items():
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} contains NaN or inf")
            value = value.copy()
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if len(self.output_names) != c.shape[0] or len(self.output_units) != c.shape[0]:
            raise ValueError("output_names and output_units need one entry per output")

    @property
    def order(self) -> int:
        """States of ``G_n``."""
        return self.a.shape[0]

    @property
    def period(self) -> float:
        """Envelope period [s]."""
        return self.envelope.period

    def poles(self) -> np.ndarray:
        """Poles of ``G_n`` (eigenvalues of ``A``)."""
        return np.linalg.eigvals(self.a)

    def zeros(self) -> np.ndarray:
        """Transmission zeros of ``G_n`` (poles of its inverse)."""
        return np.linalg.eigvals(invert(self.a, self.b, self.c, self.d)[0])

    def frequency_response(self, f: object) -> np.ndarray:
        """``G_n(exp(j 2 pi f / fs))``, shape ``(len(f), 3, 3)``."""
        f = np.atleast_1d(np.asarray(f, dtype=float))
        z = np.exp(2j * np.pi * f / self.sample_rate)
        eye = np.eye(self.order)
        return np.stack([self.c @ linalg.solve(zk * eye - self.a, self.b) + self.d for zk in z])

    def psd(self, f: object) -> np.ndarray:
        """Time-averaged one-sided PSD per output [(m/s^2)^2/Hz], shape ``(len(f), 3)``.

        ``(2/fs) G_n diag(mean env^2) G_n^H``, the spectrum :meth:`generate` produces.
        """
        g = self.frequency_response(f)
        mean_sq = self.envelope.mean_square
        csd = (g * mean_sq[None, None, :]) @ np.conj(np.swapaxes(g, 1, 2))
        return (2.0 / self.sample_rate) * np.real(np.diagonal(csd, axis1=1, axis2=2))

    def state_space(self) -> Any:
        """``G_n`` as a discrete ``control.StateSpace`` with named inputs and outputs."""
        import control  # a project dependency; only this conversion needs it

        return control.ss(
            self.a,
            self.b,
            self.c,
            self.d,
            1.0 / self.sample_rate,
            inputs=[f"s{i + 1}" for i in range(self.b.shape[1])],
            outputs=list(self.output_names),
            name="cold_plate_noise_model",
        )

    def generate(
        self,
        n_samples: int,
        *,
        seed: int,
        start_time: float = 0.0,
        sample_rate: float | None = None,
    ) -> np.ndarray:
        """Artificial cold-plate vibration; see :func:`generate`."""
        return generate(self, n_samples, seed=seed, start_time=start_time, sample_rate=sample_rate)


def generate(
    model: NoiseModel,
    n_samples: int,
    *,
    seed: int,
    start_time: float = 0.0,
    sample_rate: float | None = None,
) -> np.ndarray:
    """Artificial cold-plate vibration of any length (Listing B.20).

    Parameters
    ----------
    model : NoiseModel
    n_samples : int
        Number of samples to return (at ``sample_rate``).
    seed : int
        Seed of ``numpy.random.default_rng`` (same seed, same sequence).
    start_time : float
        Time [s] of the first sample on the envelope's clock.
    sample_rate : float, optional
        Rate of the result [Hz]; default ``model.sample_rate``. Another rate (e.g. the
        1 kHz of the experiments or the 10 kHz of the converters) is reached by polyphase
        resampling of the model-rate sequence; the model has no content above
        ``model.sample_rate / 2``.

    Returns
    -------
    ndarray, shape (n_samples, 3)
        Acceleration [m/s^2].

    Notes
    -----
    Unit white noise times the envelope drives ``G_n``. As in Listing B.20, which simulates
    two extra periods and keeps the end, the filter first runs through a burn-in (until
    its slowest pole has decayed to 1e-9) so the output has no start-up transient. When
    resampling, a margin of model-rate samples on both sides keeps the resampler's edge
    effects out of the result.
    """
    if not isinstance(model, NoiseModel):
        raise TypeError(f"model must be a NoiseModel, got {type(model).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    if isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples}")
    n_samples = int(n_samples)
    fs = model.sample_rate
    rate = fs if sample_rate is None else positive("sample_rate", sample_rate)
    ratio = Fraction(rate / fs).limit_denominator(1000)
    if abs(float(ratio) * fs - rate) > 1e-9 * rate:
        raise ValueError(f"sample_rate {rate} is not a simple rational multiple of {fs}")
    margin = 0 if ratio == 1 else 20 * max(ratio.numerator, ratio.denominator)
    n_model = int(np.ceil(n_samples / float(ratio))) + 2 * margin
    burn = decay_samples(model.a)
    rng = np.random.default_rng(seed)
    t = float(start_time) - margin / fs + np.arange(-burn, n_model) / fs
    u = rng.standard_normal((t.size, model.b.shape[1]))
    u *= evaluate_envelope(model.envelope.coefficients, model.envelope.period, t)
    del t  # long runs: keep the peak memory near two sequences (input and output)
    y = simulate(model.a, model.b, model.c, model.d, u)[burn:]
    if ratio == 1:
        return y
    y = signal.resample_poly(y, ratio.numerator, ratio.denominator, axis=0)
    skip = round(margin * float(ratio))
    return y[skip : skip + n_samples]
