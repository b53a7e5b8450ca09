"""The fast path of the envs (issue 18, item 4) against the per-substep reference path.

The default :class:`cvip_sim.sim.batch.PlantBatch` steps the physics with one
``mujoco.rollout`` call per control period (any number of copies) and runs the chain's
IIR filters through the numba kernels of :mod:`cvip_sim.sim.chain_kernels` where numba
is installed; ``_reference=True`` keeps the per-substep Python loop and scipy's kernels.
Both run here on the same (current) physics, so the comparison holds whatever the
model's defaults are: observations, rewards and info must be identical, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cvip_sim.sim import batch_chain, chain_kernels
from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import SignalChainConfig
from envs.isolation import IsolationEnv
from envs.physics import ROLLOUT_MIN_COPIES, PlantBatch
from envs.vector import IsolationVectorEnv


def _trajectory(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [("obs", obs)]
    for a in actions:
        obs, reward, term, trunc, info = env.step(a)
        out.append(("step", obs, reward, term, trunc, info))
        if (np.ndim(term) == 0 and (term or trunc)) or np.any(term) or np.any(trunc):
            break
    return out


def _assert_same(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g[1], w[1])
        if g[0] == "step":
            assert g[2:5] == w[2:5] or all(
                np.array_equal(a, b) for a, b in zip(g[2:5], w[2:5], strict=True)
            )
            assert g[5].keys() == w[5].keys()
            for key in g[5]:
                np.testing.assert_array_equal(g[5][key], w[5][key], err_msg=key)


@pytest.mark.parametrize(
    ("chain", "observation"),
    [(None, "piezo"), (None, "full"), (SignalChainConfig.fir(analog=True), "piezo_triad")],
)
def test_single_env_fast_path_equals_reference_bit_for_bit(chain, observation):
    plant = Plant() if chain is None else Plant(chain=chain)
    fast = IsolationEnv(plant=plant, observation=observation, duration=0.12, reward_scale=1.0)
    ref = IsolationEnv(plant=plant, observation=observation, duration=0.12, reward_scale=1.0)
    ref.core.physics = PlantBatch(plant, 1, _reference=True)
    ref.core.j_filter._compiled = False
    assert fast.core.physics._lead == chain_kernels.AVAILABLE
    assert not ref.core.physics.use_rollout
    assert fast.core.j_filter._compiled == chain_kernels.AVAILABLE
    actions = np.random.default_rng(4).uniform(-1, 1, (200, 3)).astype(np.float32)
    # Two episodes: the second starts from a reset of a used copy.
    for seed in (3, 5):
        _assert_same(_trajectory(fast, actions, seed), _trajectory(ref, actions, seed))


@pytest.mark.parametrize("num_envs", [2, ROLLOUT_MIN_COPIES])
def test_vector_env_fast_path_equals_reference_bit_for_bit(num_envs):
    plant = Plant()
    fast = IsolationVectorEnv(num_envs, plant=plant, duration=0.05, reward_scale=1.0)
    ref = IsolationVectorEnv(num_envs, plant=plant, duration=0.05, reward_scale=1.0)
    ref.core.physics = PlantBatch(plant, num_envs, _reference=True)
    ref.core.j_filter._compiled = False
    actions = np.random.default_rng(2).uniform(-1, 1, (70, num_envs, 3))
    for env in (fast, ref):
        env.reset(seed=11)
    for a in actions:  # through the autoreset of every copy at step 50
        got, want = fast.step(a), ref.step(a)
        for g, w in zip(got[:4], want[:4], strict=True):
            np.testing.assert_array_equal(g, w)
        for key in want[4]:
            np.testing.assert_array_equal(got[4][key], want[4][key], err_msg=key)


@pytest.mark.skipif(not chain_kernels.AVAILABLE, reason="numba not installed")
def test_default_path_is_one_rollout_call_in_the_callers_thread():
    plant = Plant()
    for n in (1, ROLLOUT_MIN_COPIES - 1):
        batch = PlantBatch(plant, n)
        assert batch.use_rollout and batch._lead and batch._nthread == 0
    assert PlantBatch(plant, ROLLOUT_MIN_COPIES)._nthread >= 1
    # Plant.step's traced stepper and the reference keep the per-substep loop.
    assert not PlantBatch(plant, 1, trace=True).use_rollout
    assert not PlantBatch(plant, 1, _reference=True).use_rollout


@pytest.mark.skipif(not chain_kernels.AVAILABLE, reason="numba not installed")
def test_numba_kernels_are_used_and_match_scipy_bit_for_bit():
    batch = PlantBatch(Plant(), 2)
    assert batch._acquisition._sosfilt is chain_kernels.sosfilt_axis1
    assert batch._acquisition._lfilter is chain_kernels.lfilter_axis1
    assert batch._reconstruction._sosfilt is chain_kernels.sosfilt_axis1
    assert PlantBatch(Plant(), 1, _reference=True)._acquisition._sosfilt is not (
        chain_kernels.sosfilt_axis1
    )
    rng = np.random.default_rng(7)
    sos = np.concatenate(
        [signal.butter(4, 0.05, output="sos"), signal.butter(2, 0.3, output="sos")]
    )
    x = rng.standard_normal((3, 10, 8))[:, :, 2:7]  # a non-contiguous view, as the chain has
    zi = rng.standard_normal((sos.shape[0], 3, 2, 5))
    y, zf = chain_kernels.sosfilt_axis1(sos, x, zi)
    y_ref, zf_ref = signal.sosfilt(sos, x, axis=1, zi=zi)
    np.testing.assert_array_equal(y, y_ref)
    np.testing.assert_array_equal(zf, zf_ref)
    b, a = signal.butter(3, 0.2)
    a = a * 2.0  # a[0] != 1: the kernel normalises as lfilter does
    b = b * 2.0
    zi = rng.standard_normal((3, b.size - 1, 5))
    y, zf = chain_kernels.lfilter_axis1(b, a, x, 1, zi)
    y_ref, zf_ref = signal.lfilter(b, a, x, axis=1, zi=zi)
    np.testing.assert_array_equal(y, y_ref)
    np.testing.assert_array_equal(zf, zf_ref)


def test_without_numba_the_default_is_the_reference_path(monkeypatch):
    monkeypatch.setattr(chain_kernels, "AVAILABLE", False)
    batch = PlantBatch(Plant(), 1)
    assert not batch.use_rollout and not batch._lead
    assert not batch._acquisition._fused and not batch._reconstruction._fused
    assert PlantBatch(Plant(), ROLLOUT_MIN_COPIES).use_rollout  # threads, as before


def test_a_kernel_that_differs_from_scipy_is_not_used(monkeypatch):
    def off_by_an_ulp(sos, x, zi):
        y, zf = signal.sosfilt(sos, x, axis=1, zi=zi)
        return np.nextafter(y, np.inf), zf

    monkeypatch.setattr(chain_kernels, "AVAILABLE", True)
    monkeypatch.setattr(chain_kernels, "sosfilt_axis1", off_by_an_ulp)
    assert batch_chain._fast_sosfilt() is not off_by_an_ulp


@pytest.mark.skipif(not chain_kernels.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("analog", [True, False])
def test_fused_acquisition_equals_the_stage_by_stage_path_with_clips(analog):
    # Blocks large enough to clip in the ADC (counted), small ones that do not, and a
    # block with a NaN (which, as numpy's max does, turns the range check off).
    plant = Plant(chain=SignalChainConfig.butterworth(analog=analog))
    args = (plant.chain, plant.channels, plant._physical_eq, 2)
    fused = batch_chain.BatchAcquisition(*args)
    staged = batch_chain.BatchAcquisition(*args, compiled=False)
    assert fused._fused and not staged._fused
    for acq in (fused, staged):
        acq.rngs = [np.random.default_rng(s) for s in (1, 2)]
        acq.reset(np.arange(2))
    rng = np.random.default_rng(0)
    scale = np.abs(plant._physical_eq) + 1.0
    for k in range(30):
        x = plant._physical_eq + rng.standard_normal((2, 10, scale.size)) * scale
        x *= 300.0 if k % 3 == 0 else 1.0
        if k == 20:
            x[1, 4, 2] = np.nan
        np.testing.assert_array_equal(
            fused.process(x.copy(), slice(None)), staged.process(x.copy(), slice(None))
        )
    assert fused.clipped.sum() > 0
    np.testing.assert_array_equal(fused.clipped, staged.clipped)


@pytest.mark.skipif(not chain_kernels.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("inputs", [None, ["poi_a_x", "poi_a_y", "poi_a_z"]])
def test_compiled_j_filter_equals_numpy_bit_for_bit(inputs):
    from cvip_sim.control.weighting import band_weighting
    from envs.task import JFilter, poi_weighting

    weighting = poi_weighting(1e-3) if inputs is None else band_weighting(inputs, 1e-3)
    fast, slow = JFilter(weighting, 1e-3, 3), JFilter(weighting, 1e-3, 3)
    slow._compiled = False
    assert fast._compiled
    rng = np.random.default_rng(5)
    for _ in range(200):
        a = rng.standard_normal((3, 6)) * 10.0 ** rng.integers(-4, 3)
        np.testing.assert_array_equal(fast(a), slow(a))
    np.testing.assert_array_equal(fast.x, slow.x)


@pytest.mark.skipif(not chain_kernels.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("num_envs", [None, 3])
def test_task_kernel_equals_the_numpy_task_with_ctrl_cost_and_stroke_ends(num_envs):
    # Same (compiled) physics on both sides; only the task's arithmetic differs: the one
    # compiled call of envs.task_kernels against IsolationCore's numpy form. A tight
    # stroke margin ends episodes by stroke violation; a control cost adds reward_ctrl.
    plant = Plant()
    kw = {"plant": plant, "duration": 0.04, "reward_scale": 1.0, "ctrl_cost_weight": 0.3}
    kw["stroke_margin"] = -0.9
    if num_envs is None:
        fast, slow = IsolationEnv(**kw), IsolationEnv(**kw)
        actions = np.random.default_rng(8).uniform(-1.2, 1.2, (60, 3)).clip(-1, 1)
    else:
        fast, slow = IsolationVectorEnv(num_envs, **kw), IsolationVectorEnv(num_envs, **kw)
        actions = np.random.default_rng(8).uniform(-1.2, 1.2, (60, num_envs, 3)).clip(-1, 1)
    assert fast.core._task_kernel and fast.core.j_filter._compiled
    slow.core.j_filter._compiled = False  # IsolationCore.evaluate's numpy form
    ended = 0
    if num_envs is None:
        for seed in (1, 2):
            got, want = _trajectory(fast, actions, seed), _trajectory(slow, actions, seed)
            _assert_same(got, want)
            ended += bool(want[-1][3])
        assert ended  # a stroke violation was checked
        return
    for env in (fast, slow):
        env.reset(seed=4)
    for a in actions:  # through terminations and autoresets
        got, want = fast.step(a), slow.step(a)
        for g, w in zip(got[:4], want[:4], strict=True):
            np.testing.assert_array_equal(g, w)
        assert got[4].keys() == want[4].keys()
        for key in want[4]:
            np.testing.assert_array_equal(got[4][key], want[4][key], err_msg=key)
        ended += int(np.sum(want[4]["stroke_violation"]))
    assert ended


def test_a_sum_of_squares_that_differs_from_einsum_is_not_used(monkeypatch):
    from envs import task_kernels

    if not task_kernels.AVAILABLE:
        assert not task_kernels.sum_squares_matches(1, (6, 3))
        return
    assert task_kernels.sum_squares_matches(1, (6, 3))
    assert task_kernels.sum_squares_matches(8, (6, 3))

    def in_order(x):  # a plain sequential sum: not einsum's bits
        out = np.zeros(x.shape[0])
        for j in range(x.shape[1]):
            out = out + x[:, j] * x[:, j]
        return out

    monkeypatch.setattr(task_kernels, "sum_squares_rows", in_order)
    assert not task_kernels.sum_squares_matches(1, (6, 3))
    env = IsolationEnv(plant=Plant(), duration=0.01, reward_scale=1.0)
    assert not env.core._task_kernel
    env.reset(seed=0)
    env.step(np.zeros(3, dtype=np.float32))  # the numpy form runs


@pytest.mark.skipif(not chain_kernels.AVAILABLE, reason="numba not installed")
def test_one_compiled_call_per_period_and_the_fallback_where_blas_differs(monkeypatch):
    plant = Plant()
    one = PlantBatch(plant, 2)
    assert one._lean and one._one_call
    monkeypatch.setattr(chain_kernels, "dot", lambda a, b: np.nextafter(a @ b, np.inf))
    split = PlantBatch(plant, 2)  # the products stay in numpy, between two calls
    assert split._lean and not split._one_call
    ref = PlantBatch(plant, 2, _reference=True)
    u = np.zeros((2, 6))
    rng = np.random.default_rng(3)
    for batch in (one, split, ref):
        batch.reset([5, 6])
    for _ in range(30):
        u[:, 3:] = rng.uniform(-20, 20, (2, 3))
        u[:, :3] = rng.uniform(-0.2, 0.2, (2, 3))
        got = [np.array(a) for a in one.step_arrays(u)]
        mid = [np.array(a) for a in split.step_arrays(u)]
        want = ref.step(u)
        fields = ("y", "poi_acc", "cold_plate_acc", "stroke", "ctrl_peak", "diverged")
        for name, g, m in zip(fields, got, mid, strict=True):
            np.testing.assert_array_equal(g, getattr(want, name), err_msg=name)
            np.testing.assert_array_equal(m, getattr(want, name), err_msg=name)


@pytest.mark.skipif(not chain_kernels.AVAILABLE, reason="numba not installed")
def test_noise_blocks_give_each_generators_draws_in_order_across_refills_and_resets():
    # The fused AD side draws NOISE_PERIODS periods of noise per generator call; the
    # staged path one period per call. Over several refills, with copies reset at
    # different times (a reset copy's block restarts from its new generator), the
    # readings must agree bit for bit.
    plant = Plant()
    args = (plant.chain, plant.channels, plant._physical_eq, 3)
    fused = batch_chain.BatchAcquisition(*args)
    staged = batch_chain.BatchAcquisition(*args, compiled=False)
    assert fused._fused and fused._noise and not staged._fused
    for acq in (fused, staged):
        acq.rngs = [np.random.default_rng(s) for s in (1, 2, 3)]
        acq.reset(np.arange(3))
    rng = np.random.default_rng(0)
    periods = 3 * batch_chain.NOISE_PERIODS + 5
    for k in range(periods):
        if k in (7, 40, 41):  # copy 1 (and 0 at 41) start again, as PlantBatch.reset does
            idx = np.array([1] if k != 41 else [0, 1])
            for acq in (fused, staged):
                for i in idx:
                    acq.rngs[i] = np.random.default_rng(100 + k + i)
                acq.reset(idx)
            x0 = np.repeat(plant._physical_eq[None, None], idx.size, axis=0)
            np.testing.assert_array_equal(
                fused.process(x0.copy(), idx), staged.process(x0.copy(), idx)
            )
        x = plant._physical_eq + rng.standard_normal((3, 10, plant._physical_eq.size))
        np.testing.assert_array_equal(
            fused.process(x.copy(), slice(None)), staged.process(x.copy(), slice(None))
        )


def test_without_numba_the_env_runs_numpy_throughout_and_gives_the_same_bits(monkeypatch):
    from envs import task_kernels

    plant = Plant()
    kw = {"plant": plant, "duration": 0.03, "reward_scale": 1.0, "ctrl_cost_weight": 0.1}
    fast = IsolationEnv(**kw)
    monkeypatch.setattr(chain_kernels, "AVAILABLE", False)
    monkeypatch.setattr(task_kernels, "AVAILABLE", False)
    slow = IsolationEnv(**kw)
    assert not slow.core._task_kernel and not slow.core.j_filter._compiled
    assert not slow.core.physics._lead and not slow.core.physics._lean
    actions = np.random.default_rng(6).uniform(-1, 1, (40, 3))
    _assert_same(_trajectory(slow, actions, 9), _trajectory(fast, actions, 9))
