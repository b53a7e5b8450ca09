"""State-space tools of cvip_sim.control: factorisations, causal parts, pseudo-inverse."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import linalg

from cvip_sim.control.factorization import inner_outer, outer_inner, pinv
from cvip_sim.control.interconnect import close_loop
from cvip_sim.control.realization import diagonal_scaling, minimal_realization, system_balance
from cvip_sim.control.statespace import (
    freqresp,
    h2_norm_squared,
    make_ss,
    select,
    series,
    stein,
    vstack,
)
from cvip_sim.control.twosided import (
    TwoSided,
    adjoint,
    causal_adleft,
    causal_adright,
    causal_part,
    split_adleft,
    split_adright,
    split_stable,
)

DT = 1e-3
F = np.concatenate([[0.0], np.geomspace(0.1, 499.9, 300)])


def random_stable(rng, n, p, m, *, radius=0.95, feedthrough=True):
    """A random stable discrete system with poles of modulus <= radius."""
    A = rng.standard_normal((n, n))
    A *= radius / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-12)
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    D = rng.standard_normal((p, m)) if feedthrough else np.zeros((p, m))
    return make_ss(
        A, B, C, D, DT, inputs=[f"u{i}" for i in range(m)], outputs=[f"y{i}" for i in range(p)]
    )


def ch(x):
    return np.conj(np.swapaxes(x, 1, 2))


def rel_err(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("feedthrough", [True, False], ids=["D", "D=0 (singular DARE)"])
@pytest.mark.parametrize("shape", [(3, 2), (2, 2)])
def test_inner_outer_allpass_minphase_and_exact(shape, feedthrough):
    rng = np.random.default_rng(1)
    g = random_stable(rng, 6, *shape, feedthrough=feedthrough)
    gi, go = inner_outer(g)
    fi = freqresp(gi, F)
    assert np.max(np.abs(ch(fi) @ fi - np.eye(shape[1]))) < 1e-8
    assert go.noutputs == go.ninputs == shape[1]
    assert np.max(np.abs(np.linalg.eigvals(go.A))) < 1
    assert np.max(np.abs(np.linalg.eigvals(pinv(go).A))) < 1  # zeros of G_o inside
    assert rel_err(freqresp(gi, F) @ freqresp(go, F), freqresp(g, F)) < 1e-8
    assert rel_err(freqresp(series(gi, go), F), freqresp(g, F)) < 1e-8
    assert list(go.input_labels) == list(g.input_labels)
    assert list(gi.output_labels) == list(g.output_labels)


def test_inner_outer_of_a_pure_delay_puts_the_delay_in_the_inner_factor():
    # z^-2: the outer factor is a constant, the inner factor the whole delay
    g = make_ss(np.array([[0.0, 0], [1, 0]]), [[1.0], [0]], [[0.0, 1]], [[0.0]], DT)
    gi, go = inner_outer(g)
    assert np.allclose(freqresp(go, F), 1.0, atol=1e-10)
    assert np.allclose(freqresp(gi, F)[:, 0, 0], np.exp(-2j * np.pi * F * DT * 2), atol=1e-10)


def test_outer_inner_coinner_and_exact():
    rng = np.random.default_rng(2)
    g = random_stable(rng, 5, 2, 3)
    go, gi = outer_inner(g)
    fi = freqresp(gi, F)
    assert np.max(np.abs(fi @ ch(fi) - np.eye(2))) < 1e-8
    assert np.max(np.abs(np.linalg.eigvals(pinv(go).A))) < 1
    assert rel_err(freqresp(go, F) @ fi, freqresp(g, F)) < 1e-8


def test_factorisations_reject_bad_input():
    rng = np.random.default_rng(3)
    with pytest.raises(ValueError, match="wide"):
        inner_outer(random_stable(rng, 3, 1, 2))
    with pytest.raises(ValueError, match="tall"):
        outer_inner(random_stable(rng, 3, 2, 1))
    with pytest.raises(ValueError, match="discrete-time"):
        inner_outer(control.ss([[-1.0]], [[1.0]], [[1.0]], [[1.0]]))
    with pytest.raises(ValueError, match="stable"):
        inner_outer(make_ss([[1.2]], [[1.0]], [[1.0]], [[1.0]], DT))
    # a zero on the unit circle (z = 1): no outer factor with a stable inverse
    with pytest.raises(ValueError, match="unit circle"):
        inner_outer(make_ss([[0.5]], [[1.0]], [[-0.5]], [[1.0]], DT))


@pytest.mark.parametrize("weight", [0.0, 1e-3])
def test_a_double_zero_at_dc_is_rejected_whatever_the_riccati_solver_returns(weight):
    # [G; D2; w]: G = (z - 1)^2 / (z (z - 0.5)) has an acceleration-like double zero at
    # DC, the second-difference weight D2 = (z - 1)^2 / (4 z^2) too, and only the flat
    # weight w makes the stack regular. With w = 0 rounding splits the double zero into
    # two zeros just inside the disk, which the spectral radius of A - B F misses.
    def named(num, den, out):
        s = control.ss(control.tf(num, den, DT))
        return make_ss(s.A, s.B, s.C, s.D, DT, inputs=["u"], outputs=[out])

    g = named([1.0, -2.0, 1.0], [1.0, -0.5, 0.0], "g")
    d2 = named([0.25, -0.5, 0.25], [1.0, 0.0, 0.0], "d2")
    flat = make_ss(
        np.zeros((0, 0)),
        np.zeros((0, 1)),
        np.zeros((1, 0)),
        [[weight]],
        DT,
        inputs=["u"],
        outputs=["w"],
    )
    stacked = vstack(g, d2, flat)
    if weight == 0.0:
        with pytest.raises(ValueError, match="unit circle at 0 Hz"):
            inner_outer(stacked)
    else:
        gi, go = inner_outer(stacked)
        assert np.max(np.abs(np.linalg.eigvals(pinv(go).A))) < 1
        assert rel_err(freqresp(series(gi, go), F), freqresp(stacked, F)) < 1e-8


def test_adjoint_is_the_conjugate_transpose_on_the_unit_circle():
    rng = np.random.default_rng(4)
    g = random_stable(rng, 4, 2, 3)
    assert np.max(np.abs(adjoint(g).freqresp(F) - ch(freqresp(g, F)))) < 1e-12
    assert np.max(np.abs(adjoint(adjoint(g)).freqresp(F) - freqresp(g, F))) < 1e-12
    assert adjoint(g).input_labels == list(g.output_labels)


def test_causal_plus_anticausal_equals_the_original():
    rng = np.random.default_rng(5)
    # bilateral realisation: two poles inside, two outside the unit circle
    A = np.diag([0.5, -0.3, 1.7, -2.5])
    g = make_ss(
        A,
        rng.standard_normal((4, 2)),
        rng.standard_normal((3, 4)),
        rng.standard_normal((3, 2)),
        DT,
    )
    t = split_stable(g)
    assert np.max(np.abs(t.freqresp(F) - freqresp(g, F))) < 1e-10
    whole = t.causal_part().nstates + t.anticausal.nstates
    assert whole == 4
    c = freqresp(causal_part(g), F) + t.anticausal_part().freqresp(F)
    assert np.max(np.abs(c - freqresp(g, F))) < 1e-10
    with pytest.raises(ValueError, match="unit circle"):
        split_stable(make_ss([[1.0]], [[1.0]], [[1.0]], [[0.0]], DT))


def test_causal_part_keeps_exactly_the_nonnegative_lags():
    # G = 0.5 z + 1 + 0.25 z^-1 (a two-sided FIR): [G]_+ = 1 + 0.25 z^-1
    fir = make_ss([[0.0]], [[1.0]], [[0.25]], [[1.0]], DT)
    lead = make_ss([[0.0]], [[1.0]], [[0.5]], [[0.0]], DT)  # adjoint is 0.5 z
    g = TwoSided(fir, lead)
    z = np.exp(2j * np.pi * F * DT)
    assert np.allclose(g.freqresp(F)[:, 0, 0], 0.5 * z + 1 + 0.25 / z)
    assert np.allclose(freqresp(g.causal_part(), F)[:, 0, 0], 1 + 0.25 / z)
    x = np.zeros((9, 1))
    x[4] = 1.0
    assert np.allclose(g.apply(x)[:, 0], [0, 0, 0, 0.5, 1, 0.25, 0, 0, 0])


def test_listings_b14_b15_match_the_two_sided_products():
    rng = np.random.default_rng(6)
    g1 = random_stable(rng, 4, 2, 3)
    g2 = random_stable(rng, 3, 2, 3)
    g3 = random_stable(rng, 5, 2, 2)
    right = split_adright(g1, g2)
    assert np.max(np.abs(right.freqresp(F) - freqresp(g1, F) @ ch(freqresp(g2, F)))) < 1e-10
    left = split_adleft(g3, g1)
    assert np.max(np.abs(left.freqresp(F) - ch(freqresp(g3, F)) @ freqresp(g1, F))) < 1e-10
    # B.15 / B.14 return the causal parts with the states of the non-adjoint factor
    assert causal_adright(g1, g2).nstates == g1.nstates
    assert causal_adleft(g3, g1).nstates == g1.nstates
    prod = TwoSided.from_causal(g1) @ adjoint(g2)
    assert np.max(np.abs(freqresp(causal_adright(g1, g2), F) - freqresp(prod.causal, F))) < 1e-10
    with pytest.raises(ValueError, match="mismatch"):
        causal_adright(g1, make_ss(g2.A, g2.B, g2.C, g2.D, 2 * DT))


def test_two_sided_h2_norm_is_the_sum_of_both_parts():
    rng = np.random.default_rng(7)
    g = split_stable(
        make_ss(
            np.diag([0.6, 1.5]),
            rng.standard_normal((2, 1)),
            rng.standard_normal((1, 2)),
            [[0.3]],
            DT,
        )
    )
    n = 1 << 11
    grid = np.arange(n) / n / DT
    mean_sq = np.mean(np.abs(g.freqresp(grid)) ** 2)  # Parseval on a fine grid
    assert abs(g.h2_norm_squared() - mean_sq) < 1e-6 * mean_sq


def output_delayed(rng, noise=1e-13):
    """Lightly damped modes (one at 0.5 Hz) read through one delay state per output.

    The delay states only drive the outputs; their columns of ``A`` are ``noise``, what
    an orthogonal reduction (:func:`minimal_realization`) leaves of exact zeros.
    """
    n = 6
    lam = np.exp(DT * 2 * np.pi * np.array([0.5, 40.0, 220.0]) * (-0.02 + 1j))
    A0 = linalg.block_diag(*[[[z.real, z.imag], [-z.imag, z.real]] for z in lam])
    V = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    A = np.zeros((n + 2, n + 2))
    A[:n, :n] = V @ A0 @ np.linalg.inv(V)
    A[n:, :n] = rng.standard_normal((2, n))
    A[:, n:] = noise * rng.standard_normal((n + 2, 2))
    B = np.vstack([rng.standard_normal((n, 2)), np.zeros((2, 2))])
    C = np.hstack([np.zeros((2, n)), np.eye(2)])
    return make_ss(A, B, C, 0.1 * rng.standard_normal((2, 2)), DT)


def test_system_balance_keeps_an_output_only_state_at_its_scale():
    g = output_delayed(np.random.default_rng(0))
    A, B, C = g.A, g.B, g.C
    t = system_balance(A, B, C)
    assert np.all(np.log2(t) == np.round(np.log2(t)))  # powers of two: exact
    assert np.max(np.abs(np.log2(t[-2:]))) <= 2
    # balancing A alone weighs the rounding-level column against the row: 2^20 and more
    _, (s, _) = linalg.matrix_balance(A, permute=False, separate=True)
    assert np.min(s[-2:]) >= 2.0**15


def test_the_two_sided_product_keeps_its_digits_behind_output_only_states():
    # G1 G2~ with a pole at 0.5 Hz: its causal and anti-causal parts are much larger than
    # their sum in the band, so the split needs the digits that balancing A alone lost,
    # in the Stein solve (3.4e-8 here) and in the evaluation of the parts (6.6e-10);
    # 2.3e-11 with the system matrices balanced in both.
    rng = np.random.default_rng(0)
    g1 = output_delayed(rng, noise=1e-14)
    A, B, C, D = g1.A, g1.B, g1.C, g1.D
    # the same A up to rounding, as an outer factor's inverse and its inner factor have
    g2 = make_ss(
        A * (1 + 1e-15 * rng.standard_normal(A.shape)),
        B,
        C + 0.1 * rng.standard_normal(C.shape),
        D,
        DT,
    )
    f = np.geomspace(1, 499, 200)
    want = freqresp(g1, f) @ ch(freqresp(g2, f))
    got = split_adright(g1, g2).freqresp(f)
    err = np.linalg.norm(got - want, axis=(1, 2)) / np.linalg.norm(want, axis=(1, 2))
    assert np.max(err) < 1.5e-10, np.max(err)


def test_products_merge_the_states_their_terms_share():
    rng = np.random.default_rng(12)
    p1, n1 = random_stable(rng, 4, 2, 3), random_stable(rng, 3, 3, 2, feedthrough=False)
    p2, n2 = random_stable(rng, 5, 3, 2), random_stable(rng, 2, 2, 3, feedthrough=False)
    left, right = TwoSided(p1, n1), TwoSided(p2, n2)
    prod = left @ right
    # P1 P2 + [P1 N2~]_+ + [N1~ P2]_+ on the states of P1 and P2, (N2 N1)~ + the rest on
    # those of N1 and N2: no duplicates to remove, so no rank decision
    assert (prod.causal.nstates, prod.anticausal.nstates) == (4 + 5, 3 + 2)
    np.testing.assert_array_equal(prod.causal.A[:5, :5], p2.A)
    np.testing.assert_array_equal(prod.causal.A[5:, 5:], p1.A)
    want = left.freqresp(F) @ right.freqresp(F)
    assert rel_err(prod.freqresp(F), want) < 1e-10
    # a static factor adds no states, however many times it is applied
    static = TwoSided.from_causal(
        make_ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), [[1.0, 0.5], [0.0, 2.0]], DT)
    )
    chain = prod @ static @ static @ static
    assert (chain.causal.nstates, chain.anticausal.nstates) == (9, 5)
    assert rel_err(chain.freqresp(F), want @ np.linalg.matrix_power(static.causal.D, 3)) < 1e-10


def test_pseudo_inverse_left_and_right():
    rng = np.random.default_rng(8)
    tall = random_stable(rng, 4, 3, 2)
    wide = random_stable(rng, 4, 2, 3)
    assert np.max(np.abs(freqresp(series(pinv(tall), tall), F) - np.eye(2))) < 1e-8
    assert np.max(np.abs(freqresp(series(wide, pinv(wide)), F) - np.eye(2))) < 1e-8
    assert list(pinv(tall).input_labels) == list(tall.output_labels)
    with pytest.raises(ValueError, match="rank"):
        pinv(random_stable(rng, 3, 2, 2, feedthrough=False))


def test_stein_and_h2_norm():
    rng = np.random.default_rng(9)
    A = 0.9 * np.eye(3) + 0.05 * rng.standard_normal((3, 3))
    B = 0.5 * rng.standard_normal((2, 2))
    Q = rng.standard_normal((3, 2))
    X = stein(A, B, Q)
    assert np.allclose(X, A @ X @ B + Q, atol=1e-12)
    with pytest.raises(ValueError, match="reciprocal"):
        stein(np.array([[2.0]]), np.array([[0.5]]), np.ones((1, 1)))
    g = random_stable(rng, 4, 2, 2)
    h = [g.D] + [g.C @ np.linalg.matrix_power(g.A, k) @ g.B for k in range(800)]
    assert np.isclose(h2_norm_squared(g), sum(np.sum(x * x) for x in h), rtol=1e-9)


def kronecker_stein(A, B, Q):
    """``X = A X B + Q`` by the dense Kronecker system (row-major ``vec``)."""
    n, m = Q.shape
    return np.linalg.solve(np.eye(n * m) - np.kron(A, B.T), Q.ravel()).reshape(n, m)


def stable_matrix(rng, n, radius):
    A = rng.standard_normal((n, n))
    return A * (radius / np.max(np.abs(np.linalg.eigvals(A))))


def test_stein_balances_badly_scaled_states():
    # A plant realisation with states from 1e-6 to 1e6 (positions in m next to filter
    # states): A = T A0 T^-1, B = T B0, so P = T P0 T^T with P0 the Gramian of (A0, B0).
    rng = np.random.default_rng(21)
    n = 24
    A0, B0 = stable_matrix(rng, n, 0.99), rng.standard_normal((n, 2))
    t = np.logspace(-6, 6, n)
    rng.shuffle(t)
    A, Q = A0 * t[:, None] / t[None, :], (B0 * t[:, None]) @ (B0 * t[:, None]).T
    P0 = kronecker_stein(A0, A0.T, B0 @ B0.T)

    def scaled_residual(X):  # the residual in the states' own scale
        R = (X - A @ X @ A.T - Q) / np.outer(t, t)
        return np.linalg.norm(R) / np.linalg.norm(B0 @ B0.T)

    X = stein(A, A.T, Q)
    plain = linalg.solve_discrete_lyapunov(A, Q)
    assert scaled_residual(X) < 1e-12
    assert np.linalg.norm(X / np.outer(t, t) - P0) < 1e-11 * np.linalg.norm(P0)
    assert scaled_residual(plain) > 1e3 * scaled_residual(X)
    np.testing.assert_array_equal(X, X.T)
    # the general equation, both sides scaled: Y = T^-1 X S solves Y = A0 Y M0 + G0
    m = 5
    M0, G0 = stable_matrix(rng, m, 0.9), rng.standard_normal((n, m))
    s = np.logspace(-3, 3, m)
    X = stein(A, M0 * s[:, None] / s[None, :], G0 * t[:, None] / s[None, :])
    Y0 = kronecker_stein(A0, M0, G0)
    assert np.linalg.norm(X / t[:, None] * s[None, :] - Y0) < 1e-12 * np.linalg.norm(Y0)


@pytest.mark.parametrize("n", [4, 12])
def test_stein_matches_a_kronecker_solve(n):
    # n = 12 takes scipy's bilinear path (n >= 10), n = 4 its direct one
    rng = np.random.default_rng(22 + n)
    A, B = stable_matrix(rng, n, 0.95), stable_matrix(rng, 3, 0.8)
    Q = rng.standard_normal((n, 3))
    np.testing.assert_allclose(stein(A, B, Q), kronecker_stein(A, B, Q), rtol=0, atol=1e-12)
    S = rng.standard_normal((n, n))
    S = S @ S.T
    want = kronecker_stein(A, A.T, S)
    np.testing.assert_allclose(stein(A, A.T, S), want, rtol=0, atol=1e-12 * np.abs(want).max())
    # poles at z = -0.999 and z = 0.999 (A + I and A - I both nearly singular)
    D = np.diag(np.resize([0.999, -0.999, 0.5, -0.2], n))
    V = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    A = V @ D @ np.linalg.inv(V)
    want = kronecker_stein(A, A.T, S)
    np.testing.assert_allclose(stein(A, A.T, S), want, rtol=0, atol=1e-10 * np.abs(want).max())
    want = kronecker_stein(A, B, Q)
    np.testing.assert_allclose(stein(A, B, Q), want, rtol=0, atol=1e-10 * np.abs(want).max())


def test_minimal_realization_keeps_states_behind_a_large_input_matrix():
    # Unstable (so no Gramian scaling first) chain reached through one input 1e10 times
    # larger than A: with one threshold relative to max(||A||, ||B||) every later
    # coupling looked negligible and 1 of 8 states was kept.
    rng = np.random.default_rng(1)
    n = 8
    A = np.diag(np.full(n - 1, 0.5), -1) + np.diag(rng.uniform(0.3, 1.4, n))
    B = np.zeros((n, 1))
    B[0] = 1e10
    sys = make_ss(A, B, rng.standard_normal((1, n)), np.zeros((1, 1)), 1e-3)
    red = minimal_realization(sys)
    assert red.nstates == n
    f = np.array([1.0, 30.0, 300.0])
    np.testing.assert_allclose(freqresp(red, f), freqresp(sys, f), rtol=1e-9)


def test_scaling_and_minimal_realization_preserve_the_response():
    rng = np.random.default_rng(10)
    g = random_stable(rng, 4, 2, 2)
    doubled = vstack(g, g, outputs=["a", "b", "c", "d"])  # 8 states, 4 of them redundant
    red = minimal_realization(doubled)
    assert red.nstates == 4
    assert rel_err(freqresp(red, F), freqresp(doubled, F)) < 1e-10
    scaled = diagonal_scaling(g)
    assert rel_err(freqresp(scaled, F), freqresp(g, F)) < 1e-12


def test_select_close_loop_and_names():
    p = make_ss(
        [[0.5]],
        [[1.0, 1.0]],
        [[1.0], [2.0]],
        [[0.0, 0.0], [0.0, 1.0]],
        DT,
        inputs=["w", "u"],
        outputs=["z", "y"],
    )
    k = make_ss([[0.0]], [[0.0]], [[0.0]], [[0.25]], DT, inputs=["y"], outputs=["u"])
    cl = close_loop(p, k)
    # u = 0.25 y, y = 2x + u -> u = (0.5 x)/(0.75); x+ = 0.5x + w + u
    assert np.isclose(cl.A[0, 0], 0.5 + 0.5 / 0.75)
    assert list(cl.output_labels) == ["z", "y", "u:cmd"]
    with pytest.raises(KeyError, match="nope"):
        select(p, inputs=["nope"])
    with pytest.raises(KeyError, match="not a plant output"):
        close_loop(p, make_ss([[0.0]], [[0.0]], [[0.0]], [[1.0]], DT, inputs=["q"], outputs=["u"]))
