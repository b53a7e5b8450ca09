"""``cvip-sim report DIR``: one self-contained HTML page of a run's output (issue 19).

Reads what ``cvip-sim demo``, ``roving``, ``identify``, ``sweep`` or ``closed-loop`` wrote
into DIR (at any depth) and writes one HTML file, by default ``DIR/report.html``, with

- a header: the command the files match (no file stores the command line, so it is
  inferred and said so), the settings and software versions each file stores (a file
  that stores none is named as such), the versions of the environment building the page;
- one section per kind of artefact: the campaign, the identification (VAF tables from
  text output, the model's settings, observability verdict and modal table), the
  closed-loop runs, the sweep table with its status column, figures with captions,
  other text output;
- the files found and not shown, with the reason.

Figures are embedded as base64 PNG data URIs; a figure the directory lacks and its data
allow is rendered with matplotlib (PSDs of a campaign, singular values of a model, the
sweep figure from its table) and captioned as rendered by the report. There is no script
and no external resource: the page opens offline and can be mailed.

Examples
--------
::

    cvip-sim report cvip-demo                 # -> cvip-demo/report.html
    cvip-sim report sweep-out --out sweep.html
"""

from __future__ import annotations

import argparse
import datetime
import os
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Artefact", "Inventory", "build_report", "register", "run", "scan", "write_report"]

#: Text files read (larger ones are listed, not shown).
TEXT_SUFFIXES = (".txt", ".log", ".toml", ".json", ".md", ".csv")
MAX_TEXT_BYTES = 200_000
#: Kinds that are shown on the page; every other artefact is in "files not shown".
SHOWN = ("campaign", "runs", "sweep", "model", "controller", "figure", "text")


@dataclass(frozen=True)
class Artefact:
    """One file of the directory and what it is.

    Attributes
    ----------
    rel : str
        Path relative to the directory (``/``-separated).
    path : Path
    kind : str
        ``campaign``, ``runs`` (closed-loop runs), ``sweep`` (results table), ``model``
        (roving model), ``controller``, ``figure``, ``text``, or ``other`` (not shown).
    data : object
        What the reader loaded (a Campaign, a table, the bytes of a figure, ...).
    note : str
        For ``other``: why the file is not shown.
    """

    rel: str
    path: Path
    kind: str
    data: object = None
    note: str = ""
    size: int = 0


@dataclass(frozen=True)
class Inventory:
    """Every file under a directory, classified (:func:`scan`)."""

    directory: Path
    artefacts: tuple[Artefact, ...] = field(default_factory=tuple)

    def of(self, kind: str) -> list[Artefact]:
        """The artefacts of one kind, in path order."""
        return [a for a in self.artefacts if a.kind == kind]


def _bad(directory: Path, rel: str, what: str, exc: BaseException) -> ValueError:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return ValueError(f"DIR {directory}: {rel} is not a readable {what} ({text})")


def _read_h5(directory: Path, rel: str, path: Path) -> Artefact:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format")
            is_sweep = "table" in f and "n_rows" in f.attrs
    except (OSError, ValueError) as exc:
        raise _bad(directory, rel, "HDF5 file", exc) from None
    size = path.stat().st_size
    if fmt == "cvip-roving-campaign":
        from ident.data import load_campaign

        try:
            return Artefact(rel, path, "campaign", load_campaign(path), size=size)
        except (OSError, ValueError, KeyError) as exc:
            raise _bad(directory, rel, "campaign file", exc) from None
    if fmt == "cvip-closed-loop-runs":
        from cvip_sim.control.runs_file import load_runs

        try:
            return Artefact(rel, path, "runs", load_runs(path), size=size)
        except (OSError, ValueError, KeyError) as exc:
            raise _bad(directory, rel, "closed-loop runs file", exc) from None
    if is_sweep:
        return _read_sweep(directory, rel, path)
    return Artefact(rel, path, "other", note="HDF5 file of no cvip-sim format", size=size)


