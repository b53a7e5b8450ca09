"""PO-MOESP with sensor roving: merging, (B, D), weighting, validation, diagnostics."""

import warnings

import numpy as np
import pytest
from ident_systems import campaign, markov, random_stable

from ident import (
    CompressionWarning,
    ReferenceObservabilityWarning,
    RovingExperiment,
    StabilityWarning,
    identify_roving,
    roving_singular_values,
)
from ident.compress import compress
from ident.shift import ac_from_observability, observability, stabilize
from ident.simulate import lsim, vaf_table

CONFIGS = [  # n, m, l0, lj, J
    (4, 2, 2, 1, 3),
    (6, 1, 3, 3, 2),
    (5, 2, 1, 2, 4),
]


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CompressionWarning)
        return fn(*args, **kwargs)


def sorted_eig(a):
    return np.sort_complex(np.linalg.eigvals(a))


@pytest.mark.parametrize("bd", ["compressed", "regression"])
@pytest.mark.parametrize("merge", ["Ia", "Ib", "IIa", "IIb"])
@pytest.mark.parametrize("config", CONFIGS)
def test_noise_free_campaign_is_recovered_exactly(config, merge, bd):
    n, m, l0, lj, n_exp = config
    rng = np.random.default_rng(sum(config))
    (a, b, c, d), exps = campaign(n, m, l0, lj, n_exp, 1000, rng)
    with pytest.warns(CompressionWarning):
        model = identify_roving(exps, order=n, s=6, merge=merge, bd=bd)
    np.testing.assert_allclose(sorted_eig(model.A), sorted_eig(a), atol=1e-8)
    ref = markov(a, b, c, d)  # every virtual output: reference and all positions
    np.testing.assert_allclose(
        markov(model.A, model.B, model.C, model.D), ref, atol=1e-8 * np.abs(ref).max()
    )
    assert model.reference_observable
    assert model.system.noutputs == l0 + n_exp * lj
    assert model.system.output_labels[l0] == f"pos2_{exps[0].rov_names[0]}"


@pytest.mark.parametrize("pair", [("Ia", "Ib"), ("IIa", "IIb")])
@pytest.mark.parametrize("config", CONFIGS[:2])
def test_merge_pairs_agree_up_to_similarity(config, pair):
    """Thesis 2-2-5: Ib and IIb are shortcuts to the results of Ia and IIa (noisy data)."""
    n, m, l0, lj, n_exp = config
    rng = np.random.default_rng(7)
    _, exps = campaign(n, m, l0, lj, n_exp, 1500, rng, noise=0.02)
    models = [identify_roving(exps, order=n, s=6, merge=p, base=1) for p in pair]
    mk = [markov(x.A, x.B, x.C, x.D) for x in models]
    np.testing.assert_allclose(mk[0], mk[1], atol=1e-8 * np.abs(mk[0]).max())
    np.testing.assert_allclose(sorted_eig(models[0].A), sorted_eig(models[1].A), atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("merge", "bd"), [("IIb", "compressed"), ("IIb", "regression"), ("Ia", "compressed")]
)
def test_noisy_campaign_validates_above_99_percent(merge, bd):
    rng = np.random.default_rng(3)
    n, m, l0, lj, n_exp = 6, 2, 3, 2, 4
    _, exps = campaign(n, m, l0, lj, n_exp, 6000, rng, noise=0.02)
    train = [e.segment(0, 4000) for e in exps]
    valid = [e.segment(4000, 6000) for e in exps]
    model = identify_roving(train, order=n, s=10, merge=merge, bd=bd)
    assert model.compression == "cholesky"
    assert model.reference_observable
    v = model.vaf(valid)
    assert v.shape == (l0 + lj, n_exp)
    assert v.min() >= 99.0
    table = model.vaf_table(valid)
    assert "Sensor output" in table and "Roving sensor position" in table
    assert table.count("%") == v.size


