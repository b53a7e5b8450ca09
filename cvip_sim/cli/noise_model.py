"""``cvip-sim noise-model``: identify the cold-plate noise model and score it (thesis 2-1).

Records a fresh synthetic cold-plate "measurement" from the reference process
(:mod:`cvip_sim.experiments.coldplate`, 10 s at 20 kHz), runs the identification pipeline
of Listing
B.19 (:func:`ident.noise_model.identify_noise_model`), and prints the acceptance figures:
third-octave band errors of 60 s of artificial vibration against the true spectrum, the
envelope period and shape, the cross-correlation of the decorrelated inputs, stability and
minimum phase, and the effect of the output weighting below 100 Hz.

Examples
--------
::

    cvip-sim noise-model                       # seed 0, nothing written
    cvip-sim noise-model --seed 3 --out cold_plate_noise_model.npz
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace

import numpy as np
from scipy import signal

from cvip_sim.experiments import coldplate
from ident import noise_model as nm

__all__ = [
    "Scores",
    "band_errors_db",
    "envelope_shape_vaf",
    "lf_band_rms_error",
    "max_cross_correlation",
    "register",
    "run",
    "score_model",
    "third_octave_centres",
]


def third_octave_centres(f_lo: float = 10.0, f_hi: float = 2000.0) -> np.ndarray:
    """Base-10 third-octave centres ``10**(k/10)`` (IEC 61260) within ``[f_lo, f_hi]``.

    The nominal 2 kHz band is centred at 1995 Hz, so ``f_hi`` is matched with a 2 %
    tolerance; band edges are ``fc * 10**(+-1/20)``.
    """
    k = np.arange(np.ceil(10 * np.log10(f_lo) - 1e-9), np.floor(10 * np.log10(f_hi * 1.02)) + 1)
    return 10.0 ** (k / 10)


def band_errors_db(
    x: np.ndarray,
    sample_rate: float,
    params: coldplate.ColdPlateParams = coldplate.DEFAULT_PARAMS,
    *,
    f_lo: float = 10.0,
    f_hi: float = 2000.0,
    resolution: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD of ``x`` against the true PSD, averaged per third-octave band, in dB.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Acceleration [m/s^2].
    sample_rate : float
    params : ColdPlateParams
        The reference process whose :func:`cvip_sim.experiments.coldplate.true_psd` is the truth.
    f_lo, f_hi : float
        Band centres considered.
    resolution : float
        Welch frequency resolution [Hz] (Hann window, 50 % overlap).

    Returns
    -------
    centres : ndarray, shape (B,)
    errors : ndarray, shape (B, 3)
        ``10 log10(mean_band(Welch) / mean_band(true))`` per band and axis.
    """
    nperseg = round(sample_rate / resolution)
    if x.shape[0] < 2 * nperseg:
        raise ValueError(f"x needs at least {2 * nperseg} samples for {resolution} Hz bins")
    f, p = signal.welch(x, fs=sample_rate, nperseg=nperseg, axis=0)
    centres = third_octave_centres(f_lo, f_hi)
    truth = coldplate.true_psd(f[f <= params.sample_rate / 2], params)
    errors = np.empty((centres.size, x.shape[1]))
    for i, fc in enumerate(centres):
        sel = (f >= fc * 10 ** (-1 / 20)) & (f < fc * 10 ** (1 / 20))
        errors[i] = 10 * np.log10(p[sel].mean(axis=0) / truth[sel].mean(axis=0))
    return centres, errors


def envelope_shape_vaf(
    model: nm.NoiseModel,
    params: coldplate.ColdPlateParams = coldplate.DEFAULT_PARAMS,
    duration: float | None = None,
) -> np.ndarray:
    """VAF [%] of the identified envelope per channel against the true envelope.

    Both have unit mean square; they are compared over the measurement span
    (``params.duration``, or ``duration``) on the model's sample grid.
    """
    duration = params.duration if duration is None else duration
    t = np.arange(round(duration * model.sample_rate)) / model.sample_rate
    truth = coldplate.true_envelope(t, params)
    est = model.envelope(t)
    return 100.0 * (1.0 - np.var(est - truth[:, None], axis=0) / np.var(truth))


