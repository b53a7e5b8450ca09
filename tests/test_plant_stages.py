"""Each signal-chain stage, switched on and off inside the plant."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cvip_sim.sim.params import ChargeAmplifierParams, PlatformParams
from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import SignalChainConfig, stage_filter


def _drive(n: int = 200) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.column_stack([0.2 * rng.standard_normal((n, 3)), 5 * rng.standard_normal((n, 3))])


def test_noise_off_is_deterministic_and_noise_on_has_its_density():
    u = np.zeros((3000, 6))
    quiet = Plant(chain=SignalChainConfig(noise=False, quantisation=False))
    np.testing.assert_array_equal(quiet.run(u, seed=1).y_ref, quiet.run(u, seed=2).y_ref)
    noisy = Plant(chain=SignalChainConfig(quantisation=False))
    rest = noisy.run(u, seed=1).y_ref
    acc = noisy.params.accelerometer
    h = noisy.chain
    # The noise enters after the analogue filter: only the digital anti-alias filter
    # (FIR taps, then sections) shapes it; its power gain is the pulse response's energy.
    digital = stage_filter(h, "anti_alias")
    pulse = np.zeros(4000)
    pulse[0] = 1.0
    taps = np.convolve(digital.fir, pulse)[: pulse.size]
    if digital.digital_sos.size:
        taps = signal.sosfilt(digital.digital_sos, taps)
    expected = acc.noise_density * np.sqrt(h.converter_rate / 2) * np.sqrt(np.sum(taps**2))
    assert np.std(rest[:, 3]) == pytest.approx(expected, rel=0.1)
    assert np.std(rest[:, 0]) > 0


def test_quantisation_step_visible_in_the_readings():
    cfg = SignalChainConfig(noise=False, anti_alias=False)
    plant = Plant(chain=cfg)
    y = plant.run(_drive()).y_ref
    lsb = plant.channels[3].lsb
    assert lsb == pytest.approx(cfg.adc_lsb_volts * 9.80665)
    steps = y[:, 3:] / lsb
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    fine = Plant(chain=cfg.without("quantisation")).run(_drive()).y_ref
    assert np.abs(fine[:, 3:] / lsb - np.round(fine[:, 3:] / lsb)).max() > 0.1
    assert np.abs(fine - y).max() <= 0.5 * max(lsb, plant.channels[0].lsb) + 1e-12


def test_adc_range_clips_and_counts():
    # A +-10 mV amplifier swing: the piezo readings of a modest drive exceed it.
    params = PlatformParams(charge_amplifier=ChargeAmplifierParams(output_range=0.01))
    # Without the anti-alias filter the readings are the clipped converter samples (the
    # FIR's negative taps may overshoot a clipped signal slightly).
    cfg = SignalChainConfig(noise=False, anti_alias=False)
    u = _drive(300)
    rec = Plant(params, chain=cfg).run(u)
    assert np.abs(rec.y_ref[:, :3]).max() <= 0.01 + 1e-12
    assert sum(rec.clipped[f"piezo_{i}"] for i in (1, 2, 3)) > 0
    assert rec.clipped["acc_1_z"] == 0
    free = Plant(params, chain=cfg.without("adc_range")).run(u)
    assert all(n == 0 for n in free.clipped.values())
    assert np.abs(free.y_ref[:, :3]).max() > 0.01


def test_filters_switch_off():
    u = _drive()
    base = SignalChainConfig(noise=False, quantisation=False)
    full = Plant(chain=base).run(u).y_ref
    for stage in ("reconstruction", "anti_alias"):
        other = Plant(chain=base.without(stage)).run(u).y_ref
        assert np.abs(other - full).max() > 1e-3 * np.abs(full).max(), stage
