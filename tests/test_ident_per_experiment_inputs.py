"""An input record per roving experiment (issue 16, item 5): compression, merging, both
(B, D) algorithms and the simulator's ``excitation_per_experiment``.

The thesis (2-2-2) assumes one input sequence for every experiment; these tests check
that each experiment may have its own, that the thesis' shared input gives the model it
gave before, and that records that cannot form one campaign are refused by name.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from ident_systems import campaign, markov, random_stable, simulate

from ident import bd, identify_roving
from ident.compress import CompressionWarning, compress, input_records
from ident.experiment import RovingExperiment
from ident.merge import MERGE_METHODS
from ident.roving import roving_singular_values
from ident.simulate import lsim


def _own_inputs_campaign(n, m, l0, lj, n_exp, n_samples, rng, noise=0.0):
    """A roving campaign of a random system, every experiment with its own random input
    and initial state; returns ``(a, b, c, d), experiments`` (C, D of all virtual outputs)."""
    a, b, c, d = random_stable(n, m, l0 + n_exp * lj, rng)
    exps = []
    for j in range(n_exp):
        u = rng.standard_normal((n_samples, m))
        y = simulate(a, b, c, d, u, rng.standard_normal(n))
        rows = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
        yj = y[:, rows] + noise * y[:, rows].std(axis=0) * rng.standard_normal(
            (n_samples, rows.size)
        )
        exps.append(RovingExperiment(u=u, y_ref=yj[:, :l0], y_rov=yj[:, l0:], position=j + 2))
    return (a, b, c, d), exps


def _relative(got, want):
    return float(np.abs(got - want).max() / np.abs(want).max())


@pytest.mark.parametrize("bd_method", ["compressed", "regression"])
@pytest.mark.parametrize("merge", MERGE_METHODS)
def test_per_experiment_inputs_recover_a_random_system_exactly_without_noise(merge, bd_method):
    rng = np.random.default_rng(11)
    n, m, l0, lj, n_exp = 5, 2, 3, 2, 4
    (a, b, c, d), exps = _own_inputs_campaign(n, m, l0, lj, n_exp, 1200, rng)
    assert all(not np.array_equal(e.u, exps[0].u) for e in exps[1:])
    with warnings.catch_warnings():
        # Noise-free data: the Gramian is singular and the RQ fallback is used (and said).
        warnings.simplefilter("ignore", CompressionWarning)
        model = identify_roving(exps, order=n, s=6, merge=merge, bd=bd_method)
    # Markov parameters D, C B, C A B, ... of all l0 + J lj virtual outputs: invariant
    # under the similarity transform the identification is free to choose.
    # Measured: 7e-16 .. 2e-15 for every merge and (B, D) algorithm.
    assert _relative(markov(model.A, model.B, model.C, model.D, 12), markov(a, b, c, d, 12)) < 1e-8
    if bd_method == "regression":  # the x0 of every experiment reproduces its record
        for e, x0 in zip(exps, model.x0_train, strict=True):
            rows = model.output_rows(e.position)
            y = lsim(model.A, model.B, model.C[rows], model.D[rows], e.u, x0)
            assert _relative(y, np.hstack([e.y_ref, e.y_rov])) < 1e-8


@pytest.mark.parametrize("bd_method", ["compressed", "regression"])
def test_per_experiment_inputs_with_noise_give_the_system_to_the_noise_level(bd_method):
    # The Cholesky path (noisy data) with different records; 1 % output noise.
    rng = np.random.default_rng(3)
    (a, b, c, d), exps = _own_inputs_campaign(4, 2, 3, 1, 3, 4000, rng, noise=0.01)
    model = identify_roving(exps, order=4, s=6, bd=bd_method)
    assert model.compression == "cholesky"
    # Measured 7e-4 with either algorithm (a campaign of the same system and noise with
    # one shared input: 3e-4 .. 5e-4).
    got = markov(model.A, model.B, model.C, model.D, 12)
    assert _relative(got, markov(a, b, c, d, 12)) < 5e-3


# Markov parameters (lags 1..3, first input, all 5 virtual outputs) that the code before
# per-experiment inputs existed (commit 246357d) identified from the campaign below.
_BEFORE = {
    ("Ia", "compressed"): [
        2.28132342615984, -1.2346986178544237, 4.447217761701, 2.7057960382739807,
        -0.18066544776300456, -3.1045684727489418, 1.6454055784946546, -2.913119683337638,
        -3.0378926787399494, 2.962742416646712, 1.887100962314366, -1.6553275985159783,
        0.5303036828082229, 1.6798487412507768, -2.517428760310763,
    ],
    ("IIb", "regression"): [
        2.277551516721852, -1.234015949006558, 4.444933073562904, 2.697815662404537,
        -0.16292345419500187, -3.1052629751664744, 1.638894761468644, -2.9180002208610962,
        -3.0352210602879137, 2.953980578194615, 1.8982234988037263, -1.6524977790655946,
        0.5391477732106318, 1.685227841498764, -2.522712691795471,
    ],
}  # fmt: skip


@pytest.mark.parametrize(("merge", "bd_method"), list(_BEFORE))
def test_same_input_data_give_the_model_of_before(merge, bd_method):
    _, exps = campaign(3, 2, 2, 1, 3, 600, np.random.default_rng(21), noise=0.05)
    model = identify_roving(exps, order=3, s=4, merge=merge, bd=bd_method)
    got = markov(model.A, model.B, model.C, model.D, 3)[1:, :, 0].ravel()
    # Bit for bit on the machine that recorded them; 1e-10 leaves room for another BLAS.
    np.testing.assert_allclose(got, _BEFORE[merge, bd_method], rtol=1e-10, atol=0)


def test_a_list_of_equal_records_is_the_shared_input_bit_for_bit():
    _, exps = campaign(4, 2, 2, 1, 3, 800, np.random.default_rng(2), noise=0.05)
    ys = [np.hstack([e.y_ref, e.y_rov]) for e in exps]
    shared = compress(exps[0].u, ys, 5, 2)
    copies = compress([e.u.copy() for e in exps], ys, 5, 2)
    assert shared.shared_input and copies.shared_input
    np.testing.assert_array_equal(copies.r_y, shared.r_y)
    np.testing.assert_array_equal(copies.r_u, shared.r_u)
    a, _, c, _ = random_stable(4, 2, 2 + 3, np.random.default_rng(0))
    want = bd.bd_regression(a, c, exps[0].u, ys, 2)
    for got, w in zip(bd.bd_regression(a, c, [e.u for e in exps], ys, 2), want, strict=True):
        np.testing.assert_array_equal(got, w)


@pytest.mark.parametrize("bd_method", ["compressed", "regression"])
@pytest.mark.parametrize("merge", ["Ia", "IIb"])
def test_records_that_differ_by_rounding_give_the_shared_model_to_rounding(merge, bd_method):
    # One ulp apart, the records are distinct: the per-experiment path runs (one input
    # factor and one regression per record) and must reduce to the shared one.
    _, exps = campaign(5, 2, 3, 2, 4, 1500, np.random.default_rng(5), noise=0.05)
    ulp = [exps[0], *(dataclasses.replace(e, u=np.nextafter(e.u, np.inf)) for e in exps[1:])]
    ys = [np.hstack([e.y_ref, e.y_rov]) for e in ulp]
    data = compress([e.u for e in ulp], ys, 6, 3)
    assert not data.shared_input and data.r_u.shape[0] == 2
    assert data.input_index.tolist() == [0, 1, 1, 1]  # nextafter is the same for each
    shared = identify_roving(exps, order=5, s=6, merge=merge, bd=bd_method)
    own = identify_roving(ulp, order=5, s=6, merge=merge, bd=bd_method)
    # Measured 1e-15 .. 3e-15.
    assert _relative(markov(own.A, own.B, own.C, own.D, 10), markov(
        shared.A, shared.B, shared.C, shared.D, 10
    )) < 1e-10  # fmt: skip


def _dense_regression(a, c, us, ys, l0):
    """Eq. (2-73) built column by column and solved by lstsq: ``(B, D, x0)``."""
    n, m, lv, n_exp = a.shape[0], us[0].shape[1], c.shape[0], len(ys)
    lj = (lv - l0) // n_exp
    n_par = n_exp * n + n * m + lv * m
    blocks, rhs = [], []
    for j, (u, y) in enumerate(zip(us, ys, strict=True)):
        rows = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
        cols = np.zeros((y.size, n_par))
        zero_b, zero_d = np.zeros((n, m)), np.zeros((rows.size, m))
        for i in range(n):
            cols[:, j * n + i] = lsim(a, zero_b, c[rows], zero_d, u, np.eye(n)[i]).ravel()
        for p in range(n):
            for q in range(m):
                e_pq = np.zeros((n, m))
                e_pq[p, q] = 1.0
                k = n_exp * n + q * n + p  # vec(B), column-major
                cols[:, k] = lsim(a, e_pq, c[rows], zero_d, u, np.zeros(n)).ravel()
        for r, v in enumerate(rows):
            for q in range(m):
                resp = np.zeros(y.shape)
                resp[:, r] = u[:, q]
                cols[:, n_exp * n + n * m + v * m + q] = resp.ravel()
        blocks.append(cols)
        rhs.append(y.ravel())
    theta = np.linalg.lstsq(np.vstack(blocks), np.concatenate(rhs), rcond=None)[0]
    x0 = theta[: n_exp * n].reshape(n_exp, n)
    b = theta[n_exp * n : n_exp * n + n * m].reshape(m, n).T
    d = theta[n_exp * n + n * m :].reshape(lv, m)
    return b, d, x0


@pytest.mark.parametrize("defective", [False, True])
def test_algorithm_2_with_own_inputs_is_the_least_squares_solution(defective):
    rng = np.random.default_rng(8)
    n, m, l0, lj, n_exp = 4, 2, 2, 1, 3
    lv = l0 + n_exp * lj
    if defective:  # a Jordan block: no modal basis, the state-basis fallback runs
        t = rng.standard_normal((n, n)) + 3 * np.eye(n)
        a = np.linalg.solve(
            t, np.array([[0.9, 1, 0, 0], [0, 0.9, 0, 0], [0, 0, 0.5, 0], [0, 0, 0, -0.3]]) @ t
        )
        assert bd._modal_basis(a) is None
    else:
        a = random_stable(n, m, lv, rng)[0]
        assert bd._modal_basis(a) is not None
    c = rng.standard_normal((lv, n))
    us = [rng.standard_normal((300, m)) for _ in range(n_exp)]
    ys = [rng.standard_normal((300, l0 + lj)) for _ in range(n_exp)]  # nothing fits exactly
    got = bd.bd_regression(a, c, us, ys, l0, frame=70)
    for g, w in zip(got, _dense_regression(a, c, us, ys, l0), strict=True):
        assert _relative(g, w) < 1e-9


def test_mismatched_input_records_are_refused_by_name():
    rng = np.random.default_rng(0)
    _, exps = _own_inputs_campaign(3, 2, 2, 1, 3, 400, rng, noise=0.05)
    ys = [np.hstack([e.y_ref, e.y_rov]) for e in exps]
    us = [e.u for e in exps]
    with pytest.raises(ValueError, match=r"u holds 2 input records for 3 experiments"):
        compress(us[:2], ys, 4, 2)
    with pytest.raises(ValueError, match=r"u\[1\] has shape \(399, 2\), expected \(400, 2\)"):
        compress([us[0], us[1][:-1], us[2]], ys, 4, 2)
    with pytest.raises(ValueError, match=r"u\[2\] has shape \(400, 1\), expected \(400, 2\)"):
        input_records([us[0], us[1], us[2][:, :1]], 3)
    with pytest.raises(ValueError, match=r"u\[1\] contains NaN"):
        compress([us[0], np.full_like(us[1], np.nan), us[2]], ys, 4, 2)
    silent = us[1].copy()
    silent[:, 1] = 0.0
    with pytest.raises(
        ValueError, match=r"u\[1\] actuates inputs \[0\] but u\[0\] actuates \[0, 1\]"
    ):
        compress([us[0], silent, us[2]], ys, 4, 2)
    a, _, c, _ = random_stable(3, 2, 2 + 3, rng)
    with pytest.raises(ValueError, match=r"u\[2\] has shape"):
        bd.bd_regression(a, c, [us[0], us[1], us[2][:-5]], ys, 2)
    with pytest.raises(ValueError, match=r"u holds 4 input records for 3 experiments"):
        bd.bd_regression(a, c, [*us, us[0]], ys, 2)
    # Per experiment: the input and the outputs of one experiment must have one length,
    # and the experiments of a campaign one length between them.
    with pytest.raises(ValueError, match=r"u has 399 samples but y_ref has 400"):
        RovingExperiment(u=us[0][:-1], y_ref=exps[0].y_ref, y_rov=exps[0].y_rov)
    short = exps[1].segment(0, 350)
    with pytest.raises(
        ValueError, match=r"experiments\[1\] has 350 samples but experiments\[0\] has 400"
    ):
        identify_roving([exps[0], short, exps[2]], order=3, s=4)
    one_input = RovingExperiment(u=us[1][:, :1], y_ref=exps[1].y_ref, y_rov=exps[1].y_rov)
    with pytest.raises(
        ValueError, match=r"experiments\[1\] has m=1, but experiments\[0\] has m=2"
    ):
        identify_roving([exps[0], one_input, exps[2]], order=3, s=4)


@pytest.mark.parametrize("bd_method", ["compressed", "regression"])
def test_the_order_scan_takes_own_inputs(bd_method):
    rng = np.random.default_rng(3)
    (a, b, c, d), exps = _own_inputs_campaign(4, 2, 3, 1, 3, 4000, rng, noise=0.01)
    model = identify_roving(exps, order="auto", s=6, bd=bd_method)
    assert model.order_scan.order == 4
    # Measured 7e-4, as with the order given.
    got = markov(model.A, model.B, model.C, model.D, 12)
    assert _relative(got, markov(a, b, c, d, 12)) < 5e-3


def test_roving_singular_values_take_own_inputs():
    rng = np.random.default_rng(4)
    _, exps = _own_inputs_campaign(4, 2, 3, 1, 3, 1500, rng, noise=0.01)
    sv = roving_singular_values(exps, s=5)
    # Order 4 with 1 % noise: the gap after the 4th singular value is the largest.
    gaps = sv[:-1] / sv[1:]
    assert int(np.argmax(gaps[:10])) == 3


def test_the_campaign_spec_gives_each_experiment_its_own_record_only_when_asked():
    from cvip_sim.experiments.spec import CampaignSpec

    shared = CampaignSpec(positions=(3, 9), duration=0.5, settle=0.1, seed=4)
    assert "excitation_per_experiment" not in shared.to_dict()  # thesis files unchanged
    np.testing.assert_array_equal(shared.input_record("all", 3), shared.input_record("all", 9))
    own = dataclasses.replace(shared, excitation_per_experiment=True)
    u3, u9 = own.input_record("all", 3), own.input_record("all", 9)
    assert u3.shape == u9.shape == shared.input_record("all").shape
    assert not np.array_equal(u3, u9)
    assert not np.array_equal(u3, shared.input_record("all"))
    # Derived from the seed and the position, never drawn: the same spec, the same record.
    np.testing.assert_array_equal(u3, dataclasses.replace(own).input_record("all", 3))
    assert not np.array_equal(u3, dataclasses.replace(own, seed=5).input_record("all", 3))
    assert CampaignSpec.from_dict(own.to_dict()) == own
    with pytest.raises(ValueError, match="position is required"):
        own.input_record("all")
    with pytest.raises(KeyError, match="position 4"):
        own.input_record("all", 4)
    with pytest.raises(TypeError, match="excitation_per_experiment"):
        CampaignSpec.from_dict({"excitation_per_experiment": "yes"})


@pytest.mark.slow
def test_identify_runs_on_a_simulated_campaign_with_own_inputs(tmp_path, capsys):
    from cvip_sim.cli import main
    from cvip_sim.experiments.campaign import run_campaign
    from cvip_sim.experiments.spec import CampaignSpec
    from ident.data import load_campaign

    spec = CampaignSpec(
        positions=(3, 9),
        phases=("voice_coil",),
        duration=1.5,
        settle=0.2,
        seed=4,
        excitation_per_experiment=True,
    )
    path = run_campaign(spec, tmp_path / "c.h5", workers=1)
    exps = load_campaign(path).experiments("voice_coil")
    for e in exps:  # the file stores each experiment's own record
        np.testing.assert_array_equal(
            e.u, spec.input_record("voice_coil", e.position)[spec.n_settle :]
        )
    assert not np.array_equal(exps[0].u, exps[1].u)
    argv = ["identify", str(path), "--order", "10", "-s", "8", "--preprocess", "none"]
    code = main(argv)
    text = capsys.readouterr().out
    assert code == 0, text
    assert "validation VAF" in text and "model: n = 10" in text and "nan" not in text


def test_compression_with_own_inputs_matches_each_experiments_explicit_factor():
    from ident.hankel import block_hankel, block_hankel_permutation

    rng = np.random.default_rng(2)
    n_samples, m, l0, lj, s = 400, 2, 2, 1, 4
    us = [rng.standard_normal((n_samples, m)) for _ in range(3)]
    ys = [rng.standard_normal((n_samples, l0 + lj)) for _ in range(3)]
    data = compress(us, ys, s, l0)
    assert data.method == "cholesky" and data.input_index.tolist() == [0, 1, 2]
    for j, (u, y) in enumerate(zip(us, ys, strict=True)):
        h = block_hankel(np.hstack([u, y]), 2 * s)[block_hankel_permutation(s, m, l0, lj)]
        lfac = np.linalg.cholesky(h @ h.T / h.shape[1])
        np.testing.assert_allclose(data.u_factor(j), lfac[: 2 * s * m, : 2 * s * m], atol=1e-12)
        np.testing.assert_allclose(data.r_y[j], lfac[2 * s * m :], atol=1e-12)
    rq = compress(us, ys, s, l0, method="rq")
    np.testing.assert_allclose(rq.r_u, data.r_u, atol=1e-12)
    np.testing.assert_allclose(rq.r_y, data.r_y, atol=1e-12)
