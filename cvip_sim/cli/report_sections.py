"""The sections of ``cvip-sim report`` (:mod:`cvip_sim.cli.report`): one per artefact kind.

Every builder takes the :class:`~cvip_sim.cli.report.Inventory` and returns a
:class:`~cvip_sim.viz.report.Section`, or None when the directory has nothing of its
kind. What a file does not store is said on the page, never filled in: the command line
(inferred from the files), the demo's identification settings (``vaf_table.txt`` keeps
the table only), a version in the closed-loop runs or model files.

The identification, sweep and closed-loop parts are in :mod:`cvip_sim.cli.report_results`.
"""

from __future__ import annotations

import html
import json
import re
import sys
from pathlib import Path

from cvip_sim.cli.report_results import (
    closed_loop_section,
    identification_section,
    is_sweep_figure,
    read_sweep,
    sweep_section,
)
from cvip_sim.viz.report import (
    Section,
    figure_data_uri,
    html_figure,
    html_pre,
    html_settings,
    html_table,
    parse_modal_table,
    parse_text_tables,
)

__all__ = [
    "campaign_section",
    "caption",
    "closed_loop_section",
    "figures_section",
    "files_section",
    "flatten",
    "header",
    "identification_section",
    "inferred_commands",
    "read_sweep",
    "sweep_section",
    "text_section",
]

#: Packages whose versions the header lists (those of the environment building the page).
PACKAGES = ("numpy", "scipy", "h5py", "matplotlib", "mujoco", "control", "rerun-sdk")

#: Captions of the figures cvip-sim writes, by file stem (regular expression).
CAPTIONS: tuple[tuple[str, str], ...] = (
    (r"psd_(?P<x>.+)_reference", "Reference-pool PSDs, phase {x}: mean over the phase's "
     "experiments (the reference sensors do not move), one panel per channel."),
    (r"psd_(?P<x>.+)_roving", "Roving-triad PSDs, phase {x}: one panel per roving channel, "
     "one curve per roving position."),
    (r"singular_values", "Singular values of the PO-MOESP data matrix (thesis Fig. 2-2), "
     "the model order marked."),
    (r"vaf", "Validation VAF per output and roving position; hatched cells are those the "
     "reference-observability check (thesis 2-2-5) flags, with its reason under the map."),
    (r"bode", "Bode magnitude and phase of the identified model against the true model."),
    (r"transmissibility_(?P<x>.+)_model", "Transmissibility of the linearised loop, open "
     "against closed loop with the {x} controller, over the whole band."),
    (r"transmissibility_(?P<x>.+)", "Transmissibility estimated from the simulated runs "
     "(H1), open against closed loop with the {x} controller; masked where the coherence "
     "is below 0.8, coherence panel below."),
    (r"stabili[sz]ation.*", "Stabilisation diagram of the order scan."),
    (r"residual.*", "Residual tests of the identified model (whiteness and "
     "cross-correlation with the inputs)."),
)  # fmt: skip


def caption(rel: str) -> str:
    """Caption of a figure file: what cvip-sim draws under that name, and the file."""
    stem = Path(rel).stem
    for pattern, text in CAPTIONS:
        m = re.fullmatch(pattern, stem)
        if m:
            return f"{text.format(**m.groupdict())} File: {rel}."
    return f"File: {rel} (a figure of no name cvip-sim uses)."


def _pipeline_rank(rel: str) -> int:
    """Place of a figure in the pipeline's order (that of :data:`CAPTIONS`), unknown last."""
    stem = Path(rel).stem
    ranks = [k for k, (pattern, _) in enumerate(CAPTIONS) if re.fullmatch(pattern, stem)]
    return ranks[0] if ranks else len(CAPTIONS)


def flatten(value: object, prefix: str = "") -> dict[str, object]:
    """Nested mappings as dotted keys (``excitation.rms_piezo``), leaves as JSON text
    (strings as they are); a sweep's ``parameters`` list keyed by parameter name."""
    if isinstance(value, dict):
        out: dict[str, object] = {}
        for k in sorted(value):
            out.update(flatten(value[k], f"{prefix}{k}."))
        return out
    if prefix.rstrip(".") == "parameters" and isinstance(value, list):
        # sweep parameters: one entry per parameter name, not a list of mappings
        out = {}
        for p in value:
            rest = {k: v for k, v in p.items() if k != "name"} if isinstance(p, dict) else p
            name = p.get("name", "?") if isinstance(p, dict) else "?"
            out.update(flatten(rest, f"{prefix}{name}."))
        return out
    return {prefix.rstrip("."): value if isinstance(value, str) else json.dumps(value)}


def _names(inv) -> set[str]:
    return {Path(a.rel).name for a in inv.artefacts}


