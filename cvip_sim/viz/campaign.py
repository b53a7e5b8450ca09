"""A rerun recording and PSD plots of a roving campaign, fed while the campaign runs.

:class:`CampaignLogger` is the ``on_result`` callback of
:func:`cvip_sim.experiments.campaign.run_campaign`: it lives in the parent process (the
only one that sees every finished experiment) and, for each
:class:`~cvip_sim.experiments.campaign.ExperimentResult`,

- logs the experiment's inputs, reference and roving outputs through
  :meth:`cvip_sim.viz.Recorder.log_experiment` / ``log_series``, at a fixed place on
  the ``time`` line (experiment ``k`` of ``spec.experiment_keys()`` starts at
  ``k * (duration + gap)``, whatever order the workers finish in);
- logs the ground truth split into translational and rotational accelerations with
  the mean removed (:func:`cvip_sim.viz.rerun_runs.log_truth_split`);
- highlights the site carrying the roving triad (``mount_<position>``) from that time on,
  and with ``motion`` replays the experiment as animated 3D motion with the actuator
  commands (:mod:`cvip_sim.viz.rerun_motion`);
- keeps Welch PSDs of the outputs (not the records: memory stays bounded by the spectra),
  logged to the analysis tab on :meth:`CampaignLogger.finish` and drawn by
  :func:`plot_campaign_psds` (panels titled by channel, one legend entry per roving
  position, as :mod:`cvip_sim.viz.campaign_figures`).

:func:`run_recorded_campaign` puts these together for ``cvip-sim roving --rrd/--plots``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy import signal

from cvip_sim.experiments.campaign import ExperimentResult
from cvip_sim.experiments.spec import CampaignSpec
from cvip_sim.viz.rerun_motion import (
    DEFAULT_DECIMATION,
    check_decimation,
    experiment_qpos,
    log_motion,
)
from cvip_sim.viz.rerun_runs import log_truth_split
from ident.experiment import RovingExperiment
from ident.rigid_body import DOF_NAMES, DOF_UNITS

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from cvip_sim.sim.params import PlatformParams
    from cvip_sim.viz.recorder import Recorder
    from ident.campaign_format import ExperimentTruth

__all__ = [
    "TRUTH_UNITS",
    "CampaignLogger",
    "ExperimentPSD",
    "plot_campaign_psds",
    "psd_figures",
    "psd_of_experiment",
    "roving_label",
    "roving_site",
    "run_recorded_campaign",
]

#: Units of the ground-truth columns, in :data:`ident.rigid_body.DOF_NAMES` order.
TRUTH_UNITS: tuple[str, ...] = DOF_UNITS


def roving_label(position: int) -> str:
    """Sub-entity of ``series/roving`` holding the triad's data at ``position``."""
    return f"pos{int(position):02d}"


def roving_site(position: int) -> str:
    """Name of the model site that carries the roving triad at ``position`` (Fig. 2-7)."""
    return f"mount_{int(position)}"


@dataclass(frozen=True)
class ExperimentPSD:
    """Welch PSDs of one experiment's outputs.

    Attributes
    ----------
    position : int
    phase : str
    freqs : ndarray, shape (F,)
        Hz, the 0 Hz bin removed (the spectra are shown on log axes and in dB).
    reference, roving : ndarray, shape (F, l0) and (F, lj)
        One-sided PSDs, ``unit**2/Hz``.
    ref_names, ref_units, rov_names, rov_units : tuple of str
    """

    position: int
    phase: str
    freqs: np.ndarray
    reference: np.ndarray
    roving: np.ndarray
    ref_names: tuple[str, ...]
    ref_units: tuple[str, ...]
    rov_names: tuple[str, ...]
    rov_units: tuple[str, ...]


