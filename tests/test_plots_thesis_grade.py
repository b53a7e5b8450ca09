"""Figures at thesis grade (issue 19, item 2): units on every axis, Bode phase and one
column per input, transmissibility masked by coherence with a coherence panel, PSD
panels and legends naming the right positions, VAF cells flagged with the reason."""

from __future__ import annotations

import re
from types import SimpleNamespace

import control as ct
import numpy as np
import pytest
from matplotlib.patches import Rectangle

from cvip_sim.viz import campaign, plots
from cvip_sim.viz import campaign_figures as cf
from cvip_sim.viz import frequency_figures as ff
from cvip_sim.viz.campaign import ExperimentPSD
from ident.observability import MissedDynamics, ObservabilityCheck

FS = 1000.0
UNIT = re.compile(r"\[[^\]]+\]")


def _mimo(n_in=3, n_out=2):
    rng = np.random.default_rng(3)
    a = np.diag([0.9, 0.8])
    return ct.ss(
        a,
        rng.standard_normal((2, n_in)),
        rng.standard_normal((n_out, 2)),
        np.zeros((n_out, n_in)),
        1 / FS,
        inputs=[f"vc_{k + 1}" for k in range(n_in)],
        outputs=[f"acc_{k + 1}" for k in range(n_out)],
    )


UNITS = {"vc_1": "A", "vc_2": "A", "vc_3": "A", "acc_1": "m/s^2", "acc_2": "V"}


def _psds(positions=(2, 3, 4)):
    f = np.linspace(1, 500, 64)
    return {
        (p, "voice_coil"): ExperimentPSD(
            position=p,
            phase="voice_coil",
            freqs=f,
            reference=np.full((64, 2), 1e-4),
            roving=np.full((64, 3), 1e-6 * p),
            ref_names=("piezo_1", "acc_1_x"),
            ref_units=("V", "m/s^2"),
            rov_names=("acc_2_x", "acc_2_y", "acc_2_z"),
            rov_units=("m/s^2",) * 3,
        )
        for p in positions
    }


def _coherent_case():
    f = np.linspace(0, 500, 101)
    ol = 1 / (1 - (f / 16) ** 2 + 0.04j * f / 16)
    cl = 10 * np.ones_like(f)  # a "10x amplification" that is only noise
    coh_o = np.ones_like(f)
    coh_c = np.where(f > 50, 0.3, 0.95)
    return f, ol, cl, coh_o, coh_c


def _check_units(fig):
    """Every drawn axes: y label with a [unit]; the bottom row: x label with a unit."""
    drawn = [ax for ax in fig.axes if ax.axison and ax.get_visible()]
    assert drawn
    for ax in drawn:
        if ax.get_images() or ax.get_label() == "<colorbar>":
            continue  # heat map: categorical rows/columns; the colour bar is checked apart
        assert UNIT.search(ax.get_ylabel()), f"no unit in y label {ax.get_ylabel()!r}"
        labelled = ax.xaxis.get_tick_params().get("labelbottom", True)  # absent if default
        if labelled and ax.get_subplotspec().is_last_row():
            assert UNIT.search(ax.get_xlabel()), f"no unit in x label {ax.get_xlabel()!r}"


# ------------------------------------------------------------------- units everywhere
def test_every_figure_labels_its_axes_with_units():
    sys_ = _mimo()
    f, ol, cl, coh_o, coh_c = _coherent_case()
    figs = [
        plots.plot_singular_values(np.array([3.0, 2.0, 1.0]), order=2),
        plots.plot_psd(np.array([1.0, 2.0]), np.ones(2), ["x"], ["m"]),
        ff.plot_bode(sys_, sys_, units=UNITS, n_points=20),
        ff.plot_transmissibility(f, ol, cl, ["a_z"], coherence_open=coh_o, coherence_closed=coh_c),
        *campaign.psd_figures(_psds()).values(),
    ]
    for fig in figs:
        _check_units(fig)
    vaf = plots.plot_vaf_heatmap(np.ones((1, 1)), ["x"], [2])
    assert vaf.axes[-1].get_ylabel() == "VAF [%]"


# ------------------------------------------------------------------------------ Bode
def test_bode_has_phase_and_one_column_per_input():
    sys_ = _mimo()
    fig = ff.plot_bode(sys_, sys_, units=UNITS, n_points=20)
    grid = {(ax.get_subplotspec().rowspan.start, ax.get_subplotspec().colspan.start): ax
            for ax in fig.axes}  # fmt: skip
    assert sorted({c for _, c in grid}) == [0, 1, 2]  # three inputs, three columns
    assert sorted({r for r, _ in grid}) == [0, 1, 2, 3]  # magnitude + phase per output
    for c in range(3):
        assert grid[0, c].get_title() == f"vc_{c + 1} -> acc_1"
        assert grid[0, c].get_ylabel() == "|G| [m/s^2/A]"
        assert grid[2, c].get_ylabel() == "|G| [V/A]"
        for r in (1, 3):
            assert grid[r, c].get_ylabel() == "phase [deg]"
            assert grid[r, c].get_yscale() == "linear" and len(grid[r, c].get_lines()) == 2
    sub = ff.plot_bode(sys_, None, units=UNITS, inputs=["vc_2"], outputs=["acc_2"], n_points=20)
    assert [ax.get_title() for ax in sub.axes if ax.get_title()] == ["vc_2 -> acc_2"]
    assert len(sub.axes) == 2 and all(len(ax.get_lines()) == 1 for ax in sub.axes)


