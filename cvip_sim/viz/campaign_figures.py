"""Static figures of a roving campaign's identification: the flagged VAF cells.

The campaign's PSD figures are :func:`cvip_sim.viz.campaign.psd_figures` (one place for
the demo and ``cvip-sim roving --plots``).

- :func:`observability_flags` turns the reference-observability check of a
  :class:`ident.RovingModel` (thesis 2-2-5) into the cells of the VAF table it concerns
  and the reason printed under :func:`cvip_sim.viz.plots.plot_vaf_heatmap`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["ROVING_PREFIX", "observability_flags"]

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
