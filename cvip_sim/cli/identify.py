"""``cvip-sim identify``: PO-MOESP with sensor roving on a campaign file (thesis 2-2-9).

Loads a dataset written by ``cvip-sim roving`` (or lab data in the same layout,
:func:`ident.data.load_campaign`), preprocesses it as the thesis did (detrend, 3 Hz
high-pass, removal of the 2-sample delay; ``--preprocess none`` skips it), splits every
experiment into a training part (the first ``--train-fraction``, thesis: 40 s of 60 s) and
a validation part, identifies one model of
all virtual sensors with :func:`ident.identify_roving`, and prints the leading singular
values and the validation VAF in the layout of thesis Tables 2-1 .. 2-10, the normalised
RMS fit and, where the file holds the true model (simulated campaigns), the error of the
frequency response over a band (:mod:`ident.validation`). A validation that cannot be
computed (a diverging simulation) is an error with exit status 1, never a ``nan%`` cell.

The defaults are the robust choices (issue 14): Algorithm 2 for ``(B, D)``, every input
and output scaled to unit RMS, unstable poles moved inside the unit circle with a
warning that lists them. The thesis' own settings are ``--bd compressed --weights none
--no-stabilize``.

Examples
--------
::

    cvip-sim identify campaign.h5 --order 60 -s 150
    cvip-sim identify campaign.h5 --order 60 -s 150 --merge Ia --base 3 --bd regression
    cvip-sim identify poc.h5 --order 11 -s 75 --phase voice_coil --out model.npz
    cvip-sim identify poc.h5 --order 11 -s 75 --refine --uncertainty   # modes with std
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from cvip_sim.experiments.spec import parse_positions

__all__ = ["register", "run", "save_model"]


def _order(text: str) -> int | str:
    """``--order``: a positive integer or ``auto``."""
    if text == "auto":
        return text
    value = int(text) if text.isdigit() else 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'auto', got {text!r}")
    return value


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
    p.add_argument(
        "--order",
        type=_order,
        default="auto",
        metavar="N",
        help="model order, or auto (default): a scan over orders scored on held-out data, "
        "AIC/BIC and the unexplained share (ident.order_selection); prints its table",
    )
    p.add_argument(
        "-s",
        type=int,
        default=30,
        metavar="S",
        help="PO-MOESP block rows of past and future (default 30: orders up to (s - 1) "
        "times the number of outputs; the thesis used 75 for n = 11, at 2.5x the cost)",
    )
    p.add_argument("--merge", choices=["Ia", "Ib", "IIa", "IIb"], default="IIb")
    p.add_argument(
        "--bd",
        choices=["regression", "compressed"],
        default="regression",
        help="(B, D) by Algorithm 2 (regression, default: robust) or 1 (compressed, thesis)",
    )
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
    p.add_argument(
        "--weights",
        choices=["rms", "none"],
        default="rms",
        help="rms (default): scale every input and output to unit RMS, so units do not "
        "matter; none: the thesis' unweighted fit",
    )
    p.add_argument(
        "--stabilize",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="move unstable poles inside the unit circle (Listing B.27; default on)",
    )
    p.add_argument(
        "--band",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="band (Hz) of the frequency-response comparison with the file's true model "
        "(default 10 Hz to 0.4 x the sample rate)",
    )
    p.add_argument(
        "--refine",
        action="store_true",
        help="refine the subspace model by least squares on the training experiments "
        "(ident.refine: one x0 per experiment, stable modal form); kept only if better "
        "on the validation data; prints the before/after table",
    )
    p.add_argument(
        "--refine-criterion",
        choices=["simulation", "prediction"],
        default="simulation",
        help="error minimised by --refine: simulation (default) or one-step prediction "
        "(Kalman gains of the start kept fixed; about 20x slower)",
    )
    p.add_argument(
        "--refine-method",
        choices=["auto", "trf", "gauss-newton"],
        default="auto",
        help="--refine's optimiser: auto (default: gauss-newton for the simulation error, "
        "trf for prediction), trf (finite-difference Jacobian) or gauss-newton (analytic "
        "normal equations, memory p^2: thesis-scale models; simulation error only)",
    )
    p.add_argument(
        "--refine-weighting",
        choices=["output", "channel"],
        default="output",
        help="--refine's weighting: output (default: every reference and roving output "
        "of the merged model weighs the same, however many experiments recorded it) or "
        "channel (every recorded channel of every experiment weighs the same, so the "
        "reference outputs count J times)",
    )
    p.add_argument(
        "--uncertainty",
        action="store_true",
        help="with --refine: print the refined model's modes (natural frequency, damping) "
        "with standard deviations from the Jacobian at the optimum (ident.uncertainty)",
    )
    p.add_argument(
        "--residuals",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="residual tests of the one-step prediction errors on the validation data "
        "(MATLAB resid: Ljung-Box whiteness and independence of the inputs, per output and "
        "position; the Kalman gains identified from the training data, ident.innovation; "
        "about a minute for n = 20 and six 60 s experiments). Default: on with --refine "
        "(the verdicts on the model it returns, as resid follows pem), off without",
    )
    p.add_argument(
        "--residuals-plot",
        metavar="DIR",
        help="with --residuals: write the auto- and cross-correlation figure of every "
        "position as DIR/residuals_pos<k>.png (MATLAB resid's figure)",
    )
    p.add_argument("--out", metavar="FILE", help="write the model to this .npz file")
    p.add_argument(
        "--stabilisation-plot",
        metavar="FILE",
        help="with --order auto: write the scan's stabilisation diagram (.png, .pdf, .svg)",
    )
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

    if args.residuals is None:
        args.residuals = bool(args.refine)
    if args.residuals_plot and not args.residuals:
        raise ValueError("--residuals-plot needs --residuals")
    if args.residuals_plot and not Path(args.residuals_plot).is_dir():
        raise ValueError(f"--residuals-plot must be an existing directory: {args.residuals_plot}")
    if args.uncertainty and not args.refine:
        raise ValueError("--uncertainty needs --refine (it is taken at the refined optimum)")
    if not 0 < args.train_fraction < 1:
        raise ValueError(f"--train-fraction must be in (0, 1), got {args.train_fraction}")
    if args.out:  # before the identification, not after it
        from ident.atomic import check_writable

        check_writable(args.out, name="--out")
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
            input_weights=None if args.weights == "none" else args.weights,
            stabilize=args.stabilize,
        )
    scan = model.order_scan
    if scan is not None:
        print(f"order scan ({100 * scan.holdout:.0f} % of every training record held out)")
        print(scan.table())
        print(scan.reason)
        if args.stabilisation_plot:
            from cvip_sim.viz.plots import save
            from cvip_sim.viz.stabilisation import plot_stabilisation

            fig = plot_stabilisation(scan.diagram, chosen=scan.order)
            print(f"wrote {save(fig, args.stabilisation_plot)}")
    for w in caught:
        print(f"warning: {w.message}")
    sv = model.singular_values
    shown = min(sv.size, model.A.shape[0] + 10)
    print(
        f"singular values 1..{shown} (relative): "
        + " ".join(f"{x:.3g}" for x in sv[:shown] / sv[0])
    )
    print(
        f"model: n = {model.A.shape[0]}, compression {model.compression}, merge {args.merge}, "
        f"(B, D) {args.bd}"
    )
    print()
    if args.refine:
        from ident.refine import refine_roving

        refinement = refine_roving(
            model,
            train,
            valid,
            criterion=args.refine_criterion,
            method=args.refine_method,
            weighting=args.refine_weighting,
        )
        print(refinement.summary())
        print()
        if args.uncertainty:
            print_modes(refinement)
        model = refinement.model
    failed = None
    try:
        print_validation(model, valid, campaign, args, history)
    except ValueError as exc:  # e.g. an unstable model diverging: say why, no nan cells
        failed = exc
    if args.residuals and failed is None:
        results = print_residuals(model, train, valid)
        if args.residuals_plot:
            from cvip_sim.viz.plots import save
            from cvip_sim.viz.residuals import plot_residuals

            for pos, analysis in results.items():
                fig = plot_residuals(analysis, title=f"roving position {pos}")
                print(f"wrote {save(fig, Path(args.residuals_plot) / f'residuals_pos{pos}.png')}")
    if args.out:
        print(f"\nwrote {save_model(args.out, model, history)}")
    if not model.reference_observable:
        print(f"\nreference pool misses dynamics at positions {model.unobservable_positions}")
    if failed is not None:
        print(f"error: validation failed: {failed}", file=sys.stderr)
        return 1
    return 0


def print_modes(refinement) -> None:
    """The refined optimum's modes with standard deviations, or why there are none."""
    from ident.uncertainty import modal_uncertainty, refinement_uncertainty

    try:
        modes = modal_uncertainty(refinement_uncertainty(refinement))
    except ValueError as exc:  # no optimum: the refinement could not run
        print(f"no uncertainty: {exc}\n")
        return
    note = "" if refinement.returned == "refined" else " (not the returned model)"
    print(f"modes of the refined optimum{note}, first-order standard deviations")
    print(modes.table())
    print()


