"""The elliptic design of the chain's digital filters (issue 17): design, options, paths."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal

from cvip_sim.sim import chain_kernels
from cvip_sim.sim.chain_filters import (
    butterworth_lowpass,
    dc_group_delay,
    elliptic_lowpass,
    sos_state_space,
)
from cvip_sim.sim.plant import Plant
from cvip_sim.sim.records import from_plain, to_plain
from cvip_sim.sim.signal_chain import SignalChainConfig, stage_filter

ELLIP = SignalChainConfig.elliptic()


def _db(sos: np.ndarray, freqs: np.ndarray) -> np.ndarray:
    return 20 * np.log10(np.abs(signal.sosfreqz(sos, worN=freqs, fs=1e4)[1]))


def test_elliptic_lowpass_is_scipys_design_at_unit_dc_gain():
    sos = elliptic_lowpass(6, 500.0, 0.01, 40.0, 1e4)
    ref = signal.ellip(6, 0.01, 40.0, 500.0, fs=1e4, output="sos")
    assert sos.shape == (3, 6)
    # Only the first numerator is scaled: the poles and zeros are scipy's.
    np.testing.assert_array_equal(sos[:, 3:], ref[:, 3:])
    np.testing.assert_array_equal(sos[1:], ref[1:])
    dc = np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1))
    assert dc == pytest.approx(1.0, abs=1e-14)
    # Even order: the passband (0..500 Hz) lies in [0, +ripple] dB after the scaling.
    passband = _db(sos, np.linspace(0.0, 500.0, 501))
    assert passband.min() > -1e-9 and passband.max() < 0.01 + 1e-6
    # At least 40 dB below the passband maximum from 690 Hz to the converters' Nyquist
    # frequency: the hold images near 1 kHz, where the Butterworth gives 24 dB.
    stop = _db(sos, np.linspace(690.0, 5000.0, 2000))
    assert stop.max() < passband.max() - 40.0 + 1e-6
    images = np.array([984.0, 1016.0])
    assert _db(butterworth_lowpass(4, 500.0, 1e4), images).max() > -25.0
    assert _db(sos, images).max() < -41.0


def test_elliptic_classmethod_sets_order_6_at_the_500_hz_edge():
    assert (ELLIP.filter_design, ELLIP.iir_order, ELLIP.passband) == ("elliptic", 6, 500.0)
    assert (ELLIP.passband_ripple_db, ELLIP.stopband_attenuation_db) == (0.01, 40.0)
    assert ELLIP.analog and SignalChainConfig().filter_design == "butterworth"
    assert SignalChainConfig.elliptic(iir_order=5).iir_order == 5
    want = elliptic_lowpass(6, 500.0, 0.01, 40.0, 1e4)
    for side in ("reconstruction", "anti_alias"):
        sf = stage_filter(ELLIP, side)
        np.testing.assert_array_equal(sf.digital_sos, want)
        assert sf.analog_sos.shape == (1, 6) and sf.sos.shape == (4, 6)
    # Delay: both digital filters, both analogue ones, DA latency and hold.
    analog = dc_group_delay(stage_filter(ELLIP, "anti_alias").analog_sos)
    budget = (2 * dc_group_delay(want) + 2 * analog + 1.5) / 10
    assert ELLIP.delay_samples() == pytest.approx(budget, rel=1e-12)
    assert ELLIP.delay_samples() == pytest.approx(2.04, abs=0.01)
    # The linear model's state-space form is the streamed filter (4 sections).
    x = np.random.default_rng(0).standard_normal((200, 2))
    sos = stage_filter(ELLIP, "reconstruction").sos
    _, y, _ = signal.dlsim((*sos_state_space(sos, 2), 1.0), x)
    np.testing.assert_allclose(y, signal.sosfilt(sos, x, axis=0), atol=1e-12)


def test_each_side_can_have_its_own_design():
    bw4 = butterworth_lowpass(4, 500.0, 1e4)
    el6 = elliptic_lowpass(6, 500.0, 0.01, 40.0, 1e4)
    aa_only = SignalChainConfig.elliptic(
        reconstruction_design="butterworth", reconstruction_order=4
    )
    recon_only = SignalChainConfig(reconstruction_design="elliptic", reconstruction_order=6)
    assert aa_only.side_design("anti_alias") == ("elliptic", 6)
    assert aa_only.side_design("reconstruction") == ("butterworth", 4)
    assert recon_only.side_design("reconstruction") == ("elliptic", 6)
    np.testing.assert_array_equal(stage_filter(aa_only, "reconstruction").digital_sos, bw4)
    np.testing.assert_array_equal(stage_filter(aa_only, "anti_alias").digital_sos, el6)
    np.testing.assert_array_equal(stage_filter(recon_only, "reconstruction").digital_sos, el6)
    np.testing.assert_array_equal(stage_filter(recon_only, "anti_alias").digital_sos, bw4)
    assert aa_only.delay_samples() == pytest.approx(recon_only.delay_samples(), rel=1e-12)
    # Unset, the reconstruction side follows filter_design and iir_order.
    assert ELLIP.side_design("reconstruction") == ("elliptic", 6)
    fir_recon = SignalChainConfig(reconstruction_design="fir")
    assert stage_filter(fir_recon, "reconstruction").fir.size == fir_recon.reconstruction_taps
    assert stage_filter(fir_recon, "reconstruction").digital_sos.size == 0
    with pytest.raises(KeyError, match="stage"):
        ELLIP.side_design("dac")
    # The new fields survive a record's JSON round trip (None and str | None included).
    for cfg in (aa_only, recon_only, ELLIP):
        assert from_plain(SignalChainConfig, json.loads(json.dumps(to_plain(cfg)))) == cfg


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"passband_ripple_db": 0.0}, "passband_ripple_db"),
        ({"passband_ripple_db": -0.1}, "passband_ripple_db"),
        ({"passband_ripple_db": math.nan}, "passband_ripple_db"),
        ({"passband_ripple_db": "0.01"}, "passband_ripple_db"),
        ({"stopband_attenuation_db": 0.0}, "stopband_attenuation_db"),
        ({"stopband_attenuation_db": math.inf}, "stopband_attenuation_db"),
        ({"stopband_attenuation_db": True}, "stopband_attenuation_db"),
        ({"passband_ripple_db": 40.0}, "passband_ripple_db"),
        ({"filter_design": "ellip"}, "filter_design"),
        ({"reconstruction_design": "ellip"}, "reconstruction_design"),
        ({"reconstruction_order": 0}, "reconstruction_order"),
        ({"reconstruction_order": 13}, "reconstruction_order"),
        ({"reconstruction_order": 4.0}, "reconstruction_order"),
        ({"iir_order": 13}, "iir_order"),
    ],
)
def test_config_rejects_bad_elliptic_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SignalChainConfig.elliptic(**kwargs)


def _readings(plant: Plant, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """Plant.run, Plant.step, and PlantBatch (default and reference paths) readings."""
    rec = plant.run(u, seed=5)
    run = np.hstack([rec.y_ref, rec.y_rov])
    steps = [plant.reset(seed=5)] + [plant.step(u[k]) for k in range(u.shape[0] - 1)]
    stepped = np.array([np.r_[s.y_ref, s.y_rov] for s in steps])
    batches = []
    for kwargs in ({}, {"_reference": True}):
        batch = plant.batch(2, **kwargs)
        got = [batch.reset([5, 5]).y.copy()]
        got += [batch.step(np.repeat(u[k][None], 2, axis=0)).y.copy() for k in range(len(u) - 1)]
        batches.append(np.array(got))
    return run, stepped, *batches


def test_plant_and_batch_read_alike_with_three_sections_a_side():
    """The batched and compiled chain paths run every section: bit for bit the plant's
    open-loop record, with noise, under white commands (3 elliptic sections per side,
    plus the analogue section)."""
    plant = Plant(chain=ELLIP, roving_position=9)
    batch = plant.batch(1)
    assert batch._acquisition._digital_sos.shape == (3, 6)
    assert batch._reconstruction._sos.shape == (4, 6)
    assert batch._acquisition._fused == chain_kernels.AVAILABLE
    rng = np.random.default_rng(0)
    u = np.column_stack([0.2 * rng.standard_normal((40, 3)), 5.0 * rng.standard_normal((40, 3))])
    run, stepped, fast, ref = _readings(plant, u)
    np.testing.assert_array_equal(stepped, run)
    for got in (fast, ref):
        for copy in range(2):
            np.testing.assert_array_equal(got[:, copy], run)
    # The filters matter: the Butterworth chain reads differently under the same drive.
    butter = Plant(roving_position=9).run(u, seed=5)
    assert np.abs(np.hstack([butter.y_ref, butter.y_rov]) - run).max() > 1e-3 * np.abs(run).max()
