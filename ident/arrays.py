"""Validation of 2-D data arrays: the one check every data-taking function runs.

``ident`` is the lowest layer, so the simulator's figures and recordings use the same
check as the identification code and report bad input in the same words.
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_2d"]


def as_2d(
    value: object,
    name: str,
    *,
    rows: int | None = None,
    columns: int | None = None,
    min_rows: int = 0,
    min_columns: int = 1,
    promote: bool = True,
    dtype: type = float,
    finite: bool = True,
    read_only: bool = False,
    axes: tuple[str, str] = ("N", "channels"),
) -> np.ndarray:
    """Return ``value`` as a fresh 2-D array of ``dtype``, or say what is wrong with it.

    Parameters
    ----------
    value : array_like
        The data, e.g. samples by channels.
    name : str
        The argument's name, used in every error message (``"y_ref"``,
        ``"models['m']"``).
    rows, columns : int, optional
        Required length of axis 0 or 1; ``None`` accepts any.
    min_rows, min_columns : int
        Least length of axis 0 and axis 1 (default: any number of rows, at least one
        column). ``min_columns=0`` accepts an empty ``(N, 0)`` array.
    promote : bool
        Accept a 1-D array of shape ``(N,)`` as one column, ``(N, 1)``.
    dtype : type
        ``float`` or ``complex``.
    finite : bool
        Refuse NaN and inf.
    read_only : bool
        Return the copy with its ``writeable`` flag cleared.
    axes : (str, str)
        Names of the two axes in the messages, e.g. ``("outputs", "positions")``.

    Returns
    -------
    ndarray, shape (rows, columns)
        Always a copy: the caller's array is never aliased nor changed.

    Raises
    ------
    TypeError
        If ``value`` holds something that is not a number of ``dtype`` (an object, a
        complex number for ``float``).
    ValueError
        If a string is not a number or the nesting is ragged; if the number of
        dimensions or of rows is wrong (``"<name> must have shape (5, channels)"`` with
        ``rows``, ``"<name> must be an (N, channels) 2-D array"`` without); if the
        number of columns is wrong (``"<name> must have 3 columns"``) or an axis is
        shorter than ``min_rows`` / ``min_columns`` (``"<name> must have at least 1
        column"``); or, with ``finite``, on a NaN or inf (``"<name> contains NaN or
        inf"``, with the first such row and column).

    Examples
    --------
    >>> as_2d([1.0, 2.0, 3.0], "u").shape
    (3, 1)
    >>> as_2d([[1.0, float("nan")]], "y")
    Traceback (most recent call last):
    ...
    ValueError: y contains NaN or inf (first at row 0, column 1)
    """
    try:
        arr = np.array(value, dtype=dtype, copy=True)
    except (TypeError, ValueError) as exc:
        error = TypeError if isinstance(exc, TypeError) else ValueError
        raise error(
            f"{name} must be an array of {dtype.__name__} numbers, got "
            f"{type(value).__name__} ({exc})"
        ) from exc
    if promote and arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or (rows is not None and arr.shape[0] != rows):
        r = axes[0] if rows is None else rows
        c = axes[1] if columns is None else columns
        one_d = promote and columns in (None, 1)
        if rows is None:
            also = f" or an ({r},) 1-D array" if one_d else ""
            raise ValueError(
                f"{name} must be an ({r}, {c}) 2-D array{also}, got shape {arr.shape}"
            )
        also = f" or ({r},)" if one_d else ""
        raise ValueError(f"{name} must have shape ({r}, {c}){also}, got shape {arr.shape}")
    if columns is not None and arr.shape[1] != columns:
        raise ValueError(f"{name} must have {columns} columns ({axes[1]}), got shape {arr.shape}")
    for axis, least in ((0, min_rows), (1, min_columns)):
        if arr.shape[axis] < least:
            what = ("row", "column")[axis] + ("" if least == 1 else "s")
            raise ValueError(
                f"{name} must have at least {least} {what} ({axes[axis]}), got shape {arr.shape}"
            )
    if finite and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} contains NaN or inf (first at row {bad[0]}, column {bad[1]})")
    if read_only:
        arr.setflags(write=False)
    return arr
