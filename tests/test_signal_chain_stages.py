"""The signal-chain stages on their own: filters, switches, streaming state, noise.

The stages are checked on the FIR chain (:meth:`SignalChainConfig.fir`, no analogue
filters), whose plain-sampling and hold switches give exact expected values; the default
Butterworth chain's filters are checked in tests/test_signal_chain_iir.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from cvip_sim.sim.chain_filters import (
    charge_amplifier_coefficients,
    fir_lowpass,
    fir_state_space,
    highpass_state_space,
)
from cvip_sim.sim.chain_stages import AcquisitionStage, ReconstructionStage, quantise
from cvip_sim.sim.signal_chain import ChannelSpec, SignalChainConfig

ACC = ChannelSpec("acc_1_z", "m/s^2", noise_density=1e-3, full_scale=50.0, lsb=100.0 / 2**16)
PIEZO = ChannelSpec("piezo_1", "V", gain=2e-3, highpass=0.5, noise_density=1e-4,
                    full_scale=10.0, lsb=20.0 / 2**16)  # fmt: skip


def _stage(config: SignalChainConfig, initial=(9.81, 300.0), seed: int = 0) -> AcquisitionStage:
    return AcquisitionStage(config, [ACC, PIEZO], np.array(initial), np.random.default_rng(seed))


def test_default_delay_is_about_two_control_samples():
    assert SignalChainConfig().delay_samples() == pytest.approx(1.99, abs=0.005)
    assert SignalChainConfig.fir().delay_samples() == pytest.approx(1.95)
    assert SignalChainConfig.ideal().delay_samples() == pytest.approx(0.1)
    assert SignalChainConfig.fir().decimation == 10


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"converter_rate": 10500.0}, "integer multiple"),
        ({"anti_alias_taps": 16}, "anti_alias_taps"),
        ({"reconstruction_taps": 0}, "reconstruction_taps"),
        ({"passband": 2000.0}, "passband < stopband"),
        ({"stopband": 6000.0}, "passband < stopband"),
        ({"control_rate": float("nan")}, "control_rate"),
    ],
)
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SignalChainConfig.fir(**kwargs)


def test_config_switch_must_be_bool_and_known():
    with pytest.raises(TypeError, match="noise"):
        SignalChainConfig.fir(noise="yes")
    with pytest.raises(KeyError, match="nosie"):
        SignalChainConfig.fir().without("nosie")
    off = SignalChainConfig.fir().without("noise", "quantisation")
    assert not off.noise and not off.quantisation and off.anti_alias


def test_channel_spec_validation():
    with pytest.raises(ValueError, match="lsb"):
        ChannelSpec("a", "V", lsb=-1.0)
    with pytest.raises(ValueError, match="full_scale"):
        ChannelSpec("a", "V", full_scale=0.0)
    with pytest.raises(ValueError, match="adc_bits"):
        SignalChainConfig.fir(adc_bits=0)
    assert SignalChainConfig.fir().adc_lsb_volts == pytest.approx(20 / 2**16)


def test_fir_unit_dc_gain_linear_phase_and_attenuation():
    h = fir_lowpass(17, 500.0, 1500.0, 1e4)
    assert h.sum() == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(h, h[::-1], atol=1e-15)
    _, resp = signal.freqz(h, worN=[400.0, 2000.0], fs=1e4)
    assert abs(resp[0]) > 0.95  # flat passband
    assert 20 * np.log10(abs(resp[1])) < -40  # the 2 kHz region is rejected


def test_reconstruction_streams_like_one_call_and_is_off_switchable():
    rng = np.random.default_rng(3)
    u = rng.standard_normal((50, 6))
    whole = ReconstructionStage(SignalChainConfig.fir(), np.zeros(6)).process(u)
    stage = ReconstructionStage(SignalChainConfig.fir(), np.zeros(6))
    parts = np.vstack([stage.process(u[k : k + 1]) for k in range(50)])
    np.testing.assert_allclose(parts, whole, rtol=1e-12, atol=1e-15)
    assert whole.shape == (500, 6)
    held = ReconstructionStage(SignalChainConfig.fir(reconstruction=False), np.zeros(6)).process(u)
    np.testing.assert_array_equal(held, np.repeat(u, 10, axis=0))
    assert not np.allclose(whole, held)


def test_reconstruction_starts_in_steady_state_and_rejects_bad_shape():
    stage = ReconstructionStage(SignalChainConfig.fir(), np.full(6, 0.3))
    np.testing.assert_allclose(stage.process(np.full((3, 6), 0.3)), 0.3, rtol=1e-12)
    with pytest.raises(ValueError, match=r"\(n, 6\)"):
        stage.process(np.zeros((3, 5)))


def test_acquisition_noise_is_seeded_and_independent_of_chunking():
    x = np.tile([9.81, 300.0], (400, 1))
    one = _stage(SignalChainConfig.fir(), seed=7).process(x)
    stage = _stage(SignalChainConfig.fir(), seed=7)
    parts = np.vstack([stage.process(x[k : k + 10]) for k in range(0, 400, 10)])
    np.testing.assert_allclose(parts, one, rtol=1e-12, atol=1e-15)
    # The closed-loop pattern: the sample at t_0 alone, then blocks ending on t_k.
    stage = _stage(SignalChainConfig.fir(), seed=7)
    blocks = [stage.process(x[:1])] + [stage.process(x[k - 9 : k + 1]) for k in range(10, 400, 10)]
    assert all(b.shape == (1, 2) for b in blocks)
    np.testing.assert_allclose(np.vstack(blocks), one, rtol=1e-12, atol=1e-15)
    other = _stage(SignalChainConfig.fir(), seed=8).process(x)
    assert not np.array_equal(one, other)


def test_noise_switch_and_noise_level():
    x = np.tile([9.81, 300.0], (200_000, 1))
    quiet = _stage(SignalChainConfig.fir(quantisation=False, noise=False)).process(x)
    np.testing.assert_allclose(quiet[:, 0], 9.81, rtol=1e-12)
    np.testing.assert_allclose(quiet[:, 1], 0.0, atol=1e-12)  # preload blocked
    cfg = SignalChainConfig.fir(quantisation=False)
    noisy = _stage(cfg).process(x)
    h = fir_lowpass(cfg.anti_alias_taps, cfg.passband, cfg.stopband, cfg.converter_rate)
    expected = ACC.noise_density * math.sqrt(5e3) * math.sqrt(np.sum(h**2))
    assert np.std(noisy[:, 0]) == pytest.approx(expected, rel=0.03)


def test_quantisation_step_visible_and_switchable():
    cfg = SignalChainConfig.fir(noise=False, anti_alias=False)
    ramp = np.column_stack([np.linspace(9.8, 9.81, 1000), np.full(1000, 300.0)])
    out = _stage(cfg).process(ramp)[:, 0]
    steps = out / ACC.lsb
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.unique(out).size > 3
    raw = _stage(cfg.without("quantisation")).process(ramp)[:, 0]
    np.testing.assert_array_equal(raw, ramp[::10, 0])
    assert np.max(np.abs(out - raw)) <= ACC.lsb / 2 + 1e-15
    # With the anti-alias filter a constant input reads the rounded value exactly.
    const = _stage(SignalChainConfig.fir(noise=False), initial=(9.81, 300.0)).process(
        np.tile([9.81, 300.0], (100, 1))
    )[:, 0]
    np.testing.assert_allclose(const, quantise(np.array(9.81), ACC.lsb), rtol=1e-12)
    assert const[0] != pytest.approx(9.81, abs=1e-6)


def test_adc_range_clips_and_counts():
    cfg = SignalChainConfig.fir(noise=False, anti_alias=False, quantisation=False)
    x = np.column_stack([np.r_[np.zeros(10), np.full(10, 80.0)], np.full(20, 300.0)])
    stage = _stage(cfg, initial=(0.0, 300.0))
    out = stage.process(x)
    assert out[1, 0] == 50.0
    assert stage.clipped.tolist() == [10, 0]
    stage = _stage(cfg.without("adc_range"), initial=(0.0, 300.0))
    assert stage.process(x)[1, 0] == 80.0


def test_charge_amplifier_blocks_dc_with_its_corner():
    fs, fc = 1e4, 0.5
    cfg = SignalChainConfig.fir(noise=False, quantisation=False, anti_alias=False)
    stage = _stage(cfg, initial=(0.0, 300.0))
    n = 20_000
    x = np.column_stack([np.zeros(n), np.full(n, 310.0)])  # +10 N step at t = 0
    out = stage.process(x)[:, 1]
    t = np.arange(out.size) / 1e3
    expected = PIEZO.gain * 10.0 * np.exp(-2 * np.pi * fc * t)
    np.testing.assert_allclose(out, expected, rtol=2e-3, atol=1e-9)
    b, _ = charge_amplifier_coefficients(fc, fs)
    assert b.sum() == pytest.approx(0.0, abs=1e-15)
    ideal = _stage(cfg.without("charge_amplifier"), initial=(0.0, 300.0)).process(x)[:, 1]
    np.testing.assert_allclose(ideal, PIEZO.gain * 310.0, rtol=1e-12)


def test_acquisition_rejects_bad_blocks_and_rng():
    stage = _stage(SignalChainConfig.fir())
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        stage.process(np.zeros((10, 3)))
    with pytest.raises(TypeError, match="rng"):
        AcquisitionStage(SignalChainConfig.fir(), [ACC], np.zeros(1), 0)


def test_state_space_forms_match_the_filters():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((300, 2))
    h = fir_lowpass(13, 500.0, 1500.0, 1e4)
    a, b, c, d = fir_state_space(h, 2)
    _, y_ss, _ = signal.dlsim((a, b, c, d, 1.0), x)
    np.testing.assert_allclose(y_ss, signal.lfilter(h, [1.0], x, axis=0), atol=1e-12)
    bh, ah = charge_amplifier_coefficients(0.3, 1e4)
    a1, b1, c1, d1 = highpass_state_space(bh, ah)
    _, y_hp, _ = signal.dlsim((a1, b1, c1, d1, 1.0), x[:, 0])
    np.testing.assert_allclose(y_hp[:, 0], signal.lfilter(bh, ah, x[:, 0]), atol=1e-12)


def test_streaming_fir_matches_lfilter_and_is_split_invariant():
    from cvip_sim.sim.chain_stages import StreamingFir

    rng = np.random.default_rng(1)
    x = rng.standard_normal((203, 3))
    h = fir_lowpass(21, 500.0, 1500.0, 1e4)
    full = StreamingFir(h, np.zeros(3))(x)
    np.testing.assert_allclose(full, signal.lfilter(h, [1.0], x, axis=0), atol=1e-14)
    fir = StreamingFir(h, np.zeros(3))
    split = np.vstack([fir(x[:7]), fir(x[7:8]), fir(x[8:])])
    np.testing.assert_array_equal(split, full)  # bit for bit
    fir = StreamingFir(h, np.zeros(3))
    np.testing.assert_array_equal(fir(x, 3, 10), full[3::10])
