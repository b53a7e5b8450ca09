"""Noise-generating model of cold-plate vibration (thesis 2-1, Figure 2-1, Listings B.19/20).

From an output-only record ``a`` of three-axis cold-plate acceleration, find ``G_n`` such
that ``G_n`` driven by independent unit-variance white noise, modulated by a periodic
envelope, reproduces the spectrum and the pulse-tube modulation of ``a``::

         G_n = G_n,s_corr M
     s  +---+  s_corr  +-----------+   a   +---+  a_W
    --->| M |--------->| G_n,s_corr|------>| W |----->
        +---+          +-----------+       +---+
                       '------ G_id = W G_n,s_corr -----'

One function per step, all pure functions of arrays:

1. :func:`precondition` - detrend and resample (2-1-2, "Data pre-conditioning").
2. :func:`output_weighting` - the first-order weighting ``W`` per channel.
3. :func:`po_moesp_output_only` - PO-MOESP with past outputs as instrument, the order
   from the singular values (:func:`select_order`), innovation model ``(A, K, C, I)``.
4. :func:`remove_weighting` - Eq. (2-1), ``G_n,s_corr = W^{-1} G_id``.
5. :func:`inverse_filter` and :func:`decorrelate` - Eqs. (2-2), (2-3).
6. :func:`ident.envelope.detect_envelope` - the periodic envelope (2-1-3).
7. :func:`generate` - artificial vibration of any length (Listing B.20).

:func:`identify_noise_model` runs them in order and returns a :class:`NoiseModel`, which
:func:`save_noise_model` / :func:`load_noise_model` write and read (``.npz``).

The PO-MOESP core is :func:`ident.po_moesp` with an input of zero columns (it returns the
Kalman gain ``K`` that ``dmodpo`` gives in Listing B.19 line 175, which Eqs. 2-1/2-2 need);
this module adds the order selection from the singular values, the per-channel scaling,
and the refusal of models that are unstable or not invertible.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
from scipy import linalg, signal

from ident.envelope import PeriodicEnvelope, detect_envelope, evaluate_envelope
from ident.hankel import hankel_gramian
from ident.npzfile import Matrices, check_abcd, npz_path, read_npz, write_npz_atomic

__all__ = [
    "NoiseModel",
    "NoiseModelSettings",
    "OutputOnlyModel",
    "candidate_orders",
    "decorrelate",
    "generate",
    "identify_noise_model",
    "inverse_filter",
    "invert",
    "load_noise_model",
    "output_only_singular_values",
    "output_weighting",
    "po_moesp_output_only",
    "precondition",
    "reconstruct_input",
    "remove_weighting",
    "save_noise_model",
    "select_order",
    "simulate",
]

AXES: tuple[str, str, str] = ("a_x", "a_y", "a_z")
_FORMAT_VERSION = 1

#: A discrete state-space system as ``(A, B, C, D)`` matrices.


def _as_signal(name: str, value: object, *, channels: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] == 0:
        raise ValueError(f"{name} must be an (N, channels) array, got shape {arr.shape}")
    if channels is not None and arr.shape[1] != channels:
        raise ValueError(
            f"{name} must have {channels} columns (axes x, y, z), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} contains NaN or inf (first at sample {bad[0]}, column {bad[1]})")
    return arr


def _positive(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}") from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value}")
    return value


# ---------------------------------------------------------------------------------------
# State-space helpers (plain matrices; python-control is only used by NoiseModel.state_space)
# ---------------------------------------------------------------------------------------


def invert(a: object, b: object, c: object, d: object) -> Matrices:
    """Inverse of a square state-space system with invertible ``D``.

    Returns ``(A - B D^{-1} C, B D^{-1}, -D^{-1} C, D^{-1})``; its poles are the
    transmission zeros of the system, so the inverse is stable iff the system is minimum
    phase. ``D^{-1}`` is applied by LU solves, not formed from ``pinv``.
    """
    a, b, c, d = check_abcd(a, b, c, d)
    if d.shape[0] != d.shape[1]:
        raise ValueError(f"only square systems can be inverted, D has shape {d.shape}")
    lu = linalg.lu_factor(d)
    if np.min(np.abs(np.diag(lu[0]))) <= np.finfo(float).eps * np.abs(d).max() * d.shape[0]:
        raise ValueError("D is singular: the system has no proper inverse")
    d_inv_c = linalg.lu_solve(lu, c)
    d_inv = linalg.lu_solve(lu, np.eye(d.shape[0]))
    return a - b @ d_inv_c, b @ d_inv, -d_inv_c, d_inv


def _series(first: Matrices, second: Matrices) -> Matrices:
    """``second * first``: the output of ``first`` drives ``second``."""
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.block([[a1, np.zeros((n1, n2))], [b2 @ c1, a2]])
    b = np.vstack([b1, b2 @ d1])
    c = np.hstack([d2 @ c1, c2])
    return a, b, c, d2 @ d1


def simulate(a: object, b: object, c: object, d: object, u: np.ndarray) -> np.ndarray:
    """Response of ``x+ = A x + B u, y = C x + D u`` from ``x_0 = 0``, shape ``(N, p)``.

    Parameters
    ----------
    a, b, c, d : array_like
        Discrete state-space matrices.
    u : array_like, shape (N, m)

    Returns
    -------
    ndarray, shape (N, p)

    Notes
    -----
    In modal coordinates :math:`A = V\\Lambda V^{-1}` every state is a first-order
    recursion run by ``scipy.signal.lfilter`` (compiled), one mode at a time so memory
    stays at ``O(N (m + p))``; conjugate pairs are run once. When ``V`` is badly
    conditioned (near-defective ``A``, where modal coordinates lose accuracy) the plain
    recursion is used instead, which is exact but slower.
    """
    a, b, c, d = check_abcd(a, b, c, d)
    u = _as_signal("u", u, channels=b.shape[1])
    n = a.shape[0]
    y = u @ d.T
    if n == 0:
        return y
    lam, vec = linalg.eig(a)
    if np.linalg.cond(vec) > 1e6:
        x = np.zeros(n)
        out = np.empty((u.shape[0], c.shape[0]))
        for k in range(u.shape[0]):
            out[k] = c @ x
            x = a @ x + b @ u[k]
        return y + out
    bm = linalg.solve(vec, b.astype(complex))
    cm = c @ vec
    # One mode of each conjugate pair is run; the pair contributes twice its real part.
    keep, factor = [], []
    done = np.zeros(n, dtype=bool)
    for i in range(n):
        if done[i]:
            continue
        done[i] = True
        weight = 1.0
        if abs(lam[i].imag) > 0:
            tol = 1e-10 * (1 + abs(lam[i]))
            mate = np.flatnonzero(~done & (np.abs(lam - np.conj(lam[i])) < tol))
            if mate.size:
                done[mate[0]] = True
                weight = 2.0
        keep.append(i)
        factor.append(weight)
    lam, bm = lam[keep], bm[keep]
    cm = cm[:, keep] * np.asarray(factor)[None, :]
    state = np.zeros(len(keep), dtype=complex)
    for lo in range(0, u.shape[0], 1 << 15):
        drive = u[lo : lo + (1 << 15)] @ bm.T  # (chunk, modes)
        xs = np.empty_like(drive)
        for j in range(lam.size):
            # x_{k+1} = lam x_k + drive_k, output uses x_k: filter 1/(z - lam).
            # Transposed direct form: zi is x at the chunk start, zf the next state.
            xs[:, j], zf = signal.lfilter([0.0, 1.0], [1.0, -lam[j]], drive[:, j], zi=[state[j]])
            state[j] = zf[0]
        y[lo : lo + (1 << 15)] += np.real(xs @ cm.T)
    return y


def _decay_samples(a: np.ndarray, tol: float = 1e-9) -> int:
    rho = np.max(np.abs(np.linalg.eigvals(a))) if a.size else 0.0
    if rho >= 1:
        raise ValueError(f"the model is not stable (spectral radius {rho:.6f})")
    if rho == 0:
        return 1
    return int(np.ceil(np.log(tol) / np.log(rho)))


# ---------------------------------------------------------------------------------------
# 1. Pre-conditioning
# ---------------------------------------------------------------------------------------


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
    a = _as_signal("a", a)
    fs = _positive("sample_rate", sample_rate)
    a = signal.detrend(a, axis=0, type="linear")
    if target_rate is None:
        return a, fs
    target = _positive("target_rate", target_rate)
    ratio = Fraction(target / fs).limit_denominator(1000)
    if abs(float(ratio) * fs - target) > 1e-9 * target:
        raise ValueError(f"target_rate {target} is not a simple rational multiple of {fs}")
    if ratio == 1:
        return a, fs
    return signal.resample_poly(a, ratio.numerator, ratio.denominator, axis=0), target


# ---------------------------------------------------------------------------------------
# 2. Output weighting
# ---------------------------------------------------------------------------------------


def output_weighting(
    sample_rate: float,
    n_channels: int = 3,
    *,
    pole_hz: float = 100.0,
    attenuation_db: float = 25.0,
) -> Matrices:
    """The diagonal first-order output weighting ``W`` (Listing B.19 l. 74-88).

    Parameters
    ----------
    sample_rate : float
    n_channels : int
    pole_hz : float
        Passband edge (pole) [Hz]: 100 Hz in the thesis.
    attenuation_db : float
        Attenuation at high frequency [dB]: 25 dB, so the zero sits at
        ``pole_hz * 10**(attenuation_db / 20)`` (1.78 kHz), just below the Nyquist frequency.

    Returns
    -------
    (A, B, C, D) : tuple of ndarray
        Discrete, ``n_channels`` states, unit gain at DC and exactly ``-attenuation_db``
        at the Nyquist frequency.

    Notes
    -----
    :math:`W(s) = \\frac{\\omega_p}{\\omega_z}\\frac{s + \\omega_z}{s + \\omega_p}`. The
    thesis discretises with ``c2d`` (zero-order hold); at 5 kHz that puts the zero at
    ``z = -1.10``, outside the unit circle, so ``W^{-1}`` in Eq. (2-1) would be unstable.
    The bilinear map keeps the zero inside (``z = -0.06``) and the filter minimum phase; it
    is prewarped at the pole so the passband edge stays at ``pole_hz``.
    """
    fs = _positive("sample_rate", sample_rate)
    pole_hz = _positive("pole_hz", pole_hz)
    attenuation_db = _positive("attenuation_db", attenuation_db)
    if int(n_channels) != n_channels or n_channels < 1:
        raise ValueError(f"n_channels must be a positive integer, got {n_channels}")
    if pole_hz >= fs / 2:
        raise ValueError(f"pole_hz must be below the Nyquist frequency {fs / 2}, got {pole_hz}")
    wp = 2 * fs * np.tan(np.pi * pole_hz / fs)
    wz = wp * 10 ** (attenuation_db / 20)
    bz, az = signal.bilinear([wp / wz, wp], [1.0, wp], fs=fs)
    aw, bw, cw, dw = signal.tf2ss(bz, az)
    eye = np.eye(int(n_channels))
    return aw.item() * eye, bw.item() * eye, cw.item() * eye, dw.item() * eye


# ---------------------------------------------------------------------------------------
# 3. Output-only PO-MOESP
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OutputOnlyModel:
    """Innovation model ``x+ = A x + K e, y = C x + e`` from output-only PO-MOESP.

    Attributes
    ----------
    a, c, k : ndarray
        State-space matrices (physical output units).
    noise_cov : ndarray, shape (l, l)
        Covariance of the innovation ``e``.
    singular_values : ndarray, shape (s l,)
        Singular values of ``R_32`` (thesis Figure 2-2), outputs scaled to unit variance.
    order : int
    block_rows : int
    """

    a: np.ndarray
    c: np.ndarray
    k: np.ndarray
    noise_cov: np.ndarray
    singular_values: np.ndarray
    order: int
    block_rows: int


def candidate_orders(
    singular_values: np.ndarray, max_order: int, gap_ratio: float = 0.7
) -> list[int]:
    """Orders at which the singular values show a near-largest gap, highest first.

    Parameters
    ----------
    singular_values : array_like, shape (q,)
        Descending singular values (thesis Figure 2-2).
    max_order : int
        Largest order considered.
    gap_ratio : float
        A gap counts if it is at least this fraction of the largest one.

    Returns
    -------
    list of int
        Every ``n <= max_order`` with
        :math:`\\log(\\sigma_n/\\sigma_{n+1}) \\ge \rho \\max_m \\log(\\sigma_m/\\sigma_{m+1})`,
        in descending order.

    Notes
    -----
    Output-only singular values have no clear noise floor: they decay gradually after the
    "signal" ones, often in steps (Figure 2-2). The single largest gap is fragile (on the
    reference process it is at 8 or at 14 depending on the realisation, and 8 misses the
    low-frequency resonances by 12 dB), while one step too many only costs states; hence
    the highest of the nearly-largest gaps comes first.
    """
    sv = np.asarray(singular_values, dtype=float)
    if sv.ndim != 1 or sv.size < 2 or np.any(sv < 0) or np.any(np.diff(sv) > 0):
        raise ValueError("singular_values must be a descending 1-D array of length >= 2")
    if isinstance(max_order, bool) or int(max_order) != max_order or max_order < 1:
        raise ValueError(f"max_order must be a positive integer, got {max_order}")
    if not 0 < gap_ratio <= 1:
        raise ValueError(f"gap_ratio must lie in (0, 1], got {gap_ratio}")
    top = min(int(max_order), sv.size - 1)
    floor = np.finfo(float).tiny
    gaps = np.log(np.maximum(sv[:top], floor)) - np.log(np.maximum(sv[1 : top + 1], floor))
    return [int(i) + 1 for i in np.flatnonzero(gaps >= gap_ratio * gaps.max())[::-1]]


def select_order(singular_values: np.ndarray, max_order: int, gap_ratio: float = 0.7) -> int:
    """The first of :func:`candidate_orders`: the highest order with a near-largest gap."""
    return candidate_orders(singular_values, max_order, gap_ratio)[0]


def output_only_singular_values(y: np.ndarray, s: int) -> np.ndarray:
    """Singular values of ``R_32`` for output-only PO-MOESP (``dordpo``, Figure 2-2).

    Parameters
    ----------
    y : array_like, shape (N, l)
    s : int
        Block rows of past and future.

    Returns
    -------
    ndarray, shape (s l,)

    Notes
    -----
    With the Cholesky factor ``L`` of the Gramian of ``[Y_p; Y_f]``
    (:func:`ident.hankel.hankel_gramian`, no Hankel matrix formed), ``L_21 Q_1 = Y_f/Y_p``
    and its singular values are those of the projection whose column space is the
    extended observability matrix.
    """
    y = _as_signal("y", y)
    if isinstance(s, bool) or int(s) != s or s < 2:
        raise ValueError(f"s must be an integer >= 2, got {s}")
    s = int(s)
    sl = s * y.shape[1]
    gram = hankel_gramian(y - y.mean(axis=0), 2 * s) / (y.shape[0] - 2 * s + 1)
    try:
        lower = linalg.cholesky(gram, lower=True)
    except linalg.LinAlgError:
        raise ValueError(
            "the Gramian of the output Hankel matrix is not positive definite: the outputs "
            "are linearly dependent or s is too large for the data"
        ) from None
    return linalg.svd(lower[sl:, :sl], compute_uv=False)


def _innovation_model(yn: np.ndarray, s: int, n: int) -> Matrices:
    from ident.pomoesp import po_moesp
    from ident.shift import StabilityWarning

    with warnings.catch_warnings():
        warnings.simplefilter("error", StabilityWarning)
        try:
            res = po_moesp(np.zeros((yn.shape[0], 0)), yn, s, n)
        except StabilityWarning as exc:
            raise ValueError(f"order {n}: {exc}") from None
    a, c, k = res.A, res.C, res.K
    rho_a = np.max(np.abs(np.linalg.eigvals(a)))
    rho = np.max(np.abs(np.linalg.eigvals(a - k @ c)))
    if rho_a >= 1 or rho >= 1:
        raise ValueError(
            f"order {n}: the innovation model is not stable and minimum phase (spectral "
            f"radius of A {rho_a:.4f}, of A - K C {rho:.4f})"
        )
    return a, c, k, res.innovation_cov


def po_moesp_output_only(
    y: np.ndarray,
    s: int,
    order: int | None = None,
    *,
    max_order: int | None = None,
    gap_ratio: float = 0.7,
) -> OutputOnlyModel:
    """Output-only PO-MOESP: innovation model of a stationary sequence (Listing B.19 l.145-182).

    Parameters
    ----------
    y : array_like, shape (N, l)
        Output sequence.
    s : int
        Block rows of the past and of the future Hankel matrix.
    order : int, optional
        Model order. By default the orders of :func:`candidate_orders` are tried, highest
        first, and the first that gives a stable model with a stable predictor is kept
        (a model that is not both cannot serve Eq. 2-2).
    max_order : int, optional
        Upper bound for the automatic order (default ``s l // 2``).
    gap_ratio : float
        See :func:`candidate_orders`.

    Returns
    -------
    OutputOnlyModel

    Raises
    ------
    ValueError
        On too short data, or when the model of the given order (or of every candidate
        order) is not stable or its predictor ``A - K C`` is not stable (not invertible,
        so Eq. 2-2 would diverge); the message lists the spectral radii.

    Notes
    -----
    Each channel is scaled to unit variance (so nothing depends on the units), the order
    is chosen from :func:`output_only_singular_values`, and ``(A, C, K)`` come from
    :func:`ident.po_moesp` with an input of zero columns: ``(A, C)`` by shift invariance of
    the estimated observability matrix and ``K`` from the Riccati equation of the
    state-sequence residual covariances (the ``dordpo``/``dmodpo`` pair of the thesis).
    The scaling is undone on the result: ``C <- S C``, ``K <- K S^{-1}``.

    References
    ----------
    M. Verhaegen, Automatica 30(1), 1994; P. van Overschee, B. De Moor, "Subspace
    Identification for Linear Systems", 1996; thesis 2-1-2.
    """
    y = _as_signal("y", y)
    if isinstance(s, bool) or int(s) != s or s < 2:
        raise ValueError(f"s must be an integer >= 2, got {s}")
    s = int(s)
    n_samples, l = y.shape
    if n_samples < 20 * s * l:
        raise ValueError(
            f"y has {n_samples} samples; output-only PO-MOESP with s = {s} block rows and "
            f"{l} outputs needs at least {20 * s * l}"
        )
    scale = np.std(y, axis=0)
    if np.any(scale == 0):
        raise ValueError("y has a constant channel")
    yn = (y - y.mean(axis=0)) / scale
    sv = output_only_singular_values(yn, s)
    if order is None:
        top = max_order if max_order is not None else s * l // 2
        orders = [n for n in candidate_orders(sv, top, gap_ratio) if n <= (s - 1) * l]
    else:
        if isinstance(order, bool) or int(order) != order or not 1 <= order <= (s - 1) * l:
            raise ValueError(f"order must be an integer in [1, {(s - 1) * l}], got {order}")
        orders = [int(order)]
    failures = []
    for n in orders:
        try:
            a, c, k, cov = _innovation_model(yn, s, n)
            break
        except ValueError as exc:
            failures.append(str(exc))
    else:
        raise ValueError("; ".join(failures))
    d_scale = np.diag(scale)
    return OutputOnlyModel(
        a=a,
        c=d_scale @ c,
        k=k / scale[None, :],
        noise_cov=d_scale @ cov @ d_scale,
        singular_values=sv,
        order=n,
        block_rows=s,
    )


# ---------------------------------------------------------------------------------------
# 4.-5. Removing W, inverse filtering, principal components
# ---------------------------------------------------------------------------------------


def remove_weighting(g_id: Matrices, w: Matrices) -> Matrices:
    """Eq. (2-1): ``G_n,s_corr = W^{-1} G_id`` as ``(A, B, C, D)``.

    Parameters
    ----------
    g_id : tuple (A, B, C, D)
        Identified model of the weighted data (for the innovation model ``B = K, D = I``).
    w : tuple (A, B, C, D)
        The weighting filter (square, minimum phase).

    Returns
    -------
    tuple (A, B, C, D)
        Order ``n_id + n_W``: the zeros of ``W`` become poles (thesis: 7 -> 10 states).
    """
    g_id = check_abcd(*g_id)
    w_inv = invert(*w)
    if w_inv[1].shape[1] != g_id[2].shape[0]:
        raise ValueError(f"W has {w_inv[1].shape[1]} channels but G_id has {g_id[2].shape[0]}")
    return _series(g_id, w_inv)


def inverse_filter(model: Matrices, a: np.ndarray) -> np.ndarray:
    """Eq. (2-2): ``s_corr = G_n,s_corr^{-1} a``.

    Parameters
    ----------
    model : tuple (A, B, C, D)
        Square, minimum-phase noise model.
    a : array_like, shape (N, l)

    Returns
    -------
    ndarray, shape (N, l)

    Raises
    ------
    ValueError
        If the model is not minimum phase (its inverse would be unstable).
    """
    inv = invert(*model)
    rho = np.max(np.abs(np.linalg.eigvals(inv[0]))) if inv[0].size else 0.0
    if rho >= 1:
        raise ValueError(
            f"the noise model is not minimum phase (largest zero modulus {rho:.4f}): "
            "Eq. (2-2) needs a stable inverse"
        )
    return simulate(*inv, a)


def decorrelate(s_corr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal components of the input noise: ``s_corr = s M^T`` (Eq. 2-3, l. 237-241).

    Parameters
    ----------
    s_corr : array_like, shape (N, l)

    Returns
    -------
    s : ndarray, shape (N, l)
        Uncorrelated (at lag 0) channels of unit variance, in order of decreasing variance.
    M : ndarray, shape (l, l)
        Gain with ``s_corr[k] = M s[k]``, so ``G_n = G_n,s_corr M``.

    Notes
    -----
    Eigen-decomposition of the sample covariance, :math:`\\Sigma = V\\Lambda V^T`,
    :math:`s = (s_{corr} - \\bar s) V \\Lambda^{-1/2}` and :math:`M = V\\Lambda^{1/2}`. The
    sign of each principal direction is fixed (largest entry positive) so the result is
    deterministic.
    """
    x = _as_signal("s_corr", s_corr)
    x = x - x.mean(axis=0)
    cov = (x.T @ x) / (x.shape[0] - 1)
    lam, vec = linalg.eigh(cov)
    order = np.argsort(lam)[::-1]
    lam, vec = lam[order], vec[:, order]
    if lam[-1] <= np.finfo(float).eps * lam[0] * x.shape[1]:
        raise ValueError("s_corr has linearly dependent channels: no independent inputs")
    signs = np.sign(vec[np.argmax(np.abs(vec), axis=0), np.arange(vec.shape[1])])
    vec = vec * signs
    root = np.sqrt(lam)
    return (x @ vec) / root, vec * root


# ---------------------------------------------------------------------------------------
# The model, its settings, the pipeline and the generator
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NoiseModelSettings:
    """Settings of :func:`identify_noise_model` (defaults: Listing B.19).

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
        See :func:`select_order`.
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
            _positive(name, getattr(self, name))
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
        _positive("sample_rate", self.sample_rate)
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
    rate = fs if sample_rate is None else _positive("sample_rate", sample_rate)
    ratio = Fraction(rate / fs).limit_denominator(1000)
    if abs(float(ratio) * fs - rate) > 1e-9 * rate:
        raise ValueError(f"sample_rate {rate} is not a simple rational multiple of {fs}")
    margin = 0 if ratio == 1 else 20 * max(ratio.numerator, ratio.denominator)
    n_model = int(np.ceil(n_samples / float(ratio))) + 2 * margin
    burn = _decay_samples(model.a)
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
    a = _as_signal("a", a, channels=model.c.shape[0])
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
    a = _as_signal("a", a, channels=3)
    fs = _positive("sample_rate", sample_rate)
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


# ---------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------

_ARRAY_KEYS = ("a", "b", "c", "d", "mixing", "singular_values", "envelope_coefficients")


def save_noise_model(model: NoiseModel, path: str | os.PathLike) -> Path:
    """Write ``model`` to an ``.npz`` file atomically (temporary file, then ``os.replace``).

    Returns the path written (``.npz`` is appended if missing).
    """
    if not isinstance(model, NoiseModel):
        raise TypeError(f"model must be a NoiseModel, got {type(model).__name__}")
    path = npz_path(path)
    meta = {
        "format": "cvip-sim noise model",
        "version": _FORMAT_VERSION,
        "sample_rate": model.sample_rate,
        "id_order": model.id_order,
        "envelope_period": model.envelope.period,
        "envelope_orders": list(model.envelope.orders),
        "envelope_vaf": list(model.envelope.vaf_validation),
        "envelope_normalised": model.envelope.normalised,
        "settings": asdict(model.settings),
        "output_names": list(model.output_names),
        "output_units": list(model.output_units),
    }
    arrays = {
        "meta": np.array(json.dumps(meta)),
        "a": model.a,
        "b": model.b,
        "c": model.c,
        "d": model.d,
        "mixing": model.mixing,
        "singular_values": model.singular_values,
        "envelope_coefficients": model.envelope.coefficients,
    }
    return write_npz_atomic(path, arrays)


def load_noise_model(path: str | os.PathLike) -> NoiseModel:
    """Read a model written by :func:`save_noise_model`.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If the file is not a noise-model file, is corrupt, or has another format version.
    """
    path = Path(path)
    members = read_npz(path, "noise-model")
    files = set(members)
    meta_raw = str(members["meta"]) if "meta" in files else None
    arrays = {k: members[k] for k in _ARRAY_KEYS if k in files}
    missing = [k for k in ("meta", *_ARRAY_KEYS) if k not in files]
    if missing:
        raise ValueError(f"{path} is not a noise-model file (missing {missing})")
    try:
        meta = json.loads(meta_raw)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} has corrupt metadata: {exc}") from exc
    if meta.get("format") != "cvip-sim noise model" or meta.get("version") != _FORMAT_VERSION:
        raise ValueError(
            f"{path}: unsupported format {meta.get('format')!r} version {meta.get('version')!r}"
        )
    try:
        envelope = PeriodicEnvelope(
            coefficients=arrays["envelope_coefficients"],
            period=meta["envelope_period"],
            orders=tuple(meta["envelope_orders"]),
            vaf_validation=tuple(meta["envelope_vaf"]),
            normalised=bool(meta["envelope_normalised"]),
        )
        return NoiseModel(
            a=arrays["a"],
            b=arrays["b"],
            c=arrays["c"],
            d=arrays["d"],
            sample_rate=meta["sample_rate"],
            envelope=envelope,
            mixing=arrays["mixing"],
            id_order=int(meta["id_order"]),
            singular_values=arrays["singular_values"],
            settings=NoiseModelSettings(**meta["settings"]),
            output_names=tuple(meta["output_names"]),
            output_units=tuple(meta["output_units"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        # A missing/unknown metadata key or inconsistent arrays: the file is not usable.
        raise ValueError(f"{path} holds an inconsistent noise model: {exc!r}") from exc
