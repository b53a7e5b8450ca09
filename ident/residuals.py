"""Residual analysis in the manner of MATLAB's ``resid``: whiteness and input independence.

Thesis 4-2-2 asks for "model validation based on the one-step-ahead prediction error,
such as the auto-correlation test and the cross correlation test". :func:`residual_analysis`
takes any residuals and inputs; :func:`roving_residuals` takes the one-step (or k-step)
prediction errors of an :class:`ident.innovation.InnovationModel` on every experiment.
The figure is :func:`cvip_sim.viz.residuals.plot_residuals` (``ident`` draws nothing).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ident.checks import as_signal
from ident.experiment import RovingExperiment
from ident.innovation import InnovationModel

__all__ = ["ResidualAnalysis", "residual_analysis", "roving_residuals"]


@dataclass(frozen=True)
class ResidualAnalysis:
    """Correlations of residuals with themselves and the inputs, and the verdicts.

    Attributes
    ----------
    lags : ndarray of int, shape (M + 1,)
        Lags ``0..M`` of :attr:`auto`.
    auto : ndarray, shape (l, M + 1)
        Normalised autocorrelation ``r_e(tau) = c_e(tau) / c_e(0)`` per output.
    auto_bound : float
        Confidence bound ``z / sqrt(N)`` of ``r_e(tau)``, ``tau >= 1``, for white ``e``.
    cross_lags : ndarray of int, shape (2M + 1,)
        Lags ``-M..M`` of :attr:`cross`; positive lags pair ``e(t)`` with past inputs
        ``u(t - tau)``, negative lags with future inputs (feedback).
    cross : ndarray, shape (l, m, 2M + 1)
        ``r_eu(tau) = c_eu(tau) / sqrt(c_e(0) c_u(0))``.
    cross_bound : ndarray, shape (l, m)
        Confidence bound ``z sqrt(P / N)``, ``P = sum_k r_e(k) r_u(k)`` (Ljung 1999,
        Eq. 16.67), for ``e`` independent of ``u``.
    whiteness_stat, whiteness_p : ndarray, shape (l,)
        Ljung-Box statistic over lags ``1..M`` and its p-value (chi-squared, ``M`` dof).
    independence_stat, independence_p : ndarray, shape (l,)
        ``N r^T R_u^{-1} r / c_e(0)`` over all inputs and lags ``-M..M`` (Ljung 1999,
        Eq. 16.71) and its p-value (chi-squared, ``m (2M + 1)`` dof); NaN without inputs.
    white, independent : ndarray of bool, shape (l,)
        Verdicts: the p-value is above ``1 - confidence`` (independent is True
        without inputs).
    confidence : float
    n_samples : int
    output_names, input_names : tuple of str
    """

    lags: np.ndarray
    auto: np.ndarray
    auto_bound: float
    cross_lags: np.ndarray
    cross: np.ndarray
    cross_bound: np.ndarray
    whiteness_stat: np.ndarray
    whiteness_p: np.ndarray
    independence_stat: np.ndarray
    independence_p: np.ndarray
    white: np.ndarray
    independent: np.ndarray
    confidence: float
    n_samples: int
    output_names: tuple[str, ...]
    input_names: tuple[str, ...]

    def verdicts(self) -> dict[str, tuple[bool, bool]]:
        """``{output: (white, independent of inputs)}``."""
        return {
            name: (bool(w), bool(i))
            for name, w, i in zip(self.output_names, self.white, self.independent, strict=True)
        }

    def summary(self) -> str:
        """One line per output: the two verdicts with their p-values."""
        lines = []
        for i, name in enumerate(self.output_names):
            ind = (
                "no inputs"
                if not self.input_names
                else f"{'independent' if self.independent[i] else 'NOT independent'} of "
                f"inputs (p = {self.independence_p[i]:.3g})"
            )
            lines.append(
                f"{name}: {'white' if self.white[i] else 'NOT white'} "
                f"(p = {self.whiteness_p[i]:.3g}), {ind}"
            )
        return "\n".join(lines)


def _xcov(x: np.ndarray, y: np.ndarray, max_lag: int) -> np.ndarray:
    """``c_xy(tau) = (1/N) sum_t x(t) y(t - tau)^T`` for ``tau = -L..L``: ``(a, b, 2L+1)``.

    By FFT with zero padding (no wrap-around), the biased estimate that ``resid`` uses.
    """
    n = x.shape[0]
    nfft = 1 << int(np.ceil(np.log2(n + max_lag + 1)))
    fx = np.fft.rfft(x, nfft, axis=0)
    fy = np.fft.rfft(y, nfft, axis=0)
    full = np.fft.irfft(fx[:, :, None] * np.conj(fy[:, None, :]), nfft, axis=0) / n
    idx = np.r_[nfft - max_lag : nfft, 0 : max_lag + 1]
    return np.moveaxis(full[idx], 0, -1)


def residual_analysis(
    residuals: np.ndarray,
    inputs: np.ndarray | None = None,
    *,
    max_lag: int = 25,
    confidence: float = 0.99,
    output_names: Sequence[str] | None = None,
    input_names: Sequence[str] | None = None,
) -> ResidualAnalysis:
    """Autocorrelation and input cross-correlation tests of residuals (MATLAB ``resid``).

    Parameters
    ----------
    residuals : array_like, shape (N, l)
        Prediction errors ``e`` (e.g. :meth:`ident.innovation.InnovationModel.residuals`).
    inputs : array_like, shape (N, m), optional
        Inputs ``u`` of the same samples; ``None`` or zero columns for the whiteness test
        only.
    max_lag : int
        Largest lag ``M`` (``resid``'s default 25); ``1 <= M < N / 4``.
    confidence : float
        Confidence level of the bounds and verdicts in ``(0, 1)`` (``resid``: 0.99).
    output_names, input_names : sequence of str, optional
        Names for the figure and :meth:`ResidualAnalysis.summary`.

    Returns
    -------
    ResidualAnalysis

    Raises
    ------
    ValueError
        NaN/inf, mismatched lengths, ``max_lag`` or ``confidence`` out of range, a
        residual or input channel that is constant, or names of the wrong count.

    Notes
    -----
    Means are removed first. For white ``e`` (Ljung 1999, §16.6)
    ``sqrt(N) r_e(tau)`` is asymptotically standard normal, and for ``e`` independent
    of ``u``, ``sqrt(N) r_eu(tau)`` is normal with variance ``P = sum_k r_e(k) r_u(k)``;
    the bounds are the two-sided ``confidence`` quantiles. Single lags outside the bounds
    are expected by chance (at 99 % and 25 lags, one in five white records has one), so
    the verdicts use the portmanteau tests over all lags: Ljung-Box for whiteness and
    the quadratic form of the cross-covariances in the inverse block-Toeplitz input
    covariance (Eq. 16.71) for independence. Their degrees of freedom are not reduced
    by the model's parameter count.
    """
    e = as_signal("residuals", residuals)
    n, l = e.shape
    if inputs is None:
        u = np.zeros((n, 0))
    else:
        u = np.asarray(inputs, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        if u.ndim != 2 or u.shape[0] != n:
            raise ValueError(f"inputs must be an ({n}, m) array like residuals, got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("inputs contains NaN or inf")
    m = u.shape[1]
    if isinstance(max_lag, bool) or not isinstance(max_lag, int | np.integer):
        raise ValueError(f"max_lag must be an integer, got {max_lag!r}")
    if not 1 <= max_lag < n / 4:
        raise ValueError(f"max_lag must be in [1, N/4) = [1, {n / 4:g}), got {max_lag}")
    if not (isinstance(confidence, float | int) and 0 < confidence < 1):
        raise ValueError(f"confidence must be a number in (0, 1), got {confidence!r}")
    out_names = (
        tuple(output_names) if output_names is not None else tuple(f"y{i + 1}" for i in range(l))
    )
    in_names = (
        tuple(input_names) if input_names is not None else tuple(f"u{i + 1}" for i in range(m))
    )
    if len(out_names) != l:
        raise ValueError(f"output_names must have {l} names, got {len(out_names)}")
    if len(in_names) != m:
        raise ValueError(f"input_names must have {m} names, got {len(in_names)}")
    e = e - e.mean(axis=0)
    u = u - u.mean(axis=0)
    var_e = np.mean(e**2, axis=0)
    if np.any(var_e == 0):
        raise ValueError(f"residuals has constant channels {np.flatnonzero(var_e == 0).tolist()}")
    var_u = np.mean(u**2, axis=0)
    if np.any(var_u == 0):
        raise ValueError(f"inputs has constant channels {np.flatnonzero(var_u == 0).tolist()}")
    # Imported here: scipy.stats costs ~1 s, which ``import ident`` should not pay.
    import scipy.stats

    big_m = int(max_lag)
    z = float(scipy.stats.norm.ppf(0.5 + confidence / 2))
    alpha = 1.0 - confidence

    # Auto-correlation of each output (lags 0..M) and the Ljung-Box statistic.
    c_ee = _xcov(e, e, big_m)  # (l, l, 2M+1)
    r_e_full = np.stack([c_ee[i, i] / var_e[i] for i in range(l)])  # lags -M..M
    auto = r_e_full[:, big_m:]
    lags = np.arange(big_m + 1)
    q_lb = n * (n + 2) * np.sum(auto[:, 1:] ** 2 / (n - lags[1:]), axis=1)
    p_lb = scipy.stats.chi2.sf(q_lb, big_m)

    cross_lags = np.arange(-big_m, big_m + 1)
    if m:
        c_eu = _xcov(e, u, big_m)  # (l, m, 2M+1)
        cross = c_eu / np.sqrt(var_e[:, None, None] * var_u[None, :, None])
        c_uu = _xcov(u, u, 2 * big_m)  # (m, m, 4M+1), lags -2M..2M
        r_u = np.stack([c_uu[j, j] / var_u[j] for j in range(m)])
        p_var = np.einsum("ik,jk->ij", r_e_full, r_u[:, big_m : 3 * big_m + 1])
        cross_bound = z * np.sqrt(np.maximum(p_var, 0.0) / n)
        # Block-Toeplitz covariance of the lagged inputs: E[u(t-a) u(t-b)^T] = c_uu(b-a).
        k = 2 * big_m + 1
        diff = cross_lags[None, :] - cross_lags[:, None] + 2 * big_m
        ru = c_uu[:, :, diff]  # (m, m, k, k): [p, q, a, b]
        ru = ru.transpose(2, 0, 3, 1).reshape(k * m, k * m)
        r_vec = c_eu.transpose(0, 2, 1).reshape(l, k * m)  # [i, (a, p)]
        try:
            sol = sla.solve(ru, r_vec.T, assume_a="pos", check_finite=False)
        except np.linalg.LinAlgError:
            sol = sla.lstsq(ru, r_vec.T, check_finite=False)[0]
        ind_stat = n * np.einsum("ij,ji->i", r_vec, sol) / var_e
        ind_p = scipy.stats.chi2.sf(ind_stat, k * m)
        independent = ind_p > alpha
    else:
        cross = np.zeros((l, 0, 2 * big_m + 1))
        cross_bound = np.zeros((l, 0))
        ind_stat = np.full(l, np.nan)
        ind_p = np.full(l, np.nan)
        independent = np.ones(l, dtype=bool)
    return ResidualAnalysis(
        lags=lags,
        auto=auto,
        auto_bound=z / np.sqrt(n),
        cross_lags=cross_lags,
        cross=cross,
        cross_bound=cross_bound,
        whiteness_stat=q_lb,
        whiteness_p=p_lb,
        independence_stat=ind_stat,
        independence_p=ind_p,
        white=p_lb > alpha,
        independent=np.asarray(independent, dtype=bool),
        confidence=float(confidence),
        n_samples=int(n),
        output_names=out_names,
        input_names=in_names,
    )


def roving_residuals(
    model: InnovationModel,
    experiments: Sequence[RovingExperiment],
    *,
    steps: int = 1,
    max_lag: int = 25,
    confidence: float = 0.99,
) -> dict[int, ResidualAnalysis]:
    """:func:`residual_analysis` of the prediction errors of every experiment.

    Parameters
    ----------
    model : InnovationModel
    experiments : sequence of RovingExperiment
        Experiments at positions of the model (validation data, typically).
    steps : int
        Prediction horizon of :meth:`InnovationModel.residuals` (1: the Kalman
        one-step-ahead errors, which must be white for a correct model).
    max_lag, confidence : see :func:`residual_analysis`.

    Returns
    -------
    dict
        ``{position: ResidualAnalysis}`` on the reference + roving channels of each
        experiment (names as in :meth:`ident.RovingModel.output_names`).

    Raises
    ------
    TypeError
        ``model`` is not an InnovationModel.
    ValueError
        Repeated positions, or as :meth:`InnovationModel.predict` and
        :func:`residual_analysis`.
    """
    if not isinstance(model, InnovationModel):
        raise TypeError(f"model must be an InnovationModel, got {type(model).__name__}")
    if isinstance(experiments, RovingExperiment):
        raise TypeError("experiments must be a sequence of RovingExperiment, not one")
    out: dict[int, ResidualAnalysis] = {}
    names = model.model.output_names()
    for e in experiments:
        if int(e.position) in out:
            raise ValueError(f"experiments has position {e.position} more than once")
        res = model.residuals(e, steps)
        # Unactuated inputs (a phase that excites some actuators only) carry no test.
        active = np.flatnonzero(np.any(e.u != e.u[:1], axis=0)) if e.n_samples else []
        out[int(e.position)] = residual_analysis(
            res,
            e.u[:, active] if len(active) else None,
            max_lag=max_lag,
            confidence=confidence,
            output_names=names,
            input_names=tuple(model.system.input_labels[i] for i in active),
        )
    return out
