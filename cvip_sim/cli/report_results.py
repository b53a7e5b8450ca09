"""Result sections of ``cvip-sim report``: identification, closed-loop runs and sweeps.

Part of :mod:`cvip_sim.cli.report_sections` (split for length). Values are shown as the
files store them; derived numbers say how they were derived (the modes of an identified
model, the RMS of a closed-loop run), next to what the printed output used instead.
"""

from __future__ import annotations

import html
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cvip_sim.viz.report import (
    Section,
    figure_data_uri,
    html_figure,
    html_pre,
    html_table,
    parse_text_tables,
)

__all__ = [
    "SweepTable",
    "closed_loop_section",
    "discrete_modes",
    "identification_section",
    "is_sweep_figure",
    "read_sweep",
    "sweep_section",
    "vaf_cell",
]


@dataclass(frozen=True)
class SweepTable:
    """A sweep results table with what its file stores about the sweep.

    Attributes
    ----------
    columns : dict of str to ndarray
        :func:`cvip_sim.sweep.read_table`.
    spec : dict
        The sweep spec (the file's ``spec`` attribute, canonical JSON).
    software_version : str
    """

    columns: dict
    spec: dict
    software_version: str


def read_sweep(path: str | os.PathLike[str]) -> SweepTable:
    """Read a finished sweep table (HDF5, or Parquet with pyarrow) and its stored spec.

    Raises
    ------
    ValueError
        If the ``spec`` attribute is not JSON or the table has no ``index``/``status``
        column.
    """
    from cvip_sim.sweep import read_table

    if Path(path).suffix == ".parquet":
        import pyarrow.parquet as pq

        meta = pq.read_schema(path).metadata or {}
        raw = meta.get(b"spec", b"{}").decode()
        version = meta.get(b"software_version", b"").decode()
    else:
        import h5py

        with h5py.File(path, "r") as f:
            raw = f.attrs.get("spec", "{}")
            version = str(f.attrs.get("software_version", ""))
    try:
        spec = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ValueError(f"its spec attribute is not JSON ({exc})") from None
    columns = read_table(path)
    missing = [c for c in ("index", "status") if c not in columns]
    if missing:
        raise ValueError(f"the table lacks the columns {missing}")
    return SweepTable(columns, spec if isinstance(spec, dict) else {}, version)


def vaf_cell(text: str) -> tuple[str, str]:
    """A VAF cell with its colour class: below 50 % ``low``, below 80 % ``mid``."""
    try:
        value = float(text.rstrip("%"))
    except ValueError:
        return text, ""
    if not text.endswith("%"):
        return text, ""
    return text, "low" if value < 50 else "mid" if value < 80 else "good"


def discrete_modes(a: np.ndarray, dt: float) -> list[tuple[float, float, float]]:
    """``(f [Hz], zeta, |z|)`` of every pole pair of ``x+ = A x`` (one row per pair).

    Parameters
    ----------
    a : ndarray, shape (n, n)
    dt : float
        Sample time, s (> 0).

    Notes
    -----
    ``s = ln(z) / dt``, ``f = |s| / (2 pi)``, ``zeta = -Re(s) / |s|`` (the zero-order-hold
    map of the poles, as the modal analysis of ``cvip-sim modes`` uses for its discrete
    check); a real negative pole maps to the Nyquist frequency.
    """
    if not dt > 0:
        raise ValueError(f"dt must be > 0 s for a discrete model, got {dt!r}")
    z = np.linalg.eigvals(np.asarray(a, dtype=float))
    z = z[z.imag >= 0]
    s = np.log(z.astype(complex)) / dt
    wn = np.abs(s)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(wn > 0, -s.real / wn, 1.0)
    rows = sorted(zip(wn / (2 * np.pi), zeta, np.abs(z), strict=True))
    return [(float(f), float(d), float(m)) for f, d, m in rows]


def _fmt(v: object) -> str:
    if isinstance(v, float | np.floating):
        return "nan" if not np.isfinite(v) else f"{float(v):.4g}"
    return str(v)