def psd_of_experiment(experiment: RovingExperiment, *, nperseg: int = 1024) -> ExperimentPSD:
    """Welch PSDs (Hann window, half overlap, mean removed) of an experiment's outputs.

    Parameters
    ----------
    experiment : RovingExperiment
    nperseg : int
        Segment length; shortened to the record length for short records.

    Returns
    -------
    ExperimentPSD

    Raises
    ------
    TypeError
        If ``experiment`` is not a RovingExperiment.
    ValueError
        If ``nperseg < 8`` or the record has fewer than 8 samples.

    Notes
    -----
    ``S(f) = 2 / (fs sum w^2) mean_k |sum_n w_n (y_kn - mean y_k) e^{-2 pi i f n / fs}|^2``
    (:func:`scipy.signal.welch`); the gravity offset of the accelerometers is removed by
    the per-segment mean, and the 0 Hz bin is dropped.
    """
    if not isinstance(experiment, RovingExperiment):
        raise TypeError(f"experiment must be a RovingExperiment, got {type(experiment).__name__}")
    if int(nperseg) != nperseg or nperseg < 8:
        raise ValueError(f"nperseg must be an integer >= 8, got {nperseg!r}")
    e = experiment
    if e.n_samples < 8:
        raise ValueError(f"experiment has {e.n_samples} samples; a PSD needs at least 8")
    seg = min(int(nperseg), e.n_samples)
    y = np.hstack([e.y_ref, e.y_rov])
    f, p = signal.welch(y, fs=e.sample_rate, nperseg=seg, axis=0)
    keep = f > 0
    f, p = f[keep], p[keep]
    return ExperimentPSD(
        position=int(e.position),
        phase=e.phase,
        freqs=f,
        reference=p[:, : e.l0],
        roving=p[:, e.l0 :],
        ref_names=e.ref_names,
        ref_units=e.ref_units,
        rov_names=e.rov_names,
        rov_units=e.rov_units,
    )


