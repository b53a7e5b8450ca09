"""``cvip-sim identify`` on a small synthetic campaign file."""

import warnings

import numpy as np
import pytest
from ident_systems import campaign

from cvip_sim.cli import main
from ident.campaign_format import CampaignMeta
from ident.campaign_writer import write_campaign
from ident.experiment import RovingExperiment
from ident.rigid_body import MountFrames, mount_frames


def _geometry():
    table = mount_frames(0.085, "table")
    payload = mount_frames(0.04, "payload")
    return MountFrames(
        table.positions + payload.positions,
        np.vstack([table.origins, payload.origins + np.array([0.0, 0.0, 0.5])]),
        np.vstack([table.rotations, payload.rotations]),
    )


def _vafs(text: str, count: int) -> list[float]:
    """The ``count`` validation VAFs [%] of the first table that ``identify`` printed."""
    rows = [line.split("|")[1] for line in text.splitlines() if "|" in line and "%" in line]
    vafs = [float(v) for row in rows for v in row.split("%")[:-1]]
    assert len(vafs) >= count, text
    return vafs[:count]


@pytest.mark.slow
def test_identify_prints_vaf_table_and_writes_model(tmp_path, capsys):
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
    out = tmp_path / "model.npz"
    argv = ["identify", str(path), "--order", "4", "-s", "6", "--preprocess", "none"]
    code = main([*argv, "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "Roving sensor position" in text and "singular values" in text
    assert text.count("%") == 2 * 4 * 3  # VAF and fit tables: (l0 + lj) rows x 3 positions
    assert "validation fit" in text and "nan" not in text
    # The data are an order-4 system with 1 % output noise: every validation VAF is
    # 100 % in the table (measured 99.99 %); a wrong model or VAF formula is far below.
    assert min(_vafs(text, 4 * 3)) >= 99.0, text
    assert "warning" not in text
    with np.load(out) as model:
        assert model["A"].shape == (4, 4)
        names = ["ref1", "ref2", "ref3", "pos2_rov1", "pos3_rov1", "pos8_rov1"]
        assert list(model["outputs"]) == names
    from ident.roving_file import load_roving_file

    saved = load_roving_file(out)  # complete: closed-loop --design-model can use it
    assert saved.model.positions == (2, 3, 8)
    assert (saved.model.settings.order, saved.model.settings.s) == (4, 6)
    assert saved.preprocessing == ()
    assert not list(tmp_path.glob("*.tmp"))


def test_identify_reports_bad_arguments(tmp_path, capsys):
    assert main(["identify", str(tmp_path / "missing.h5"), "--order", "4", "-s", "6"]) == 2
    assert "no campaign file" in capsys.readouterr().err


@pytest.mark.slow
def test_identify_preprocesses_like_the_thesis_by_default(tmp_path, capsys):
    # Lab-like data: a DC offset on the outputs (gravity on an accelerometer) and the
    # rig's 2-sample delay. Raw, the offset needs a pole at z = 1; the default thesis
    # preprocessing (detrend, 3 Hz high-pass, delay removal) removes both.
    rng = np.random.default_rng(1)
    _, exps = campaign(4, 2, 3, 1, 2, 3000, rng, noise=0.01)

    def lab(y):
        return np.vstack([np.zeros((2, y.shape[1])), y[:-2]]) + 9.81

    exps = [
        RovingExperiment(u=e.u, y_ref=lab(e.y_ref), y_rov=lab(e.y_rov), position=p)
        for e, p in zip(exps, (2, 8), strict=True)
    ]
    meta = CampaignMeta(
        sample_rate=1000.0, positions=(2, 8), phases=("all",), geometry=_geometry()
    )
    path = write_campaign(tmp_path / "c.h5", meta, exps)
    assert main(["identify", str(path), "--order", "4", "-s", "8"]) == 0
    text = capsys.readouterr().out
    assert "preprocessed: detrend" in text and "remove_delay {'delay': 2}" in text
    # measured 96-98 %
    assert "unstable" not in text and min(_vafs(text, 4 * 2)) > 90, text
    assert main(["identify", str(path), "--order", "4", "-s", "8", "--preprocess", "none"]) == 0
    raw = capsys.readouterr().out
    assert "preprocessed" not in raw
    # Raw, the offset and the delay spoil the model: measured 59-66 % (0-17 % without
    # stabilisation).
    assert max(_vafs(raw, 4 * 2)) < 80, raw


def _truth_campaign(tmp_path, rov_name="rov1"):
    """A small campaign file with ground truth: the true model of every position."""
    from ident.campaign_format import ExperimentTruth, TrueModel

    rng = np.random.default_rng(3)
    (a, b, c, d), exps = campaign(4, 2, 3, 1, 2, 2400, rng, noise=0.01)
    positions = (2, 3)
    exps = [
        RovingExperiment(u=e.u, y_ref=e.y_ref, y_rov=e.y_rov, position=p, phase="all")
        for e, p in zip(exps, positions, strict=True)
    ]
    models = {}
    for j, p in enumerate(positions):
        rows = [0, 1, 2, 3 + j]
        models[p] = TrueModel(
            a, b, c[rows], d[rows], 1e-3, ("u1", "u2"), ("ref1", "ref2", "ref3", rov_name)
        )
    zero = np.zeros((2400, 6))
    meta = CampaignMeta(
        sample_rate=1000.0,
        positions=positions,
        phases=("all",),
        geometry=_geometry(),
        has_truth=True,
    )
    truths = [ExperimentTruth(pedestal_bottom=zero, poi=zero) for _ in exps]
    return write_campaign(tmp_path / "t.h5", meta, exps, truths=truths, models=models)


@pytest.mark.slow
def test_identify_compares_with_the_true_model_where_the_file_has_one(tmp_path, capsys):
    path = _truth_campaign(tmp_path)
    argv = ["identify", str(path), "--order", "4", "-s", "6", "--preprocess", "none"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "frequency response vs the true model, 10-400 Hz, magnitude error (dB)" in text
    assert "phase error (deg)" in text
    # Order-4 data with 1 % noise: the model's frequency response is the true one.
    block = text.split("magnitude error (dB)")[1].split("phase error")[0]
    rows = [ln.split("|") for ln in block.splitlines() if ln.startswith(("ref", "roving"))]
    cells = [float(v) for _, right in rows for v in right.split()]
    assert len(cells) == 4 * 2 and max(cells) < 0.5, block


def _scale_identified_a(monkeypatch, factor: float) -> None:
    """Make ``cvip-sim identify`` return its model with ``A`` scaled by ``factor``."""
    import dataclasses

    import control

    import ident

    real = ident.identify_roving

    def scaled(*args, **kwargs):
        model = real(*args, **kwargs)
        s = model.system
        bad = control.ss(
            factor * model.A,
            model.B,
            model.C,
            model.D,
            s.dt,
            inputs=list(s.input_labels),
            outputs=list(s.output_labels),
        )
        return dataclasses.replace(model, system=bad)

    monkeypatch.setattr(ident, "identify_roving", scaled)


def test_identify_reports_a_diverging_validation_instead_of_nan(tmp_path, capsys, monkeypatch):
    # A model whose simulation overflows over the validation record (issue 14: pages of
    # overflow warnings and a table of nan% with exit status 0).
    _scale_identified_a(monkeypatch, 3.0)
    path = _truth_campaign(tmp_path)
    argv = ["identify", str(path), "--order", "4", "-s", "6", "--preprocess", "none"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no overflow warnings
        code = main(argv)
    captured = capsys.readouterr()
    assert code == 1
    assert "nan" not in captured.out
    assert "validation failed" in captured.err and "spectral radius" in captured.err


@pytest.mark.slow
def test_identify_skips_a_true_model_whose_channels_do_not_match(tmp_path, capsys):
    path = _truth_campaign(tmp_path, rov_name="other")
    argv = ["identify", str(path), "--order", "4", "-s", "6", "--preprocess", "none"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "comparison with the true model skipped" in text and "'rov1'" in text


def test_identify_refine_prints_the_before_after_table(tmp_path, capsys, monkeypatch):
    # A deliberately perturbed subspace model (A scaled by 0.99): --refine recovers it
    # and says so; without --refine nothing is refined (the flag is off by default).
    _scale_identified_a(monkeypatch, 0.99)
    path = _truth_campaign(tmp_path)
    argv = ["identify", str(path), "--order", "4", "-s", "6", "--preprocess", "none"]
    assert main(argv) == 0
    assert "refinement" not in capsys.readouterr().out
    assert main([*argv, "--refine"]) == 0
    text = capsys.readouterr().out
    assert "validation VAF before refinement" in text
    assert "validation VAF after refinement" in text
    assert "returned the refined model" in text
    lowest = text.split("lowest validation VAF ")[1].split(",")[0]
    before, after = (float(v.strip(" %")) for v in lowest.split("->"))
    assert after > before, lowest
    # The refined model's residual verdicts come with it (issue 16: reported per output),
    # after the refinement's table; --no-residuals leaves them out.
    assert "whiteness (Ljung-Box)" in text
    assert text.index("whiteness (Ljung-Box)") > text.index("validation VAF after refinement")
    assert main([*argv, "--refine", "--no-residuals"]) == 0
    assert "whiteness (Ljung-Box)" not in capsys.readouterr().out


def _white_noise_campaign(tmp_path):
    rng = np.random.default_rng(0)
    _, exps = campaign(4, 2, 3, 1, 3, 3000, rng, noise=0.05)
    exps = [
        RovingExperiment(u=e.u, y_ref=e.y_ref, y_rov=e.y_rov, position=p, phase="all")
        for e, p in zip(exps, (2, 3, 8), strict=True)
    ]
    meta = CampaignMeta(
        sample_rate=1000.0, positions=(2, 3, 8), phases=("all",), geometry=_geometry()
    )
    return write_campaign(tmp_path / "c.h5", meta, exps)


def _residual_counts(text: str) -> tuple[int, int, int]:
    line = next(x for x in text.splitlines() if x.startswith("white: "))
    white, _, rest = line.removeprefix("white: ").partition(" of ")
    total, _, rest = rest.partition(" cells; independent of the inputs: ")
    indep = rest.split(" of ")[0]
    return int(white), int(indep), int(total)


def test_identify_residuals_pass_at_the_true_order_and_fail_undermodelled(tmp_path, capsys):
    # Order-4 system, white output noise: at order 4 the one-step errors are the noise
    # (white, independent of the inputs); at order 2 the missing modes colour them.
    path = _white_noise_campaign(tmp_path)
    argv = ["identify", str(path), "-s", "8", "--preprocess", "none", "--residuals"]
    assert main([*argv, "--order", "4"]) == 0
    text = capsys.readouterr().out
    assert "whiteness (Ljung-Box)" in text and "independence of the inputs" in text
    white, indep, total = _residual_counts(text)
    assert total == 4 * 3
    assert white >= total - 1 and indep >= total - 1, text  # 99 %: one chance failure
    assert main([*argv, "--order", "2"]) == 0
    white2, indep2, _ = _residual_counts(capsys.readouterr().out)
    assert white2 <= total // 2 and indep2 <= total // 2
    assert main([*argv[:-1], "--order", "4"]) == 0  # off by default
    assert "whiteness (Ljung-Box)" not in capsys.readouterr().out
    figs = tmp_path / "figs"
    figs.mkdir()
    assert main([*argv, "--order", "4", "--residuals-plot", str(figs)]) == 0
    written = sorted(p.name for p in figs.iterdir())
    assert written == ["residuals_pos2.png", "residuals_pos3.png", "residuals_pos8.png"]
    assert all((figs / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in written)
    capsys.readouterr()
    assert main([*argv[:-1], "--order", "4", "--residuals-plot", str(figs)]) == 2
    assert "--residuals-plot needs --residuals" in capsys.readouterr().err
