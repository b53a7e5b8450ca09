"""identify_roving's defaults (issue 14): robust (B, D), unit-invariant, stable, honest."""

import dataclasses
import re
import warnings

import numpy as np
import pytest
from ident_systems import campaign

from ident import RovingExperiment, StabilityWarning, compress, identify_roving


def split(exps, n_train):
    return [e.segment(0, n_train) for e in exps], [e.segment(n_train, e.n_samples) for e in exps]


def quiet_identify(exps, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify_roving(exps, **kwargs)


def scaled(exps, kind, k, factor):
    """Every experiment with channel ``k`` of ``u``, ``y_ref`` or ``y_rov`` times ``factor``."""
    out = []
    for e in exps:
        arrays = {"u": e.u.copy(), "y_ref": e.y_ref.copy(), "y_rov": e.y_rov.copy()}
        arrays[kind][:, k] *= factor
        out.append(RovingExperiment(**arrays, position=e.position))
    return out


@pytest.mark.slow
def test_results_do_not_depend_on_the_units_of_any_channel():
    rng = np.random.default_rng(21)
    _, exps = campaign(4, 2, 2, 1, 2, 1500, rng, noise=0.05)
    train, valid = split(exps, 1000)
    ref = quiet_identify(train, order=4, s=6)
    vaf_ref = ref.vaf(valid)
    for kind, width in (("u", 2), ("y_ref", 2), ("y_rov", 1)):
        for k in range(width):
            for factor in (1e-6, 1e6):
                tr, va = scaled(train, kind, k, factor), scaled(valid, kind, k, factor)
                model = quiet_identify(tr, order=4, s=6)
                assert model.compression == ref.compression, (kind, k, factor)
                np.testing.assert_allclose(model.vaf(va), vaf_ref, atol=0.1, err_msg=kind)


def test_compression_path_does_not_depend_on_units():
    # The pivot test is relative per row: the thesis' unweighted data with an input in
    # micro-units or an output in mega-units still takes the Cholesky path (issue 14:
    # inputs x 1e6 used to trigger a false "not positive definite" and the RQ fallback).
    rng = np.random.default_rng(4)
    _, exps = campaign(4, 2, 2, 1, 2, 1200, rng, noise=0.05)
    u = exps[0].u
    ys = [np.hstack([e.y_ref, e.y_rov]) for e in exps]
    assert compress(u, ys, 6, 2).method == "cholesky"
    for factor in (1e-6, 1e6):
        for k in range(2):
            uk = u.copy()
            uk[:, k] *= factor
            assert compress(uk, ys, 6, 2).method == "cholesky", (k, factor)
        for k in range(3):
            ys_k = [y.copy() for y in ys]
            for y in ys_k:
                y[:, k] *= factor
            assert compress(u, ys_k, 6, 2).method == "cholesky", (k, factor)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 3, 4])
def test_default_is_within_one_point_of_the_best_bd_when_undermodelled(seed):
    # True order 12, fitted order 4: the model structure does not fit, where Algorithm 1
    # is known to be fragile (thesis 2-2-7).
    rng = np.random.default_rng(seed)
    _, exps = campaign(12, 2, 2, 1, 2, 3000, rng, noise=0.05)
    train, valid = split(exps, 2000)
    default = quiet_identify(train, order=4, s=8).vaf(valid).mean()
    best = max(
        quiet_identify(train, order=4, s=8, bd=bd, weights=w, input_weights=w).vaf(valid).mean()
        for bd in ("compressed", "regression")
        for w in (None, "rms")
    )
    assert default >= best - 1.0


def unstable_campaign():
    """A lightly damped mode at |z| = 0.9999 whose noisy estimate lands outside the circle."""
    rng = np.random.default_rng(4)
    r, th = 0.9999, 0.3
    a = np.array([[r * np.cos(th), -r * np.sin(th)], [r * np.sin(th), r * np.cos(th)]])
    a = np.block([[a, np.zeros((2, 1))], [np.zeros((1, 2)), np.array([[0.5]])]])
    b, c, d = rng.standard_normal((3, 1)), rng.standard_normal((3, 3)), np.zeros((3, 1))
    return campaign(3, 1, 2, 1, 1, 1500, rng, noise=0.3, system=(a, b, c, d))


