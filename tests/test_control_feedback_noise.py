"""The piezo-sensor noise in the Wiener designs, and designs on reduced models."""

from __future__ import annotations

import numpy as np
import pytest
from test_control_models import cold_plate_noise_model, cvip_test_plant

from cvip_sim.control import design as recipes
from cvip_sim.control.feedback import (
    FeedbackOptions,
    augmented_problem,
    cautious_wiener,
    nominal_wiener,
    uncertainty_from_models,
)
from cvip_sim.control.feedforward import shaker_feedforward
from cvip_sim.control.iff import iff_controller, tune_iff
from cvip_sim.control.interconnect import closed_loop_poles
from cvip_sim.control.problem import cvip_problem
from cvip_sim.control.statespace import (
    freqresp,
    gain,
    h2_norm_squared,
    select,
)

LOOP = {"u": ["pz_1"], "y": ["piezo_1"]}
CVIP = {**LOOP, "z": ["poi_az"]}


@pytest.fixture(scope="module")
def plant():
    return cvip_test_plant(delay=2)


@pytest.fixture(scope="module")
def cvc(plant):
    return shaker_feedforward(plant, cold_plate_noise_model(), u=["vc_1"], y=["cold_plate_az"])


@pytest.fixture(scope="module")
def noise(plant, cvc):
    """White sensor noise three times the RMS the disturbance leaves on the sensor."""
    h_ys = cvip_problem(plant, cvc, **CVIP).h_ys
    return gain([[3.0 * np.sqrt(h2_norm_squared(h_ys))]], plant.dt, outputs=["piezo_1"])


def true_cost(plant, cvc, noise, controller):
    """E|J a_pl|^2 with the disturbance and the real sensor noise, nothing else."""
    exact = augmented_problem(
        plant,
        cvc,
        options=FeedbackOptions(effort_weight=0.0, sensor_noise=0.0, noise_model=noise),
        **CVIP,
    )
    return exact.cost(controller)


@pytest.mark.parametrize("design", ["butterworth", "fir"])
def test_the_noise_model_of_the_plant_matches_its_readings_at_rest(design):
    """Measured lag-one correlation: -0.006 behind the default Butterworth chain (the
    noise is nearly white at 1 kHz), -0.08 behind the FIRs."""
    from cvip_sim.sim.plant import Plant
    from cvip_sim.sim.signal_chain import SignalChainConfig

    plant = Plant(
        chain=SignalChainConfig() if design == "butterworth" else SignalChainConfig.fir()
    )
    model = recipes.sensor_noise_model(plant)
    assert list(model.output_labels) == ["piezo_1", "piezo_2", "piezo_3"]
    assert model.ninputs == 3 * plant.chain.decimation
    rec = plant.run(np.zeros((5000, 6)), seed=4)
    y = rec.y_ref[500:, :3]
    y = y - y.mean(axis=0)
    A, B, C, D = (np.asarray(m) for m in (model.A, model.B, model.C, model.D))
    from cvip_sim.control.statespace import stein

    P = stein(A, A.T, B @ B.T)
    cov0 = np.diag(C @ P @ C.T + D @ D.T)
    cov1 = np.diag(C @ (A @ P @ C.T + B @ D.T))
    # 4500 samples: 1.1 % standard error on the RMS, 0.015 on the lag-one correlation
    np.testing.assert_allclose(y.std(axis=0), np.sqrt(cov0), rtol=0.05)
    lag1 = np.mean(y[1:] * y[:-1], axis=0) / np.var(y, axis=0)
    np.testing.assert_allclose(lag1, cov1 / cov0, atol=0.05)
    if design == "fir":
        assert np.all(cov1 / cov0 < -0.04)  # the FIR colours it: the lag check can fail
    else:
        assert np.all(np.abs(cov1 / cov0) < 0.02)
        # the default plant's model is built without a plant
        default = recipes.sensor_noise_model()
        np.testing.assert_array_equal(np.asarray(default.D), np.asarray(model.D))


