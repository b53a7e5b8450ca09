"""The signals and analysis of a rerun recording: series, spectra, bar charts, tables.

Plain functions that :class:`cvip_sim.viz.recorder.Recorder` calls: the checks of its
arguments (times, labels), the time and frequency index columns, the ``Scalars`` columns
of a series entity, the singular-value bar charts and the VAF markdown. The 3D scene (model
geometry, poses, sensor sites) is :mod:`cvip_sim.viz.rerun_scene`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from cvip_sim.viz import layout
from cvip_sim.viz.rerun_spectra import log_spectrum, send_bars
from ident.arrays import as_2d

__all__ = [
    "DISCARDED_RGBA",
    "KEPT_RGBA",
    "frequency_index",
    "labels",
    "sample_times",
    "send_log_spectrum",
    "send_psd",
    "send_scalars",
    "send_series",
    "send_transmissibility",
    "singular_value_charts",
    "time_column",
    "vaf_document",
    "vaf_markdown",
]

#: Colours of the singular values kept (model order) and discarded.
KEPT_RGBA = (31, 119, 180, 255)
DISCARDED_RGBA = (170, 170, 170, 255)


def sample_times(name: str, value: object, *, nonnegative: bool = False) -> np.ndarray:
    """``value`` as a non-empty, finite, strictly increasing 1-D float array (a copy).

    Raises
    ------
    ValueError
        Naming ``name``, on any other shape or value; with ``nonnegative`` also on a
        negative first value.
    """
    t = np.array(value, dtype=float, copy=True)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name} contains NaN or inf")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise ValueError(f"{name} must be strictly increasing")
    if nonnegative and t[0] < 0:
        raise ValueError(f"{name} must be >= 0, got minimum {t[0]:g}")
    return t


def labels(name: str, value: Sequence[str], count: int) -> tuple[str, ...]:
    """``value`` as a tuple of exactly ``count`` strings.

    Raises
    ------
    TypeError
        If ``value`` is a single str.
    ValueError
        On another count or a non-str item.
    """
    if isinstance(value, str):
        raise TypeError(f"{name} must be a sequence of str, not a single str")
    out = tuple(value)
    if len(out) != count or not all(isinstance(s, str) for s in out):
        raise ValueError(f"{name} must hold {count} strings, got {out!r}")
    return out


def time_column(seconds: np.ndarray) -> rr.TimeColumn:
    """The ``time`` timeline column of sample times in seconds."""
    # rerun truncates float seconds to whole nanoseconds (0.004 - 2e-18 s -> 3999999 ns);
    # rounding here keeps sample times on their exact nanosecond grid.
    ns = np.round(seconds * 1e9).astype(np.int64).astype("timedelta64[ns]")
    return rr.TimeColumn(layout.TIME, duration=ns)


def frequency_index(freqs: np.ndarray) -> np.ndarray:
    """Frequencies in Hz as the integer mHz of the ``frequency_mHz`` timeline."""
    mhz = np.round(freqs * 1000.0).astype(np.int64)
    if np.any(np.diff(mhz) <= 0):
        raise ValueError(
            "freqs must be spaced by at least 1 mHz (the frequency timeline is in integer mHz)"
        )
    return mhz


def send_scalars(
    stream: rr.RecordingStream,
    known: dict[str, tuple[tuple[str, ...], int]],
    path: str,
    timeline: str,
    index: np.ndarray,
    v: np.ndarray,
    legend: tuple[str, ...],
) -> None:
    """Send ``v`` (one column per channel) to the series entity ``path`` in one call.

    Parameters
    ----------
    stream : rerun.RecordingStream
    known : dict
        The legend and channel count of every entity sent to so far; updated. The first
        block on an entity logs its ``SeriesLines`` names; later blocks append in time
        and must carry the same channels.
    path : str
    timeline : str
        :data:`cvip_sim.viz.layout.TIME` (``index`` in seconds) or a sequence timeline
        (``index`` integers, e.g. :func:`frequency_index`).
    index : ndarray, shape (T,)
    v : ndarray, shape (T, n)
    legend : tuple of str, length n

    Raises
    ------
    ValueError
        If ``path`` was first logged with other channels.
    """
    first = known.get(path)
    if first is not None and first != (legend, v.shape[1]):
        raise ValueError(
            f"{path} was first logged with channels {first[0]}, now {legend}: "
            "use a different label for different channels"
        )
    if first is None:
        stream.log(path, rr.SeriesLines(names=list(legend)), static=True)
        known[path] = (legend, v.shape[1])
    if timeline == layout.TIME:
        col = time_column(index)
    else:
        col = rr.TimeColumn(timeline, sequence=index)
    stream.send_columns(path, indexes=[col], columns=rr.Scalars.columns(scalars=v))


def send_series(
    stream: rr.RecordingStream,
    known: dict[str, tuple[tuple[str, ...], int]],
    group: str,
    times: object,
    values: object,
    names: Sequence[str],
    units: Sequence[str],
    *,
    label: str | None = None,
) -> str:
    """Check and send a block of time series; the work of
    :meth:`cvip_sim.viz.recorder.Recorder.log_series`, whose parameters these are
    (``known`` as for :func:`send_scalars`). Returns the entity path."""
    path = layout.series_path(group, label)
    t = sample_times("times", times)
    v = as_2d(values, "values", rows=t.size)
    n = v.shape[1]
    legend = tuple(
        f"{a} [{b}]" if b else a
        for a, b in zip(labels("names", names, n), labels("units", units, n), strict=True)
    )
    send_scalars(stream, known, path, layout.TIME, t, v, legend)
    return path


def send_psd(
    stream: rr.RecordingStream,
    known: dict[str, tuple[tuple[str, ...], int]],
    freqs: object,
    psd: object,
    names: Sequence[str],
    units: Sequence[str],
    *,
    source: str = "data",
    bars: bool = True,
) -> str:
    """Check and send PSDs as ``10 log10 S`` dB on the ``frequency_mHz`` timeline and on
    the log grid (with ``bars`` also as bar charts); the work of
    :meth:`cvip_sim.viz.recorder.Recorder.log_psd`. Returns the entity path."""
    f = sample_times("freqs", freqs, nonnegative=True)
    p = as_2d(psd, "psd", rows=f.size)
    if np.any(p <= 0):
        raise ValueError("psd must be > 0 everywhere (it is shown in dB)")
    n = p.shape[1]
    legend = tuple(
        f"{a} ({source}) [dB re 1 ({b})^2/Hz]"
        for a, b in zip(labels("names", names, n), labels("units", units, n), strict=True)
    )
    path = layout.psd_path(source)
    send_scalars(
        stream, known, path, layout.FREQUENCY, frequency_index(f), 10 * np.log10(p), legend
    )
    send_log_spectrum(stream, known, "psd", source, f, p, legend, bars=bars)
    return path


def send_transmissibility(
    stream: rr.RecordingStream,
    known: dict[str, tuple[tuple[str, ...], int]],
    freqs: object,
    open_loop: object,
    closed_loop: object,
    names: Sequence[str],
) -> tuple[str, str]:
    """Check and send open- and closed-loop ``20 log10 |T|`` on the ``frequency_mHz``
    timeline; the work of :meth:`cvip_sim.viz.recorder.Recorder.log_transmissibility`.
    Returns the open- and closed-loop entity paths."""
    f = sample_times("freqs", freqs, nonnegative=True)
    ol = np.abs(as_2d(open_loop, "open_loop", rows=f.size, dtype=complex))
    cl = np.abs(as_2d(closed_loop, "closed_loop", rows=f.size, dtype=complex))
    if ol.shape != cl.shape:
        raise ValueError(
            f"open_loop and closed_loop must have the same shape, got {ol.shape}, {cl.shape}"
        )
    if np.any(ol == 0) or np.any(cl == 0):
        raise ValueError("transmissibility magnitudes must be nonzero (they are shown in dB)")
    path_names = labels("names", names, ol.shape[1])
    idx = frequency_index(f)
    out = []
    for loop, mag in (("open_loop", ol), ("closed_loop", cl)):
        path = layout.transmissibility_path(loop)
        legend = tuple(f"{a} ({loop.replace('_', ' ')}) [dB]" for a in path_names)
        send_scalars(stream, known, path, layout.FREQUENCY, idx, 20 * np.log10(mag), legend)
        send_log_spectrum(stream, known, "transmissibility", loop, f, mag**2, legend)
        out.append(path)
    return out[0], out[1]


def send_log_spectrum(
    stream: rr.RecordingStream,
    known: dict[str, tuple[tuple[str, ...], int]],
    kind: str,
    source: str,
    freqs: np.ndarray,
    power: np.ndarray,
    legend: tuple[str, ...],
    *,
    bars: bool = True,
) -> str:
    """Send a power-like spectrum (PSD, ``|T|^2``) in dB on the log grid of
    :mod:`cvip_sim.viz.rerun_spectra`: a series on the ``log10_f_x100`` timeline and,
    with ``bars``, a static bar chart per channel. Returns the series' entity path."""
    centres, index, banded = log_spectrum(freqs, power)
    db = 10 * np.log10(banded)
    path = layout.log_spectrum_path(kind, source)
    send_scalars(stream, known, path, layout.FREQUENCY_LOG, index, db, legend)
    if bars:
        send_bars(stream, kind, source, centres, db, legend)
    return path


