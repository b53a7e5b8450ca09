"""Static figures: content drawn equals the input, PNGs are written, bad input raises."""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from cvip_sim.viz import frequency_figures as ff
from cvip_sim.viz import plots

FS = 1000.0


def _png(fig, tmp_path, name):
    path = plots.save(fig, tmp_path / f"{name}.png", dpi=50)  # low dpi keeps tests fast
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 5_000, f"{name}.png is only {path.stat().st_size} bytes"
    pixels = imread(path)
    w, h = fig.get_size_inches() * 50
    # within a pixel: matplotlib 3.9 floors 4.4 in x 50 dpi to 219, 3.10 rounds to 220
    assert np.allclose(pixels.shape[:2], (h, w), atol=1.0), (pixels.shape, h, w)
    inked = np.mean(np.any(pixels[..., :3] < 0.9, axis=-1))
    assert inked > 0.03, f"{name}.png is almost blank ({inked:.1%} inked)"
    return path


def _first_order(a, b, names=("u1", "u2"), outs=("y1",)):
    """y = b/(z - a) u1 + 2 b/(z - a) u2, sampled at FS."""
    return ct.ss([[a]], [[b, 2 * b]], [[1.0]], [[0.0, 0.0]], 1 / FS, inputs=names, outputs=outs)


# ------------------------------------------------------------------ singular values
def test_singular_values_marks_the_order(tmp_path):
    sv = np.r_[np.logspace(1, -1, 7), np.logspace(-3, -5, 30)]
    fig = plots.plot_singular_values(sv, order=7)
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log"
    assert ax.get_xlabel() == "index i [-]" and "singular value" in ax.get_ylabel()
    assert ax.get_title() == "First 37 singular values"
    kept, gone, cut = ax.get_lines()
    np.testing.assert_array_equal(kept.get_xdata(), np.arange(1, 8))
    np.testing.assert_array_equal(kept.get_ydata(), sv[:7])
    np.testing.assert_array_equal(gone.get_ydata(), sv[7:])
    assert cut.get_xdata()[0] == 7.5
    assert any(t.get_text() == "n = 7" for t in ax.texts)
    _png(fig, tmp_path, "sv")


@pytest.mark.parametrize(
    ("sv", "order", "exc", "match"),
    [
        (np.array([1.0, 2.0]), None, ValueError, "non-increasing"),
        (np.array([1.0, 0.0]), None, ValueError, "> 0"),
        (np.ones((2, 2)), None, ValueError, "1-D array"),
        (np.array([2.0, 1.0]), 3, ValueError, r"order must be in 1\.\.2"),
        (np.array([2.0, 1.0]), 1.0, TypeError, "order must be an int"),
    ],
)
def test_singular_values_bad_input(sv, order, exc, match):
    with pytest.raises(exc, match=match):
        plots.plot_singular_values(sv, order)


# ------------------------------------------------------------------------------ PSD
def test_psd_per_channel_with_models_and_weighting(tmp_path):
    f = np.linspace(0, 500, 513)
    data = np.column_stack([1e-4 * (1 + f), 1e-6 * (1 + f**2)])
    models = {"10th order": 1.2 * data, "18th order": 0.8 * data}
    w = 1 / np.sqrt(1 + (f / 100) ** 2)
    fig = plots.plot_psd(
        f, data, ["acc x", "acc z"], ["m/s^2", "m/s^2"], models=models, weighting=w
    )
    main = [ax for ax in fig.axes if ax.get_title(loc="left")]
    twins = [ax for ax in fig.axes if ax.get_ylabel() == "weighting [dB]"]
    assert [ax.get_title(loc="left") for ax in main] == ["acc x", "acc z"]
    assert len(twins) == 2
    assert main[-1].get_xlabel() == "frequency [Hz]"
    assert main[0].get_ylabel() == "PSD [(m/s^2)$^2$/Hz]"
    for k, ax in enumerate(main):
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        lines = ax.get_lines()
        assert [ln.get_label() for ln in lines] == ["data", "10th order", "18th order"]
        # 0 Hz is dropped for the log axis
        np.testing.assert_array_equal(lines[0].get_xdata(), f[1:])
        np.testing.assert_array_equal(lines[0].get_ydata(), data[1:, k])
        np.testing.assert_array_equal(lines[2].get_ydata(), 0.8 * data[1:, k])
    np.testing.assert_allclose(twins[0].get_lines()[0].get_ydata(), 20 * np.log10(w[1:]))
    _png(fig, tmp_path, "psd")


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"data": np.ones((10, 2))}, ValueError, r"data must have shape \(11, channels\)"),
        ({"names": ["x", "y"]}, ValueError, "names must hold 1 strings"),
        ({"models": {"m": np.ones((11, 2))}}, ValueError, r"models\['m'\] must have shape"),
        ({"data": -np.ones(11)}, ValueError, "data PSD must be > 0"),
        ({"freqs": np.linspace(10, 0, 11)}, ValueError, "strictly increasing"),
        ({"weighting": np.ones((11, 3))}, ValueError, "weighting must have 1 or 1 columns"),
        ({"units": "m"}, TypeError, "units must be a sequence"),
        ({"weighting": np.zeros(11)}, ValueError, "weighting must be nonzero"),
    ],
)
def test_psd_bad_input(kwargs, exc, match):
    args = {
        "freqs": np.linspace(0, 10, 11),
        "data": np.ones(11),
        "names": ["x"],
        "units": ["m"],
    } | kwargs
    with pytest.raises(exc, match=match):
        plots.plot_psd(
            args.pop("freqs"), args.pop("data"), args.pop("names"), args.pop("units"), **args
        )


