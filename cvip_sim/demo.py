"""The one-command demo: campaign -> roving PO-MOESP -> closed loop, recorded and plotted.

:func:`run_demo` runs the proof of concept of thesis 2-2-10 end to end on the simulated
rig and writes everything it shows into one directory:

==================  ==========================================================================
stage               what it does
==================  ==========================================================================
campaign            an ideal roving campaign (massless roving triad), voice coils only,
                    positions 2-7 by default, into ``campaign.h5`` (thesis 2-2-9)
identification      the records reduced to the voice-coil inputs, detrended, high-passed at
                    3 Hz, the 2-sample delay removed, split into training and validation;
                    PO-MOESP with sensor roving (merge IIb, (B, D) from the compressed
                    data); the validation VAF table printed and saved (thesis 2-2-10)
closed loop         IFF and Wiener controllers on the piezo pairs against cold-plate
                    vibration, the payload reduction in dB printed (:mod:`cvip_sim.demo_loop`)
recording           ``demo.rrd``: rig geometry, every experiment's series with the active
                    roving sensor highlighted, the data PSDs, singular values, VAF table,
                    closed-loop series and transmissibilities
plots               ``plots/*.png``: singular values, VAF heat map, data PSDs, Bode of the
                    identified against the true model, transmissibility
==================  ==========================================================================

A stage that cannot run in this installation (a module missing) is reported by name with
the reason, on the terminal and in :attr:`DemoResult.skipped`; it is never passed over in
silence.
"""

from __future__ import annotations

import importlib
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "DEMO_FILES",
    "PREPROCESS_STEPS",
    "DemoConfig",
    "DemoResult",
    "closed_loop_stage",
    "identification_steps",
    "run_demo",
    "voice_coil_experiments",
]

#: Names of the files a demo run writes into its output directory.
DEMO_FILES: dict[str, str] = {
    "campaign": "campaign.h5",
    "recording": "demo.rrd",
    "vaf": "vaf_table.txt",
    "closed_loop": "closed_loop.h5",
    "plots": "plots",
}

#: The preprocessing of the proof of concept (thesis 2-2-9), before the train/valid split.
PREPROCESS_STEPS: tuple[tuple[str, dict], ...] = (
    ("detrend", {"type": "linear"}),
    ("highpass", {"cutoff": 3.0}),
    ("remove_delay", {"delay": 2}),
)

VOICE_COILS: tuple[str, ...] = ("vc_1", "vc_2", "vc_3")


