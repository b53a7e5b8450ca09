"""The env replays a saved cold-plate noise model through the shaker feedforward (3-1)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy import signal
from test_envs_task import lowpass_feedforward

from cvip_sim.control.disturbances import COLD_PLATE_OUTPUTS, noise_model_statespace
from cvip_sim.control.feedforward import shaker_feedforward
from cvip_sim.control.ports import VOICE_COIL_NAMES
from cvip_sim.sim.linearize import linearize
from cvip_sim.sim.plant import Plant
from envs.disturbances import ShakerFeedforward, VoiceCoilNoise
from envs.isolation import IsolationEnv
from envs.task import stationary_power
from ident.envelope import PeriodicEnvelope
from ident.noise_model import NoiseModel, save_noise_model


def small_noise_model(sample_rate: float = 1000.0) -> NoiseModel:
    """A 3-state G_n (30 Hz low-pass per axis, 2 mm/s^2 per unit noise), uneven envelope."""
    pole = math.exp(-2 * math.pi * 30.0 / sample_rate)
    envelope = PeriodicEnvelope(
        coefficients=np.array([[1.0, 0.4j, 0.1], [0.9, 0.3, 0.0], [1.1, 0.0, 0.0]]),
        period=1.0 / 1.4,  # the pulse tube's 1.4 Hz
        orders=(3, 2, 1),
        vaf_validation=(90.0, 90.0, 90.0),
        normalised=False,
    )
    return NoiseModel(
        a=pole * np.eye(3),
        b=np.eye(3),
        c=2e-3 * (1 - pole) * np.eye(3),
        d=np.zeros((3, 3)),
        sample_rate=sample_rate,
        envelope=envelope,
        mixing=np.eye(3),
        id_order=3,
        singular_values=np.ones(3),
    )


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant()


def test_feedforward_uses_an_identified_envelope_and_its_mean_square():
    ff = lowpass_feedforward()
    envelope = small_noise_model().envelope
    gen = ShakerFeedforward(ff, burn_in=0.5, envelope_model=envelope)
    got = gen(np.random.default_rng(5), 1000, 1000.0)
    t = (np.arange(1500) - 500) / 1000.0
    s = np.random.default_rng(5).standard_normal((1500, 3)) * envelope(t)
    _, want, _ = signal.dlsim((ff.A, ff.B, ff.C, ff.D, 1e-3), s)
    np.testing.assert_allclose(got, want[500:], rtol=1e-12, atol=1e-15)
    # shaping() carries the envelope's RMS on each noise input: the exact reward scale.
    fine = np.linspace(0.0, envelope.period, 20_001)[:-1]
    rms = np.sqrt(np.mean(envelope(fine) ** 2, axis=0))
    _, b, _, d = gen.shaping(1000.0)
    np.testing.assert_allclose(b, np.asarray(ff.B) * rms, rtol=1e-12)
    np.testing.assert_allclose(d, np.asarray(ff.D) * rms, rtol=1e-12, atol=0)
    plain = ShakerFeedforward(ff, envelope=False, envelope_model=envelope)
    np.testing.assert_array_equal(plain.shaping(1000.0)[1], ff.B)
    with pytest.raises(ValueError, match="3 channels, the feedforward 2"):
        ShakerFeedforward(control.ss([], [], [], np.ones((3, 2)), 1e-3), envelope_model=envelope)
    with pytest.raises(TypeError, match="PeriodicEnvelope"):
        ShakerFeedforward(ff, envelope_model=np.ones(3))


@pytest.mark.slow
def test_env_loads_a_saved_noise_model_as_the_closed_loop_command_does(plant, tmp_path):
    model = small_noise_model()
    path = save_noise_model(model, tmp_path / "coldplate.npz")
    env = IsolationEnv(plant=plant, noise_model=path, duration=0.3)
    dist = env.core.disturbance
    assert isinstance(dist, ShakerFeedforward) and dist.envelope
    np.testing.assert_array_equal(dist.envelope_model.coefficients, model.envelope.coefficients)
    assert dist.limit == env.core.coil_limit
    # C_vc is the synthesis of `cvip-sim closed-loop --noise-model` (Eq. 3-2).
    lin = linearize(plant, outputs=list(COLD_PLATE_OUTPUTS))
    want = shaker_feedforward(
        lin,
        noise_model_statespace(model, 1000.0),
        u=list(VOICE_COIL_NAMES),
        y=list(COLD_PLATE_OUTPUTS),
    )
    z = np.exp(2j * np.pi * np.array([2.0, 16.0, 50.0, 200.0]) * 1e-3)
    np.testing.assert_allclose(dist.feedforward(z), want(z), rtol=1e-8, atol=1e-12)
    assert list(dist.feedforward.output_labels) == list(VOICE_COIL_NAMES)
    exact = stationary_power(plant, dist.shaping(1000.0), env.core.weighting)
    assert env.reward_scale == pytest.approx(exact, rel=1e-12)
    # The episode is the feedforward's record from the episode seed; the table moves.
    env.reset(seed=2)
    first = env.disturbance_record.copy()
    for _ in range(300):
        _, r, term, _, info = env.step(np.zeros(3))
        assert not term and r <= 0.0
    assert np.std(first) > 0 and np.max(np.abs(info["table_acc"])) > 0
    env.reset(seed=2)
    np.testing.assert_array_equal(env.disturbance_record, first)
    # The model object works as well as its file.
    from_model = ShakerFeedforward.from_noise_model(plant, model, limit=env.core.coil_limit)
    np.testing.assert_allclose(from_model.feedforward(z), dist.feedforward(z), rtol=1e-8)


def test_bad_noise_models_raise_clearly(plant, tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        IsolationEnv(plant=plant, noise_model=tmp_path / "missing.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a readable noise-model file"):
        IsolationEnv(plant=plant, noise_model=corrupt)
    with pytest.raises(TypeError, match="noise_model must be a path"):
        IsolationEnv(plant=plant, noise_model=42)
    fast = save_noise_model(small_noise_model(5000.0), tmp_path / "fast.npz")
    with pytest.raises(ValueError, match="noise model is at 5000 Hz but the loop runs at 1000"):
        IsolationEnv(plant=plant, noise_model=fast)
    with pytest.raises(ValueError, match="not both"):
        IsolationEnv(plant=plant, noise_model=small_noise_model(), disturbance=VoiceCoilNoise())
