"""Innovation model of a roving model (ident.innovation, thesis 4-2-2)."""

import numpy as np
import pytest
import scipy.linalg as sla
from ident_systems import random_stable

from ident import identify_roving
from ident.experiment import RovingExperiment
from ident.innovation import InnovationModel, identify_innovation
from ident.simulate import lsim

N_STATE, M_IN, L0, LJ, N_EXP = 4, 2, 2, 1, 3
Q_W, R_V = 0.3, 0.1  # process and measurement noise variances (white, independent)


def noisy_campaign(system, n_samples, rng, q=Q_W, r=R_V):
    """Roving campaign of ``x+ = A x + B u + w``, ``y = C x + D u + v`` (cov q I, r I)."""
    a, b, c, d = system
    n, lv = a.shape[0], c.shape[0]
    u = rng.standard_normal((n_samples, b.shape[1]))
    b_all = np.hstack([b, np.eye(n), np.zeros((n, lv))])
    d_all = np.hstack([d, np.zeros((lv, n)), np.eye(lv)])
    exps = []
    for j in range(N_EXP):
        w = np.sqrt(q) * rng.standard_normal((n_samples, n))
        v = np.sqrt(r) * rng.standard_normal((n_samples, lv))
        y = lsim(a, b_all, c, d_all, np.hstack([u, w, v]), rng.standard_normal(n))
        rov = y[:, L0 + j * LJ : L0 + (j + 1) * LJ]
        exps.append(RovingExperiment(u=u, y_ref=y[:, :L0], y_rov=rov, position=j + 2))
    return exps


def system(seed=1):
    rng = np.random.default_rng(seed)
    return random_stable(N_STATE, M_IN, L0 + N_EXP * LJ, rng), rng


def true_filter(a, c, q, r):
    """Steady-state Kalman predictor ``(K, R_e)`` of ``(A, C, q I, r I)``."""
    p = sla.solve_discrete_are(a.T, c.T, q * np.eye(a.shape[0]), r * np.eye(c.shape[0]))
    re = c @ p @ c.T + r * np.eye(c.shape[0])
    return a @ p @ c.T @ np.linalg.inv(re), re


def predictor_markov(a, c, k, count=12):
    """``C (A - K C)^i K``, ``i < count``: invariant under a change of state basis."""
    out, x = [], k
    for _ in range(count):
        out.append(c @ x)
        x = (a - k @ c) @ x
    return np.stack(out)


def errors(inn, sys_true):
    a, _, c, _ = sys_true
    out = []
    for pred in (*inn.experiments, inn.reference):
        k_t, re_t = true_filter(a, c[pred.rows], Q_W, R_V)
        m_t = predictor_markov(a, c[pred.rows], k_t)
        m_i = predictor_markov(inn.model.A, inn.model.C[pred.rows], pred.K)
        out.append(
            (
                np.linalg.norm(m_i - m_t) / np.linalg.norm(m_t),
                np.linalg.norm(pred.innovation_cov - re_t) / np.linalg.norm(re_t),
            )
        )
    return np.array(out)


@pytest.fixture(scope="module")
def fitted():
    sys_true, rng = system()
    out = {}
    for n_samples in (4000, 16000):
        exps = noisy_campaign(sys_true, n_samples, rng)
        model = identify_roving(exps, order=N_STATE, s=6)
        out[n_samples] = (identify_innovation(model, exps), exps)
    return sys_true, out


def test_gain_and_covariance_match_true_kalman_filter(fitted):
    # Tolerance ~ 1/sqrt(N): relative error of the predictor Markov parameters
    # C (A - K C)^i K below 10/sqrt(N), of R_e below 3/sqrt(N) (0.158 / 0.047 at
    # N = 4000, 0.079 / 0.024 at N = 16000), for every experiment's predictor and the
    # pooled reference predictor.
    sys_true, out = fitted
    for n_samples, (inn, _) in out.items():
        err = errors(inn, sys_true)
        assert err[:, 0].max() < 10 / np.sqrt(n_samples), (n_samples, err)
        assert err[:, 1].max() < 3 / np.sqrt(n_samples), (n_samples, err)


