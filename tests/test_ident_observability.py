"""The reference observability check (thesis 2-2-5, 4-2-2): no false alarms, real alarms."""

import warnings

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as sig
from ident_systems import random_stable, simulate

from ident import ReferenceObservabilityWarning, RovingExperiment, identify_roving
from ident.compress import compress
from ident.factorise import reference_factorisation, svd
from ident.merge import merge
from ident.observability import check_reference_observability, unexplained_shares

M, L0, LJ, J, S = 2, 3, 2, 3, 8


def coloured_campaign(seed, *, noise=0.05, coloured=True, hidden=0.0, n=6, n_samples=3000):
    """Random observable system; ``hidden > 0`` adds a mode only the roving sensors see."""
    rng = np.random.default_rng(seed)
    lv = L0 + J * LJ
    a, b, c, d = random_stable(n, M, lv, rng)
    if hidden:
        a2, b2, c2, _ = random_stable(2, M, lv, rng)
        c2[:L0] = 0.0  # the reference pool does not see it
        a = np.block([[a, np.zeros((n, 2))], [np.zeros((2, n)), a2]])
        b, c = np.vstack([b, b2]), np.hstack([c, hidden * c2])
    u = rng.standard_normal((n_samples, M))
    exps = []
    for j in range(J):
        rows = np.r_[0:L0, L0 + j * LJ : L0 + (j + 1) * LJ]
        y = simulate(a, b, c, d, u, rng.standard_normal(a.shape[0]))[:, rows]
        v = rng.standard_normal(y.shape)
        if coloured:  # low-pass (AR(1), pole 0.9) noise, independent per sensor
            v = sig.lfilter([1.0], [1.0, -0.9], v, axis=0)
        y = y + noise * y.std(axis=0) * v / v.std(axis=0)
        exps.append(RovingExperiment(u=u, y_ref=y[:, :L0], y_rov=y[:, L0:], position=j + 2))
    return exps


def _spectral_unexplained(rov: np.ndarray, xi: np.ndarray) -> float:
    """Structured part of ``rov`` outside the row space of ``xi``, relative to ``||rov||``.

    The residual ``E`` of projecting the roving data on the state's row space holds
    noise plus whatever the state misses. Noise in ``R_62:64`` is close to a matrix of
    independent entries, whose largest singular value is near the Marchenko-Pastur
    edge ``sigma (sqrt(r) + sqrt(c))``; ``sigma`` is estimated from the bulk of ``E``'s
    spectrum (beyond its first ``n`` singular values) and the edge is subtracted in
    quadrature, so white measurement noise alone gives values near 0.
    """
    if rov.size == 0:
        return 0.0
    # Singular values from the small Gram matrices (a diagnostic: ~1e-8 relative is
    # plenty). With E = rov (I - q q^T): E E^T = rov rov^T - (rov q)(rov q)^T.
    gram = rov @ rov.T
    norm = np.sqrt(max(sla.eigvalsh(gram, check_finite=False)[-1], 0.0))
    if norm == 0:
        return 0.0
    n = xi.shape[0]
    q = sla.qr(xi.T, mode="economic", check_finite=False)[0]
    rq = rov @ q
    resid_shape = rov.shape
    sv = np.sqrt(np.maximum(sla.eigvalsh(gram - rq @ rq.T, check_finite=False)[::-1], 0.0))
    r, c = resid_shape[0], resid_shape[1] - n
    k = min(n, sv.size - 1)
    excess = sv[0] ** 2
    if r - k >= 2 and c - k >= 2:
        sigma2 = np.sum(sv[k:] ** 2) / ((r - k) * (c - k))
        excess -= sigma2 * (np.sqrt(r) + np.sqrt(c)) ** 2
    return float(np.sqrt(max(excess, 0.0)) / norm)


def old_spectral_measure(data, n, method):
    """The measure ``ident.merge`` reported before the check of ident.observability.

    Per experiment ``||E_j||_2 / ||R_62:64^(j,j)||_2`` less the white-noise edge, with
    ``E_j`` the roving data outside the row space of the reference-observed state (the
    reference SVD of all experiments for IIb, of experiment ``j`` for Ia). Kept here only
    to show that it false-alarms where the energy-share check does not.
    """
    if method == "IIb":
        fac = reference_factorisation(data, n)
        xis = [fac.state(j) for j in range(data.n_experiments)]
    else:
        xis = [svd(data.ref_data(j))[2][:n] for j in range(data.n_experiments)]
    return np.array([_spectral_unexplained(data.rov_data(j), xi) for j, xi in enumerate(xis)])


def compressed(exps):
    ys = [np.hstack([e.y_ref, e.y_rov]) for e in exps]
    return compress(exps[0].u, ys, S, L0)


@pytest.mark.parametrize("method", ["IIb", "Ia"])
def test_no_false_alarm_on_observable_systems_with_coloured_noise(method):
    old_alarms = 0
    for seed in range(20):
        data = compressed(coloured_campaign(seed))
        merged = merge(data, 6, method)
        chk = check_reference_observability(data, merged.os_ord, [2, 3, 4], method=method)
        assert chk.observable, (seed, chk.message())
        assert np.all(chk.shares < 0.1)
        old_alarms += bool(np.any(old_spectral_measure(data, 6, method) > 0.1))
    # The spectral-norm measure ident.merge used to report false-alarms on the same data.
    assert old_alarms >= 5


