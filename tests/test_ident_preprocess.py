"""Preprocessing steps of thesis 2-2-9: detrend, high-pass, delay removal, split."""

import numpy as np
import pytest

from ident.campaign_format import CampaignMeta
from ident.experiment import RovingExperiment
from ident.preprocess import (
    THESIS_STEPS,
    StepRecord,
    detrend,
    highpass,
    history_from_json,
    history_to_json,
    preprocess,
    remove_delay,
    split,
)
from ident.rigid_body import mount_frames

FS = 1000.0


def _exp(u, y_ref, y_rov=None, position=2, phase="all"):
    y_rov = y_ref if y_rov is None else y_rov
    return RovingExperiment(u, y_ref, y_rov, position=position, phase=phase, sample_rate=FS)


def _tone_gain(x, f, t, window):
    """Amplitude and phase of the f-Hz component of x over the samples in window."""
    basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])[window]
    coef, *_ = np.linalg.lstsq(basis, x[window], rcond=None)
    return np.hypot(*coef), np.arctan2(coef[1], coef[0])


@pytest.mark.parametrize("zero_phase", [True, False])
def test_highpass_removes_drift_and_keeps_20hz(zero_phase):
    t = np.arange(int(20 * FS)) / FS
    drift = np.sin(2 * np.pi * 0.5 * t)
    tone = np.sin(2 * np.pi * 20.0 * t)
    e = _exp(np.column_stack([drift, tone]), np.column_stack([drift, tone]))
    (out,), rec = highpass([e], cutoff=3.0, zero_phase=zero_phase)
    window = slice(int(5 * FS), int(15 * FS))  # away from the edge transients
    a_drift, _ = _tone_gain(out.y_ref[:, 0], 0.5, t, window)
    a_tone, phase = _tone_gain(out.y_ref[:, 1], 20.0, t, window)
    assert 20 * np.log10(a_drift) < -40.0
    assert abs(20 * np.log10(a_tone)) < 0.1
    # zero-phase keeps the phase; the causal filter leads at 20 Hz (a high-pass)
    if zero_phase:
        assert abs(phase) < 1e-3
    else:
        assert phase > 0.05
    np.testing.assert_array_equal(out.u, out.y_ref)  # inputs filtered alike by default
    assert rec.name == "highpass"
    want = {"cutoff": 3.0, "order": 4, "zero_phase": zero_phase, "signals": "all"}
    assert rec.params == want


def test_causal_highpass_starts_in_steady_state():
    t = np.arange(3000) / FS
    e = _exp(np.full((3000, 1), 5.0), np.column_stack([np.full(3000, 9.81), np.sin(40 * t)]))
    (out,), _ = highpass([e], zero_phase=False)
    assert np.max(np.abs(out.u)) < 1e-9  # a constant offset gives no start-up transient
    assert np.max(np.abs(out.y_ref[:, 0])) < 1e-9


def test_highpass_outputs_only_leaves_inputs():
    rng = np.random.default_rng(0)
    e = _exp(rng.standard_normal((2000, 2)), rng.standard_normal((2000, 3)))
    (out,), rec = highpass([e], signals="outputs")
    np.testing.assert_array_equal(out.u, e.u)
    assert not np.allclose(out.y_ref, e.y_ref)
    assert rec.params["signals"] == "outputs"


def test_detrend_removes_line_and_records():
    n = 1000
    k = np.arange(n)
    rng = np.random.default_rng(1)
    noise = rng.standard_normal((n, 2))
    e = _exp(noise + 5.0, noise + np.column_stack([3.0 + 0.01 * k, -2.0 - 0.02 * k]))
    (lin,), rec = detrend([e])
    for col in range(2):
        slope, offset = np.polyfit(k, lin.y_ref[:, col], 1)
        assert abs(slope) < 1e-12 and abs(offset) < 1e-9
    assert abs(lin.u.mean()) < 1e-12
    assert rec == StepRecord("detrend", {"type": "linear", "signals": "all"})
    (const,), _ = detrend([e], type="constant", signals="outputs")
    np.testing.assert_allclose(const.y_ref.mean(axis=0), 0.0, atol=1e-12)
    assert abs(np.polyfit(k, const.y_ref[:, 0], 1)[0] - 0.01) < 1e-3  # trend kept
    np.testing.assert_array_equal(const.u, e.u)


def test_remove_delay_moves_impulse_response_onset():
    n, k0, d = 200, 50, 2
    u = np.zeros((n, 1))
    u[k0] = 1.0
    h = 0.8 ** np.arange(20)
    y = np.zeros((n, 2))
    y[k0 + d : k0 + d + 20, 0] = h  # response starts d samples after the impulse
    y[k0 + d : k0 + d + 20, 1] = -h
    e = _exp(u, y, y[:, :1])
    assert np.flatnonzero(e.y_ref[:, 0])[0] == k0 + d
    (out,), rec = remove_delay([e], delay=d)
    assert out.n_samples == n - d
    assert np.flatnonzero(out.u[:, 0])[0] == k0
    assert np.flatnonzero(out.y_ref[:, 0])[0] == k0
    assert np.flatnonzero(out.y_rov[:, 0])[0] == k0
    np.testing.assert_array_equal(out.y_ref[k0 : k0 + 20, 1], -h)
    assert rec.params == {"delay": 2}
    (same,), _ = remove_delay([e], delay=0)
    np.testing.assert_array_equal(same.y_ref, e.y_ref)


