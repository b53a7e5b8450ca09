"""``cvip-sim roving``: run a roving-sensor campaign and write the dataset.

Examples
--------
::

    cvip-sim roving --out campaign.h5                      # thesis scale: 13 x 3 x 60 s
    cvip-sim roving --out poc.h5 --positions 2-7 --phases voice_coil --ideal
    cvip-sim roving --out c.h5 --spec my_campaign.toml     # everything from a spec file
    cvip-sim roving --out c.h5 --save-spec used.toml       # record the spec that ran
    cvip-sim roving --out c.h5 --rrd c.rrd --plots figs    # rerun recording, PSD figures

Every output path is checked before the first experiment runs. An interrupted run (Ctrl-C,
a kill, a full disk) keeps every finished experiment in ``OUT.partial``; the same command
resumes it ("resuming k of n") and refuses, naming what differs, if the spec, parameters
or software version changed. A finished ``OUT`` is not run again without ``--overwrite``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from cvip_sim.experiments.excitation import PHASE_KINDS
from cvip_sim.experiments.spec import TABLE_CONFIGS, CampaignSpec, parse_positions
from ident.atomic import check_writable
from ident.campaign_format import PARTIAL_SUFFIX

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``roving`` subcommand."""
    p = subparsers.add_parser(
        "roving",
        help="simulate a roving-sensor identification campaign into an HDF5 dataset",
        description=(
            "Run the experiments of thesis 2-2-9 on the simulated rig: at every roving "
            "position, one record per phase (all actuators, piezo only, voice coils only) "
            "with the same white-noise input. Options override the spec file's fields. An "
            "interrupted run leaves OUT.partial; the same command resumes it."
        ),
    )
    p.add_argument("--out", required=True, metavar="FILE", help="dataset to write (.h5)")
    p.add_argument("--spec", metavar="FILE", help="campaign spec (.toml or .json)")
    p.add_argument("--positions", metavar="LIST", help="roving positions, e.g. 2-7 or 2,8-14")
    p.add_argument(
        "--phases",
        nargs="+",
        choices=sorted(PHASE_KINDS),
        metavar="PHASE",
        help=f"phases per position, from {sorted(PHASE_KINDS)}",
    )
    p.add_argument("--duration", type=float, metavar="S", help="seconds per phase")
    p.add_argument("--table", choices=TABLE_CONFIGS, help="table suspension")
    p.add_argument("--ideal", action="store_true", help="massless roving sensor (mass 0)")
    p.add_argument("--no-noise", action="store_true", help="noise-free sensors")
    p.add_argument("--seed", type=int, metavar="N", help="campaign seed")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: cores)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    p.add_argument("--save-spec", metavar="FILE", help="also write the spec that ran")
    p.add_argument("--rrd", metavar="FILE", help="also write a rerun recording (.rrd)")
    p.add_argument("--plots", metavar="DIR", help="also write PSD figures of the data into DIR")
    p.add_argument(
        "--motion-decimation",
        type=int,
        default=10,
        metavar="N",
        help="with --rrd: draw every N-th sample of the replayed 3D motion (0: no motion; "
        "default 10, 100 poses/s)",
    )
    p.set_defaults(func=run)


def spec_from_args(args: argparse.Namespace) -> CampaignSpec:
    """The spec file (or the default spec) with the command-line overrides applied."""
    spec = CampaignSpec.load(args.spec) if args.spec else CampaignSpec()
    changes: dict[str, object] = {}
    if args.positions:
        changes["positions"] = parse_positions(args.positions)
    if args.phases:
        changes["phases"] = tuple(args.phases)
    if args.duration is not None:
        changes["duration"] = args.duration
    if args.table:
        changes["table"] = args.table
    if args.ideal:
        changes["roving_mass"] = 0.0
    if args.no_noise:
        changes["sensor_noise"] = False
    if args.seed is not None:
        changes["seed"] = args.seed
    return replace(spec, **changes) if changes else spec


def check_outputs(args: argparse.Namespace) -> None:
    """Fail now, not after the campaign, if an output cannot be written.

    Raises
    ------
    FileExistsError
        If ``--out`` is a finished campaign and ``--overwrite`` is not given.
    OSError
        If an output's directory is missing or not writable.
    """
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise FileExistsError(
            f"{out} is a finished campaign: nothing to resume; pass --overwrite to run it again"
        )
    check_writable(out, name="--out")
    for name, path in (("--save-spec", args.save_spec), ("--rrd", args.rrd)):
        if path:
            check_writable(path, name=name)
    if args.plots:
        plots = Path(args.plots)
        check_writable(plots / "psd.png" if plots.is_dir() else plots, name="--plots")


def run(args: argparse.Namespace) -> int:
    """Run the campaign; print where the data went."""
    from cvip_sim.experiments.campaign import resume_status

    spec = spec_from_args(args)
    check_outputs(args)
    partial = Path(args.out).with_name(Path(args.out).name + PARTIAL_SUFFIX)
    status = resume_status(spec, args.out)
    if args.save_spec:
        spec.save(args.save_spec)
    n = len(spec.experiment_keys())
    print(
        f"roving campaign: {len(spec.positions)} positions x {len(spec.phases)} phases "
        f"x {spec.duration:g} s = {n} experiments -> {args.out}"
    )
    if status is not None:
        print(f"resuming {status[0]} of {status[1]} experiments from {partial}")
    try:
        path = _run(spec, args)
    except KeyboardInterrupt:
        if not partial.exists():
            raise
        raise KeyboardInterrupt(
            f"the finished experiments are kept in {partial}; run the same command to resume"
        ) from None
    print(f"wrote {path}")
    return 0


def _run(spec: CampaignSpec, args: argparse.Namespace):
    from cvip_sim.experiments.campaign import run_campaign

    if args.rrd or args.plots:
        from cvip_sim.viz.campaign import run_recorded_campaign

        path, rrd, figures = run_recorded_campaign(
            spec,
            args.out,
            rrd=args.rrd,
            plots=args.plots,
            workers=args.workers,
            overwrite=args.overwrite,
            motion=args.motion_decimation or None,
        )
        for extra in [rrd, *figures] if rrd else figures:
            print(f"wrote {extra}")
        return path
    return run_campaign(spec, args.out, workers=args.workers, overwrite=args.overwrite)
