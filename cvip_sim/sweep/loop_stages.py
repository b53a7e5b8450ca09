"""The design and closed-loop stages of a sweep point (issue 20; thesis chapter 3).

``design`` synthesises the controllers the point's metrics name (IFF, the nominal Wiener
filter, the cautious Wiener filter; :func:`cvip_sim.control.design.design_controller`,
the recipes of ``cvip-sim closed-loop``) on the design plant: the simulator's true
linearisation (``design.model = "true"``) or the point's identified roving model made a
design plant by the rigid-body relation (``"identified"``,
:func:`cvip_sim.control.identified.identified_plant`, thesis Eq. 2-102). The disturbance
model of the Wiener designs is the cold-plate vibration replayed by the shaker: the
noise-generating model ``G_n`` identified from a recording of the reference process
(thesis 2-1), and the shaker feedforward ``C_vc`` (Eq. 3-2) on the simulator's own
linearisation (the shaker is the rig, not the controller). The cautious design's
uncertainty is the payload-mass variants ``design.variants`` of the simulator.

``closed_loop`` runs every design on the evaluation plant: the design plant's parameters
with the payload scaled by ``closed_loop.payload_scale`` (designed for the nominal
payload, evaluated on the perturbed one), driven by that plant's own shaker replay of the
cold plate. ``closed_loop.evaluation = "linear"`` (the default) evaluates the loop on the
evaluation plant's linearisation exactly: the weighted POI reduction
``10 log10(E|J a_poi|^2_open / E|J a_poi|^2_closed)`` (thesis 3-2, the figure
:func:`cvip_sim.control.evaluation.evaluate` estimates from runs) from the stationary
Gramians of the loops with ``C_vc`` and the piezo-sensor noise as inputs, and stability
from the loop's poles. That answers the robustness question without a simulation and
without estimation noise, in a fraction of a second per controller. ``"mujoco"`` runs
the loops in the simulator for ``closed_loop.duration`` seconds instead
(:func:`cvip_sim.control.closed_loop.run_closed_loop`,
:func:`~cvip_sim.control.evaluation.evaluate`).

Designs on the true linearisation depend only on the physical parameters and the design
settings, not on the point, so they are memoised per process
(:func:`functools.lru_cache` of pure functions of hashable, frozen arguments): a payload
sweep designs each filter once per worker, and a point's row is the same whether its
design was computed now or reused.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import control
import numpy as np

__all__ = ["Designs", "closed_loop", "design", "loop_figures"]

_CACHE = 8  # parameter sets memoised per process (a sweep has a few)


@dataclass(frozen=True)
class Designs:
    """The controllers of a point and what the closed-loop stage needs with them."""

    controllers: dict[str, control.StateSpace]
    params: Any  # PlatformParams of the design (and, unscaled, the evaluation) plant
    table: str
    noise_seed: int


@functools.lru_cache(maxsize=2)
def _coldplate(noise_seed: int, rate: float) -> control.StateSpace:
    from cvip_sim.control.disturbances import identify_coldplate_model, noise_model_statespace

    return noise_model_statespace(
        identify_coldplate_model(seed=noise_seed, sample_rate=rate), rate
    )


@functools.lru_cache(maxsize=_CACHE)
def _rig(params, table: str, noise_seed: int):
    """``(linearisation, C_vc, piezo-sensor noise model)`` of the plant ``params``."""
    from cvip_sim.control.design import linear_outputs, sensor_noise_model
    from cvip_sim.control.disturbances import COLD_PLATE_OUTPUTS
    from cvip_sim.control.feedforward import shaker_feedforward
    from cvip_sim.control.ports import VOICE_COIL_NAMES
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant

    plant = Plant(params, table=table)
    lin = linearize(plant, outputs=linear_outputs())
    g_n = _coldplate(noise_seed, float(plant.control_rate))
    c_vc = shaker_feedforward(lin, g_n, u=list(VOICE_COIL_NAMES), y=list(COLD_PLATE_OUTPUTS))
    return lin, c_vc, sensor_noise_model(plant)


def _design_one(kind: str, plant, params, table: str, settings: dict[str, Any]):
    from cvip_sim.control.design import design_controller, linear_outputs, payload_variant
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant

    _, c_vc, noise = _rig(params, table, int(settings["noise_seed"]))
    variants = []
    if kind == "cautious":
        variants = [
            linearize(
                Plant(payload_variant(params, float(s)), table=table), outputs=linear_outputs()
            )
            for s in settings["variants"]
        ]
    return design_controller(
        kind,
        plant,
        c_vc,
        variants=variants,
        rho=float(settings["rho"]),
        noise_model=noise,
        reduction_rtol=float(settings["reduction_rtol"]),
    )


@functools.lru_cache(maxsize=_CACHE)
def _true_design(kind: str, params, table: str, frozen_settings: tuple):
    settings = dict(frozen_settings)
    lin = _rig(params, table, int(settings["noise_seed"]))[0]
    return _design_one(kind, lin, params, table, settings)


def _identified_design_plant(model, params, id_settings: dict[str, Any]) -> control.StateSpace:
    """The identified model as a design plant, a removed delay put back (as
    :func:`cvip_sim.control.design.load_design_plant` does for a model file)."""
    from cvip_sim.control.feedforward import delay_line
    from cvip_sim.control.identified import identified_plant, platform_points
    from cvip_sim.control.statespace import matrices, series
    from cvip_sim.experiments.campaign import platform_frames

    pts = platform_points(params)
    plant = identified_plant(
        model, platform_frames(params), cold_plate=pts["cold_plate"], poi=pts["poi"]
    )
    delay = int(id_settings["delay"]) if id_settings["preprocess"] == "thesis" else 0
    if delay == 0:
        return plant
    ins = list(plant.input_labels)
    A, B, C, D = matrices(series(plant, delay_line(len(ins), delay, float(plant.dt), ins)))
    return control.ss(A, B, C, D, plant.dt, inputs=ins, outputs=list(plant.output_labels))


def design(spec, point, model, id_settings: dict[str, Any]) -> Designs:
    """The design stage: the controllers the spec's metrics name, for ``point``.

    Parameters
    ----------
    spec : SweepSpec
    point : Point
    model : ident.RovingModel or None
        The point's identified model (``design.model = "identified"``).
    id_settings : dict
        The point's identification settings (the delay its data had removed).

    Returns
    -------
    Designs
    """
    from cvip_sim.sim.params import PlatformParams
    from cvip_sim.sweep.stages import controllers_of

    settings = spec.settings(point, "design")
    params = spec.platform_params(point) or PlatformParams()
    table = spec.campaign_spec(point).table
    kinds = controllers_of(spec.metrics) or ("iff",)
    if settings["model"] == "true":
        frozen = tuple(
            sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in settings.items())
        )
        ks = {k: _true_design(k, params, table, frozen) for k in kinds}
    else:
        if model is None:
            raise ValueError("design.model = 'identified' needs the identify stage's model")
        plant = _identified_design_plant(model, params, id_settings)
        ks = {k: _design_one(k, plant, params, table, settings) for k in kinds}
    return Designs(ks, params, table, int(settings["noise_seed"]))


def _gramian_rms(sys: control.StateSpace) -> np.ndarray:
    """Stationary RMS of every output of the stable ``sys`` driven by unit white noise."""
    from cvip_sim.control.statespace import matrices, stein

    A, B, C, D = matrices(sys)
    if A.size == 0:
        return np.sqrt(np.sum(D * D, axis=1))
    gram = stein(A, A.T, B @ B.T)
    return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", C, gram, C) + np.sum(D * D, axis=1), 0))


def loop_figures(lin, k, c_vc, noise, weighting) -> dict[str, float]:
    """Exact figures of the loop ``u_pa = K y_ps`` on the linear model ``lin``.

    Parameters
    ----------
    lin : control.StateSpace
        Linear model, inputs ``vc_1..3, pz_1..3``, outputs including ``piezo_1..3`` and
        ``poi_a_x, poi_a_y, poi_a_z``.
    k : control.StateSpace
        Controller from the piezo sensors to the piezo stacks.
    c_vc : control.StateSpace
        The disturbance: unit white noise to the voice coils (``C_vc``, Eq. 3-2).
    noise : control.StateSpace
        Piezo-sensor noise from unit white noise
        (:func:`cvip_sim.control.design.sensor_noise_model`).
    weighting : control.StateSpace
        ``J`` on the three POI accelerations.

    Returns
    -------
    dict
        ``stable`` (1.0 or 0.0), ``spectral_radius`` of the loop, and when stable
        ``reduction_db = 10 log10(sum E e_open^2 / sum E e_closed^2)`` for ``e = J a_poi``
        (thesis 3-2) and ``command_rms``, the largest piezo-command RMS (V); ``nan``
        when unstable.

    Notes
    -----
    Second moments of a stable discrete system ``(A, B, C, D)`` driven by unit white noise
    are ``C P C^T + D D^T`` with ``P = A P A^T + B B^T`` (the Stein equation,
    :func:`cvip_sim.control.statespace.stein`): the limit of the run's estimate as its
    length grows, without the Welch and transient choices of a finite run.
    """
    from cvip_sim.control.design import OBJECTIVE
    from cvip_sim.control.interconnect import close_loop, closed_loop_poles
    from cvip_sim.control.statespace import block_diag, gain, hstack, select, series

    z = [f"poi_{c}" for c in OBJECTIVE]
    d_in = list(c_vc.output_labels)
    rho = float(np.max(np.abs(closed_loop_poles(lin, k)), initial=0.0))
    out = {"stable": float(rho < 1.0), "spectral_radius": rho}
    if not rho < 1.0:
        return {**out, "reduction_db": float("nan"), "command_rms": float("nan")}
    dt = float(lin.dt)
    e_open = _gramian_rms(series(weighting, select(lin, inputs=d_in, outputs=z), c_vc))
    outs = list(lin.output_labels)
    pick = np.array([[1.0 if o == y else 0.0 for y in noise.output_labels] for o in outs])
    n_in = [f"noise:{nm}" for nm in noise.input_labels]
    aug = hstack(
        lin, series(gain(pick, dt, outputs=outs), noise), inputs=[*lin.input_labels, *n_in]
    )
    cmds = [f"{nm}:cmd" for nm in k.output_labels]
    loop = select(close_loop(aug, k), inputs=[*d_in, *n_in], outputs=[*z, *cmds])
    driven = series(
        block_diag(weighting, gain(np.eye(len(cmds)), dt)),
        loop,
        block_diag(c_vc, gain(np.eye(len(n_in)), dt)),
    )
    rms = _gramian_rms(driven)
    e_closed, cmd = rms[: len(z)], rms[len(z) :]
    return {
        **out,
        "reduction_db": float(10 * np.log10(np.sum(e_open**2) / np.sum(e_closed**2))),
        "command_rms": float(np.max(cmd)),
    }


def _mujoco_figures(plant, lin, k, c_vc, weighting, seed: int, settings) -> dict[str, float]:
    from cvip_sim.control import closed_loop as cl
    from cvip_sim.control.design import OBJECTIVE
    from cvip_sim.control.evaluation import evaluate

    dist = cl.feedforward_disturbance(
        c_vc, float(settings["duration"]), sample_rate=plant.control_rate, seed=seed
    )
    closed = cl.run_closed_loop(plant, k, dist, seed=seed + 1, stop_on_divergence=True)
    if closed.divergence is not None:
        from cvip_sim.control.interconnect import closed_loop_poles

        rho = float(np.max(np.abs(closed_loop_poles(lin, k)), initial=0.0))
        nan = float("nan")
        return {"stable": 0.0, "spectral_radius": rho, "reduction_db": nan, "command_rms": nan}
    open_ = cl.run_open_loop(plant, dist, seed=seed + 1)
    rep = evaluate(
        closed,
        open_,
        weighting=weighting,
        linear_plant=lin,
        objective=OBJECTIVE,
        transient=float(settings["transient"]),
        exact_step_hz=0.1,  # only the verdicts are kept; the fine grid is not
    )
    return {
        "stable": float(rep.stability.stable),
        "spectral_radius": float(rep.stability.spectral_radius),
        "reduction_db": float(rep.weighted_reduction_db),
        "command_rms": float(np.max(rep.actuator.rms)),
    }


def closed_loop(spec, point, designs: Designs) -> dict[str, float]:
    """The closed-loop stage: every design on the evaluation plant (module docstring).

    Returns
    -------
    dict
        ``reduction_db_<kind>``, ``stable_<kind>``, ``spectral_radius_<kind>`` and
        ``command_rms_<kind>`` for every designed controller.
    """
    from cvip_sim.control.design import OBJECTIVE, payload_variant
    from cvip_sim.control.weighting import band_weighting

    settings = spec.settings(point, "closed_loop")
    scale = float(settings["payload_scale"])
    params = designs.params if scale == 1.0 else payload_variant(designs.params, scale)
    lin, c_vc, noise = _rig(params, designs.table, designs.noise_seed)
    j = band_weighting([f"poi_{c}" for c in OBJECTIVE], float(lin.dt))
    plant = None
    if settings["evaluation"] == "mujoco":
        from cvip_sim.sim.plant import Plant

        plant = Plant(params, table=designs.table)
    out: dict[str, float] = {}
    for kind, k in designs.controllers.items():
        if plant is None:
            fig = loop_figures(lin, k, c_vc, noise, j)
        else:
            fig = _mujoco_figures(plant, lin, k, c_vc, j, point.seed, settings)
        out.update({f"{name}_{kind}": value for name, value in fig.items()})
    return out