def print_residuals(model, train, valid, *, confidence: float = 0.99) -> dict:
    """Whiteness and input-independence verdicts of the one-step prediction errors on the
    validation data, per output and position, with the p-values behind them; returns the
    analyses by position."""
    from ident import identify_innovation, roving_residuals
    from ident.validation import value_table

    predictor = identify_innovation(model, train)
    results = roving_residuals(predictor, valid, confidence=confidence)
    positions = [e.position for e in valid]
    names = model.output_names()
    white = np.full((len(names), len(positions)), np.nan)
    indep = np.full_like(white, np.nan)
    for k, pos in enumerate(positions):
        r = results[pos]
        for i, name in enumerate(r.output_names):
            white[names.index(name), k] = r.whiteness_p[i]
            indep[names.index(name), k] = r.independence_p[i]
    alpha = 1 - confidence
    n_ok = [int(np.sum(v[np.isfinite(v)] > alpha)) for v in (white, indep)]
    total = int(np.isfinite(white).sum())
    n = valid[0].n_samples
    print(
        f"\nresidual tests of the one-step prediction errors (validation, N = {n}, "
        f"{100 * confidence:g} %): p-values, a cell passes above {alpha:g}"
    )
    print("whiteness (Ljung-Box)")
    print(value_table(white, names, positions, unit="", decimals=3))
    print("independence of the inputs")
    print(value_table(indep, names, positions, unit="", decimals=3))
    print(
        f"white: {n_ok[0]} of {total} cells; independent of the inputs: {n_ok[1]} of {total}"
        + (
            " (at this N the tests see any model error: a high VAF with failed tests means "
            "structure the model lacks, e.g. modes above its order)"
            if min(n_ok) < total
            else ""
        )
    )
    return results