@dataclass(frozen=True)
class DemoConfig:
    """Size and settings of a demo run (defaults: the full demo, under 3 minutes).

    Parameters
    ----------
    positions : tuple of int
        Roving positions (2-7: the table top, as the thesis' proof of concept).
    duration : float
        Seconds per experiment (train + validation).
    train_seconds : float
        Leading seconds of each experiment used for training.
    order, s : int
        Model order and PO-MOESP block rows.
    closed_loop_seconds : float
        Length of each closed-loop run.
    controllers : tuple of str
        Closed-loop recipes, from ``"iff"`` and ``"wiener"``.
    seed : int
        Campaign and closed-loop seed.
    workers : int or None
        Campaign worker processes (None: one per core).
    magnification : float
        Motion magnification shown in the recording's 3D view.
    """

    positions: tuple[int, ...] = (2, 3, 4, 5, 6, 7)
    duration: float = 30.0
    train_seconds: float = 20.0
    order: int = 11
    s: int = 75
    closed_loop_seconds: float = 10.0
    controllers: tuple[str, ...] = ("iff", "wiener")
    seed: int = 0
    workers: int | None = None
    magnification: float = 1000.0

    def __post_init__(self) -> None:
        positions = tuple(int(p) for p in self.positions)
        if not positions:
            raise ValueError("positions must name at least one roving position")
        object.__setattr__(self, "positions", positions)
        for name in ("duration", "train_seconds", "closed_loop_seconds", "magnification"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.train_seconds >= self.duration:
            raise ValueError(
                f"train_seconds ({self.train_seconds}) must be shorter than duration "
                f"({self.duration}) to leave validation data"
            )
        for name in ("order", "s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        controllers = tuple(self.controllers)
        unknown = [c for c in controllers if c not in ("iff", "wiener")]
        if unknown or len(set(controllers)) != len(controllers):
            raise ValueError(
                f"controllers must be distinct names from ('iff', 'wiener'), got {controllers}"
            )
        object.__setattr__(self, "controllers", controllers)
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be None or >= 1, got {self.workers}")

    def campaign_spec(self):
        """The :class:`~cvip_sim.campaign_spec.CampaignSpec` of the demo's campaign."""
        from cvip_sim.campaign_spec import CampaignSpec

        return CampaignSpec(
            positions=self.positions,
            phases=("voice_coil",),
            duration=self.duration,
            roving_mass=0.0,
            seed=self.seed,
        )


@dataclass(frozen=True)
class DemoResult:
    """What a demo run produced.

    Attributes
    ----------
    out_dir : Path
    files : dict of str to Path
        Every file written, by kind (``campaign``, ``recording``, ``vaf``, ``plot:<name>``,
        ``closed_loop``).
    vaf : ndarray, shape (l0 + lj, J)
        Validation VAF in percent, rows :attr:`vaf_rows`, columns the positions.
    vaf_rows : tuple of str
    vaf_table : str
        The table as printed (thesis Tables 2-1 .. 2-10 layout).
    model : ident.RovingModel
    warnings : tuple of str
        Warnings of the identification (e.g. ``ReferenceObservabilityWarning``).
    reductions_db : dict of str to dict of str to float
        Per controller, the reduction of the weighted payload signal (and its parts) in
        dB; empty if the closed-loop stage was skipped.
    skipped : dict of str to str
        Stages that did not run, with the reason.
    failed : dict of str to str
        Parts that ran and failed (e.g. a controller whose loop diverged), with the error.
    timings : dict of str to float
        Wall seconds per stage.
    """

    out_dir: Path
    files: dict[str, Path]
    vaf: np.ndarray
    vaf_rows: tuple[str, ...]
    vaf_table: str
    model: object
    warnings: tuple[str, ...]
    reductions_db: dict[str, dict[str, float]] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)


def voice_coil_experiments(experiments):
    """The experiments with only the voice-coil inputs ``vc_1..3`` kept.

    In the voice-coil phase the piezo inputs are identically zero; PO-MOESP would see a
    rank-deficient input and (B, D) of those columns would be undetermined.

    Raises
    ------
    KeyError
        If an experiment lacks one of ``vc_1..3``.
    """
    import dataclasses

    out = []
    for e in experiments:
        missing = [n for n in VOICE_COILS if n not in e.input_names]
        if missing:
            raise KeyError(
                f"experiment at position {e.position} has no inputs {missing}; "
                f"its inputs are {e.input_names}"
            )
        idx = [e.input_names.index(n) for n in VOICE_COILS]
        out.append(
            dataclasses.replace(
                e,
                u=e.u[:, idx],
                input_names=VOICE_COILS,
                input_units=tuple(e.input_units[i] for i in idx),
            )
        )
    return out


def identification_steps(config: DemoConfig) -> list[tuple[str, dict]]:
    """Preprocessing steps of the demo: :data:`PREPROCESS_STEPS` then the split."""
    return [*PREPROCESS_STEPS, ("split", {"train_seconds": config.train_seconds})]


class _Stages:
    """Prints numbered stage lines with elapsed times and keeps the timings."""

    def __init__(self, total: int, say: Callable[[str], None]) -> None:
        self.total = total
        self.say = say
        self.k = 0
        self.timings: dict[str, float] = {}
        self._start = time.perf_counter()

    def begin(self, name: str, what: str) -> float:
        self.k += 1
        self.say(f"[{self.k}/{self.total}] {name}: {what}")
        return time.perf_counter()

    def end(self, name: str, started: float, note: str = "") -> None:
        dt = time.perf_counter() - started
        self.timings[name] = dt
        total = time.perf_counter() - self._start
        extra = f", {note}" if note else ""
        self.say(f"      {name} done in {dt:.1f} s (total {total:.1f} s){extra}")

    def skip(self, name: str, reason: str) -> None:
        self.say(f"      {name}: SKIPPED: {reason}")


def run_demo(
    out_dir: str | os.PathLike[str],
    config: DemoConfig | None = None,
    *,
    progress: bool | None = None,
    say: Callable[[str], None] = print,
) -> DemoResult:
    """Run the demo into ``out_dir`` (created if missing; earlier demo files replaced).

    Parameters
    ----------
    out_dir : path-like
        Directory for :data:`DEMO_FILES`.
    config : DemoConfig, optional
        Default ``DemoConfig()``, the full demo.
    progress : bool, optional
        Progress bar of the campaign (default: only on a terminal).
    say : callable
        Receives every line the demo prints (stage progress, VAF table, reductions).

    Returns
    -------
    DemoResult

    Raises
    ------
    TypeError
        If ``config`` is not a DemoConfig.
    NotADirectoryError
        If ``out_dir`` exists and is not a directory.
    """
    from cvip_sim.campaign import run_campaign
    from cvip_sim.campaign_recording import CampaignLogger, plot_campaign_psds
    from cvip_sim.model import build_model
    from cvip_sim.recording import Recorder

    config = DemoConfig() if config is None else config
    if not isinstance(config, DemoConfig):
        raise TypeError(f"config must be a DemoConfig, got {type(config).__name__}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"out_dir exists and is not a directory: {out}")
    plot_dir = out / DEMO_FILES["plots"]
    plot_dir.mkdir(parents=True, exist_ok=True)
    # Closed-loop outputs of an earlier run must not pass for this run's if it skips them.
    (out / DEMO_FILES["closed_loop"]).unlink(missing_ok=True)
    for old in plot_dir.glob("transmissibility_*.png"):
        old.unlink()
    files: dict[str, Path] = {}
    skipped: dict[str, str] = {}
    failed: dict[str, str] = {}
    stages = _Stages(5, say)
    spec = config.campaign_spec()

    recorder = Recorder(out / DEMO_FILES["recording"], app_id="cvip-sim demo")
    try:
        recorder.log_model(build_model(table=spec.table), magnification=config.magnification)
        # ------------------------------------------------------------ campaign
        t = stages.begin(
            "campaign",
            f"ideal roving campaign, positions {_ranges(spec.positions)}, voice coils only, "
            f"{spec.duration:g} s per position ({len(spec.positions)} experiments)",
        )
        logger = CampaignLogger(spec, recorder)
        files["campaign"] = run_campaign(
            spec,
            out / DEMO_FILES["campaign"],
            workers=config.workers,
            progress=progress,
            overwrite=True,
            on_result=logger,
        )
        logger.finish()
        stages.end("campaign", t, f"wrote {files['campaign']}")

        # ----------------------------------------------------- identification
        t = stages.begin(
            "identification",
            f"PO-MOESP with sensor roving, order {config.order}, s = {config.s}, merge IIb, "
            f"{config.train_seconds:g} s train / {spec.duration - config.train_seconds:g} s "
            "validation",
        )
        ident = _identify(files["campaign"], config)
        say("")
        say("Validation VAF (thesis Table 2-1 layout):")
        say(ident.table)
        say("")
        for w in ident.warnings:
            say(f"      note: {w}")
        files["vaf"] = _write_text(out / DEMO_FILES["vaf"], ident.table + "\n")
        recorder.log_singular_values(ident.model.singular_values, order=config.order)
        recorder.log_vaf_table(
            ident.vaf,
            row_labels=ident.rows,
            col_labels=[str(p) for p in ident.positions],
            title=f"Validation VAF [%], order {config.order}, s = {config.s}",
        )
        stages.end("identification", t)

        # -------------------------------------------------------- closed loop
        names = " and ".join(c.upper() if c == "iff" else c.title() for c in config.controllers)
        t = stages.begin(
            "closed loop", f"{names or 'no'} controllers against cold-plate vibration"
        )
        # Closed-loop series follow the campaign's on the time line.
        t_end = len(spec.experiment_keys()) * (spec.duration + logger.gap)
        loop, reason = closed_loop_stage(config, recorder, say, t0=t_end)
        if loop is None:
            skipped["closed loop"] = reason
            stages.skip("closed loop", reason)
            reductions: dict[str, dict[str, float]] = {}
        else:
            if loop.reports:
                files["closed_loop"] = loop.save(out / DEMO_FILES["closed_loop"])
            reductions = loop.reductions_db
            failed.update({f"closed loop, {k}": v for k, v in loop.failures.items()})
            stages.end("closed loop", t)

        # ---------------------------------------------------------- recording
        t = stages.begin("recording", f"writing {out / DEMO_FILES['recording']}")
    except BaseException:
        recorder.abort()
        raise
    recorder.close()
    files["recording"] = recorder.path
    stages.end("recording", t)

    # ------------------------------------------------------------------ plots
    t = stages.begin("plots", f"writing figures into {plot_dir}")
    for p in plot_campaign_psds(logger.psds, plot_dir):
        files[f"plot:{p.stem}"] = p
    for p in _identification_plots(ident, files["campaign"], plot_dir):
        files[f"plot:{p.stem}"] = p
    if loop is not None:
        for p in loop.plots(plot_dir):
            files[f"plot:{p.stem}"] = p
    stages.end("plots", t, f"{sum(k.startswith('plot:') for k in files)} figures")

    if skipped or failed:
        say("demo INCOMPLETE:")
        for name, reason in skipped.items():
            say(f"  - skipped {name}: {reason}")
        for name, reason in failed.items():
            say(f"  - FAILED {name}: {reason}")
    else:
        say(f"demo complete: outputs in {out}")
    return DemoResult(
        out_dir=out,
        files=files,
        vaf=ident.vaf,
        vaf_rows=ident.rows,
        vaf_table=ident.table,
        model=ident.model,
        warnings=ident.warnings,
        reductions_db=reductions,
        skipped=skipped,
        failed=failed,
        timings=dict(stages.timings),
    )


def closed_loop_stage(
    config: DemoConfig, recorder, say: Callable[[str], None], *, t0: float = 0.0
):
    """Run the closed-loop comparison of :mod:`cvip_sim.demo_loop` if it can run here.

    Returns
    -------
    (loop, None) or (None, reason)
        ``loop`` (:class:`cvip_sim.demo_loop.DemoLoop`) has ``reductions_db``,
        ``save(path)`` and ``plots(dir)``; it has logged its runs to ``recorder`` from
        ``t0`` s on. ``reason`` says which module is missing.

    Notes
    -----
    Only a missing module counts as "not available in this version"; any other error
    (a bug, an unstable loop) propagates.
    """
    if not config.controllers:
        return None, "no controller asked for (DemoConfig.controllers is empty)"
    try:
        demo_loop = importlib.import_module("cvip_sim.demo_loop")
    except ModuleNotFoundError as exc:
        return None, (
            f"module {exc.name!r} is not in this installation, so the closed-loop runner "
            "or the controllers are not available in this version"
        )
    loop = demo_loop.run(
        config.closed_loop_seconds, controllers=config.controllers, seed=config.seed, say=say
    )
    loop.log(recorder, t0=t0)
    return loop, None


@dataclass(frozen=True)
class _Identified:
    model: object
    vaf: np.ndarray
    rows: tuple[str, ...]
    positions: tuple[int, ...]
    table: str
    warnings: tuple[str, ...]


def _identify(campaign_path: Path, config: DemoConfig) -> _Identified:
    from ident import identify_roving
    from ident.data import load_campaign
    from ident.preprocess import preprocess

    campaign = load_campaign(campaign_path)
    experiments = voice_coil_experiments(campaign.experiments("voice_coil"))
    prep = preprocess(experiments, identification_steps(config))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = identify_roving(
            list(prep.experiments), order=config.order, s=config.s, merge="IIb", bd="compressed"
        )
    valid = list(prep.validation)
    vaf = model.vaf(valid)
    rows = (*model.ref_names, *(f"roving {r}" for r in model.rov_names))
    return _Identified(
        model=model,
        vaf=vaf,
        rows=rows,
        positions=tuple(e.position for e in valid),
        table=model.vaf_table(valid),
        warnings=tuple(dict.fromkeys(str(w.message) for w in caught)),
    )


def _identification_plots(ident: _Identified, campaign_path: Path, plot_dir: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    from cvip_sim.plots import plot_bode, plot_singular_values, plot_vaf_heatmap, save
    from ident.data import load_campaign

    written = []
    model = ident.model
    fig = plot_singular_values(
        model.singular_values, order=model.A.shape[0], title="Singular values (merged, IIb)"
    )
    written.append(save(fig, plot_dir / "singular_values.png"))
    plt.close(fig)
    fig = plot_vaf_heatmap(ident.vaf, ident.rows, ident.positions, title="Validation VAF [%]")
    written.append(save(fig, plot_dir / "vaf.png"))
    plt.close(fig)
    # Bode of the reference-pool outputs, identified against the linearised rig at the
    # first position (the reference channels' names are the same in both models).
    campaign = load_campaign(campaign_path)
    true = campaign.truth.models[ident.positions[0]].to_statespace()
    pairs = [("vc_1", name) for name in model.ref_names]
    fig = plot_bode(
        model.system, true, pairs, title="Voice coil 1 -> reference pool: identified vs true"
    )
    written.append(save(fig, plot_dir / "bode.png"))
    plt.close(fig)
    return written


def _write_text(path: Path, text: str) -> Path:
    import uuid

    # open(..., "x") rather than mkstemp: the file gets the umask's mode like the others.
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(tmp, "x") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _ranges(positions: tuple[int, ...]) -> str:
    if positions == tuple(range(positions[0], positions[-1] + 1)) and len(positions) > 2:
        return f"{positions[0]}-{positions[-1]}"
    return ",".join(map(str, positions))