# ------------------------------------------------------------------------------ VAF
def test_vaf_heatmap_annotates_every_cell(tmp_path):
    vaf = np.array([[98.0, 96.4], [42.0, -12.0], [100.0, 65.0]])
    fig = plots.plot_vaf_heatmap(vaf, ["piezo 1", "ref x", "ref z"], [2, 3], title="Table 2-2")
    ax, cbar = fig.axes
    assert ax.get_title() == "Table 2-2" and ax.get_xlabel() == "roving sensor position"
    assert cbar.get_ylabel() == "VAF [%]"
    np.testing.assert_array_equal(ax.get_images()[0].get_array(), vaf)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["2", "3"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["piezo 1", "ref x", "ref z"]
    texts = {
        (round(t.get_position()[1]), round(t.get_position()[0])): t.get_text() for t in ax.texts
    }
    assert texts == {
        (0, 0): "98%",
        (0, 1): "96%",
        (1, 0): "42%",
        (1, 1): "-12%",
        (2, 0): "100%",
        (2, 1): "65%",
    }
    _png(fig, tmp_path, "vaf")


@pytest.mark.parametrize(
    ("vaf", "outputs", "positions", "match"),
    [
        (np.ones(3), ["a"], [1], "2-D array"),
        (np.ones((2, 2)), ["a"], [1, 2], "outputs must hold 2"),
        (np.ones((2, 2)), ["a", "b"], [1], "positions must hold 2"),
        (np.full((2, 2), np.nan), ["a", "b"], [1, 2], "NaN"),
    ],
)
def test_vaf_heatmap_bad_input(vaf, outputs, positions, match):
    with pytest.raises(ValueError, match=match):
        plots.plot_vaf_heatmap(vaf, outputs, positions)


# ----------------------------------------------------------------------------- Bode
UNITS = {"u1": "A", "u2": "V", "u": "A", "y": "m/s^2", "y1": "m/s^2"}


def test_bode_magnitude_and_phase_match_the_transfer_function(tmp_path):
    true, ident = _first_order(0.9, 0.1), _first_order(0.85, 0.15)
    fig = ff.plot_bode(ident, true, units=UNITS, inputs=["u1", 1], n_points=300)
    mags = [ax for ax in fig.axes if ax.get_ylabel().startswith("|G|")]
    phases = [ax for ax in fig.axes if ax.get_ylabel() == "phase [deg]"]
    assert [ax.get_title() for ax in mags] == ["u1 -> y1", "u2 -> y1"]
    assert [ax.get_ylabel() for ax in mags] == ["|G| [m/s^2/A]", "|G| [m/s^2/V]"]
    assert all(ax.get_xlabel() == "frequency [Hz]" for ax in phases)
    for ax, ph, gain in zip(mags, phases, (1.0, 2.0), strict=True):
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        true_line, id_line = ax.get_lines()
        f = true_line.get_xdata()
        assert f[-1] == pytest.approx(FS / 2) and f[0] == pytest.approx(FS / 2000)
        z = np.exp(2j * np.pi * f / FS)
        g_true, g_id = gain * 0.1 / (z - 0.9), gain * 0.15 / (z - 0.85)
        np.testing.assert_allclose(true_line.get_ydata(), np.abs(g_true), rtol=1e-9)
        np.testing.assert_allclose(id_line.get_ydata(), np.abs(g_id), rtol=1e-9)
        p_true, p_id = ph.get_lines()
        np.testing.assert_allclose(
            p_true.get_ydata(), np.degrees(np.unwrap(np.angle(g_true))), atol=1e-9
        )
        np.testing.assert_allclose(
            p_id.get_ydata(), np.degrees(np.unwrap(np.angle(g_id))), atol=1e-9
        )
    _png(fig, tmp_path, "bode")


def test_bode_continuous_true_model_against_discrete_identified():
    true = ct.ss([[-10.0]], [[10.0]], [[1.0]], [[0.0]], inputs=["u"], outputs=["y"])
    ident = ct.ss([[0.99]], [[0.01]], [[1.0]], [[0.0]], 1 / FS, inputs=["u"], outputs=["y"])
    fig = ff.plot_bode(ident, true, units=UNITS, f_min=0.1, n_points=50)
    true_line, _ = fig.axes[0].get_lines()
    f = true_line.get_xdata()
    np.testing.assert_allclose(true_line.get_ydata(), np.abs(10 / (2j * np.pi * f + 10)))


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"inputs": ["u3"]}, KeyError, "unknown input 'u3'"),
        ({"outputs": ["y2"]}, KeyError, "unknown output 'y2'"),
        ({"inputs": [5]}, ValueError, r"input index must be in 0\.\.1"),
        ({"f_max": 600.0}, ValueError, "above the Nyquist"),
        ({"f_min": 600.0, "f_max": 400.0}, ValueError, "0 < f_min < f_max"),
        ({"units": {"u1": "A", "u2": "A"}}, KeyError, "no entry for output 'y1'"),
    ],
)
def test_bode_bad_input(kwargs, exc, match):
    sys = _first_order(0.9, 0.1)
    with pytest.raises(exc, match=match):
        ff.plot_bode(sys, sys, **({"units": UNITS} | kwargs))


