"""C_vc on the real plant: the table reproduces the cold-plate PSD (issue #6 acceptance).

"With the true linearization: C_vc makes the pedestal-bottom acceleration PSD match G_n
within 3 dB from 5 to 400 Hz in MuJoCo" (linear x, y, z of the cold plate, default chain,
tightened table, G_n identified at the control rate). The old design defaults (flat
effort weight 1e-4, no lag) missed it by 13.7 / 8.6 / 10.7 dB on x / y / z on the linear
model with the period-mean ground truth (4.6 / 7.3 / 7.4 dB with the earlier
point-sampled truth), so every 3 dB bound below fails for them.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from scipy import signal

from cvip_sim.control import closed_loop as cl
from cvip_sim.control.disturbances import COLD_PLATE_OUTPUTS, coldplate_noise_model
from cvip_sim.control.feedforward import (
    EFFORT_CORNER_HZ,
    EFFORT_WEIGHT,
    EFFORT_WEIGHT_D2,
    coil_rms,
    effort_filter,
    reproduction_db,
    shaker_feedforward,
    shaker_feedforward_noncausal,
)
from cvip_sim.control.statespace import freqresp, peak_gain, select
from cvip_sim.sim.linearize import linearize
from cvip_sim.sim.params import PlatformParams
from cvip_sim.sim.plant import Plant

U, Y = list(cl.VOICE_COIL_NAMES), list(COLD_PLATE_OUTPUTS)
BAND = (5.0, 400.0)
NPERSEG = 200  # 5 Hz bins at 1 kHz


@lru_cache(maxsize=1)
def real_models():
    """The default plant, its voice-coil -> cold-plate linearisation and G_n (a few s)."""
    plant = Plant()
    lin = select(linearize(plant, outputs=Y), inputs=U, outputs=Y)
    g_n = coldplate_noise_model(seed=0, sample_rate=plant.control_rate)
    return plant, lin, g_n


@lru_cache(maxsize=1)
def real_design():
    """:func:`real_models` and the causal C_vc as the CLI, the demo and the env design it:
    every setting at its default (the weights and the lag DELAY; 10-80 s)."""
    plant, lin, g_n = real_models()
    return plant, lin, g_n, shaker_feedforward(lin, g_n, u=U, y=Y)


def expected_welch(g_n, nperseg: int, fs: float, n_taps: int = 6000) -> tuple[np.ndarray, ...]:
    """``E[welch(G_n s)]`` per output: ``|G_n|^2`` seen through the Hann window's kernel.

    The expected one-sided periodogram of a windowed segment is
    ``2 / (fs sum w^2) sum_tau r(tau) r_w(tau) e^{-j w tau}`` with ``r`` the output
    autocovariance (from the impulse response) and ``r_w`` the window's autocorrelation;
    comparing with it instead of ``|G_n|^2`` removes the estimator's bias at 5 Hz bins.
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in (g_n.A, g_n.B, g_n.C, g_n.D))
    h = np.empty((n_taps, c.shape[0], b.shape[1]))
    h[0] = d
    x = b.copy()
    for k in range(1, n_taps):
        h[k] = c @ x
        x = a @ x
    w = signal.get_window("hann", nperseg)
    lags = np.arange(nperseg)
    rw = np.array([w[: nperseg - k] @ w[k:] for k in lags])
    freqs = np.fft.rfftfreq(nperseg, 1 / fs)
    out = np.empty((freqs.size, c.shape[0]))
    for i in range(c.shape[0]):
        hi = h[:, i, :]
        r = np.array([np.sum(hi[: n_taps - k] * hi[k:]) for k in lags])
        terms = r * rw
        spec = terms[0] + 2 * np.cos(2 * np.pi * np.outer(freqs / fs, lags[1:])) @ terms[1:]
        out[:, i] = spec / (fs * np.sum(w**2))
    out[1:-1] *= 2  # one-sided
    return freqs, out


def welch_db(acc: np.ndarray, g_n, fs: float) -> np.ndarray:
    """Welch PSD of ``acc`` over the expected Welch PSD of ``G_n s``, dB, in the band."""
    f, pxx = signal.welch(acc, fs=fs, nperseg=NPERSEG, axis=0)
    f_ref, ref = expected_welch(g_n, NPERSEG, fs)
    assert np.allclose(f, f_ref)
    band = (f >= BAND[0]) & (f <= BAND[1])
    return 10 * np.log10(pxx[band] / ref[band])


def test_expected_welch_is_the_mean_of_welch_estimates():
    """The reference the MuJoCo checks use, against many Welch estimates of G_n s."""
    _, _, g_n = real_models()
    rng = np.random.default_rng(2)
    s = rng.standard_normal((200_000, 3))
    out = cl.simulate_statespace(g_n.A, g_n.B, g_n.C, g_n.D, s)[5000:]
    db = welch_db(out, g_n, 1000.0)
    assert np.max(np.abs(db)) < 0.6  # 1000 segments: 0.2 dB of scatter per bin


