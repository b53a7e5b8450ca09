"""Frequency-response figures: Bode (magnitude and phase) and transmissibility.

Split from :mod:`cvip_sim.viz.plots` (whose private helpers they use) to keep both
modules short. Like there, every figure is drawn on a private Agg canvas (no ``pyplot``)
and every axis carries its quantity and unit.

``plot_bode``              magnitude [out/in] and phase [deg], one column per input,
                           identified against true model where both are given
``plot_transmissibility``  open- vs closed-loop transmissibility per path, the H1
                           estimate masked where its coherence is below a threshold, the
                           coherence in its own panel, the linear model overlaid
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import control
import numpy as np
from matplotlib.figure import Figure

from cvip_sim.viz.plots import _figure, _freqs, _names
from ident.arrays import as_2d

__all__ = ["MIN_COHERENCE", "plot_bode", "plot_transmissibility"]

#: Coherence below which an H1 estimate is not drawn: at gamma^2 = 0.8 with 8 Welch
#: averages the random error of |H1| is about 18 % (Bendat & Piersol, Eq. 9.90).
MIN_COHERENCE = 0.8


def _port_index(sys: control.StateSpace, which: str, key: str | int) -> int:
    labels = list(sys.input_labels if which == "input" else sys.output_labels)
    if isinstance(key, str):
        if key not in labels:
            raise KeyError(f"unknown {which} {key!r}; the system's {which}s are {labels}")
        return labels.index(key)
    if isinstance(key, bool) or not isinstance(key, int | np.integer):
        raise TypeError(f"{which} must be a name or an int index, got {key!r}")
    if not 0 <= key < len(labels):
        raise ValueError(f"{which} index must be in 0..{len(labels) - 1}, got {key}")
    return int(key)


def _response(sys: control.StateSpace, f: np.ndarray) -> np.ndarray:
    omega = 2 * np.pi * f
    x = np.exp(1j * omega * sys.dt) if sys.isdtime(strict=True) else 1j * omega
    return np.asarray(sys(x, squeeze=False))


def _unit(units: Mapping[str, str], name: str, what: str) -> str:
    if name not in units:
        raise KeyError(f"units has no entry for {what} {name!r} (needed for the |G| axis)")
    return str(units[name])


def plot_bode(
    identified: control.StateSpace,
    true: control.StateSpace | None,
    *,
    units: Mapping[str, str],
    inputs: Sequence[str | int] | None = None,
    outputs: Sequence[str | int] | None = None,
    f_min: float | None = None,
    f_max: float | None = None,
    n_points: int = 400,
    labels: tuple[str, str] = ("identified", "true"),
    title: str | None = None,
) -> Figure:
    """Bode magnitude and phase of an identified model, against the true one if given.

    Parameters
    ----------
    identified : control.StateSpace
        Discrete (``dt > 0``) or continuous model with named ports.
    true : control.StateSpace or None
        Model with the same port names (looked up by name) overlaid; None draws only
        ``identified``.
    units : mapping of str to str
        Unit of every drawn input and output by name (e.g. ``{"vc_1": "A", "acc_1_x":
        "m/s^2"}``); the magnitude axis reads ``|G| [out/in]``.
    inputs, outputs : sequence of str or int, optional
        Ports to draw (default all of ``identified``'s); one column per input, a
        magnitude and a phase row per output.
    f_min, f_max : float, optional
        Hz. ``f_max`` defaults to the Nyquist frequency of the discrete model(s) and is
        required when both are continuous; ``f_min`` defaults to ``f_max / 1000``.
    n_points : int
        Log-spaced frequencies.
    labels : (str, str)
        Legend entries of the identified and the true model.
    title : str, optional

    Returns
    -------
    Figure
        ``2 len(outputs)`` rows by ``len(inputs)`` columns.

    Raises
    ------
    TypeError
        If a model is not a ``StateSpace``.
    KeyError
        On a port name a model or ``units`` does not have.
    ValueError
        On an empty port list, a bad frequency range or ``f_max`` above a discrete
        model's Nyquist frequency.

    Notes
    -----
    ``G(z)`` at ``z = exp(j 2 pi f dt)`` (discrete) or ``G(s)`` at ``s = j 2 pi f``; the
    phase is unwrapped along frequency and shown in degrees.
    """
    models = [("identified", identified)] + ([] if true is None else [("true", true)])
    for name, sys in models:
        if not isinstance(sys, control.StateSpace):
            raise TypeError(f"{name} must be a control.StateSpace, got {type(sys).__name__}")
        if sys.dt is True:
            raise ValueError(f"{name} is discrete with an unspecified dt (True); give it dt > 0")
    ins = [_port_index(identified, "input", k) for k in (inputs or range(identified.ninputs))]
    outs = [_port_index(identified, "output", k) for k in (outputs or range(identified.noutputs))]
    if not ins or not outs:
        raise ValueError("inputs and outputs must each name at least one port")
    in_names = [identified.input_labels[i] for i in ins]
    out_names = [identified.output_labels[o] for o in outs]
    t_idx = None
    if true is not None:
        t_idx = (
            [_port_index(true, "input", n) for n in in_names],
            [_port_index(true, "output", n) for n in out_names],
        )
    nyquist = [0.5 / s.dt for _, s in models if s.isdtime(strict=True)]
    if f_max is None:
        if not nyquist:
            raise ValueError("f_max is required when both models are continuous")
        f_max = min(nyquist)
    if nyquist and f_max > min(nyquist) * (1 + 1e-12):
        raise ValueError(
            f"f_max = {f_max:g} Hz is above the Nyquist frequency {min(nyquist):g} Hz"
        )
    f_min = f_max / 1000.0 if f_min is None else f_min
    if not (np.isfinite(f_min) and np.isfinite(f_max) and 0 < f_min < f_max):
        raise ValueError(f"need 0 < f_min < f_max, got f_min={f_min}, f_max={f_max}")
    if not isinstance(n_points, int) or n_points < 2:
        raise ValueError(f"n_points must be an int >= 2, got {n_points!r}")
    in_units = [_unit(units, n, "input") for n in in_names]
    out_units = [_unit(units, n, "output") for n in out_names]
    f = np.logspace(np.log10(f_min), np.log10(f_max), n_points)
    h_id = _response(identified, f)
    h_true = None if true is None else _response(true, f)
    cols, rows = len(ins), 2 * len(outs)
    fig = _figure(3.6 * cols + 0.4, 1.9 * rows + 0.6)
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
    for c, ii in enumerate(ins):
        for r, oi in enumerate(outs):
            ax_m, ax_p = axes[2 * r, c], axes[2 * r + 1, c]
            curves = [(h_id[oi, ii], "--", "tab:orange", labels[0])]
            if h_true is not None:
                curves.insert(0, (h_true[t_idx[1][r], t_idx[0][c]], "-", "k", labels[1]))
            for h, ls, color, label in curves:
                ax_m.loglog(f, np.abs(h), ls, color=color, lw=1.2, label=label)
                ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(h))), ls, color=color, lw=1.2)
            ax_m.set_title(f"{in_names[c]} -> {out_names[r]}", fontsize="medium")
            ax_m.set_ylabel(f"|G| [{out_units[r]}/{in_units[c]}]")
            ax_p.set_ylabel("phase [deg]")
            for ax in (ax_m, ax_p):
                ax.grid(True, which="both", alpha=0.3)
            if r == 0 and c == 0:
                ax_m.legend(fontsize="small")
        axes[-1, c].set_xlabel("frequency [Hz]")
    what = "identified vs true model" if true is not None else "identified model"
    fig.suptitle(title or f"Bode magnitude and phase: {what}")
    return fig


def _coherence(name: str, value: object, shape: tuple[int, int]) -> np.ndarray:
    c = as_2d(value, name, rows=shape[0])
    if c.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {c.shape}")
    if np.any((c < 0) | (c > 1 + 1e-9)):
        raise ValueError(f"{name} must lie in [0, 1]")
    return c


def plot_transmissibility(
    freqs: np.ndarray,
    open_loop: np.ndarray,
    closed_loop: np.ndarray,
    names: Sequence[str],
    *,
    coherence_open: np.ndarray | None = None,
    coherence_closed: np.ndarray | None = None,
    min_coherence: float = MIN_COHERENCE,
    model: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    units: Sequence[str] | None = None,
    title: str | None = None,
) -> Figure:
    """Open- against closed-loop transmissibility magnitude, one panel per path.

    Parameters
    ----------
    freqs : array_like, shape (F,)
        Hz, strictly increasing; a 0 Hz bin is dropped (log axis).
    open_loop, closed_loop : array_like, shape (F, n)
        Transmissibilities (complex or magnitudes), e.g. the H1 estimates from the
        pedestal to the POI.
    names : sequence of str, length n
        Path names (``"pedestal a_z -> POI a_z"``).
    coherence_open, coherence_closed : array_like, shape (F, n), optional
        Coherence ``gamma^2`` of each estimate. Given, every path gets a coherence panel
        below its magnitude, and the estimate is not drawn (NaN) where its coherence is
        below ``min_coherence``: there it is noise, not transmissibility.
    min_coherence : float
        Threshold in ``(0, 1)``; default :data:`MIN_COHERENCE`.
    model : (freqs, open, closed), optional
        The linear model's transmissibilities on their own grid (``(Fm,)``, ``(Fm, n)``,
        ``(Fm, n)``), drawn as thin lines under the estimates.
    units : sequence of str, length n, optional
        Unit of each path's ratio (default ``"-"``: same quantity in and out).
    title : str, optional

    Returns
    -------
    Figure

    Raises
    ------
    ValueError
        On shape mismatches, zero magnitudes, non-finite input, a coherence outside
        ``[0, 1]`` or a threshold outside ``(0, 1)``.

    Notes
    -----
    The H1 estimate ``S_yx S_xx^+`` is biased and noisy where output noise (sensor noise
    fed back by a controller) dominates; its coherence is then low, which is why the
    masked estimate and the coherence panel are shown together (thesis 3-2).
    """
    f = _freqs("freqs", freqs)
    ol = np.abs(as_2d(open_loop, "open_loop", rows=f.size, dtype=complex))
    cl = np.abs(as_2d(closed_loop, "closed_loop", rows=f.size, dtype=complex))
    if ol.shape != cl.shape:
        raise ValueError(
            f"open_loop and closed_loop must have the same shape, got {ol.shape} and {cl.shape}"
        )
    keep = f > 0
    if np.any(ol[keep] == 0) or np.any(cl[keep] == 0):
        raise ValueError("transmissibility magnitudes must be nonzero (plotted on a log axis)")
    n = ol.shape[1]
    labels = _names("names", names, n)
    units_ = ("-",) * n if units is None else _names("units", units, n)
    if not 0 < min_coherence < 1:
        raise ValueError(f"min_coherence must be in (0, 1), got {min_coherence!r}")
    coh = None
    if (coherence_open is None) != (coherence_closed is None):
        raise ValueError("give both coherence_open and coherence_closed, or neither")
    if coherence_open is not None:
        coh = (
            _coherence("coherence_open", coherence_open, ol.shape),
            _coherence("coherence_closed", coherence_closed, ol.shape),
        )
    lin = None
    if model is not None:
        fm = _freqs("model freqs", model[0])
        lin = [np.abs(as_2d(m, f"model {k}", rows=fm.size, dtype=complex)) for k, m in
               (("open", model[1]), ("closed", model[2]))]  # fmt: skip
        if any(m.shape[1] != n for m in lin):
            raise ValueError(f"model transmissibilities must have {n} columns")
        mk = fm > 0
    rows = n * (2 if coh else 1)
    ratios = [3, 1] * n if coh else [1] * n
    fig = _figure(6.5, (3.3 if coh else 2.5) * n + 0.6)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False, height_ratios=ratios)[:, 0]
    for k in range(n):
        ax = axes[2 * k] if coh else axes[k]
        if lin is not None:
            ax.loglog(fm[mk], lin[0][mk, k], color="0.35", lw=0.8, ls=":",
                      label="open loop, linear model")  # fmt: skip
            ax.loglog(fm[mk], lin[1][mk, k], color="tab:blue", lw=0.8, ls=":",
                      label="closed loop, linear model")  # fmt: skip
        o, c = ol[keep, k], cl[keep, k]
        if coh:
            o = np.where(coh[0][keep, k] >= min_coherence, o, np.nan)
            c = np.where(coh[1][keep, k] >= min_coherence, c, np.nan)
        est = " (H1)" if coh else ""
        ax.loglog(f[keep], o, color="0.35", lw=1.2, label=f"open loop{est}")
        ax.loglog(f[keep], c, color="tab:blue", lw=1.4, label=f"closed loop{est}")
        ax.axhline(1.0, color="k", lw=0.6, ls=":")
        ax.set_ylabel(f"|T| [{units_[k]}]")
        ax.set_title(labels[k], loc="left", fontsize="medium")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="x-small", loc="lower left")
        if coh:
            ax.set_title(f"H1 drawn where $\\gamma^2 \\geq$ {min_coherence:g}",
                         loc="right", fontsize="small")  # fmt: skip
            ax_c = axes[2 * k + 1]
            ax_c.semilogx(f[keep], coh[0][keep, k], color="0.35", lw=1.0, label="open loop")
            ax_c.semilogx(f[keep], coh[1][keep, k], color="tab:blue", lw=1.0,
                          label="closed loop")  # fmt: skip
            ax_c.axhline(min_coherence, color="tab:red", lw=0.8, ls="--")
            ax_c.set_ylim(0, 1.05)
            ax_c.set_ylabel("coherence $\\gamma^2$ [-]")
            ax_c.grid(True, which="both", alpha=0.3)
    axes[-1].set_xlabel("frequency [Hz]")
    fig.suptitle(title or "Transmissibility: open vs closed loop")
    return fig