def test_split_sizes_as_in_the_thesis():
    rng = np.random.default_rng(2)
    e = _exp(rng.standard_normal((60000, 1)), rng.standard_normal((60000, 1)))
    (delayed,), _ = remove_delay([e], delay=2)
    train, val, rec = split([delayed])
    assert train[0].n_samples == 40000 and val[0].n_samples == 19998
    np.testing.assert_array_equal(train[0].u, delayed.u[:40000])
    np.testing.assert_array_equal(val[0].y_ref, delayed.y_ref[40000:])
    assert rec.params == {"train_seconds": 40.0, "validation_seconds": None}
    train, val, _ = split([e], train_seconds=40, validation_seconds=20)
    assert train[0].n_samples == 40000 and val[0].n_samples == 20000
    _, val, _ = split([e], train_seconds=30, validation_seconds=20)
    np.testing.assert_array_equal(val[0].u, e.u[40000:])  # the last 20 s
    with pytest.raises(ValueError, match="overlap"):
        split([delayed], train_seconds=40, validation_seconds=20)
    with pytest.raises(ValueError, match="whole number of samples"):
        split([e], train_seconds=40.0005)
    with pytest.raises(ValueError, match="nothing is left"):
        split([e], train_seconds=60)
    with pytest.raises(ValueError, match="positive"):
        split([e], train_seconds=-1.0)


def test_preprocess_chains_records_and_replays():
    rng = np.random.default_rng(3)
    n = 60000
    exps = [
        _exp(rng.standard_normal((n, 2)), rng.standard_normal((n, 3)) + 1.0, position=p)
        for p in (2, 3)
    ]
    before = exps[0].y_ref.copy()
    res = preprocess(exps)
    assert [r.name for r in res.history] == ["detrend", "highpass", "remove_delay", "split"]
    assert res.history[1].params["cutoff"] == 3.0 and res.history[1].params["order"] == 4
    assert [e.n_samples for e in res.experiments] == [40000, 40000]
    assert [e.n_samples for e in res.validation] == [19998, 19998]
    assert [e.position for e in res.validation] == [2, 3]
    np.testing.assert_array_equal(exps[0].y_ref, before)  # caller's data untouched
    # the recorded history replays to identical data, also through a dataset's JSON
    text = history_to_json(res.history)
    meta = CampaignMeta(1000.0, (2, 3), ("all",), mount_frames(0.1), history=text)
    replay = preprocess(exps, steps=history_from_json(meta.history))
    pairs = zip(
        res.experiments + res.validation, replay.experiments + replay.validation, strict=True
    )
    for a, b in pairs:
        np.testing.assert_array_equal(a.y_ref, b.y_ref)
        np.testing.assert_array_equal(a.u, b.u)
    assert replay.history == res.history
    # manual spec forms; without split there is no validation part
    res2 = preprocess(exps, steps=["detrend", ("remove_delay", {"delay": 3})])
    assert res2.validation == () and res2.experiments[0].n_samples == n - 3
    assert res2.history[1] == StepRecord("remove_delay", {"delay": 3})


def test_thesis_steps_are_records():
    assert all(isinstance(s, StepRecord) for s in THESIS_STEPS)


def test_bad_arguments_raise():
    rng = np.random.default_rng(4)
    e = _exp(rng.standard_normal((500, 1)), rng.standard_normal((500, 1)))
    with pytest.raises(ValueError, match="unknown step 'hipass'"):
        preprocess([e], steps=["hipass"])
    with pytest.raises(ValueError, match=r"unknown parameters \['cutof'\]"):
        preprocess([e], steps=[("highpass", {"cutof": 3.0})])
    with pytest.raises(ValueError, match="'split' must be the last step"):
        preprocess([e], steps=["split", "detrend"])
    with pytest.raises(TypeError, match="steps"):
        preprocess([e], steps=[42])
    with pytest.raises(TypeError, match="single one"):
        detrend(e)
    with pytest.raises(ValueError, match="at least one"):
        detrend([])
    with pytest.raises(ValueError, match="type"):
        detrend([e], type="quadratic")
    with pytest.raises(ValueError, match="signals"):
        detrend([e], signals="inputs")
    with pytest.raises(ValueError, match="cutoff"):
        highpass([e], cutoff=600.0)
    with pytest.raises(ValueError, match="cutoff"):
        highpass([e], cutoff=0.0)
    with pytest.raises(ValueError, match="order"):
        highpass([e], order=0)
    with pytest.raises(ValueError, match="zero_phase"):
        highpass([e], zero_phase="yes")
    short = _exp(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="10 samples"):
        highpass([short])
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="delay"):
            remove_delay([e], delay=bad)
    with pytest.raises(ValueError, match="leaves no data"):
        remove_delay([e], delay=499)
    with pytest.raises(TypeError, match="scalar"):
        StepRecord("x", {"a": [1, 2]})
    with pytest.raises(ValueError, match="exactly 'name' and 'parameters'"):
        StepRecord.from_dict({"name": "detrend"})
