"""CVIP feedback: IFF/DVF baselines, nominal Wiener/IMC and the cautious Wiener filter."""

from __future__ import annotations

import numpy as np
import pytest
from test_control_models import cold_plate_noise_model, cvip_test_plant

from cvip_sim.control.baselines import tune_dvf
from cvip_sim.control.feedback import (
    augmented_problem,
    cautious_wiener,
    nominal_wiener,
    uncertainty_from_models,
)
from cvip_sim.control.feedforward import shaker_feedforward
from cvip_sim.control.iff import iff_controller, tune_iff
from cvip_sim.control.interconnect import close_loop, closed_loop_poles
from cvip_sim.control.statespace import (
    freqresp,
    h2_norm_squared,
    modal_damping,
    select,
    series,
)
from cvip_sim.control.weighting import band_weighting
from cvip_sim.control.wiener import imc_controller, youla_parameter

LOOP = {"u": ["pz_1"], "y": ["piezo_1"]}
CVIP = {**LOOP, "z": ["poi_az"]}


@pytest.fixture(scope="module")
def plant():
    return cvip_test_plant()


@pytest.fixture(scope="module")
def cvc(plant):
    return shaker_feedforward(plant, cold_plate_noise_model(), u=["vc_1"], y=["cold_plate_az"])


@pytest.fixture(scope="module")
def iff(plant):
    return tune_iff(plant, mode_hz=16.0, **LOOP)


def transmissibility_db(plant, controller=None):
    """|payload / table| acceleration from the voice coil, in dB, on 5-100 Hz."""
    sys = plant if controller is None else close_loop(plant, controller)
    f = np.linspace(5, 100, 1901)
    r = freqresp(select(sys, inputs=["vc_1"], outputs=["poi_az", "cold_plate_az"]), f)
    return 20 * np.log10(np.abs(r[:, 0, 0] / r[:, 1, 0]))


def weighted_variance(plant, cvc, controller):
    """E|J a_pl|^2 for unit white s through C_vc, exactly from the closed-loop Gramian."""
    cl = close_loop(plant, controller)
    j = band_weighting(["poi_az"], plant.dt)
    return h2_norm_squared(series(j, select(cl, inputs=["vc_1"], outputs=["poi_az"]), cvc))


def test_iff_damps_the_piston_mode_and_the_transmissibility_peak(plant, iff):
    assert iff.open_loop_damping < 0.02
    assert iff.damping > 0.1
    assert abs(iff.mode_hz - 16.0) < 0.5
    freqs, zeta = modal_damping(close_loop(plant, iff.controller))
    near = np.abs(freqs - iff.closed_loop_hz) < 1e-6
    assert np.all(zeta[near] > 0.1)
    assert list(iff.controller.input_labels) == ["piezo_1"]
    assert list(iff.controller.output_labels) == ["pz_1"]
    drop = transmissibility_db(plant).max() - transmissibility_db(plant, iff.controller).max()
    assert drop > 10.0

    # the tuned gain reaches (99 % of) the attainable damping: 100x less damps clearly
    # less, 10x more hardly more
    def damping_at(factor):
        other = iff_controller(
            iff.gain * factor,
            dt=plant.dt,
            inputs=["piezo_1"],
            outputs=["pz_1"],
            leak_hz=1.6,
            sign=iff.sign,
        )
        poles = closed_loop_poles(plant, other)
        ref = np.exp(2j * np.pi * iff.closed_loop_hz * plant.dt)
        s = np.log(poles[np.argmin(np.abs(poles - ref))]) / plant.dt
        return -s.real / abs(s)

    assert damping_at(0.01) < 0.9 * iff.damping
    assert damping_at(10.0) < 1.02 * iff.damping


def test_dvf_on_the_payload_accelerometer_also_damps(plant):
    dvf = tune_dvf(plant, u=["pz_1"], y=["poi_az"], mode_hz=16.0, integrate_leak_hz=1.0)
    assert dvf.damping > 0.1


