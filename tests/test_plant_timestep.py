"""Convergence of the plant's 1 kHz readings in the physics timestep (dt vs dt / 4).

The piezo -> piezo-sensor path is the hard one: the collocated sensor reads a small
residue of the blocked force, so the semi-implicit step's half-step lead of the stack
extension under a held voltage was a reading error of order 1 (168 % with the FIR chain,
75 % with the Butterworth chain). ``stack_forces``' hold term
(``SimulationParams.piezo_hold_correction``, on by default) removes it; these tests hold
the plant to the converged figures.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cvip_sim.sim.params import PlatformParams
from cvip_sim.sim.plant import Plant
from cvip_sim.sim.signal_chain import SignalChainConfig


def timestep_convergence(
    chain: SignalChainConfig,
    timestep: float,
    reference: float = 2.5e-5,
    *,
    inputs: str = "pz",
    seconds: float = 2.0,
    seed: int = 0,
    params: PlatformParams | None = None,
    per_kind: bool = False,
) -> np.ndarray:
    """RMS difference of the reference readings at ``timestep`` and at ``reference``.

    White noise (0.05 A on the voice coils or 1 V on the piezos, ``inputs`` = "vc" or
    "pz") for ``seconds``; noise, quantisation and ADC range off. Returns per reference
    channel (piezo_1..3, acc_1_x/y/z) ``rms(y_dt - y_ref) / rms(y_ref)``, with ``y`` the
    deviation from the reading at rest; with ``per_kind`` the denominator is the largest
    ``rms(y_ref)`` of the channel's kind (the three piezo sensors, the three triad axes),
    for a channel that the input barely drives.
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
    rms = np.sqrt(np.mean(ys[1] ** 2, axis=0))
    if per_kind:
        rms = np.repeat([rms[:3].max(), rms[3:].max()], 3)
    return err / rms


@pytest.mark.slow
def test_readings_converge_in_the_timestep():
    """Measured (2 s, dt = 1e-4 s vs 2.5e-5 s), RMS error of the 1 kHz readings.

    ========================  =====================  ============================
    path                      now                    before
    ========================  =====================  ============================
    piezo -> piezo_1..3       3.0 % (FIR 2.5 %)      75 % (FIR 168 %), no hold term
    piezo -> acc_1 x/y/z      5.9 / 7.3 / 0.25 % **  2.1 / 2.1 % at table x/y zeta 0.02;
                                                     7-13 %, triads at s_n
    voice coil -> piezo_1..3  6.2 / 6.3 / 7.6 % **   2.0-2.1 % at table x/y zeta 0.02
    voice coil -> acc_1 x/y/z 6.2 / 7.1 / 0.25 % **  1.5 / 1.6 %; 7.4-11.2 % at s_n
    ========================  =====================  ============================

    The piezo readings converge through the hold term of ``stack_forces``, the triads
    through the plant's read at the hold's mid-point, ``(s_n + s_{n-1}) / 2`` over the
    physics steps. The triad errors are over the RMS of the triad's largest axis: the
    centre triad's z reads only the table's piston, which both inputs barely drive.
    The piston sits at 803 Hz, above Nyquist (the 4x stiffer z of the tightened table),
    and the rocking (823 / 825 Hz) leaves the centre's z alone, so acc_1_z's RMS is
    small against acc_1_x/y. Over its own RMS acc_1_z converges at second order (below):
    what is left is mostly the warp of the lightly damped modes above the band (table z
    +0.57 % at 803 Hz at 1e-4 s, payload tilts +3.2 % at 1.5 kHz, ``cvip-sim modes``).
    ** Both inputs drive the 224 Hz table pair (the stacks through its rocking), lightly
    damped since issue 17 (x/y zeta 0.004, half-power bandwidth 0.8 % of its frequency):
    the step's frequency warp there (-0.073 % at 1e-4 s, ``cvip-sim modes``) is a tenth
    of that bandwidth, so the readings the pair dominates are 6-8 % off at 1e-4 s and
    0.8-1.0 % at 5e-5 s: second order in dt, as the bounds below state.
    """
    butter = SignalChainConfig.butterworth()
    pz = timestep_convergence(butter, 1e-4, inputs="pz", per_kind=True)
    vc = timestep_convergence(butter, 1e-4, inputs="vc", per_kind=True)
    fir_pz = timestep_convergence(SignalChainConfig.fir(), 1e-4, inputs="pz")
    # With SimulationParams.piezo_hold_correction (cvip_sim.sim.model.stack_forces): 0.030
    # and 0.025; without it 0.74-0.75 and 1.68-1.70 (the half-step hold lead).
    assert np.all(pz[:3] < 0.05), pz
    assert np.all(fir_pz[:3] < 0.05), fir_pz
    # Triads under the piezos: within 10 % at 1e-4 s (achieved 0.059 / 0.073 / 0.0025;
    # 0.08-0.13 at s_n), and converging at second order (0.0080 / 0.0096 at 5e-5 s).
    assert np.all(pz[3:] < 0.10), pz
    pz_half = timestep_convergence(butter, 5e-5, inputs="pz", per_kind=True)
    assert np.all(pz_half[3:5] < 0.02) and np.all(pz[3:5] / pz_half[3:5] > 3.0), (pz, pz_half)
    # Under the coils: within 10 % at 1e-4 s (achieved 0.062-0.076 on the piezos, 0.003-0.071
    # on the triads; 0.074-0.112 on the triads at s_n), and converging at second order.
    assert np.all(vc < 0.10), vc
    vc_half = timestep_convergence(butter, 5e-5, inputs="vc", per_kind=True)
    assert np.all(vc_half < 0.02), vc_half
    assert np.all(vc[[0, 1, 2, 3, 4]] / vc_half[[0, 1, 2, 3, 4]] > 3.0), (vc, vc_half)
    # acc_1_z over its own RMS under the piezos still converges, at second order in dt:
    # 0.117 at 1e-4 s, 0.018 at 5e-5 s (0.185 and 0.047 with the 651 Hz rocking).
    own_z = [timestep_convergence(butter, dt, inputs="pz")[5] for dt in (1e-4, 5e-5)]
    assert own_z[1] < 0.07 and own_z[0] / own_z[1] > 3.0, own_z