def hidden_mode_campaign(rng, noise=0.0):
    """A mode (states n1:) that every roving sensor sees and the reference pool does not."""
    n1, n2, m, l0, lj, n_exp = 4, 2, 2, 2, 2, 3
    lv = l0 + n_exp * lj
    a1, b1, c1, d = random_stable(n1, m, lv, rng)
    a2, b2, c2, _ = random_stable(n2, m, lv, rng)
    a = np.block([[a1, np.zeros((n1, n2))], [np.zeros((n2, n1)), a2]])
    c = np.hstack([c1, 10 * c2])
    c[:l0, n1:] = 0.0
    system = (a, np.vstack([b1, b2]), c, d)
    return campaign(n1 + n2, m, l0, lj, n_exp, 3000, rng, noise=noise, system=system)


@pytest.mark.slow
@pytest.mark.parametrize("merge", ["Ia", "IIb"])
def test_mode_unobservable_from_reference_is_reported(merge):
    rng = np.random.default_rng(5)
    _, exps = hidden_mode_campaign(rng, noise=0.02)
    with pytest.warns(ReferenceObservabilityWarning, match="reference pool"):
        model = identify_roving(exps, order=6, s=8, merge=merge)
    assert not model.reference_observable
    assert model.unobservable_positions == (2, 3, 4)
    assert np.all(model.unexplained > model.settings.observability_tol)
    with pytest.raises(ValueError, match="reference pool does not observe"):
        identify_roving(exps, order=6, s=8, merge=merge, on_unobservable="raise")


def test_weights_are_compensated_in_c_and_d():
    rng = np.random.default_rng(11)
    n, m, l0, lj, n_exp = 4, 2, 2, 1, 3
    (a, b, c, d), exps = campaign(n, m, l0, lj, n_exp, 1000, rng)
    ref = markov(a, b, c, d)
    for weights in ([1.0, 50.0, 3.0], [2, 1, 10, 0.1, 7], "rms"):
        model = quiet(identify_roving, exps, order=n, s=6, weights=weights)
        got = markov(model.A, model.B, model.C, model.D)
        np.testing.assert_allclose(got, ref, atol=1e-8 * np.abs(ref).max())
    assert model.settings.weights != (1.0,) * (l0 + n_exp * lj)
    with pytest.raises(ValueError, match="weights"):
        identify_roving(exps, order=n, s=6, weights=[1.0, 2.0])
    with pytest.raises(ValueError, match="positive"):
        identify_roving(exps, order=n, s=6, weights=[1.0, -2.0, 1.0])


def test_unactuated_inputs_excluded_and_reinserted():
    rng = np.random.default_rng(4)
    n, l0, lj, n_exp = 4, 2, 2, 2
    lv = l0 + n_exp * lj
    a, b, c, d = random_stable(n, 2, lv, rng)
    b3, d3 = np.insert(b, 1, 0.0, axis=1), np.insert(d, 1, 0.0, axis=1)
    (_, _, _, _), exps = campaign(n, 3, l0, lj, n_exp, 1000, rng, system=(a, b3, c, d3))
    exps = [
        RovingExperiment(
            u=np.insert(np.delete(e.u, 1, axis=1), 1, 0.0, axis=1),
            y_ref=e.y_ref,
            y_rov=e.y_rov,
            position=e.position,
        )
        for e in exps
    ]
    # Outputs were simulated with input 1 active; rebuild them with the zeroed input.
    u = exps[0].u
    exps = []
    for j in range(n_exp):
        y = lsim(a, b3, c, d3, u, rng.standard_normal(n))
        rows = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
        exps.append(
            RovingExperiment(u=u, y_ref=y[:, rows[:l0]], y_rov=y[:, rows[l0:]], position=j)
        )
    for bd in ("compressed", "regression"):
        model = quiet(identify_roving, exps, order=n, s=6, bd=bd)
        assert model.B.shape == (n, 3)
        assert np.all(model.B[:, 1] == 0) and np.all(model.D[:, 1] == 0)
        ref = markov(a, b, c, d)
        got = markov(model.A, model.B[:, [0, 2]], model.C, model.D[:, [0, 2]])
        np.testing.assert_allclose(got, ref, atol=1e-8 * np.abs(ref).max())