def test_nominal_wiener_beats_iff_on_the_weighted_variance(plant, cvc, iff):
    c_w = nominal_wiener(plant, cvc, **CVIP)
    assert list(c_w.input_labels) == ["piezo_1"] and list(c_w.output_labels) == ["pz_1"]
    assert np.max(np.abs(closed_loop_poles(plant, c_w))) < 1
    problem = augmented_problem(plant, cvc, **CVIP)
    # H2-optimal over all stabilising controllers of the design cost, IFF included
    assert problem.cost(c_w) <= problem.cost(iff.controller)
    passive = iff_controller(0.0, dt=plant.dt, inputs=["piezo_1"], outputs=["pz_1"], leak_hz=1.6)
    open_loop = weighted_variance(plant, cvc, passive)
    v_iff = weighted_variance(plant, cvc, iff.controller)
    v_w = weighted_variance(plant, cvc, c_w)
    assert v_w <= v_iff < open_loop


def test_imc_conversion_and_youla_parameter_are_inverse(plant, cvc):
    c_w = nominal_wiener(plant, cvc, **CVIP)
    p_yu = select(plant, **{"inputs": LOOP["u"], "outputs": LOOP["y"]})
    w = youla_parameter(c_w, p_yu)
    again = imc_controller(w, p_yu)
    f = np.geomspace(0.5, 450, 200)
    ref = freqresp(c_w, f)
    assert np.max(np.abs(freqresp(again, f) - ref)) < 1e-6 * np.max(np.abs(ref))


@pytest.mark.slow
def test_cautious_wiener_keeps_a_robust_stability_margin_for_payload_mass(plant, cvc):
    # uncertainty learnt from +-15 % payload models, checked at +-20 %
    variants = [cvip_test_plant(0.85), cvip_test_plant(1.15)]
    unc = uncertainty_from_models(plant, variants, cvc, **CVIP)
    c_nom = nominal_wiener(plant, cvc, **CVIP)
    c_cau = cautious_wiener(plant, cvc, uncertainty=unc, rho_pa=1.0, rho_ps=1.0, **CVIP)
    # dense where the payload-mass error lives (the 16 Hz mode moves by +-10 %)
    f = np.concatenate(
        [np.linspace(0.1, 10, 100), np.linspace(10, 25, 751), np.linspace(25, 499, 240)]
    )
    p_nom = freqresp(select(plant, inputs=LOOP["u"], outputs=LOOP["y"]), f)[:, 0, 0]

    p_true = {
        sc: freqresp(select(cvip_test_plant(sc), inputs=LOOP["u"], outputs=LOOP["y"]), f)[:, 0, 0]
        for sc in (0.8, 1.2)
    }
    c_resp = {id(c): freqresp(c, f)[:, 0, 0] for c in (c_nom, c_cau)}

    def small_gain(controller, scale):
        # ||W dP||_inf with W = C (1 - P C)^-1, evaluated on the grid
        c = c_resp[id(controller)]
        w = c / (1 - p_nom * c)
        return np.max(np.abs(w * (p_true[scale] - p_nom)))

    for scale in (0.8, 1.2):
        true = cvip_test_plant(scale)
        assert np.max(np.abs(closed_loop_poles(true, c_cau))) < 1
        assert small_gain(c_cau, scale) < 1  # Eq. 3-17: robust stability guaranteed
        assert small_gain(c_nom, scale) > 1  # the nominal filter loses that guarantee


def test_cautious_wiener_rejects_bad_input(plant, cvc):
    with pytest.raises(ValueError, match="rho_pa"):
        cautious_wiener(plant, cvc, rho_pa=1.0, **CVIP)
    with pytest.raises(ValueError, match="rho_ps"):
        cautious_wiener(plant, cvc, rho_ps=-1.0, **CVIP)
    with pytest.raises(KeyError, match="poi_q"):
        nominal_wiener(plant, cvc, u=["pz_1"], y=["piezo_1"], z=["poi_q"])
    with pytest.raises(KeyError, match="weighting"):
        nominal_wiener(plant, cvc, weighting=band_weighting(["other"], plant.dt), **CVIP)
    with pytest.raises(TypeError, match="Uncertainty"):
        cautious_wiener(plant, cvc, uncertainty="big", **CVIP)
    with pytest.raises(ValueError, match="mode_hz"):
        tune_iff(plant, mode_hz=900.0, **LOOP)