def max_cross_correlation(s: np.ndarray, max_lag: int = 500) -> float:
    """Largest ``|R_ij(tau)|``, ``i != j``, ``|tau| <= max_lag``, of the normalised channels.

    The unbiased cross-correlation of channels scaled to unit standard deviation, as
    plotted in thesis Figure 2-4 (Listing B.19 l. 279-292).
    """
    x = (s - s.mean(axis=0)) / s.std(axis=0)
    n, c = x.shape
    nfft = int(2 ** np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(x, n=nfft, axis=0)
    norm = n - np.abs(np.arange(-max_lag, max_lag + 1))
    worst = 0.0
    for i in range(c):
        for j in range(i + 1, c):
            r = np.fft.irfft(np.conj(spec[:, i]) * spec[:, j], n=nfft)
            lags = np.concatenate([r[-max_lag:], r[: max_lag + 1]]) / norm
            worst = max(worst, float(np.max(np.abs(lags))))
    return worst


@dataclass(frozen=True)
class Scores:
    """Acceptance figures of an identified model against the reference process."""

    band_centres: np.ndarray
    band_errors_db: np.ndarray
    period: float
    period_error_pct: float
    envelope_vaf: np.ndarray
    max_cross_correlation: float
    max_pole: float
    max_zero: float
    lf_rms_error_db: float


def lf_band_rms_error(
    model: nm.NoiseModel, params: coldplate.ColdPlateParams = coldplate.DEFAULT_PARAMS
) -> float:
    """RMS over the 10-100 Hz third-octave bands of the model-vs-true PSD error [dB].

    Uses the model's exact spectrum (:meth:`ident.noise_model.NoiseModel.psd`, no Welch
    noise), so it measures what the output weighting is for (thesis Figure 2-3).
    """
    centres = third_octave_centres(10.0, 100.0)
    errs = []
    for fc in centres:
        f = np.linspace(fc * 10 ** (-1 / 20), fc * 10 ** (1 / 20), 40)
        errs.append(
            10 * np.log10(model.psd(f).mean(axis=0) / coldplate.true_psd(f, params).mean(axis=0))
        )
    return float(np.sqrt(np.mean(np.square(errs))))


def score_model(
    model: nm.NoiseModel,
    recording: coldplate.ColdPlateRecording,
    params: coldplate.ColdPlateParams = coldplate.DEFAULT_PARAMS,
    *,
    seed: int,
    duration: float = 60.0,
) -> Scores:
    """All acceptance figures for ``model`` identified from ``recording``.

    ``duration`` seconds of artificial vibration (seeded with ``seed``) are generated for
    the spectral comparison; the decorrelated inputs are reconstructed from the recording.
    """
    x = model.generate(round(duration * model.sample_rate), seed=seed)
    centres, errors = band_errors_db(x, model.sample_rate, params)
    s = nm.reconstruct_input(model, recording.acceleration, recording.sample_rate)
    return Scores(
        band_centres=centres,
        band_errors_db=errors,
        period=model.period,
        period_error_pct=100.0 * (model.period / params.envelope_period - 1.0),
        envelope_vaf=envelope_shape_vaf(model, params),
        max_cross_correlation=max_cross_correlation(s),
        max_pole=float(np.max(np.abs(model.poles()))),
        max_zero=float(np.max(np.abs(model.zeros()))),
        lf_rms_error_db=lf_band_rms_error(model, params),
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``noise-model`` subcommand."""
    parser = subparsers.add_parser(
        "noise-model",
        help="identify the cold-plate noise-generating model and print its scores",
        description=(
            "Record 10 s of synthetic cold-plate vibration from the reference process, "
            "identify the noise-generating model (thesis 2-1, Listing B.19) and score it "
            "against the known truth."
        ),
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the measurement")
    parser.add_argument(
        "--out", default=None, metavar="FILE", help="write the model to FILE (.npz)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the pipeline and print the acceptance figures; returns 0."""
    params = coldplate.DEFAULT_PARAMS
    rec = coldplate.record(params, seed=args.seed)
    settings = nm.NoiseModelSettings()
    model = nm.identify_noise_model(rec.acceleration, rec.sample_rate, settings)
    sc = score_model(model, rec, params, seed=args.seed + 1)
    plain = nm.identify_noise_model(
        rec.acceleration, rec.sample_rate, replace(settings, weighting=False)
    )
    plain_lf = lf_band_rms_error(plain, params)

    print(f"measurement: seed {args.seed}, {params.duration:g} s at {params.sample_rate:g} Hz")
    print(
        f"model: G_id order {model.id_order}, G_n order {model.order}, "
        f"{model.sample_rate:g} Hz, block rows {settings.block_rows}"
    )
    print("third-octave error of 60 s artificial vibration vs true PSD [dB]  (x, y, z)")
    for fc, err in zip(sc.band_centres, sc.band_errors_db, strict=True):
        print(f"  {fc:7.1f} Hz  {err[0]:+6.2f} {err[1]:+6.2f} {err[2]:+6.2f}")
    print(f"  worst |error| {np.max(np.abs(sc.band_errors_db)):.2f} dB (tolerance 3 dB)")
    print(
        f"envelope period {sc.period:.4f} s (true {params.envelope_period:.4f} s, "
        f"error {sc.period_error_pct:+.3f} %), orders {model.envelope.orders}"
    )
    print("envelope shape VAF vs truth [%]: " + ", ".join(f"{v:.2f}" for v in sc.envelope_vaf))
    print(f"max cross-correlation of decorrelated inputs: {sc.max_cross_correlation:.4f}")
    print(f"max |pole| {sc.max_pole:.5f}, max |zero| {sc.max_zero:.5f} (both < 1 required)")
    print(
        f"10-100 Hz band RMS error of the model PSD: {sc.lf_rms_error_db:.2f} dB with W, "
        f"{plain_lf:.2f} dB without (G_id order {plain.id_order})"
    )
    if args.out:
        path = nm.save_noise_model(model, args.out)
        print(f"wrote {path}")
    return 0
