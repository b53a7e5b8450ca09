"""``cvip-sim demo``: the whole pipeline in one command (README's first command).

A short ideal roving campaign (positions 2-7, voice coils only, thesis 2-2-10), PO-MOESP
with sensor roving and its validation VAF table, IFF and Wiener controllers in closed
loop against cold-plate vibration with the payload reduction in dB, a rerun recording and
the figures: :func:`cvip_sim.cli.demo_pipeline.run_demo`.

Examples
--------
::

    cvip-sim demo                      # into ./cvip-demo
    cvip-sim demo --out /tmp/demo
    rerun /tmp/demo/demo.rrd           # look at it
"""

from __future__ import annotations

import argparse

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = subparsers.add_parser(
        "demo",
        help="run campaign, identification and closed loop end to end (under 3 minutes)",
        description=(
            "Simulate an ideal roving campaign (positions 2-7, voice coils only), identify "
            "a model by PO-MOESP with sensor roving and print its validation VAF, run IFF "
            "and Wiener controllers in closed loop against cold-plate vibration and print "
            "the reductions, and write a rerun recording (demo.rrd) and figures (plots/) "
            "into OUT. Stages that this installation cannot run are named with the reason. "
            "Exit status 0 when every stage ran and every controller improved on the "
            "passive platform, 3 otherwise."
        ),
    )
    p.add_argument("--out", default="cvip-demo", metavar="DIR", help="output directory")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="campaign worker processes (default 1: the campaign runs in this process)",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the demo; 0 when every stage ran, 3 when a stage was skipped or a controller
    failed (its loop diverged, is unstable on the linear model, or made the payload worse)."""
    from cvip_sim.cli.demo_pipeline import DemoConfig, run_demo

    result = run_demo(args.out, DemoConfig(workers=args.workers, seed=args.seed))
    return 3 if result.skipped or result.failed else 0
