"""The stages a sweep point may run, their settings and the figures each produces (issue 20).

A point runs an ordered selection of :data:`PIPELINE` in which every stage has what it
needs: ``identify`` the campaign's records, ``design`` an identified model when
``design.model = "identified"`` (on the true linearisation it needs nothing), and
``closed_loop`` the designs. Settings of the ``identify``, ``design`` and ``closed_loop``
stages have defaults here and are type-checked by the spec; a setting is varied as
``STAGE.NAME``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from cvip_sim.experiments.spec import _is_int, _is_real

__all__ = [
    "CLOSED_LOOP_DEFAULTS",
    "CONTROLLER_KINDS",
    "DESIGN_DEFAULTS",
    "IDENTIFY_DEFAULTS",
    "METRICS",
    "PIPELINE",
    "STAGE_DEFAULTS",
    "STAGE_TYPES",
    "check_pipeline",
    "controllers_of",
]

#: The stages a point may run, in this order.
PIPELINE: tuple[str, ...] = ("campaign", "identify", "design", "closed_loop")
#: The controller recipes of the design stage (:func:`cvip_sim.control.design.design_controller`).
CONTROLLER_KINDS: tuple[str, ...] = ("iff", "wiener", "cautious")

#: Identification settings of a point (``cvip-sim identify``'s defaults).
IDENTIFY_DEFAULTS: dict[str, Any] = {
    "order": 8,
    "s": 10,
    "merge": "IIb",
    "bd": "regression",
    "weights": "rms",
    "stabilize": True,
    "base": 0,
    "train_fraction": 2 / 3,
    "phase": "",  # "" = the campaign's first phase
    "preprocess": "thesis",  # detrend, high-pass, remove the known delay (2-2-9); or "none"
    "highpass": 3.0,
    "delay": 2,
}
#: Controller design settings (``cvip-sim closed-loop``'s recipes, thesis chapter 3).
DESIGN_DEFAULTS: dict[str, Any] = {
    # "true": the simulator's own linearisation; "identified": the point's identified
    # roving model made a design plant by the rigid-body relation (Eq. 2-102).
    "model": "true",
    "rho": 1.0,  # rho_pa of the cautious design's feedback-uncertainty path (Eq. 3-19)
    "variants": [0.8, 1.2],  # payload-mass scales of the cautious design's uncertainty
    "reduction_rtol": 1e-2,  # balanced-truncation bound of the Wiener designs
    "noise_seed": 0,  # seed of the cold-plate recording the noise model is identified from
}
#: Closed-loop evaluation settings.
CLOSED_LOOP_DEFAULTS: dict[str, Any] = {
    # "linear": exact weighted variances of the loop on the evaluation plant's
    # linearisation (Gramians, no simulation); "mujoco": simulated runs, open and closed.
    "evaluation": "linear",
    # Payload (top plate and dummy masses) of the evaluation plant relative to the design
    # plant's: the controllers are designed for the nominal payload and run on this one.
    "payload_scale": 1.0,
    "duration": 10.0,  # mujoco: seconds per run
    "transient": 0.5,  # mujoco: seconds dropped from the figures
}
STAGE_DEFAULTS: dict[str, dict[str, Any]] = {
    "identify": IDENTIFY_DEFAULTS,
    "design": DESIGN_DEFAULTS,
    "closed_loop": CLOSED_LOOP_DEFAULTS,
}


def _is_str(v: object) -> bool:
    return isinstance(v, str)


def _is_bool(v: object) -> bool:
    return isinstance(v, bool)


def _positive(v: object) -> bool:
    return _is_real(v) and v > 0


STAGE_TYPES: dict[str, dict[str, tuple]] = {
    "identify": {
        "order": (lambda v: _is_int(v) or v == "auto", "an integer or 'auto'"),
        "s": (_is_int, "an integer"),
        "merge": (_is_str, "a string"),
        "bd": (_is_str, "a string"),
        "weights": (_is_str, "a string ('rms' or 'none')"),
        "stabilize": (_is_bool, "true or false"),
        "base": (_is_int, "an integer"),
        "train_fraction": (_is_real, "a number"),
        "phase": (_is_str, "a string"),
        "preprocess": (lambda v: v in ("thesis", "none"), "'thesis' or 'none'"),
        "highpass": (_is_real, "a number (Hz)"),
        "delay": (_is_int, "an integer (samples)"),
    },
    "design": {
        "model": (lambda v: v in ("true", "identified"), "'true' or 'identified'"),
        "rho": (_positive, "a number > 0"),
        "variants": (
            lambda v: isinstance(v, (list, tuple)) and len(v) > 0 and all(_positive(x) for x in v),
            "a non-empty list of payload scales > 0",
        ),
        "reduction_rtol": (_positive, "a number > 0"),
        "noise_seed": (lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    },
    "closed_loop": {
        "evaluation": (lambda v: v in ("linear", "mujoco"), "'linear' or 'mujoco'"),
        "payload_scale": (_positive, "a number > 0"),
        "duration": (_positive, "a number > 0 (s)"),
        "transient": (lambda v: _is_real(v) and v >= 0, "a number >= 0 (s)"),
    },
}

_SINGLE = "identify"  # the single-experiment figures come from the identify stage
#: The figures a point can keep, by the stage that produces them.
METRICS: dict[str, str] = {
    "clipped": "campaign",  # samples clipped by converter ranges, all experiments
    "vaf_min": "identify",  # validation VAF (%) over every output and position
    "vaf_median": "identify",
    "vaf_roving_min": "identify",  # the roving triad's outputs only (thesis Tables 2-2, 2-4)
    "vaf_roving_median": "identify",
    "vaf_reference_median": "identify",  # the reference pool's outputs only
    "fit_median": "identify",  # normalised RMS fit (%)
    "order": "identify",
    "spectral_radius": "identify",  # largest |eigenvalue| of the identified A
    # Ordinary PO-MOESP of each experiment alone, all its outputs (thesis Table 2-3,
    # Step 3), scored on the same validation data: what the merge is measured against.
    "vaf_single_roving_min": _SINGLE,
    "vaf_single_roving_median": _SINGLE,
    "vaf_single_reference_median": _SINGLE,
    **{f"reduction_db_{k}": "closed_loop" for k in CONTROLLER_KINDS},
    **{f"stable_{k}": "closed_loop" for k in CONTROLLER_KINDS},  # 1.0 stable, 0.0 not
    **{f"spectral_radius_{k}": "closed_loop" for k in CONTROLLER_KINDS},  # of the loop
    **{f"command_rms_{k}": "closed_loop" for k in CONTROLLER_KINDS},  # largest piezo, V
}


def controllers_of(metrics: Sequence[str]) -> tuple[str, ...]:
    """The controller kinds the closed-loop metrics ``metrics`` need, in recipe order."""
    return tuple(k for k in CONTROLLER_KINDS if any(m.endswith(f"_{k}") for m in metrics))


def check_pipeline(pipeline: Sequence[str], design_model: str) -> None:
    """Refuse a pipeline whose stages are out of order or miss what they need.

    Raises
    ------
    ValueError
        Naming the stage and the stage it needs.
    """
    if not pipeline:
        raise ValueError(f"pipeline must name at least one stage of {list(PIPELINE)}")
    for st in pipeline:
        if st not in PIPELINE:
            raise ValueError(f"unknown pipeline stage {st!r}; stages: {list(PIPELINE)}")
    order = [PIPELINE.index(st) for st in pipeline]
    if order != sorted(set(order)):
        raise ValueError(
            f"pipeline stages must appear once, in the order {list(PIPELINE)}, "
            f"got {list(pipeline)}"
        )
    needs = {"identify": "campaign", "closed_loop": "design"}
    if design_model == "identified":
        needs["design"] = "identify"
    for st, need in needs.items():
        if st in pipeline and need not in pipeline:
            extra = " (design.model = 'identified')" if st == "design" else ""
            raise ValueError(f"pipeline stage {st!r}{extra} needs the {need!r} stage before it")
