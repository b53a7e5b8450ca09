"""``cvip-sim modes``: print the modal table of the set-up.

Examples
--------
::

    cvip-sim modes                         # tightened table, no roving sensor
    cvip-sim modes --table loose --max-freq 100
    cvip-sim modes --position 12           # roving sensor (1 % of the moving mass) at 12
    cvip-sim modes --position 12 --ideal   # ... massless and cable-free
    cvip-sim modes --sample-rate 2000      # mark the modes below 1 kHz as in band
"""

from __future__ import annotations

import argparse

from cvip_sim.sim.params import TABLE_CONFIGS

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``modes`` subcommand."""
    parser = subparsers.add_parser(
        "modes",
        help="modal table (frequencies, damping, dominant motion, discrete-time check)",
        description=(
            "Linearise the model at its static equilibrium and print every mode: natural "
            "frequency and damping ratio from the continuous (M, C, K) analysis, the same "
            "mode from the physics-rate discrete linearisation, and the body/direction "
            "holding most of its kinetic energy."
        ),
    )
    parser.add_argument(
        "--table", choices=TABLE_CONFIGS, default="tightened", help="table suspension"
    )
    parser.add_argument(
        "--position",
        type=int,
        default=None,
        metavar="N",
        help="mount the roving accelerometer's body at position N (2..14)",
    )
    parser.add_argument(
        "--ideal",
        action="store_true",
        help="massless roving sensor (needs --position)",
    )
    parser.add_argument(
        "--max-freq",
        type=float,
        default=None,
        metavar="HZ",
        help="list modes up to HZ only",
    )
    parser.add_argument(
        "--sample-rate",
        type=float,
        default=1000.0,
        metavar="HZ",
        help="experiment sample rate: marks the modes below its Nyquist frequency as in "
        "band (default 1000, thesis 2-2-9)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Build the model, compute and print its modal table."""
    from cvip_sim.sim.model import build_model
    from cvip_sim.sim.modes import modes

    if args.ideal and args.position is None:
        raise ValueError("--ideal needs --position (without a roving sensor there is no mass)")
    if args.max_freq is not None and not args.max_freq > 0:
        raise ValueError(f"--max-freq must be > 0, got {args.max_freq}")
    if not args.sample_rate > 0:
        raise ValueError(f"--sample-rate must be > 0, got {args.sample_rate}")
    model = build_model(
        table=args.table,
        roving_position=args.position,
        roving_mass=0.0 if args.ideal else None,
    )
    sensor = "none" if args.position is None else f"position {args.position}"
    if args.ideal:
        sensor += " (massless)"
    print(f"table: {args.table}; roving sensor: {sensor}")
    print(modes(model).format(args.max_freq, nyquist_hz=0.5 * args.sample_rate))
    return 0
