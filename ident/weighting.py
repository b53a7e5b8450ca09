"""Static output weighting of roving data (thesis Listing B.27).

The identification runs on weighted outputs ``W y``; the weights are compensated in the
model afterwards, ``C = W^{-1} C_w`` and ``D = W^{-1} D_w``, so the returned model maps to
the unweighted outputs. Weights emphasise outputs in the SVDs (order selection and
merging) and in the least-squares fits of ``(B, D)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["rms_weights", "unweight", "virtual_weights", "weight_outputs"]


def virtual_weights(weights: object, l0: int, lj: int, n_experiments: int) -> np.ndarray:
    """Weights of every virtual output, shape ``(l0 + J lj,)``.

    Parameters
    ----------
    weights : None, array_like
        ``None`` (all ones); ``l0 + lj`` weights (reference, then roving channels, the
        same roving weights at every position); or ``l0 + J lj`` weights, one per
        virtual output (the layout of Listing B.27's ``outputweights``).
    """
    lv = l0 + n_experiments * lj
    if weights is None:
        return np.ones(lv)
    w = np.asarray(weights, dtype=float).ravel()
    if w.size == l0 + lj and w.size != lv:
        w = np.concatenate([w[:l0], np.tile(w[l0:], n_experiments)])
    if w.size != lv:
        raise ValueError(
            f"weights must have l0 + lj = {l0 + lj} or l0 + J lj = {lv} entries, got {w.size}"
        )
    if not np.all(np.isfinite(w) & (w > 0)):
        raise ValueError("weights must be finite and positive")
    return w


def rms_weights(ys: Sequence[np.ndarray], l0: int) -> np.ndarray:
    """``1 / RMS`` per virtual output, so every output counts equally (scale invariance).

    The reference RMS is taken over all experiments.
    """
    ref = np.sqrt(np.mean([np.mean(y[:, :l0] ** 2, axis=0) for y in ys], axis=0))
    rov = [np.sqrt(np.mean(y[:, l0:] ** 2, axis=0)) for y in ys]
    rms = np.concatenate([ref, *rov])
    if np.any(rms == 0):
        raise ValueError("an output channel is identically zero; it cannot be RMS-weighted")
    return 1.0 / rms


def weight_outputs(
    ys: Sequence[np.ndarray], w_virtual: np.ndarray, l0: int, lj: int
) -> list[np.ndarray]:
    """Return ``y_j diag(w[ref, rov_j])`` per experiment (new arrays)."""
    out = []
    for j, y in enumerate(ys):
        wj = np.concatenate([w_virtual[:l0], w_virtual[l0 + j * lj : l0 + (j + 1) * lj]])
        out.append(y * wj)
    return out


def unweight(c: np.ndarray, d: np.ndarray, w_virtual: np.ndarray) -> tuple[np.ndarray, ...]:
    """Compensate the weights in the model: ``C = C_w / w``, ``D = D_w / w`` (row-wise)."""
    return c / w_virtual[:, None], d / w_virtual[:, None]