def inferred_commands(inv) -> list[tuple[str, str]]:
    """``(command, evidence)`` of the cvip-sim commands the files are the output of."""
    names = _names(inv)
    kinds = {a.kind for a in inv.artefacts}
    demo_marks = sorted(names & {"vaf_table.txt", "demo.rrd", "closed_loop.h5"})
    if "campaign" in kinds and demo_marks:
        return [(f"cvip-sim demo --out {inv.directory}", ", ".join(demo_marks))]
    out = []
    for a in inv.of("sweep"):
        out.append((f"cvip-sim sweep SPEC --out {a.rel}", f"{a.rel} is a sweep results table"))
    for a in inv.of("campaign"):
        plots = (
            " --plots DIR"
            if any(Path(f.rel).stem.startswith("psd_") for f in inv.of("figure"))
            else ""
        )
        out.append((f"cvip-sim roving --out {a.rel}{plots}", f"{a.rel} is a campaign"))
    for a in inv.of("model"):
        out.append((f"cvip-sim identify CAMPAIGN --out {a.rel}", f"{a.rel} is a roving model"))
    for a in inv.of("runs"):
        out.append((f"cvip-sim closed-loop --out {a.rel}", f"{a.rel} holds closed-loop runs"))
    return out


def _stored(a) -> tuple[str, str, str]:
    """``(software version, created, settings stored)`` of one data file, as text."""
    none = "none stored"
    if a.kind == "campaign":
        m = a.data.meta
        return (
            m.software_version or none,
            m.created or none,
            "campaign spec, seed, platform parameters, preprocessing history",
        )
    if a.kind == "sweep":
        return a.data.software_version or none, none, "sweep spec (canonical JSON, below)"
    if a.kind == "model":
        return none, none, "identification settings and preprocessing steps"
    if a.kind == "runs":
        return none, none, "per run: seed, disturbance, saturation limits; not the command's"
    if a.kind == "controller":
        return none, none, "controller matrices and name only"
    return none, none, "none: the printed table only"


def header(inv, *, built: str) -> str:
    """The page header: directory, inferred command, settings and versions."""
    from cvip_sim._version import __version__

    parts = [
        f"<p>Directory <code>{html.escape(str(inv.directory.resolve()))}</code>; page built "
        f"{html.escape(built)} by cvip-sim {html.escape(__version__)} "
        "(<code>cvip-sim report</code>).</p>",
        "<h3>Command</h3>",
    ]
    cmds = inferred_commands(inv)
    if cmds:
        items = "".join(
            f"<li><code>{html.escape(c)}</code> (from {html.escape(e)})</li>" for c, e in cmds
        )
        parts.append(
            '<p class="note">No file stores the command line: the files match the output '
            f"of</p><ul>{items}</ul>"
        )
    else:
        parts.append(
            '<p class="note">No data file: the command that wrote these figures '
            "and tables cannot be told from them.</p>"
        )
    data = [
        a for a in inv.artefacts if a.kind in ("campaign", "sweep", "model", "runs", "controller")
    ]
    texts = [a for a in inv.of("text") if parse_text_tables(a.data)]
    parts.append("<h3>Settings and versions the files store</h3>")
    if data or texts:
        rows = [(a.rel, *((v, "text") for v in _stored(a))) for a in [*data, *texts]]
        parts.append(
            html_table(
                ["file", "software version", "created", "settings"], rows, table_class="stored"
            )
        )
    if not data:
        parts.append(
            '<p class="note">The directory has no data file: no settings or '
            "versions are stored (figures and printed tables keep none).</p>"
        )
    for a in inv.of("campaign"):
        parts.append(f"<h3>Campaign spec ({html.escape(a.rel)})</h3>")
        parts.append(html_settings(flatten(json.loads(a.data.meta.spec))))
    for a in inv.of("sweep"):
        parts.append(f"<h3>Sweep spec ({html.escape(a.rel)})</h3>")
        parts.append(html_settings(flatten(a.data.spec)))
    for a in inv.of("model"):
        parts.append(f"<h3>Identification settings ({html.escape(a.rel)})</h3>")
        parts.append(html_settings(_model_settings(a.data)))
    if (
        inv.of("text")
        and not inv.of("model")
        and any(Path(a.rel).name == "vaf_table.txt" for a in inv.of("text"))
    ):
        parts.append(
            '<p class="note">vaf_table.txt keeps the table only: the order, block '
            "rows and train/validation split of its identification are not stored "
            "in any file.</p>"
        )
    parts.append("<h3>Versions of the environment that built this page</h3>")
    parts.append(
        "<p>Not necessarily those of the run: the run's version is in the table "
        "above where a file stores it.</p>"
    )
    parts.append(html_table(["package", "version"], _versions(), table_class="versions"))
    return "".join(parts)


def _model_settings(mf) -> dict[str, object]:
    s = mf.model.settings
    out: dict[str, object] = {
        "order": s.order,
        "s (block rows)": s.s,
        "merge": s.merge,
        "(B, D)": s.bd,
        "base experiment": s.base,
        "stabilize": s.stabilize,
        "observability tolerance": s.observability_tol,
        "output weights": "none" if s.weights is None else f"{len(s.weights)} scale factors",
        "compression": mf.model.compression,
        "positions": ", ".join(map(str, mf.model.positions)),
    }
    for k, step in enumerate(mf.preprocessing, 1):
        params = ", ".join(f"{n}={v}" for n, v in step.parameters)
        out[f"preprocessing {k}"] = f"{step.name} ({params})"
    if not mf.preprocessing:
        out["preprocessing"] = "none recorded"
    return out


