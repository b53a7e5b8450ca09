"""Shaker-table feedforward C_vc (thesis Eq. 3-2) and its non-causal variant."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from test_control_models import DT, cold_plate_noise_model, cvip_test_plant

from cvip_sim.control.feedforward import (
    EFFORT_CORNER_HZ,
    EFFORT_WEIGHT,
    EFFORT_WEIGHT_D2,
    FeedforwardOptions,
    advance,
    coil_rms,
    delay_line,
    effort_filter,
    reproduction_db,
    shaker_feedforward,
    shaker_feedforward_noncausal,
    shaker_feedforward_offline,
)
from cvip_sim.control.feedforward import _problem as feedforward_problem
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

    exact_eq = worst_db(shaker_feedforward(plant, gn, u=U, y=Y, delay=0))  # Eq. 3-2 as written
    lagged = worst_db(shaker_feedforward(plant, gn, u=U, y=Y, delay=2))
    assert lagged < 1.0
    assert exact_eq > 3.0  # the first two samples of G_n cannot be reproduced causally


@pytest.mark.parametrize("delay", [0, 2])
def test_noncausal_error_variance_is_not_above_the_causal_one(delay):
    plant, gn = cvip_test_plant(delay=delay), cold_plate_noise_model()
    h_es, h_eu, h_ys = feedforward_problem(
        plant, gn, U, Y, EFFORT_WEIGHT, EFFORT_WEIGHT_D2, EFFORT_CORNER_HZ, 0
    )
    causal = shaker_feedforward(plant, gn, u=U, y=Y, delay=0)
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
        shaker_feedforward(plant, gn, u=U, y=Y, options=FeedforwardOptions(effort_weight=-1.0))
    with pytest.raises(ValueError, match="delay"):
        delay_line(1, 1.5, DT, ["s"])
    # without effort weighting the zeros of acceleration at z = 1 make Eq. 3-2 singular
    with pytest.raises(ValueError, match=r"unit circle|regularise"):
        shaker_feedforward(plant, gn, u=U, y=Y, options=FeedforwardOptions(effort_weight=0.0))


def test_effort_filter_is_the_low_passed_dc_weight_plus_the_second_difference():
    w = effort_filter(["a", "b"], DT, dc=2.0, d2=8.0, corner_hz=5.0)
    assert list(w.input_labels) == ["a", "b"]
    assert list(w.output_labels) == ["effort:a", "effort:b"]
    f = np.array([0.0, 5.0, 50.0, 250.0, 499.999])
    got = freqresp(w, f)
    z = np.exp(2j * np.pi * f * DT)
    a = np.exp(-2 * np.pi * 5.0 * DT)
    want = 2.0 * ((1 - a) / (z - a)) ** 2 + 8.0 * ((1 - 1 / z) / 2) ** 2
    np.testing.assert_allclose(got[:, 0, 0], want, rtol=1e-12)
    np.testing.assert_allclose(got[:, 1, 1], want, rtol=1e-12)
    np.testing.assert_allclose(got[:, 0, 1], 0.0, atol=1e-12)
    assert abs(got[0, 0, 0]) == pytest.approx(2.0)  # the DC weight
    assert abs(got[1, 0, 0]) == pytest.approx(1.0, rel=0.01)  # L^2 at its corner: -6 dB
    flat = effort_filter(["a"], DT, dc=1.5, d2=0.0)
    assert flat.nstates == 0 and float(flat.D[0, 0]) == 1.5
    with pytest.raises(ValueError, match="d2"):
        effort_filter(["a"], DT, dc=1.0, d2=-1.0)
    with pytest.raises(ValueError, match="dc"):
        effort_filter(["a"], DT, dc=np.nan, d2=1.0)
    with pytest.raises(ValueError, match="corner_hz"):
        effort_filter(["a"], DT, dc=1.0, d2=0.0, corner_hz=600.0)


def test_reproduction_db_and_coil_rms_agree_with_a_simulation():
    plant, gn = cvip_test_plant(), cold_plate_noise_model()
    cvc = shaker_feedforward(plant, gn, u=U, y=Y)
    offline = shaker_feedforward_noncausal(plant, gn, u=U, y=Y)
    f = np.array([10.0, 60.0, 200.0])
    db = reproduction_db(plant, cvc, gn, f, u=U, y=Y)
    exact = np.abs(freqresp(series(table(plant), cvc), f)[:, 0, 0] / freqresp(gn, f)[:, 0, 0])
    np.testing.assert_allclose(db[:, 0], 20 * np.log10(exact), atol=1e-6)
    assert db.shape == (3, 1)
    assert reproduction_db(plant, offline, gn, f, u=U, y=Y).shape == (3, 1)
    s = np.random.default_rng(13).standard_normal((60_000, 1))
    for c in (cvc, offline):
        drive = (c if isinstance(c, TwoSided) else TwoSided.from_causal(c)).apply(s)
        np.testing.assert_allclose(coil_rms(c), drive[3000:-3000].std(axis=0), rtol=0.03)
    with pytest.raises(KeyError, match="vc_9"):
        reproduction_db(plant, cvc, gn, f, u=["vc_9"], y=Y)
    with pytest.raises(ValueError, match="freqs_hz"):
        reproduction_db(plant, cvc, gn, np.array([np.nan]), u=U, y=Y)
    with pytest.raises(ValueError, match="effort_weight_d2"):
        shaker_feedforward(plant, gn, u=U, y=Y, options=FeedforwardOptions(effort_weight_d2=-1.0))


def test_advance_is_z_to_the_lag_times_the_system():
    plant, gn = cvip_test_plant(), cold_plate_noise_model()
    cvc = shaker_feedforward(plant, gn, u=U, y=Y, delay=4)
    adv = advance(cvc, 4)
    f = np.array([3.0, 40.0, 310.0])
    z = np.exp(2j * np.pi * f * DT)
    np.testing.assert_allclose(
        adv.freqresp(f), z[:, None, None] ** 4 * freqresp(cvc, f), rtol=1e-9, atol=1e-14
    )
    s = np.random.default_rng(14).standard_normal((3000, 1))
    late = TwoSided.from_causal(cvc).apply(s)
    np.testing.assert_allclose(adv.apply(s)[:-4], late[4:], rtol=1e-10, atol=1e-14)
    assert advance(cvc, 0).anticausal.nstates <= 1
    with pytest.raises(ValueError, match="lag"):
        advance(cvc, -1)


def test_offline_filter_tracks_the_realisation_without_the_lag():
    plant, gn = cvip_test_plant(delay=2), cold_plate_noise_model()
    offline = shaker_feedforward_offline(plant, gn, u=U, y=Y, lag=8)
    s = np.random.default_rng(15).standard_normal((6000, 1))
    acc = TwoSided.from_causal(table(plant)).apply(offline.apply(s))[:, 0]
    want = TwoSided.from_causal(gn).apply(s)[:, 0]
    mid = slice(1500, 4500)
    assert np.std(acc[mid] - want[mid]) < 0.05 * np.std(want[mid])
