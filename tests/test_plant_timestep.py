"""Convergence of the plant's 1 kHz readings in the physics timestep (dt vs dt / 4).

The piezo -> piezo-sensor path is the hard one: at the FIR chain the stack modes
(1.2-2.4 kHz, warped +2..9 % by implicitfast at 1e-4 s) alias into the data; the
Butterworth chain removes that part, what is left is in-band (see the bounds below).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cvip_sim.params import PlatformParams
from cvip_sim.plant import Plant
from cvip_sim.signal_chain import SignalChainConfig


def timestep_convergence(
    chain: SignalChainConfig,
    timestep: float,
    reference: float = 2.5e-5,
    *,
    inputs: str = "pz",
    seconds: float = 2.0,
    seed: int = 0,
    params: PlatformParams | None = None,
) -> np.ndarray:
    """RMS difference of the reference readings at ``timestep`` and at ``reference``.

    White noise (0.05 A on the voice coils or 1 V on the piezos, ``inputs`` = "vc" or
    "pz") for ``seconds``; noise, quantisation and ADC range off. Returns per reference
    channel (piezo_1..3, acc_1_x/y/z) ``rms(y_dt - y_ref) / rms(y_ref)``, with ``y`` the
    deviation from the reading at rest.
    """
    if inputs not in ("vc", "pz"):
        raise ValueError(f"inputs must be 'vc' or 'pz', got {inputs!r}")
    chain = replace(chain, noise=False, quantisation=False, adc_range=False)
    p = PlatformParams() if params is None else params
    n = round(seconds * chain.control_rate)
    u = np.zeros((n, 6))
    cols, amp = (slice(0, 3), 0.05) if inputs == "vc" else (slice(3, 6), 1.0)
    u[:, cols] = amp * np.random.default_rng(seed).standard_normal((n, 3))
    ys = []
    for dt in (timestep, reference):
        plant = Plant(replace(p, simulation=replace(p.simulation, timestep=dt)), chain=chain)
        ys.append(plant.run(u).y_ref - plant.run(np.zeros((1, 6))).y_ref[0])
    err = np.sqrt(np.mean((ys[0] - ys[1]) ** 2, axis=0))
    return err / np.sqrt(np.mean(ys[1] ** 2, axis=0))


@pytest.mark.slow
def test_butterworth_chain_halves_the_piezo_timestep_error():
    """Measured (2 s, dt = 1e-4 s vs 2.5e-5 s), RMS error of the 1 kHz readings:

    ========================  ==========  ===========  ======================
    path                      FIR chain   Butterworth  Butterworth, 5e-5 s
    ========================  ==========  ===========  ======================
    piezo -> piezo_1..3       168-170 %   74-75 %      23 %
    piezo -> acc_1 x/y/z      11-16 %     8-13 %       3.5-3.9 %
    voice coil -> acc_1 x/y/z 7-11 %      7-11 %       2-3 %
    ========================  ==========  ===========  ======================

    The ~10 % target for piezo -> piezo is not met by filtering: what remains lies in
    the passband (20-500 Hz; below 200 Hz the error is as large as the response itself,
    a response proportional to frequency that the 1e-4 s implicit step nearly cancels),
    i.e. the stiff stack's response within one converter period, computed with
    omega dt ~ 1.3 rad at the stack modes. The voice-coil error sits at the 228 Hz and
    400 Hz resonances (a 0.09 % frequency warp through light damping). Both shrink with
    the timestep (5e-5 s column), which these filters do not change.
    """
    butter = SignalChainConfig.butterworth()
    pz = timestep_convergence(butter, 1e-4, inputs="pz")
    vc = timestep_convergence(butter, 1e-4, inputs="vc")
    fir_pz = timestep_convergence(SignalChainConfig(), 1e-4, inputs="pz")
    assert np.all(pz[:3] < 0.80), pz  # achieved 0.74-0.75
    assert np.all(fir_pz[:3] > 1.5), fir_pz  # the aliasing defect: 1.68-1.70
    assert np.all(pz[:3] < 0.5 * fir_pz[:3])
    assert np.all(pz[3:] < 0.14), pz  # achieved 0.08-0.13
    assert np.all(vc[3:] < 0.12), vc  # achieved 0.074-0.112, in-band resonance warp
    assert np.all(vc[:3] < 0.06), vc  # achieved 0.054-0.056


def _piezo_response(timestep: float, freqs: np.ndarray) -> tuple[np.ndarray, float]:
    """pz_1 -> piezo_1 of the Butterworth chain's 1 kHz model, and the blocked-force gain."""
    from cvip_sim.linearize import linearize

    p = PlatformParams()
    chain = SignalChainConfig.butterworth(charge_amplifier=False)
    plant = Plant(replace(p, simulation=replace(p.simulation, timestep=timestep)), chain=chain)
    sys = linearize(plant, outputs=["piezo_1"])
    h = np.array([sys(np.exp(2j * np.pi * f / chain.control_rate))[0, 3] for f in freqs])
    blocked = abs(plant.channels[0].gain * plant._force_jc[3, 0])
    return h, blocked


def test_remaining_piezo_error_is_in_band_residue_of_the_blocked_force():
    """Why filtering stops at ~75 %: the in-band reading is a small residue.

    Below 400 Hz the collocated piezo sensor reads 0.1-10 % of the blocked force
    ``k d V`` (the stack extends almost freely against the soft structure), so a
    relative error of 1e-3 in the stack's computed extension is an error of order 1
    in the reading. At dt = 1e-4 s the 1 kHz model's response there is off by 100 %
    (below 200 Hz) to 53 % (480 Hz) from dt = 2.5e-5 s, whose magnitude is itself still
    9-14 % below that at dt = 1.25e-5 s (roughly first-order convergence).
    """
    freqs = np.array([20.0, 100.0, 300.0])
    ref, blocked = _piezo_response(2.5e-5, freqs)
    coarse, _ = _piezo_response(1e-4, freqs)
    assert np.all(np.abs(ref) / blocked < 0.1)  # 0.5 %, 2.4 %, 7.6 %
    err = np.abs(coarse - ref) / np.abs(ref)
    assert np.all(err > 0.5), err  # 1.00, 1.00, 0.88: in the passband, not aliasing
