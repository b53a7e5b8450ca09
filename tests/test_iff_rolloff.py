"""The IFF roll-off that keeps the delayed loop off the 224 Hz table pair (issue 17)."""

import numpy as np
import pytest

from cvip_sim.control.iff import ROLLOFF_HZ, leaky_iff
from cvip_sim.control.statespace import freqresp


def test_the_rolloff_leaves_the_passive_band_and_cuts_the_table_pair():
    plain = leaky_iff(1e5, leak_hz=5.0)
    rolled = leaky_iff(1e5, leak_hz=5.0, rolloff_hz=ROLLOFF_HZ)
    assert (plain.nstates, rolled.nstates) == (3, 9)
    assert list(rolled.input_labels) == list(plain.input_labels)
    assert list(rolled.output_labels) == list(plain.output_labels)
    f = np.array([16.0, 30.0, ROLLOFF_HZ, 224.5])
    ratio = np.abs(freqresp(rolled, f)[:, 0, 0] / freqresp(plain, f)[:, 0, 0])
    np.testing.assert_allclose(ratio[:2], 1.0, atol=0.01)  # the passive modes' band
    assert ratio[2] == pytest.approx(2**-0.5, rel=1e-3)  # Butterworth: -3 dB at the corner
    assert ratio[3] < 0.5
    for off in (0.0, -1.0, 500.0, np.nan):
        with pytest.raises(ValueError, match="rolloff_hz"):
            leaky_iff(1e5, rolloff_hz=off)
