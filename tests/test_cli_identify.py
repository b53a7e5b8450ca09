"""``cvip-sim identify`` on a small synthetic campaign file."""

import numpy as np
import pytest
from ident_systems import campaign

from cvip_sim.cli import main
from ident.data import CampaignMeta, write_campaign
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
    code = main(["identify", str(path), "--order", "4", "-s", "6", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "Roving sensor position" in text and "singular values" in text
    assert text.count("%") == 4 * 3  # (l0 + lj) rows x 3 positions
    assert "warning" not in text
    with np.load(out) as model:
        assert model["A"].shape == (4, 4)
        names = ["ref1", "ref2", "ref3", "pos2_rov1", "pos3_rov1", "pos8_rov1"]
        assert list(model["outputs"]) == names
    assert not list(tmp_path.glob("*.tmp"))


def test_identify_reports_bad_arguments(tmp_path, capsys):
    assert main(["identify", str(tmp_path / "missing.h5"), "--order", "4", "-s", "6"]) == 2
    assert "no campaign file" in capsys.readouterr().err
