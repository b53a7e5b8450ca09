"""Spectra a rerun viewer shows on a logarithmic frequency axis.

Rerun 0.47 has no x-y line plot with a log axis: a time-series view plots against the
active timeline (one for the whole viewer), and a bar chart against a linear abscissa.
Every PSD and transmissibility is therefore logged twice more, on a log-spaced grid of
:data:`STEPS_PER_DECADE` points per decade (1/100 decade, a 2.3 % frequency step):

- static ``BarChart`` per channel under ``analysis/bars/...`` with abscissa
  ``log10(f / 1 Hz)`` (1 = 10 Hz, 2 = 100 Hz): visible whatever the timeline, the
  bars touching so they read as a curve;
- ``Scalars`` on the sequence timeline :data:`cvip_sim.viz.layout.FREQUENCY_LOG`, whose
  index is ``100 log10(f / 1 Hz)`` (100 = 10 Hz, 200 = 100 Hz): a line plot with a log
  frequency axis in the spectra tab once that timeline is picked.

On the grid, each point is the mean power of the spectrum's bins within half a step of
it (fractional-octave smoothing as vibration analysers do, so a sharp peak between grid
points is kept in the band's power), and where a band holds no bin (at low frequency,
below the spectrum's resolution) the log power is interpolated linearly in log f.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from cvip_sim.viz import layout

__all__ = ["STEPS_PER_DECADE", "log_grid", "log_spectrum", "send_bars"]

#: Points per decade of the log grid (the index step of the log timeline).
STEPS_PER_DECADE = 100


def log_grid(freqs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Log-spaced grid over the positive part of ``freqs``: ``(centres Hz, index)``,
    ``index = round(STEPS_PER_DECADE log10 f)`` (integers of the log timeline)."""
    f = np.asarray(freqs, dtype=float)
    pos = f[f > 0]
    if pos.size == 0:
        raise ValueError("freqs must contain a frequency > 0 for a log axis")
    lo = int(np.ceil(STEPS_PER_DECADE * np.log10(pos[0]) - 1e-9))
    hi = int(np.floor(STEPS_PER_DECADE * np.log10(pos[-1]) + 1e-9))
    index = np.arange(lo, max(hi, lo) + 1, dtype=np.int64)
    return 10.0 ** (index / STEPS_PER_DECADE), index


def log_spectrum(
    freqs: np.ndarray, power: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A power-like spectrum (PSD or ``|T|^2``, shape (F, n)) on the log grid.

    Returns
    -------
    centres : ndarray, shape (G,)
        Hz.
    index : ndarray of int64, shape (G,)
        Log-timeline index of each centre.
    banded : ndarray, shape (G, n)
        Mean power of the bins within half a grid step of each centre; interpolated in
        ``log f`` / ``log power`` where a band has no bin.
    """
    f = np.asarray(freqs, dtype=float)
    p = np.asarray(power, dtype=float)
    keep = f > 0
    f, p = f[keep], p[keep]
    centres, index = log_grid(f)
    half = 0.5 / STEPS_PER_DECADE
    lf = np.log10(f)
    lo = np.searchsorted(lf, np.log10(centres) - half, side="left")
    hi = np.searchsorted(lf, np.log10(centres) + half, side="right")
    csum = np.vstack([np.zeros((1, p.shape[1])), np.cumsum(p, axis=0)])
    count = (hi - lo)[:, None]
    banded = np.empty((centres.size, p.shape[1]))
    has = count[:, 0] > 0
    banded[has] = (csum[hi[has]] - csum[lo[has]]) / count[has]
    if not np.all(has):
        lc = np.log10(centres[~has])
        logp = np.log10(p)
        banded[~has] = 10.0 ** np.column_stack(
            [np.interp(lc, lf, logp[:, j]) for j in range(p.shape[1])]
        )
    return centres, index, banded


def send_bars(
    stream: rr.RecordingStream,
    kind: str,
    source: str,
    centres: np.ndarray,
    db: np.ndarray,
    channels: tuple[str, ...],
    colors: list[tuple[int, int, int, int]] | None = None,
) -> list[str]:
    """Log one static ``BarChart`` per channel of ``db`` (shape (G, n)) against
    ``log10(centres / 1 Hz)``, bars one grid step wide; returns the entity paths."""
    x = np.log10(centres)
    widths = np.full(x.size, 1.0 / STEPS_PER_DECADE, dtype=np.float32)
    paths = []
    for j, name in enumerate(channels):
        path = layout.bars_path(kind, source, name)
        color = None if colors is None else colors[j % len(colors)]
        stream.log(
            path, rr.BarChart(db[:, j], abscissa=x, widths=widths, color=color), static=True
        )
        paths.append(path)
    return paths
