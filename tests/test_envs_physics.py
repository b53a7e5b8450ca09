"""envs.physics.PlantBatch: the plant's numbers bit for bit, on both physics paths."""

from __future__ import annotations

import numpy as np
import pytest

from cvip_sim.plant import Plant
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


def test_reconstruction_matrix_reproduces_the_fir(plant):
    from cvip_sim.signal_chain import ReconstructionStage

    g = reconstruction_matrix(plant.chain)
    u = inputs(8, 5)
    w = ReconstructionStage(plant.chain, np.zeros(6)).process(u).reshape(8, -1, 6)
    _r, nc = g.shape
    for k in range(nc, 8):
        expected = sum(g[:, c, None] * u[k - c][None] for c in range(nc))
        np.testing.assert_allclose(w[k], expected, rtol=0, atol=1e-12)
    # no command sequence in [-1, 1] drives the output beyond the peak gain
    assert np.max(np.abs(g).sum(axis=1)) == pytest.approx(1.217, abs=0.01)


def test_rejects_bad_arguments(plant):
    with pytest.raises(ValueError, match="n must be"):
        PlantBatch(plant, 0)


def test_rejects_a_chain_it_does_not_reproduce():
    from cvip_sim.signal_chain import SignalChainConfig

    if not hasattr(SignalChainConfig, "butterworth"):
        pytest.skip("this signal chain has no Butterworth design")
    with pytest.raises(ValueError, match="filter_design='butterworth'"):
        PlantBatch(Plant(chain=SignalChainConfig.butterworth()))
