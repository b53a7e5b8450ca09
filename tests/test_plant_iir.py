"""The plant behind the Butterworth chain: same numbers on both paths, linear model, delay."""

from __future__ import annotations

import control
import numpy as np
import pytest

from cvip_sim.sim.linearize import linearize
from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import SignalChainConfig

BUTTER = SignalChainConfig.butterworth()
QUIET = SignalChainConfig.butterworth(noise=False, quantisation=False, adc_range=False)


def _white(n: int, seed: int, vc: float, pz: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([vc * rng.standard_normal((n, 3)), pz * rng.standard_normal((n, 3))])


def _readings(obj) -> np.ndarray:
    return np.concatenate([obj.y_ref, obj.y_rov, obj.cold_plate_acc, obj.poi_acc], axis=-1)


def test_open_and_closed_loop_agree_bit_for_bit():
    plant = Plant(roving_position=9, chain=BUTTER)
    u = _white(300, 0, 0.2, 5.0)
    rec = plant.run(u, seed=5)
    steps = [plant.reset(seed=5)] + [plant.step(u[k]) for k in range(u.shape[0] - 1)]
    np.testing.assert_array_equal(np.array([_readings(s) for s in steps]), _readings(rec))
    chunked = Plant(roving_position=9, chain=BUTTER, chunk_steps=2_000).run(u, seed=5)
    np.testing.assert_array_equal(_readings(chunked), _readings(rec))


def test_linear_model_reproduces_the_plant():
    plant = Plant(roving_position=8, chain=QUIET)
    u = _white(300, 1, 5e-3, 0.2)
    names = list(plant.ref_names + plant.rov_names)
    sys = linearize(plant, outputs=names)
    rest = plant.run(np.zeros((1, 6)))
    rec = plant.run(u)
    dev = np.hstack([rec.y_ref, rec.y_rov]) - np.hstack([rest.y_ref, rest.y_rov])[0]
    lin = control.forced_response(sys, U=u.T).outputs.T
    err = np.abs(lin - dev).max(axis=0) / np.abs(dev).max(axis=0)
    assert err.max() < 1e-4, dict(zip(names, err, strict=True))
    np.testing.assert_array_equal(sys.D, 0.0)
    # The model carries the IIR states: 2 per section and channel, 4 sections a side.
    fir = linearize(Plant(roving_position=8, chain=QUIET.without("analog")), outputs=names)
    assert sys.nstates - fir.nstates == 2 * (6 + len(names))


def test_impulse_response_starts_two_samples_late():
    """Thesis 2-2-9: y_0 untouched, y_1 only the filters' skirts, the response from y_2.

    Measured (impulse on voice coil 1, lags 1 / 2 over the channel's peak): piezo_1
    0.0006 / 0.075, piezo_3 0.0007 / 0.070, acc_1_y 0.008 / 0.39, acc_1_z 0.035 / 0.41.
    """
    cfg = SignalChainConfig.butterworth(noise=False, quantisation=False)
    imp = np.zeros((6, 6))
    imp[0, 0] = 1.0
    plant = Plant(chain=cfg)
    resp = np.abs(plant.run(imp).y_ref - plant.run(np.zeros((6, 6))).y_ref)
    peak = resp.max(axis=0)
    assert np.all(resp[0] == 0.0)
    assert np.all(resp[1] < 0.05 * peak)
    # The radially leaning coil 1 (at 90 deg) pushes along y and up: acc_1_y and acc_1_z
    # (acc_1_x sees it only through the scatter, peak 3.3e-3 against 1.35 m/s^2).
    for channel in (4, 5):
        assert resp[2, channel] > 0.1 * peak[channel], (channel, resp[:, channel] / peak[channel])
    # The stacks see coil 1 only through the 224.5 Hz horizontal pair's rocking, which
    # builds up over 4 samples (ideally sampled: 0.15 / 0.16 / 0.49 / 1 of its peak at lags
    # 1-4; with the 300-400 Hz table modes of before it peaked at lag 2): the table's twist,
    # rocking and piston now sit at 642-825 Hz, above Nyquist, and the anti-alias filters
    # remove them. So lag 2 holds 0.07 of the peak, still 100x lag 1: the response starts
    # there, it has not yet grown.
    for channel in (0, 2):  # piezo_1, piezo_3
        assert resp[2, channel] > 0.05 * peak[channel], (channel, resp[:, channel] / peak[channel])
        assert resp[2, channel] > 50.0 * resp[1, channel], (channel, resp[:, channel])
    assert cfg.delay_samples() == pytest.approx(2.0, abs=0.05)
