"""``cvip-sim closed-loop``: run a piezo feedback controller on the plant and print its figures.

Examples
--------
::

    cvip-sim closed-loop --controller iff  # cold-plate vibration replayed by the shaker, 40 s
    cvip-sim closed-loop --controller iff --duration 20 --disturbance noise
    cvip-sim closed-loop --controller wiener --disturbance coldplate --seed 3 --out run.h5
    cvip-sim closed-loop --controller my_controller.npz  # see runs_file.save_controller
    cvip-sim closed-loop --controller wiener --disturbance coldplate --design-model model.npz

The recipes behind ``--controller`` and ``--disturbance`` are :mod:`cvip_sim.control.design`.
The default disturbance is the thesis' scenario (3-2): the cold-plate vibration, identified
as a noise model and replayed through the voice coils (the shaker). The default duration
gives the transmissibility estimate segments fine enough for the 0.32 Hz-wide piston peak
(:func:`cvip_sim.control.evaluation.welch_resolution`); shorter runs say so in the output.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cvip_sim.control.design import (
    CONTROLLERS,
    OBJECTIVE,
    design_controller,
    linear_outputs,
    load_design_plant,
    payload_variant,
    sensor_noise_model,
)
from cvip_sim.control.disturbances import (
    COLD_PLATE_OUTPUTS,
    identify_coldplate_model,
    noise_model_statespace,
    noise_shaping_filter,
)
from cvip_sim.control.ports import VOICE_COIL_NAMES
from ident.atomic import check_writable

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``closed-loop`` subcommand."""
    parser = subparsers.add_parser(
        "closed-loop",
        help="run a piezo feedback controller against the plant and print its figures",
        description=(
            "Design (or load) a controller from the piezo sensors to the piezo stacks, run it "
            "in MuJoCo against a voice-coil disturbance (by default the cold-plate vibration "
            "replayed by the shaker) and the passive reference with the same disturbance, and "
            "print POI acceleration RMS and reduction, the weighted objective, "
            "transmissibility peaks, passive-mode damping, actuator use and a stability "
            "verdict from the linearisation."
        ),
    )
    parser.add_argument(
        "--controller",
        required=True,
        metavar="iff|wiener|cautious|FILE",
        help="controller recipe, or a .npz file written by control.runs_file.save_controller",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=40.0,
        metavar="S",
        help="seconds (the default resolves the passive peaks: 8192-sample segments x 8)",
    )
    parser.add_argument(
        "--disturbance",
        choices=("coldplate", "noise"),
        default="coldplate",
        help="voice-coil drive: cold-plate vibration replayed by the shaker (thesis 3-2), "
        "or noise (--noise-rms, --noise-band)",
    )
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="seed of every draw")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE", help="HDF5 runs file")
    parser.add_argument("--table", default="tightened", help="table suspension")
    parser.add_argument(
        "--noise-rms", type=float, default=0.05, metavar="A", help="noise RMS per coil"
    )
    parser.add_argument(
        "--noise-band",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="band-limit the voice-coil noise (Hz); white if omitted",
    )
    parser.add_argument(
        "--ideal-sensors",
        action="store_true",
        help="switch sensor noise and quantisation off",
    )
    parser.add_argument(
        "--noise-model",
        type=Path,
        default=None,
        metavar="FILE",
        help="cold-plate noise model (.npz) to use instead of identifying one",
    )
    parser.add_argument(
        "--save-noise-model",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the cold-plate noise model used (.npz) for later --noise-model runs",
    )
    parser.add_argument(
        "--rho",
        type=float,
        default=1.0,
        metavar="R",
        help="weight of the feedback-uncertainty path of the cautious design (Eq. 3-19)",
    )
    parser.add_argument(
        "--design-model",
        type=Path,
        default=None,
        metavar="FILE",
        help="design iff or wiener on this identified roving model (cvip-sim identify --out)",
    )
    parser.add_argument(
        "--transient",
        type=float,
        default=0.5,
        metavar="S",
        help="seconds dropped from the figures",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Build everything the options ask for, run both loops and print the report."""
    from cvip_sim.control import closed_loop as cl
    from cvip_sim.control.evaluation import evaluate
    from cvip_sim.control.runs_file import load_controller, save_runs
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.params import PlatformParams
    from cvip_sim.sim.plant import Plant
    from cvip_sim.sim.signal_chain import SignalChainConfig

    if not (np.isfinite(args.duration) and args.duration > args.transient + 1.0):
        raise ValueError(
            f"--duration must exceed --transient + 1 s, got {args.duration} and {args.transient}"
        )
    kind = args.controller
    is_file = kind not in CONTROLLERS
    if is_file and not Path(kind).is_file():
        raise ValueError(
            f"--controller must be one of {CONTROLLERS} or an existing .npz file, got {kind!r}"
        )
    if args.design_model is not None and kind not in ("iff", "wiener"):
        raise ValueError(
            f"--design-model designs iff or wiener, not {kind!r} (the cautious design's "
            "payload variants are linearisations of the simulator)"
        )
    # Outputs are checked before the design and the runs, which they would outlast.
    for name, path in (("--out", args.out), ("--save-noise-model", args.save_noise_model)):
        if path is not None:
            check_writable(path, name=name)
    chain = SignalChainConfig(noise=False, quantisation=False) if args.ideal_sensors else None
    params = PlatformParams()
    design_plant = None
    if args.design_model is not None:
        design_plant = load_design_plant(args.design_model, params)
    plant = Plant(params, table=args.table, chain=chain)
    lin = linearize(plant, outputs=linear_outputs())
    rate = plant.control_rate
    band = tuple(args.noise_band) if args.noise_band is not None else None
    if args.disturbance == "coldplate":
        from cvip_sim.control.feedforward import shaker_feedforward
        from ident.noise_model import load_noise_model, save_noise_model

        if args.noise_model is not None:
            noise_model = load_noise_model(args.noise_model)
        else:
            noise_model = identify_coldplate_model(seed=args.seed, sample_rate=rate)
        if args.save_noise_model is not None:
            print(f"wrote {save_noise_model(noise_model, args.save_noise_model)}")
        g_n = noise_model_statespace(noise_model, rate)
        dist_model = shaker_feedforward(
            lin, g_n, u=list(VOICE_COIL_NAMES), y=list(COLD_PLATE_OUTPUTS)
        )
        dist = cl.feedforward_disturbance(
            dist_model, args.duration, sample_rate=rate, seed=args.seed
        )
    else:
        dist_model = noise_shaping_filter(args.noise_rms, band, rate)
        dist = cl.noise_disturbance(
            args.duration, rms=args.noise_rms, band=band, sample_rate=rate, seed=args.seed
        )
    if is_file:
        k = load_controller(kind)
    else:
        variants = []
        if kind == "cautious":
            for scale in (0.8, 1.2):
                varied = Plant(payload_variant(params, scale), table=args.table, chain=chain)
                variants.append(linearize(varied, outputs=linear_outputs()))
        # On an identified model the design keeps the default chain's sensor noise even
        # for --ideal-sensors: a zero-noise Wiener filter inverts the model exactly, and an
        # identified model is wrong below its excitation band (12 s ideal campaign: pz ->
        # piezo 110-210 % off at 1-2 Hz, spurious poles near 3 Hz). Designed with zero
        # noise there, the controller had a pole at |z| = 3.4 and the loop on the plant
        # |z| = 1.0046; with the default noise 1.118 and 0.99938, as the Python API
        # (design_controller's default noise model) designs on identified models.
        noise = sensor_noise_model(plant) if design_plant is None else sensor_noise_model()
        k = design_controller(
            kind,
            lin if design_plant is None else design_plant,
            dist_model,
            variants=variants,
            rho=args.rho,
            noise_model=noise,
        )
    if design_plant is not None:
        print(
            f"designed on {args.design_model} ({design_plant.nstates} states; the default "
            "chain's sensor noise, whatever --ideal-sensors says of the plant)"
        )
    closed = cl.run_closed_loop(plant, k, dist, seed=args.seed + 1, stop_on_divergence=True)
    open_ = cl.run_open_loop(plant, dist, seed=args.seed + 1)
    print(f"disturbance: {dist.description}; {args.duration:g} s, seed {args.seed}")
    if closed.divergence is not None:
        from cvip_sim.control.metrics import loops

        loop = loops.feedback_interconnection(lin, closed.controller.to_statespace())
        st = loops.stability(np.linalg.eigvals(np.asarray(loop.A)), float(loop.dt))
        print(f"closed loop {closed.controller.name} stopped: {closed.divergence}")
        print(
            f"linear-model loop: {'stable' if st.stable else 'UNSTABLE'}, spectral radius "
            f"{st.spectral_radius:.6f}; piezo commands clipped on "
            f"{', '.join(str(int(x)) for x in closed.saturated)} samples"
        )
        if args.out is not None:
            save_runs(args.out, {"open_loop": open_, "closed_loop": closed})
        return 1
    from cvip_sim.control.weighting import band_weighting

    weighting = band_weighting([f"poi_{c}" for c in OBJECTIVE], 1.0 / rate)
    report = evaluate(
        closed,
        open_,
        weighting=weighting,
        linear_plant=lin,
        objective=OBJECTIVE,
        transient=args.transient,
    )
    print(report.format())
    if args.out is not None:
        save_runs(args.out, {"open_loop": open_, "closed_loop": closed})
        print(f"runs written to {args.out}")
    return 0