def test_no_false_alarm_with_white_noise():
    for seed in range(5):
        data = compressed(coloured_campaign(100 + seed, noise=0.1, coloured=False))
        chk = check_reference_observability(data, merge(data, 6).os_ord, [2, 3, 4], method="IIb")
        assert chk.observable and chk.shares.max() < 0.02


@pytest.mark.parametrize("method", ["IIb", "Ia"])
def test_alarm_where_the_reference_pool_misses_a_mode(method):
    exps = coloured_campaign(6, hidden=3.0, noise=0.02)
    with pytest.warns(ReferenceObservabilityWarning) as rec:
        model = identify_roving(exps, order=8, s=S, merge=method)
    assert model.unobservable_positions == (2, 3, 4)
    assert np.all(model.unexplained > 0.1)
    msg = str(rec[-1].message)
    assert "(2, 3, 4)" in msg and "%" in msg
    # No order fixes a mode the reference sensors cannot see: the message says so.
    assert model.observability.fix_order is None
    assert "add a reference sensor" in msg
    with pytest.raises(ValueError, match="reference pool does not observe"):
        identify_roving(exps, order=8, s=S, merge=method, on_unobservable="raise")


def test_order_too_low_names_the_order_that_fixes_it():
    exps = coloured_campaign(2, noise=0.01, coloured=False, n_samples=2000)
    data = compressed(exps)
    chk = check_reference_observability(data, merge(data, 3).os_ord, [2, 3, 4], method="IIb")
    assert not chk.observable and chk.source == "search"
    assert chk.fix_order is not None and 3 < chk.fix_order <= 6
    assert f"order {chk.fix_order}" in chk.message()
    # The fix order is a passing order, the one below it is not.
    fixed = unexplained_shares(data, merge(data, chk.fix_order).os_ord)
    below = unexplained_shares(data, merge(data, chk.fix_order - 1).os_ord)
    assert fixed.max() <= chk.tol < below.max()


def test_fix_order_comes_from_the_scan_with_order_auto():
    exps = coloured_campaign(2, noise=0.01, coloured=False, n_samples=2000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = identify_roving(exps, order="auto", s=S, bd="compressed")
    assert model.order_scan is not None and model.observability.observable
    data = compressed(exps)
    chk = check_reference_observability(
        data, merge(data, 3).os_ord, [2, 3, 4], method="IIb", scan=model.order_scan
    )
    assert chk.source == "scan" and chk.fix_order is not None


def test_bad_arguments():
    data = compressed(coloured_campaign(0, n_samples=1500))
    os_ord = merge(data, 6).os_ord
    with pytest.raises(ValueError, match="observability_tol"):
        check_reference_observability(data, os_ord, [2, 3, 4], method="IIb", tol=1.5)
    with pytest.raises(ValueError, match="positions"):
        check_reference_observability(data, os_ord, [2, 3], method="IIb")


def test_the_warning_names_the_missed_mode_and_channel():
    """A lightly damped 120 Hz mode that only the second roving channel sees is named."""
    rng = np.random.default_rng(8)
    n, fs, lv = 6, 1000.0, L0 + J * LJ
    a, b, c, d = random_stable(n, M, lv, rng)
    w, zeta = 2 * np.pi * 120.0, 0.02
    z = np.exp((-zeta * w + 1j * w * np.sqrt(1 - zeta**2)) / fs)
    a2 = np.array([[z.real, -z.imag], [z.imag, z.real]])
    c2 = np.zeros((lv, 2))
    c2[L0 + 1 :: LJ] = 3 * rng.standard_normal((J, 2))  # roving channel 2 at every position
    a = np.block([[a, np.zeros((n, 2))], [np.zeros((2, n)), a2]])
    b, c = np.vstack([b, rng.standard_normal((2, M))]), np.hstack([c, c2])
    u = rng.standard_normal((3000, M))
    exps = []
    for j in range(J):
        rows = np.r_[0:L0, L0 + j * LJ : L0 + (j + 1) * LJ]
        y = simulate(a, b, c, d, u)[:, rows]
        y = y + 0.01 * y.std(axis=0) * rng.standard_normal(y.shape)
        exps.append(
            RovingExperiment(
                u=u, y_ref=y[:, :L0], y_rov=y[:, L0:], position=j + 2, rov_names=("x", "y")
            )
        )
    with pytest.warns(ReferenceObservabilityWarning) as rec:
        model = identify_roving(exps, order=6, s=S)
    missed = model.observability.missed
    assert missed.frequency[0] == pytest.approx(120.0, rel=0.01)
    assert missed.damping[0] == pytest.approx(0.02, abs=0.01)
    assert missed.channel_shares[1] > 0.5 > missed.channel_shares[0]
    assert missed.channel_shares.sum() == pytest.approx(1.0)
    msg = str(rec[-1].message)
    assert "120.0 Hz" in msg and "roving y" in msg
