"""``cvip-sim identify``: PO-MOESP with sensor roving on a campaign file (thesis 2-2-9).

Loads a dataset written by ``cvip-sim roving`` (or lab data in the same layout,
:func:`ident.data.load_campaign`), preprocesses it as the thesis did (detrend, 3 Hz
high-pass, removal of the 2-sample delay; ``--preprocess none`` skips it), splits every
experiment into a training part (the first ``--train-fraction``, thesis: 40 s of 60 s) and
a validation part, identifies one model of
all virtual sensors with :func:`ident.identify_roving`, and prints the leading singular
values and the validation VAF in the layout of thesis Tables 2-1 .. 2-10.

Examples
--------
::

    cvip-sim identify campaign.h5 --order 60 -s 150
    cvip-sim identify campaign.h5 --order 60 -s 150 --merge Ia --base 3 --bd regression
    cvip-sim identify poc.h5 --order 11 -s 75 --phase voice_coil --out model.npz
"""

from __future__ import annotations

import argparse
import os
import warnings
from pathlib import Path

from cvip_sim.experiments.spec import parse_positions

__all__ = ["register", "run", "save_model"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``identify`` subcommand."""
    p = subparsers.add_parser(
        "identify",
        help="identify a state-space model from a roving campaign (PO-MOESP)",
        description=(
            "PO-MOESP with sensor roving (thesis 2-2): compress every experiment, merge "
            "them (Algorithm Ia, Ib, IIa or IIb), estimate (A, C) by shift invariance and "
            "(B, D) from the compressed data or by regression, then print the validation "
            "VAF per output and roving position."
        ),
    )
    p.add_argument("file", metavar="FILE", help="campaign dataset (.h5)")
    p.add_argument("--order", type=int, required=True, metavar="N", help="model order")
    p.add_argument("-s", type=int, required=True, metavar="S", help="PO-MOESP block rows")
    p.add_argument("--merge", choices=["Ia", "Ib", "IIa", "IIb"], default="IIb")
    p.add_argument("--bd", choices=["compressed", "regression"], default="compressed")
    p.add_argument("--base", type=int, default=0, metavar="J", help="base experiment index")
    p.add_argument("--phase", metavar="PHASE", help="phase to use (default: the first)")
    p.add_argument("--positions", metavar="LIST", help="roving positions, e.g. 2-7")
    p.add_argument(
        "--train-fraction",
        type=float,
        default=2 / 3,
        metavar="F",
        help="leading fraction of every experiment used for training (default 2/3)",
    )
    p.add_argument(
        "--preprocess",
        choices=["thesis", "none"],
        default="thesis",
        help="thesis (default): detrend, high-pass, remove the known delay (2-2-9); none: raw",
    )
    p.add_argument("--highpass", type=float, default=3.0, metavar="HZ", help="high-pass corner")
    p.add_argument("--delay", type=int, default=2, metavar="N", help="known delay, samples")
    p.add_argument("--weights", choices=["none", "rms"], default="none", help="output weights")
    p.add_argument("--stabilize", action="store_true", help="stabilise an unstable A")
    p.add_argument("--out", metavar="FILE", help="write the model to this .npz file")
    p.set_defaults(func=run)


def save_model(path: str | os.PathLike[str], model, preprocessing=()) -> Path:
    """Write the roving model to ``path`` (.npz) atomically (:func:`ident.save_roving_model`).

    The file holds ``A, B, C, D, dt, inputs, outputs, singular_values`` as plain arrays and
    everything else the model recorded, with the ``preprocessing`` history of its data,
    so ``cvip-sim closed-loop --design-model`` can design on it.
    """
    from ident.roving_file import save_roving_model

    return save_roving_model(model, path, preprocessing=preprocessing)


def run(args: argparse.Namespace) -> int:
    """Run the identification; returns the exit code."""
    from ident import identify_roving
    from ident.data import load_campaign

    if not 0 < args.train_fraction < 1:
        raise ValueError(f"--train-fraction must be in (0, 1), got {args.train_fraction}")
    campaign = load_campaign(args.file)
    phase = args.phase or campaign.meta.phases[0]
    positions = parse_positions(args.positions) if args.positions else None
    experiments = campaign.experiments(phase, positions)
    history = ()
    if args.preprocess == "thesis":
        from ident.preprocess import preprocess

        steps = [
            ("detrend", {"type": "linear"}),
            ("highpass", {"cutoff": args.highpass}),
            ("remove_delay", {"delay": args.delay}),
        ]
        done = preprocess(experiments, steps)
        experiments = list(done.experiments)
        history = done.history
        print("preprocessed: " + ", ".join(f"{r.name} {dict(r.parameters)}" for r in done.history))
    n_train = round(experiments[0].n_samples * args.train_fraction)
    train = [e.segment(0, n_train) for e in experiments]
    valid = [e.segment(n_train, e.n_samples) for e in experiments]
    print(
        f"{args.file}: phase {phase!r}, positions {[e.position for e in experiments]}, "
        f"{n_train} training / {experiments[0].n_samples - n_train} validation samples"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = identify_roving(
            train,
            order=args.order,
            s=args.s,
            merge=args.merge,
            bd=args.bd,
            base=args.base,
            weights=None if args.weights == "none" else args.weights,
            stabilize=args.stabilize,
        )
    for w in caught:
        print(f"warning: {w.message}")
    sv = model.singular_values
    shown = min(sv.size, args.order + 10)
    print(
        f"singular values 1..{shown} (relative): "
        + " ".join(f"{x:.3g}" for x in sv[:shown] / sv[0])
    )
    print(
        f"model: n = {model.A.shape[0]}, compression {model.compression}, merge {args.merge}, "
        f"(B, D) {args.bd}"
    )
    print()
    print(model.vaf_table(valid))
    if args.out:
        print(f"\nwrote {save_model(args.out, model, history)}")
    if not model.reference_observable:
        print(f"\nreference pool misses dynamics at positions {model.unobservable_positions}")
    return 0