@pytest.mark.slow
def test_linear_model_reproduces_the_cold_plate_psd_within_3_db():
    _, lin, g_n, cvc = real_design()
    f = np.geomspace(*BAND, 400)
    db = reproduction_db(lin, cvc, g_n, f, u=U, y=Y)
    worst = np.max(np.abs(db), axis=0)
    # measured 0.55 / 0.36 / 1.08 dB behind the default Butterworth chain (the plant of
    # issue 17 with epsilon_2 = 3.2e-3; the previous plant 0.70 / 1.32 / 2.31 dB)
    assert np.all(worst < 2.5), worst
    rms = coil_rms(cvc)
    limit = PlatformParams().voice_coils.current_range[1]
    assert np.all(rms < limit / 10), rms  # measured 0.121 / 0.114 / 0.113 A


def pointwise_optimum_db(
    lin, g_n, f, dc=EFFORT_WEIGHT, d2=EFFORT_WEIGHT_D2, corner=EFFORT_CORNER_HZ
):
    """``|P C|^2 / |G_n|^2`` per output, dB, of the pointwise optimum
    ``C = (P^H P + W^H W)^-1 P^H G_n``: what any C_vc can reach for the effort weight W."""
    p, g = freqresp(lin, f), freqresp(g_n, f)
    scale = peak_gain(lin)
    w = freqresp(effort_filter(U, lin.dt, dc=dc * scale, d2=d2 * scale, corner_hz=corner), f)
    ph = np.conj(np.swapaxes(p, 1, 2))
    c = np.linalg.solve(ph @ p + np.conj(np.swapaxes(w, 1, 2)) @ w, ph @ g)
    got = np.einsum("fij,fij->fi", p @ c, np.conj(p @ c)).real
    return 10 * np.log10(got / np.einsum("fij,fij->fi", g, g.conj()).real)


def test_the_non_causal_filter_reproduces_the_spectrum_on_the_real_plant():
    # The two-sided C_vc is the pointwise optimum P (P^H P + W^H W)^-1 P^H G_n as a
    # system: measured 0.18 / 0.14 / 0.36 dB worst on x / y / z (the effort weight's
    # floor), within 1e-6 dB of the pointwise optimum, with 1 and 2 BLAS threads; 96 + 85
    # states, 0.3 s. It was 57-61 dB off while minimal_realization used one rank threshold
    # for a coupling matrix 1e8 times larger than A; then 2.9-6.5 dB at the 228 Hz table
    # resonance (by thread count and machine) while the Stein solves and the evaluation
    # balanced A alone, with 362 + 1328 states and a minute's design while the products
    # summed their terms and left the shared states to minimal_realization.
    _, lin, g_n = real_models()
    offline = shaker_feedforward_noncausal(lin, g_n, u=U, y=Y)
    f = np.geomspace(*BAND, 400)
    db = reproduction_db(lin, offline, g_n, f, u=U, y=Y)
    assert np.max(np.abs(db - pointwise_optimum_db(lin, g_n, f))) < 0.01
    worst = np.max(np.abs(db), axis=0)
    assert np.all(worst < 0.5), worst
    # the causal states are those of P_o^+ and G_n, the anti-causal ones those of P_i~
    assert offline.causal.nstates + offline.anticausal.nstates < 2 * lin.nstates + 50


def test_non_causal_optimum_needs_the_new_effort_weights():
    """Pointwise optimum ``P (P^H P + W^H W)^-1 P^H G_n``: what any C_vc can reach for W."""
    _, lin, g_n = real_models()
    f = np.geomspace(*BAND, 200)

    def worst(dc, d2, corner=None):
        return np.max(np.abs(pointwise_optimum_db(lin, g_n, f, dc, d2, corner)))

    assert worst(1e-4, 0.0) > 20.0  # the old flat weight flattens 5 Hz
    assert worst(1e-5, 0.0) > 2.5  # and a flat one small enough does not factorise
    assert worst(EFFORT_WEIGHT, EFFORT_WEIGHT_D2, EFFORT_CORNER_HZ) < 1.0


@pytest.mark.slow
def test_mujoco_table_reproduces_the_cold_plate_psd_within_3_db():
    """White noise -> C_vc -> voice coils of the MuJoCo plant; Welch PSD of the truth."""
    plant, _, g_n, cvc = real_design()
    dist = cl.feedforward_disturbance(cvc, 16.0, sample_rate=plant.control_rate, seed=21)
    u = np.zeros((dist.vc.shape[0], 6))
    u[:, :3] = dist.vc
    rec = plant.run(u, seed=22)
    acc = rec.cold_plate_acc[1000:, 3:6]
    db = welch_db(acc - acc.mean(axis=0), g_n, plant.control_rate)
    worst = np.max(np.abs(db), axis=0)
    # measured 1.19 / 1.05 / 1.40 dB behind the default Butterworth chain (the previous
    # plant 1.41 / 1.55 / 2.27; FIR chain with the old weights: 1.18 / 1.52 / 1.88; the old design
    # 10.0 / 8.5 / 5.2 on 40 s): the linear model's 2.3 dB at 5 Hz plus the scatter of
    # 300 segments
    assert np.all(worst < 3.0), worst
