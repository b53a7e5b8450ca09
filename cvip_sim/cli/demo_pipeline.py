"""The one-command demo: campaign -> roving PO-MOESP -> closed loop, recorded and plotted.

:func:`run_demo` runs the proof of concept of thesis 2-2-10 end to end on the simulated
rig and writes everything it shows into one directory:

==================  ==========================================================================
stage               what it does
==================  ==========================================================================
campaign            an ideal roving campaign (massless roving triad), voice coils only,
                    positions 2-7, 10 s per position, into ``campaign.h5`` (thesis 2-2-9)
identification      the records reduced to the voice-coil inputs, detrended, high-passed at
                    3 Hz, the 2-sample delay removed, split into training and validation;
                    PO-MOESP with sensor roving (merge IIb, (B, D) from the compressed
                    data); the validation VAF table printed and saved (thesis 2-2-10;
                    :mod:`cvip_sim.cli.demo_identify`)
closed loop         IFF and Wiener controllers on the piezo pairs against cold-plate
                    vibration replicated by the shaker feedforward, the payload reduction
                    in dB printed (:mod:`cvip_sim.cli.demo_loop`) and the runs saved into
                    ``closed_loop.h5``
recording           ``demo.rrd``: rig geometry, every experiment's and closed-loop run's
                    motion (replayed, magnified, actuator commands as arrows) and series
                    with the active roving sensor highlighted, the data PSDs, singular
                    values, VAF table, closed-loop series and transmissibilities
plots               ``plots/*.png``: singular values, VAF heat map (cells the
                    observability check flags marked, its verdict printed), data PSDs
                    (one curve per roving position), Bode magnitude and phase of the
                    identified against the true model for every voice coil, open-
                    against closed-loop transmissibility per controller (simulated,
                    masked where the coherence is below 0.8 and with a coherence
                    panel; and exact on the linearised loop over the whole band)
==================  ==========================================================================

A stage that cannot run in this installation (a module missing) is reported by name with
the reason, on the terminal and in :attr:`DemoResult.skipped`; it is never passed over in
silence. A controller that fails (its loop diverges on the plant, is unstable on the
linearised plant, or does not reduce the weighted payload acceleration below the passive
platform's: :func:`cvip_sim.cli.demo_loop.verdict`) is reported in :attr:`DemoResult.failed`.
The run closes with a summary: the lowest validation VAF per output, the reductions, and
the wall and CPU time of every stage and closed-loop part.

Sizes
-----
The demo is the thesis' proof of concept made short enough to watch (under 3 minutes on
two shared cores): 10 s per experiment (7 s training, 3 s validation) instead of 60 s and
``s = 40`` block rows instead of 75 at the thesis' order ``n = 11``; on this rig the
validation VAFs of the reference channels and of the roving x and z channels are within
about 2 percentage points of those of 30 s experiments with ``s = 75`` (the roving y
channel is poor in both, 17-21 %, which the identification's observability warning
names). The campaign is the largest part of the demo's CPU time (about 0.18 s per
simulated second). The closed-loop runs last 6 s each (the first 0.5 s dropped), enough
for Welch estimates with 1024-sample segments.
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "DEMO_FILES",
    "DemoConfig",
    "DemoResult",
    "closed_loop_stage",
    "run_demo",
    "summary_lines",
]

#: Names of the files a demo run writes into its output directory.
DEMO_FILES: dict[str, str] = {
    "campaign": "campaign.h5",
    "recording": "demo.rrd",
    "vaf": "vaf_table.txt",
    "closed_loop": "closed_loop.h5",
    "plots": "plots",
}


@dataclass(frozen=True)
class DemoConfig:
    """Size and settings of a demo run (defaults: the full demo, under 3 minutes).

    The defaults are the sizes of the module docstring (Sizes); :func:`run_demo` with a
    smaller config is the reduced demo of the tests.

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
        Campaign worker processes (None: one per core). Default 1, the campaign in this
        process: a spawned worker costs about 3 s of CPU to import MuJoCo, scipy and
        python-control, as much as one of the demo's experiments, and the two shared
        vCPUs of the reference machine give about one core (measured: 6 experiments of
        12 s and their true models, 18.9 s CPU and 56 s wall with 1 worker, 24.2 s CPU
        and 76 s wall with 2).
    magnification : float
        Motion magnification shown in the recording's 3D view.
    """

    positions: tuple[int, ...] = (2, 3, 4, 5, 6, 7)
    duration: float = 10.0
    train_seconds: float = 7.0
    order: int = 11
    s: int = 40
    closed_loop_seconds: float = 6.0
    controllers: tuple[str, ...] = ("iff", "wiener")
    seed: int = 0
    workers: int | None = 1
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
        from cvip_sim.control.design import CONTROLLER_LABELS

        controllers = tuple(self.controllers)
        unknown = [c for c in controllers if c not in CONTROLLER_LABELS]
        if unknown or len(set(controllers)) != len(controllers):
            raise ValueError(
                f"controllers must be distinct names from ('iff', 'wiener'), got {controllers}"
            )
        object.__setattr__(self, "controllers", controllers)
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be None or >= 1, got {self.workers}")

    def campaign_spec(self):
        """The :class:`~cvip_sim.experiments.spec.CampaignSpec` of the demo's campaign."""
        from cvip_sim.experiments.spec import CampaignSpec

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
        Wall seconds per stage, in the order run; ``"closed loop: <part>"`` entries are
        the parts of the closed-loop stage (:attr:`cvip_sim.cli.demo_loop.DemoLoop.timings`).
    cpu_seconds : dict of str to float
        CPU seconds (user + system, this process and its campaign workers) per stage: on
        shared cores the wall time says more about the other load than about the demo.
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
    cpu_seconds: dict[str, float] = field(default_factory=dict)