def _read_sweep(directory: Path, rel: str, path: Path) -> Artefact:
    from cvip_sim.cli.report_results import read_sweep

    try:
        table = read_sweep(path)
    except (OSError, ValueError, KeyError) as exc:
        raise _bad(directory, rel, "sweep table", exc) from None
    return Artefact(rel, path, "sweep", table, size=path.stat().st_size)


def _read_parquet(directory: Path, rel: str, path: Path) -> Artefact:
    import importlib.util

    if importlib.util.find_spec("pyarrow") is None:
        return Artefact(
            rel, path, "other", size=path.stat().st_size,
            note="Parquet sweep table: reading it needs pyarrow (pip install 'cvip-sim[parquet]')",
        )  # fmt: skip
    return _read_sweep(directory, rel, path)


def _read_npz(directory: Path, rel: str, path: Path) -> Artefact:
    import zipfile

    import numpy as np

    size = path.stat().st_size
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            meta = str(z["meta"]) if "meta" in keys else ""
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise _bad(directory, rel, ".npz file", exc) from None
    if '"cvip-sim roving model"' in meta:
        from ident.roving_file import load_roving_file

        try:
            return Artefact(rel, path, "model", load_roving_file(path), size=size)
        except (OSError, ValueError, KeyError) as exc:
            raise _bad(directory, rel, "roving model file", exc) from None
    if {"A", "B", "C", "D", "dt", "inputs", "outputs"} <= keys:
        from cvip_sim.control.runs_file import load_controller

        try:
            return Artefact(rel, path, "controller", load_controller(path), size=size)
        except (OSError, ValueError, KeyError) as exc:
            raise _bad(directory, rel, "controller file", exc) from None
    return Artefact(
        rel, path, "other", note=f".npz file of no cvip-sim format ({len(keys)} arrays)", size=size
    )


def _read_image(directory: Path, rel: str, path: Path) -> Artefact:
    from cvip_sim.viz.report import png_data_uri, svg_data_uri

    data = path.read_bytes()
    try:
        uri = png_data_uri(data) if path.suffix.lower() == ".png" else svg_data_uri(data)
    except ValueError as exc:
        raise _bad(directory, rel, "image", exc) from None
    return Artefact(rel, path, "figure", uri, size=len(data))


def _classify(directory: Path, rel: str, path: Path) -> Artefact:
    suffix = path.suffix.lower()
    size = path.stat().st_size
    if any(part.startswith(".") for part in Path(rel).parts):
        return Artefact(rel, path, "other", note="hidden file, not read", size=size)
    if any(part.endswith(".partial") for part in Path(rel).parts):
        return Artefact(
            rel,
            path,
            "other",
            size=size,
            note="unfinished run (the same command resumes it); only finished files are shown",
        )
    if suffix in (".h5", ".hdf5"):
        return _read_h5(directory, rel, path)
    if suffix == ".npz":
        return _read_npz(directory, rel, path)
    if suffix == ".parquet":
        return _read_parquet(directory, rel, path)
    if suffix in (".png", ".svg"):
        return _read_image(directory, rel, path)
    if suffix == ".rrd":
        return Artefact(
            rel,
            path,
            "other",
            size=size,
            note=f"rerun recording: open it with `rerun {rel}` (a web page cannot embed it)",
        )
    if suffix == ".pdf":
        return Artefact(
            rel, path, "other", note="PDF figure (only PNG and SVG are embedded)", size=size
        )
    if suffix in (".html", ".htm"):
        return Artefact(
            rel, path, "other", note="HTML page (an earlier report?), not embedded", size=size
        )
    if suffix in TEXT_SUFFIXES:
        if size > MAX_TEXT_BYTES:
            return Artefact(
                rel, path, "other", note=f"text file over {MAX_TEXT_BYTES} bytes", size=size
            )
        try:
            return Artefact(rel, path, "text", path.read_text(encoding="utf-8"), size=size)
        except UnicodeDecodeError as exc:
            raise _bad(directory, rel, "UTF-8 text file", exc) from None
    return Artefact(rel, path, "other", note="not a kind of file cvip-sim writes", size=size)


