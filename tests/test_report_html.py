"""``cvip-sim report DIR`` (issue 19, item 4): one self-contained HTML page of a run's
output, checked in headless Chromium for broken images, horizontal overflow and tables.

The output directory is built once per module from real writers: a short campaign, the
``identify`` command on it (its printed output saved as a log), the roving PSD figures,
a sweep table written by ``ResultsWriter`` (no figure: the report renders it), a
closed-loop runs file of constructed records, a VAF table wide enough to be printed in two
blocks, the modal table of ``cvip-sim modes``, and files the page cannot show.
"""

from __future__ import annotations

import contextlib
import html
import io
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cvip_sim.cli import main
from cvip_sim.cli.report import build_report, scan, write_report
from cvip_sim.cli.report_results import discrete_modes
from cvip_sim.viz.report import parse_modal_table, parse_text_tables

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")

#: Appended to a copy of the page (the report itself has no script): after every image
#: has loaded or failed, write what the test checks into the DOM for --dump-dom.
CHECKS = """<script>
window.addEventListener("load", () => {
  const imgs = [...document.images];
  const doc = document.documentElement;
  const r = {
    images: imgs.length,
    broken: imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.alt),
    scrollWidth: doc.scrollWidth,
    bodyRight: document.body.getBoundingClientRect().right,
    innerWidth: window.innerWidth,
    tables: [...document.querySelectorAll("table")].map(t => t.className),
  };
  const out = document.createElement("pre");
  out.id = "cvip-checks";
  out.textContent = JSON.stringify(r);
  document.body.appendChild(out);
});
</script>"""


def _chromium() -> str | None:
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    return None