def _cpu_seconds() -> float:
    """User + system CPU of this process and of its finished children (campaign workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class _Stages:
    """Prints numbered stage lines with elapsed times and keeps the wall and CPU timings."""

    def __init__(self, total: int, say: Callable[[str], None]) -> None:
        self.total = total
        self.say = say
        self.k = 0
        self.timings: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self._start = time.perf_counter()
        self._cpu0: dict[str, float] = {}

    def begin(self, name: str, what: str) -> float:
        self.k += 1
        self.say(f"[{self.k}/{self.total}] {name}: {what}")
        self._cpu0[name] = _cpu_seconds()
        return time.perf_counter()

    def end(self, name: str, started: float, note: str = "") -> None:
        dt = time.perf_counter() - started
        self.timings[name] = dt
        self.cpu[name] = _cpu_seconds() - self._cpu0[name]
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
    from cvip_sim.cli.demo_identify import identification_plots, identify
    from cvip_sim.experiments.campaign import run_campaign
    from cvip_sim.sim.model import build_model
    from cvip_sim.viz.campaign import CampaignLogger, plot_campaign_psds
    from cvip_sim.viz.recorder import Recorder
    from cvip_sim.viz.rerun_motion import DEFAULT_DECIMATION
    from ident.campaign_format import PARTIAL_SUFFIX
    from ident.data import load_campaign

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
    # The campaign of an interrupted run is not resumed: its experiments would be missing
    # from this run's recording, and one of another seed or version would stop the demo.
    campaign_file = out / DEMO_FILES["campaign"]
    campaign_file.with_name(campaign_file.name + PARTIAL_SUFFIX).unlink(missing_ok=True)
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
        logger = CampaignLogger(spec, recorder, motion=DEFAULT_DECIMATION)
        files["campaign"] = run_campaign(
            spec,
            out / DEMO_FILES["campaign"],
            workers=config.workers,
            progress=progress,
            overwrite=True,
            on_result=_announcing(logger, len(spec.experiment_keys()), say, t),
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
        campaign = load_campaign(files["campaign"])
        ident = identify(campaign, config)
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
        from cvip_sim.control.design import CONTROLLER_LABELS

        names = " and ".join(CONTROLLER_LABELS[c] for c in config.controllers)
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
            stages.timings.update({f"closed loop: {k}": v for k, v in loop.timings.items()})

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
    for p in identification_plots(ident, campaign, plot_dir):
        files[f"plot:{p.stem}"] = p
    if loop is not None:
        for p in loop.plots(plot_dir):
            files[f"plot:{p.stem}"] = p
    stages.end("plots", t, f"{sum(k.startswith('plot:') for k in files)} figures")

    for line in summary_lines(ident.vaf, ident.rows, reductions, stages.timings, stages.cpu):
        say(line)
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
        cpu_seconds=dict(stages.cpu),
    )


def summary_lines(
    vaf: np.ndarray,
    rows: tuple[str, ...],
    reductions_db: dict[str, dict[str, float]],
    timings: dict[str, float],
    cpu_seconds: dict[str, float] | None = None,
) -> list[str]:
    """The closing block of the demo: worst VAF per row, reductions, wall time per stage.

    Parameters
    ----------
    vaf : ndarray, shape (len(rows), J)
        Validation VAF in percent.
    rows : tuple of str
        Output names of the VAF rows.
    reductions_db : dict
        :attr:`DemoResult.reductions_db` (controller label -> ``"weighted"`` and the POI
        components, dB).
    timings : dict of str to float
        Wall seconds per stage; ``"closed loop: <part>"`` entries are its parts.
    cpu_seconds : dict of str to float, optional
        CPU seconds of the stages (not of the parts), printed next to the wall time.

    Returns
    -------
    list of str
    """
    vaf = np.asarray(vaf, dtype=float)
    if vaf.ndim != 2 or vaf.shape[0] != len(rows):
        raise ValueError(f"vaf must have shape ({len(rows)}, J), got {vaf.shape}")
    lines = ["", "Summary:"]
    worst = ", ".join(f"{r} {v:.0f}%" for r, v in zip(rows, vaf.min(axis=1), strict=True))
    lines.append(f"  lowest validation VAF per output: {worst}")
    for label, red in reductions_db.items():
        parts = ", ".join(f"{c} {red[c]:+.1f}" for c in ("a_x", "a_y", "a_z") if c in red)
        lines.append(
            f"  {label}: weighted POI acceleration {red['weighted']:+.1f} dB vs passive "
            f"(POI {parts} dB)"
        )
    cpu = {} if cpu_seconds is None else cpu_seconds
    lines.append("  time per stage [s wall" + (", s CPU]:" if cpu else "]:"))
    for name, dt in timings.items():
        indent = "      " if name.startswith("closed loop: ") else "    "
        extra = f" ({cpu[name]:.1f} CPU)" if name in cpu else ""
        lines.append(f"{indent}{name.removeprefix('closed loop: ')}: {dt:.1f}{extra}")
    stages = [k for k in timings if not k.startswith("closed loop: ")]
    total = f"    total: {sum(timings[k] for k in stages):.1f}"
    if cpu:
        total += f" ({sum(cpu.get(k, 0.0) for k in stages):.1f} CPU)"
    lines.append(total)
    return lines


def _announcing(logger, total: int, say: Callable[[str], None], started: float):
    """``on_result`` of the campaign: record the experiment, then print a progress line
    (the progress bar only shows on a terminal, these lines everywhere)."""
    done = 0

    def on_result(result) -> None:
        nonlocal done
        logger(result)
        done += 1
        dt = time.perf_counter() - started
        say(f"      position {result.experiment.position} simulated ({done}/{total}, {dt:.1f} s)")

    return on_result


def closed_loop_stage(
    config: DemoConfig, recorder, say: Callable[[str], None], *, t0: float = 0.0
):
    """Run the closed-loop comparison of :mod:`cvip_sim.cli.demo_loop` if it can run here.

    Returns
    -------
    (loop, None) or (None, reason)
        ``loop`` (:class:`cvip_sim.cli.demo_loop.DemoLoop`) has ``reductions_db``,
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
        demo_loop = importlib.import_module("cvip_sim.cli.demo_loop")
    except ModuleNotFoundError as exc:
        return None, (
            f"module {exc.name!r} is not in this installation, so the closed-loop runner "
            "or the controllers are not available in this version"
        )
    loop = demo_loop.run(
        config.closed_loop_seconds, controllers=config.controllers, seed=config.seed, say=say
    )
    from cvip_sim.viz.rerun_motion import DEFAULT_DECIMATION

    loop.log(recorder, t0=t0, motion=DEFAULT_DECIMATION)
    return loop, None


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