def test_model_is_stable_by_default_and_the_warning_lists_moved_poles():
    _, exps = unstable_campaign()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = identify_roving(exps, order=3, s=6, stabilize=False)
    assert np.max(np.abs(np.linalg.eigvals(raw.A))) >= 1
    with pytest.warns(StabilityWarning, match=r"Hz: \|z\| 1\.\d+ -> 1") as rec:
        model = identify_roving(exps, order=3, s=6)
    assert model.settings.stabilize
    assert np.max(np.abs(np.linalg.eigvals(model.A))) < 1
    text = str(rec[0].message)
    assert "1 pole(s)" in text and "Listing B.27" in text
    # The moved pair is the lightly damped mode at 0.3 rad/sample = 47.7 Hz.
    hz = float(re.search(r"([\d.]+) Hz: \|z\|", text).group(1))
    assert hz == pytest.approx(0.3 / (2 * np.pi) * 1000.0, rel=0.01)


def test_validation_of_a_diverging_model_is_an_error_not_nan():
    rng = np.random.default_rng(1)
    _, exps = campaign(3, 1, 2, 1, 2, 1000, rng, noise=0.02)
    model = quiet_identify(exps, order=3, s=6)
    sys_ = model.system
    import control

    bad = dataclasses.replace(
        model,
        system=control.ss(
            2.0 * model.A,
            model.B,
            model.C,
            model.D,
            sys_.dt,
            inputs=list(sys_.input_labels),
            outputs=list(sys_.output_labels),
        ),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow RuntimeWarnings either
        with pytest.raises(ValueError, match=r"overflows.*spectral radius"):
            bad.vaf(exps)
        with pytest.raises(ValueError, match="stabilize=True"):
            bad.fit(exps)


def test_scalings_are_recorded_and_compensated():
    rng = np.random.default_rng(6)
    (_, b, c, _), exps = campaign(3, 2, 2, 1, 2, 800, rng)
    exps = scaled(exps, "u", 1, 1e3)
    model = quiet_identify(exps, order=3, s=6)
    v = np.asarray(model.settings.input_weights)
    np.testing.assert_allclose(v, 1 / np.sqrt(np.mean(exps[0].u ** 2, axis=0)))
    # The model maps the original (unscaled) input: its step response matches the truth.
    b_true = b / np.array([1.0, 1e3])
    np.testing.assert_allclose(
        model.C @ model.B, c @ b_true, rtol=1e-6, atol=1e-9 * np.abs(c @ b_true).max()
    )
    import tempfile
    from pathlib import Path

    from ident import load_roving_model, save_roving_model

    with tempfile.TemporaryDirectory() as tmp:
        back = load_roving_model(save_roving_model(model, Path(tmp) / "m.npz"))
    assert back.settings == model.settings
    with pytest.raises(ValueError, match="input_weights"):
        identify_roving(exps, order=3, s=6, input_weights=[1.0])
    with pytest.raises(ValueError, match="input_weights"):
        identify_roving(exps, order=3, s=6, input_weights="max")


def test_unstable_a_without_stabilisation_gives_an_error_not_a_nan_model(monkeypatch):
    # With stabilize=False an overfitted A can have spectral radius ~3 (issue 14: 2.8 at
    # n = 60, s = 75 on an ideal campaign); Algorithm 2's regressors C A^k then overflow
    # and B, D used to come back as NaN, with pages of overflow warnings.
    import importlib

    roving = importlib.import_module("ident.roving")
    real = roving.stable_ac

    def unstable(*args, **kwargs):
        a, c = real(*args, **kwargs)
        return 3.0 * a, c

    monkeypatch.setattr(roving, "stable_ac", unstable)
    rng = np.random.default_rng(1)
    _, exps = campaign(3, 1, 2, 1, 2, 1000, rng, noise=0.02)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(ValueError, match=r"spectral radius \d"):
            identify_roving(exps, order=3, s=6, stabilize=False)
