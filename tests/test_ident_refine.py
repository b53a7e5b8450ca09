"""Prediction-error refinement across roving experiments (issue 16 item 3, ident.refine)."""

import dataclasses
import warnings

import control
import numpy as np
import pytest
from ident_systems import campaign, markov, random_stable, simulate

from ident import RovingExperiment, identify_roving
from ident.refine import R_MAX, RefinementResult, refine_roving


def _split(exps, n_train):
    return [e.segment(0, n_train) for e in exps], [e.segment(n_train, e.n_samples) for e in exps]


def _with_system(model, a, b, c, d):
    s = model.system
    system = control.ss(
        a, b, c, d, s.dt, inputs=list(s.input_labels), outputs=list(s.output_labels)
    )
    return dataclasses.replace(model, system=system)


def _setup(seed=1, noise=0.0, n_samples=900, system=None):
    rng = np.random.default_rng(seed)
    truth, exps = campaign(4, 2, 2, 1, 3, n_samples, rng, noise=noise, system=system)
    train, valid = _split(exps, 2 * n_samples // 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = identify_roving(train, order=4, s=6)
    return truth, train, valid, model


def _markov_error(model, truth):
    ref = markov(*truth)
    got = markov(model.A, model.B, model.C, model.D)
    return float(np.max(np.abs(got - ref)) / np.max(np.abs(ref)))


def test_refinement_recovers_the_true_model_from_a_perturbed_start():
    truth, train, valid, model = _setup()
    a, b, c, d = truth
    start = _with_system(model, 1.01 * a, b, c, d)  # A perturbed by 1 %
    result = refine_roving(start, train, valid)
    assert isinstance(result, RefinementResult)
    assert result.returned == "refined" and result.model is result.refined
    # Noise-free data: the training cost drops from 12.3 to rounding (measured 7e-27)
    # and the Markov parameters are the true ones (start 2.5e-2, refined 1e-15).
    assert result.cost_history[-1] < 1e-12 * result.cost_history[0]
    assert _markov_error(start, truth) > 1e-2
    assert _markov_error(result.model, truth) < 1e-8
    assert np.min(result.refined_vaf) > 99.999 > np.max(result.start_vaf)
    assert result.iterations >= 1 and result.seconds > 0
    assert result.model.x0_train.shape == (3, 4)
    assert "returned the refined model" in result.summary()


def test_prediction_criterion_reduces_the_prediction_error_of_a_perturbed_start():
    truth, train, valid, model = _setup(seed=2, noise=0.02)
    a, b, c, d = truth
    start = _with_system(model, 1.01 * a, b, c, d)
    result = refine_roving(start, train, valid, criterion="prediction", max_nfev=8)
    assert result.criterion == "prediction"
    # 2 % output noise, one-step prediction cost (noise floor about 1.08): measured
    # 1.292 -> 1.127 in 4 iterations, the Markov error 5.0e-3 -> 1.7e-3.
    assert result.cost_history[-1] < 0.9 * result.cost_history[0]
    assert _markov_error(result.refined, truth) < 0.5 * _markov_error(start, truth)
    assert result.returned == "refined"


def test_never_returns_a_model_that_is_worse_on_the_validation_data():
    # Training data of the true system, validation data of the (perturbed) start model:
    # refinement fits the training data and so gets worse on the validation data, and
    # the start must come back, flagged.
    truth, train, _, model = _setup()
    a, b, c, d = truth
    a_s = 1.01 * a
    start = _with_system(model, a_s, b, c, d)
    rng = np.random.default_rng(7)
    u = rng.standard_normal((300, 2))
    valid = []
    for pos in start.positions:
        rows = start.output_rows(pos)
        y = simulate(a_s, b, c[rows], d[rows], u, rng.standard_normal(4))
        valid.append(RovingExperiment(u=u, y_ref=y[:, :2], y_rov=y[:, 2:], position=pos))
    result = refine_roving(start, train, valid)
    assert result.returned == "start" and result.model is start
    assert result.refined is not None
    assert np.mean(result.refined_vaf) < np.mean(result.start_vaf)
    assert "not better on the validation data" in result.reason
    assert result.cost_history[-1] < result.cost_history[0]  # it did refine


def test_the_refined_model_stays_stable_when_the_data_pull_a_pole_outside():
    # The data come from a system with a pole at |z| = 1.004 (growing, short records):
    # the least-squares optimum is unstable, the parameterisation keeps |z| < R_MAX.
    rng = np.random.default_rng(5)
    a, b, c, d = random_stable(4, 2, 5, rng, radius=(0.5, 0.9))
    w, v = np.linalg.eig(a)
    k = int(np.argmax(np.abs(w)))
    w = w.copy()
    for i in range(4):  # move the largest pole (and its conjugate) to |z| = 1.004
        if np.isclose(abs(w[i]), abs(w[k])):
            w[i] = 1.004 * w[i] / abs(w[i])
    a_u = np.real(v @ np.diag(w) @ np.linalg.inv(v))
    _, train, valid, model = _setup(seed=5, system=(a_u, b, c, d), n_samples=450)
    start = _with_system(model, a_u * (0.99 / 1.004), b, c, d)
    assert np.max(np.abs(np.linalg.eigvals(start.A))) < 1
    result = refine_roving(start, train, valid)
    assert result.refined is not None
    rho = np.max(np.abs(np.linalg.eigvals(result.refined.A)))
    # The optimiser pushes the pole to the bound (measured 0.9999990 against R_MAX;
    # with the bound at 1.1 it converges to the true 1.004).
    assert rho < R_MAX
    assert rho > 0.999


def test_a_defective_start_is_returned_unrefined_with_the_reason():
    truth, train, valid, model = _setup()
    a = np.array([[0.5, 1.0, 0, 0], [0, 0.5, 0, 0], [0, 0, 0.3, 0], [0, 0, 0, -0.2]])
    start = _with_system(model, a, *truth[1:])
    result = refine_roving(start, train, valid)
    assert result.returned == "start" and result.refined is None
    assert "defective" in result.reason


def test_bad_input_is_named():
    _, train, valid, model = _setup(n_samples=300)
    with pytest.raises(TypeError, match="model must be a RovingModel"):
        refine_roving(model.system, train, valid)
    with pytest.raises(ValueError, match="criterion must be one of"):
        refine_roving(model, train, valid, criterion="output")
    with pytest.raises(ValueError, match="max_nfev must be a positive integer"):
        refine_roving(model, train, valid, max_nfev=0)
    with pytest.raises(ValueError, match="train must cover the model's positions"):
        refine_roving(model, train[:2], valid)
    with pytest.raises(TypeError, match="train must be a sequence"):
        refine_roving(model, train[0], valid)
    with pytest.raises(ValueError, match="valid must hold experiments at distinct"):
        refine_roving(model, train, [valid[0], valid[0]])
    foreign = dataclasses.replace(valid[0], position=99)
    with pytest.raises(ValueError, match=r"valid has positions \[99\]"):
        refine_roving(model, train, [foreign])


def test_the_optimum_holds_the_jacobian_and_residuals_at_the_refined_parameters():
    # What ident.uncertainty needs: theta, dr/dtheta and r at the optimum, in the layout
    # of RefinementOptimum. Rebuild the weighted residuals from optimum.matrices (and
    # the residual scales of the default weighting, "output": 1/sqrt(J) on the reference
    # channels) and compare with central differences along random directions.
    from ident import lsim

    _, train, valid, model = _setup(seed=3, noise=0.05)
    result = refine_roving(model, train, valid, method="trf")
    opt = result.optimum
    assert opt is not None and opt.criterion == "simulation"
    w, v = opt.output_weights, opt.input_weights
    by_pos = {e.position: e for e in train}

    def residuals(theta):
        a, b, c, d, x0 = opt.matrices(theta)
        out = []
        for j, pos in enumerate(model.positions):
            e, rows = by_pos[pos], model.output_rows(pos)
            y = np.hstack([e.y_ref, e.y_rov]) * w[rows]
            err = y - lsim(a, b, c[rows], d[rows], e.u * v, x0[j])
            out.append((err * opt.residual_scales[j][None, :]).ravel())
        return np.concatenate(out)

    assert opt.weighting == "output"
    for s in opt.residual_scales:  # l0 = 2 reference channels of J = 3 experiments
        np.testing.assert_allclose(s, [3**-0.5, 3**-0.5, 1.0])
    np.testing.assert_allclose(residuals(opt.theta), opt.residuals, rtol=1e-10, atol=1e-12)
    assert (
        opt.jacobian.shape
        == (opt.residuals.size, opt.theta.size)
        == (
            opt.channels.size,
            result.n_parameters,
        )
    )
    rows0 = model.output_rows(model.positions[0])
    np.testing.assert_array_equal(opt.channels[: 2 * len(rows0)], np.tile(rows0, 2))
    rng = np.random.default_rng(0)
    jac = opt.jacobian.toarray()
    for _ in range(3):
        dv = rng.standard_normal(opt.theta.size) * 1e-6 * (1 + np.abs(opt.theta))
        fd = (residuals(opt.theta + dv) - residuals(opt.theta - dv)) / 2
        np.testing.assert_allclose(jac @ dv, fd, rtol=0, atol=1e-5 * np.max(np.abs(fd)))
    # The refined system is the optimum's, weights undone.
    a, _, c, _, x0 = opt.matrices()
    np.testing.assert_allclose(result.refined.A, a)
    np.testing.assert_allclose(result.refined.C, c / w[:, None])
    np.testing.assert_allclose(result.refined.x0_train, x0)


def _weighted_data(opt, model, train):
    by_pos = {e.position: e for e in train}
    rows = [model.output_rows(p) for p in model.positions]
    us = [by_pos[p].u * opt.input_weights for p in model.positions]
    ys = [
        np.hstack([by_pos[p].y_ref, by_pos[p].y_rov]) * opt.output_weights[r]
        for p, r in zip(model.positions, rows, strict=True)
    ]
    return us, ys, rows


def test_analytic_normal_equations_match_the_finite_difference_jacobian():
    # ident.refine_gn forms J^T J and J^T r from forward sensitivities per mode without
    # the Jacobian: against the (FD) Jacobian least_squares kept at the optimum.
    from ident.refine_gn import normal_equations

    _, train, valid, model = _setup(seed=3, noise=0.05)
    opt = refine_roving(model, train, valid, method="trf").optimum
    cost, g, h, meat = normal_equations(opt, opt.theta, *_weighted_data(opt, model, train))
    jac, r = opt.jacobian.toarray(), opt.residuals
    assert cost == pytest.approx(0.5 * float(r @ r), rel=1e-12)
    # Measured: J^T J to 5e-9 of its largest entry (the FD error), J^T r (zero at the
    # optimum up to the FD error) to 6e-8 in absolute terms.
    np.testing.assert_allclose(h, jac.T @ jac, rtol=0, atol=1e-7 * np.max(np.abs(h)))
    np.testing.assert_allclose(g, jac.T @ r, rtol=0, atol=1e-6)
    # J^T S J, S the mean square of every (experiment, channel) of the residuals.
    exp = np.repeat(np.arange(len(opt.samples)), np.array(opt.samples) * 3)
    key = exp * 8 + opt.channels
    ms = np.bincount(key, r**2) / np.maximum(np.bincount(key), 1)
    ref = jac.T @ (jac * ms[key][:, None])
    np.testing.assert_allclose(meat, ref, rtol=0, atol=1e-7 * np.max(np.abs(ref)))
    # Away from the optimum the gradient is not zero: check it there too.
    theta = opt.theta + 1e-3 * np.random.default_rng(1).standard_normal(opt.theta.size)
    _, g1, _, _ = normal_equations(opt, theta, *_weighted_data(opt, model, train))
    step = 1e-6 * np.random.default_rng(2).standard_normal(opt.theta.size)
    up = normal_equations(opt, theta + step, *_weighted_data(opt, model, train))[0]
    down = normal_equations(opt, theta - step, *_weighted_data(opt, model, train))[0]
    assert g1 @ step == pytest.approx((up - down) / 2, rel=1e-5)


def test_gauss_newton_method_finds_the_optimum_of_trf():
    truth, train, valid, model = _setup()
    a, b, c, d = truth
    start = _with_system(model, 1.01 * a, b, c, d)
    result = refine_roving(start, train, valid, method="gauss-newton")
    assert result.returned == "refined"
    # Noise-free: cost 12.3 -> 1.3e-25 in 6 iterations, Markov error 3e-15.
    assert result.cost_history[-1] < 1e-12 * result.cost_history[0]
    assert _markov_error(result.model, truth) < 1e-8
    assert result.optimum.jacobian is None and result.iterations >= 1
    _, train, valid, model = _setup(seed=3, noise=0.05)
    trf = refine_roving(model, train, valid, method="trf")
    gn = refine_roving(model, train, valid, method="gauss-newton")
    # Same minimum (measured 6.50038784557 and 6.50038784361).
    assert gn.cost_history[-1] == pytest.approx(trf.cost_history[-1], rel=1e-8)
    assert gn.cost_history[-1] < gn.cost_history[0]
    ref = trf.refined
    assert _markov_error(gn.refined, (ref.A, ref.B, ref.C, ref.D)) < 1e-4


def test_method_is_checked():
    _, train, valid, model = _setup(n_samples=300)
    with pytest.raises(ValueError, match="method must be one of"):
        refine_roving(model, train, valid, method="lm")
    with pytest.raises(ValueError, match="method 'gauss-newton' needs criterion 'simulation'"):
        refine_roving(model, train, valid, method="gauss-newton", criterion="prediction")


def test_the_default_method_is_gauss_newton_for_simulation_and_trf_for_prediction():
    # "auto": the analytic normal equations where they exist (same minimum, faster, the
    # only one that fits the thesis scale), least_squares for the prediction error.
    _, train, valid, model = _setup(n_samples=600)
    sim = refine_roving(model, train, valid, max_nfev=3).optimum
    assert sim.jacobian is None and sim.gram is not None
    pred = refine_roving(model, train, valid, criterion="prediction", max_nfev=3).optimum
    assert pred.jacobian is not None
