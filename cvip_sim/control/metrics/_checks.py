"""Argument checks shared by the metrics modules (records, sample rates, discrete models)."""

from __future__ import annotations

import control
import numpy as np


def _record(name: str, x: object, *, min_rows: int = 2) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (N, channels), got {arr.shape}")
    if arr.shape[0] < min_rows:
        raise ValueError(f"{name} has {arr.shape[0]} samples; at least {min_rows} are needed")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _rate(sample_rate: float) -> float:
    if not (np.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate must be > 0 Hz, got {sample_rate!r}")
    return float(sample_rate)


def _discrete(sys: control.StateSpace, name: str) -> float:
    if not isinstance(sys, control.StateSpace):
        raise TypeError(f"{name} must be a control.StateSpace, got {type(sys).__name__}")
    if not sys.isdtime(strict=True):
        raise ValueError(f"{name} must be discrete-time with a numeric dt, got dt={sys.dt!r}")
    return float(sys.dt)
