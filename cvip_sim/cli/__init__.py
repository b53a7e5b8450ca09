"""The ``cvip-sim`` command line.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable taking the
parsed arguments and returning an exit code. Modules are imported lazily by name so that
``cvip-sim --help`` stays fast and one broken subcommand cannot hide the others.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "cvip_sim.cli.modes",
    "cvip_sim.cli.roving",
    "cvip_sim.cli.noise_model",
    "cvip_sim.cli.identify",
    "cvip_sim.cli.demo",
    "cvip_sim.cli.closed_loop",
)


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every subcommand registered."""
    from cvip_sim._version import __version__

    parser = argparse.ArgumentParser(
        prog="cvip-sim",
        description="CVIP 2 on a shaker table: simulation, identification and control.",
    )
    parser.add_argument("--version", action="version", version=f"cvip-sim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _limit_blas_threads() -> None:
    # Set before numpy is first imported (the command modules import it). The pipeline's
    # linear algebra is many mid-sized problems next to MuJoCo threads and worker
    # processes; a multi-threaded OpenBLAS spends more time handing work between threads
    # than it saves (measured on 2 cores: identification 35 s -> 7.9 s, feedforward
    # design 8.8 s -> 1.3 s with one thread). An explicit setting in the environment wins.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    _limit_blas_threads()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        # Input errors are the user's to fix: a one-line message, no traceback.
        print(f"cvip-sim {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
