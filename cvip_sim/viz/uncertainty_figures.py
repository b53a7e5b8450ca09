"""Bode magnitude with the confidence band of a refined model (issue 16 item 4).

``plot_bode_bands``  ``|G|`` of every chosen input-output pair on log axes with the
                     shaded band of :func:`ident.uncertainty.frequency_response_bands`
                     (the level in the legend), the true response overlaid if given

Drawn like :mod:`cvip_sim.viz.frequency_figures`: a private Agg canvas (no ``pyplot``),
every axis with its quantity and unit; write it with :func:`cvip_sim.viz.plots.save`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from cvip_sim.viz.plots import _figure
from ident.uncertainty import FrequencyResponseBands

__all__ = ["plot_bode_bands"]


def _pick(names: tuple[str, ...], chosen: Sequence[str] | None, what: str) -> list[int]:
    if chosen is None:
        return list(range(len(names)))
    if isinstance(chosen, str):
        raise TypeError(f"{what} must be a sequence of names, not a single str")
    out = []
    for name in chosen:
        if name not in names:
            raise KeyError(f"unknown {what[:-1]} {name!r}; the bands have {list(names)}")
        out.append(names.index(name))
    if not out:
        raise ValueError(f"{what} must name at least one port")
    return out


def plot_bode_bands(
    bands: FrequencyResponseBands,
    *,
    units: Mapping[str, str],
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    true_magnitude: np.ndarray | None = None,
    title: str | None = None,
) -> Figure:
    """``|G|`` with its shaded confidence band, one column per input, one row per output.

    Parameters
    ----------
    bands : FrequencyResponseBands
        Of :func:`ident.uncertainty.frequency_response_bands` (frequencies > 0 are drawn
        on a log axis).
    units : mapping of str to str
        Unit of every drawn input and output by name; the axis reads ``|G| [out/in]``.
    inputs, outputs : sequence of str, optional
        Ports to draw (default all).
    true_magnitude : ndarray, shape like ``bands.magnitude``, optional
        A reference ``|G|`` (e.g. the true system) drawn over the band.
    title : str, optional

    Returns
    -------
    Figure

    Raises
    ------
    TypeError
        ``bands`` is not a FrequencyResponseBands.
    KeyError
        A port or unit name that is not there.
    ValueError
        ``true_magnitude`` of the wrong shape or not finite, or no frequency above 0.
    """
    if not isinstance(bands, FrequencyResponseBands):
        raise TypeError(f"bands must be a FrequencyResponseBands, got {type(bands).__name__}")
    ins = _pick(bands.input_names, inputs, "inputs")
    outs = _pick(bands.output_names, outputs, "outputs")
    if true_magnitude is not None:
        true_magnitude = np.asarray(true_magnitude, dtype=float)
        if true_magnitude.shape != bands.magnitude.shape:
            raise ValueError(
                f"true_magnitude must have shape {bands.magnitude.shape}, got "
                f"{true_magnitude.shape}"
            )
        if not np.all(np.isfinite(true_magnitude)):
            raise ValueError("true_magnitude must be finite")
    for name in [bands.input_names[i] for i in ins] + [bands.output_names[o] for o in outs]:
        if name not in units:
            raise KeyError(f"units has no entry for {name!r} (needed for the |G| axis)")
    keep = bands.frequencies > 0
    if not np.any(keep):
        raise ValueError("bands has no frequency above 0 Hz to draw on a log axis")
    f = bands.frequencies[keep]
    mag, lo, hi = bands.magnitude[keep], bands.lower[keep], bands.upper[keep]
    # The band's lower edge may reach 0 (a band as wide as |G|): floor it for the log axis.
    floor = 1e-6 * np.max(hi)
    fig = _figure(3.6 * len(ins) + 0.4, 2.2 * len(outs) + 0.6)
    axes = fig.subplots(len(outs), len(ins), sharex=True, squeeze=False)
    pct = f"{100 * bands.level:g} %"
    for c, ii in enumerate(ins):
        for r, oi in enumerate(outs):
            ax = axes[r, c]
            u_in, u_out = units[bands.input_names[ii]], units[bands.output_names[oi]]
            ax.fill_between(
                f,
                np.maximum(lo[:, oi, ii], floor),
                hi[:, oi, ii],
                color="tab:blue",
                alpha=0.3,
                lw=0,
                label=f"{pct} band",
            )
            ax.loglog(f, mag[:, oi, ii], color="tab:blue", lw=1.2, label="refined model")
            if true_magnitude is not None:
                ax.loglog(f, true_magnitude[keep][:, oi, ii], "k--", lw=1.0, label="true")
            ax.set_title(f"{bands.input_names[ii]} -> {bands.output_names[oi]}", fontsize="medium")
            ax.set_ylabel(f"|G| [{u_out}/{u_in}]")
            ax.grid(True, which="both", alpha=0.3)
            if r == 0 and c == 0:
                ax.legend(fontsize="small")
        axes[-1, c].set_xlabel("frequency [Hz]")
    fig.suptitle(title or f"Bode magnitude with {pct} confidence band (first order)")
    return fig
