"""Figure of a residual analysis (:class:`ident.residuals.ResidualAnalysis`), as ``resid``.

One row per output: the autocorrelation of the residual (lags ``0..M``) and its
cross-correlation with every input (lags ``-M..M``), each with its confidence bounds
and the verdict in the title. Drawn on a private Agg canvas like :mod:`cvip_sim.viz.plots`
(no ``pyplot``); save with :func:`cvip_sim.viz.plots.save`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ident.residuals import ResidualAnalysis

__all__ = ["plot_residuals"]

_OK = "tab:blue"
_BAD = "tab:red"


def plot_residuals(
    analysis: ResidualAnalysis,
    *,
    outputs: Sequence[int] | None = None,
    title: str | None = None,
) -> Figure:
    """Auto- and cross-correlation of residuals with bounds (MATLAB ``resid``'s figure).

    Parameters
    ----------
    analysis : ResidualAnalysis
        From :func:`ident.residuals.residual_analysis` or
        :func:`ident.residuals.roving_residuals`.
    outputs : sequence of int, optional
        Indices of the outputs to draw (default all).
    title : str, optional
        Figure title (e.g. the roving position).

    Returns
    -------
    matplotlib.figure.Figure
        ``len(outputs)`` rows by ``1 + m`` columns; correlations outside their bounds
        are drawn in red, and each row's first title gives the verdicts (thesis 4-2-2's
        auto- and cross-correlation tests).

    Raises
    ------
    TypeError
        ``analysis`` is not a ResidualAnalysis.
    ValueError
        An index in ``outputs`` is out of range.
    """
    if not isinstance(analysis, ResidualAnalysis):
        raise TypeError(f"analysis must be a ResidualAnalysis, got {type(analysis).__name__}")
    n_out = len(analysis.output_names)
    rows = list(range(n_out)) if outputs is None else [int(i) for i in outputs]
    bad = [i for i in rows if not 0 <= i < n_out]
    if bad or not rows:
        raise ValueError(f"outputs must be indices in [0, {n_out}), got {list(outputs or [])}")
    m = len(analysis.input_names)
    fig = Figure(figsize=(3.2 * (1 + m), 2.2 * len(rows)), layout="constrained")
    FigureCanvasAgg(fig)  # a private Agg canvas: no pyplot, no global figure manager
    axes = np.asarray(fig.subplots(len(rows), 1 + m, squeeze=False))
    for r, i in enumerate(rows):
        name = analysis.output_names[i]
        ax = axes[r, 0]
        auto = analysis.auto[i]
        bound = analysis.auto_bound
        out = np.abs(auto) > bound
        out[0] = False  # r_e(0) = 1 by definition
        ax.vlines(analysis.lags, 0, auto, color=np.where(out, _BAD, _OK))
        ax.plot(analysis.lags, auto, ".", color=_OK)
        ax.axhspan(-bound, bound, color="0.85", zorder=0)
        verdict = "white" if analysis.white[i] else "NOT white"
        ax.set_title(f"{name}: {verdict} (p={analysis.whiteness_p[i]:.2g})", fontsize=8)
        ax.set_ylabel("autocorrelation", fontsize=8)
        for j in range(m):
            ax = axes[r, 1 + j]
            cross = analysis.cross[i, j]
            cb = analysis.cross_bound[i, j]
            out = np.abs(cross) > cb
            ax.vlines(analysis.cross_lags, 0, cross, color=np.where(out, _BAD, _OK))
            ax.axhspan(-cb, cb, color="0.85", zorder=0)
            ax.axvline(0, color="0.5", lw=0.5)
            head = f"{name} x {analysis.input_names[j]}"
            if j == 0:
                verdict = "independent" if analysis.independent[i] else "NOT independent"
                head += f": {verdict} (p={analysis.independence_p[i]:.2g})"
            ax.set_title(head, fontsize=8)
        for ax in axes[r]:
            ax.tick_params(labelsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("lag (samples)", fontsize=8)
    pct = f"{100 * analysis.confidence:g} %"
    fig.suptitle(
        (f"{title}: " if title else "") + f"residual correlations, {pct} bounds", fontsize=9
    )
    return fig
