"""The ``cvip-sim`` command line.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable taking the
parsed arguments and returning an exit code. Modules are imported lazily by name so that
``cvip-sim --help`` stays fast and one broken subcommand cannot hide the others.

Errors: whatever a command raises ends as one line on stderr,
``cvip-sim COMMAND: error: ...``, with exit status 2 (130 after Ctrl-C), never a
traceback; a type that is not an input or I/O error is named in the line. Set
``CVIP_SIM_TRACEBACK=1`` in the environment to get the traceback instead.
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
    "cvip_sim.cli.sweep",
    "cvip_sim.cli.report",
    "cvip_sim.cli.calibrate",
)

#: Entry-point group through which packages above ``cvip_sim`` add subcommands
#: (``envs``' ``env-bench``, or a user's plugin; value: a module with ``register``).
#: ``cvip_sim.cli`` never names them, so the layers stay one-way.
PLUGIN_GROUP = "cvip_sim.commands"


def plugin_modules() -> tuple[str, ...]:
    """The command modules installed under :data:`PLUGIN_GROUP`, by entry-point name."""
    from importlib.metadata import entry_points

    return tuple(ep.value for ep in sorted(entry_points(group=PLUGIN_GROUP), key=lambda e: e.name))


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every subcommand registered."""
    from cvip_sim._version import __version__

    parser = argparse.ArgumentParser(
        prog="cvip-sim",
        description="CVIP 2 on a shaker table: simulation, identification and control.",
    )
    parser.add_argument("--version", action="version", version=f"cvip-sim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in (*COMMAND_MODULES, *plugin_modules()):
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


#: Errors that are the user's (input, files, disk) and need no type name in the message.
_USER_ERRORS = (ValueError, TypeError, KeyError, OSError)


def error_line(exc: BaseException) -> str:
    """The one-line text of an exception for the command line.

    Newlines are joined (HDF5's messages span lines), a ``KeyError``'s quotes dropped, and
    an unexpected type named so that a bug does not pass for an input error.
    """
    text = str(exc.args[0]) if isinstance(exc, KeyError) and len(exc.args) == 1 else str(exc)
    text = " ".join(text.split()) or type(exc).__name__
    if not isinstance(exc, _USER_ERRORS):
        text = f"{type(exc).__name__}: {text} (set CVIP_SIM_TRACEBACK=1 for the traceback)"
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code.

    Every error a command raises becomes one line on stderr and exit status 2;
    Ctrl-C gives one line and status 130.
    """
    _limit_blas_threads()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        hint = f": {' '.join(str(exc).split())}" if str(exc) else ""
        print(f"cvip-sim {args.command}: interrupted{hint}", file=sys.stderr)
        return 130
    except Exception as exc:
        if os.environ.get("CVIP_SIM_TRACEBACK"):
            raise
        print(f"cvip-sim {args.command}: error: {error_line(exc)}", file=sys.stderr)
        if getattr(exc, "hdf5_intact", True) is False:
            # HDF5 failed inside a write and would crash closing its files at exit
            # (measured: a segmentation fault); the file is repaired on resume.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(2)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
