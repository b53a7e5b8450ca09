"""Noise-generating model of cold-plate vibration (thesis 2-1, Figure 2-1, Listings B.19/20).

From an output-only record ``a`` of three-axis cold-plate acceleration, find ``G_n`` such
that ``G_n`` driven by independent unit-variance white noise, modulated by a periodic
envelope, reproduces the spectrum and the pulse-tube modulation of ``a``::

         G_n = G_n,s_corr M
     s  +---+  s_corr  +-----------+   a   +---+  a_W
    --->| M |--------->| G_n,s_corr|------>| W |----->
        +---+          +-----------+       +---+
                       '------ G_id = W G_n,s_corr -----'

This is the public module: :func:`identify_noise_model` runs the steps below in order and
returns a :class:`NoiseModel` (identified with :class:`NoiseModelSettings`), which
:func:`save_noise_model` / :func:`load_noise_model` write and read (``.npz``). One
function per step, all pure functions of arrays, each in the module of its job:

1. :func:`precondition` - detrend and resample (2-1-2, "Data pre-conditioning").
2. :func:`ident.weighting_filter.output_weighting` - the first-order weighting ``W``.
3. :func:`ident.pomoesp.po_moesp_output_only` - PO-MOESP with past outputs as
   instrument, the order from the singular values (:func:`ident.pomoesp.select_order`),
   innovation model ``(A, K, C, I)``.
4. :func:`ident.weighting_filter.remove_weighting` - Eq. (2-1),
   ``G_n,s_corr = W^{-1} G_id``.
5. :func:`ident.input_noise.inverse_filter` and :func:`ident.input_noise.decorrelate` -
   Eqs. (2-2), (2-3).
6. :func:`ident.envelope.detect_envelope` - the periodic envelope (2-1-3).
7. :func:`ident.noise_generator.generate` (:meth:`NoiseModel.generate`) - artificial
   vibration of any length (Listing B.20).

:func:`reconstruct_input` applies steps 1 and 5 of a finished model to a new record.

Where the rest lives
--------------------
:mod:`ident.noise_generator`
    :class:`NoiseModel`, :class:`NoiseModelSettings` and the generator.
:mod:`ident.noise_model_file`
    :func:`save_noise_model`, :func:`load_noise_model` and the file format.
:mod:`ident.statespace`
    Inverse, series connection and fast simulation of ``(A, B, C, D)`` matrices.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from scipy import signal

from ident.checks import as_signal, positive
from ident.envelope import detect_envelope
from ident.input_noise import decorrelate, inverse_filter
from ident.noise_generator import NoiseModel, NoiseModelSettings
from ident.noise_model_file import load_noise_model, save_noise_model
from ident.pomoesp import po_moesp_output_only
from ident.statespace import simulate
from ident.weighting_filter import output_weighting, remove_weighting

__all__ = [
    "NoiseModel",
    "NoiseModelSettings",
    "identify_noise_model",
    "load_noise_model",
    "precondition",
    "reconstruct_input",
    "save_noise_model",
]


def precondition(
    a: np.ndarray, sample_rate: float, target_rate: float | None = 5e3
) -> tuple[np.ndarray, float]:
    """Detrend and resample the acceleration record (thesis 2-1-2, Listing B.19 l. 61-72).

    Parameters
    ----------
    a : array_like, shape (N, c)
        Acceleration [m/s^2] (already converted from volts).
    sample_rate : float
        Rate of ``a`` [Hz].
    target_rate : float or None
        New rate [Hz] (5 kHz in the thesis); ``None`` keeps the rate.

    Returns
    -------
    a_new : ndarray, shape (N', c)
    rate : float

    Notes
    -----
    A least-squares line is removed per channel (MATLAB ``detrend``), then the record is
    resampled by the rational factor ``p/q`` with a polyphase Kaiser-windowed anti-alias
    FIR (``scipy.signal.resample_poly``, the counterpart of MATLAB ``resample``).
    """
    a = as_signal("a", a)
    fs = positive("sample_rate", sample_rate)
    a = signal.detrend(a, axis=0, type="linear")
    if target_rate is None:
        return a, fs
    target = positive("target_rate", target_rate)
    ratio = Fraction(target / fs).limit_denominator(1000)
    if abs(float(ratio) * fs - target) > 1e-9 * target:
        raise ValueError(f"target_rate {target} is not a simple rational multiple of {fs}")
    if ratio == 1:
        return a, fs
    return signal.resample_poly(a, ratio.numerator, ratio.denominator, axis=0), target


def reconstruct_input(model: NoiseModel, a: np.ndarray, sample_rate: float) -> np.ndarray:
    """The independent input noise of a record: ``s = G_n^{-1} a`` (Eqs. 2-2, 2-3).

    Parameters
    ----------
    model : NoiseModel
    a : array_like, shape (N, 3)
        Acceleration record at ``sample_rate``; pre-conditioned like the identification
        data (detrend, resample to ``model.sample_rate``).
    sample_rate : float

    Returns
    -------
    ndarray, shape (N', 3)
        Enveloped, mutually uncorrelated input noise (thesis Figure 2-4, right).
    """
    if not isinstance(model, NoiseModel):
        raise TypeError(f"model must be a NoiseModel, got {type(model).__name__}")
    a = as_signal("a", a, channels=model.c.shape[0])
    acc, fs = precondition(a, sample_rate, model.sample_rate)
    if abs(fs - model.sample_rate) > 1e-9 * fs:
        raise ValueError(f"a could not be brought to the model rate {model.sample_rate} Hz")
    return inverse_filter((model.a, model.b, model.c, model.d), acc)


def identify_noise_model(
    a: np.ndarray, sample_rate: float, settings: NoiseModelSettings | None = None
) -> NoiseModel:
    """Identify the noise-generating model from a cold-plate record (Listing B.19).

    Parameters
    ----------
    a : array_like, shape (N, 3)
        Acceleration x, y, z [m/s^2] (e.g. 10 s at 20 kHz).
    sample_rate : float
    settings : NoiseModelSettings, optional

    Returns
    -------
    NoiseModel

    Raises
    ------
    ValueError
        On NaN, a wrong number of axes, or a record too short for the envelope (fewer than
        three estimated periods) or for the block rows.
    """
    settings = NoiseModelSettings() if settings is None else settings
    if not isinstance(settings, NoiseModelSettings):
        raise TypeError(f"settings must be NoiseModelSettings, got {type(settings).__name__}")
    a = as_signal("a", a, channels=3)
    fs = positive("sample_rate", sample_rate)
    duration = a.shape[0] / fs
    if duration < 3 * settings.cycle_estimate:
        raise ValueError(
            f"a holds {duration:.3g} s; the envelope needs at least three pulse-tube periods "
            f"(3 x {settings.cycle_estimate} s = {3 * settings.cycle_estimate:.3g} s)"
        )
    acc, fs = precondition(a, fs, settings.target_rate or None)
    if settings.weighting:
        w = output_weighting(
            fs, 3, pole_hz=settings.weight_pole_hz, attenuation_db=settings.weight_attenuation_db
        )
    else:
        w = (np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)), np.eye(3))
    acc_w = simulate(*w, acc)
    ident = po_moesp_output_only(
        acc_w,
        settings.block_rows,
        settings.order,
        max_order=settings.max_order,
        gap_ratio=settings.order_gap_ratio,
    )
    g_id = (ident.a, ident.k, ident.c, np.eye(3))
    g_corr = remove_weighting(g_id, w)
    s_corr = inverse_filter(g_corr, acc)
    s, mixing = decorrelate(s_corr)
    env = detect_envelope(
        s,
        fs,
        hp_order=settings.hp_order,
        hp_cutoff=settings.hp_cutoff,
        hilbert_transition=settings.hilbert_transition,
        hilbert_ripple_db=settings.hilbert_ripple_db,
        cycle_estimate=settings.cycle_estimate,
        min_width=settings.min_peak_width,
        train_fraction=settings.train_fraction,
        max_terms=settings.max_envelope_terms,
        normalise=settings.normalise_envelope,
    )
    a_n, b_n, c_n, d_n = g_corr
    return NoiseModel(
        a=a_n,
        b=b_n @ mixing,
        c=c_n,
        d=d_n @ mixing,
        sample_rate=fs,
        envelope=env,
        mixing=mixing,
        id_order=ident.order,
        singular_values=ident.singular_values,
        settings=settings,
    )
