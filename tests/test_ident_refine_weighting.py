"""How refine_roving weighs the recorded channels of the experiments (issue 16 item 3)."""

import warnings

import numpy as np
import pytest
from ident_systems import campaign

from ident import identify_roving
from ident.refine import refine_roving, residual_scales


def _undermodelled():
    # J = 5 experiments, l0 = 2 reference outputs recorded by all five, lj = 1 roving
    # output each; a 6-state truth fitted at order 4, so the fit must trade accuracy
    # between outputs (as the order-19 model of the simulator campaign does).
    rng = np.random.default_rng(0)
    _, exps = campaign(6, 1, 2, 1, 5, 900, rng, noise=0.02)
    train = [e.segment(0, 600) for e in exps]
    valid = [e.segment(600, 900) for e in exps]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = identify_roving(train, order=4, s=6)
    return model, train, valid


def test_output_weighting_does_not_trade_a_roving_output_for_the_references():
    model, train, valid = _undermodelled()
    # Channel weighting: each reference output counts 5 times. Measured: both reference
    # rows gain 0.07-0.11 VAF points at every position, the roving output at position 3
    # (the worst, 99.65 %) loses 0.20 on validation and 0.16 on training, so the
    # lowest validation VAF falls and the guard returns the start.
    old = refine_roving(model, train, valid, weighting="channel")
    assert old.weighting == "channel" and old.returned == "start"
    low_start = np.min(old.start_vaf)
    assert np.unravel_index(np.argmin(old.start_vaf), old.start_vaf.shape) == (2, 1)
    assert np.min(old.refined_vaf[:2] - old.start_vaf[:2]) > 0.05
    assert old.refined_vaf[2, 1] < old.start_vaf[2, 1] - 0.1
    assert np.min(old.refined_vaf) < low_start
    train_loss = model.vaf(train)[2, 1] - old.refined.vaf(train)[2, 1]
    assert train_loss > 0.1  # not overfitting: the training fit of that channel is worse
    # Output weighting (the default): every virtual output weighs the same. Measured:
    # the worst cell rises 99.65 -> 99.79 %, the lowest 99.65 -> 99.71 %, the mean
    # 99.83 -> 99.84 %: the refined model is returned.
    new = refine_roving(model, train, valid)
    assert new.weighting == "output" and new.returned == "refined"
    assert new.refined_vaf[2, 1] > new.start_vaf[2, 1] + 0.1
    assert np.min(new.refined_vaf) > low_start + 0.03
    assert np.mean(new.refined_vaf) > np.mean(new.start_vaf)
    assert "output weighting" in new.summary()


def test_residual_scales_give_every_virtual_output_the_same_total_weight():
    # Three experiments of unequal length; outputs 0, 1 the references, 2..4 roving.
    rows = [np.array([0, 1, 2]), np.array([0, 1, 3]), np.array([0, 1, 4])]
    lengths = [100, 200, 300]
    scales = residual_scales(rows, lengths, 5, "output")
    total = np.zeros(5)
    for r, n, s in zip(rows, lengths, scales, strict=True):
        np.add.at(total, r, n * s**2)
    np.testing.assert_allclose(total, 200.0)  # the mean record length, every output
    # Equal lengths: roving channels keep weight 1, references get 1 / J.
    eq = residual_scales(rows, [50, 50, 50], 5, "output")
    np.testing.assert_allclose(eq[0] ** 2, [1 / 3, 1 / 3, 1.0])
    for s in residual_scales(rows, lengths, 5, "channel"):
        np.testing.assert_array_equal(s, 1.0)


def test_the_cost_is_the_scaled_sum_of_squares():
    # The training cost of the output weighting: references at 1/J of the channel cost.
    model, train, valid = _undermodelled()
    chan = refine_roving(model, train, valid, weighting="channel", max_nfev=1)
    out = refine_roving(model, train, valid, weighting="output", max_nfev=1)
    r_c = chan.optimum.residuals.reshape(-1, 3)  # each experiment (600, l0 + lj)
    np.testing.assert_allclose(out.optimum.residuals.reshape(-1, 3)[:, :2], r_c[:, :2] / 5**0.5)
    np.testing.assert_allclose(out.optimum.residuals.reshape(-1, 3)[:, 2], r_c[:, 2])
    assert out.cost_history[0] == pytest.approx(
        0.5 * (np.sum(r_c[:, :2] ** 2) / 5 + np.sum(r_c[:, 2] ** 2)), rel=1e-9
    )


def test_bad_weighting_is_named():
    model, train, valid = _undermodelled()
    with pytest.raises(ValueError, match=r"weighting must be one of \('output', 'channel'\)"):
        refine_roving(model, train, valid, weighting="minimax")
    with pytest.raises(ValueError, match="weighting must be one of"):
        residual_scales([np.array([0])], [10], 1, "equal")
    with pytest.raises(ValueError, match=r"virtual outputs \[1\] are recorded by no experiment"):
        residual_scales([np.array([0])], [10], 2, "output")
    with pytest.raises(ValueError, match="one entry per experiment"):
        residual_scales([np.array([0])], [10, 20], 1, "output")
    with pytest.raises(ValueError, match="rows must index the 2 virtual outputs"):
        residual_scales([np.array([0, 2])], [10], 2, "output")
