"""Run a roving-sensor campaign on the simulated rig and store it (thesis 2-2-1, 2-2-9).

Every experiment ``(position, phase)`` is an independent simulation: the plant is built
with the roving triad (and its mass) at ``position``, driven by the phase's input record
(the same for every position, 2-2-2, unless the spec gives every experiment its own:
``excitation_per_experiment``) and by sensor noise drawn from a seed of its own
(campaign seed, position and phase), and its readings are written to the dataset through
:class:`ident.campaign_writer.CampaignWriter`. Experiments run in worker processes, one per
core by default (:mod:`cvip_sim.experiments.workers`: they end with the parent, even
after a ``SIGKILL``); the parent process is the only writer, so the HDF5 file never sees
two writers.
An interrupted campaign (Ctrl-C, a kill, a full disk) leaves ``<out>.partial`` with every
experiment finished so far; running the same spec again resumes it and skips what is
complete. A different spec, parameter set, geometry or software version is refused, never
mixed into the file.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cvip_sim._version import __version__
from cvip_sim.experiments.excitation import PHASE_KINDS
from cvip_sim.experiments.spec import CampaignSpec
from cvip_sim.experiments.workers import make_pool, stop_pool
from cvip_sim.sim.records import to_plain
from ident.atomic import check_writable
from ident.campaign_format import PARTIAL_SUFFIX, CampaignMeta, ExperimentTruth, TrueModel
from ident.campaign_writer import CampaignWriter
from ident.experiment import RovingExperiment
from ident.rigid_body import DOF_NAMES, MountFrames

__all__ = [
    "ExperimentResult",
    "campaign_meta",
    "chain_config",
    "platform_frames",
    "resume_status",
    "run_campaign",
    "run_experiment",
]


def chain_config(spec: CampaignSpec):
    """The :class:`~cvip_sim.sim.signal_chain.SignalChainConfig` a spec asks for.

    ``signal_chain=False`` removes the converter and analogue filters, range and
    quantisation but keeps the sensors themselves (charge amplifier, gains);
    ``sensor_noise`` switches the noise.
    """
    from cvip_sim.sim.signal_chain import SignalChainConfig

    chain = SignalChainConfig(control_rate=spec.sample_rate, noise=spec.sensor_noise)
    if not spec.signal_chain:
        chain = chain.without(
            "reconstruction", "anti_alias", "analog", "adc_range", "quantisation"
        )
    return chain


def _experiment_seed(spec: CampaignSpec, position: int, phase: str) -> np.random.SeedSequence:
    # One independent noise stream per experiment, fixed by the campaign seed alone: the
    # position is part of it, or every position would see the same noise.
    return np.random.SeedSequence([spec.seed, position, list(PHASE_KINDS).index(phase), 1])


def _plant(spec: CampaignSpec, position: int, params):
    """The plant of the experiments at ``position``: roving mass there, the spec's chain."""
    from cvip_sim.sim.plant import Plant

    return Plant(
        params,
        table=spec.table,
        roving_position=position,
        roving_mass=spec.roving_mass,
        chain=chain_config(spec),
    )


@dataclass(frozen=True)
class ExperimentResult:
    """What a worker returns for one experiment (picklable)."""

    experiment: RovingExperiment
    truth: ExperimentTruth
    start_time: float
    clipped: dict[str, int]


def run_experiment(spec: CampaignSpec, position: int, phase: str, params=None) -> ExperimentResult:
    """Simulate one experiment of ``spec`` and return its record (no file I/O).

    The first ``spec.n_settle`` samples are simulated and dropped so that filter and
    charge-amplifier transients are gone from the stored record.
    """
    if (position, phase) not in spec.experiment_keys():
        raise KeyError(f"experiment ({position}, {phase!r}) is not part of the campaign spec")
    plant = _plant(spec, position, params)
    u = spec.input_record(phase, position)
    record = plant.run(u, seed=np.random.default_rng(_experiment_seed(spec, position, phase)))
    keep = slice(spec.n_settle, None)
    experiment = record.to_experiment(phase).segment(spec.n_settle, len(record.time))
    # The plant's truth columns are in the dataset's order (DOF_NAMES, thesis Eq. 2-102).
    truth = ExperimentTruth(pedestal_bottom=record.cold_plate_acc[keep], poi=record.poi_acc[keep])
    return ExperimentResult(experiment, truth, float(record.time[spec.n_settle]), record.clipped)


def true_model(spec: CampaignSpec, position: int, params=None) -> TrueModel:
    """The linearised true model seen by the experiments at ``position``.

    Outputs: the reference pool, the roving triad at ``position`` and the ground-truth
    6-DOF accelerations, with the signal chain the spec uses (:func:`cvip_sim.sim.linearize`).
    """
    from cvip_sim.sim.linearize import linearize

    plant = _plant(spec, position, params)
    outputs = [f"piezo_{i}" for i in (1, 2, 3)]
    outputs += [f"acc_{j}_{a}" for j in (1, position) for a in "xyz"]
    outputs += [f"{b}_{c}" for b in ("cold_plate", "poi") for c in DOF_NAMES]
    sys_ = linearize(plant, signal_chain=spec.signal_chain, outputs=outputs)
    return TrueModel.from_statespace(sys_)