def test_ideal_sensors_have_no_noise_and_unknown_channels_are_refused():
    from cvip_sim.sim.plant import Plant
    from cvip_sim.sim.signal_chain import SignalChainConfig

    ideal = Plant(chain=SignalChainConfig(noise=False, quantisation=False))
    model = recipes.sensor_noise_model(ideal)
    assert h2_norm_squared(model) == 0.0
    only_adc = Plant(chain=SignalChainConfig(noise=False))
    q = only_adc.chain.adc_lsb_volts
    # quantisation alone: q^2 / 12 per converter sample through the anti-alias filter
    taps = np.asarray(recipes.sensor_noise_model(only_adc, names=["piezo_2"]).D)
    var = h2_norm_squared(recipes.sensor_noise_model(only_adc, names=["piezo_2"]))
    assert taps.shape == (1, only_adc.chain.decimation)
    assert 0.05 * q**2 / 12 < var < q**2 / 12
    with pytest.raises(KeyError, match="piezo_9"):
        recipes.sensor_noise_model(ideal, names=["piezo_9"])


def test_designing_with_the_real_sensor_noise_beats_the_regulariser(plant, cvc, noise):
    iff = tune_iff(plant, mode_hz=16.0, **LOOP).controller
    old = nominal_wiener(plant, cvc, **CVIP)  # only the tiny relative sensor-noise term
    new = nominal_wiener(plant, cvc, options=FeedbackOptions(noise_model=noise), **CVIP)
    assert np.max(np.abs(closed_loop_poles(plant, new))) < 1
    passive = iff_controller(0.0, dt=plant.dt, inputs=["piezo_1"], outputs=["pz_1"], leak_hz=1.6)
    c_open, c_iff = true_cost(plant, cvc, noise, passive), true_cost(plant, cvc, noise, iff)
    c_old, c_new = true_cost(plant, cvc, noise, old), true_cost(plant, cvc, noise, new)
    # optimal for the true cost: no worse than IFF or the passive loop, and clearly better
    # than the filter that believes the sensor is (almost) noise-free
    assert c_new <= c_iff and c_new < c_open
    assert c_new < 0.8 * c_old


def test_the_noise_model_is_checked(plant, cvc, noise):
    with pytest.raises(KeyError, match="sensor names"):
        nominal_wiener(
            plant,
            cvc,
            options=FeedbackOptions(noise_model=select(cvip_test_plant(), outputs=["poi_az"])),
            **CVIP,
        )
    with pytest.raises(TypeError, match="StateSpace"):
        nominal_wiener(plant, cvc, options=FeedbackOptions(noise_model=np.eye(1)), **CVIP)
    slow = gain([[1e-3]], 2 * plant.dt, outputs=["piezo_1"])
    with pytest.raises(ValueError, match="dt"):
        nominal_wiener(plant, cvc, options=FeedbackOptions(noise_model=slow), **CVIP)


def test_the_reduced_design_plant_keeps_every_block_within_its_bound(plant, cvc):
    full = cvip_problem(plant, cvc, **CVIP)
    red = cvip_problem(plant, cvc, reduction_rtol=1e-3, **CVIP)
    bt = red.reduction
    assert bt.order < plant.nstates + cvc.nstates
    assert bt.error_bound <= 1e-3 * bt.hankel_singular_values[0]
    f = np.linspace(0.0, 500.0, 2001)
    from cvip_sim.control.statespace import peak_gain

    s_e, s_y = peak_gain(full.h_es), peak_gain(full.h_ys)
    s_u = s_e / peak_gain(full.h_eu)
    # the bound holds for the scaled generalised plant, hence block by block scaled back
    for name, scale in (
        ("h_es", s_e),
        ("h_ys", s_y),
        ("h_eu", s_e / s_u),
        ("p_yu", s_y / s_u),
    ):
        err = np.abs(freqresp(getattr(full, name), f) - freqresp(getattr(red, name), f)).max()
        assert err <= bt.error_bound * scale * (1 + 1e-6), name
    with pytest.raises(ValueError, match="reduction_rtol"):
        cvip_problem(plant, cvc, reduction_rtol=-1.0, **CVIP)


