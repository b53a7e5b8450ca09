"""Shaker-table feedforward C_vc (thesis Eq. 3-2) and its non-causal variant."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from test_control_models import DT, cold_plate_noise_model, cvip_test_plant

from cvip_sim.control.feedforward import _problem as feedforward_problem
from cvip_sim.control.feedforward import (
    delay_line,
    shaker_feedforward,
    shaker_feedforward_noncausal,
)
from cvip_sim.control.statespace import freqresp, make_ss, select, series
from cvip_sim.control.twosided import TwoSided
from cvip_sim.control.wiener import wiener_error

U, Y = ["vc_1"], ["cold_plate_az"]


def table(plant):
    return select(plant, inputs=U, outputs=Y)


def test_feedforward_reproduces_the_cold_plate_psd_within_3_db():
    plant, gn = cvip_test_plant(), cold_plate_noise_model()
    cvc = shaker_feedforward(plant, gn, u=U, y=Y)
    assert list(cvc.input_labels) == ["s_1"] and list(cvc.output_labels) == U
    f = np.geomspace(5, 400, 300)
    exact = np.abs(freqresp(series(table(plant), cvc), f)[:, 0, 0]) ** 2
    target = np.abs(freqresp(gn, f)[:, 0, 0]) ** 2
    assert np.max(np.abs(10 * np.log10(exact / target))) < 3.0
    # and in a simulation: white noise -> C_vc -> plant, Welch PSD of the table output
    rng = np.random.default_rng(11)
    s = rng.standard_normal((120_000, 1))
    drive = TwoSided.from_causal(cvc).apply(s)
    acc = TwoSided.from_causal(table(plant)).apply(drive)[:, 0]
    fw, psd = signal.welch(acc[2000:], fs=1 / DT, nperseg=2048)
    band = (fw >= 5) & (fw <= 400)
    ref = 2 * DT * np.abs(freqresp(gn, fw[band])[:, 0, 0]) ** 2  # one-sided PSD
    assert np.max(np.abs(10 * np.log10(psd[band] / ref))) < 3.0


def test_allowed_lag_lets_a_causal_filter_absorb_the_plant_delay():
    plant, gn = cvip_test_plant(delay=2), cold_plate_noise_model()
    f = np.geomspace(5, 400, 200)
    target = np.abs(freqresp(gn, f)[:, 0, 0])

    def worst_db(cvc):
        got = np.abs(freqresp(series(table(plant), cvc), f)[:, 0, 0])
        return np.max(np.abs(20 * np.log10(got / target)))

    exact_eq = worst_db(shaker_feedforward(plant, gn, u=U, y=Y))  # Eq. 3-2 as written
    lagged = worst_db(shaker_feedforward(plant, gn, u=U, y=Y, delay=2))
    assert lagged < 1.0
    assert exact_eq > 3.0  # the first two samples of G_n cannot be reproduced causally


@pytest.mark.parametrize("delay", [0, 2])
def test_noncausal_error_variance_is_not_above_the_causal_one(delay):
    plant, gn = cvip_test_plant(delay=delay), cold_plate_noise_model()
    h_es, h_eu, h_ys = feedforward_problem(plant, gn, U, Y, 1e-4, 0)
    causal = shaker_feedforward(plant, gn, u=U, y=Y)
    offline = shaker_feedforward_noncausal(plant, gn, u=U, y=Y)
    j_causal = wiener_error(h_es, h_eu, causal, h_ys).h2_norm_squared()
    j_offline = wiener_error(h_es, h_eu, offline, h_ys).h2_norm_squared()
    assert j_offline <= j_causal * (1 + 1e-6)
    if delay:
        # with a delay in the plant the gap is large: most of the target is lost causally
        assert j_offline < 0.1 * j_causal
    # the offline filter, applied forwards and backwards in time, tracks G_n s itself
    rng = np.random.default_rng(12)
    s = rng.standard_normal((6000, 1))
    acc = TwoSided.from_causal(table(plant)).apply(offline.apply(s))[:, 0]
    want = TwoSided.from_causal(gn).apply(s)[:, 0]
    mid = slice(1500, 4500)  # away from the edge transients of both directions
    assert np.std(acc[mid] - want[mid]) < 0.05 * np.std(want[mid])


def test_feedforward_rejects_bad_input():
    plant, gn = cvip_test_plant(), cold_plate_noise_model()
    with pytest.raises(KeyError, match="vc_9"):
        shaker_feedforward(plant, gn, u=["vc_9"], y=Y)
    with pytest.raises(ValueError, match="outputs"):
        shaker_feedforward(plant, gn, u=U, y=["cold_plate_az", "poi_az"])
    slow = make_ss(gn.A, gn.B, gn.C, gn.D, 2 * DT, inputs=["s_1"], outputs=Y)
    with pytest.raises(ValueError, match="mismatch"):
        shaker_feedforward(plant, slow, u=U, y=Y)
    with pytest.raises(ValueError, match="effort_weight"):
        shaker_feedforward(plant, gn, u=U, y=Y, effort_weight=-1.0)
    with pytest.raises(ValueError, match="delay"):
        delay_line(1, 1.5, DT, ["s"])
    # without effort weighting the zeros of acceleration at z = 1 make Eq. 3-2 singular
    with pytest.raises(ValueError, match=r"unit circle|regularise"):
        shaker_feedforward(plant, gn, u=U, y=Y, effort_weight=0.0)
