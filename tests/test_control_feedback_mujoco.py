"""The nominal Wiener filter of ``design_controller`` in MuJoCo with the default sensor noise."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.mark.slow
def test_the_wiener_filter_runs_with_sensor_noise_and_beats_iff(
    ideal_linear, cold_plate_feedforward, shared_design
):
    from cvip_sim.control import closed_loop as cl
    from cvip_sim.control import design as recipes
    from cvip_sim.control.evaluation import evaluate
    from cvip_sim.control.weighting import band_weighting
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant

    plant = Plant()  # default chain: charge-amplifier noise and ADC quantisation on
    assert plant.chain.noise and plant.chain.quantisation
    lin = linearize(plant, outputs=recipes.linear_outputs())
    # The chain's noise is not in the linear model: the session's true linearisation and
    # C_vc (seed 0, default weights) are this plant's, bit for bit, and so are the designs.
    for m in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(lin, m), getattr(ideal_linear[1], m))
    _, c_vc = cold_plate_feedforward
    noise = recipes.sensor_noise_model(plant)
    wiener = shared_design("wiener", lin, c_vc, noise_model=noise)
    assert wiener.nstates < 100
    iff = shared_design("iff", lin)
    dist = cl.feedforward_disturbance(c_vc, 5.0, sample_rate=plant.control_rate, seed=0)
    open_loop = cl.run_open_loop(plant, dist, seed=1)
    j = band_weighting([f"poi_{x}" for x in recipes.OBJECTIVE], lin.dt)
    reports = {}
    for name, k in (("wiener", wiener), ("iff", iff)):
        rec = cl.run_closed_loop(plant, k, dist, seed=1)
        assert rec.divergence is None
        assert np.all(rec.saturated == 0), name
        reports[name] = evaluate(
            rec, open_loop, weighting=j, linear_plant=lin, objective=recipes.OBJECTIVE
        )
    assert reports["wiener"].stability.stable
    # 5 s runs: Wiener 4.06 dB, IFF 3.20 dB; 12 s: 4.96 and 3.77 (the linear model without
    # noise: 5.99 and 4.34). On the plant before issue 17 (tangential coils, 400 Hz table
    # piston) 12 s gave 7.46 and 4.66: the weighted payload vibration moved from
    # x / y / z = 25 / 68 / 7 % to 15 / 18 / 67 %, and on x and y the Wiener filter now
    # gets 3.4 dB where it got 8.4-8.9 (at any effort weight; IFF 3.0 dB there), which is
    # open in issue 17. What holds: it runs with the sensor noise and beats IFF.
    assert reports["wiener"].weighted_reduction_db > 3.5
    assert reports["wiener"].weighted_reduction_db > reports["iff"].weighted_reduction_db + 0.5