@pytest.mark.parametrize("payload_scale", [0.8, 1.0, 1.2])
def test_every_reduced_model_keeps_its_stated_bound_at_a_tight_rtol(cvc, payload_scale):
    # uncertainty_from_models reduces each payload variant with its own scaling. At
    # rtol 1e-4 the nominal h_ys missed its bound (3.2e-5) 10 times at 59 Hz and h_es
    # its own 3-5 times on every payload: balanced_truncation's Gramian factors, taken in
    # coordinates that balanced only A, were 13 decades apart.
    from cvip_sim.control.statespace import peak_gain

    plant = cvip_test_plant(payload_scale, delay=2)
    full = cvip_problem(plant, cvc, **CVIP)
    red = cvip_problem(plant, cvc, reduction_rtol=1e-4, **CVIP)
    bt = red.reduction
    assert bt.error_bound <= 1e-4 * bt.hankel_singular_values[0]
    # the measured frequencies: the piston mode (14-18 Hz by payload) and C_vc's 59 Hz
    f = np.concatenate(
        [np.linspace(0.0, 500.0, 2001), np.linspace(12.0, 22.0, 401), np.linspace(55, 65, 401)]
    )
    s_e, s_y = peak_gain(full.h_es), peak_gain(full.h_ys)
    s_u = s_e / peak_gain(full.h_eu)
    for name, scale in (("h_es", s_e), ("h_ys", s_y), ("h_eu", s_e / s_u), ("p_yu", s_y / s_u)):
        err = np.abs(freqresp(getattr(full, name), f) - freqresp(getattr(red, name), f)).max()
        assert err <= bt.error_bound * scale, name


def test_a_design_on_the_reduced_plant_loses_little(plant, cvc, noise):
    full = nominal_wiener(plant, cvc, options=FeedbackOptions(noise_model=noise), **CVIP)
    red = nominal_wiener(
        plant, cvc, options=FeedbackOptions(noise_model=noise, reduction_rtol=1e-3), **CVIP
    )
    assert red.nstates < full.nstates
    assert np.max(np.abs(closed_loop_poles(plant, red))) < 1
    c_full = true_cost(plant, cvc, noise, full)
    c_red = true_cost(plant, cvc, noise, red)
    # at most 0.09 dB lost (the designs minimise the regularised cost, and the truncated
    # IMC model is another realisation, so the reduced one may even come out lower)
    assert c_red < 1.02 * c_full


def second_moment(r: np.ndarray, right: bool) -> np.ndarray:
    """``F^H F`` (right factors) or ``F F^H`` (left factors) per frequency."""
    rh = np.conj(np.swapaxes(r, 1, 2))
    return rh @ r if right else r @ rh


@pytest.fixture(scope="module")
def factors(plant, cvc):
    """The uncertainty factors of the +-20 % payload variants, full and reduced."""
    variants = [cvip_test_plant(0.8, delay=2), cvip_test_plant(1.2, delay=2)]
    full = uncertainty_from_models(plant, variants, cvc, **CVIP)
    return full, uncertainty_from_models(plant, variants, cvc, reduction_rtol=1e-3, **CVIP)


@pytest.mark.parametrize(
    ("name", "right"),
    [
        ("pl_pa", True),
        # 5.23e-3 of the peak (bound 5e-3) while balanced_truncation took its Gramian
        # factors in A-balanced coordinates; 1.3e-4 with their diagonals equalised
        ("ps_vc", False),
        ("ps_pa_right", True),
        ("ps_pa_left", False),
    ],
)
def test_reduced_uncertainty_factors_keep_their_second_moments(factors, name, right):
    full, red = factors
    f = np.concatenate([np.linspace(0.0, 500.0, 501), np.linspace(12.0, 22.0, 201)])
    a, b = getattr(full, name), getattr(red, name)
    assert b.nstates < a.nstates, name
    ma, mb = (second_moment(freqresp(s, f), right) for s in (a, b))
    assert np.abs(ma - mb).max() < 5e-3 * np.abs(ma).max(), name


