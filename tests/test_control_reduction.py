"""Square-root balanced truncation of discrete systems (cvip_sim.control.reduction)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from test_control_models import cvip_test_plant

from cvip_sim.control.reduction import (
    balanced_truncation,
    gramian_factors,
    hankel_order,
    hankel_singular_values,
)
from cvip_sim.control.statespace import freqresp, make_ss, matrices, stein

DT = 1e-3


def random_stable(n: int, m: int, p: int, seed: int) -> control.StateSpace:
    """Lightly damped modes between 5 and 450 Hz, coupled by a random basis change."""
    rng = np.random.default_rng(seed)
    blocks = []
    for f in np.geomspace(5.0, 450.0, n // 2):
        zeta = rng.uniform(0.005, 0.1)
        r = np.exp(-zeta * 2 * np.pi * f * DT)
        th = 2 * np.pi * f * DT * np.sqrt(1 - zeta**2)
        blocks.append(r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
    A = np.zeros((n, n))
    for i, b in enumerate(blocks):
        A[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = b
    T = rng.standard_normal((n, n)) + 3 * np.eye(n)
    A = np.linalg.solve(T, A @ T)
    B = rng.standard_normal((n, m)) * np.geomspace(1, 1e-3, n)[:, None]
    C = rng.standard_normal((p, n))
    D = rng.standard_normal((p, m))
    return make_ss(
        A, B, C, D, DT, inputs=[f"u{i}" for i in range(m)], outputs=[f"y{i}" for i in range(p)]
    )


def worst_error(sys, red) -> float:
    """Largest singular value of G - G_r on a grid dense around every pole."""
    poles = np.linalg.eigvals(sys.A)
    f_poles = np.abs(np.angle(poles)) / (2 * np.pi * DT)
    grid = [np.linspace(0.0, 500.0, 1001)]
    grid += [fp + np.linspace(-1.0, 1.0, 41) for fp in f_poles]
    f = np.clip(np.concatenate(grid), 0.0, 500.0)
    e = freqresp(sys, f) - freqresp(red, f)
    return float(np.max(np.linalg.svd(e, compute_uv=False)))


@pytest.fixture(scope="module")
def system():
    return random_stable(24, 2, 3, seed=1)


def test_the_error_stays_between_the_lower_and_the_a_priori_bound(system):
    hsv = hankel_singular_values(system)
    for r in (4, 8, 14):
        red = balanced_truncation(system, r)
        assert red.order == r and red.system.nstates == r
        assert red.error_bound == pytest.approx(2 * hsv[r:].sum(), rel=1e-12)
        err = worst_error(system, red.system)
        # ||G - G_r||_inf >= sigma_{r+1} for any order-r model; <= 2 sum of the tail
        assert hsv[r] * (1 - 1e-6) <= err <= red.error_bound
        assert np.max(np.abs(np.linalg.eigvals(red.system.A))) < 1
        assert list(red.system.input_labels) == ["u0", "u1"]
        assert list(red.system.output_labels) == ["y0", "y1", "y2"]


def test_the_full_order_projection_balances_the_realisation(system):
    # Discrete truncations are not balanced themselves (their Gramians differ from
    # Sigma_r by A12 Sigma_2 A12^T); the full-order projection is, exactly.
    full = balanced_truncation(system, system.nstates)
    A, B, C, _ = matrices(full.system)
    P = stein(A, A.T, B @ B.T)
    Q = stein(A.T, A, C.T @ C)
    s = full.hankel_singular_values
    np.testing.assert_allclose(P, np.diag(s), atol=1e-8 * s[0])
    np.testing.assert_allclose(Q, np.diag(s), atol=1e-8 * s[0])
    assert full.error_bound == 0.0
    f = np.linspace(0.0, 500.0, 301)
    ref = freqresp(system, f)
    assert np.abs(freqresp(full.system, f) - ref).max() < 1e-8 * np.abs(ref).max()


def test_hankel_singular_values_do_not_depend_on_the_realisation(system):
    rng = np.random.default_rng(3)
    A, B, C, D = matrices(system)
    T = rng.standard_normal((24, 24)) + 5 * np.eye(24)
    T = T * np.geomspace(1e-3, 1e3, 24)[None, :]  # states in very different units
    other = make_ss(np.linalg.solve(T, A @ T), np.linalg.solve(T, B), C @ T, D, DT)
    a, b = hankel_singular_values(system), hankel_singular_values(other)
    np.testing.assert_allclose(b[:16], a[:16], rtol=1e-6)


def test_gramian_factors_solve_the_lyapunov_equations(system):
    lc, lo = gramian_factors(system)
    A, B, C, _ = matrices(system)
    P, Q = lc @ lc.T, lo @ lo.T
    assert np.linalg.norm(A @ P @ A.T + B @ B.T - P) < 1e-9 * np.linalg.norm(P)
    assert np.linalg.norm(A.T @ Q @ A + C.T @ C - Q) < 1e-9 * np.linalg.norm(Q)


def test_rtol_chooses_the_smallest_order_within_the_bound(system):
    hsv = hankel_singular_values(system)
    for rtol in (1e-1, 1e-3, 1e-6):
        red = balanced_truncation(system, rtol=rtol)
        r = red.order
        assert red.error_bound <= rtol * hsv[0]
        assert 2 * hsv[r - 1 :].sum() > rtol * hsv[0]
        assert r == hankel_order(hsv, rtol)
    assert hankel_order(np.array([2.0, 1.0, 0.5]), 10.0) == 0
    assert hankel_order(np.array([2.0, 1.0, 0.5]), 0.9) == 2


def test_the_cvip_plant_keeps_its_response_in_the_passband():
    plant = cvip_test_plant()
    red = balanced_truncation(plant, plant.nstates - 1)
    f = np.linspace(1.0, 450.0, 2000)
    err = np.abs(freqresp(plant, f) - freqresp(red.system, f)).max()
    assert err <= red.error_bound


def test_a_realisation_with_gramians_decades_apart_keeps_the_bound():
    # P_ps,vc C_vc of the test plant (41 states): with A balanced alone its Gramian
    # factors had norms 1.8 and 4.8e6, the Hankel singular values from the 24th on were
    # wrong by up to 10x, and these truncations missed their bound 1.17 and 2.96 times
    # (0.62 and 0.63 with the Gramians' diagonals equalised first).
    from test_control_models import cold_plate_noise_model

    from cvip_sim.control.feedforward import shaker_feedforward
    from cvip_sim.control.statespace import select, series

    plant = cvip_test_plant(delay=2)
    c_vc = shaker_feedforward(plant, cold_plate_noise_model(), u=["vc_1"], y=["cold_plate_az"])
    h_ys = series(select(plant, inputs=["vc_1"], outputs=["piezo_1"]), c_vc)
    for r in (21, 23):
        red = balanced_truncation(h_ys, r)
        assert worst_error(h_ys, red.system) <= red.error_bound, r


def test_an_unstable_system_or_a_bad_order_is_refused(system):
    unstable = make_ss(np.array([[1.01]]), [[1.0]], [[1.0]], [[0.0]], DT)
    with pytest.raises(ValueError, match="stable"):
        balanced_truncation(unstable, 1)
    with pytest.raises(ValueError, match="stable"):
        hankel_singular_values(unstable)
    with pytest.raises(ValueError, match="exactly one"):
        balanced_truncation(system)
    with pytest.raises(ValueError, match="exactly one"):
        balanced_truncation(system, 3, rtol=1e-3)
    with pytest.raises(ValueError, match="order"):
        balanced_truncation(system, 25)
    with pytest.raises(TypeError, match="order"):
        balanced_truncation(system, 2.5)
    with pytest.raises(ValueError, match="rtol"):
        balanced_truncation(system, rtol=0.0)
    with pytest.raises(ValueError, match=r"discrete|continuous|sampling"):
        balanced_truncation(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), 1)
    with pytest.raises(ValueError, match="descending"):
        hankel_order(np.array([1.0, 2.0]), 0.1)
    with pytest.raises(ValueError, match="finite"):
        hankel_order(np.array([1.0, np.nan]), 0.1)


def _with_slow_modes(fast: control.StateSpace, poles, seed: int):
    """``fast`` plus first-order modes at ``poles``, all mixed by a random basis change.

    Returns the mixed system and the exact response of the slow modes alone.
    """
    rng = np.random.default_rng(seed)
    A, B, C, D = matrices(fast)
    n, k = A.shape[0], len(poles)
    bs = rng.standard_normal((k, B.shape[1]))
    cs = rng.standard_normal((C.shape[0], k))
    Ab = np.block([[A, np.zeros((n, k))], [np.zeros((k, n)), np.diag(poles)]])
    Bb, Cb = np.vstack([B, bs]), np.hstack([C, cs])
    T = rng.standard_normal((n + k, n + k)) + 3 * np.eye(n + k)
    names = {"inputs": list(fast.input_labels), "outputs": list(fast.output_labels)}
    mixed = make_ss(np.linalg.solve(T, Ab @ T), np.linalg.solve(T, Bb), Cb @ T, D, DT, **names)
    slow = make_ss(np.diag(poles), bs, cs, np.zeros_like(D), DT, **names)
    return mixed, slow


def test_drop_slow_modes_removes_exactly_the_slow_terms(system):
    from cvip_sim.control.reduction import drop_slow_modes

    # A drift mode as PO-MOESP leaves it after Listing B.27 (|z| = 1 - 1e-8) and a
    # 0.02 Hz mode; the 5 Hz mode of the fast part stays (min_hz = 0.05).
    poles = [1 - 1e-8, np.exp(-2 * np.pi * 0.02 * DT)]
    mixed, slow = _with_slow_modes(system, poles, seed=3)
    kept = drop_slow_modes(mixed, 0.05)
    assert kept.nstates == system.nstates
    assert list(kept.input_labels) == list(system.input_labels)
    assert list(kept.output_labels) == list(system.output_labels)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(kept.A)),
        np.sort_complex(np.linalg.eigvals(system.A)),
        rtol=1e-9,
    )
    f = np.array([0.0, 0.01, 0.1, 1.0, 5.0, 50.0, 450.0])
    np.testing.assert_allclose(freqresp(kept, f), freqresp(system, f), rtol=1e-7, atol=1e-9)
    # the mixed system itself is the sum of both (the check has something to find); its
    # DC gain of 1e8 is ill-conditioned in the mixed basis, hence the looser tolerance
    np.testing.assert_allclose(
        freqresp(mixed, f), freqresp(system, f) + freqresp(slow, f), rtol=1e-3, atol=1e-9
    )
    assert np.abs(freqresp(slow, f[:1])).max() > 1e6 * np.abs(freqresp(system, f[:1])).max()


def test_drop_slow_modes_keeps_a_fast_system_and_can_drop_everything(system):
    from cvip_sim.control.reduction import drop_slow_modes

    assert drop_slow_modes(system, 1.0) is system
    none_left = drop_slow_modes(system, 499.0)
    assert none_left.nstates == 0
    np.testing.assert_array_equal(np.asarray(none_left.D), np.asarray(system.D))


def test_drop_slow_modes_refuses_bad_arguments(system):
    from cvip_sim.control.reduction import drop_slow_modes

    for bad in (0.0, -1.0, np.nan, 500.0):
        with pytest.raises(ValueError, match="min_hz"):
            drop_slow_modes(system, bad)
    with pytest.raises(ValueError, match="discrete"):
        drop_slow_modes(control.ss(-1.0, 1.0, 1.0, 0.0), 0.1)
    # two coupled real poles 2e-7 Hz either side of min_hz cannot be told apart
    a = [np.exp(-2 * np.pi * f * DT) for f in (0.0500001, 0.0499999)]
    close = make_ss([[a[0], 1.0], [0.0, a[1]]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]], DT)
    with pytest.raises(ValueError, match="too close"):
        drop_slow_modes(close, 0.05)