def _identified(a, inv) -> list[str]:
    from cvip_sim.viz.plots import plot_singular_values

    m = a.data.model
    n = m.system.nstates if hasattr(m.system, "nstates") else np.asarray(m.system.A).shape[0]
    parts = [f"<h3>Model {html.escape(a.rel)}</h3>"]
    parts.append(
        f"<p>Order n = {n}; inputs {html.escape(', '.join(m.system.input_labels))}; reference "
        f"outputs {html.escape(', '.join(m.ref_names))}; roving channels "
        f"{html.escape(', '.join(m.rov_names))}.</p>"
    )
    bad = {int(p) for p in m.unobservable_positions}
    rows = [
        (str(p), f"{100 * h:.2f}", ("flagged", "low") if p in bad else ("ok", "good"))
        for p, h in zip(m.positions, m.unexplained, strict=True)
    ]
    parts.append(
        html_table(
            ["position", "unexplained share [%]", "observability"],
            rows,
            caption="Reference observability per roving position (thesis 2-2-5, Eq. 2-50)",
            table_class="observability",
        )
    )
    if m.observability is not None:
        parts.append(f"<p>{html.escape(m.observability.message())}</p>")
    else:
        parts.append(
            '<p class="note">The file keeps no observability check result beyond '
            "the unexplained shares and flagged positions above.</p>"
        )
    if m.order_scan is not None:
        parts.append("<h4>Order scan</h4>" + html_pre(m.order_scan.table()))
    else:
        parts.append(
            '<p class="note">The file keeps no order scan (the scan is printed by '
            "<code>cvip-sim identify --order auto</code>).</p>"
        )
    dt = float(m.system.dt)
    modes = discrete_modes(np.asarray(m.system.A), dt)
    nyq = 0.5 / dt
    parts.append(
        html_table(
            ["#", "f [Hz]", "zeta", "|z|"],
            [(str(k), f"{f:.2f}", f"{d:.4f}", f"{z:.4f}") for k, (f, d, z) in enumerate(modes, 1)],
            caption=f"Modes of the identified model (poles of A, s = ln z / dt; Nyquist "
            f"{nyq:g} Hz)",
            table_class="modal",
        )
    )
    if "singular_values" not in {Path(f.rel).stem for f in inv.of("figure")}:
        fig = plot_singular_values(np.asarray(m.singular_values), order=n)
        parts.append(
            html_figure(
                figure_data_uri(fig),
                "Singular values of the PO-MOESP data matrix (thesis Fig. 2-2), the order "
                f"marked. Rendered by this report from {a.rel} (the directory has no "
                "singular-value figure).",
            )
        )
    return parts


def identification_section(inv) -> Section | None:
    """VAF tables from printed output, and every identified model's settings, verdict
    and modes."""
    tables = [(a, t) for a in inv.of("text") for t in parse_text_tables(a.data)]
    models = inv.of("model")
    if not tables and not models:
        return None
    parts = []
    for a, t in tables:
        parts.append(
            html_table(
                [t.corner, *t.columns],
                [(name, *map(vaf_cell, cells)) for name, cells in t.rows],
                caption=f"{t.title or 'Table'} ({a.rel}); columns: {t.column_title.lower()}",
                table_class="vaf",
            )
        )
    for a in models:
        parts.extend(_identified(a, inv))
    return Section("identification", "Identification", "".join(parts))


def _rms_db(records: dict) -> tuple[list, list]:
    first = next(iter(records.values()))
    names = [f"{n} [{u}]" for n, u in zip(first.truth_names, first.truth_units, strict=True)]
    rms = {}
    for label, rec in records.items():
        x = np.asarray(rec.poi_acc, dtype=float)
        rms[label] = np.sqrt(np.mean((x - x.mean(axis=0)) ** 2, axis=0))
    rows = [(label, *(f"{v:.3g}" for v in r)) for label, r in rms.items()]
    db = []
    if "open_loop" in rms:
        ref = rms["open_loop"]
        for label, r in rms.items():
            if label != "open_loop":
                with np.errstate(divide="ignore", invalid="ignore"):
                    db.append((label, *(f"{v:+.2f}" for v in 20 * np.log10(ref / r))))
    return [["run", *names], rows], [["run", *names], db]


