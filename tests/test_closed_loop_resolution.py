"""The Welch segment rule behind the closed-loop transmissibility peaks, and its notes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cvip_sim.control.evaluation import peak_discrepancy_note, welch_resolution

FS = 1000.0
F0, ZETA = 16.0, 0.01  # the piston mode: half-power band 2 zeta f0 = 0.32 Hz
BW = 2 * ZETA * F0


def test_the_segment_follows_the_half_power_bandwidth():
    long = welch_resolution(BW, FS, 40_000)
    # 2.5 bins per 0.32 Hz: 7812 samples, rounded up to 8192 (0.122 Hz bins).
    assert long.required_nperseg == long.nperseg == 8192 and long.resolved
    assert long.resolution_hz == pytest.approx(FS / 8192)
    assert long.record_needed_s == pytest.approx(8192 * 4.5 / FS)  # eight 50 % segments
    short = welch_resolution(BW, FS, 9_500)  # the old 10 s default minus its transient
    # Eight averages still: 2111-sample segments (0.47 Hz), flagged as not resolving.
    assert short.nperseg == 2 * 9_500 // 9 and not short.resolved
    assert welch_resolution(BW, FS, 36_864).resolved  # exactly the record needed
    assert not welch_resolution(BW, FS, 36_863).resolved
    assert short.record_needed_s == long.record_needed_s
    assert welch_resolution(2 * BW, FS, 40_000).required_nperseg == 4096
    for kwargs, name in (
        ({"bandwidth_hz": 0.0}, "bandwidth_hz"),
        ({"sample_rate": np.nan}, "sample_rate"),
        ({"n_samples": 8}, "n_samples"),
        ({"bins_per_bandwidth": 0.5}, "bins_per_bandwidth"),
        ({"min_segments": 0}, "min_segments"),
    ):
        args = {"bandwidth_hz": BW, "sample_rate": FS, "n_samples": 40_000} | kwargs
        with pytest.raises(ValueError, match=name):
            welch_resolution(**args)


def _h1_peak_db(seconds: float) -> tuple[float, float, object]:
    """H1 peak of a 16 Hz, zeta 0.01 mode driven by white noise, and the exact peak."""
    w0 = 2 * np.pi * F0
    b, a = signal.cont2discrete(([w0**2], [1, 2 * ZETA * w0, w0**2]), 1 / FS, method="bilinear")[
        :2
    ]
    b = np.ravel(b)
    x = np.random.default_rng(3).standard_normal(round(seconds * FS))
    y = signal.lfilter(b, a, x)
    res = welch_resolution(BW, FS, x.size)
    f, pxy = signal.csd(x, y, fs=FS, nperseg=res.nperseg)
    _, pxx = signal.welch(x, fs=FS, nperseg=res.nperseg)
    band = (f > 10) & (f < 22)
    est = 20 * np.log10(np.max(np.abs(pxy[band] / pxx[band])))
    _, h = signal.freqz(b, a, worN=np.arange(15.0, 17.0, 0.001), fs=FS)
    return est, 20 * np.log10(np.max(np.abs(h))), res


def test_the_rule_resolves_the_peak_and_flags_a_short_record():
    est, exact, res = _h1_peak_db(38.0)
    assert res.resolved and abs(est - exact) <= 3.0
    note = peak_discrepancy_note(est, exact, res, transient=0.5)
    assert note == "agrees within 3 dB"
    est, exact, res = _h1_peak_db(5.0)
    # 1111-sample segments (0.9 Hz bins) on a 0.32 Hz wide peak lose more than 3 dB.
    assert not res.resolved and exact - est > 3.0
    note = peak_discrepancy_note(est, exact, res, transient=0.5)
    assert "peak not resolved: resolution 0.9 Hz vs bandwidth 0.32 Hz" in note
    assert note.endswith("run --duration 38")


def test_notes_do_not_blame_the_resolution_for_an_estimate_above_the_model():
    short = welch_resolution(BW, FS, 5_000)
    note = peak_discrepancy_note(30.0, 20.0, short, coherence=0.4)
    assert "+10.0 dB" in note and "peak not resolved" not in note
    assert "coherence 0.40" in note and "run --duration 37" in note
    resolved = welch_resolution(BW, FS, 40_000)
    assert "although resolved" in peak_discrepancy_note(10.0, 20.0, resolved)
    assert "no linear-model mode" in peak_discrepancy_note(10.0, 20.0, None)
    assert peak_discrepancy_note(22.9, 20.0, short) == "agrees within 3 dB"