def _versions() -> list[tuple[str, str]]:
    from importlib import metadata

    from cvip_sim._version import __version__

    rows = [("python", sys.version.split()[0]), ("cvip-sim", __version__)]
    for name in PACKAGES:
        try:
            rows.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            rows.append((name, "not installed"))
    return rows


def _figures_by_stem(inv) -> set[str]:
    return {Path(a.rel).stem for a in inv.of("figure")}


def campaign_section(inv) -> Section | None:
    """Campaign metadata, its experiments and (if the directory lacks them) its PSDs."""
    camps = inv.of("campaign")
    if not camps:
        return None
    parts = []
    for a in camps:
        c = a.data
        m = c.meta
        parts.append(f"<h3>{html.escape(a.rel)}</h3>")
        parts.append(
            html_settings(
                {
                    "sample rate [Hz]": m.sample_rate,
                    "positions": ", ".join(map(str, m.positions)),
                    "phases": ", ".join(m.phases),
                    "seed": m.seed,
                    "ground truth": m.has_truth,
                    "preprocessing history": m.history
                    if m.history not in ("", "[]")
                    else "raw data",
                }
            )
        )
        rows = [
            (
                r.phase,
                str(r.position),
                str(r.n_samples),
                f"{r.n_samples / m.sample_rate:g}",
                f"{r.start_time:g}",
            )
            for r in c.records
        ]
        parts.append(
            html_table(
                [
                    "phase",
                    "position",
                    "samples",
                    "length [s]",
                    "first sample at [s] (simulated time)",
                ],
                rows,
                caption=f"Experiments ({len(rows)})",
                table_class="experiments",
            )
        )
        params = json.dumps(json.loads(m.parameters), indent=1, sort_keys=True)
        parts.append(
            f"<details><summary>Platform parameters stored in {html.escape(a.rel)}"
            f"</summary>{html_pre(params)}</details>"
        )
        if not any(s.startswith("psd_") for s in _figures_by_stem(inv)):
            parts.extend(_rendered_psds(a))
    return Section("campaign", "Campaign", "".join(parts))


def _rendered_psds(a) -> list[str]:
    from cvip_sim.viz.campaign import psd_figures, psd_of_experiment

    c = a.data
    psds = {}
    for r in c.records:
        (e,) = c.experiments(r.phase, [r.position])
        psds[(r.position, r.phase)] = psd_of_experiment(e)
    out = []
    for stem, fig in psd_figures(psds).items():
        cap = caption(f"{stem}.png").split(" File:")[0]
        out.append(
            html_figure(
                figure_data_uri(fig),
                f"{cap} Rendered by this report from {a.rel} (the directory has no PSD figure).",
            )
        )
    return out


def figures_section(inv) -> Section | None:
    """Every PNG/SVG of the directory not shown with its sweep, grouped by folder."""
    figs = [a for a in inv.of("figure") if not is_sweep_figure(inv, a)]
    figs.sort(key=lambda a: (str(Path(a.rel).parent), _pipeline_rank(a.rel), a.rel))
    if not figs:
        return None
    parts, folder = [], None
    for a in figs:
        parent = str(Path(a.rel).parent)
        if parent != folder:
            folder = parent
            parts.append(
                f"<h3>{html.escape('(top level)' if parent == '.' else parent + '/')}</h3>"
            )
        parts.append(html_figure(a.data, caption(a.rel), alt=Path(a.rel).stem))
    return Section("figures", f"Figures ({len(figs)})", "".join(parts))


def text_section(inv) -> Section | None:
    """Text output: modal tables as tables, every file's text (tables of VAF are shown
    under identification)."""
    texts = inv.of("text")
    if not texts:
        return None
    parts = []
    for a in texts:
        parts.append(f"<h3>{html.escape(a.rel)}</h3>")
        modes = parse_modal_table(a.data)
        if modes:
            parts.append(
                html_table(
                    ["#", "f [Hz]", "zeta", "f_d [Hz]", "err %", "dominant motion"],
                    [(*r[:5], (r[5], "text")) for r in modes],
                    caption="Modal table (cvip-sim modes)",
                    table_class="modal",
                )
            )
        shown = bool(modes) or bool(parse_text_tables(a.data))
        if shown:
            parts.append(f"<details><summary>full text</summary>{html_pre(a.data)}</details>")
        else:
            parts.append(html_pre(a.data))
    return Section("text", "Text output", "".join(parts))


def files_section(inv) -> Section:
    """Files found and not shown, with the reason."""
    other = inv.of("other")
    if not other:
        body = "<p>Every file of the directory is shown above.</p>"
    else:
        body = html_table(
            ["file", "size [bytes]", "why not shown"],
            [(a.rel, str(a.size), (a.note, "text")) for a in other],
            table_class="not-shown",
        )
    return Section("files", f"Files not shown ({len(other)})", body)