def test_bode_needs_state_space_and_a_frequency_range():
    cont = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]], inputs=["u"], outputs=["y"])
    with pytest.raises(ValueError, match="f_max is required"):
        ff.plot_bode(cont, cont, units=UNITS)
    with pytest.raises(TypeError, match=r"identified must be a control\.StateSpace"):
        ff.plot_bode(ct.tf([1], [1, 1]), cont, units=UNITS)
    vague = ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], True, inputs=["u"], outputs=["y"])
    with pytest.raises(ValueError, match="unspecified dt"):
        ff.plot_bode(vague, cont, units=UNITS, f_max=10.0)


# ------------------------------------------------------------------ transmissibility
def test_transmissibility_open_vs_closed(tmp_path):
    f = np.linspace(0, 500, 1001)
    ol = 1 / (1 - (f / 16) ** 2 + 0.04j * f / 16)
    cl = 1 / (1 - (f / 16) ** 2 + 1.0j * f / 16)
    fig = ff.plot_transmissibility(f, ol, cl, ["pedestal z -> POI z"])
    (ax,) = fig.axes
    assert ax.get_title(loc="left") == "pedestal z -> POI z"
    assert ax.get_xlabel() == "frequency [Hz]" and ax.get_ylabel() == "|T| [-]"
    assert fig.get_suptitle() == "Transmissibility: open vs closed loop"
    open_line, closed_line, _unity = ax.get_lines()
    assert (open_line.get_label(), closed_line.get_label()) == ("open loop", "closed loop")
    np.testing.assert_array_equal(open_line.get_ydata(), np.abs(ol[1:]))
    np.testing.assert_array_equal(closed_line.get_ydata(), np.abs(cl[1:]))
    _png(fig, tmp_path, "transmissibility")


def test_transmissibility_bad_input():
    f = np.linspace(1, 10, 5)
    with pytest.raises(ValueError, match="same shape"):
        ff.plot_transmissibility(f, np.ones((5, 2)), np.ones((5, 1)), ["a", "b"])
    with pytest.raises(ValueError, match="nonzero"):
        ff.plot_transmissibility(f, np.zeros(5), np.ones(5), ["a"])
    with pytest.raises(ValueError, match=r"open_loop must have shape \(5, channels\)"):
        ff.plot_transmissibility(f, np.ones(4), np.ones(5), ["a"])
    with pytest.raises(ValueError, match="both coherence_open and coherence_closed"):
        ff.plot_transmissibility(f, np.ones(5), np.ones(5), ["a"], coherence_open=np.ones(5))
    with pytest.raises(ValueError, match=r"coherence_closed must lie in \[0, 1\]"):
        ff.plot_transmissibility(
            f, np.ones(5), np.ones(5), ["a"], coherence_open=np.ones(5),
            coherence_closed=np.full(5, 2.0),
        )  # fmt: skip


