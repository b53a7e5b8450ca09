"""The controller recipes of ``cvip-sim closed-loop`` and the demo: IFF, Wiener, cautious Wiener.

The command itself is :mod:`cvip_sim.cli.closed_loop`; these functions are its recipes,
also used by the demo, the envs and the acceptance tests.

Recipes
-------
- The linear model is :func:`cvip_sim.sim.linearize.linearize` of the same plant (the true
  linearisation, signal chain included).
- ``--disturbance coldplate``: the noise-generating model ``G_n`` at the control rate is
  identified (thesis 2-1, :func:`ident.noise_model.identify_noise_model`) from a 10 s
  recording of the reference cold-plate process (:func:`cvip_sim.experiments.coldplate.record`),
  then the shaker feedforward ``C_vc`` (Eq. 3-2,
  :func:`cvip_sim.control.feedforward.shaker_feedforward`) is designed on the linear
  model; the voice coils get ``C_vc s``. ``--disturbance noise``: Gaussian voice-coil noise
  (white, or band-limited by ``--noise-band``), whose shaping filter stands in for ``C_vc``
  in the Wiener designs.
- ``iff``: :func:`cvip_sim.control.iff.tune_leaky_iff` (the gain that maximises the smaller
  damping of the piston and tilt modes).
- ``wiener``: :func:`cvip_sim.control.feedback.nominal_wiener` (Eqs. 3-3 .. 3-9) for
  ``e = J a_poi`` with ``J`` the band weighting of :mod:`cvip_sim.control.weighting`, the
  plant's own piezo-sensor noise (:func:`sensor_noise_model`: charge-amplifier noise and
  ADC quantisation through the anti-alias filter) as the measurement noise of ``H_ys``,
  and the generalised plant and the Youla parameter reduced by balanced truncation
  (:data:`DESIGN_RTOL`, :mod:`cvip_sim.control.reduction`).
- ``cautious``: :func:`cvip_sim.control.feedback.cautious_wiener` with the uncertainty of
  payload mass -20 % and +20 % (:func:`cvip_sim.control.feedback.uncertainty_from_models`).
- ``--design-model FILE``: ``iff`` and ``wiener`` are designed on a model identified by
  ``cvip-sim identify --out FILE`` instead (a campaign with phase ``all`` and three
  non-collinear triads on each grid), made a design plant by the rigid-body relation
  (:func:`cvip_sim.control.identified.identified_plant`, thesis Eq. 2-102) in the
  simulator's mount geometry. ``C_vc``, the runs and the linear-model verdicts stay on the
  simulator's own linearisation: the shaker is the test rig, not the controller.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import control
import numpy as np

from cvip_sim.control.ports import ACTUATOR_NAMES, SENSOR_NAMES

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_LABELS",
    "DESIGN_RTOL",
    "OBJECTIVE",
    "design_controller",
    "linear_outputs",
    "load_design_plant",
    "payload_variant",
    "sensor_noise_model",
]

#: Relative error bound of the model reductions in the Wiener designs (``design_controller``).
#: Default plant, cold-plate disturbance, exact weighted-variance reduction with the sensor
#: noise, measured with the effort weight 1e-3: full model 793 states, 7.93 dB, 198 s
#: (machine under load); 1e-3: 84 states, 8.01 dB, 77 s; 1e-2: 66 states, 7.97 dB, 28 s
#: (the regularised design cost is what each minimises, so the reduced designs may come
#: out marginally better); 3e-2: 53, 7.43.
DESIGN_RTOL = 1e-2
#: Starting control-effort weight of the Wiener designs (relative, see feedback.py). It
#: buys robustness to model error: a PO-MOESP model from 12 s records misses the piezo
#: path P_ps,pa by a floor of about 4e-5 V/V (13 % of it at 8 Hz, 0.3 % of its peak), and
#: at 1e-3 the filter's gain there (|W| 6.6e4 at 8 Hz) made the loop of a design on that
#: model unstable on the plant in three of seven campaigns (|z| up to 1.006). At 1e-2
#: all seven kept 99-100 % of the true-model reduction, which costs 0.55 dB on the true
#: model (cold plate, exact: 9.31 -> 8.76 dB); 3e-3 was the smallest that kept all seven
#: stable (94-100 %).
EFFORT_WEIGHT = 1e-2
#: Designs the effort search may take (``design_controller``).
EFFORT_STEPS = 5
#: Command standard deviations kept inside the clipping bound. An IMC controller is often
#: unstable itself (poles up to |z| = 7 here), so a single clipped sample can wind it up:
#: at 4 sigma (6e-5 of the samples of a Gaussian command) 0.05 A of white coil noise still
#: clipped 366 of 3000 samples and diverged, in MuJoCo and on the linear model alike.
PEAK_FACTOR = 6.0
#: POI components weighted by ``J`` (the linear accelerations, m/s^2).
OBJECTIVE: tuple[str, ...] = ("a_x", "a_y", "a_z")
#: The recipes ``design_controller`` knows.
CONTROLLERS = ("iff", "wiener", "cautious")
#: The recipes the demo runs, with the labels it prints (the cautious design needs
#: payload-mass variants of the plant, which the demo does not linearise).
CONTROLLER_LABELS: dict[str, str] = {"iff": "IFF", "wiener": "Wiener"}


def linear_outputs() -> list[str]:
    """Outputs of the linear model the recipes need: piezo sensors, 6-DOF truth at both ends."""
    from cvip_sim.sim.plant import TRUTH_COMPONENTS

    return [
        *SENSOR_NAMES,
        *(f"cold_plate_{c}" for c in TRUTH_COMPONENTS),
        *(f"poi_{c}" for c in TRUTH_COMPONENTS),
    ]


def sensor_noise_model(plant=None, names: Sequence[str] = SENSOR_NAMES) -> control.StateSpace:
    """The noise the plant's acquisition adds to the readings ``names``, at the control rate.

    Parameters
    ----------
    plant : cvip_sim.sim.plant.Plant, optional
        Its signal-chain configuration and channel specs (noise density, ADC step);
        default those of ``Plant()`` (default parameters and chain), without building it.
    names : sequence of str
        Reference channels (default the piezo sensors ``piezo_1..3``).

    Returns
    -------
    control.StateSpace
        From ``R`` unit white inputs per channel (``<name>:n0 .. :n{R-1}``, the noise of
        the ``R = converter_rate / control_rate`` converter samples of one control period)
        to outputs ``names`` in the readings' units; second moments exact for white noise.

    Raises
    ------
    KeyError
        A name that is not one of the plant's reference channels.

    Notes
    -----
    :class:`cvip_sim.sim.chain_stages.AcquisitionStage` adds ``sigma e[n]`` at the converter
    rate after the charge amplifier (and analogue filter), with ``sigma^2 = rho^2 f_c / 2``
    for the one-sided density ``rho`` (if ``chain.noise``), then rounds to the ADC step
    ``q``, which adds ``q^2 / 12`` of white noise (if ``chain.quantisation``; the
    quantisation noise is white and independent of the signal because the Gaussian noise
    before it exceeds ``q``: 7.1e-4 V against 3.1e-4 V by default). The sum goes through
    the digital anti-alias filter ``F = (a, b, c, d)`` and is decimated, ``y_k =
    f[kR]``. Lifting the filter over one control period gives the exact 1 kHz model
    with the period's ``R`` noise samples as inputs,

    .. math::

        x_{k+1} = a^R x_k + [a^{R-1} b, \\dots, a b, b]\\, \\sigma e_k, \\qquad
        y_k = c\\, x_k + [d, 0, \\dots, 0]\\, \\sigma e_k .

    With the default Butterworth chain this gives 2.3e-4 V RMS per piezo reading and a
    lag-one correlation of -0.006; with the FIR chain 2.9e-4 V and -0.08 (a plant at rest
    measures 2.87-2.92e-4 V and -0.07..-0.09).
    """
    from cvip_sim.control.statespace import make_ss, series
    from cvip_sim.sim.chain_filters import fir_state_space, sos_state_space
    from cvip_sim.sim.signal_chain import stage_filter

    if plant is None:
        from cvip_sim.sim.params import PlatformParams
        from cvip_sim.sim.plant import sensor_channels
        from cvip_sim.sim.signal_chain import SignalChainConfig

        chain = SignalChainConfig()
        channels = sensor_channels(PlatformParams(), chain, (1,))
    else:
        chain, channels = plant.chain, plant.channels
    specs = {c.name: c for c in channels}
    names = list(names)
    for nm in names:
        if nm not in specs:
            raise KeyError(f"sensor_noise_model: unknown channel {nm!r}; channels: {list(specs)}")
    stage = stage_filter(chain, "anti_alias")
    fs = 1.0 / chain.converter_rate
    fir = make_ss(*fir_state_space(stage.fir, 1), fs)
    iir = make_ss(*sos_state_space(stage.digital_sos, 1), fs)
    filt = series(iir, fir)
    a, b, c, d = (np.asarray(m, dtype=float).copy() for m in (filt.A, filt.B, filt.C, filt.D))
    a, b, c = a.reshape(filt.nstates, -1), b.reshape(filt.nstates, 1), c.reshape(1, -1)
    r = chain.decimation
    n = a.shape[0]
    cols, power = [], np.eye(n)
    for _ in range(r):
        cols.append(power @ b)
        power = a @ power
    a_l = power
    b_l = np.hstack(cols[::-1]) if n else np.zeros((0, r))
    d_l = np.hstack([d, np.zeros((1, r - 1))])
    sigma = []
    for nm in names:
        var = 0.0
        if chain.noise:
            var += specs[nm].noise_density ** 2 * chain.converter_rate / 2
        if chain.quantisation:
            var += specs[nm].lsb ** 2 / 12
        sigma.append(np.sqrt(var))
    k = len(names)
    eye = np.eye(k)
    return make_ss(
        np.kron(eye, a_l),
        np.kron(np.diag(sigma), b_l),
        np.kron(eye, c),
        np.kron(np.diag(sigma), d_l),
        1.0 / chain.control_rate,
        inputs=[f"{nm}:n{i}" for nm in names for i in range(r)],
        outputs=names,
    )


def payload_variant(params, scale: float):
    """``params`` with the payload (top plate and both dummy masses) ``scale`` times as heavy."""
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"payload scale must be > 0, got {scale!r}")
    pl = params.payload
    return replace(
        params, payload=replace(pl, top_mass=pl.top_mass * scale, dummy_mass=pl.dummy_mass * scale)
    )


def design_controller(
    kind: str,
    linear_plant: control.StateSpace,
    disturbance_model: control.StateSpace | None = None,
    *,
    weighting: control.StateSpace | None = None,
    variants: Sequence[control.StateSpace] = (),
    rho: float = 1.0,
    noise_model: control.StateSpace | None = None,
    reduction_rtol: float | None = DESIGN_RTOL,
    command_limit: float | None = None,
    memo: dict | None = None,
) -> control.StateSpace:
    """Synthesise ``iff``, ``wiener`` or ``cautious`` on a linear model (module docstring).

    Parameters
    ----------
    kind : {"iff", "wiener", "cautious"}
    linear_plant : control.StateSpace
        With inputs ``vc_1..3, pz_1..3`` and outputs :func:`linear_outputs`.
    disturbance_model : control.StateSpace
        ``C_vc`` (white noise to voice coils); needed by the Wiener designs.
    weighting : control.StateSpace
        ``J`` on the :data:`OBJECTIVE` POI outputs; default the band weighting.
    variants : sequence of control.StateSpace
        Alternative linear models (``cautious``: e.g. payload mass -20 %, +20 %).
    rho : float
        ``rho_pa`` of the artificial feedback-uncertainty path (Eq. 3-19), ``cautious`` only.
        Measured before issue 17's physics with the variants payload x0.8 and x1.2: with
        the default sensor noise ``rho = 1`` kept the loop stable on payload x0.8 .. x1.2
        (so did the nominal filter); with ideal sensors ``rho = 1`` left x0.8, x1.1 and
        x1.2 unstable, ``rho = 10`` x1.2 (``|z| = 1.0003``), and ``rho = 100`` was stable
        on all five (the nominal filter only on x1.0). On the current plant ``rho = 1``
        alone leaves the shaker-noise loop unstable at x0.8 (``|z|`` up to 1.459 over
        payload, table and roving mass) and a larger ``rho`` does not help: the
        envs' cautious baseline (:func:`envs.baselines.cautious_wiener`) lowers
        ``command_limit`` instead (8 V halved down to 1/16 V) until the whole range is stable.
    noise_model : control.StateSpace, optional
        The piezo-sensor noise of the plant the controller will run on
        (:func:`sensor_noise_model`); default that of the default plant and chain (noise
        and ADC quantisation on). Pass ``sensor_noise_model(plant)`` for any other plant
        (it is zero for ideal sensors).
    reduction_rtol : float or None
        Relative error bound of the balanced truncations of the design plant and of the
        Youla parameter (:func:`cvip_sim.control.feedback.cautious_wiener`); ``None``
        designs on the full model (several hundred controller states).
    command_limit : float, optional
        Piezo command (V) the design keeps ``PEAK_FACTOR`` standard deviations of each
        command below; default the runner's clipping bound of the default stacks
        (80 % of 50 V).
    memo : dict, optional
        Kept by the caller between calls that differ in ``command_limit`` only (the same
        objects for every other argument; another argument raises ``ValueError``): the
        uncertainty factors, the generalised plants and the effort steps' designs, loop
        checks and command RMS already computed are taken from it. The results are those
        of calls without it; a budget search (:func:`envs.baselines.cautious_wiener`)
        then repeats no step. Within one call the generalised plant of each reduction
        bound is computed once whether or not a memo is given.

    Notes
    -----
    The control-effort weight starts at :data:`EFFORT_WEIGHT` (a regulariser); when the
    command RMS of the loop on ``linear_plant`` (disturbance ``C_vc s`` and the sensor
    noise, exact from the Gramian) times :data:`PEAK_FACTOR` exceeds ``command_limit``,
    the weight is raised by that ratio (at least threefold) and the design repeated, up to
    :data:`EFFORT_STEPS` designs (the last one is returned): an IMC controller whose
    commands are clipped winds up and diverges. The cold-plate disturbance needs no step
    (0.30 V RMS predicted; 0.50 V at the old starting weight 1e-3, 0.40-0.60 V measured
    in MuJoCo).

    A reduced design is checked on ``linear_plant`` itself: the IMC controller of a
    reduced model is only guaranteed to stabilise that model, and a controller with a large
    low-frequency gain (a band-limited voice-coil disturbance) can lose the margin to the
    truncation error. If the loop with ``linear_plant`` has a pole on or outside the unit
    circle, the design is repeated with ``reduction_rtol / 10``, ``/ 100`` and finally on
    the full model, whose IMC loop is stable by construction. Measured: the cold-plate
    disturbance and 5-60 Hz coil noise of 0.05 A both need only the first bound (67 and 65
    states; at the old starting weight 1e-3 the coil noise needed the third, 98 states).

    On an identified model (:func:`cvip_sim.control.identified.identified_plant`) the same
    recipe applies; the starting weight :data:`EFFORT_WEIGHT` is what makes the loop
    tolerate its error (issue #6: 99 % of the true-model reduction in MuJoCo).

    Raises
    ------
    ValueError
        Unknown ``kind`` or a missing argument it needs.
    """
    if kind not in CONTROLLERS:
        raise ValueError(f"controller kind must be one of {CONTROLLERS}, got {kind!r}")
    if kind == "iff":
        from cvip_sim.control.iff import tune_leaky_iff

        return tune_leaky_iff(linear_plant).controller
    if disturbance_model is None:
        raise ValueError(f"the {kind} design needs the disturbance model C_vc")
    from cvip_sim.control.feedback import (
        FeedbackOptions,
        cautious_wiener,
        nominal_wiener,
        uncertainty_from_models,
    )
    from cvip_sim.control.interconnect import closed_loop_poles
    from cvip_sim.control.problem import cvip_problem
    from cvip_sim.control.weighting import band_weighting

    z = [f"poi_{c}" for c in OBJECTIVE]
    dt = float(linear_plant.dt)
    j = band_weighting(z, dt) if weighting is None else weighting
    noise = sensor_noise_model() if noise_model is None else noise_model
    ports = {"u": list(ACTUATOR_NAMES), "y": list(SENSOR_NAMES), "z": z, "weighting": j}
    if kind == "cautious" and not variants:
        raise ValueError("the cautious design needs at least one variant model")
    if command_limit is None:
        from cvip_sim.sim.params import PlatformParams

        command_limit = min(np.abs(PlatformParams().stacks.voltage_range)) * 0.8
    if not (np.isfinite(command_limit) and command_limit > 0):
        raise ValueError(f"command_limit must be finite and > 0, got {command_limit!r}")
    held = (kind, rho, reduction_rtol, linear_plant, disturbance_model, weighting, noise_model)
    held += tuple(variants)
    if memo is not None:
        first = memo.setdefault("arguments", held)
        same = len(first) == len(held) and first[:3] == held[:3]
        if not (same and all(a is b for a, b in zip(first[3:], held[3:], strict=True))):
            raise ValueError(
                "memo was filled by a design_controller call with other arguments "
                "(only command_limit may differ)"
            )
    unc = {} if memo is None else memo.setdefault("uncertainty", {})
    steps = {} if memo is None else memo.setdefault("steps", {})
    rms = {} if memo is None else memo.setdefault("rms", {})
    # The generalised plant per reduction bound: the effort weight does not enter it.
    problems = {} if memo is None else memo.setdefault("problems", {})

    def problem(rtol):
        if rtol not in problems:
            problems[rtol] = cvip_problem(
                linear_plant, disturbance_model, **ports, reduction_rtol=rtol
            )
        return problems[rtol]

    def step(rtol, effort):
        # The design of (rtol, effort) and whether its loop on linear_plant is stable.
        if (rtol, effort) not in steps:
            k = design(rtol, effort)
            poles = closed_loop_poles(linear_plant, k)
            steps[rtol, effort] = (k, bool(np.max(np.abs(poles), initial=0.0) < 1.0))
        return steps[rtol, effort]

    def design(rtol, effort):
        opts = FeedbackOptions(effort_weight=effort, noise_model=noise, reduction_rtol=rtol)
        prob = problem(rtol)
        if kind == "wiener":
            return nominal_wiener(
                linear_plant, disturbance_model, **ports, options=opts, problem=prob
            )
        if rtol not in unc:
            unc[rtol] = uncertainty_from_models(
                linear_plant,
                list(variants),
                disturbance_model,
                reduction_rtol=rtol,
                nominal_problem=prob,
                **ports,
            )
        return cautious_wiener(
            linear_plant,
            disturbance_model,
            uncertainty=unc[rtol],
            rho_pa=rho,
            **ports,
            options=opts,
            problem=prob,
        )

    effort = EFFORT_WEIGHT
    for _ in range(EFFORT_STEPS):
        for rtol in _tightening(reduction_rtol):
            k, stable = step(rtol, effort)
            if stable:
                break
        if (rtol, effort) not in rms:
            rms[rtol, effort] = _command_rms(linear_plant, k, disturbance_model, noise)
        ratio = PEAK_FACTOR * rms[rtol, effort] / command_limit
        if ratio <= 1.0:
            break
        # No usable estimate (_command_rms: inf): a tenfold step.
        effort *= max(ratio, 3.0) if math.isfinite(ratio) else 10.0
    return control.ss(
        k.A,
        k.B,
        k.C,
        k.D,
        dt,
        inputs=list(k.input_labels),
        outputs=list(k.output_labels),
        name=kind,
    )


def load_design_plant(path: str | Path, params=None) -> control.StateSpace:
    """The design plant of a roving model file (``cvip-sim identify --out``).

    :func:`ident.load_roving_file`, then
    :func:`cvip_sim.control.identified.identified_plant` with the mount geometry and the
    target points of ``params`` (default :class:`cvip_sim.sim.params.PlatformParams`). The
    preprocessing recorded with the model is undone where it changed the input-output
    relation: a removed delay of ``d`` samples (the thesis' two) is put back as ``z^-d``
    on every input, or the design would expect the plant two samples early. Detrending
    and a high-pass applied to inputs and outputs alike leave the relation as it is.

    Measured on an ideal 12 s campaign (mounts 2, 4, 8, 9, 11), Wiener against the cold
    plate, 8 s in MuJoCo: true model 10.39 dB; thesis preprocessing with ``--delay 0``
    10.05 dB; ``--preprocess none`` 8.60 dB (two thirds for training) and 9.62 dB (99 %);
    thesis preprocessing with the 2-sample delay removed and put back: unstable
    (``|z| = 1.098``), because the chain's response starts at the first sample and the
    removed sample is lost (hence the warning).

    Warns
    -----
    UserWarning
        When a removed delay is put back.

    Raises
    ------
    FileNotFoundError, ValueError
        A missing or unreadable model file (:func:`ident.load_roving_file`).
    KeyError, ValueError
        A model the rigid-body relation cannot use (no phase-``all`` inputs, too few
        triads on a grid), or preprocessing that cannot be undone (a high-pass of the
        outputs only, an unknown step), naming the file.
    """
    from cvip_sim.control.feedforward import delay_line
    from cvip_sim.control.identified import identified_plant, platform_points
    from cvip_sim.control.statespace import matrices, series
    from cvip_sim.experiments.campaign import platform_frames
    from cvip_sim.sim.params import PlatformParams
    from ident.roving_file import load_roving_file

    params = PlatformParams() if params is None else params
    saved = load_roving_file(path)
    delay = 0
    for step in saved.preprocessing:
        if step.name == "remove_delay":
            delay += int(step.params["delay"])
        elif step.name == "highpass" and step.params.get("signals", "all") != "all":
            raise ValueError(
                f"--design-model {path}: its data were high-passed on the outputs only "
                "(the model holds the filter); identify with signals='all' or no high-pass"
            )
        elif step.name not in ("detrend", "highpass"):
            raise ValueError(
                f"--design-model {path}: cannot undo the preprocessing step {step.name!r}"
            )
    pts = platform_points(params)
    try:
        plant = identified_plant(
            saved.model, platform_frames(params), cold_plate=pts["cold_plate"], poi=pts["poi"]
        )
    except (KeyError, ValueError) as exc:
        raise type(exc)(f"--design-model {path}: {exc}") from exc
    if delay == 0:
        return plant
    warnings.warn(
        f"--design-model {path}: its data had {delay} samples of delay removed, put back "
        "as z^-d; the simulator's chain responds from the first sample (pz -> piezo: 7 % "
        "of the peak Markov parameter), which such a model cannot hold, and a Wiener design "
        "on it was unstable here: identify with --delay 0 (or --preprocess none) for design",
        UserWarning,
        stacklevel=2,
    )
    ins = list(plant.input_labels)
    delayed = series(plant, delay_line(len(ins), delay, float(plant.dt), ins))
    A, B, C, D = matrices(delayed)
    return control.ss(
        A, B, C, D, plant.dt, inputs=ins, outputs=list(plant.output_labels), name=plant.name
    )


def _command_rms(linear_plant, controller, disturbance_model, noise) -> float:
    """Largest piezo-command RMS of the loop on ``linear_plant`` under ``C_vc s`` and noise.

    The loop is closed on a balanced realisation of the blocks it uses (``C_vc``'s and the
    controller's inputs to the sensors): the variance does not depend on the realisation,
    but the Stein solve's accuracy does. The drift-dropped identified design plant
    (``test_a_wiener_design_with_the_drift_mode_dropped_works_on_the_plant``) comes in
    the Schur basis of :func:`cvip_sim.control.reduction.drop_slow_modes` with
    ``||B|| ||C|| = 1e8`` (7.6e4 for the true plant, same transfer function); closed on
    that, the loop matrix kept entries of 1.3e6 under any diagonal scaling, the Gramian's
    residual was 2.7 % of it, and the estimate 76.7 V instead of the 0.084 V an impulse
    response gives (and this function gives on the true plant, either way). Balanced, the
    residual is 4.5e-14 and the answer 0.084 V; the truncation drops only states whose
    Hankel singular values are at rounding level.
    """
    from cvip_sim.control.interconnect import close_loop
    from cvip_sim.control.reduction import balanced_truncation
    from cvip_sim.control.statespace import (
        block_diag,
        gain,
        hstack,
        select,
        series,
        stein,
    )

    d_in = list(disturbance_model.output_labels)
    linear_plant = select(
        linear_plant,
        inputs=[*d_in, *controller.output_labels],
        outputs=list(controller.input_labels),
    )
    linear_plant = balanced_truncation(linear_plant, linear_plant.nstates).system
    outs = list(linear_plant.output_labels)
    pick = np.array([[1.0 if o == y else 0.0 for y in noise.output_labels] for o in outs])
    into_y = series(gain(pick, linear_plant.dt, outputs=outs), noise)
    n_in = [f"noise:{nm}" for nm in noise.input_labels]
    aug = hstack(linear_plant, into_y, inputs=[*linear_plant.input_labels, *n_in])
    loop = close_loop(aug, controller)
    cmds = [f"{nm}:cmd" for nm in controller.output_labels]
    driven = series(
        select(loop, inputs=[*d_in, *n_in], outputs=cmds),
        block_diag(disturbance_model, gain(np.eye(len(n_in)), linear_plant.dt)),
    )
    A, B, C, D = (np.asarray(m, dtype=float) for m in (driven.A, driven.B, driven.C, driven.D))
    A = A.reshape(driven.nstates, driven.nstates)
    B, C = B.reshape(driven.nstates, -1), C.reshape(-1, driven.nstates)
    gram = stein(A, A.T, B @ B.T)
    var = np.einsum("ij,jk,ik->i", C, gram, C) + np.sum(D * D, axis=1)
    # A variance below zero (or not finite) means the Gramian was lost to rounding: an IMC
    # loop whose controller is itself far unstable (|z| 4.6, the ideal-sensor Wiener filter
    # under 5-60 Hz coil noise) is so non-normal that its matrix powers overflow although
    # its spectral radius is 0.99937, and the Stein solve returned -4230 .. -20783 V^2 in
    # one process and +1630 .. +3294 in another. Either way the design is over any budget.
    if not np.all(np.isfinite(var)) or np.min(var) < -1e-12 * np.max(np.abs(var)):
        return math.inf
    return float(np.sqrt(np.max(var)))


def _tightening(rtol: float | None) -> list[float | None]:
    """The reduction bounds a Wiener design tries in turn: ``rtol``, 10x and 100x tighter,
    then the full model."""
    if rtol is None:
        return [None]
    if not (np.isfinite(rtol) and rtol > 0):
        raise ValueError(f"reduction_rtol must be finite and > 0 or None, got {rtol!r}")
    return [rtol, rtol / 10, rtol / 100, None]
