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
