"""Static figures of identification and control results, in the thesis' style.

Every function takes arrays and names (or ``control.StateSpace`` objects for Bode plots)
and returns a :class:`matplotlib.figure.Figure` drawn on an Agg canvas. ``pyplot`` is
never imported, so no figure is registered globally, none leaks between calls and no GUI
backend is touched; save with :func:`save` (atomic) or ``fig.savefig``.

Figures
-------
``plot_singular_values``   thesis Fig. 2-2: singular values, log scale, order marked
``plot_psd``               thesis Fig. 2-3: PSD of data vs models per channel
``plot_vaf_heatmap``       thesis Tables 2-1 .. 2-10: VAF per output and roving position

Bode and transmissibility figures are in :mod:`cvip_sim.viz.frequency_figures`, the
roving-campaign PSD figures in :mod:`cvip_sim.viz.campaign_figures`.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ident.arrays import as_2d

__all__ = [
    "plot_psd",
    "plot_singular_values",
    "plot_vaf_heatmap",
    "save",
]

_KEPT = "tab:blue"
_DISCARDED = "0.6"
_MODEL_STYLES = ("-", ":", "--", "-.")


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)  # a private Agg canvas: no pyplot, no global figure manager
    return fig


def _vector(name: str, value: object, *, positive: bool = False) -> np.ndarray:
    v = np.array(value, dtype=float, copy=True)
    if v.ndim != 1 or v.size < 2:
        raise ValueError(f"{name} must be a 1-D array of at least 2 values, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} contains NaN or inf")
    if positive and np.any(v <= 0):
        raise ValueError(f"{name} must be > 0 (plotted on a log axis)")
    return v


def _freqs(name: str, value: object) -> np.ndarray:
    f = _vector(name, value)
    if np.any(np.diff(f) <= 0):
        raise ValueError(f"{name} must be strictly increasing")
    if f[0] < 0:
        raise ValueError(f"{name} must be >= 0 Hz")
    return f


def _names(name: str, value: Sequence[str], count: int) -> tuple[str, ...]:
    if isinstance(value, str):
        raise TypeError(f"{name} must be a sequence of str, not a single str")
    out = tuple(value)
    if len(out) != count or not all(isinstance(s, str) for s in out):
        raise ValueError(f"{name} must hold {count} strings, got {out!r}")
    return out


def save(fig: Figure, path: str | os.PathLike[str], *, dpi: float = 150) -> Path:
    """Write ``fig`` to ``path`` atomically; the format follows the file suffix.

    Parameters
    ----------
    fig : Figure
    path : str or Path
        Target file, e.g. ``"sv.png"`` or ``"sv.pdf"``; its directory must exist.
    dpi : float
        Resolution of raster formats.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        If the suffix is not a format matplotlib writes.
    FileNotFoundError
        If the directory does not exist.

    Notes
    -----
    The figure is rendered to a temporary file in the same directory and moved over
    ``path`` with ``os.replace``, so a failed render never leaves a partial file.
    """
    if not isinstance(fig, Figure):
        raise TypeError(f"fig must be a matplotlib Figure, got {type(fig).__name__}")
    final = Path(path)
    fmt = final.suffix.lstrip(".").lower()
    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    supported = canvas.get_supported_filetypes()
    if fmt not in supported:
        raise ValueError(f"path suffix must be one of {sorted(supported)}, got {final.name!r}")
    if not final.parent.is_dir():
        raise FileNotFoundError(f"directory of path does not exist: {final.parent}")
    tmp = final.with_name(f".{final.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        fig.savefig(tmp, format=fmt, dpi=dpi)
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)
    return final


def plot_singular_values(
    sv: np.ndarray,
    order: int | None = None,
    *,
    title: str | None = None,
) -> Figure:
    """Plot singular values on a log scale with the chosen order marked (thesis Fig. 2-2).

    Parameters
    ----------
    sv : array_like, shape (s,)
        Singular values (e.g. of ``R_32`` in PO-MOESP), > 0 and non-increasing.
    order : int, optional
        Chosen model order ``n``: values ``1..n`` are drawn in colour, the rest grey,
        with a dashed line between ``n`` and ``n + 1``.
    title : str, optional
        Default ``"First s singular values"``.

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        On non-positive, non-finite or increasing values, or ``order`` outside 1..s.
    """
    s = _vector("sv", sv, positive=True)
    if np.any(np.diff(s) > 0):
        raise ValueError("sv must be non-increasing (singular values in SVD order)")
    if order is not None:
        if isinstance(order, bool) or not isinstance(order, int | np.integer):
            raise TypeError(f"order must be an int, got {type(order).__name__}")
        if not 1 <= order <= s.size:
            raise ValueError(f"order must be in 1..{s.size}, got {order}")
    idx = np.arange(1, s.size + 1)
    fig = _figure(6.0, 3.6)
    ax = fig.add_subplot()
    n = s.size if order is None else int(order)
    ax.semilogy(idx[:n], s[:n], "o", color=_KEPT, ms=4, label="kept" if order else None)
    if n < s.size:
        ax.semilogy(idx[n:], s[n:], "o", color=_DISCARDED, ms=4, mfc="none", label="discarded")
    if order is not None:
        ax.axvline(n + 0.5, color="k", ls="--", lw=1)
        ax.annotate(
            f"n = {n}",
            xy=(n + 0.5, s[n - 1]),
            xytext=(6, 0),
            textcoords="offset points",
            va="center",
        )
        ax.legend(loc="upper right")
    ax.set_xlabel("index i [-]")
    # the data matrix mixes the outputs' units (V, m/s^2): the values have no single unit
    ax.set_ylabel(r"singular value $\sigma_i$ [mixed output units]")
    ax.set_title(title or f"First {s.size} singular values")
    ax.set_xlim(0, s.size + 1)
    ax.grid(True, which="both", alpha=0.3)
    return fig


def plot_psd(
    freqs: np.ndarray,
    data: np.ndarray,
    names: Sequence[str],
    units: Sequence[str],
    *,
    models: Mapping[str, np.ndarray] | None = None,
    weighting: np.ndarray | None = None,
    data_label: str = "data",
    title: str | None = None,
) -> Figure:
    """Plot the PSD of measured data against model spectra, one panel per channel.

    Parameters
    ----------
    freqs : array_like, shape (F,)
        Hz, strictly increasing; the first bin is dropped if it is 0 (log axis).
    data : array_like, shape (F, n)
        One-sided PSD of the data, ``unit**2/Hz``, > 0.
    names, units : sequence of str, length n
        Channel names and signal units.
    models : mapping of str to array_like (F, n), optional
        Model spectra on the same grid, by legend label (e.g. ``"10th order, weighted"``).
    weighting : array_like, shape (F,) or (F, n), optional
        Magnitude of the output weighting filter, drawn in dB on a right-hand axis as in
        thesis Fig. 2-3.
    data_label : str
        Legend entry of ``data`` (e.g. ``"pos 2"`` when the overlays are other positions).
    title : str, optional

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        On shape mismatches, non-positive PSD values or non-finite input.
    """
    f = _freqs("freqs", freqs)
    d = as_2d(data, "data", rows=f.size)
    n = d.shape[1]
    labels = _names("names", names, n)
    units_ = _names("units", units, n)
    spectra = {}
    for label, psd in (models or {}).items():
        m = as_2d(psd, f"models[{label!r}]", rows=f.size)
        if m.shape != d.shape:
            raise ValueError(f"models[{label!r}] must have shape {d.shape}, got {m.shape}")
        spectra[label] = m
    w = None
    if weighting is not None:
        w = as_2d(weighting, "weighting", rows=f.size)
        if w.shape[1] not in (1, n):
            raise ValueError(f"weighting must have 1 or {n} columns, got {w.shape[1]}")
        w = np.broadcast_to(np.abs(w), (f.size, n))
    keep = f > 0
    if w is not None and np.any(w[keep] == 0):
        raise ValueError("weighting must be nonzero (plotted in dB)")
    for label, arr in [("data", d), *spectra.items()]:
        if np.any(arr[keep] <= 0):
            raise ValueError(f"{label} PSD must be > 0 (plotted on a log axis)")
    fig = _figure(7.0, 2.6 * n + 0.6)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for k, ax in enumerate(axes):
        ax.loglog(f[keep], d[keep, k], color="k", lw=1, label=str(data_label))
        for j, (label, arr) in enumerate(spectra.items()):
            ax.loglog(
                f[keep],
                arr[keep, k],
                ls=_MODEL_STYLES[j % len(_MODEL_STYLES)],
                lw=1.2,
                label=label,
            )
        ax.set_ylabel(f"PSD [({units_[k]})$^2$/Hz]")
        ax.set_title(labels[k], loc="left", fontsize="medium")
        ax.grid(True, which="both", alpha=0.3)
        handles, texts = ax.get_legend_handles_labels()
        top = ax
        if w is not None:
            top = ax.twinx()
            (line,) = top.semilogx(
                f[keep], 20 * np.log10(w[keep, k]), "-.", color="tab:red", label="weighting"
            )
            top.set_ylabel("weighting [dB]")
            handles, texts = [*handles, line], [*texts, "weighting"]
        # on the twin axis when there is one, so no curve is drawn over the legend
        top.legend(handles, texts, loc="best", fontsize="small")
    axes[-1].set_xlabel("frequency [Hz]")
    fig.suptitle(title or "Power spectral density: data vs model")
    return fig


def plot_vaf_heatmap(
    vaf: np.ndarray,
    outputs: Sequence[str],
    positions: Sequence[str | int],
    *,
    flagged: np.ndarray | None = None,
    reason: str | None = None,
    title: str | None = None,
) -> Figure:
    """Plot a VAF table as an annotated heat map (thesis Tables 2-1 .. 2-10).

    Parameters
    ----------
    vaf : array_like, shape (outputs, positions)
        Variance accounted for, in percent (may be negative for a model worse than 0).
    outputs : sequence of str
        Row labels (sensor outputs).
    positions : sequence of str or int
        Column labels (roving sensor positions).
    flagged : array_like of bool, shape (outputs, positions), optional
        Cells to mark (hatched, red frame, ``*`` after the value), e.g. the roving outputs
        at the positions the reference-observability check flags
        (:func:`cvip_sim.viz.vaf_flags.observability_flags`).
    reason : str, optional
        Why (and, with nothing flagged, what the check found), printed under the table.
    title : str, optional

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        On a non-2-D or non-finite table, label counts or a ``flagged`` shape that do not
        match.

    Notes
    -----
    The colour scale spans 0 .. 100 %; values below 0 take the lowest colour but the
    annotation shows the true value.
    """
    v = as_2d(vaf, "vaf", min_rows=1, promote=False, axes=("outputs", "positions"))
    rows = _names("outputs", outputs, v.shape[0])
    if isinstance(positions, str):
        raise TypeError("positions must be a sequence, not a single str")
    cols = tuple(str(p) for p in positions)
    if len(cols) != v.shape[1]:
        raise ValueError(f"positions must hold {v.shape[1]} labels, got {len(cols)}")
    marks = np.zeros(v.shape, dtype=bool)
    if flagged is not None:
        marks = np.asarray(flagged)
        if marks.shape != v.shape or marks.dtype != bool:
            raise ValueError(f"flagged must be a bool array of shape {v.shape}, got {marks.shape}")
    width = 1.4 + 0.65 * v.shape[1] + 1.8
    height = 0.9 + 0.42 * v.shape[0]
    if reason:
        import textwrap

        # wrapped to the figure width (about 11 characters per inch at this font size)
        note = textwrap.fill(str(reason), width=max(40, int(11 * width)), break_on_hyphens=False)
        lines = note.count("\n") + 1
        fig = _figure(width, height + 0.2 * lines + 0.2)
        ax, ax_note = fig.subplots(2, 1, height_ratios=(height, 0.2 * lines + 0.2))
        ax_note.axis("off")
        ax_note.text(0.0, 1.0, note, va="top", ha="left", fontsize="small", wrap=True)
    else:
        fig = _figure(width, height)
        ax = fig.add_subplot()
    image = ax.imshow(v, cmap="viridis", vmin=0.0, vmax=100.0, aspect="auto")
    for i in range(v.shape[0]):
        for j in range(v.shape[1]):
            shade = (np.clip(v[i, j], 0, 100)) / 100.0
            ax.text(
                j,
                i,
                f"{v[i, j]:.0f}%" + ("*" if marks[i, j] else ""),
                ha="center",
                va="center",
                fontsize="small",
                color="k" if shade > 0.6 else "w",
            )
    for i, j in zip(*np.nonzero(marks), strict=True):
        # a frame and hatching that stay visible on every colour of the map
        ax.add_patch(
            Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", ec="tab:red", lw=1.5)
        )
    ax.set_xticks(range(v.shape[1]), cols)
    ax.set_yticks(range(v.shape[0]), rows)
    ax.set_xlabel("roving sensor position")
    ax.set_title(title or "Variance accounted for on validation data")
    fig.colorbar(image, ax=ax, label="VAF [%]")
    return fig