class CampaignLogger:
    """Record a campaign's experiments as they finish (the ``on_result`` of run_campaign).

    Parameters
    ----------
    spec : CampaignSpec
        The campaign being run; fixes where each experiment sits on the time line.
    recorder : cvip_sim.viz.Recorder or None
        Where to log. ``log_model`` must have been called on it (the roving site is
        highlighted per experiment). ``None`` keeps only the PSDs (plots without a
        recording).
    gap : float
        Seconds of empty time line between successive experiments.
    nperseg : int
        Welch segment length of the PSDs.
    truth : bool
        Also log the ground-truth 6-DOF accelerations (POI and pedestal bottom), split
        by unit with each experiment's mean (gravity on ``a_z``) removed
        (:func:`cvip_sim.viz.rerun_runs.log_truth_split`); the raw values are in the
        dataset.
    motion : int or None
        Decimation of the animated 3D motion (:func:`cvip_sim.viz.rerun_motion.log_motion`,
        e.g. :data:`~cvip_sim.viz.rerun_motion.DEFAULT_DECIMATION`): each experiment is
        replayed through its plant, which costs a second simulation of it. ``None``
        (default) draws no motion, for records no plant produced.
    params : PlatformParams, optional
        Parameters of the campaign's plant, for the replay.

    Attributes
    ----------
    psds : dict of (position, phase) to ExperimentPSD
        Spectra of every experiment seen so far.

    Notes
    -----
    An experiment seen twice (e.g. a resumed campaign logged again from the file) raises
    ``ValueError``: the recording would otherwise hold two copies on the same time span.
    """

    def __init__(
        self,
        spec: CampaignSpec,
        recorder: Recorder | None = None,
        *,
        gap: float = 1.0,
        nperseg: int = 1024,
        truth: bool = True,
        motion: int | None = None,
        params: PlatformParams | None = None,
    ) -> None:
        if not isinstance(spec, CampaignSpec):
            raise TypeError(f"spec must be a CampaignSpec, got {type(spec).__name__}")
        if not (np.isfinite(gap) and gap >= 0):
            raise ValueError(f"gap must be >= 0 s, got {gap!r}")
        self.spec = spec
        self.recorder = recorder
        self.gap = float(gap)
        self.nperseg = int(nperseg)
        self.truth = bool(truth)
        self.motion = None if motion is None else check_decimation(motion)
        self.params = params
        self.psds: dict[tuple[int, str], ExperimentPSD] = {}
        self._keys = spec.experiment_keys()

    def t0(self, position: int, phase: str) -> float:
        """Start of experiment ``(position, phase)`` on the recording's time line, s."""
        key = (int(position), phase)
        if key not in self._keys:
            raise KeyError(f"experiment {key} is not part of the campaign spec")
        return self._keys.index(key) * (self.spec.duration + self.gap)

    @property
    def missing(self) -> list[tuple[int, str]]:
        """Experiments of the spec not logged yet, in run order."""
        return [k for k in self._keys if k not in self.psds]

    def __call__(self, result: ExperimentResult) -> None:
        """Log one finished experiment (``run_campaign(..., on_result=logger)``)."""
        if not isinstance(result, ExperimentResult):
            raise TypeError(f"result must be an ExperimentResult, got {type(result).__name__}")
        self.log(result.experiment, result.truth if self.truth else None)

    def log(self, experiment: RovingExperiment, truth: ExperimentTruth | None = None) -> None:
        """Log an experiment (and its :class:`~ident.campaign_format.ExperimentTruth`, if any)."""
        key = (int(experiment.position), experiment.phase)
        t0 = self.t0(*key)
        if key in self.psds:
            raise ValueError(f"experiment {key} was already logged")
        psd = psd_of_experiment(experiment, nperseg=self.nperseg)
        if self.recorder is not None:
            rec = self.recorder
            t = rec.log_experiment(experiment, t0=t0, site=roving_site(key[0]))
            if truth is not None:
                log_truth_split(rec, t, truth.poi, DOF_NAMES, TRUTH_UNITS, label="poi")
                log_truth_split(
                    rec, t, truth.pedestal_bottom, DOF_NAMES, TRUTH_UNITS, label="pedestal"
                )
            if self.motion is not None:
                plant, qpos = experiment_qpos(self.spec, key[0], key[1], self.params)
                log_motion(
                    rec,
                    plant,
                    t,
                    qpos,
                    u=experiment.u,
                    input_names=experiment.input_names,
                    input_units=experiment.input_units,
                    decimation=self.motion,
                )
        self.psds[key] = psd

    def finish(self) -> None:
        """Log the PSDs to the analysis tab: the reference pool per phase, roving per run.

        The reference-pool PSD of a phase is the mean over its experiments (the same
        sensors and input in every one, 2-2-2), i.e. Welch with more averages.

        Raises
        ------
        ValueError
            If experiments of the spec were never logged (:attr:`missing`).
        """
        if self.missing:
            raise ValueError(f"experiments never logged: {self.missing}")
        if self.recorder is None:
            return
        for phase, (freqs, ref, names, units) in reference_psds(self.psds).items():
            self.recorder.log_psd(freqs, ref, names, units, source=f"reference_{phase}")
        for (position, phase), p in sorted(self.psds.items()):
            if p.roving.shape[1]:
                self.recorder.log_psd(
                    p.freqs,
                    p.roving,
                    p.rov_names,
                    p.rov_units,
                    source=f"roving_pos{position:02d}_{phase}",
                    bars=False,
                )


def reference_psds(
    psds: Mapping[tuple[int, str], ExperimentPSD],
) -> dict[str, tuple[np.ndarray, np.ndarray, tuple[str, ...], tuple[str, ...]]]:
    """Mean reference-pool PSD per phase: ``{phase: (freqs, psd, names, units)}``."""
    out = {}
    for phase in dict.fromkeys(ph for _, ph in sorted(psds)):
        group = [p for (_, ph), p in sorted(psds.items()) if ph == phase]
        first = group[0]
        out[phase] = (
            first.freqs,
            np.mean([p.reference for p in group], axis=0),
            first.ref_names,
            first.ref_units,
        )
    return out


def psd_figures(psds: Mapping[tuple[int, str], ExperimentPSD]) -> dict[str, Figure]:
    """PSD figures of a campaign by file stem: ``psd_<phase>_reference`` and
    ``psd_<phase>_roving`` per phase (the demo's and ``cvip-sim roving --plots``).

    Parameters
    ----------
    psds : mapping of (position, phase) to ExperimentPSD
        E.g. :attr:`CampaignLogger.psds`.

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
    sensors do not move), its legend saying so; the roving figure has one panel per
    roving channel, titled ``roving <channel>``, and one curve per position, each
    labelled ``pos <k>``. Axes carry the PSD unit, ``unit^2/Hz``, and frequency in Hz
    (:func:`cvip_sim.viz.plots.plot_psd`).
    """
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
        # plot_psd draws one data set and overlays named spectra: the other positions.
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


