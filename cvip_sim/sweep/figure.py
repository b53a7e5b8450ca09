"""The figure of a sweep: one metric against one parameter, a curve per group (issue 20).

Replicates of a point (same parameters, other seeds) are summarised by their median, with
the range of the replicates as a band; failed points are left out. The spec's ``figure``
table names the axes (:attr:`~cvip_sim.sweep.spec.SweepSpec.figure`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["plot_sweep", "summarise"]


def summarise(
    table: Mapping[str, np.ndarray], x: str, y: str, group: str = ""
) -> dict[object, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per group value: ``(x values, median, min, max)`` of ``y`` over the replicates.

    Parameters
    ----------
    table : mapping of str to array
        Columns of a sweep table (:func:`cvip_sim.sweep.read_table`).
    x, y : str
        Parameter column on the horizontal axis, metric column on the vertical one.
    group : str
        Parameter column giving one curve per value ("" for one curve).
    """
    for name in (x, y, group):
        if name and name not in table:
            raise KeyError(f"figure: no column {name!r} in the table; columns: {sorted(table)}")
    ok = np.asarray(table["status"]) == "ok"
    groups = np.asarray(table[group]) if group else np.zeros(ok.size)
    out = {}
    for g in dict.fromkeys(groups[ok].tolist()):
        rows = ok & (groups == g)
        xs = np.unique(np.asarray(table[x])[rows])
        ys = [np.asarray(table[y], dtype=float)[rows & (np.asarray(table[x]) == v)] for v in xs]
        out[g] = (xs, *(np.array([f(v) for v in ys]) for f in (np.median, np.min, np.max)))
    return out


def plot_sweep(
    table: Mapping[str, np.ndarray],
    x: str,
    y: str | Sequence[str],
    group: str = "",
    ylabel: str = "",
) -> Figure:
    """Plot :func:`summarise`: median line and replicate range band per group.

    ``y`` may name several metrics (e.g. the merged and the single-experiment VAF): one
    curve each (per group), on one axis. ``ylabel`` names the axis (default: the metric,
    or "value" for several).
    """
    ys = [y] if isinstance(y, str) else list(y)
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    FigureCanvasAgg(fig)  # no pyplot, no global figure manager
    ax = fig.add_subplot()
    for metric in ys:
        for g, (xs, med, lo, hi) in summarise(table, x, metric, group).items():
            parts = ([metric] if len(ys) > 1 else []) + ([f"{group} = {g}"] if group else [])
            (line,) = ax.plot(xs, med, "o-", label=", ".join(parts) or None)
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
    ax.set_xlabel(x)
    ax.set_ylabel(ylabel or (ys[0] if len(ys) == 1 else "value"))
    ax.grid(True, alpha=0.3)
    if group or len(ys) > 1:
        ax.legend(fontsize="small")
    return fig
