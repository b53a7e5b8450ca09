"""Static figures of a roving campaign and its identification: PSDs and flagged VAF cells.

- :func:`plot_campaign_psds` writes the reference-pool and roving-triad PSD figures of a
  campaign, panels titled by channel and one legend entry per roving position (the
  older :func:`cvip_sim.viz.campaign.plot_campaign_psds` titles each panel with the
  first position and calls it "data");
- :func:`observability_flags` turns the reference-observability check of a
  :class:`ident.RovingModel` (thesis 2-2-5) into the cells of the VAF table it concerns
  and the reason printed under :func:`cvip_sim.viz.plots.plot_vaf_heatmap`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

__all__ = ["ROVING_PREFIX", "campaign_psd_figures", "observability_flags", "plot_campaign_psds"]

#: Prefix of the roving rows of the demo's VAF table (``"roving x"``).
ROVING_PREFIX = "roving "


def observability_flags(
    model: object, rows: Sequence[str], positions: Sequence[int]
) -> tuple[np.ndarray, str]:
    """Cells of a VAF table that the reference-observability check flags, and why.

    Parameters
    ----------
    model : ident.RovingModel
        Its ``unobservable_positions``, ``unexplained``, ``positions``, ``rov_names`` and
        ``observability`` (:class:`ident.observability.ObservabilityCheck`, may be None).
    rows : sequence of str
        VAF rows; the roving ones are ``"roving <channel>"``.
    positions : sequence of int
        VAF columns.

    Returns
    -------
    flagged : ndarray of bool, shape (len(rows), len(positions))
        The roving rows at every flagged position; at the position whose missed
        dynamics the check named, only the channels whose unexplained share exceeds the
        tolerance (all roving rows if none does).
    reason : str
        The check's verdict (:meth:`ObservabilityCheck.message`): which positions, the
        unexplained shares, the missed mode, the fix; with nothing flagged, that low VAF
        there is not a mode the reference pool misses.

    Raises
    ------
    ValueError
        If ``rows`` or ``positions`` is empty.

    Notes
    -----
    The unexplained share is the normalised residue of the roving step (thesis
    Eq. 2-50, 4-2-2), :func:`ident.observability.unexplained_shares`.
    """
    rows, positions = list(rows), [int(p) for p in positions]
    if not rows or not positions:
        raise ValueError("rows and positions must be non-empty")
    flagged = np.zeros((len(rows), len(positions)), dtype=bool)
    roving = [i for i, r in enumerate(rows) if r.startswith(ROVING_PREFIX)]
    check = getattr(model, "observability", None)
    bad = set(int(p) for p in getattr(model, "unobservable_positions", ()))
    rov_names = list(getattr(model, "rov_names", ()))
    for j, p in enumerate(positions):
        if p not in bad:
            continue
        chosen = roving
        missed = getattr(check, "missed", None)
        if missed is not None and check.missed_position == p and rov_names:
            over = {rov_names[k] for k, s in enumerate(missed.channel_shares) if s > check.tol}
            chosen = [i for i in roving if rows[i][len(ROVING_PREFIX) :] in over] or roving
        flagged[chosen, j] = True
    if check is not None:
        verdict = check.message()
    else:
        shares = ", ".join(
            f"{p}: {100 * h:.1f} %"
            for p, h in zip(
                getattr(model, "positions", ()), getattr(model, "unexplained", ()), strict=True
            )
        )
        verdict = (
            f"unobservable positions {sorted(bad)}; unexplained share per position {shares}"
            if bad
            else f"no position flagged (unexplained share per position {shares})"
        )
    named = getattr(getattr(check, "missed", None), "channel_shares", None) is not None
    others = sorted((bad - {getattr(check, "missed_position", None)}) & set(positions))
    if named and others:
        # the per-channel shares come from the worst position only (missed_dynamics)
        verdict += (
            f". Per-channel shares are measured at position {check.missed_position} only: at "
            f"positions {tuple(others)} every roving channel is marked"
        )
    if flagged.any():
        reason = f"* hatched: reference-observability check (thesis 2-2-5): {verdict}."
    else:
        reason = (
            f"Reference-observability check (thesis 2-2-5): {verdict}. No cell is flagged: "
            "a low VAF here is not explained by a mode the reference pool misses."
        )
    return flagged, reason


def campaign_psd_figures(psds: Mapping) -> dict[str, Figure]:
    """PSD figures of a campaign by file stem: ``psd_<phase>_reference`` and
    ``psd_<phase>_roving`` per phase.

    Parameters
    ----------
    psds : mapping of (position, phase) to ExperimentPSD
        E.g. :attr:`cvip_sim.viz.campaign.CampaignLogger.psds`.

    Returns
    -------
    dict of str to Figure

    Raises
    ------
    ValueError
        If ``psds`` is empty.

    Notes
    -----
    The reference figure shows the mean PSD over the phase's experiments (the reference
    sensors do not move); the roving figure has one panel per roving channel, titled by
    the channel, and one curve per position, each labelled ``pos <k>``.
    """
    from cvip_sim.viz.campaign import reference_psds
    from cvip_sim.viz.plots import plot_psd

    if not psds:
        raise ValueError("psds is empty: no experiment to plot")
    figures = {}
    for phase, (freqs, ref, names, units) in reference_psds(psds).items():
        runs = [(pos, p) for (pos, ph), p in sorted(psds.items()) if ph == phase]
        figures[f"psd_{phase}_reference"] = plot_psd(
            freqs,
            ref,
            names,
            units,
            data_label=f"mean of {len(runs)} experiments",
            title=f"Reference pool, phase {phase}",
        )
        if not runs[0][1].roving.shape[1]:
            continue
        (pos0, first), rest = runs[0], runs[1:]
        figures[f"psd_{phase}_roving"] = plot_psd(
            first.freqs,
            first.roving,
            [f"roving {n}" for n in first.rov_names],
            first.rov_units,
            models={f"pos {pos}": p.roving for pos, p in rest},
            data_label=f"pos {pos0}",
            title=f"Roving triad, phase {phase}: one curve per position",
        )
    return figures


def plot_campaign_psds(psds: Mapping, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write the figures of :func:`campaign_psd_figures` as ``<stem>.png`` into ``out_dir``.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ValueError
        If ``psds`` is empty.
    FileNotFoundError
        If ``out_dir`` is not a directory.
    """
    from cvip_sim.viz.plots import save

    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise FileNotFoundError(f"out_dir is not a directory: {out_dir}")
    return [save(fig, out_dir / f"{stem}.png") for stem, fig in campaign_psd_figures(psds).items()]
