"""Argument checks shared by the noise-model modules (thesis 2-1).

The functions of :mod:`ident.noise_model`, :mod:`ident.statespace`,
:mod:`ident.weighting_filter`, :mod:`ident.pomoesp` (output-only) and
:mod:`ident.input_noise` take recorded signals and rates from the user; these checks turn
them into arrays and numbers or raise an error that names the argument.

Functions
---------
as_signal
    A finite ``(N, channels)`` float array (a 1-D array becomes one column).
positive
    A finite positive float.
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_signal", "positive"]


def as_signal(name: str, value: object, *, channels: int | None = None) -> np.ndarray:
    """``value`` as a finite ``(N, channels)`` float array.

    Parameters
    ----------
    name : str
        Argument name for the error messages.
    value : array_like, shape (N,) or (N, c)
        A 1-D array is taken as one channel.
    channels : int, optional
        Required number of columns (the axes x, y, z).

    Returns
    -------
    ndarray, shape (N, c)

    Raises
    ------
    ValueError
        Not 2-D after the 1-D promotion, no columns, the wrong number of columns, or a
        NaN/inf (the message gives the first sample and column).
    """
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


def positive(name: str, value: float) -> float:
    """``value`` as a finite positive float.

    Raises
    ------
    TypeError
        ``value`` is not a number.
    ValueError
        ``value`` is not finite or not positive.
    """
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}") from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value}")
    return value