def test_regression_initial_states_reproduce_training_data():
    rng = np.random.default_rng(9)
    _, exps = campaign(5, 2, 2, 2, 3, 1000, rng)
    model = quiet(identify_roving, exps, order=5, s=6, bd="regression")
    assert model.x0_train.shape == (3, 5)
    for j, e in enumerate(exps):
        rows = model.output_rows(e.position)
        y = lsim(model.A, model.B, model.C[rows], model.D[rows], e.u, model.x0_train[j])
        want = np.hstack([e.y_ref, e.y_rov])
        np.testing.assert_allclose(y, want, atol=1e-7 * np.abs(want).max())


def test_algorithm_1_rank_condition_is_checked():
    rng = np.random.default_rng(2)
    _, exps = campaign(6, 1, 3, 1, 2, 1500, rng, noise=0.01)
    # s lj = 6 < n + lj = 7: Eq. (2-68) cannot hold for the roving pools.
    with pytest.raises(ValueError, match="regression"):
        identify_roving(exps, order=6, s=6, bd="compressed")
    model = identify_roving(exps, order=6, s=6, bd="regression")
    assert model.vaf(exps).min() > 95


def test_bad_input_raises_clear_errors():
    rng = np.random.default_rng(0)
    _, exps = campaign(3, 1, 2, 1, 2, 400, rng, noise=0.01)
    with pytest.raises(ValueError, match="NaN"):
        RovingExperiment(u=exps[0].u, y_ref=np.full((400, 2), np.nan), y_rov=exps[0].y_rov)
    with pytest.raises(ValueError, match="too short"):
        identify_roving(exps, order=3, s=60)
    with pytest.raises(ValueError, match="order"):
        identify_roving(exps, order=2 * 5 + 1, s=5)
    with pytest.raises(ValueError, match="merge"):
        identify_roving(exps, order=3, s=5, merge="III")
    with pytest.raises(ValueError, match="bd"):
        identify_roving(exps, order=3, s=5, bd="fast")
    with pytest.raises(ValueError, match="samples"):
        RovingExperiment(u=exps[0].u, y_ref=exps[0].y_ref[:300], y_rov=exps[0].y_rov)
    with pytest.raises(ValueError, match="ys\\[1\\]"):
        compress(exps[0].u, [np.hstack([exps[0].y_ref, exps[0].y_rov]), exps[1].y_ref[:300]], 5, 2)
    short = exps[1].segment(0, 300)
    with pytest.raises(ValueError, match="input"):
        identify_roving([exps[0], short], order=3, s=5)
    other = RovingExperiment(u=exps[0].u, y_ref=exps[1].y_ref, y_rov=np.ones((400, 2)), position=9)
    with pytest.raises(ValueError, match="lj"):
        identify_roving([exps[0], other], order=3, s=5)
    with pytest.raises(ValueError, match="unique"):
        identify_roving([exps[0], exps[0]], order=3, s=5)
    with pytest.raises(TypeError):
        identify_roving([exps[0], "not an experiment"], order=3, s=5)
    with pytest.raises(ValueError, match="base"):
        identify_roving(exps, order=3, s=5, merge="Ia", base=2)
    with pytest.raises(KeyError):
        identify_roving(exps, order=3, s=5).output_rows(99)


def test_stabilisation_is_optional_and_warns():
    a = np.diag([1.0005, 0.5, -0.3])
    c = np.array([[1.0, 1.0, 1.0]])
    obs = observability(a, c, 6)
    with pytest.warns(StabilityWarning, match="stabilize=True"):
        a_raw, _ = ac_from_observability(obs, 1)
    assert np.max(np.abs(np.linalg.eigvals(a_raw))) > 1
    with pytest.warns(StabilityWarning, match="inside the unit circle"):
        a_st, _ = ac_from_observability(obs, 1, stabilize_a=True)
    z = np.linalg.eigvals(a_st)
    assert np.max(np.abs(z)) < 1
    np.testing.assert_allclose(np.sort(np.abs(z)), [0.3, 0.5, 1 - 1e-8], atol=1e-9)
    np.testing.assert_array_equal(stabilize(np.diag([0.5, 0.2])), np.diag([0.5, 0.2]))


