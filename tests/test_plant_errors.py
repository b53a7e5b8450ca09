"""Bad inputs and diverging simulations raise clear errors, never garbage."""

from __future__ import annotations

import numpy as np
import pytest

from cvip_sim.sim.errors import PlantDivergedError
from cvip_sim.sim.model import build_model, equilibrium_state
from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import SignalChainConfig


@pytest.fixture(scope="module")
def plant() -> Plant:
    return Plant()


@pytest.mark.parametrize(
    ("u", "match"),
    [
        (np.zeros((10, 5)), r"shape \(N, 6\)"),
        (np.zeros(6), r"shape \(N, 6\)"),
        (np.zeros((0, 6)), r"N >= 1"),
        (np.zeros((10, 6, 1)), r"shape \(N, 6\)"),
    ],
)
def test_wrong_shape_raises(plant, u, match):
    with pytest.raises(ValueError, match=match):
        plant.run(u)


def test_nan_input_raises_with_sample_and_actuator(plant):
    u = np.zeros((20, 6))
    u[7, 4] = np.nan
    with pytest.raises(ValueError, match=r"NaN.*sample 7.*pz_2"):
        plant.run(u)
    plant.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        plant.step(np.array([0, 0, 0, 0, np.inf, 0.0]))


def test_out_of_range_input_raises_naming_the_actuator(plant):
    u = np.zeros((20, 6))
    u[3, 1] = 2.5  # coil current range is +-2 A
    with pytest.raises(ValueError, match=r"above the range \[-2, 2\] of actuator vc_2"):
        plant.run(u)
    u = np.zeros((20, 6))
    u[9, 5] = -60.0  # piezo range +-50 V
    with pytest.raises(ValueError, match=r"below the range.*pz_3"):
        plant.run(u)


def test_step_checks(plant):
    fresh = Plant()
    with pytest.raises(RuntimeError, match="reset"):
        fresh.step(np.zeros(6))
    plant.reset(seed=0)
    with pytest.raises(ValueError, match=r"u_k must have shape \(6,\)"):
        plant.step(np.zeros((1, 6)))
    with pytest.raises(ValueError, match=r"u_k contains NaN or inf.*input vc_2"):
        plant.step(np.array([0.0, np.nan, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"u_k contains NaN or inf.*input pz_1"):
        plant.step(np.array([0.0, 0, 0, np.inf, 0, 0]))
    with pytest.raises(ValueError, match=r"u_k\[0, 5\] = 1000 V is above the range.*pz_3"):
        plant.step(np.array([0.0, 0, 0, 0, 0, 1e3]))


def test_reconstruction_overshoot_beyond_range_raises_with_time(plant):
    u = np.zeros((100, 6))
    u[50:, 0] = 2.0  # a full-range step: the smoothing filter overshoots by ~2 %
    with pytest.raises(PlantDivergedError, match=r"t = 0\.05\d+ s: ctrl\[vc_1\]") as info:
        plant.run(u)
    assert 0.05 < info.value.time < 0.052
    # A plain hold (no digital or analogue smoothing) does not overshoot.
    held = Plant(chain=SignalChainConfig(reconstruction=False, analog=False)).run(u, seed=0)
    assert held.y_ref.shape == (100, 6)


@pytest.fixture(scope="module")
def unstable():
    """A model with a negative payload_x spring: it runs away from the equilibrium."""
    model = build_model()
    equilibrium = equilibrium_state(model)
    model.jnt_stiffness[model.joint("payload_x").id] *= -1.0
    return model, equilibrium


def test_runaway_raises_with_time_and_quantity(unstable):
    model, equilibrium = unstable
    plant = Plant.from_model(model, equilibrium=equilibrium)
    with pytest.raises(PlantDivergedError, match=r"t = 0\.00\d+ s: qpos\[.*runaway") as info:
        plant.run(np.zeros((100, 6)), seed=0)
    assert 0.001 < info.value.time < 0.01
    plant.reset(seed=0)
    with pytest.raises(PlantDivergedError, match="runaway") as closed:
        for _ in range(100):
            plant.step(np.zeros(6))
    assert closed.value.time == pytest.approx(info.value.time)


def test_nan_state_raises_even_without_a_runaway_bound(unstable):
    model, equilibrium = unstable
    plant = Plant.from_model(model, equilibrium=equilibrium, max_excursion=np.inf)
    with pytest.raises(PlantDivergedError, match=r"t = 0\.00\d+ s: (qacc|qpos|sensordata)"):
        plant.run(np.zeros((100, 6)), seed=0)


def test_divergence_in_a_later_chunk_reports_its_time(unstable):
    model, equilibrium = unstable
    plant = Plant.from_model(model, equilibrium=equilibrium, chunk_steps=10)
    with pytest.raises(PlantDivergedError, match="runaway") as info:
        plant.run(np.zeros((100, 6)), seed=0)
    whole = Plant.from_model(model, equilibrium=equilibrium)
    with pytest.raises(PlantDivergedError) as ref:
        whole.run(np.zeros((100, 6)), seed=0)
    assert info.value.time == pytest.approx(ref.value.time)


def test_small_excursion_bound_is_a_runaway(plant):
    tight = Plant(max_excursion=1e-12)
    u = np.zeros((50, 6))
    u[:, 0] = 0.5
    with pytest.raises(PlantDivergedError, match="max_excursion"):
        tight.run(u, seed=0)


def test_constructor_checks():
    with pytest.raises(ValueError, match="roving_position"):
        Plant(roving_position=15)
    with pytest.raises(TypeError, match="SignalChainConfig"):
        Plant(chain={"noise": False})
    with pytest.raises(ValueError, match="max_excursion"):
        Plant(max_excursion=0.0)
    with pytest.raises(ValueError, match="divide the converter period"):
        model = build_model()
        model.opt.timestep = 3e-5
        Plant.from_model(model)
