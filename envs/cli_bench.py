"""``cvip-sim env-bench``: the baseline leaderboard of the env task family.

The command lives in ``envs`` (the top layer) because it runs the envs; ``cvip_sim.cli``
lists it by module name only (``COMMAND_MODULES``, imported by name at parser build) and
never imports ``envs`` code itself.

Examples
--------
::

    cvip-sim env-bench                          # every v1 task, 3 seeds, 0.5 s episodes
    cvip-sim env-bench --tasks cvip/Isolation-v1 --seeds 0 1 2 3 4 --duration 2
    cvip-sim env-bench --json board.json        # the table, and every episode as JSON
    cvip-sim env-bench --json -                 # JSON on stdout instead of the table
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

__all__ = ["default_design_cache", "register", "run"]


def default_design_cache() -> Path:
    """``$XDG_CACHE_HOME/cvip-sim/designs`` (``~/.cache/...`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "cvip-sim" / "designs"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``env-bench`` subcommand."""
    from envs.leaderboard import CONTROLLERS, DEFAULT_DURATION, DEFAULT_SEEDS, DEFAULT_SETTLE

    parser = subparsers.add_parser(
        "env-bench",
        help=(
            "leaderboard of the env tasks: zero action, IFF, Wiener, nominal Wiener, "
            "cautious Wiener"
        ),
        description=(
            "Run every controller on every task of the cvip/...-v1 family for the same "
            "seeds and print the mean reward per step (mean +- sample standard deviation over "
            "the seeds) and the episodes where a design went unstable (terminated by the "
            "env, or a linear-loop pole |z| >= 1 on the episode's plant)."
        ),
    )
    parser.add_argument(
        "--tasks", nargs="+", default=None, metavar="ID", help="task ids (default: all v1)"
    )
    parser.add_argument(
        "--controllers",
        nargs="+",
        default=list(CONTROLLERS),
        choices=CONTROLLERS,
        metavar="NAME",
        help=f"columns, from {', '.join(CONTROLLERS)} (default: all)",
    )
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=int,
        default=list(DEFAULT_SEEDS),
        metavar="N",
        help=f"reset seeds (default: {' '.join(map(str, DEFAULT_SEEDS))})",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION,
        metavar="S",
        help=f"scored part of each episode in s (default {DEFAULT_DURATION:g})",
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=DEFAULT_SETTLE,
        metavar="S",
        help="unscored start of each episode in s, the controller acting: the platform "
        f"rings up from rest under the disturbance (default {DEFAULT_SETTLE:g})",
    )
    parser.add_argument(
        "--json",
        default=None,
        metavar="FILE",
        help="also write the leaderboard (cells and episodes) as JSON; '-' for stdout "
        "instead of the table",
    )
    parser.add_argument(
        "--design-cache",
        default=None,
        metavar="DIR",
        help=f"on-disk design cache (default {default_design_cache()})",
    )
    parser.add_argument(
        "--no-design-cache", action="store_true", help="design in the process only"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the leaderboard and print it (and write its JSON)."""
    from envs.leaderboard import render_text, run_leaderboard
    from ident.atomic import atomic_target, check_writable

    if args.json not in (None, "-"):
        check_writable(args.json, name="--json")
    cache = None
    if not args.no_design_cache:
        cache = Path(args.design_cache) if args.design_cache else default_design_cache()
    board = run_leaderboard(
        args.tasks,
        args.controllers,
        args.seeds,
        duration=args.duration,
        settle=args.settle,
        design_cache=cache,
        progress=lambda line: print(line, file=sys.stderr, flush=True),
    )
    payload = json.dumps(board.to_dict(), indent=1)
    if args.json == "-":
        print(payload)
        return 0
    print(render_text(board))
    if args.json is not None:
        with atomic_target(args.json) as tmp:
            tmp.write_text(payload + "\n")
    return 0
