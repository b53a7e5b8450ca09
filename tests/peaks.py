"""Scales for relative errors of plant channels: the peak of each channel's kind."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def truth_kind(name: str) -> str:
    """``"<body>_alpha"`` / ``"<body>_a"`` for a truth channel (``cold_plate_alpha_z``,
    ``poi_a_x``), the name itself for any other channel."""
    parts = name.split("_")
    if name.startswith(("cold_plate_", "poi_")) and parts[-2] in ("alpha", "a"):
        return f"{parts[0]}_{parts[-2]}"
    return name


def peak_of_kind(peak: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """Per channel, the largest ``peak`` among the channels of its kind (:func:`truth_kind`).

    Why: with radially leaning coils only the manufacturing scatter drives the twist, so
    alpha_z is ~1e-3 of alpha_x/y; against its own peak the same absolute error (the
    finite-difference Jacobians, relative to the motion) would look 1000 times larger.
    """
    kinds = [truth_kind(n) for n in names]
    return np.array([max(p for p, k2 in zip(peak, kinds, strict=True) if k2 == k) for k in kinds])