def plot_campaign_psds(
    psds: Mapping[tuple[int, str], ExperimentPSD], out_dir: str | os.PathLike[str]
) -> list[Path]:
    """Write the figures of :func:`psd_figures` as ``<stem>.png`` into ``out_dir``:
    ``psd_<phase>_reference.png`` (mean over the phase's experiments) and
    ``psd_<phase>_roving.png`` (one curve per position).

    Parameters
    ----------
    psds : mapping of (position, phase) to ExperimentPSD
        E.g. :attr:`CampaignLogger.psds`.
    out_dir : path-like
        Existing directory.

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
    return [save(fig, out_dir / f"{stem}.png") for stem, fig in psd_figures(psds).items()]


def run_recorded_campaign(
    spec: CampaignSpec,
    out: str | os.PathLike[str],
    *,
    rrd: str | os.PathLike[str] | None = None,
    plots: str | os.PathLike[str] | None = None,
    params: PlatformParams | None = None,
    workers: int | None = None,
    progress: bool | None = None,
    overwrite: bool = False,
    magnification: float = 1000.0,
    motion: int | None = DEFAULT_DECIMATION,
) -> tuple[Path, Path | None, list[Path]]:
    """Run a campaign while recording it to ``rrd`` and plotting its PSDs into ``plots``.

    Experiments that a resumed campaign had finished before (so ``on_result`` never saw
    them) are read back from the dataset and logged after the run, so the recording is
    always complete.

    Parameters
    ----------
    spec, out, params, workers, progress, overwrite
        As for :func:`cvip_sim.experiments.campaign.run_campaign`.
    rrd : path-like, optional
        ``.rrd`` file to write (atomically: nothing appears if the run fails).
    plots : path-like, optional
        Directory for the PSD figures (created if missing).
    magnification : float
        Motion magnification stated in the recording's 3D view.
    motion : int or None
        Decimation of the animated motion (:class:`CampaignLogger`); None: none.

    Returns
    -------
    (Path, Path or None, list of Path)
        The dataset, the recording and the figures written.
    """
    from cvip_sim.experiments.campaign import run_campaign
    from cvip_sim.sim.model import build_model
    from cvip_sim.viz.recorder import Recorder

    if rrd is not None and Path(rrd).suffix != ".rrd":
        raise ValueError(f"rrd must end in .rrd, got {str(rrd)!r}")
    plot_dir = None if plots is None else Path(plots)
    if plot_dir is not None:
        plot_dir.mkdir(parents=True, exist_ok=True)
    recorder = None if rrd is None else Recorder(rrd, app_id="cvip-sim roving")
    try:
        if recorder is not None:
            recorder.log_model(build_model(params, table=spec.table), magnification=magnification)
        logger = CampaignLogger(spec, recorder, motion=motion, params=params)
        path = run_campaign(
            spec,
            out,
            params=params,
            workers=workers,
            progress=progress,
            overwrite=overwrite,
            on_result=logger,
        )
        log_missing(logger, path)
        logger.finish()
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    if recorder is not None:
        recorder.close()
    figures = [] if plot_dir is None else plot_campaign_psds(logger.psds, plot_dir)
    return path, None if recorder is None else recorder.path, figures


def log_missing(logger: CampaignLogger, dataset: str | os.PathLike[str]) -> int:
    """Log from the finished dataset every experiment ``logger`` has not seen; return
    how many (those completed before a resumed run)."""
    missing = logger.missing
    if not missing:
        return 0
    from ident.data import load_campaign

    campaign = load_campaign(dataset)
    for position, phase in missing:
        (experiment,) = campaign.experiments(phase, [position])
        truth = None
        if logger.truth and campaign.truth is not None:
            truth = campaign.truth.experiment(position, phase)
        logger.log(experiment, truth)
    return len(missing)
