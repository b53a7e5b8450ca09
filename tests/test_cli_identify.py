"""``cvip-sim identify`` on a small synthetic campaign file."""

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
    assert text.count("%") == 4 * 3  # (l0 + lj) rows x 3 positions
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
    rows = [line.split("|")[1] for line in text.splitlines() if "|" in line and "%" in line]
    vafs = [float(v) for row in rows for v in row.split("%")[:-1]]
    assert len(vafs) == 4 * 2
    assert "unstable" not in text and min(vafs) > 90, text
    assert main(["identify", str(path), "--order", "4", "-s", "8", "--preprocess", "none"]) == 0
    assert "preprocessed" not in capsys.readouterr().out
