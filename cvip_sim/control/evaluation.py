"""Figures of merit of a closed-loop run against its open-loop reference (thesis 3-2).

The CVIP feedback minimises the power of ``e = J a_pl``, the payload (POI) acceleration
through the weighting ``J`` (thesis 3-2, Figure 3-2). :func:`evaluate` compares a run of
:func:`cvip_sim.control.closed_loop.run_closed_loop` with the run of
:func:`~cvip_sim.control.closed_loop.run_open_loop` under the same disturbance and returns
a :class:`LoopReport`: POI RMS and weighted-RMS reductions, PSDs, the H1 transmissibility
from the pedestal bottom to the POI, the piezo-command usage and, with a linear model, the
stability verdict, the damping of the passive modes (:data:`PASSIVE_BANDS`) and the exact
transmissibility on a fine grid. The computations are those of
:mod:`cvip_sim.control.metrics`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from cvip_sim.control.closed_loop import LoopRecord
from cvip_sim.control.metrics import loops, signals, transmissibility
from cvip_sim.control.ports import VOICE_COIL_NAMES
from cvip_sim.sim.plant import TRUTH_COMPONENTS, TRUTH_UNITS

__all__ = [
    "AGREEMENT_DB",
    "PASSIVE_BANDS",
    "LoopReport",
    "Resolution",
    "evaluate",
    "peak_discrepancy_note",
    "welch_resolution",
]

#: Bands (Hz) around the passive modes: the piston near 16 Hz, the tilt/sway pairs near 30 Hz.
PASSIVE_BANDS: tuple[tuple[float, float], ...] = ((5.0, 22.0), (22.0, 45.0))

#: Largest H1-vs-linear-model peak difference (dB) reported without an explanation.
AGREEMENT_DB = 3.0


@dataclass(frozen=True)
class Resolution:
    """The Welch segment a transmissibility estimate needs to resolve a resonance peak.

    Attributes
    ----------
    bandwidth_hz : float
        Half-power bandwidth ``2 zeta f_n`` of the narrowest mode to resolve.
    required_nperseg : int
        Segment length (a power of two) whose bin spacing ``fs / N`` is at most
        ``bandwidth_hz / bins_per_bandwidth``.
    nperseg : int
        Segment length used: ``required_nperseg``, shortened on a shorter record to the
        longest segment of which it still holds ``min_segments`` (a multiple coherence or
        an H1 of six inputs averaged over fewer segments than inputs is meaningless).
    resolution_hz : float
        Bin spacing ``fs / nperseg`` of the estimate.
    record_needed_s : float
        Record (after the transient) holding ``min_segments`` half-overlapping segments of
        ``required_nperseg`` samples.
    resolved : bool
        ``nperseg == required_nperseg``.
    """

    bandwidth_hz: float
    required_nperseg: int
    nperseg: int
    resolution_hz: float
    record_needed_s: float
    resolved: bool


def welch_resolution(
    bandwidth_hz: float,
    sample_rate: float,
    n_samples: int,
    *,
    bins_per_bandwidth: float = 2.5,
    min_segments: int = 8,
) -> Resolution:
    """Welch segment length that resolves a peak of half-power bandwidth ``bandwidth_hz``.

    A Hann-windowed Welch (and H1) estimate is the true spectrum smoothed by the window's
    spectral kernel, about four bins wide, so a resonance narrower than a few bins loses
    its top. For a single mode ``|H|`` (half-power band ``B = 2 zeta f_n``, thesis 3-2's
    passive modes; 0.32 Hz for the 16 Hz piston at zeta 0.01) the smoothed peak falls
    short of the true one by 3.2 dB at ``fs/N = 0.76 B``, 1.2 dB at ``0.38 B`` and 0.4 dB
    at ``0.19 B`` (computed for 1 kHz, f_n = 16 Hz by convolving ``H`` with the Hann
    kernel): ``bins_per_bandwidth = 2.5`` keeps the bias near 1 dB, inside the 3 dB the
    report accepts, with room left for the estimate's variance.

    Parameters
    ----------
    bandwidth_hz : float
        Half-power bandwidth of the narrowest mode, Hz (> 0).
    sample_rate : float
        Hz (> 0).
    n_samples : int
        Samples of the record analysed (>= 16).
    bins_per_bandwidth : float
        Frequency bins per half-power bandwidth (>= 1).
    min_segments : int
        Averaged segments (50 % overlap) the needed record holds (>= 1).

    Returns
    -------
    Resolution

    Raises
    ------
    ValueError
        A non-positive or non-finite argument, ``bins_per_bandwidth < 1``, ``min_segments
        < 1`` or ``n_samples < 16``.
    """
    for name, val in (("bandwidth_hz", bandwidth_hz), ("sample_rate", sample_rate)):
        if not (np.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive finite number, got {val!r}")
    if not (np.isfinite(bins_per_bandwidth) and bins_per_bandwidth >= 1):
        raise ValueError(f"bins_per_bandwidth must be >= 1, got {bins_per_bandwidth!r}")
    if int(min_segments) < 1:
        raise ValueError(f"min_segments must be >= 1, got {min_segments!r}")
    if int(n_samples) < 16:
        raise ValueError(f"n_samples must be >= 16, got {n_samples!r}")
    required = int(2 ** np.ceil(np.log2(bins_per_bandwidth * sample_rate / bandwidth_hz)))
    # K half-overlapping segments of N samples span (K + 1) N / 2 samples.
    used = int(min(required, max(16, 2 * int(n_samples) // (int(min_segments) + 1))))
    return Resolution(
        bandwidth_hz=float(bandwidth_hz),
        required_nperseg=required,
        nperseg=used,
        resolution_hz=float(sample_rate / used),
        record_needed_s=float(required * (int(min_segments) + 1) / 2 / sample_rate),
        resolved=used >= required,
    )


def peak_discrepancy_note(
    estimate_db: float,
    model_db: float,
    resolution: Resolution | None,
    *,
    transient: float = 0.0,
    coherence: float | None = None,
) -> str:
    """Why an H1 peak and the linear model's peak differ, or that they agree.

    Returns ``"agrees within 3 dB"`` when ``|estimate_db - model_db| <=``
    :data:`AGREEMENT_DB`; otherwise the reason: an estimate below the model from a segment
    too short for the mode's half-power band (:func:`welch_resolution`), with the
    ``--duration`` (record needed plus ``transient``) that resolves it; an estimate above
    the model is never put down to the resolution (the window's smoothing only lowers a
    peak), nor is one from a resolved segment: those name the estimate's coherence at the
    peak and the remaining causes (too few averages, the simulator's non-linearity).

    Parameters
    ----------
    estimate_db, model_db : float
        Peak of the H1 estimate and of the linear model's exact transmissibility, dB.
    resolution : Resolution or None
        The estimate's segment (:attr:`LoopReport.resolution`).
    transient : float
        Seconds the evaluation drops, added to the record needed for ``--duration``.
    coherence : float, optional
        Multiple coherence of the output at the H1 peak.
    """
    diff = float(estimate_db - model_db)
    if abs(diff) <= AGREEMENT_DB:
        return f"agrees within {AGREEMENT_DB:g} dB"
    head = f"H1 {diff:+.1f} dB off the linear model"
    if resolution is None:
        return f"{head}: no linear-model mode to judge the resolution by"
    res = resolution
    coh = "" if coherence is None else f", coherence {coherence:.2f} at the peak"
    duration = np.ceil(res.record_needed_s + transient)
    if not res.resolved and diff < 0:
        return (
            f"{head}: peak not resolved: resolution {res.resolution_hz:.3g} Hz vs bandwidth "
            f"{res.bandwidth_hz:.3g} Hz; run --duration {duration:g}"
        )
    if not res.resolved:
        # Smearing by the window only lowers a peak: it cannot explain an estimate above.
        return (
            f"{head}: not from the resolution (resolution {res.resolution_hz:.3g} Hz vs "
            f"bandwidth {res.bandwidth_hz:.3g} Hz lowers a peak, not raises it{coh}): "
            f"estimate variance of a short record or the simulator departing from its "
            f"linearisation; run --duration {duration:g}"
        )
    return (
        f"{head} although resolved (resolution {res.resolution_hz:.3g} Hz vs bandwidth "
        f"{res.bandwidth_hz:.3g} Hz{coh}): estimate variance (too few averages or low "
        "coherence) or the simulator departing from its linearisation"
    )


@dataclass(frozen=True)
class LoopReport:
    """The figures of one closed-loop run against its open-loop reference.

    Attributes
    ----------
    name : str
        Controller label.
    truth_names : tuple of str
        Column order of the 6-DOF arrays (``alpha_x .. a_z``).
    poi_rms_open, poi_rms_closed, poi_reduction_db : ndarray, shape (6,)
        POI acceleration RMS (mean removed, after ``transient``) and ``20 log10(open /
        closed)``.
    weighted_rms_open, weighted_rms_closed, weighted_reduction_db : float
        RMS (root of the summed mean squares) of ``e = J a_poi`` over the objective
        components, and its reduction.
    psd_freqs : ndarray
        Hz.
    poi_psd_open, poi_psd_closed : ndarray, shape (F, 6)
        POI acceleration PSDs.
    transmissibility_open, transmissibility_closed : transmissibility.Transmissibility
        H1 from the 6-DOF pedestal bottom to the 6-DOF POI (at most three directions:
        the voice coils are the only independent sources).
    exact_open, exact_closed : transmissibility.Transmissibility or None
        The same quantity from the linear model on a fine grid
        (:func:`cvip_sim.control.metrics.transmissibility.transmissibility_exact`, with each
        record's own input scaling, so it is what the H1 estimate converges to); None
        without a linear model.
    actuator : signals.ActuatorUsage
        Piezo command RMS, peak, saturation (against the clipping bounds).
    stability : loops.Stability or None
        From the loop's eigenvalues on the linear model (None without one).
    modes_open, modes_closed : list of loops.ModeEstimate
        Dominant pole per passive band on the voice-coil -> POI path (empty without a
        linear model).
    objective : tuple of str
        The POI components weighted by ``J``.
    transient : float
        Seconds dropped from the start of both records.
    resolution : Resolution or None
        The Welch segment of the PSDs and the H1 estimates against the narrowest passive
        mode's half-power band (:func:`welch_resolution`); None when the segment length
        was given rather than derived from a linear model.
    """

    name: str
    truth_names: tuple[str, ...]
    poi_rms_open: np.ndarray
    poi_rms_closed: np.ndarray
    poi_reduction_db: np.ndarray
    weighted_rms_open: float
    weighted_rms_closed: float
    weighted_reduction_db: float
    psd_freqs: np.ndarray
    poi_psd_open: np.ndarray
    poi_psd_closed: np.ndarray
    transmissibility_open: object
    transmissibility_closed: object
    actuator: object
    stability: object
    modes_open: list
    modes_closed: list
    objective: tuple[str, ...]
    transient: float
    exact_open: object = None
    exact_closed: object = None
    resolution: Resolution | None = None

    def transmissibility_peak_db(
        self, component: str, band: tuple[float, float], *, exact: bool = False
    ) -> tuple[float, float]:
        """Peak ``|T|`` (dB) of the diagonal entry ``component -> component`` in ``band``,
        open loop then closed loop; ``exact=True`` from the linear model's
        :attr:`exact_open` / :attr:`exact_closed` instead of the H1 estimate.

        Raises
        ------
        KeyError
            Unknown component.
        ValueError
            ``exact=True`` on a report made without a linear model.
        """
        if component not in self.truth_names:
            raise KeyError(f"component must be one of {self.truth_names}, got {component!r}")
        i = self.truth_names.index(component)
        if exact:
            if self.exact_open is None:
                raise ValueError("this report has no exact transmissibility (no linear model)")
            t_o, t_c = self.exact_open, self.exact_closed
        else:
            t_o, t_c = self.transmissibility_open, self.transmissibility_closed
        return (
            signals.band_peak_db(t_o.freqs, t_o.h[:, i, i], band)[0],
            signals.band_peak_db(t_c.freqs, t_c.h[:, i, i], band)[0],
        )

    def format(self) -> str:
        """A plain-text table of the figures."""
        lines = [f"controller: {self.name}  (first {self.transient:g} s dropped)"]
        if self.stability is not None:
            st = self.stability
            verdict = "stable" if st.stable else f"UNSTABLE ({st.unstable_poles} poles)"
            lines.append(
                f"linear-model loop: {verdict}, spectral radius {st.spectral_radius:.6f} "
                f"(pole at {st.worst_frequency_hz:.1f} Hz, zeta {st.worst_damping:.2e})"
            )
        lines.append(f"{'POI':>10} {'open rms':>12} {'closed rms':>12} {'reduction':>10}")
        units = dict(zip(TRUTH_COMPONENTS, TRUTH_UNITS, strict=True))
        for i, nm in enumerate(self.truth_names):
            lines.append(
                f"{nm:>10} {self.poi_rms_open[i]:12.4e} {self.poi_rms_closed[i]:12.4e} "
                f"{self.poi_reduction_db[i]:8.2f} dB  [{units.get(nm, '')}]"
            )
        lines.append(
            f"weighted J a_poi ({', '.join(self.objective)}): open {self.weighted_rms_open:.4e}, "
            f"closed {self.weighted_rms_closed:.4e}, reduction {self.weighted_reduction_db:.2f} dB"
        )
        for comp, band in (
            ("a_z", (5.0, 22.0)),
            ("alpha_x", (22.0, 45.0)),
            ("alpha_y", (22.0, 45.0)),
        ):
            o, c = self.transmissibility_peak_db(comp, band)
            text = (
                f"transmissibility {comp}->{comp} peak {band[0]:g}-{band[1]:g} Hz: "
                f"open {o:.1f} dB, closed {c:.1f} dB ({o - c:+.1f} dB)"
            )
            if self.exact_open is not None:
                eo, ec = self.transmissibility_peak_db(comp, band, exact=True)
                text += f"; linear model {eo:.1f} -> {ec:.1f} dB ({eo - ec:+.1f} dB)"
                # The two figures stand one line apart: say why they differ, if they do.
                notes = [
                    f"{label} "
                    + peak_discrepancy_note(
                        est,
                        mod,
                        self.resolution,
                        transient=self.transient,
                        coherence=_peak_coherence(t, self.truth_names.index(comp), band),
                    )
                    for label, est, mod, t in (
                        ("open", o, eo, self.transmissibility_open),
                        ("closed", c, ec, self.transmissibility_closed),
                    )
                ]
                text += "\n    " + "; ".join(notes)
            lines.append(text)
        if self.resolution is not None:
            r = self.resolution
            lines.append(
                f"spectra: {r.nperseg}-sample segments, resolution {r.resolution_hz:.3g} Hz vs "
                f"narrowest passive half-power band {r.bandwidth_hz:.3g} Hz"
                + (
                    ""
                    if r.resolved
                    else f" (record too short: run --duration "
                    f"{np.ceil(r.record_needed_s + self.transient):g})"
                )
            )
        for mo, mc in zip(self.modes_open, self.modes_closed, strict=True):
            lines.append(
                f"passive band {mo.band[0]:g}-{mo.band[1]:g} Hz: open {mo.frequency_hz:.2f} Hz "
                f"zeta {mo.damping:.4f} -> closed {mc.frequency_hz:.2f} Hz zeta {mc.damping:.4f}"
            )
        a = self.actuator
        lines.append(
            "piezo commands rms [V]: "
            + ", ".join(f"{x:.3g}" for x in a.rms)
            + "; peak [V]: "
            + ", ".join(f"{x:.3g}" for x in a.peak)
            + "; saturated: "
            + ", ".join(f"{100 * x:.2f} %" for x in a.saturated_fraction)
        )
        return "\n".join(lines)


def evaluate(
    closed: LoopRecord,
    open_loop: LoopRecord,
    *,
    weighting: control.StateSpace | None = None,
    linear_plant: control.StateSpace | None = None,
    objective: Sequence[str] = ("a_x", "a_y", "a_z"),
    transient: float = 0.5,
    nperseg: int | None = None,
    passive_bands: Sequence[tuple[float, float]] = PASSIVE_BANDS,
    exact_step_hz: float = 0.01,
) -> LoopReport:
    """Compute the figures of a closed-loop run against the open loop (same disturbance).

    Parameters
    ----------
    closed, open_loop : LoopRecord
        From :func:`~cvip_sim.control.closed_loop.run_closed_loop` and
        :func:`~cvip_sim.control.closed_loop.run_open_loop` with the same disturbance.
    weighting : control.StateSpace, optional
        ``J`` with ``len(objective)`` inputs at the control rate; default the identity
        (plain RMS).
    linear_plant : control.StateSpace, optional
        Linear model with inputs ``vc_1..3, pz_1..3`` and outputs including ``piezo_1..3``
        and ``poi_<component>`` (:func:`cvip_sim.sim.linearize.linearize`): gives the stability
        verdict and the passive-mode damping. Skipped if None.
    objective : sequence of str
        POI components that ``J`` weights (default the linear ones, m/s^2; the angular
        ones are in other units).
    transient : float
        Seconds dropped at the start (the charge-amplifier high-pass and the controller
        settle).
    nperseg : int, optional
        Welch segment length of the PSDs and the transmissibility. The H1 estimate
        resolves a passive peak only if the segment is long against the mode's
        half-power band ``2 zeta f`` (0.32 Hz for the piston mode at 16 Hz, zeta 0.01):
        1024 samples at 1 kHz lose 11 dB of it. Default: with ``linear_plant``, derived
        from the narrowest passive mode of the open and closed loop by
        :func:`welch_resolution` (8192 for the piston, records of 37 s for eight
        averages; shorter records are flagged in :meth:`LoopReport.format`), else 1024.
    passive_bands : sequence of (low, high)
        Bands of the passive modes, Hz.
    exact_step_hz : float
        Grid step of the exact transmissibility over the span of ``passive_bands``
        (with ``linear_plant``); 0.01 Hz is 1/30 of the piston's half-power band.

    Raises
    ------
    ValueError
        Records of different length, rate or disturbance; a run without a controller
        passed as ``closed``; too little data after ``transient``.
    """
    if closed.controller is None:
        raise ValueError("closed has no controller: pass the open-loop run as open_loop")
    if closed.divergence is not None:
        raise ValueError(f"closed did not complete: {closed.divergence}")
    if closed.n_samples != open_loop.n_samples or closed.sample_rate != open_loop.sample_rate:
        raise ValueError(
            f"closed ({closed.n_samples} samples at {closed.sample_rate} Hz) and open_loop "
            f"({open_loop.n_samples} at {open_loop.sample_rate} Hz) differ"
        )
    if not np.array_equal(closed.disturbance.vc, open_loop.disturbance.vc):
        raise ValueError("closed and open_loop were driven by different disturbance realisations")
    fs = closed.sample_rate
    k0 = round(transient * fs)
    if not (0 <= k0 < closed.n_samples - 16):
        raise ValueError(f"transient {transient} s leaves too few of {closed.n_samples} samples")
    for comp in objective:
        if comp not in closed.truth_names:
            raise KeyError(f"objective component {comp!r} not in {closed.truth_names}")
    obj_idx = [closed.truth_names.index(c) for c in objective]
    poi_o, poi_c = open_loop.poi_acc[k0:], closed.poi_acc[k0:]
    rms_o, rms_c = signals.rms(poi_o), signals.rms(poi_c)
    if weighting is None:
        weighting = control.ss([], [], [], np.eye(len(obj_idx)), 1.0 / fs)

    def weighted(poi_full: np.ndarray) -> float:
        z = poi_full[:, obj_idx] - poi_full[:, obj_idx].mean(axis=0)
        e = signals.weighted_signal(weighting, z, fs)[k0:]
        return float(np.sqrt(np.sum(np.mean(e**2, axis=0))))

    w_o, w_c = weighted(open_loop.poi_acc), weighted(closed.poi_acc)
    limits = closed.saturation_limits
    usage = signals.actuator_usage(closed.piezo_commands[k0:], limits[:, 0], limits[:, 1])
    stab, modes_o, modes_c, exact_o, exact_c = None, [], [], None, None
    if linear_plant is not None:
        k_ss = closed.controller.to_statespace()
        loop = loops.feedback_interconnection(linear_plant, k_ss)
        stab = loops.stability(np.linalg.eigvals(np.asarray(loop.A)), float(loop.dt))
        poi_names = [
            f"poi_{c}" for c in closed.truth_names if f"poi_{c}" in linear_plant.output_labels
        ]
        modes_o = loops.dominant_modes(
            linear_plant, passive_bands, inputs=list(VOICE_COIL_NAMES), outputs=poi_names
        )
        modes_c = loops.dominant_modes(
            loop, passive_bands, inputs=list(VOICE_COIL_NAMES), outputs=poi_names
        )
        exact_o, exact_c = _exact_transmissibilities(
            linear_plant, loop, open_loop, closed, k0, passive_bands, exact_step_hz
        )
    resolution = None
    widths = [
        2.0 * m.damping * m.frequency_hz
        for m in modes_o + modes_c
        if np.isfinite(m.damping) and m.damping > 0 and np.isfinite(m.frequency_hz)
    ]
    if nperseg is None and widths:
        resolution = welch_resolution(min(widths), fs, poi_o.shape[0])
        nperseg = resolution.nperseg
    elif nperseg is None:
        nperseg = 1024
    f, p_o = signals.psd(poi_o, fs, nperseg=nperseg)
    _, p_c = signals.psd(poi_c, fs, nperseg=nperseg)
    nper = int(min(nperseg, poi_o.shape[0] // 2))  # an explicit nperseg on a short record
    n_src = len(VOICE_COIL_NAMES)
    t_o = transmissibility.transmissibility_h1(
        open_loop.cold_plate_acc[k0:], poi_o, fs, nperseg=nper, max_rank=n_src
    )
    t_c = transmissibility.transmissibility_h1(
        closed.cold_plate_acc[k0:], poi_c, fs, nperseg=nper, max_rank=n_src
    )
    return LoopReport(
        name=closed.controller.name,
        truth_names=closed.truth_names,
        poi_rms_open=rms_o,
        poi_rms_closed=rms_c,
        poi_reduction_db=signals.reduction_db(rms_o, rms_c),
        weighted_rms_open=w_o,
        weighted_rms_closed=w_c,
        weighted_reduction_db=float(20 * np.log10(w_o / w_c)),
        psd_freqs=f,
        poi_psd_open=p_o,
        poi_psd_closed=p_c,
        transmissibility_open=t_o,
        transmissibility_closed=t_c,
        actuator=usage,
        stability=stab,
        modes_open=modes_o,
        modes_closed=modes_c,
        objective=tuple(objective),
        transient=float(transient),
        exact_open=exact_o,
        exact_closed=exact_c,
        resolution=resolution,
    )


def _peak_coherence(t: transmissibility.Transmissibility, i: int, band) -> float:
    """Multiple coherence of output ``i`` at the H1 peak of its diagonal entry in ``band``."""
    _, f_pk = signals.band_peak_db(t.freqs, t.h[:, i, i], band)
    return float(t.coherence[int(np.argmin(np.abs(t.freqs - f_pk))), i])


def _exact_transmissibilities(
    linear_plant: control.StateSpace,
    loop: control.StateSpace,
    open_loop: LoopRecord,
    closed: LoopRecord,
    k0: int,
    bands: Sequence[tuple[float, float]],
    step_hz: float,
):
    """The exact pedestal-bottom -> POI transmissibility of open and closed loop on a grid
    over ``bands``, each with its record's input scaling; None if the model lacks a port."""
    if not (np.isfinite(step_hz) and step_hz > 0):
        raise ValueError(f"exact_step_hz must be > 0 Hz, got {step_hz!r}")
    x_names = [f"cold_plate_{c}" for c in closed.truth_names]
    y_names = [f"poi_{c}" for c in closed.truth_names]
    outs = set(linear_plant.output_labels)
    if not all(nm in outs for nm in x_names + y_names):
        return None, None
    lo = min(b[0] for b in bands)
    hi = min(max(b[1] for b in bands), 0.5 * closed.sample_rate)
    freqs = np.arange(lo, hi + 0.5 * step_hz, step_hz)
    freqs = freqs[freqs <= hi]
    out = []
    for sys_, rec in ((linear_plant, open_loop), (loop, closed)):
        x = rec.cold_plate_acc[k0:]
        scale = np.sqrt(np.mean((x - x.mean(axis=0)) ** 2, axis=0))
        out.append(
            transmissibility.transmissibility_exact(
                sys_,
                freqs,
                inputs=list(VOICE_COIL_NAMES),
                x_outputs=x_names,
                y_outputs=y_names,
                x_scale=np.where(scale > 0, scale, 1.0),
            )
        )
    return out[0], out[1]
