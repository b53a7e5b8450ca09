"""Stabilisation diagram of an order scan (:class:`ident.order_selection.StabilisationDiagram`).

Pole frequency against model order, consistent poles (found again at the previous order
within the diagram's tolerances) filled, others hollow, unstable poles (``|z| >= 1``) in
red; a second panel shows the damping ratio. The chosen order is marked. Drawn on a
private Agg canvas like :mod:`cvip_sim.viz.plots` (no pyplot, no global state).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from cvip_sim.viz.plots import _figure
from ident.order_selection import StabilisationDiagram

__all__ = ["plot_stabilisation"]


def plot_stabilisation(
    diagram: StabilisationDiagram,
    *,
    chosen: int | None = None,
    max_frequency: float | None = None,
    title: str = "Stabilisation diagram",
) -> Figure:
    """Figure of a stabilisation diagram: frequency and damping of every pole per order.

    Parameters
    ----------
    diagram : StabilisationDiagram
        From :func:`ident.order_selection.stabilisation_diagram` (or ``OrderScan.diagram``).
    chosen : int, optional
        Order to mark (e.g. ``OrderScan.order``).
    max_frequency : float, optional
        Upper frequency limit in Hz (default: Nyquist, ``sample_rate / 2``).
    title : str

    Returns
    -------
    matplotlib.figure.Figure
        Two axes sharing the order axis (vertical): frequency (Hz) and damping ratio.

    Raises
    ------
    TypeError
        If ``diagram`` is not a StabilisationDiagram.
    ValueError
        If the diagram holds no pole.
    """
    if not isinstance(diagram, StabilisationDiagram):
        raise TypeError(f"diagram must be a StabilisationDiagram, got {type(diagram).__name__}")
    if diagram.order.size == 0:
        raise ValueError("diagram holds no pole: nothing to plot")
    fig = _figure(9.0, 5.0)
    ax_f, ax_z = fig.subplots(1, 2, sharey=True, width_ratios=(3, 1))
    groups = (
        ("consistent, stable", diagram.consistent & diagram.stable, "tab:blue", "o", "full"),
        ("new, stable", ~diagram.consistent & diagram.stable, "tab:blue", "o", "none"),
        ("unstable |z| >= 1", ~diagram.stable, "tab:red", "x", "full"),
    )
    for label, mask, color, marker, fill in groups:
        if not mask.any():
            continue
        for ax, values in ((ax_f, diagram.frequency), (ax_z, diagram.damping)):
            ax.plot(
                values[mask],
                diagram.order[mask],
                linestyle="none",
                marker=marker,
                markersize=4,
                color=color,
                fillstyle=fill,
                label=label if ax is ax_f else None,
            )
    ax_f.set_xlabel("frequency (Hz)")
    ax_f.set_ylabel("model order")
    ax_f.set_xlim(0, max_frequency if max_frequency else diagram.sample_rate / 2)
    ax_z.set_xlabel("damping ratio")
    ax_z.set_xlim(
        max(-0.05, float(np.nanmin(diagram.damping))), min(1.0, float(np.nanmax(diagram.damping)))
    )
    if chosen is not None:
        for ax in (ax_f, ax_z):
            ax.axhline(chosen, color="0.3", linestyle="--", linewidth=0.8)
    ax_f.legend(loc="upper right", fontsize="small")
    ax_f.set_title(title)
    return fig
