"""Uncertainty of refined roving models (issue 16 item 4, ident.uncertainty)."""

import dataclasses
import warnings

import numpy as np
import pytest
from ident_systems import simulate

from ident import RovingExperiment, identify_roving
from ident.refine import refine_roving
from ident.uncertainty import (
    FrequencyResponseBands,
    ModalUncertainty,
    ParameterCovariance,
    covariance_from_normal,
    frequency_response_bands,
    modal_uncertainty,
    parameter_covariance,
    refinement_uncertainty,
    similarity_directions,
)

DT = 1e-3
L0, LJ, N_EXP, N, N_TRAIN = 2, 1, 3, 500, 400


def _truth():
    """Two modes (48 and 175 Hz, 10 % and 7 % damping) in a random basis, 5 outputs."""
    rng = np.random.default_rng(11)
    a0 = np.zeros((4, 4))
    for k, (r, t) in enumerate([(0.97, 0.3), (0.93, 1.1)]):
        a0[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = r * np.array(
            [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]
        )
    t = rng.standard_normal((4, 4)) + 3 * np.eye(4)
    a = np.linalg.solve(t, a0 @ t)
    lv = L0 + N_EXP * LJ
    b, c = rng.standard_normal((4, 2)), rng.standard_normal((lv, 4))
    d = 0.3 * rng.standard_normal((lv, 2))
    u = rng.standard_normal((N, 2))
    x0s = rng.standard_normal((N_EXP, 4))
    clean = []
    for j in range(N_EXP):
        rows = np.r_[0:L0, L0 + j * LJ : L0 + (j + 1) * LJ]
        clean.append(simulate(a, b, c[rows], d[rows], u, x0s[j]))
    return (a, b, c, d), u, clean


TRUTH, U, CLEAN = _truth()
# Known white measurement noise: 10 % of every channel's noise-free standard deviation.
NOISE_SD = [0.1 * y.std(axis=0) for y in CLEAN]


def _data(seed):
    rng = np.random.default_rng(1000 + seed)
    exps = []
    for j, (y0, sd) in enumerate(zip(CLEAN, NOISE_SD, strict=True)):
        y = y0 + sd * rng.standard_normal(y0.shape)
        exps.append(RovingExperiment(u=U, y_ref=y[:, :L0], y_rov=y[:, L0:], position=j + 2))
    return [e.segment(0, N_TRAIN) for e in exps], [e.segment(N_TRAIN, N) for e in exps]


def _start():
    train, _ = _data(-1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify_roving(train, order=4, s=6)


@pytest.fixture(scope="module")
def refined():
    train, valid = _data(0)
    return refine_roving(_start(), train, valid, method="trf")


def _true_magnitude(f):
    a, b, c, d = TRUTH
    return np.abs(np.stack([c @ np.linalg.solve(z * np.eye(4) - a, b) + d for z in _z(f)]))


def _z(f):
    return np.exp(2j * np.pi * np.asarray(f) * DT)


@pytest.mark.slow
def test_bands_and_mode_std_match_a_monte_carlo_over_noise_seeds():
    # 40 noise seeds, each refined from the same subspace start; the estimator's spread
    # against the first-order bands of each seed's own covariance.
    start = _start()
    f = np.linspace(2, 490, 40)
    mags, sds, fr, fr_sd, ze, ze_sd = [], [], [], [], [], []
    for seed in range(40):
        train, valid = _data(seed)
        unc = refinement_uncertainty(refine_roving(start, train, valid, method="trf"))
        bands = frequency_response_bands(unc, f)
        modes = modal_uncertainty(unc)
        o = np.argsort(modes.frequency_hz)
        mags.append(bands.magnitude)
        sds.append(bands.magnitude_std)
        fr.append(modes.frequency_hz[o])
        fr_sd.append(modes.frequency_std_hz[o])
        ze.append(modes.damping[o])
        ze_sd.append(modes.damping_std[o])
    mags, sds = np.array(mags), np.array(sds)
    inside = np.abs(mags - _true_magnitude(f)[None]) <= bands.z * sds
    # Coverage of the true |G| by each seed's own 95 % band: measured 94.6 % overall,
    # 93-96 % per frequency (pooled over seeds and the 10 input-output pairs).
    per_frequency = inside.mean(axis=(0, 2, 3))
    assert 0.90 <= inside.mean() <= 0.99
    assert np.all((per_frequency >= 0.90) & (per_frequency <= 0.99)), per_frequency
    # Predicted std (median over seeds) against the MC std of |G|: measured 0.77-1.32,
    # median 1.01 (40 seeds: the MC std itself is uncertain by about 11 %).
    ratio = np.median(sds, axis=0) / mags.std(axis=0, ddof=1)
    assert 0.85 < np.median(ratio) < 1.2
    assert np.all((ratio > 0.6) & (ratio < 1.6))
    # Modal frequency and damping std within a factor 1.5 of the MC std (measured
    # frequency 0.91 and 0.94, damping 1.13 and 1.18).
    fr, fr_sd, ze, ze_sd = map(np.array, (fr, fr_sd, ze, ze_sd))
    f_ratio = np.median(fr_sd, axis=0) / fr.std(axis=0, ddof=1)
    z_ratio = np.median(ze_sd, axis=0) / ze.std(axis=0, ddof=1)
    assert np.all((f_ratio > 1 / 1.5) & (f_ratio < 1.5)), f_ratio
    assert np.all((z_ratio > 1 / 1.5) & (z_ratio < 1.5)), z_ratio
    true_f = np.sort(np.abs(np.log(np.linalg.eigvals(TRUTH[0]).astype(complex)) / DT))[::2]
    np.testing.assert_allclose(fr.mean(axis=0), true_f / (2 * np.pi), rtol=1e-3)


def test_covariance_of_a_linear_fit_with_a_redundant_column_and_two_noise_levels():
    # y = X theta + e, e with std 1 on group 0 and 3 on group 1; the fit has a copy of
    # column 0 (a redundant direction, like a similarity transform). The identifiable
    # combination theta_0 + theta_3 must get the sandwich variance of the reduced fit.
    rng = np.random.default_rng(3)
    r = 2000
    x = rng.standard_normal((r, 3)) * np.array([1.0, 1e3, 1e-3])  # columns of any units
    groups = (np.arange(r) >= r // 2).astype(int)
    e = rng.standard_normal(r) * np.where(groups, 3.0, 1.0)
    y = x @ np.array([1.0, 2.0, 3.0]) + e
    theta, *_ = np.linalg.lstsq(x, y, rcond=None)
    res = y - x @ theta
    jac = np.hstack([x, x[:, :1]])
    free = np.array([[1.0], [0.0], [0.0], [-1.0]])
    out = parameter_covariance(jac, res, groups, free=free)
    assert isinstance(out, ParameterCovariance)
    assert out.rank == 3 and out.n_removed == 1 and out.dof == r - 3
    sigma2 = np.array([np.sum(res[groups == g] ** 2) / (r // 2) for g in (0, 1)]) * r / (r - 3)
    np.testing.assert_allclose(out.group_variance, sigma2, rtol=1e-12)
    np.testing.assert_allclose(out.group_variance, [1.0, 9.0], rtol=0.15)
    xtx_inv = np.linalg.inv(x.T @ x)
    sandwich = xtx_inv @ (x.T @ (x * sigma2[groups][:, None])) @ xtx_inv
    g = np.array([1.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(g @ out.covariance @ g, sandwich[0, 0], rtol=1e-8)
    np.testing.assert_allclose(out.covariance[1:3, 1:3], sandwich[1:3, 1:3], rtol=1e-8)
    # The redundant direction carries no variance: the projection, not a threshold.
    assert abs(free[:, 0] @ out.covariance @ free[:, 0]) < 1e-10 * sandwich[0, 0]
    # The same from J^T J and J^T S J (S: the groups' mean squares, no dof correction).
    ms = np.array([np.mean(res[groups == g] ** 2) for g in (0, 1)])
    normal = covariance_from_normal(jac.T @ jac, jac.T @ (jac * ms[groups][:, None]), r, free=free)
    np.testing.assert_allclose(normal.covariance, out.covariance, rtol=1e-8, atol=1e-20)
    assert normal.rank == 3 and normal.dof == r - 3


def test_similarity_directions_leave_the_residuals_unchanged(refined):
    opt = refined.optimum
    free = similarity_directions(opt)
    assert free.shape == (opt.theta.size, 4)
    jac = opt.jacobian.toarray()
    # Measured 2.9e-7 (finite-difference rounding) against a largest entry of 27.
    assert np.max(np.abs(jac @ free)) < 1e-5 * np.max(np.abs(jac)) * np.max(np.abs(free))
    unc = refinement_uncertainty(refined)
    assert unc.parameters.rank == opt.theta.size - 4
    assert unc.model is refined.refined


def _magnitude_phase(opt, theta, f):
    a, b, c, d, _ = opt.matrices(theta)
    g = np.stack([c @ np.linalg.solve(z * np.eye(4) - a, b) + d for z in _z(f)])
    g = g * opt.input_weights[None, None, :] / opt.output_weights[None, :, None]
    return np.abs(g), np.angle(g)


def test_band_and_mode_std_are_the_exact_first_order_propagation(refined):
    # With a rank-1 covariance v v^T the std of any quantity q is |dq/dtheta . v|:
    # compare with central differences along v.
    unc = refinement_uncertainty(refined)
    opt = unc.optimum
    rng = np.random.default_rng(4)
    v = np.zeros(opt.theta.size)
    v[: opt.offsets[4]] = rng.standard_normal(opt.offsets[4]) * 1e-3
    unc1 = dataclasses.replace(
        unc, parameters=dataclasses.replace(unc.parameters, covariance=np.outer(v, v))
    )
    f = np.array([0.0, 30.0, 48.0, 175.0, 500.0])
    bands = frequency_response_bands(unc1, f)
    h = 1e-4
    mp, pp = _magnitude_phase(opt, opt.theta + h * v, f)
    mm, pm = _magnitude_phase(opt, opt.theta - h * v, f)
    np.testing.assert_allclose(bands.magnitude_std, np.abs(mp - mm) / (2 * h), rtol=1e-5)
    dphase = np.angle(np.exp(1j * (pp - pm)))
    np.testing.assert_allclose(bands.phase_std, np.abs(dphase) / (2 * h), rtol=1e-4, atol=1e-9)
    mag0, _ = _magnitude_phase(opt, opt.theta, f)
    np.testing.assert_allclose(bands.magnitude, mag0, rtol=1e-12)
    z = bands.z
    assert isinstance(bands, FrequencyResponseBands)
    np.testing.assert_allclose(bands.upper, mag0 + z * bands.magnitude_std)
    assert z == pytest.approx(1.959964, abs=1e-6)

    def modes_at(theta):
        w = np.linalg.eigvals(opt.matrices(theta)[0]).astype(complex)
        s = np.log(w[w.imag > 0]) / opt.dt
        o = np.argsort(np.abs(s))
        return np.abs(s[o]) / (2 * np.pi), -s[o].real / np.abs(s[o])

    modes = modal_uncertainty(unc1)
    assert isinstance(modes, ModalUncertainty)
    o = np.argsort(modes.frequency_hz)
    (fp, zp), (fm, zm) = modes_at(opt.theta + h * v), modes_at(opt.theta - h * v)
    np.testing.assert_allclose(modes.frequency_std_hz[o], np.abs(fp - fm) / (2 * h), rtol=1e-5)
    np.testing.assert_allclose(modes.damping_std[o], np.abs(zp - zm) / (2 * h), rtol=1e-5)
    np.testing.assert_allclose(modes.frequency_hz[o], modes_at(opt.theta)[0], rtol=1e-12)
    table = modal_uncertainty(unc).table()
    assert "f [Hz]" in table and "zeta [%]" in table and len(table.splitlines()) == 3


def test_bad_input_is_named(refined):
    unc = refinement_uncertainty(refined)
    opt = unc.optimum
    jac, res, ch = opt.jacobian, opt.residuals, opt.channels
    with pytest.raises(ValueError, match="jacobian must be a 2-D array"):
        parameter_covariance(np.ones(5), res, ch)
    bad = jac.toarray()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="jacobian must be finite"):
        parameter_covariance(bad, res, ch)
    with pytest.raises(ValueError, match=r"residuals must have shape \(\d+,\)"):
        parameter_covariance(jac, res[:-1], ch)
    with pytest.raises(ValueError, match="residuals must be finite"):
        parameter_covariance(jac, np.where(np.arange(res.size) == 0, np.nan, res), ch)
    with pytest.raises(ValueError, match="groups must be non-negative integers"):
        parameter_covariance(jac, res, ch.astype(float))
    with pytest.raises(ValueError, match="groups must be non-negative integers"):
        parameter_covariance(jac, res, ch[:-1])
    with pytest.raises(ValueError, match=r"free must have shape \(\d+, k\)"):
        parameter_covariance(jac, res, ch, free=np.ones((3, 1)))
    with pytest.raises(ValueError, match="frequencies must be a 1-D array"):
        frequency_response_bands(unc, [[1.0, 2.0]])
    with pytest.raises(ValueError, match="frequencies must be finite"):
        frequency_response_bands(unc, [1.0, np.nan])
    with pytest.raises(ValueError, match=r"frequencies must be a non-empty 1-D array in \[0, 500"):
        frequency_response_bands(unc, [1.0, 600.0])
    with pytest.raises(ValueError, match="level must be a number in"):
        frequency_response_bands(unc, [1.0], level=95)
    with pytest.raises(TypeError, match="uncertainty must be a RefinementUncertainty"):
        frequency_response_bands(refined, [1.0])
    with pytest.raises(TypeError, match="uncertainty must be a RefinementUncertainty"):
        modal_uncertainty(opt)
    with pytest.raises(TypeError, match="result must be a RefinementResult"):
        refinement_uncertainty(unc)
    none = dataclasses.replace(refined, optimum=None, refined=None, reason="not refined: x")
    with pytest.raises(ValueError, match=r"result holds no optimum.*not refined: x"):
        refinement_uncertainty(none)
    no_jac = dataclasses.replace(refined, optimum=dataclasses.replace(opt, jacobian=None))
    with pytest.raises(ValueError, match="result holds no Jacobian and no normal equations"):
        refinement_uncertainty(no_jac)
    h = np.eye(3)
    with pytest.raises(ValueError, match="gram must be square"):
        covariance_from_normal(np.ones((3, 2)), h, 10)
    with pytest.raises(ValueError, match=r"gram_weighted must have shape \(3, 3\)"):
        covariance_from_normal(h, np.eye(2), 10)
    with pytest.raises(ValueError, match="gram_weighted must be finite"):
        covariance_from_normal(h, np.full((3, 3), np.nan), 10)
    with pytest.raises(ValueError, match="n_residuals must be positive"):
        covariance_from_normal(h, h, 0)


def test_band_figure_writes_a_png_with_labelled_axes(refined, tmp_path):
    from matplotlib.collections import PolyCollection

    from cvip_sim.viz.plots import save
    from cvip_sim.viz.uncertainty_figures import plot_bode_bands

    f = np.linspace(0, 490, 60)
    bands = frequency_response_bands(refinement_uncertainty(refined), f)
    units = {n: "V" for n in bands.output_names} | {n: "A" for n in bands.input_names}
    fig = plot_bode_bands(
        bands, units=units, outputs=bands.output_names[:3], true_magnitude=_true_magnitude(f)
    )
    axes = fig.axes
    assert len(axes) == 3 * 2
    for ax in axes:
        assert ax.get_ylabel() == "|G| [V/A]"
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        assert any(isinstance(c, PolyCollection) for c in ax.collections)  # the band
    assert all(ax.get_xlabel() == "frequency [Hz]" for ax in axes[-2:])
    assert "95 % band" in [t.get_text() for t in axes[0].get_legend().get_texts()]
    path = save(fig, tmp_path / "bands.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
    with pytest.raises(KeyError, match="units has no entry"):
        plot_bode_bands(bands, units={})
    with pytest.raises(ValueError, match="true_magnitude must have shape"):
        plot_bode_bands(bands, units=units, true_magnitude=np.ones(3))
    with pytest.raises(TypeError, match="bands must be a FrequencyResponseBands"):
        plot_bode_bands(refined, units=units)


def test_cli_identify_refine_uncertainty_prints_the_modal_table(tmp_path, capsys):
    from test_cli_identify import _truth_campaign

    from cvip_sim.cli import main

    path = _truth_campaign(tmp_path)
    argv = ["identify", str(path), "--order", "4", "-s", "6", "--preprocess", "none"]
    assert main([*argv, "--refine", "--uncertainty"]) == 0
    text = capsys.readouterr().out
    assert "first-order standard deviations" in text
    header = next(line for line in text.splitlines() if "f [Hz]" in line)
    assert "std [Hz]" in header and "zeta [%]" in header
    assert main([*argv, "--refine", "--refine-method", "gauss-newton", "--uncertainty"]) == 0
    assert "first-order standard deviations" in capsys.readouterr().out
    # The method reaches refine_roving (which refuses it with the prediction criterion).
    gn_pred = ["--refine", "--refine-method", "gauss-newton", "--refine-criterion", "prediction"]
    assert main([*argv, *gn_pred]) != 0
    assert "needs criterion 'simulation'" in capsys.readouterr().err
    assert main([*argv, "--uncertainty"]) != 0
    assert "--uncertainty needs --refine" in capsys.readouterr().err


def test_gauss_newton_refinement_gives_the_same_uncertainty(refined):
    # method="gauss-newton" keeps J^T J and J^T S J (analytic) instead of the FD Jacobian:
    # the same bands and modal std.
    train, valid = _data(0)
    gn = refine_roving(_start(), train, valid, method="gauss-newton")
    assert gn.optimum.jacobian is None and gn.optimum.gram is not None
    u_gn, u_trf = refinement_uncertainty(gn), refinement_uncertainty(refined)
    f = np.linspace(1, 490, 25)
    b_gn, b_trf = frequency_response_bands(u_gn, f), frequency_response_bands(u_trf, f)
    np.testing.assert_allclose(b_gn.magnitude_std, b_trf.magnitude_std, rtol=1e-3)
    # The two optimisers stop at the same minimum within their tolerances (measured
    # |G| 1.9e-6 apart).
    np.testing.assert_allclose(b_gn.magnitude, b_trf.magnitude, rtol=1e-4)
    m_gn, m_trf = modal_uncertainty(u_gn), modal_uncertainty(u_trf)
    np.testing.assert_allclose(m_gn.frequency_std_hz, m_trf.frequency_std_hz, rtol=1e-3)
    np.testing.assert_allclose(m_gn.damping_std, m_trf.damping_std, rtol=1e-3)
