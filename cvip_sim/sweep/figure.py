"""The figure of a sweep: one metric against one parameter, a curve per group (issue 20).

Replicates of a point (same parameters, other seeds) are summarised by their median, with
the range of the replicates as a band; failed points are left out. The spec's ``figure``
table names the axes (:attr:`~cvip_sim.sweep.spec.SweepSpec.figure`).
"""

from __future__ import annotations

from collections.abc import Mapping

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


def plot_sweep(table: Mapping[str, np.ndarray], x: str, y: str, group: str = "") -> Figure:
    """Plot :func:`summarise`: median line and replicate range band per group."""
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    FigureCanvasAgg(fig)  # no pyplot, no global figure manager
    ax = fig.add_subplot()
    for g, (xs, med, lo, hi) in summarise(table, x, y, group).items():
        label = f"{group} = {g}" if group else None
        (line,) = ax.plot(xs, med, "o-", label=label)
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.grid(True, alpha=0.3)
    if group:
        ax.legend()
    return fig