def print_validation(model, valid, campaign, args, history) -> None:
    """VAF (thesis tables), normalised RMS fit and, where the file has its true model,
    the frequency-response error (:mod:`ident.validation`)."""
    from ident.validation import compare_roving_model, value_table

    positions = [e.position for e in valid]
    print("validation VAF")
    print(model.vaf_table(valid))
    print("\nvalidation fit, 100 (1 - |y - y_est| / |y - mean y|)")
    print(value_table(model.fit(valid), model.output_names(), positions))
    if campaign.truth is None:
        return
    fs = valid[0].sample_rate
    band = tuple(args.band) if args.band else (10.0, 0.4 * fs)
    delay = args.delay if any(r.name == "remove_delay" for r in history) else 0
    try:
        cmp = compare_roving_model(model, valid, campaign.truth.models, band=band, delay=delay)
    except (KeyError, ValueError) as exc:  # e.g. channels renamed by preprocessing
        print(f"\nfrequency-response comparison with the true model skipped: {exc}")
        return
    if not cmp:
        return
    done = [p for p in positions if p in cmp]
    for title, attr, unit in (
        ("magnitude error (dB)", "output_magnitude_error_db", ""),
        ("phase error (deg)", "output_phase_error_deg", ""),
    ):
        values = np.stack([getattr(cmp[p], attr) for p in done], axis=1)
        print(
            f"\nfrequency response vs the true model, {band[0]:g}-{band[1]:g} Hz, {title}, "
            "RMS over the band weighted by the true response"
        )
        print(value_table(values, model.output_names(), done, unit=unit, decimals=1))
