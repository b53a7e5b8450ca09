"""The closed-loop command reuses a saved cold-plate noise model (thesis 2-1 -> 3-1)."""

import numpy as np
import pytest

from cvip_sim.control.disturbances import (
    coldplate_noise_model,
    identify_coldplate_model,
    noise_model_statespace,
)
from ident.noise_model import load_noise_model, save_noise_model


@pytest.mark.slow
def test_saved_model_gives_the_same_g_n_and_rate_mismatch_is_named(tmp_path):
    model = identify_coldplate_model(seed=3, sample_rate=1000.0)
    path = save_noise_model(model, tmp_path / "gn.npz")
    loaded = noise_model_statespace(load_noise_model(path), 1000.0)
    fresh = coldplate_noise_model(seed=3, sample_rate=1000.0)
    np.testing.assert_array_equal(loaded.A, fresh.A)
    np.testing.assert_array_equal(loaded.C, fresh.C)
    assert list(loaded.output_labels) == ["cold_plate_a_x", "cold_plate_a_y", "cold_plate_a_z"]
    with pytest.raises(ValueError, match="noise model is at 1000 Hz but the loop runs at 500"):
        noise_model_statespace(model, 500.0)