def scan(directory: str | os.PathLike[str], *, exclude: Path | None = None) -> Inventory:
    """Read and classify every file under ``directory``.

    Parameters
    ----------
    directory : path-like
        An output directory of ``cvip-sim demo``, ``roving``, ``identify`` or ``sweep``.
    exclude : Path, optional
        A file to leave out (the report being written).

    Returns
    -------
    Inventory

    Raises
    ------
    FileNotFoundError
        If ``directory`` does not exist.
    NotADirectoryError
        If it is not a directory.
    ValueError
        If a file of a kind cvip-sim writes cannot be read (the message names it), or if
        the directory holds nothing the report can show.
    """
    d = Path(directory)
    if not d.exists():
        raise FileNotFoundError(f"DIR {d}: no such directory")
    if not d.is_dir():
        raise NotADirectoryError(
            f"DIR {d} is not a directory (expected an output directory of cvip-sim demo, "
            "roving, identify or sweep)"
        )
    skip = None if exclude is None else exclude.resolve()
    found = []
    for path in sorted(p for p in d.rglob("*") if p.is_file()):
        if skip is not None and path.resolve() == skip:
            continue
        found.append(_classify(d, path.relative_to(d).as_posix(), path))
    inventory = Inventory(d, tuple(found))
    if not any(a.kind in SHOWN for a in found):
        listed = ", ".join(a.rel for a in found[:10]) or "no files"
        more = f" and {len(found) - 10} more" if len(found) > 10 else ""
        raise ValueError(
            f"DIR {d} holds no cvip-sim output to report: expected a campaign (.h5), a "
            "sweep table (.h5, .parquet), a closed-loop runs file (.h5), a model (.npz), "
            f"figures (.png, .svg) or printed output (.txt, .log); found {listed}{more}"
        )
    return inventory


def build_report(directory: str | os.PathLike[str], *, exclude: Path | None = None) -> str:
    """The HTML page of ``directory`` (see the module docstring for its contents).

    Raises
    ------
    FileNotFoundError, NotADirectoryError, ValueError
        As :func:`scan`.
    """
    from cvip_sim.cli import report_sections as rs
    from cvip_sim.viz.report import render_page

    inventory = scan(directory, exclude=exclude)
    now = datetime.datetime.now(datetime.UTC).replace(microsecond=0).isoformat()
    sections = [
        s
        for s in (
            rs.campaign_section(inventory),
            rs.identification_section(inventory),
            rs.closed_loop_section(inventory),
            rs.sweep_section(inventory),
            rs.figures_section(inventory),
            rs.text_section(inventory),
            rs.files_section(inventory),
        )
        if s is not None
    ]
    where = inventory.directory.resolve()  # `cvip-sim report .` is named after the folder
    title = f"cvip-sim report: {where.name or where}"
    return render_page(title, rs.header(inventory, built=now), sections)


def write_report(
    directory: str | os.PathLike[str], out: str | os.PathLike[str] | None = None
) -> Path:
    """Write :func:`build_report` to ``out`` (default ``DIR/report.html``) atomically.

    Raises
    ------
    ValueError
        If ``out`` does not end in ``.html``; as :func:`scan` for ``directory``.
    """
    import uuid

    target = Path(directory) / "report.html" if out is None else Path(out)
    if target.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"--out must end in .html, got {str(target)!r}")
    page = build_report(directory, exclude=target)
    # open(..., "x") rather than mkstemp: the page gets the umask's mode (it is meant to
    # be shared), and a failed write leaves the old report in place.
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(tmp, "x", encoding="utf-8") as f:
            f.write(page)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``report`` subcommand."""
    p = subparsers.add_parser(
        "report",
        help="one self-contained HTML page of a demo, campaign, identification or sweep",
        description=(
            "Read the output directory of cvip-sim demo, roving, identify, sweep or "
            "closed-loop and write one HTML file with the figures embedded, the tables "
            "(VAF, sweep results with status, closed-loop runs, modes), the settings and "
            "versions the files store, and the files not shown."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="output directory to report on")
    p.add_argument(
        "--out", metavar="FILE", default=None, help="HTML file to write (default DIR/report.html)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the report and print where it went."""
    path = write_report(args.dir, args.out)
    print(f"wrote {path}")
    return 0
