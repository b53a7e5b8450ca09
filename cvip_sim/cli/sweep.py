"""``cvip-sim sweep``: run a sweep spec (campaign -> identify -> design -> closed loop per
point) into one table.

Each point is a pure function of the spec and its index (:mod:`cvip_sim.sweep`); rows are
written as points finish, so running the same command again after an interruption
resumes the sweep without redoing finished points. At the end the spec's figure, if it
names one, is written next to the table.

Examples
--------
::

    cvip-sim sweep studies/data_budget.toml --out data_budget.h5 --workers 2
    cvip-sim sweep studies/data_budget.toml --dry-run
    cvip-sim sweep studies/roving_mass.toml --out roving_mass.parquet  # Parquet (pyarrow)
    cvip-sim sweep spec.toml --out r.h5 --scheduler tcp://host:8786   # Dask (.[sweep])
    cvip-sim sweep spec.toml --out r.h5 --scheduler local --workers 4 # Dask LocalCluster
"""

from __future__ import annotations

import argparse

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` subcommand."""
    p = subparsers.add_parser(
        "sweep",
        help="run a sweep spec (grid, random or Latin hypercube) into a results table",
        description=(
            "Vary campaign fields, identification settings and physical parameters over "
            "a grid, random draws or a Latin hypercube; run campaign -> identify -> design "
            "-> closed loop (or the stages the spec names) per point; write one row per "
            "point (parameters, figures, status, error)."
        ),
    )
    p.add_argument("spec", metavar="SPEC", help="sweep spec (.toml or .json)")
    p.add_argument(
        "--out",
        metavar="FILE",
        help="results table: .parquet (needs pyarrow) or HDF5 (.h5); required unless --dry-run",
    )
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default: cores)")
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="run on Dask: a scheduler address (tcp://host:8786) or 'local' for a "
        "LocalCluster of --workers processes (needs pip install 'cvip-sim[sweep]')",
    )
    p.add_argument(
        "--figure",
        metavar="FILE",
        help="where the spec's figure goes (default: the table's name with .png)",
    )
    p.add_argument(
        "--artefacts",
        metavar="DIR",
        help="keep each point's campaign and identified model as "
        "DIR/point-<index>-campaign.h5 and -model.npz (off by default)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a finished table")
    p.add_argument("--dry-run", action="store_true", help="print the points, run nothing")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run (or list) the sweep; returns the exit code."""
    from cvip_sim.sweep import SweepSpec, run_sweep

    spec = SweepSpec.load(args.spec)
    if args.dry_run:
        for pt in spec.points():
            values = ", ".join(f"{k}={v!r}" for k, v in pt.values.items())
            print(f"{pt.index:5d}  seed {pt.seed:10d}  {values}")
        # Cost: the simulated seconds (campaign records, settle included; MuJoCo loop
        # runs, open and closed per controller), the dominant term of a point; designs
        # on the true linearisation are made once per worker process.
        from cvip_sim.sweep.stages import controllers_of

        seconds = 0.0
        kinds = controllers_of(spec.metrics) or ("iff",)
        for pt in spec.points():
            if "campaign" in spec.pipeline:
                c = spec.campaign_spec(pt)
                seconds += len(c.positions) * (c.duration + c.settle)
            if "closed_loop" in spec.pipeline:
                cl = spec.settings(pt, "closed_loop")
                if cl["evaluation"] == "mujoco":
                    seconds += 2 * len(kinds) * cl["duration"]
        extra = ""
        if "design" in spec.pipeline:
            extra = f"; designs: {', '.join(kinds)}"
        print(
            f"{len(spec)} points, pipeline {' -> '.join(spec.pipeline)}, "
            f"{seconds:g} s of simulated records in all{extra}"
        )
        return 0
    if not args.out:
        raise ValueError("--out is required (or pass --dry-run)")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    done = run_sweep(
        spec,
        args.out,
        engine="dask" if args.scheduler else "process",
        workers=args.workers,
        scheduler=args.scheduler,
        overwrite=args.overwrite,
        artefacts=args.artefacts,
    )
    print(
        f"wrote {done.path}: {len(spec)} points ({done.resumed} resumed, {done.computed} "
        f"run now, {done.failed} failed)"
    )
    if spec.figure:
        from pathlib import Path

        from cvip_sim.sweep import read_table
        from cvip_sim.sweep.figure import plot_sweep
        from cvip_sim.viz.plots import save

        fig = plot_sweep(read_table(done.path), **spec.figure)
        print(f"wrote {save(fig, args.figure or Path(done.path).with_suffix('.png'))}")
    return 0
