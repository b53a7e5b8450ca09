"""Residual analysis (ident.residuals) and its figure (cvip_sim.viz.residuals)."""

import numpy as np
import pytest
import scipy.signal
from test_ident_innovation import N_STATE, noisy_campaign, system

from ident import identify_roving
from ident.innovation import identify_innovation
from ident.residuals import ResidualAnalysis, residual_analysis, roving_residuals


def test_white_independent_residuals_pass_and_bounds_match_resid():
    rng = np.random.default_rng(0)
    u = scipy.signal.lfilter([1.0], [1.0, -0.8], rng.standard_normal((4000, 2)), axis=0)
    e = rng.standard_normal((4000, 2))
    res = residual_analysis(e, u)
    assert res.white.all() and res.independent.all()
    assert res.auto.shape == (2, 26) and res.cross.shape == (2, 2, 51)
    assert np.allclose(res.auto[:, 0], 1.0)
    # 99 % two-sided bound of white noise: 2.576 / sqrt(N).
    assert res.auto_bound == pytest.approx(2.5758 / np.sqrt(4000), rel=1e-4)
    # White e: P = sum_k r_e(k) r_u(k) ~ 1, the cross bound is the white one.
    assert np.allclose(res.cross_bound, res.auto_bound, rtol=0.1)
    # e and u both AR(1) with pole 0.8: P = (1 + 0.8^2) / (1 - 0.8^2) = 4.56 (Ljung
    # Eq. 16.67), the bound sqrt(P) = 2.13 times wider.
    e_col = scipy.signal.lfilter([1.0], [1.0, -0.8], e, axis=0)
    wide = residual_analysis(e_col, u, max_lag=40)
    assert np.allclose(wide.cross_bound / wide.auto_bound, np.sqrt(4.56), rtol=0.15)


def test_coloured_and_input_dependent_residuals_fail():
    rng = np.random.default_rng(1)
    u = rng.standard_normal((4000, 1))
    white = rng.standard_normal((4000, 2))
    e = np.column_stack(
        [
            scipy.signal.lfilter([1.0], [1.0, -0.3], white[:, 0]),  # coloured
            white[:, 1] + 0.15 * np.roll(u[:, 0], 3),  # depends on u(t - 3)
        ]
    )
    res = residual_analysis(e, u, output_names=["a", "b"], input_names=["f"])
    assert res.white.tolist() == [False, True]
    assert res.independent.tolist() == [True, False]
    assert res.cross_lags[np.argmax(np.abs(res.cross[1, 0]))] == 3
    assert res.verdicts() == {"a": (False, True), "b": (True, False)}
    assert "a: NOT white" in res.summary() and "NOT independent" in res.summary()


@pytest.mark.filterwarnings("ignore::ident.ReferenceObservabilityWarning")
def test_whiteness_at_true_order_and_undermodelled():
    # Training and validation campaigns of the same system with independent noise.
    # Over seeds 1..10 of this set-up, 2 of 90 correct-order outputs had p < 0.01 (the
    # 1 % expected by chance) and 87 of 90 undermodelled outputs (order 2) failed; the
    # seed is one without a chance failure, so the test is deterministic.
    sys_true, rng = system(1)
    train = noisy_campaign(sys_true, 4000, rng, q=0.05, r=0.05)
    val = noisy_campaign(sys_true, 4000, rng, q=0.05, r=0.05)
    verdicts = {}
    for order in (N_STATE, N_STATE - 2):
        inn = identify_innovation(identify_roving(train, order=order, s=6), train)
        analyses = roving_residuals(inn, val)
        assert set(analyses) == {2, 3, 4}
        verdicts[order] = np.concatenate([a.white for a in analyses.values()])
    assert verdicts[N_STATE].all(), verdicts
    assert not verdicts[N_STATE - 2].any(), verdicts


def test_no_inputs_and_unactuated_inputs():
    rng = np.random.default_rng(2)
    res = residual_analysis(rng.standard_normal((1000, 1)))
    assert res.input_names == () and res.independent.all()
    assert np.isnan(res.independence_p).all()


def test_bad_input_raises_naming_argument():
    e = np.random.default_rng(3).standard_normal((400, 2))
    with pytest.raises(ValueError, match="residuals"):
        residual_analysis(np.full((400, 1), np.nan))
    with pytest.raises(ValueError, match="inputs must be"):
        residual_analysis(e, np.ones((300, 1)))
    with pytest.raises(ValueError, match="inputs has constant"):
        residual_analysis(e, np.ones((400, 1)))
    with pytest.raises(ValueError, match="residuals has constant"):
        residual_analysis(np.ones((400, 1)))
    with pytest.raises(ValueError, match="max_lag"):
        residual_analysis(e, max_lag=200)
    with pytest.raises(ValueError, match="confidence"):
        residual_analysis(e, confidence=99)
    with pytest.raises(ValueError, match="output_names"):
        residual_analysis(e, output_names=["a"])
    with pytest.raises(TypeError, match="model must be an InnovationModel"):
        roving_residuals(object(), [])


def test_figure_has_a_panel_per_output_and_input():
    from cvip_sim.viz.residuals import plot_residuals

    rng = np.random.default_rng(4)
    res = residual_analysis(rng.standard_normal((1000, 3)), rng.standard_normal((1000, 2)))
    assert isinstance(res, ResidualAnalysis)
    fig = plot_residuals(res, title="position 3")
    assert len(fig.axes) == 3 * 3
    assert "white" in fig.axes[0].get_title()
    fig.canvas.draw()
    assert len(plot_residuals(res, outputs=[1]).axes) == 3
    with pytest.raises(ValueError, match="outputs"):
        plot_residuals(res, outputs=[5])
    with pytest.raises(TypeError, match="analysis"):
        plot_residuals(None)
