"""The roving triad changes the plant between experiments the way thesis Table 2-2 says.

Table 2-2 (all 13 piezo experiments, one reference-only model) loses reference x/y
(65-94 %) where the single-experiment fit of Table 2-1 has 99 %, and z (24-79 %) where it
has 91 %: the triad's mass moves the "couple of severe shaker table modes near 225 Hz"
from one experiment to the next, and the reference z element reads 2 % of that pair
through its transverse sensitivity (``AccelerometerParams.misalignment_deg``).
With the same input in every experiment the all-experiment least-squares model tends to
the mean of the experiments' responses, so the part of each position's piezo -> acc_1
response outside that mean bounds the VAF the one model can reach (measured: the
identified Table 2-2 x/y track "single-fit VAF minus this share" within ~1.5 points).
"""

import numpy as np
import pytest
from control import frequency_response

from cvip_sim.sim.linearize import linearize
from cvip_sim.sim.plant import Plant

POSITIONS = tuple(range(2, 15))  # the 13 piezo experiments of Table 2-2
OUTPUTS = ["acc_1_x", "acc_1_y", "acc_1_z"]
FREQS = np.arange(3.0, 500.0, 0.5)


def _responses(roving_mass):
    out = []
    for p in POSITIONS:
        lin = linearize(Plant(roving_position=p, roving_mass=roving_mass), outputs=OUTPUTS)
        h = frequency_response(lin[:, 3:6], 2 * np.pi * FREQS).frdata  # pz_1..3 -> acc_1
        out.append(h)
    return np.array(out)  # (positions, outputs, inputs, freqs)


def _share_outside_the_mean(h):
    """Per position and output: ||H_p - mean_p H||^2 / ||H_p||^2 over inputs and band."""
    dev = h - h.mean(axis=0)
    return np.sum(np.abs(dev) ** 2, axis=(2, 3)) / np.sum(np.abs(h) ** 2, axis=(2, 3))


@pytest.mark.slow
def test_the_default_triad_moves_the_table_pair_enough_to_spoil_one_model():
    # Measured with the default x/y table damping 0.004 (TIGHTENED_DAMPING_RATIOS):
    # 0.137-0.139 at the table positions 2-8, 0.061-0.117 at the payload ones (Table 2-2
    # x/y identified 83-94 %); with 0.02 everywhere it was 0.008-0.010 (98-99 %), with
    # 0.005 / 0.006 / 0.008 on x/y the smallest share is 0.043 / 0.032 / 0.020. 0.05 is
    # the thesis' best x/y row (94 %) below the single-experiment 99 %. z: 0.37-0.45 on
    # the table, 0.078-0.154 on the payload (identified 49-59 % and 83-88 % against the
    # single fit's 94 %); with aligned triads the payload z share is 0.011-0.015.
    share = _share_outside_the_mean(_responses(None))
    assert share.min() > 0.05, share


@pytest.mark.slow
def test_a_massless_triad_leaves_one_model_for_all_experiments():
    share = _share_outside_the_mean(_responses(0.0))
    assert share.max() < 1e-3, share
