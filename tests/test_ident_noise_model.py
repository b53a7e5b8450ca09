"""Noise-generating model of the cold plate (thesis 2-1, Listings B.19 and B.20)."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from scipy import signal

from cvip_sim.cli import noise_model as cmd
from cvip_sim.experiments import coldplate as cp
from ident import noise_model as nm
from ident.envelope import PeriodicEnvelope
from ident.input_noise import decorrelate, inverse_filter
from ident.pomoesp import candidate_orders, po_moesp_output_only, select_order
from ident.statespace import invert, series, simulate
from ident.weighting_filter import output_weighting, remove_weighting

FS = 5000.0


def _freq(sys, f, fs=FS):
    a, b, c, d = sys
    eye = np.eye(a.shape[0])
    return np.stack(
        [c @ np.linalg.solve(np.exp(2j * np.pi * fk / fs) * eye - a, b) + d for fk in f]
    )


def _small_model(seed: int = 0) -> nm.NoiseModel:
    rng = np.random.default_rng(seed)
    a = np.diag([0.9, 0.5, -0.3])
    b = 0.2 * rng.standard_normal((3, 3))
    c = rng.standard_normal((3, 3))
    d = np.eye(3) + 0.1 * rng.standard_normal((3, 3))
    coef = np.array([[1.0, 0.3, 0.1j]] * 3) / np.sqrt(1 + 0.5 * (0.09 + 0.01))
    env = PeriodicEnvelope(coef, 0.7, (3, 3, 3), (50.0, 50.0, 50.0), True)
    return nm.NoiseModel(a, b, c, d, FS, env, np.eye(3), 3, np.array([3.0, 2.0, 1.0]))


# ------------------------------------------------------------------ unit tests (fast)


def test_simulate_matches_dlsim():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((6, 6))
    a *= 0.95 / np.max(np.abs(np.linalg.eigvals(a)))
    b, c, d = rng.standard_normal((6, 2)), rng.standard_normal((3, 6)), rng.standard_normal((3, 2))
    u = rng.standard_normal((40_000, 2))  # more than one internal chunk
    _, ref, _ = signal.dlsim((a, b, c, d, 1.0), u)
    np.testing.assert_allclose(simulate(a, b, c, d, u), ref, rtol=1e-9, atol=1e-9)


def test_simulate_handles_a_defective_a_matrix():
    # A Jordan block has no modal coordinates; the exact recursion takes over.
    a = np.array([[0.9, 1.0], [0.0, 0.9]])
    b, c, d = np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), np.array([[0.5]])
    u = np.random.default_rng(5).standard_normal((3000, 1))
    _, ref, _ = signal.dlsim((a, b, c, d, 1.0), u)
    np.testing.assert_allclose(simulate(a, b, c, d, u), ref, rtol=1e-10, atol=1e-10)


def test_output_weighting_matches_the_thesis_filter():
    w = output_weighting(FS, 3)
    resp = _freq(w, [0.0, 100.0, 2500.0 - 1e-9])
    np.testing.assert_allclose(resp[0], np.eye(3), atol=1e-12)
    assert 20 * np.log10(abs(resp[2, 0, 0])) == pytest.approx(-25.0, abs=1e-6)
    assert -4.0 < 20 * np.log10(abs(resp[1, 1, 1])) < -2.5  # passband edge at 100 Hz
    assert np.all(resp[:, 0, 1] == 0)  # diagonal
    # Minimum phase, so W^-1 of Eq. (2-1) is stable.
    zeros = np.linalg.eigvals(invert(*w)[0])
    assert np.max(np.abs(zeros)) < 1


def test_precondition_detrends_and_resamples():
    t = np.arange(20_000) / 20_000.0
    x = np.sin(2 * np.pi * 50 * t)[:, None] + 0.3 + 2.0 * t[:, None]
    y, fs = nm.precondition(x, 20_000.0, 5_000.0)
    assert fs == 5_000.0 and y.shape == (5_000, 1)
    assert abs(y.mean()) < 1e-3
    # The trend is gone; what remains is the sine less its own least-squares line.
    expected = signal.detrend(np.sin(2 * np.pi * 50 * np.arange(5_000) / 5_000.0))
    np.testing.assert_allclose(y[200:-200, 0], expected[200:-200], atol=2e-3)
    with pytest.raises(ValueError, match="target_rate"):
        nm.precondition(x, 20_000.0, -1.0)


def test_candidate_orders_prefer_the_highest_near_largest_gap():
    sv = np.array([1.0, 0.9, 0.8, 0.4, 0.38, 0.36, 0.17, 0.16, 0.15, 0.14])
    assert candidate_orders(sv, 8) == [6, 3]
    assert select_order(sv, 8) == 6
    assert select_order(sv, 8, gap_ratio=1.0) == 6 or select_order(sv, 8, 1.0) == 3
    assert select_order(sv, 4) == 3
    with pytest.raises(ValueError, match="descending"):
        select_order(sv[::-1], 4)


def test_po_moesp_output_only_recovers_a_known_innovation_model():
    rng = np.random.default_rng(2)
    a = np.array([[1.6, -0.8], [1.0, 0.0]])  # resonance, |p| = 0.894
    c = np.array([[1.0, 0.5], [0.0, 1.0]])
    # Predictor A - K C = F with eigenvalues 0.5, 0.3: the minimum-phase spectral factor.
    k = (a - np.array([[0.5, 0.1], [0.0, 0.3]])) @ np.linalg.inv(c)
    e = rng.standard_normal((40_000, 2)) * [1.0, 0.5]
    y = simulate(a, k, c, np.eye(2), e) * [1e-3, 1e3]  # scale must not matter
    c = c * np.array([[1e-3], [1e3]])
    k = k / np.array([1e-3, 1e3])
    est = po_moesp_output_only(y, 10, 2)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(est.a)), np.sort_complex(np.linalg.eigvals(a)), atol=0.01
    )
    zeros_true = np.sort_complex(np.linalg.eigvals(a - k @ c))
    zeros_est = np.sort_complex(np.linalg.eigvals(est.a - est.k @ est.c))
    np.testing.assert_allclose(zeros_est, zeros_true, atol=0.03)
    np.testing.assert_allclose(np.diag(est.noise_cov), [1e-6, 0.25e6], rtol=0.05)
    # Automatic order from the singular values finds the two states.
    assert po_moesp_output_only(y, 10).order == 2


def test_remove_weighting_inverts_w():
    g = _small_model()
    w = output_weighting(FS, 3)
    weighted = series((g.a, g.b, g.c, g.d), w)  # W G
    back = remove_weighting(weighted, w)
    f = [1.0, 40.0, 400.0, 2000.0]
    np.testing.assert_allclose(_freq(back, f), _freq((g.a, g.b, g.c, g.d), f), atol=1e-10)
    assert back[0].shape[0] == g.order + 2 * 3


def test_inverse_filter_recovers_the_input_and_refuses_non_minimum_phase():
    g = _small_model()
    rng = np.random.default_rng(3)
    u = rng.standard_normal((5_000, 3))
    y = simulate(g.a, g.b, g.c, g.d, u)
    np.testing.assert_allclose(inverse_filter((g.a, g.b, g.c, g.d), y), u, atol=1e-9)
    nmp = (np.array([[0.5]]), np.array([[1.0]]), np.array([[3.0]]), np.array([[1.0]]))
    with pytest.raises(ValueError, match="not minimum phase"):
        inverse_filter(nmp, y[:, :1])


def test_decorrelate_gives_unit_uncorrelated_inputs_and_the_gain():
    rng = np.random.default_rng(4)
    mix = np.array([[1.0, 0.0, 0.0], [0.8, 0.5, 0.0], [0.3, -0.2, 0.2]])
    s_corr = rng.standard_normal((20_000, 3)) @ mix.T
    s, m = decorrelate(s_corr)
    np.testing.assert_allclose(np.cov(s.T), np.eye(3), atol=1e-10)
    np.testing.assert_allclose(s @ m.T, s_corr - s_corr.mean(axis=0), atol=1e-10)
    assert cmd.max_cross_correlation(s_corr, 50) > 0.5
    assert cmd.max_cross_correlation(s, 50) < 0.05
    with pytest.raises(ValueError, match="linearly dependent"):
        decorrelate(np.column_stack([s[:, 0], s[:, 0], s[:, 1]]))


def test_generate_is_seeded_and_has_the_model_spectrum():
    g = _small_model()
    x = g.generate(120_000, seed=7)
    np.testing.assert_array_equal(x, g.generate(120_000, seed=7))
    assert not np.allclose(x[:100], g.generate(120_000, seed=8)[:100])
    f, p = signal.welch(x, fs=FS, nperseg=1000, axis=0)
    sel = (f > 20) & (f < 2400)
    np.testing.assert_allclose(p[sel].mean(axis=0), g.psd(f[sel]).mean(axis=0), rtol=0.05)
    # The envelope modulates the output power with the model's period.
    power = np.mean(x**2, axis=1)
    phase = np.mod(np.arange(x.shape[0]) / FS, 0.7) / 0.7
    hi = power[(phase > 0.9) | (phase < 0.1)].mean()  # around the envelope peak
    lo = power[(phase > 0.4) & (phase < 0.6)].mean()
    assert hi > 1.5 * lo
    with pytest.raises(TypeError, match="seed"):
        g.generate(10, seed=None)
    with pytest.raises(ValueError, match="n_samples"):
        g.generate(0, seed=1)


def test_generate_at_another_rate_keeps_the_spectrum_and_the_clock():
    g = _small_model()
    x = g.generate(60_000, seed=2, sample_rate=1000.0)
    assert x.shape == (60_000, 3)
    f, p = signal.welch(x, fs=1000.0, nperseg=500, axis=0)
    sel = (f > 20) & (f < 400)
    np.testing.assert_allclose(p[sel].mean(axis=0), g.psd(f[sel]).mean(axis=0), rtol=0.05)
    # Envelope phase referenced to the same clock: power peaks at multiples of 0.7 s.
    phase = np.mod(np.arange(x.shape[0]) / 1000.0, 0.7) / 0.7
    power = np.mean(x**2, axis=1)
    assert (
        power[(phase > 0.9) | (phase < 0.1)].mean() > 1.5 * power[np.abs(phase - 0.5) < 0.1].mean()
    )
    up = g.generate(1000, seed=2, sample_rate=10_000.0)
    assert up.shape == (1000, 3)
    with pytest.raises(ValueError, match="rational"):
        g.generate(100, seed=1, sample_rate=np.pi * 1000)


def test_save_and_load_round_trip(tmp_path):
    g = _small_model()
    path = nm.save_noise_model(g, tmp_path / "model")
    assert path.name == "model.npz"
    assert [p.name for p in tmp_path.iterdir()] == ["model.npz"]  # no temporary left
    back = nm.load_noise_model(path)
    for name in ("a", "b", "c", "d", "mixing", "singular_values"):
        np.testing.assert_array_equal(getattr(back, name), getattr(g, name))
    np.testing.assert_array_equal(back.envelope.coefficients, g.envelope.coefficients)
    assert back.envelope.period == g.envelope.period
    assert back.settings == g.settings
    np.testing.assert_array_equal(back.generate(500, seed=1), g.generate(500, seed=1))
    ss = back.state_space()
    assert ss.dt == 1 / FS and ss.output_labels == ["a_x", "a_y", "a_z"]


def test_load_rejects_missing_and_corrupt_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        nm.load_noise_model(tmp_path / "nope.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a readable noise-model file"):
        nm.load_noise_model(bad)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="missing"):
        nm.load_noise_model(other)
    good = nm.save_noise_model(_small_model(), tmp_path / "good.npz")
    with np.load(good) as data:
        parts = {k: data[k] for k in data.files}
    parts["a"] = np.eye(5)  # inconsistent with B, C
    np.savez(tmp_path / "inconsistent.npz", **parts)
    with pytest.raises(ValueError, match="inconsistent"):
        nm.load_noise_model(tmp_path / "inconsistent.npz")
    truncated = tmp_path / "trunc.npz"
    truncated.write_bytes(good.read_bytes()[: os.path.getsize(good) // 2])
    with pytest.raises(ValueError):
        nm.load_noise_model(truncated)


def test_failed_save_leaves_no_file(tmp_path):
    target = tmp_path / "sub"
    target.mkdir()
    with pytest.raises(OSError):
        nm.save_noise_model(_small_model(), target / "missing_dir" / "m.npz")
    assert list(target.iterdir()) == []


def test_settings_are_validated():
    with pytest.raises(TypeError):
        nm.NoiseModelSettings(block_row=10)  # misspelled option
    with pytest.raises(ValueError, match="block_rows"):
        nm.NoiseModelSettings(block_rows=0)
    with pytest.raises(ValueError, match="train_fraction"):
        nm.NoiseModelSettings(train_fraction=1.5)
    with pytest.raises(TypeError, match="weighting"):
        nm.NoiseModelSettings(weighting="yes")


def test_bad_measurements_get_clear_errors():
    rec = cp.record(dataclasses.replace(cp.DEFAULT_PARAMS, duration=1.5), seed=1)
    with pytest.raises(ValueError, match="three pulse-tube periods"):
        nm.identify_noise_model(rec.acceleration, rec.sample_rate)
    with pytest.raises(ValueError, match="3 columns"):
        nm.identify_noise_model(rec.acceleration[:, :2], rec.sample_rate)
    bad = np.array(rec.acceleration)
    bad[100, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        nm.identify_noise_model(bad, rec.sample_rate)
    with pytest.raises(TypeError, match="settings"):
        nm.identify_noise_model(rec.acceleration, rec.sample_rate, {"weighting": False})


# ------------------------------------------------------------------ end to end (slow)


@pytest.fixture(scope="module")
def identified():
    rec = cp.record(seed=0)
    model = nm.identify_noise_model(rec.acceleration, rec.sample_rate)
    return rec, model


@pytest.mark.slow
def test_artificial_vibration_matches_the_true_spectrum_in_every_band(identified):
    _, model = identified
    x = model.generate(round(60 * model.sample_rate), seed=1)
    centres, err = cmd.band_errors_db(x, model.sample_rate)
    assert centres[0] == pytest.approx(10.0) and centres[-1] == pytest.approx(1995.3, abs=0.1)
    assert centres.size == 24
    assert np.max(np.abs(err)) < 3.0, np.round(err, 2)


@pytest.mark.slow
def test_envelope_period_and_shape(identified):
    _, model = identified
    assert abs(model.period / cp.DEFAULT_PARAMS.envelope_period - 1) < 0.01
    assert np.all(cmd.envelope_shape_vaf(model) >= 90.0)


@pytest.mark.slow
def test_decorrelated_inputs_and_invertibility(identified):
    rec, model = identified
    assert np.max(np.abs(model.poles())) < 1
    assert np.max(np.abs(model.zeros())) < 1
    s = nm.reconstruct_input(model, rec.acceleration, rec.sample_rate)
    assert cmd.max_cross_correlation(s) < 0.1
    np.testing.assert_allclose(np.std(s, axis=0), 1.0, rtol=0.05)
    # Order bookkeeping of Eq. (2-1): W adds its three states.
    assert model.order == model.id_order + 3


@pytest.mark.slow
def test_weighting_improves_the_fit_below_100_hz(identified):
    rec, model = identified
    plain = nm.identify_noise_model(
        rec.acceleration, rec.sample_rate, nm.NoiseModelSettings(weighting=False)
    )
    with_w = cmd.lf_band_rms_error(model, cp.DEFAULT_PARAMS)
    without = cmd.lf_band_rms_error(plain, cp.DEFAULT_PARAMS)
    assert with_w < 0.5 * without, (with_w, without)


@pytest.mark.slow
def test_cli_prints_the_figures_and_writes_the_model(tmp_path, capsys):
    from cvip_sim.cli import main

    out = tmp_path / "noise.npz"
    assert main(["noise-model", "--seed", "0", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "worst |error|" in text and "envelope period" in text and "without" in text
    model = nm.load_noise_model(out)
    assert model.c.shape == (3, model.order)


@pytest.mark.slow
def test_saved_model_reproduces_after_loading(identified, tmp_path):
    _, model = identified
    back = nm.load_noise_model(nm.save_noise_model(model, tmp_path / "cp.npz"))
    np.testing.assert_array_equal(back.generate(2000, seed=3), model.generate(2000, seed=3))
