"""The 1 kHz linear model reproduces the simulated plant, with and without the chain."""

from __future__ import annotations

import control
import mujoco
import mujoco.rollout
import numpy as np
import pytest
from peaks import peak_of_kind

from cvip_sim.sim.linearize import lift, linearize, output_names
from cvip_sim.sim.plant import INPUT_NAMES, Plant
from cvip_sim.sim.signal_chain import SignalChainConfig

QUIET = SignalChainConfig(noise=False, quantisation=False, adc_range=False)


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant(roving_position=8, chain=QUIET)


def _small_input(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([5e-3 * rng.standard_normal((n, 3)), 0.2 * rng.standard_normal((n, 3))])


def _record_outputs(rec) -> np.ndarray:
    return np.hstack([rec.y_ref, rec.y_rov, rec.cold_plate_acc, rec.poi_acc])


def _record_names(plant: Plant) -> list[str]:
    truth = [f"{b}_{c}" for b in ("cold_plate", "poi") for c in
             ("alpha_x", "alpha_y", "alpha_z", "a_x", "a_y", "a_z")]  # fmt: skip
    return list(plant.ref_names + plant.rov_names) + truth


def test_names_rate_and_strict_properness(plant):
    sys = linearize(plant)
    assert sys.dt == pytest.approx(1e-3)
    assert tuple(sys.input_labels) == INPUT_NAMES
    assert tuple(sys.output_labels) == output_names()
    assert len(output_names()) == 3 + 42 + 12
    np.testing.assert_array_equal(sys.D, 0.0)  # DA latency: y_k does not see u_k
    raw = linearize(plant, signal_chain=False)
    # The physics, one physics-step delay per triad row (42) and two states per truth
    # row (12): the truth depends on the two periods before t_k.
    assert raw.nstates == 2 * plant.model.nv + 42 + 2 * 12
    assert np.abs(raw.D).max() > 0  # the sampled physics has acceleration feedthrough
    with pytest.raises(KeyError, match="acc_15_x"):
        linearize(plant, outputs=["acc_15_x"])


def test_chained_model_reproduces_the_plant(plant):
    u = _small_input(300)
    names = _record_names(plant)
    sys = linearize(plant, outputs=names)
    rec = plant.run(u)
    rest = plant.run(np.zeros((1, 6)))
    dev = _record_outputs(rec) - _record_outputs(rest)[0]
    lin = control.forced_response(sys, U=u.T).outputs.T
    peak = np.abs(dev).max(axis=0)
    assert np.all(peak > 0)
    # Truth channels against the peak of their kind (angular or linear, same body).
    err = np.abs(lin - dev).max(axis=0) / peak_of_kind(peak, names)
    assert err.max() < 1e-4, dict(zip(names, err, strict=True))


def test_chain_stages_switched_off_are_left_out_of_the_model():
    cfg = QUIET.without("reconstruction", "anti_alias", "charge_amplifier")
    plant = Plant(chain=cfg)
    u = _small_input(200, seed=1)
    names = list(plant.ref_names)
    sys = linearize(plant, outputs=names)
    dev = plant.run(u).y_ref - plant.run(np.zeros((1, 6))).y_ref[0]
    lin = control.forced_response(sys, U=u.T).outputs.T
    err = np.abs(lin - dev).max(axis=0) / np.abs(dev).max(axis=0)
    assert err.max() < 1e-4
    # Fewer filter states than the full chain.
    assert sys.nstates < linearize(Plant(chain=QUIET), outputs=names).nstates


def test_unchained_model_is_the_sampled_physics(plant):
    """Without the chain: inputs held over each period, sensors read at its start.

    The triads there read the mean of the physics steps either side of ``t_k``,
    ``(s_n + s_{n-1}) / 2`` with ``s_{-1}`` the reading at rest; the truth the mean of
    the triangular mean of the steps of the two periods before ``t_k``, weights
    ``(0, 1, .., L - 1, L, .., 1) / L^2`` with ``L = R S`` (the rest reading before
    ``t_0``; at ``t_0`` itself the rest reading).
    """
    model = plant.model
    u = _small_input(100, seed=2)
    steps = plant.steps_per_sample
    data = mujoco.MjData(model)
    _, sens = mujoco.rollout.rollout(
        model, data, plant._x0[None], np.repeat(u, steps, axis=0)[None]
    )
    rest_data = mujoco.MjData(model)
    mujoco.mj_setState(model, rest_data, plant._x0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(model, rest_data)
    raw = sens[0]
    sens = 0.5 * (raw + np.vstack([rest_data.sensordata[None], raw[:-1]]))
    sens = sens[::steps]
    names = ["acc_8_x", "acc_8_z", "acc_3_y", "poi_alpha_y", "cold_plate_a_x"]
    slices = plant._slices
    idx = np.arange(model.nsensordata)
    cols = [
        idx[slices["acc_8"]][0],
        idx[slices["acc_8"]][2],
        idx[slices["acc_3"]][1],
        idx[slices["poi_angacc"]][1],
        idx[slices["cold_plate_linacc"]][0],
    ]
    truth_cols = cols[3:]
    rest = rest_data.sensordata[truth_cols]
    ext = np.vstack([np.repeat(rest[None], steps, axis=0), raw[:, truth_cols]])
    weights = np.r_[np.arange(steps), steps - np.arange(steps)] / steps**2
    windows = ext[np.arange(u.shape[0] - 1)[:, None] * steps + np.arange(2 * steps)]
    sens[1:, truth_cols] = np.einsum("kjc,j->kc", windows, weights)
    sens[0, truth_cols] = rest
    dev = sens[:, cols] - rest_data.sensordata[cols]
    sys = linearize(plant, signal_chain=False, outputs=names)
    np.testing.assert_array_equal(sys.D[3:], 0.0)  # the truth at t_k does not see u_k
    lin = control.forced_response(sys, U=u.T).outputs.T
    err = np.abs(lin - dev).max(axis=0) / np.abs(dev).max(axis=0)
    assert err.max() < 1e-4, err


def test_lift_matches_repeated_steps():
    rng = np.random.default_rng(0)
    a = 0.3 * rng.standard_normal((4, 4))
    b = rng.standard_normal((4, 2))
    a5, b5 = lift(a, b, 5)
    x = rng.standard_normal(4)
    u = rng.standard_normal(2)
    ref = x.copy()
    for _ in range(5):
        ref = a @ ref + b @ u
    np.testing.assert_allclose(a5 @ x + b5 @ u, ref, rtol=1e-12)
    with pytest.raises(ValueError, match="steps"):
        lift(a, b, 0)