def closed_loop_section(inv) -> Section | None:
    """Closed-loop runs: controller, disturbance, record, saturation, POI RMS."""
    files = inv.of("runs")
    if not files:
        return None
    parts = []
    for a in files:
        records = a.data
        parts.append(f"<h3>{html.escape(a.rel)}</h3>")
        rows = []
        for label, rec in records.items():
            c = rec.controller
            ctrl = (
                "none (passive)" if c is None else f"{c.name}, {np.asarray(c.a).shape[0]} states"
            )
            d = rec.disturbance
            rows.append(
                (
                    label,
                    (ctrl, "text"),
                    (f"{d.kind}: {d.description}", "text"),
                    _fmt(rec.seed),
                    f"{rec.sample_rate:g}",
                    f"{rec.n_samples / rec.sample_rate:g}",
                    ", ".join(str(int(s)) for s in rec.saturated),
                    (rec.divergence or "none", "failed" if rec.divergence else "ok"),
                )
            )
        parts.append(
            html_table(
                [
                    "run",
                    "controller",
                    "disturbance",
                    "seed",
                    "sample rate [Hz]",
                    "record [s]",
                    "saturated samples per actuator",
                    "divergence",
                ],
                rows,
                caption="Runs",
                table_class="runs",
            )
        )
        (head, rms), (_, db) = _rms_db(records)
        parts.append(
            html_table(
                head,
                rms,
                table_class="rms",
                caption="RMS of the POI acceleration over the whole record, mean removed",
            )
        )
        if db:
            parts.append(
                html_table(
                    head,
                    db,
                    table_class="reduction",
                    caption="Reduction against open_loop, 20 log10(RMS open / RMS run) [dB]; "
                    "positive: quieter than the passive platform",
                )
            )
        parts.append(
            '<p class="note">Plain RMS, unweighted and over the whole record: the '
            "reductions cvip-sim prints (a weighted measure with the start-up dropped) "
            "are not stored in the file and differ from these.</p>"
        )
    return Section("closed-loop", "Closed-loop runs", "".join(parts))


def is_sweep_figure(inv, fig) -> bool:
    """Whether a figure is the figure of one of the directory's sweep tables (same stem
    and folder: ``cvip-sim sweep``'s default name)."""
    p = Path(fig.rel)
    return any(Path(s.rel).with_suffix(p.suffix) == p for s in inv.of("sweep"))


def _sweep_axes(t: SweepTable) -> tuple[dict, str]:
    fig = t.spec.get("figure") or {}
    if fig.get("x") and fig.get("y"):
        return {k: fig[k] for k in ("x", "y", "group") if fig.get(k)}, "the spec's figure"
    params = [p["name"] for p in t.spec.get("parameters", []) if p.get("name") in t.columns]
    metrics = [m for m in t.spec.get("metrics", []) if m in t.columns]
    if not params or not metrics:
        return {}, ""
    axes = {"x": params[0], "y": metrics[0]}
    if len(params) > 1:
        axes["group"] = params[1]
    return axes, "chosen by the report (the spec names no figure): first parameter and metric"


def sweep_section(inv) -> Section | None:
    """The sweep table with its status column, a status count and its figure."""
    from cvip_sim.sweep.figure import plot_sweep

    sweeps = inv.of("sweep")
    if not sweeps:
        return None
    parts = []
    for a in sweeps:
        t = a.data
        cols = t.columns
        order = [
            "index",
            "seed",
            *[p["name"] for p in t.spec.get("parameters", [])],
            *t.spec.get("metrics", []),
            "status",
            "error",
        ]
        order = [c for c in dict.fromkeys(order) if c in cols]
        order += [c for c in cols if c not in order]
        status = np.asarray(cols["status"], dtype=object)
        counts = ", ".join(f"{int(np.sum(status == s))} {s}" for s in dict.fromkeys(status))
        parts.append(
            f"<h3>{html.escape(a.rel)}</h3><p>{len(status)} points: "
            f"{html.escape(counts or 'none')}.</p>"
        )
        rows = []
        for i in range(len(status)):
            row = []
            for c in order:
                v = cols[c][i]
                if c == "status":
                    row.append((str(v), "ok" if v == "ok" else "failed"))
                elif c == "error":
                    row.append((str(v), "text"))
                else:
                    row.append(_fmt(v))
            rows.append(row)
        parts.append(
            html_table(
                order,
                rows,
                caption="Results, one row per point",
                row_names=False,
                table_class="sweep",
            )
        )
        figs = [
            f
            for f in inv.of("figure")
            if is_sweep_figure(inv, f) and Path(f.rel).stem == Path(a.rel).stem
        ]
        axes, why = _sweep_axes(t)
        what = (
            (
                f"{axes['y']} against {axes['x']}"
                + (f", one curve per {axes['group']}" if "group" in axes else "")
            )
            if axes
            else ""
        )
        summary = "median over replicates, band: their range; failed points left out"
        for f in figs:
            parts.append(html_figure(f.data, f"Sweep figure: {what} ({summary}). File: {f.rel}."))
        if not figs and axes and np.any(status == "ok"):
            parts.append(
                html_figure(
                    figure_data_uri(plot_sweep(cols, **axes)),
                    f"Sweep figure: {what} ({summary}); axes {why}. Rendered by this report "
                    f"from {a.rel} (the directory has no figure of it).",
                )
            )
        elif not figs:
            parts.append(
                '<p class="note">No figure: no point succeeded or the spec names '
                "no parameter and metric.</p>"
            )
    return Section("sweep", "Sweep", "".join(parts))