def platform_frames(params=None) -> MountFrames:
    """The 14 mount frames of ``params`` (default :class:`~cvip_sim.sim.params.PlatformParams`)
    as the datasets record them (:attr:`ident.campaign_format.CampaignMeta.geometry`)."""
    from cvip_sim.sim.model import mount_geometry_of
    from cvip_sim.sim.params import PlatformParams

    geo = mount_geometry_of(PlatformParams() if params is None else params)
    return MountFrames(tuple(range(1, 15)), geo.positions, geo.rotations)


def campaign_meta(spec: CampaignSpec, params=None) -> CampaignMeta:
    """Dataset metadata of a campaign: spec, full parameter set, mount geometry, version."""
    from cvip_sim.sim.params import PlatformParams

    params = PlatformParams() if params is None else params
    frames = platform_frames(params)
    chain = chain_config(spec)
    return CampaignMeta(
        sample_rate=spec.sample_rate,
        positions=spec.positions,
        phases=spec.phases,
        geometry=frames,
        spec=json.dumps(spec.to_dict(), sort_keys=True),
        parameters=json.dumps(
            {"platform": to_plain(params), "signal_chain": to_plain(chain)}, sort_keys=True
        ),
        software_version=f"cvip-sim {__version__}",
        seed=spec.seed,
        has_truth=True,
    )


def _progress(total: int, initial: int, enabled: bool | None):
    from tqdm.auto import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, initial=initial, disable=not enabled, desc="roving", unit="exp")


def resume_status(
    spec: CampaignSpec, out: str | os.PathLike[str], params=None
) -> tuple[int, int] | None:
    """How far an interrupted campaign at ``out`` got: ``(done, total)`` experiments.

    ``None`` when there is no ``<out>.partial`` to resume. The partial file is checked
    as :func:`run_campaign` would check it (same spec, parameters, geometry and software
    version, or :class:`~ident.campaign_format.DatasetError` naming what differs) and
    repaired if a crash left a half-written group, so a command can say what it resumes
    before it starts.
    """
    partial = Path(out).with_name(Path(out).name + PARTIAL_SUFFIX)
    if not partial.exists():
        return None
    with CampaignWriter(out, campaign_meta(spec, params), overwrite=True) as writer:
        return len(writer.completed()), len(spec.experiment_keys())


def run_campaign(
    spec: CampaignSpec,
    out: str | os.PathLike[str],
    *,
    params=None,
    workers: int | None = None,
    progress: bool | None = None,
    overwrite: bool = False,
    on_result: Callable[[ExperimentResult], None] | None = None,
) -> Path:
    """Run every experiment of ``spec`` and write the campaign to ``out``.

    Parameters
    ----------
    spec : CampaignSpec
        What to run.
    out : path-like
        Final file name (``.h5``). While running, data go to ``<out>.partial``; the final
        name appears only when every experiment and true model is stored.
    params : PlatformParams, optional
        Physical parameters (default ``PlatformParams()``); recorded in the file.
    workers : int, optional
        Worker processes (default: the number of cores). ``1`` runs in this process.
    progress : bool, optional
        Show a progress bar (default: only when stderr is a terminal).
    overwrite : bool
        Replace an existing complete file at ``out``.
    on_result : callable, optional
        Called in this process with each finished :class:`ExperimentResult` after it is
        written (the rerun recorder uses it).

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    FileExistsError
        ``out`` exists (a finished campaign) and ``overwrite`` is False.
    FileNotFoundError, PermissionError
        ``out`` cannot be written (checked before any simulation).
    ValueError
        A partial file from a different spec, parameter set, geometry or software version
        (:class:`~ident.campaign_format.DatasetError` naming what differs; it is never
        mixed), or one too damaged to resume.
    ident.campaign_writer.CampaignWriteError
        The disk is full or a write failed; every experiment finished before is kept.
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(
            f"{out} exists: the campaign is finished, nothing to resume; pass overwrite=True "
            "to run it again"
        )
    check_writable(out, name="out")
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    meta = campaign_meta(spec, params)
    with CampaignWriter(out, meta, overwrite=overwrite) as writer:
        todo = [k for k in spec.experiment_keys() if not writer.has(*k)]
        models = [p for p in spec.positions if not writer.has_model(p)]
        done = len(spec.experiment_keys()) - len(todo)
        bar = _progress(len(spec.experiment_keys()), done, progress)
        try:
            if workers == 1 or len(todo) + len(models) <= 1:
                for position in models:
                    writer.write_true_model(position, true_model(spec, position, params))
                for position, phase in todo:
                    _store(writer, run_experiment(spec, position, phase, params), on_result)
                    bar.update()
            else:
                _run_parallel(spec, params, workers, todo, models, writer, bar, on_result)
        finally:
            bar.close()
        writer.finalize()
    return out


def _store(writer: CampaignWriter, result: ExperimentResult, on_result) -> None:
    writer.write_experiment(result.experiment, start_time=result.start_time, truth=result.truth)
    if on_result is not None:
        on_result(result)


def _run_parallel(spec, params, workers, todo, models, writer, bar, on_result) -> None:
    pool = make_pool(workers)
    try:
        futures: dict[cf.Future, tuple] = {}
        for position in models:
            futures[pool.submit(true_model, spec, position, params)] = ("model", position)
        for key in todo:
            futures[pool.submit(run_experiment, spec, *key, params)] = ("exp", key)
        for fut in cf.as_completed(futures):
            kind, key = futures[fut]
            if kind == "model":
                writer.write_true_model(key, fut.result())
            else:
                _store(writer, fut.result(), on_result)
                bar.update()
    except BaseException:
        # Results still running would be thrown away: end the workers now.
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)
