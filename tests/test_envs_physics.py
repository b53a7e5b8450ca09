"""envs.physics.PlantBatch: the plant's numbers bit for bit, on both physics paths."""

from __future__ import annotations

import numpy as np
import pytest

from cvip_sim.sim.chain_stages import ReconstructionStage
from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import SignalChainConfig
from envs.physics import PlantBatch, reconstruction_matrix


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant()


def inputs(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = np.zeros((n, 6))
    u[:, :3] = np.clip(0.3 * rng.standard_normal((n, 3)), -1.5, 1.5)
    u[:, 3:] = np.clip(10 * rng.standard_normal((n, 3)), -40, 40)
    return u


@pytest.mark.parametrize("use_rollout", [False, True])
def test_batch_equals_plant_step_and_run_bit_for_bit(plant, use_rollout):
    steps = 60
    u = inputs(steps, 3)
    rec = plant.run(u, seed=9)
    batch = PlantBatch(plant, 2, use_rollout=use_rollout)
    first = batch.reset([9, 10])
    ys, pois, qpos = [first.y.copy()], [first.poi_acc.copy()], [batch.qpos.copy()]
    for k in range(steps - 1):
        res = batch.step(np.repeat(u[k][None], 2, axis=0))
        assert not res.diverged.any()
        ys.append(res.y.copy())
        pois.append(res.poi_acc.copy())
        qpos.append(batch.qpos.copy())
    ys, pois, qpos = np.array(ys), np.array(pois), np.array(qpos)
    np.testing.assert_array_equal(ys[:, 0], np.concatenate([rec.y_ref, rec.y_rov], axis=1))
    np.testing.assert_array_equal(pois[:, 0], rec.poi_acc)
    np.testing.assert_array_equal(qpos[:, 0], rec.qpos)
    assert not np.array_equal(ys[:, 1], ys[:, 0])  # another noise seed
    np.testing.assert_array_equal(pois[:, 1], pois[:, 0])  # same physics


CHAINS = {
    "fir+analog": SignalChainConfig.fir(analog=True),
    "butterworth": SignalChainConfig.butterworth(),
    "butterworth-digital": SignalChainConfig.butterworth(analog=False),
}


@pytest.mark.parametrize("use_rollout", [False, True])
@pytest.mark.parametrize("name", list(CHAINS))
def test_iir_and_analog_chains_batch_equals_plant_bit_for_bit(name, use_rollout):
    plant = Plant(chain=CHAINS[name])
    steps = 40
    u = inputs(steps, 6)
    rec = plant.run(u, seed=2)
    stepped = [plant.reset(seed=2)] + [plant.step(u[k]) for k in range(steps - 1)]
    batch = plant.batch(2, use_rollout=use_rollout)
    first = batch.reset([2, 2])
    ys, pois = [first.y.copy()], [first.poi_acc.copy()]
    for k in range(steps - 1):
        res = batch.step(np.repeat(u[k][None], 2, axis=0))
        ys.append(res.y.copy())
        pois.append(res.poi_acc.copy())
    ys, pois = np.array(ys), np.array(pois)
    want = np.concatenate([rec.y_ref, rec.y_rov], axis=1)
    np.testing.assert_array_equal(np.array([s.y_ref for s in stepped]), rec.y_ref)
    np.testing.assert_array_equal(np.array([s.poi_acc for s in stepped]), rec.poi_acc)
    for copy in (0, 1):
        np.testing.assert_array_equal(ys[:, copy], want)
        np.testing.assert_array_equal(pois[:, copy], rec.poi_acc)


def test_fast_loop_traced_loop_and_rollout_agree_bit_for_bit(plant):
    """The per-period gathers of the one-step-per-sample loop change no bit, partial
    resets included."""
    u = inputs(40, 8)
    paths = {
        "fast": PlantBatch(plant, 2, use_rollout=False),
        "traced": PlantBatch(plant, 2, use_rollout=False, trace=True),
        "rollout": PlantBatch(plant, 2, use_rollout=True),
    }
    assert paths["fast"]._fast_loop and not paths["traced"]._fast_loop
    out = {name: [] for name in paths}
    for name, batch in paths.items():
        batch.reset([5, 6])
        for k in range(40):
            if k == 25:
                batch.reset([7], index=[1])
            res = batch.step(np.stack([u[k], u[39 - k]]))
            out[name].append(np.concatenate([res.y, res.poi_acc, res.sensordata], axis=1))
    for name in ("traced", "rollout"):
        np.testing.assert_array_equal(np.array(out[name]), np.array(out["fast"]))


def test_partial_reset_keeps_other_copies(plant):
    batch = PlantBatch(plant, 2, use_rollout=True)
    u = inputs(20, 4)
    batch.reset([1, 2])
    for k in range(10):
        batch.step(np.repeat(u[k][None], 2, axis=0))
    q1 = batch.qpos[1].copy()
    res = batch.reset([1], index=[0])
    assert res.y.shape == (1, batch.p)
    np.testing.assert_array_equal(batch.qpos[0], batch.qpos_eq)
    np.testing.assert_array_equal(batch.qpos[1], q1)
    assert batch.k.tolist() == [0, 10]
    with pytest.raises(ValueError, match="seeds"):
        batch.reset([1, 2], index=[0])
    with pytest.raises(ValueError, match="distinct"):
        batch.reset([1, 2], index=[0, 0])


@pytest.mark.parametrize(
    "chain", [SignalChainConfig.fir(), *CHAINS.values()], ids=["fir", *CHAINS]
)
def test_reconstruction_matrix_reproduces_the_stage(chain):
    g = reconstruction_matrix(chain)
    _r, nc = g.shape
    n = nc + 8
    u = inputs(n, 5)
    w = ReconstructionStage(chain, np.zeros(6)).process(u).reshape(n, -1, 6)
    for k in range(nc, n):
        expected = sum(g[:, c, None] * u[k - c][None] for c in range(nc))
        np.testing.assert_allclose(w[k], expected, rtol=0, atol=1e-11)
    # no command sequence in [-1, 1] drives the output beyond the peak gain
    if chain == SignalChainConfig.fir():
        assert np.max(np.abs(g).sum(axis=1)) == pytest.approx(1.217, abs=0.01)
        assert nc == 3  # exact and finite for the FIR
    if chain == SignalChainConfig():  # the default: Butterworth + analogue, more overshoot
        assert np.max(np.abs(g).sum(axis=1)) == pytest.approx(1.304, abs=0.01)


def test_rejects_bad_arguments(plant):
    with pytest.raises(ValueError, match="n must be"):
        PlantBatch(plant, 0)
    with pytest.raises(ValueError, match="tol"):
        reconstruction_matrix(plant.chain, tol=0.0)
    with pytest.raises(TypeError, match="SignalChainConfig"):
        reconstruction_matrix({"decimation": 10})


def test_env_steps_behind_the_butterworth_chain():
    from envs.isolation import IsolationEnv

    plant = Plant(chain=SignalChainConfig.butterworth())
    env = IsolationEnv(plant=plant, duration=0.05)  # calibrates on the IIR chain
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for _ in range(20):
        obs, reward, term, _, _ = env.step(env.action_space.sample())
        assert np.isfinite(reward) and not term
        assert env.observation_space.contains(obs)
    # The env's physics is the plant's: its first readings are Plant.reset's.
    np.testing.assert_array_equal(
        env.unwrapped.core.physics.reset([3]).y[0, :6], plant.reset(seed=3).y_ref
    )