def test_vaf_table_layout_splits_wide_tables():
    values = np.array([[99.6, 97.2, 12.0], [100.0, 0.0, 50.4]])
    text = vaf_table(values, ["Piezo sensor 1", "roving z"], [2, 3, 14], max_columns=2)
    blocks = text.split("\n\n")
    assert len(blocks) == 2
    assert blocks[0].splitlines()[1].split() == ["|", "2", "3"]
    assert "Piezo sensor 1 |" in blocks[0] and "100%" in blocks[0] and "97%" in blocks[0]
    assert blocks[1].splitlines()[-1].split() == ["roving", "z", "|", "50%"]


def test_singular_values_for_order_selection():
    rng = np.random.default_rng(12)
    n = 5
    _, exps = campaign(n, 2, 2, 2, 3, 1000, rng)
    for merge in ("IIb", "Ia"):
        sv = quiet(roving_singular_values, exps, s=6, merge=merge, base=1)
        assert sv[n] < 1e-10 * sv[0] < sv[n - 1]
        model = quiet(identify_roving, exps, order=n, s=6, merge=merge, base=1)
        np.testing.assert_allclose(model.singular_values, sv)
    with pytest.raises(ValueError, match="merge"):
        roving_singular_values(exps, s=6, merge="X")


def test_position_specific_roving_names_become_shared_labels():
    # The simulator names the roving triad after its mount (acc_3_x at position 3); the
    # model's virtual outputs must name each position's own sensor, not the first one's.
    from ident.roving import roving_labels

    def exp(p, names):
        y = np.zeros((50, 3))
        return RovingExperiment(np.zeros((50, 1)), y, y, position=p, rov_names=names)

    sim = [exp(p, tuple(f"acc_{p}_{a}" for a in "xyz")) for p in (3, 4)]
    assert roving_labels(sim) == ("x", "y", "z")
    lab = [exp(p, ("ax", "ay", "az")) for p in (3, 4)]
    assert roving_labels(lab) == ("ax", "ay", "az")
    odd = [exp(3, ("a", "b", "c")), exp(4, ("d", "e", "f"))]
    assert roving_labels(odd) == ("rov1", "rov2", "rov3")


def test_model_outputs_name_each_positions_own_sensor():
    rng = np.random.default_rng(3)
    _, exps = campaign(4, 2, 3, 3, 2, 600, rng)
    exps = [
        RovingExperiment(
            e.u, e.y_ref, e.y_rov, position=p, rov_names=tuple(f"acc_{p}_{a}" for a in "xyz")
        )
        for p, e in zip((5, 9), exps, strict=True)
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = identify_roving(exps, order=4, s=6)
    roving = list(model.system.output_labels)[3:]
    assert roving == ["pos5_x", "pos5_y", "pos5_z", "pos9_x", "pos9_y", "pos9_z"]
    assert "roving x" in model.vaf_table(exps)


@pytest.mark.parametrize("merge", ["Ia", "Ib", "IIa", "IIb"])
def test_experiments_without_roving_channels(merge):
    # RovingExperiment accepts lj = 0 (a fixed-sensor campaign); IIa/IIb used to crash
    # inside LAPACK's gelsy (an lwork error) on the empty roving blocks.
    rng = np.random.default_rng(8)
    (a, b, c, d), exps = campaign(4, 2, 3, 0, 2, 1200, rng)
    assert exps[0].lj == 0
    for bd in ("regression", "compressed"):
        model = quiet(identify_roving, exps, order=4, s=6, merge=merge, bd=bd)
        assert model.C.shape == (3, 4)
        ref = markov(a, b, c, d)
        np.testing.assert_allclose(
            markov(model.A, model.B, model.C, model.D), ref, atol=1e-7 * np.abs(ref).max()
        )


def test_ia_scaling_warns_with_its_condition_number():
    from ident.merge import ScalingConditionWarning

    rng = np.random.default_rng(5)
    _, hidden = hidden_mode_campaign(rng, noise=0.02)
    with pytest.warns(ScalingConditionWarning, match=r"condition number \d") as rec:
        identify_roving(hidden, order=6, s=8, merge="Ia")
    assert "Eq. 2-28" in str(rec[0].message)
    # An observable campaign at 5 % noise stays well below the threshold (measured < 7).
    _, fine = campaign(6, 2, 3, 2, 4, 3000, np.random.default_rng(0), noise=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScalingConditionWarning)
        identify_roving(fine, order=6, s=8, merge="Ia")