def singular_value_charts(sv: object, order: int | None) -> list[tuple[str, rr.BarChart]]:
    """The bar charts of ``log10`` singular values, with the entity path of each.

    Without ``order`` one chart of all values (``.../all``); with it the kept values
    ``1..order`` (``.../kept``) and, if any, the discarded rest (``.../discarded``).

    Raises
    ------
    ValueError
        On non-positive, non-finite or increasing values, or ``order`` outside ``1..s``.
    TypeError
        If ``order`` is not an int.
    """
    s = np.array(sv, dtype=float, copy=True)
    if s.ndim != 1 or s.size == 0:
        raise ValueError(f"sv must be a non-empty 1-D array, got shape {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("sv must be finite and > 0 (shown as log10)")
    if np.any(np.diff(s) > 0):
        raise ValueError("sv must be non-increasing (singular values in SVD order)")
    idx = np.arange(1, s.size + 1, dtype=float)
    logs = np.log10(s)
    if order is None:
        return [
            (layout.singular_values_path("all"), rr.BarChart(logs, abscissa=idx, color=KEPT_RGBA))
        ]
    if isinstance(order, bool) or not isinstance(order, int | np.integer):
        raise TypeError(f"order must be an int, got {type(order).__name__}")
    if not 1 <= order <= s.size:
        raise ValueError(f"order must be in 1..{s.size}, got {order}")
    charts = [
        (
            layout.singular_values_path("kept"),
            rr.BarChart(logs[:order], abscissa=idx[:order], color=KEPT_RGBA),
        )
    ]
    if order < s.size:
        charts.append(
            (
                layout.singular_values_path("discarded"),
                rr.BarChart(logs[order:], abscissa=idx[order:], color=DISCARDED_RGBA),
            )
        )
    return charts


def vaf_document(
    table: str | np.ndarray,
    row_labels: Sequence[str] | None,
    col_labels: Sequence[str] | None,
    title: str | None,
) -> str:
    """The markdown of :meth:`cvip_sim.viz.recorder.Recorder.log_vaf_table`.

    ``table`` is ready markdown (then no labels) or VAF values in percent (then both
    label sequences); ``title`` becomes a heading above it.
    """
    if isinstance(table, str):
        if row_labels is not None or col_labels is not None:
            raise ValueError("row_labels/col_labels apply to an array table, not markdown")
        text = table
    else:
        if row_labels is None or col_labels is None:
            raise ValueError("an array table needs row_labels and col_labels")
        vaf = as_2d(table, "table", min_rows=1, promote=False, axes=("outputs", "columns"))
        text = vaf_markdown(vaf, row_labels, col_labels)
    if title:
        text = f"### {title}\n\n{text}"
    return text


def vaf_markdown(vaf: np.ndarray, row_labels: Sequence[str], col_labels: Sequence[str]) -> str:
    """Format a VAF array (percent) as a markdown table, one row per output."""
    rows = labels("row_labels", row_labels, vaf.shape[0])
    cols = labels("col_labels", col_labels, vaf.shape[1])
    lines = [
        "| output | " + " | ".join(cols) + " |",
        "|---|" + "---:|" * len(cols),
    ]
    for name, row in zip(rows, vaf, strict=True):
        lines.append(f"| {name} | " + " | ".join(f"{x:.1f} %" for x in row) + " |")
    return "\n".join(lines) + "\n"
