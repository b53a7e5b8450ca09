"""The identification stage of ``cvip-sim demo`` (:mod:`cvip_sim.cli.demo_pipeline`).

The campaign's voice-coil records reduced to the voice-coil inputs, preprocessed as the
thesis' proof of concept (2-2-9), identified by PO-MOESP with sensor roving and
validated (2-2-10); and the figures of the result: singular values, the VAF heat map and
the Bode plot of the identified against the true model.

Like the pipeline, this module imports ``ident``, ``control`` and the plotting modules
inside the functions that need them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "PREPROCESS_STEPS",
    "VOICE_COILS",
    "Identified",
    "identification_plots",
    "identification_steps",
    "identify",
    "structural_subsystem",
    "voice_coil_experiments",
]

#: The preprocessing of the proof of concept (thesis 2-2-9), before the train/valid split.
PREPROCESS_STEPS: tuple[tuple[str, dict], ...] = (
    ("detrend", {"type": "linear"}),
    ("highpass", {"cutoff": 3.0}),
    ("remove_delay", {"delay": 2}),
)

VOICE_COILS: tuple[str, ...] = ("vc_1", "vc_2", "vc_3")


@dataclass(frozen=True)
class Identified:
    """The result of :func:`identify`.

    Attributes
    ----------
    model : ident.RovingModel
    vaf : ndarray, shape (len(rows), len(positions))
        Validation VAF in percent.
    rows : tuple of str
        Output names of the VAF rows (reference channels, then ``"roving <name>"``).
    positions : tuple of int
        Roving positions of the VAF columns.
    table : str
        The VAF table as printed (thesis Table 2-1 layout).
    warnings : tuple of str
        Distinct warnings of the identification.
    """

    model: object
    vaf: np.ndarray
    rows: tuple[str, ...]
    positions: tuple[int, ...]
    table: str
    warnings: tuple[str, ...]


def voice_coil_experiments(experiments):
    """The experiments with only the voice-coil inputs ``vc_1..3`` kept.

    In the voice-coil phase the piezo inputs are identically zero; PO-MOESP would see a
    rank-deficient input and (B, D) of those columns would be undetermined.

    Raises
    ------
    KeyError
        If an experiment lacks one of ``vc_1..3``.
    """
    import dataclasses

    out = []
    for e in experiments:
        missing = [n for n in VOICE_COILS if n not in e.input_names]
        if missing:
            raise KeyError(
                f"experiment at position {e.position} has no inputs {missing}; "
                f"its inputs are {e.input_names}"
            )
        idx = [e.input_names.index(n) for n in VOICE_COILS]
        out.append(
            dataclasses.replace(
                e,
                u=e.u[:, idx],
                input_names=VOICE_COILS,
                input_units=tuple(e.input_units[i] for i in idx),
            )
        )
    return out


def identification_steps(config) -> list[tuple[str, dict]]:
    """Preprocessing steps of the demo: :data:`PREPROCESS_STEPS` then the split.

    ``config`` is a :class:`cvip_sim.cli.demo_pipeline.DemoConfig` (its
    ``train_seconds``).
    """
    return [*PREPROCESS_STEPS, ("split", {"train_seconds": config.train_seconds})]


def identify(campaign, config) -> Identified:
    """Identify the demo's model from ``campaign`` and validate it.

    Parameters
    ----------
    campaign : ident.data.Campaign
        The loaded campaign; its ``voice_coil`` phase is used.
    config : cvip_sim.cli.demo_pipeline.DemoConfig
        Its ``order``, ``s`` and ``train_seconds``.

    Returns
    -------
    Identified
    """
    from ident import identify_roving
    from ident.preprocess import preprocess
    from ident.simulate import vaf_table

    experiments = voice_coil_experiments(campaign.experiments("voice_coil"))
    prep = preprocess(experiments, identification_steps(config))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = identify_roving(
            list(prep.experiments), order=config.order, s=config.s, merge="IIb", bd="compressed"
        )
    valid = list(prep.validation)
    # One simulation of the validation data: RovingModel.vaf_table would simulate again.
    vaf = model.vaf(valid)
    rows = (*model.ref_names, *(f"roving {r}" for r in model.rov_names))
    positions = tuple(e.position for e in valid)
    return Identified(
        model=model,
        vaf=vaf,
        rows=rows,
        positions=positions,
        table=vaf_table(vaf, rows, positions),
        warnings=tuple(dict.fromkeys(str(w.message) for w in caught)),
    )


def structural_subsystem(sys, inputs: list[str], outputs: list[str]):
    """The ``inputs -> outputs`` block of ``sys`` without its structurally idle states.

    A state is kept if the sparsity pattern of ``(A, B)`` lets some of ``inputs`` reach it
    and that of ``(A, C)`` lets it reach some of ``outputs``; the others cannot take part
    in the transfer, so the block's transfer function is unchanged (exactly, no
    tolerance). The linearised rig carries a converter and anti-alias filter per output
    channel: for one voice coil to the six reference channels this keeps about half of
    its 333 states, and evaluating the frequency response (one LU per frequency) becomes
    about 8 times cheaper.

    Parameters
    ----------
    sys : control.StateSpace
        With named inputs and outputs.
    inputs, outputs : list of str
        Names of the block's ports.

    Returns
    -------
    control.StateSpace
        Same ``dt``, ports ``inputs`` and ``outputs``.

    Raises
    ------
    KeyError
        On a name ``sys`` does not have.
    """
    import control

    def index(names, have, what):
        missing = [n for n in names if n not in have]
        if missing:
            raise KeyError(f"{what} {missing} not in the model's {what} {list(have)}")
        return [list(have).index(n) for n in names]

    i = index(inputs, sys.input_labels, "inputs")
    o = index(outputs, sys.output_labels, "outputs")
    a, b, c, d = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    coupled = a != 0

    def closure(start: np.ndarray, step: np.ndarray) -> np.ndarray:
        seen = start.copy()
        while True:
            grown = seen | np.any(step[:, seen], axis=1)
            if np.array_equal(grown, seen):
                return seen
            seen = grown

    # x_k reaches x_j if A[j, k] != 0; x_j is seen by x_k if A[j, k] != 0.
    reached = closure(np.any(b[:, i] != 0, axis=1), coupled)
    observed = closure(np.any(c[o] != 0, axis=0), coupled.T)
    keep = np.flatnonzero(reached & observed)
    return control.ss(
        a[np.ix_(keep, keep)],
        b[np.ix_(keep, i)],
        c[np.ix_(o, keep)],
        d[np.ix_(o, i)],
        sys.dt,
        inputs=list(inputs),
        outputs=list(outputs),
    )


def identification_plots(ident: Identified, campaign, plot_dir: Path) -> list[Path]:
    """Write ``singular_values.png``, ``vaf.png`` and ``bode.png`` into ``plot_dir``.

    The VAF heat map marks the cells the reference-observability check flags, with its
    verdict (:func:`cvip_sim.viz.campaign_figures.observability_flags`). The Bode plot
    (magnitude and phase) compares the identified reference-pool outputs for every voice
    coil with the linearised rig at the first validated position. Returns the files
    written.
    """
    from cvip_sim.viz.campaign_figures import observability_flags
    from cvip_sim.viz.frequency_figures import plot_bode
    from cvip_sim.viz.plots import plot_singular_values, plot_vaf_heatmap, save

    written = []
    model = ident.model
    fig = plot_singular_values(
        model.singular_values, order=model.A.shape[0], title="Singular values (merged, IIb)"
    )
    written.append(save(fig, plot_dir / "singular_values.png"))
    flagged, reason = observability_flags(model, ident.rows, ident.positions)
    fig = plot_vaf_heatmap(
        ident.vaf,
        ident.rows,
        ident.positions,
        flagged=flagged,
        reason=reason,
        title="Validation VAF [%]",
    )
    written.append(save(fig, plot_dir / "vaf.png"))
    # Bode of the reference-pool outputs, identified against the linearised rig at the
    # first position (the reference channels' names are the same in both models).
    refs = list(model.ref_names)
    first = campaign.experiments("voice_coil")[0]
    units = dict(zip(first.input_names, first.input_units, strict=True))
    units.update(zip(first.ref_names, first.ref_units, strict=True))
    true = structural_subsystem(
        campaign.truth.models[ident.positions[0]].to_statespace(), list(VOICE_COILS), refs
    )
    fig = plot_bode(
        model.system,
        true,
        units=units,
        inputs=list(VOICE_COILS),
        outputs=refs,
        title="Voice coils -> reference pool: identified vs true",
    )
    written.append(save(fig, plot_dir / "bode.png"))
    return written