def test_zero_gain_is_far_from_true_filter(fitted):
    # The comparison above is sensitive: the Kalman gain is far from zero here.
    sys_true, _ = fitted
    a, _, c, _ = sys_true
    k_t, _ = true_filter(a, c[:L0], Q_W, R_V)
    assert np.linalg.norm(predictor_markov(a, c[:L0], k_t)) > 0.3


def test_predictor_state_space_and_one_step_prediction(fitted):
    _, out = fitted
    inn, exps = out[4000]
    assert isinstance(inn, InnovationModel)
    pred = inn.predictor_for(3)
    sys_p = pred.predictor
    assert sys_p.ninputs == M_IN + L0 + LJ and sys_p.noutputs == L0 + LJ
    assert sys_p.dt == inn.system.dt
    assert np.max(np.abs(np.linalg.eigvals(sys_p.A))) < 1
    e = exps[1]
    res = inn.residuals(e)
    # One-step errors are the innovations: their covariance is R_e (after the transient).
    cov = np.cov(res[100:].T)
    assert np.allclose(cov, pred.innovation_cov, rtol=0.15, atol=0.02)
    # The predictor beats pure simulation and the 5-step prediction lies in between.
    y = np.hstack([e.y_ref, e.y_rov])
    sim = inn.model.simulate([e])[0]
    mse = [np.mean((y - p) ** 2) for p in (inn.predict(e, 1), inn.predict(e, 5), sim)]
    assert mse[0] < mse[1] < mse[2]
    # The one-step prediction is the response of the control.StateSpace predictor to
    # [u, y] (from x0 = 0 here: the difference decays with A - K C).
    import control

    resp = control.forced_response(sys_p, U=np.hstack([e.u, y]).T, X0=np.zeros(N_STATE))
    assert np.allclose(resp.outputs.T[200:], inn.predict(e)[200:], atol=1e-6)


def test_steps_large_tends_to_simulation(fitted):
    _, out = fitted
    inn, exps = out[4000]
    e = exps[0]
    far = inn.predict(e, 200)
    sim = inn.model.simulate([e])[0]
    tail = slice(400, None)
    assert np.sqrt(np.mean((far[tail] - sim[tail]) ** 2)) < 0.1 * np.std(sim)


def test_reference_only_prediction(fitted):
    _, out = fitted
    inn, exps = out[4000]
    e = exps[2]
    assert inn.predict(e, reference_only=True).shape == (e.n_samples, L0)
    assert inn.predictor_for(None) is inn.reference


def test_bad_input_raises_naming_argument(fitted):
    _, out = fitted
    inn, exps = out[4000]
    model = inn.model
    with pytest.raises(TypeError, match="model must be a RovingModel"):
        identify_innovation(object(), exps)
    with pytest.raises(TypeError, match="experiments must be a sequence"):
        identify_innovation(model, exps[0])
    with pytest.raises(ValueError, match="experiments must cover"):
        identify_innovation(model, exps[:2])
    with pytest.raises(ValueError, match="future must"):
        identify_innovation(model, exps, future=1)
    with pytest.raises(ValueError, match="past must"):
        identify_innovation(model, exps, past=0)
    short = [
        RovingExperiment(
            u=e.u[:100], y_ref=e.y_ref[:100], y_rov=e.y_rov[:100], position=e.position
        )
        for e in exps
    ]
    with pytest.raises(ValueError, match="experiments: the record at position 2"):
        identify_innovation(model, short)
    with pytest.raises(ValueError, match="steps must"):
        inn.predict(exps[0], 0)
    with pytest.raises(TypeError, match="experiment must be a RovingExperiment"):
        inn.predict(exps[0].u)
    with pytest.raises(ValueError, match="position must be one of"):
        inn.predictor_for(99)
