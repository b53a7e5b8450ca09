"""Order from the data (issue 14): the scan, its criteria, the stabilisation diagram."""

import warnings

import numpy as np
import pytest
from ident_systems import campaign, markov
from test_ident_observability import coloured_campaign

from ident import identify_roving
from ident.compress import compress
from ident.merge import merge
from ident.merge_scan import MergeBasis
from ident.order_selection import scan_orders, stabilisation_diagram


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def outputs(exps):
    return [np.hstack([e.y_ref, e.y_rov]) for e in exps]


@pytest.mark.parametrize("method", ["Ia", "Ib", "IIa", "IIb"])
def test_merge_basis_reuses_one_svd_and_matches_merge(method):
    rng = np.random.default_rng(1)
    _, exps = campaign(5, 2, 2, 2, 3, 1500, rng, noise=0.02)
    data = compress(exps[0].u, outputs(exps), 6, 2)
    basis = MergeBasis(data, method, base=1)
    for n in (2, 5, 8):
        np.testing.assert_array_equal(basis.os_ord(n), merge(data, n, method, base=1).os_ord)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_auto_finds_the_true_order_of_noise_free_systems(seed):
    rng = np.random.default_rng(seed)
    n = (4, 5, 6)[seed]
    (a, b, c, d), exps = campaign(n, 2, 3, 2, 3, 1500, rng)
    model = quiet(identify_roving, exps, order="auto", s=6)
    assert model.order_scan.order == n == model.A.shape[0]
    assert model.order_scan.criterion == "validation"
    ref = markov(a, b, c, d)
    got = markov(model.A, model.B, model.C, model.D)
    np.testing.assert_allclose(got, ref, atol=1e-6 * np.abs(ref).max())
    # The same model as asking for that order.
    fixed = quiet(identify_roving, exps, order=n, s=6)
    np.testing.assert_allclose(markov(fixed.A, fixed.B, fixed.C, fixed.D), got, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_auto_on_noisy_data_is_stable_and_within_10_percent_of_the_best(seed):
    exps = coloured_campaign(seed, noise=0.05, n_samples=2500)
    scan = quiet(identify_roving, exps, order="auto", s=8, bd="compressed").order_scan
    k = list(scan.orders).index(scan.order)
    assert scan.spectral_radius[k] < 1
    loss = 100 - scan.vaf_mean
    stable = scan.spectral_radius < 1
    assert loss[k] <= 1.1 * np.nanmin(np.where(stable, loss, np.nan)) + 1e-4
    assert f"order {scan.order} chosen by validation" in scan.reason


def test_scan_reports_every_criterion_and_a_table():
    exps = coloured_campaign(5, noise=0.02, coloured=False, n_samples=2000)
    ys = outputs(exps)
    scan = quiet(scan_orders, exps[0].u, ys, 3, s=8, positions=[2, 3, 4], bd="compressed")
    assert set(scan.choices) == {"validation", "aic", "bic", "unexplained"}
    assert all(v is not None for v in scan.choices.values())
    # The formulas of the docstring: AIC - BIC = d (2 - ln(J N_e)).
    n_e = 2000 - round(0.25 * 2000)
    ok = np.isfinite(scan.aic)
    np.testing.assert_allclose(
        (scan.aic - scan.bic)[ok], (scan.n_parameters * (2 - np.log(3 * n_e)))[ok], rtol=1e-9
    )
    assert scan.unexplained.shape == (scan.orders.size, 3)
    table = scan.table()
    assert table.count("\n") == scan.orders.size + 1
    assert f"{scan.order:>5}*" in table
    by_bic = quiet(
        scan_orders, exps[0].u, ys, 3, s=8, positions=[2, 3, 4], bd="compressed", criterion="bic"
    )
    assert by_bic.order == scan.choices["bic"] and "chosen by bic" in by_bic.reason
    with pytest.raises(ValueError, match="criterion"):
        scan_orders(exps[0].u, ys, 3, s=8, positions=[2, 3, 4], criterion="fpe")
    with pytest.raises(ValueError, match="holdout"):
        scan_orders(exps[0].u, ys, 3, s=8, positions=[2, 3, 4], holdout=0.0)
    with pytest.raises(ValueError, match="order must be an integer or 'auto'"):
        identify_roving(exps, order="best", s=8)


def test_stabilisation_diagram_of_known_poles():
    fs = 1000.0
    poles = []
    for f, zeta in ((50.0, 0.02), (120.0, 0.05)):
        w = 2 * np.pi * f
        poles.append(np.exp((-zeta * w + 1j * w * np.sqrt(1 - zeta**2)) / fs))

    def realise(zs):
        blocks = [np.array([[z.real, -z.imag], [z.imag, z.real]]) for z in zs]
        out = np.zeros((2 * len(blocks), 2 * len(blocks)))
        for i, blk in enumerate(blocks):
            out[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = blk
        return out

    a2 = realise(poles[:1])
    a4 = realise(poles)
    a5 = np.zeros((5, 5))
    a5[:4, :4], a5[4, 4] = a4, 1.2  # an unstable real pole
    diag = stabilisation_diagram([2, 4, 5], [a2, a4, a5], fs)
    assert diag.order.tolist() == [2, 4, 4, 5, 5, 5]
    at4 = diag.order == 4
    np.testing.assert_allclose(np.sort(diag.frequency[at4]), [50.0, 120.0], rtol=1e-9)
    np.testing.assert_allclose(np.sort(diag.damping[at4]), [0.02, 0.05], rtol=1e-9)
    # 50 Hz is found again at order 4, 120 Hz is new; at order 5 both are consistent.
    assert diag.consistent[at4][np.argsort(diag.frequency[at4])].tolist() == [True, False]
    at5 = diag.order == 5
    assert diag.stable[at5].sum() == 2 and not diag.stable[at5][np.argmax(diag.magnitude[at5])]
    with pytest.raises(ValueError, match="sample_rate"):
        stabilisation_diagram([2], [a2], 0.0)


def test_stabilisation_figure():
    from matplotlib.figure import Figure

    from cvip_sim.viz.stabilisation import plot_stabilisation

    exps = coloured_campaign(5, noise=0.02, coloured=False, n_samples=2000)
    scan = quiet(
        scan_orders, exps[0].u, outputs(exps), 3, s=8, positions=[2, 3, 4], bd="compressed"
    )
    fig = plot_stabilisation(scan.diagram, chosen=scan.order)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    assert fig.axes[0].get_xlabel() == "frequency (Hz)"
    with pytest.raises(TypeError, match="StabilisationDiagram"):
        plot_stabilisation(scan)


def test_cli_order_auto_prints_the_scan_and_writes_the_diagram(tmp_path, capsys):
    from test_cli_identify import _geometry

    from cvip_sim.cli import main
    from ident.campaign_format import CampaignMeta
    from ident.campaign_writer import write_campaign
    from ident.experiment import RovingExperiment

    rng = np.random.default_rng(0)
    _, exps = campaign(4, 2, 3, 1, 3, 2400, rng, noise=0.01)
    exps = [
        RovingExperiment(u=e.u, y_ref=e.y_ref, y_rov=e.y_rov, position=p, phase="all")
        for e, p in zip(exps, (2, 3, 8), strict=True)
    ]
    meta = CampaignMeta(
        sample_rate=1000.0, positions=(2, 3, 8), phases=("all",), geometry=_geometry()
    )
    path = write_campaign(tmp_path / "c.h5", meta, exps)
    png = tmp_path / "stab.png"
    argv = ["identify", str(path), "--order", "auto", "-s", "6", "--preprocess", "none"]
    code = main([*argv, "--stabilisation-plot", str(png)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "order scan" in text and "held-out VAF" in text
    assert "order 4 chosen by validation" in text and "model: n = 4" in text
    assert png.stat().st_size > 0
    with pytest.raises(SystemExit):
        main(["identify", str(path), "--order", "x", "-s", "6"])
    assert "positive integer or 'auto'" in capsys.readouterr().err


def test_a_stable_order_is_preferred_to_a_stabilised_one(monkeypatch):
    """Measured on the simulator (issue 14): stabilised orders 34-58 validated 99.9 %, the
    best stable one 99.84 %; a stabilised model with |z| up to 8 must not be chosen."""
    import ident.order_selection as osel

    rows = {  # order: (spectral radius, held-out VAF)
        1: (0.9, 80.0),
        2: (0.95, 99.0),
        3: (1.5, 99.9),
        4: (8.0, 99.95),
    }

    def fake(basis, n, *args):
        radius, v = rows[n]
        return (n, radius, v, v, -v, -v, 10 * n, np.zeros(3), np.diag([0.5] * n))

    monkeypatch.setattr(osel, "_score_order", fake)
    exps = coloured_campaign(5, noise=0.02, coloured=False, n_samples=1500)
    scan = scan_orders(
        exps[0].u, outputs(exps), 3, s=8, positions=[2, 3, 4], orders=[1, 2, 3, 4], patience=9
    )
    assert scan.order == 2 and "stable order" in scan.reason
    assert scan.choices["aic"] == 2  # the information criteria rank the stable orders too


@pytest.mark.parametrize(
    ("noise", "best", "last"),
    [(0.1, 8, 16), (0.3, 7, 21)],
    ids=["explained: 8 more orders", "loss 8.9 %: 2 x 7 more orders"],
)
def test_the_default_patience_waits_longer_while_the_data_are_unexplained(noise, best, last):
    # A fixed patience of 8 stops a scan on a plateau between groups of modes (on a 60 s
    # ideal campaign the held-out loss stayed at 10-11 % from order 13 to 27 and fell to
    # 0.17 % at 33). By default the scan waits 2 n_best orders while the best loss is over
    # 1 point, and 8 once the model explains the data.
    rng = np.random.default_rng(7)
    _, exps = campaign(8, 2, 3, 2, 3, 2000, rng, noise=noise)
    scan = quiet(identify_roving, exps, order="auto", s=12).order_scan
    loss = 100 - scan.vaf_mean
    assert scan.orders.max() == last
    assert f"not improved for {last - best} orders" in scan.stopped
    assert (loss[best - 1] < 1.0) == (noise == 0.1)
    opts = {"patience": 8}
    fixed = quiet(identify_roving, exps, order="auto", s=12, scan_options=opts).order_scan
    assert fixed.orders.max() == best + 8