# ----------------------------------------------------------------------------- save
def test_save_is_atomic_and_checks_the_format(tmp_path):
    fig = plots.plot_singular_values(np.array([3.0, 2.0, 1.0]))
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")
    plots.save(fig, target, dpi=30)
    assert target.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="path suffix must be one of"):
        plots.save(fig, tmp_path / "fig.pgnn")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        plots.save(fig, tmp_path / "nowhere" / "fig.png")
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_failed_render_leaves_the_old_file(tmp_path, monkeypatch):
    fig = plots.plot_singular_values(np.array([3.0, 2.0, 1.0]))
    target = tmp_path / "fig.png"
    target.write_bytes(b"old")

    def broken(*args, **kwargs):
        raise RuntimeError("renderer died")

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(RuntimeError, match="renderer died"):
        plots.save(fig, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_figures_never_reach_pyplot_state():
    """python-control imports pyplot, but none of our figures may register with it."""
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    sys_ = _first_order(0.9, 0.1)
    figs = [
        plots.plot_singular_values(np.array([2.0, 1.0]), order=1),
        plots.plot_psd(np.array([1.0, 2.0]), np.ones(2), ["x"], ["m"]),
        plots.plot_vaf_heatmap(np.ones((1, 1)), ["x"], [2]),
        ff.plot_bode(sys_, sys_, units={"u1": "A", "u2": "A", "y1": "m"}, n_points=10),
        ff.plot_transmissibility(np.array([1.0, 2.0]), np.ones(2), np.ones(2), ["x"]),
    ]
    assert plt.get_fignums() == before
    assert all(type(f.canvas).__name__ == "FigureCanvasAgg" for f in figs)


def _labels(fig):
    """Every text a reader sees on a figure: suptitle, panel titles, axis labels, legends."""
    sup = fig.get_suptitle() if hasattr(fig, "get_suptitle") else fig._suptitle.get_text()
    panels = []
    for ax in fig.axes:
        legend = ax.get_legend()
        panels.append((
            ax.get_title(loc="left"), ax.get_title(), ax.get_xlabel(), ax.get_ylabel(),
            tuple(t.get_text() for t in legend.get_texts()) if legend else (),
        ))  # fmt: skip
    return sup, panels


def test_roving_plot_campaign_psds_labels_panels_by_channel_and_curves_by_position(
    tmp_path, monkeypatch
):
    """``cvip-sim roving --plots`` and the demo (viz.campaign) label their PSD figures:
    panels titled by channel, one legend entry per position."""
    from cvip_sim.viz import campaign
    from cvip_sim.viz.campaign import ExperimentPSD

    f = np.linspace(1, 500, 64)
    psds = {
        (p, "voice_coil"): ExperimentPSD(
            position=p, phase="voice_coil", freqs=f, reference=np.full((64, 2), 1e-4),
            roving=np.full((64, 3), 1e-6 * p), ref_names=("piezo_1", "acc_1_x"),
            ref_units=("V", "m/s^2"), rov_names=("acc_2_x", "acc_2_y", "acc_2_z"),
            rov_units=("m/s^2",) * 3,
        )
        for p in (2, 3, 4)
    }  # fmt: skip
    saved = {}
    real_save = plots.save

    def save(fig, path, **kw):  # the figures the roving command writes, as written
        saved[Path(path).stem] = fig
        return real_save(fig, path, dpi=50)

    monkeypatch.setattr(plots, "save", save)
    written = campaign.plot_campaign_psds(psds, tmp_path)
    assert [p.name for p in written] == [
        "psd_voice_coil_reference.png",
        "psd_voice_coil_roving.png",
    ]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in written)
    sup, panels = _labels(saved["psd_voice_coil_roving"])
    assert sup == "Roving triad, phase voice_coil: one curve per position"
    titled = [p for p in panels if p[0]]
    assert [p[0] for p in titled] == ["roving acc_2_x", "roving acc_2_y", "roving acc_2_z"]
    assert all(p[4] == ("pos 2", "pos 3", "pos 4") for p in titled)
    assert all(p[3] == "PSD [(m/s^2)$^2$/Hz]" for p in titled)
    assert panels[-1][2] == "frequency [Hz]"
    ref = [p for p in _labels(saved["psd_voice_coil_reference"])[1] if p[4]]
    assert ref[0][4] == ("mean of 3 experiments",)