def _piezo_response(timestep: float, freqs: np.ndarray) -> tuple[np.ndarray, float]:
    """pz_1 -> piezo_1 of the Butterworth chain's 1 kHz model, and the blocked-force gain."""
    from cvip_sim.sim.linearize import linearize

    p = PlatformParams()
    chain = SignalChainConfig.butterworth(charge_amplifier=False)
    plant = Plant(replace(p, simulation=replace(p.simulation, timestep=timestep)), chain=chain)
    sys = linearize(plant, outputs=["piezo_1"])
    h = np.array([sys(np.exp(2j * np.pi * f / chain.control_rate))[0, 3] for f in freqs])
    blocked = abs(plant.channels[0].gain * plant._force_jc[3, 0])
    return h, blocked


def test_in_band_piezo_reading_converges():
    """The in-band reading is a small residue of the blocked force, and it converges.

    Below 400 Hz the collocated piezo sensor reads 0.1-10 % of the blocked force
    ``k d V`` (the stack extends almost freely against the soft structure), so a
    relative error of 1e-3 in the stack's computed extension is an error of order 1
    in the reading: without the hold term the 1 kHz model at dt = 1e-4 s was off by
    100 % (below 200 Hz) to 53 % (480 Hz) from dt = 2.5e-5 s.
    """
    freqs = np.array([20.0, 100.0, 300.0])
    ref, blocked = _piezo_response(2.5e-5, freqs)
    coarse, _ = _piezo_response(1e-4, freqs)
    assert np.all(np.abs(ref) / blocked < 0.1)  # 0.5 %, 2.4 %, 7.6 %
    err = np.abs(coarse - ref) / np.abs(ref)
    # 1.00, 1.00, 0.88 without the hold term of stack_forces: the error was in the
    # passband, a residue of the blocked force, not aliasing of the stack modes.
    assert np.all(err < 0.05), err