def _browser_checks(page: str, tmp_path: Path, width: int) -> dict:
    """Load ``page`` in headless Chromium at ``width`` px and return the CHECKS result."""
    binary = _chromium()
    if binary is None:
        pytest.skip(f"no Chromium binary on PATH (looked for {', '.join(BROWSERS)})")
    assert "</body>" in page
    target = tmp_path / f"checked_{width}.html"
    target.write_text(page.replace("</body>", CHECKS + "</body>"), encoding="utf-8")
    cmd = [
        binary, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
        f"--user-data-dir={tmp_path / 'profile'}", f"--window-size={width},900",
        "--virtual-time-budget=20000", "--dump-dom", target.as_uri(),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    m = re.search(r'<pre id="cvip-checks">(.*?)</pre>', proc.stdout, re.S)
    assert m, f"the check script did not run; DOM tail: {proc.stdout[-500:]!r}"
    return json.loads(html.unescape(m.group(1)))


def _runs():
    from cvip_sim.control.closed_loop import Disturbance, LoopRecord
    from cvip_sim.control.discrete_controller import DiscreteController

    rng = np.random.default_rng(0)
    n, fs = 400, 1000.0
    out = {}
    for label, scale in (("open_loop", 1.0), ("iff", 0.5)):
        u = rng.standard_normal((n, 6))
        ctrl = None
        if label != "open_loop":
            ctrl = DiscreteController(
                np.zeros((2, 2)), np.zeros((2, 3)), np.zeros((3, 2)), np.zeros((3, 3)),
                1 / fs, name="iff",
            )  # fmt: skip
        out[label] = LoopRecord(
            time=np.arange(n) / fs, u=u, y_ref=rng.standard_normal((n, 6)),
            cold_plate_acc=rng.standard_normal((n, 6)),
            poi_acc=scale * rng.standard_normal((n, 6)) + [0, 0, 0, 0, 0, 9.81],
            saturated=np.array([0, 3, 0]), saturation_limits=np.tile([-37.5, 37.5], (3, 1)),
            disturbance=Disturbance(u[:, :3], fs, "feedforward", "white noise <shaker>"),
            controller=ctrl, sample_rate=fs, seed=1,
        )  # fmt: skip
    return out


def _sweep(path: Path) -> None:
    from cvip_sim.sweep import ResultsWriter, SweepSpec

    if path.suffix == ".parquet":
        from cvip_sim.sweep.table_parquet import ParquetWriter as ResultsWriter

    spec = SweepSpec.from_dict({
        "seed": 3, "pipeline": ["campaign", "identify"], "metrics": ["vaf_median"],
        "parameters": [{"name": "campaign.duration", "values": [2.0, 3.0]},
                       {"name": "identify.order", "values": [4, 100]}],
        "figure": {"x": "identify.order", "y": "vaf_median", "group": "campaign.duration"},
    })  # fmt: skip
    with ResultsWriter(path, spec) as w:
        for pt in spec.points():
            failed = pt.values["identify.order"] == 100
            w.append({
                "index": pt.index, "seed": pt.seed, **pt.values,
                "vaf_median": np.nan if failed else 20.0 + pt.index,
                "status": "failed" if failed else "ok",
                "error": "ValueError: order must be <= 60 <got 100>" if failed else "",
            })  # fmt: skip
        w.finalize()


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    from cvip_sim.experiments.campaign import run_campaign
    from cvip_sim.experiments.spec import CampaignSpec
    from cvip_sim.sim.model import build_model
    from cvip_sim.sim.modes import modes
    from cvip_sim.viz.campaign import plot_campaign_psds, psd_of_experiment
    from ident.data import load_campaign
    from ident.simulate import vaf_table

    d = tmp_path_factory.mktemp("run")
    spec = CampaignSpec(
        positions=(2, 3), phases=("voice_coil",), duration=1.5, settle=0.2, roving_mass=0.0
    )
    camp = run_campaign(spec, d / "campaign.h5", workers=1, progress=False)
    log = io.StringIO()
    with contextlib.redirect_stdout(log):
        argv = ["identify", str(camp), "--order", "6", "-s", "10", "--out", str(d / "model.npz")]
        assert main(argv) == 0
    (d / "identify.log").write_text(log.getvalue())
    (d / "plots").mkdir()
    c = load_campaign(camp)
    psds = {(e.position, e.phase): psd_of_experiment(e, nperseg=256) for e in c.experiments()}
    plot_campaign_psds(psds, d / "plots")
    rows = [*(f"ref_{k}" for k in range(3)), "roving x", "roving y"]
    vaf = np.linspace(10, 99, 5 * 9).reshape(5, 9)
    (d / "vaf_table.txt").write_text(vaf_table(vaf, rows, list(range(2, 11))) + "\n")
    (d / "modes.txt").write_text(modes(build_model()).format(40.0) + "\n")
    (d / "notes.txt").write_text("<script>alert('not escaped')</script>\n")
    from cvip_sim.control.runs_file import save_runs

    save_runs(d / "closed_loop.h5", _runs())
    (d / "sweep").mkdir()
    _sweep(d / "sweep" / "table.h5")
    (d / "demo.rrd").write_bytes(b"RRF2 not a real recording")
    (d / "plots" / "bode.pdf").write_bytes(b"%PDF-1.4")
    return d


@pytest.fixture(scope="module")
def page(out_dir):
    return build_report(out_dir)


def test_report_renders_in_headless_chromium(page, out_dir, tmp_path):
    for width in (1280, 720):
        r = _browser_checks(page, tmp_path, width)
        # two roving PSD figures from the directory, the singular values of the model and
        # the sweep figure rendered by the report
        assert r["images"] == 4, r
        assert r["broken"] == [], r
        assert r["scrollWidth"] <= r["innerWidth"], r
        assert r["bodyRight"] <= r["innerWidth"], r
        assert {
            "stored", "versions", "experiments", "vaf", "observability", "modal", "runs",
            "rms", "reduction", "sweep", "not-shown",
        } <= set(r["tables"]), r["tables"]  # fmt: skip


def test_browser_check_sees_broken_images_and_overflow(tmp_path):
    """The harness itself: a page with a broken image and a too-wide block fails it."""
    bad = (
        "<!DOCTYPE html><html><body><img alt='gone' src='missing.png'>"
        "<div style='width:3000px'>wide</div></body></html>"
    )
    r = _browser_checks(bad, tmp_path, 800)
    assert r["broken"] == ["gone"]
    assert r["scrollWidth"] > r["innerWidth"]


def _attr_values(page: str, attr: str) -> list[str]:
    return re.findall(rf'{attr}="([^"]*)"', page)


def test_report_is_self_contained_and_escaped(page):
    srcs = _attr_values(page, "src")
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert all(h.startswith("#") for h in _attr_values(page, "href"))
    assert "<script" not in page.lower()
    assert "&lt;script&gt;alert(&#x27;not escaped&#x27;)&lt;/script&gt;" in page
    assert "white noise &lt;shaker&gt;" in page


def _tables(page: str, cls: str) -> list[str]:
    """Caption (if any) and content of every table of a class."""
    pattern = (
        rf'(?:<p class="caption">([^<]*)</p>)?<div class="scroll"><table class="{cls}">'
        r"(.*?)</table>"
    )
    return [cap + body for cap, body in re.findall(pattern, page, re.S)]


def _table(page: str, cls: str, containing: str = "") -> str:
    found = [t for t in _tables(page, cls) if containing in t]
    assert found, f"no table of class {cls} containing {containing!r}"
    return found[0]


def test_report_tables_hold_the_files_values(page):
    # the VAF table printed in two blocks (9 positions) is one table of 9 columns
    vaf = _table(page, "vaf", "(vaf_table.txt)")
    assert "validation VAF (identify.log)" in _table(page, "vaf", "identify.log")
    head = re.search(r"<thead>(.*?)</thead>", vaf).group(1)
    assert re.findall(r"<th>([^<]*)</th>", head) == ["Sensor output", *map(str, range(2, 11))]
    assert vaf.count("<tr>") == 1 + 5
    assert '<td class="low">10%</td>' in vaf and '<td class="good">99%</td>' in vaf
    sweep = _table(page, "sweep")
    assert sweep.count('<td class="failed">failed</td>') == 2
    assert sweep.count('<td class="ok">ok</td>') == 2
    assert "order must be &lt;= 60 &lt;got 100&gt;" in sweep
    assert "Rendered by this report from sweep/table.h5" in page
    # closed loop: RMS with the gravity offset removed, reduction of the half-amplitude run
    red = _table(page, "reduction")
    cells = re.findall(r"<td>([-+0-9.]+)</td>", red)
    assert len(cells) == 6 and all(abs(float(c) - 6.02) < 1.0 for c in cells), cells
    assert "0, 3, 0" in _table(page, "runs")
    modal = _tables(page, "modal")
    assert any("cvip-sim modes" in t and "payload z" in t for t in modal)
    assert any("identified model" in t for t in modal)
    not_shown = _table(page, "not-shown")
    assert "demo.rrd" in not_shown and "rerun demo.rrd" in not_shown
    assert "plots/bode.pdf" in not_shown


def test_report_header_states_settings_versions_and_what_is_missing(page, out_dir):
    stored = _table(page, "stored")
    from cvip_sim._version import __version__

    row = re.search(r"<th class=\"row\">campaign.h5</th>(.*?)</tr>", stored).group(1)
    assert f"cvip-sim {__version__}" in row  # the campaign's software_version attribute
    row = re.search(r"<th class=\"row\">closed_loop.h5</th>(.*?)</tr>", stored).group(1)
    assert row.count("none stored") == 2
    assert "No file stores the command line" in page
    assert f"cvip-sim demo --out {out_dir}" in page  # campaign + vaf_table.txt + demo.rrd
    assert "<dt>duration</dt><dd><code>1.5</code></dd>" in page  # the campaign spec
    assert "<dt>parameters.identify.order.values</dt><dd><code>[4, 100]</code>" in page
    assert "<dt>order</dt><dd><code>6</code></dd>" in page  # the model's settings
    assert "vaf_table.txt keeps the table only" not in page  # a model is there
    versions = _table(page, "versions")
    for name in ("python", "numpy", "scipy", "h5py", "matplotlib", "mujoco"):
        assert f'<th class="row">{name}</th>' in versions


def test_text_tables_join_blocks_and_keep_the_title():
    from ident.simulate import vaf_table

    vaf = np.arange(2 * 9, dtype=float).reshape(2, 9) + 50
    text = "validation VAF\n" + vaf_table(vaf, ["a", "roving x"], list(range(2, 11)))
    (t,) = parse_text_tables(text + "\n\nother text\n")
    assert t.title == "validation VAF"
    assert t.columns == tuple(map(str, range(2, 11)))
    assert t.rows[1] == ("roving x", tuple(f"{v:.0f}%" for v in vaf[1]))
    # cvip-sim identify prints a fit table of the same rows and columns right after,
    # under a title with "|" in it: a table of its own, not more columns of the first
    fit = "validation fit, 100 (1 - |y - y_est| / |y - mean y|)"
    blocks = vaf_table(vaf, ["a", "roving x"], list(range(2, 11)))
    two = parse_text_tables(f"{text}\n\n{fit}\n{blocks}\n")
    assert [x.title for x in two] == ["validation VAF", fit]
    assert [len(x.columns) for x in two] == [9, 9]


def test_modal_table_parser_reads_cvip_sim_modes():
    text = (
        "table: tightened; roving sensor: none\n"
        "  #     f [Hz]    zeta   f_d [Hz]    err %  dominant motion (kinetic-energy share)\n"
        "  1      15.99  0.0100      15.98   -0.005  payload z    (payload z 91%, ring z 9%)\n"
        "discrete check at dt = 0.0001 s\n"
    )
    assert parse_modal_table(text) == [
        ("1", "15.99", "0.0100", "15.98", "-0.005", "payload z    (payload z 91%, ring z 9%)")
    ]
    assert parse_modal_table("no table here") == []


def test_discrete_modes_recover_frequency_and_damping():
    from scipy.linalg import expm

    f0, zeta, dt = 16.0, 0.02, 1e-3
    w = 2 * np.pi * f0
    a = expm(np.array([[0.0, 1.0], [-(w**2), -2 * zeta * w]]) * dt)
    ((f, z, mag),) = discrete_modes(a, dt)
    assert f == pytest.approx(f0, rel=1e-9) and z == pytest.approx(zeta, rel=1e-9)
    assert mag == pytest.approx(np.exp(-zeta * w * dt))
    with pytest.raises(ValueError, match="dt must be > 0"):
        discrete_modes(a, 0.0)


def test_cli_writes_the_report_and_leaves_it_out_of_the_listing(out_dir, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(out_dir, copy, ignore=shutil.ignore_patterns("*.h5", "*.npz", "*.txt",
                                                                  "*.log"))  # fmt: skip
    assert main(["report", str(copy)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {copy / 'report.html'}"
    again = build_report(copy, exclude=copy / "report.html")
    assert "report.html" not in again
    # figures only: no data file, so nothing is claimed about settings or the command
    assert "The directory has no data file" in again
    assert "cannot be told from them" in again
    with pytest.raises(ValueError, match=r"--out must end in \.html"):
        write_report(copy, tmp_path / "r.txt")


def test_a_report_of_the_current_directory_is_titled_by_its_name(out_dir, monkeypatch):
    monkeypatch.chdir(out_dir)
    page = build_report(".")
    assert f"<title>cvip-sim report: {out_dir.name}</title>" in page


def test_missing_empty_or_corrupt_directories_name_the_argument(out_dir, tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match=r"DIR .*nope: no such directory"):
        scan(tmp_path / "nope")
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError, match=r"DIR .*file is not a directory"):
        scan(tmp_path / "file")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"DIR .*empty holds no cvip-sim output.*no files"):
        scan(empty)
    (empty / "demo.rrd").write_bytes(b"x")
    with pytest.raises(ValueError, match=r"holds no cvip-sim output.*found demo.rrd"):
        scan(empty)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "campaign.h5").write_bytes(b"garbage, not HDF5")
    with pytest.raises(ValueError, match=r"DIR .*bad: campaign.h5 is not a readable HDF5 file"):
        scan(bad)
    (bad / "campaign.h5").unlink()
    (bad / "plots").mkdir()
    (bad / "plots" / "vaf.png").write_bytes(b"\x89PNG but cut short")
    with pytest.raises(ValueError, match=r"plots/vaf.png is not a readable image .*PNG"):
        scan(bad)
    real = next((out_dir / "plots").glob("*.png")).read_bytes()
    (bad / "plots" / "vaf.png").write_bytes(real[: len(real) // 2])
    with pytest.raises(ValueError, match=r"plots/vaf.png is not a readable image .*cut short"):
        scan(bad)
    (bad / "plots" / "vaf.png").unlink()
    (bad / "model.npz").write_bytes(b"PK not a zip")
    with pytest.raises(ValueError, match=r"model.npz is not a readable .npz file"):
        scan(bad)
    assert main(["report", str(empty)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cvip-sim report: error: DIR ") and "holds no cvip-sim output" in err


def test_parquet_sweep_table_is_reported(tmp_path):
    pytest.importorskip("pyarrow", reason="pyarrow (the parquet extra) is not installed")
    pytest.importorskip("cvip_sim.sweep.table_parquet", reason="no Parquet sweep tables here")
    _sweep(tmp_path / "table.parquet")
    page = build_report(tmp_path)
    sweep = _table(page, "sweep")
    assert sweep.count('<td class="failed">failed</td>') == 2
    assert "<dt>parameters.identify.order.values</dt><dd><code>[4, 100]</code>" in page
    assert "Rendered by this report from table.parquet" in page
    stored = _table(page, "stored")
    assert "table.parquet" in stored and "cvip-sim " in stored
