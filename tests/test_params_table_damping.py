"""The tightened table's per-direction damping (issue 17, thesis Table 2-2)."""

import numpy as np
import pytest

from cvip_sim.sim.params import PlatformParams
from cvip_sim.sim.params.shaker import (
    _BODIES,
    TABLE_DAMPING_RATIO,
    TIGHTENED_DAMPING_RATIOS,
    TIGHTENED_SUSPENSION,
    TIGHTENED_SUSPENSION_UNIFORM,
    TIGHTENED_TARGET_HZ,
    _suspension,
)


def test_only_the_horizontal_pair_is_lightly_damped_by_default():
    assert PlatformParams().tightened == TIGHTENED_SUSPENSION
    assert TIGHTENED_SUSPENSION.stiffness == TIGHTENED_SUSPENSION_UNIFORM.stiffness
    ratio = np.divide(TIGHTENED_SUSPENSION.damping, TIGHTENED_SUSPENSION_UNIFORM.damping)
    np.testing.assert_allclose(ratio, np.divide(TIGHTENED_DAMPING_RATIOS, TABLE_DAMPING_RATIO))
    np.testing.assert_allclose(ratio, [0.2, 0.2, 1, 1, 1, 1])


def test_one_ratio_is_the_uniform_suspension_and_a_wrong_count_is_refused():
    six = _suspension(TIGHTENED_TARGET_HZ, (TABLE_DAMPING_RATIO,) * 6, *_BODIES, isolated=True)
    assert six == TIGHTENED_SUSPENSION_UNIFORM
    with pytest.raises(ValueError, match="one ratio or six"):
        _suspension(TIGHTENED_TARGET_HZ, (0.01, 0.02), *_BODIES, isolated=True)