def test_a_reduced_cautious_design_stays_stable_on_the_variants(plant, cvc, noise):
    variants = [cvip_test_plant(0.8, delay=2), cvip_test_plant(1.2, delay=2)]
    unc = uncertainty_from_models(plant, variants, cvc, reduction_rtol=1e-3, **CVIP)
    k = cautious_wiener(
        plant,
        cvc,
        uncertainty=unc,
        rho_pa=1.0,
        options=FeedbackOptions(noise_model=noise, reduction_rtol=1e-3),
        **CVIP,
    )
    for v in (plant, *variants):
        assert np.max(np.abs(closed_loop_poles(v, k))) < 1


def test_the_command_rms_of_the_recipes_is_that_of_the_youla_parameter(plant, cvc, noise):
    from cvip_sim.control.design import _command_rms
    from cvip_sim.control.statespace import series
    from cvip_sim.control.wiener import youla_parameter

    k = nominal_wiener(plant, cvc, options=FeedbackOptions(noise_model=noise), **CVIP)
    # u = W (P_ps,vc C_vc s + n) with W = C (I - P C)^-1: an independent route
    prob = augmented_problem(
        plant, cvc, options=FeedbackOptions(effort_weight=0.0, sensor_noise=0.0), **CVIP
    )
    w = youla_parameter(k, prob.p_yu)
    expected = h2_norm_squared(series(w, cvip_problem(plant, cvc, **CVIP).h_ys))
    expected += h2_norm_squared(series(w, noise))
    # (the IMC controller is ill-conditioned: 3e-5 relative between the two routes)
    assert _command_rms(plant, k, cvc, noise) == pytest.approx(np.sqrt(expected), rel=1e-4)


def test_design_controller_refuses_a_bad_command_limit():
    import control

    lin = control.ss([], [], [], np.zeros((15, 6)), 1e-3)
    with pytest.raises(ValueError, match="command_limit"):
        recipes.design_controller("wiener", lin, lin, command_limit=-1.0)
    with pytest.raises(ValueError, match="reduction_rtol"):
        recipes._tightening(0.0)
    assert recipes._tightening(1e-2) == [1e-2, 1e-3, 1e-4, None]


def test_a_gramian_lost_to_rounding_is_an_infinite_command_rms(plant, cvc, noise, monkeypatch):
    # The ideal-sensor Wiener filter under 5-60 Hz coil noise: an IMC controller with
    # poles at |z| 4.6 made the Stein solve return negative variances (-4230 V^2), and
    # the square root a NaN effort weight that stopped `cvip-sim env-bench`.
    import cvip_sim.control.statespace as css
    from cvip_sim.control.design import _command_rms

    k = nominal_wiener(plant, cvc, options=FeedbackOptions(noise_model=noise), **CVIP)
    assert np.isfinite(_command_rms(plant, k, cvc, noise))
    real = css.stein
    monkeypatch.setattr(css, "stein", lambda a, b, q, **kw: -real(a, b, q, **kw))
    assert _command_rms(plant, k, cvc, noise) == np.inf


def test_an_infinite_command_estimate_takes_a_tenfold_effort_step(monkeypatch):
    import cvip_sim.control.feedback as fb
    from cvip_sim.control.disturbances import noise_shaping_filter
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant
    from cvip_sim.sim.signal_chain import SignalChainConfig

    plant = Plant(chain=SignalChainConfig(noise=False, quantisation=False))
    lin = linearize(plant, outputs=recipes.linear_outputs())
    coils = noise_shaping_filter(0.05, (5.0, 60.0))

    efforts = []
    real = fb.nominal_wiener

    def counted(*args, options, **kw):
        efforts.append(options.effort_weight)
        return real(*args, options=options, **kw)

    estimates = iter([np.inf, 0.0])
    monkeypatch.setattr(fb, "nominal_wiener", counted)
    monkeypatch.setattr(recipes, "_command_rms", lambda *a: next(estimates))
    k = recipes.design_controller(
        "wiener", lin, coils, noise_model=recipes.sensor_noise_model(plant)
    )
    # (an effort step may try tighter reduction bounds first: several designs per weight)
    assert list(dict.fromkeys(efforts)) == [recipes.EFFORT_WEIGHT, 10 * recipes.EFFORT_WEIGHT]
    assert np.all(np.isfinite(k.A))
