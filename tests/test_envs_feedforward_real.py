"""The env's cold-plate disturbance with the real C_vc (issue #6 design, issue #7 env).

``envs.disturbances.ShakerFeedforward`` replays white noise, modulated by the pulse-tube envelope
(mean square 1), through ``C_vc``; here ``C_vc`` is the causal Wiener filter designed on
the true linearisation of the env's own plant, and the table's true acceleration from the
env's ``info`` arrays must have the cold-plate model's PSD within 3 dB over 5-400 Hz (the
old design defaults missed it by 8.6-13.7 dB on the linear model alone).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_control_feedforward_plant import real_design, welch_db

from cvip_sim.control.feedforward import coil_rms
from envs.disturbances import ShakerFeedforward
from envs.isolation import IsolationEnv


@pytest.mark.slow
@pytest.mark.parametrize("envelope", [False, True])
def test_env_table_reproduces_the_cold_plate_psd_within_3_db(envelope):
    plant, _, g_n, cvc = real_design()
    duration = 16.0
    env = IsolationEnv(
        plant=plant,
        disturbance=ShakerFeedforward(cvc, envelope=envelope),
        duration=duration,
        reward_scale=1.0,
    )
    env.reset(seed=31)
    n = round(duration * plant.control_rate)
    acc = np.empty((n, 3))
    currents = np.empty((n, 3))
    zero = np.zeros(3)
    for k in range(n):
        _, _, terminated, truncated, info = env.step(zero)
        assert not terminated
        acc[k] = info["table_acc"][3:6]
        currents[k] = info["disturbance"]
    assert truncated
    env.close()
    # the replayed currents are C_vc's (the envelope keeps the mean square); rtol 0.25:
    # most of the current lies below 5 Hz (C_vc's gain rises like 1 / f^2 down to the
    # effort weight's 0.5 Hz corner), so 16 s give only some 30 independent samples of it
    # (measured +18 %, +5 %, +17 % on vc_1..3 without the envelope)
    np.testing.assert_allclose(currents.std(axis=0), coil_rms(cvc), rtol=0.25)
    tail = acc[1000:]
    worst = np.max(np.abs(welch_db(tail - tail.mean(axis=0), g_n, plant.control_rate)), axis=0)
    assert np.all(worst < 3.0), worst
