"""The Butterworth (IIR) design of the chain, the default: attenuation, passband, delay."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cvip_sim.sim.chain_filters import butterworth_lowpass, dc_group_delay, sos_state_space
from cvip_sim.sim.chain_stages import AcquisitionStage, ReconstructionStage, StreamingSos
from cvip_sim.sim.signal_chain import ChannelSpec, SignalChainConfig, stage_filter

BUTTER = SignalChainConfig.butterworth()
DIGITAL = SignalChainConfig(analog=False)  # the digital Butterworths alone
ACC = ChannelSpec("acc_1_z", "m/s^2", noise_density=1e-3, full_scale=50.0, lsb=100.0 / 2**16)
PIEZO = ChannelSpec("piezo_1", "V", gain=2e-3, highpass=0.5, noise_density=1e-4,
                    full_scale=10.0, lsb=20.0 / 2**16)  # fmt: skip


def _path_db(config: SignalChainConfig, freqs: np.ndarray) -> np.ndarray:
    rate = config.converter_rate
    h = stage_filter(config, "reconstruction").frequency_response(freqs, rate)
    h = h * stage_filter(config, "anti_alias").frequency_response(freqs, rate)
    return 20 * np.log10(np.abs(h))


def test_default_is_the_butterworth_chain():
    assert SignalChainConfig() == BUTTER
    assert BUTTER.filter_design == "butterworth" and BUTTER.analog


def test_path_suppresses_the_stack_modes_by_50_db():
    """Payload twist / lowest stack mode at 1246 Hz and every stack mode up to 2.4 kHz."""
    freqs = np.linspace(1246.0, BUTTER.converter_rate / 2 - 1, 400)
    assert _path_db(BUTTER, freqs).max() < -50.0
    # Without the analogue filters the digital Butterworths alone still give > 60 dB ...
    assert _path_db(DIGITAL, freqs).max() < -60.0
    # ... where the FIR design leaves the stack modes 28 dB down (the defect).
    assert _path_db(SignalChainConfig.fir(), np.array([1246.0])).max() > -30.0


def test_passband_flat_to_200_hz_and_corner_at_the_passband():
    freqs = np.linspace(0.1, 200.0, 200)
    path = _path_db(BUTTER, freqs)
    assert np.abs(path).max() < 0.05
    one = stage_filter(BUTTER, "anti_alias")
    corner = 20 * np.log10(abs(one.frequency_response(np.array([500.0]), 1e4)[0]))
    assert corner == pytest.approx(-3.0, abs=0.1)  # Butterworth corner + 2 kHz analogue
    sos = butterworth_lowpass(4, 500.0, 1e4)
    dc = np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1))
    assert dc == pytest.approx(1.0, abs=1e-14)


def test_delay_budget_is_about_two_control_samples():
    assert BUTTER.delay_samples() == pytest.approx(1.99, abs=0.01)
    # The analogue filters add 0.97 converter samples each.
    assert BUTTER.delay_samples() - DIGITAL.delay_samples() == pytest.approx(0.2, abs=0.01)
    assert SignalChainConfig.fir().delay_samples() == pytest.approx(1.95)  # FIR unchanged
    sos = butterworth_lowpass(4, 500.0, 1e4)
    _, gd = signal.group_delay(signal.sos2tf(sos), w=[1e-3], fs=1e4)
    assert dc_group_delay(sos) == pytest.approx(gd[0], rel=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"filter_design": "butterwoth"}, "filter_design"),
        ({"iir_order": 0}, "iir_order"),
        ({"analog_order": 2.0}, "analog_order"),
        ({"analog_corner": 6000.0}, "analog_corner"),
        ({"analog_corner": -1.0}, "analog_corner"),
    ],
)
def test_config_rejects_bad_filter_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SignalChainConfig(**kwargs)
    with pytest.raises(TypeError, match="analog"):
        SignalChainConfig(analog=1)
    with pytest.raises(KeyError, match="stage"):
        stage_filter(BUTTER, "antialias")


def test_switches_remove_the_iir_filters():
    assert SignalChainConfig.ideal(filter_design="butterworth").delay_samples() == 0.1
    off = BUTTER.without("analog")
    assert stage_filter(off, "anti_alias").analog_sos.size == 0
    assert stage_filter(BUTTER.without("anti_alias"), "anti_alias").digital_sos.size == 0
    assert stage_filter(BUTTER, "reconstruction").fir.tolist() == [1.0]


def test_streaming_sos_matches_sosfilt_bit_for_bit_whatever_the_split():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((203, 3))
    sos = stage_filter(BUTTER, "anti_alias").sos
    full = StreamingSos(sos, np.zeros(3))(x)
    np.testing.assert_array_equal(full, signal.sosfilt(sos, x, axis=0))
    iir = StreamingSos(sos, np.zeros(3))
    split = np.vstack([iir(x[:7]), iir(x[7:8]), iir(x[8:])])
    np.testing.assert_array_equal(split, full)
    np.testing.assert_array_equal(StreamingSos(sos, np.zeros(3))(x, 3, 10), full[3::10])
    # Steady state at the initial value: a constant passes unchanged.
    const = StreamingSos(sos, np.array([9.81, -2.0]))(np.tile([9.81, -2.0], (50, 1)))
    np.testing.assert_allclose(const, np.tile([9.81, -2.0], (50, 1)), rtol=1e-13)


def test_sos_state_space_matches_the_filter():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((300, 2))
    sf = stage_filter(BUTTER, "anti_alias")
    a, b, c, d = sos_state_space(sf.sos, 2)
    assert a.shape == (2 * 2 * sf.sos.shape[0],) * 2
    _, y, _ = signal.dlsim((a, b, c, d, 1.0), x)
    np.testing.assert_allclose(y, signal.sosfilt(sf.sos, x, axis=0), atol=1e-12)
    fir = stage_filter(SignalChainConfig.fir(analog=True), "anti_alias")  # FIR + analogue
    a, b, c, d = fir.state_space(2)
    _, y, _ = signal.dlsim((a, b, c, d, 1.0), x)
    want = signal.sosfilt(fir.sos, signal.lfilter(fir.fir, [1.0], x, axis=0), axis=0)
    np.testing.assert_allclose(y, want, atol=1e-12)


def test_iir_stages_stream_bit_for_bit_like_one_call():
    rng = np.random.default_rng(3)
    u = rng.standard_normal((50, 6))
    whole = ReconstructionStage(BUTTER, np.zeros(6)).process(u)
    stage = ReconstructionStage(BUTTER, np.zeros(6))
    parts = np.vstack([stage.process(u[k : k + 1]) for k in range(50)])
    np.testing.assert_array_equal(parts, whole)
    sf = stage_filter(BUTTER, "reconstruction")
    np.testing.assert_allclose(whole, signal.sosfilt(sf.sos, np.repeat(u, 10, axis=0), axis=0))

    x = np.column_stack([9.81 + rng.standard_normal(400), 300.0 + rng.standard_normal(400)])

    def acq() -> AcquisitionStage:
        return AcquisitionStage(BUTTER, [ACC, PIEZO], x[0], np.random.default_rng(7))

    one = acq().process(x)
    st = acq()
    blocks = [st.process(x[:1])] + [st.process(x[k - 9 : k + 1]) for k in range(10, 400, 10)]
    np.testing.assert_array_equal(np.vstack(blocks), one)


def test_acquisition_puts_the_analogue_filter_before_the_converter_noise():
    """The ADC noise is filtered by the digital filter only, not by the analogue one."""
    cfg = SignalChainConfig.butterworth(quantisation=False, analog_corner=600.0)
    x = np.tile([9.81, 300.0], (100_000, 1))
    st = AcquisitionStage(cfg, [ACC, PIEZO], x[0], np.random.default_rng(0))
    noisy = st.process(x)
    digital = stage_filter(cfg, "anti_alias").digital_sos
    # Noise power through the digital filter alone: sum of its impulse response squared.
    imp = signal.sosfilt(digital, np.r_[1.0, np.zeros(4000)])
    expected = ACC.noise_density * np.sqrt(5e3) * np.sqrt(np.sum(imp**2))
    assert np.std(noisy[:, 0]) == pytest.approx(expected, rel=0.03)
    # At rest without noise the readings are the static value (gravity, blocked preload).
    quiet = AcquisitionStage(cfg.without("noise"), [ACC, PIEZO], x[0], np.random.default_rng(0))
    out = quiet.process(x[:200])
    np.testing.assert_allclose(out[:, 0], 9.81, rtol=1e-12)
    np.testing.assert_allclose(out[:, 1], 0.0, atol=1e-12)


def test_analogue_filter_alone_smooths_the_command_and_counts_the_hold():
    cfg = SignalChainConfig.fir(reconstruction=False, analog=True)
    # Analogue filters (0.97 converter samples each), DA latency 1, DA hold 0.5, FIR 10.
    analog = dc_group_delay(stage_filter(cfg, "reconstruction").analog_sos)
    assert analog == pytest.approx(0.973, abs=1e-3)
    assert cfg.delay_samples() == pytest.approx((2 * analog + 1.0 + 0.5 + 10.0) / 10)
    w = ReconstructionStage(cfg, np.zeros(1)).process(np.ones((3, 1)))
    assert 0.0 < w[0, 0] < 1.0 and w[-1, 0] == pytest.approx(1.0, abs=0.05)