# ------------------------------------------------------------------ transmissibility
def test_transmissibility_masks_low_coherence_and_draws_it():
    f, ol, cl, coh_o, coh_c = _coherent_case()
    fm = np.logspace(0, np.log10(500), 50)
    model = (fm, 1 / (1 - (fm / 16) ** 2), np.ones_like(fm))
    fig = ff.plot_transmissibility(
        f, ol, cl, ["pedestal a_z -> POI a_z"], coherence_open=coh_o,
        coherence_closed=coh_c, model=model,
    )  # fmt: skip
    mag, coh = fig.axes
    lines = {ln.get_label(): ln for ln in mag.get_lines()}
    closed = lines["closed loop (H1)"]
    y = np.asarray(closed.get_ydata())
    low = coh_c[1:] < 0.8
    assert low.any() and np.all(np.isnan(y[low])) and np.all(y[~low] == 10.0)
    assert not np.isnan(lines["open loop (H1)"].get_ydata()).any()
    # the linear model over the whole band, unmasked
    lm = lines["closed loop, linear model"]
    np.testing.assert_array_equal(lm.get_xdata(), fm)
    assert "0.8" in mag.get_title(loc="right")
    assert coh.get_ylabel() == "coherence $\\gamma^2$ [-]"
    _, c_closed, threshold = coh.get_lines()
    np.testing.assert_array_equal(c_closed.get_ydata(), coh_c[1:])
    assert list(threshold.get_ydata()) == [0.8, 0.8]


# ------------------------------------------------------------------------------ PSD
def test_roving_psd_titles_name_channels_and_legends_name_positions():
    figs = campaign.psd_figures(_psds((2, 3, 4)))
    assert set(figs) == {"psd_voice_coil_reference", "psd_voice_coil_roving"}
    panels = [ax for ax in figs["psd_voice_coil_roving"].axes if ax.get_title(loc="left")]
    assert [ax.get_title(loc="left") for ax in panels] == [
        "roving acc_2_x", "roving acc_2_y", "roving acc_2_z",
    ]  # fmt: skip
    for ax in panels:
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert labels == ["pos 2", "pos 3", "pos 4"]
        for line, p in zip(ax.get_lines(), (2, 3, 4), strict=True):
            np.testing.assert_array_equal(line.get_ydata(), np.full(64, 1e-6 * p))
    ref = [ax for ax in figs["psd_voice_coil_reference"].axes if ax.get_legend()]
    assert [t.get_text() for t in ref[0].get_legend().get_texts()] == ["mean of 3 experiments"]


# ------------------------------------------------------------------------------ VAF
def _model(flagged=(3,), shares=(0.01, 0.4, 0.02)):
    check = ObservabilityCheck(
        order=11, method="IIb", tol=0.1, positions=(2, 3), shares=np.array([0.02, 0.3]),
        flagged=flagged, fix_order=None, searched_to=20, source="search",
        missed=MissedDynamics(np.array([31.5]), np.array([0.01]), np.array(shares)),
        missed_position=3, channel_names=("x", "y", "z"),
    )  # fmt: skip
    return SimpleNamespace(
        observability=check, unobservable_positions=flagged, rov_names=("x", "y", "z"),
        positions=(2, 3), unexplained=check.shares,
    )  # fmt: skip


ROWS = ("piezo_1", "roving x", "roving y", "roving z")


def test_vaf_figure_marks_flagged_cells_and_states_the_reason():
    model = _model()
    flagged, reason = cf.observability_flags(model, ROWS, (2, 3))
    want = np.zeros((4, 2), bool)
    want[2, 1] = True  # only roving y (share 40 % > 10 %) at the flagged position 3
    np.testing.assert_array_equal(flagged, want)
    assert model.observability.message() in reason
    vaf = np.array([[95.0, 95.0], [97.0, 95.0], [20.0, 17.0], [93.0, 95.0]])
    fig = plots.plot_vaf_heatmap(vaf, ROWS, (2, 3), flagged=flagged, reason=reason)
    ax = fig.axes[0]
    frames = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_hatch()]
    assert [(p.get_x() + 0.5, p.get_y() + 0.5) for p in frames] == [(1.0, 2.0)]
    texts = {(round(t.get_position()[1]), round(t.get_position()[0])): t.get_text()
             for t in ax.texts}  # fmt: skip
    assert texts[2, 1] == "17%*" and texts[2, 0] == "20%"
    notes = [t.get_text().replace("\n", " ") for a in fig.axes for t in a.texts]
    notes = [t for t in notes if "thesis 2-2-5" in t]
    assert len(notes) == 1 and "31.5 Hz" in notes[0] and "tolerance 10.0 %" in notes[0]


def test_vaf_flags_every_roving_channel_where_the_check_has_no_channel_shares():
    flagged, reason = cf.observability_flags(_model(flagged=(2, 3)), ROWS, (2, 3))
    want = np.zeros((4, 2), bool)
    want[1:, 0] = True  # position 2: flagged, its channels not measured
    want[2, 1] = True  # position 3: the missed mode is in roving y only
    np.testing.assert_array_equal(flagged, want)
    assert "Per-channel shares are measured at position 3 only" in reason
    assert "positions (2,) every roving channel is marked" in reason


def test_vaf_figure_says_so_when_nothing_is_flagged():
    model = _model(flagged=())
    flagged, reason = cf.observability_flags(model, ROWS, (2, 3))
    assert not flagged.any()
    assert "No cell is flagged" in reason and "observes the dynamics" in reason
    fig = plots.plot_vaf_heatmap(np.ones((4, 2)), ROWS, (2, 3), flagged=flagged, reason=reason)
    assert not [p for p in fig.axes[0].patches if p.get_hatch()]
    with pytest.raises(ValueError, match=r"flagged must be a bool array of shape \(4, 2\)"):
        plots.plot_vaf_heatmap(np.ones((4, 2)), ROWS, (2, 3), flagged=np.ones((2, 4), bool))
