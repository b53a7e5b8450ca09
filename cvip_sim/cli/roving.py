"""``cvip-sim roving``: run a roving-sensor campaign and write the dataset.

Examples
--------
::

    cvip-sim roving --out campaign.h5                      # thesis scale: 13 x 3 x 60 s
    cvip-sim roving --out poc.h5 --positions 2-7 --phases voice_coil --ideal
    cvip-sim roving --out c.h5 --spec my_campaign.toml     # everything from a spec file
    cvip-sim roving --out c.h5 --save-spec used.toml       # record the spec that ran
    cvip-sim roving --out c.h5 --rrd c.rrd --plots figs    # rerun recording, PSD figures
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from cvip_sim.experiments.excitation import PHASE_KINDS
from cvip_sim.experiments.spec import TABLE_CONFIGS, CampaignSpec, parse_positions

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


def run(args: argparse.Namespace) -> int:
    """Run the campaign; print where the data went."""
    from cvip_sim.experiments.campaign import run_campaign

    spec = spec_from_args(args)
    if args.save_spec:
        spec.save(args.save_spec)
    n = len(spec.experiment_keys())
    print(
        f"roving campaign: {len(spec.positions)} positions x {len(spec.phases)} phases "
        f"x {spec.duration:g} s = {n} experiments -> {args.out}"
    )
    if args.rrd or args.plots:
        from cvip_sim.viz.campaign import run_recorded_campaign

        path, rrd, figures = run_recorded_campaign(
            spec,
            args.out,
            rrd=args.rrd,
            plots=args.plots,
            workers=args.workers,
            overwrite=args.overwrite,
        )
        for extra in [rrd, *figures] if rrd else figures:
            print(f"wrote {extra}")
    else:
        path = run_campaign(spec, args.out, workers=args.workers, overwrite=args.overwrite)
    print(f"wrote {path}")
    return 0
