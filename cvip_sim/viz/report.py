"""Building blocks of the self-contained HTML report (``cvip-sim report DIR``, issue 19).

The page is one file with no external resource: figures are PNG (or SVG) data URIs,
styles are inline, there is no script. Only the standard library writes the HTML
(:func:`html.escape`, string formatting); matplotlib renders the figures a directory
lacks. The readers of the output files and the choice of sections are in
:mod:`cvip_sim.cli.report_sections` (they need the sweep table reader, above this layer).

- :func:`png_data_uri` / :func:`svg_data_uri`: embed an image, refusing bytes that are
  not one (a broken ``<img>`` would otherwise reach the page);
- :func:`figure_data_uri`: a matplotlib figure as a PNG data URI;
- :func:`html_table`, :func:`html_settings`, :func:`html_figure`, :func:`html_pre`:
  escaped fragments;
- :func:`parse_text_tables`: the text tables ``cvip-sim`` prints (the VAF layout of
  thesis Tables 2-1 .. 2-10, :func:`ident.simulate.vaf_table`), as :class:`TextTable`;
- :func:`parse_modal_table`: the table ``cvip-sim modes`` prints;
- :class:`Section` and :func:`render_page`: the page, with a table of contents.
"""

from __future__ import annotations

import base64
import html
import io
import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from matplotlib.figure import Figure

__all__ = [
    "Section",
    "TextTable",
    "figure_data_uri",
    "html_figure",
    "html_pre",
    "html_settings",
    "html_table",
    "parse_modal_table",
    "parse_text_tables",
    "png_data_uri",
    "png_size",
    "render_page",
    "svg_data_uri",
]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: The IEND chunk every complete PNG ends with (empty data, fixed CRC).
_PNG_END = b"IEND\xaeB`\x82"

# Widths in rem/% only and every wide block in a scrolling box: the page body never gets
# wider than the viewport, whatever the table or file name (checked in headless Chromium).
_CSS = """
html { font-family: system-ui, sans-serif; font-size: 15px; color: #222; }
body { max-width: 1100px; margin: 0 auto; padding: 0 1rem 3rem; overflow-wrap: break-word; }
h1 { font-size: 1.6rem; margin-bottom: 0.2rem; }
h2 { font-size: 1.3rem; border-bottom: 1px solid #ccc; margin-top: 2.2rem; }
h3 { font-size: 1.05rem; margin-bottom: 0.3rem; }
code, pre { font-family: ui-monospace, monospace; font-size: 0.85rem; }
pre { background: #f6f6f6; padding: 0.5rem; overflow-x: auto; white-space: pre; }
.scroll { overflow-x: auto; max-width: 100%; }
table { border-collapse: collapse; margin: 0.4rem 0 0.8rem; }
p.caption { font-weight: 600; margin: 0.9rem 0 0.1rem; }
th, td { border: 1px solid #ccc; padding: 0.15rem 0.45rem; text-align: right;
         vertical-align: top; }
th { background: #f0f0f0; }
th.row, td.text { text-align: left; }
td.text { max-width: 40rem; overflow-wrap: anywhere; }
td.low { background: #fbdcdc; }
td.mid { background: #fdf1d2; }
td.good { background: #e2f3e2; }
td.failed { background: #fbdcdc; font-weight: 600; text-align: left; }
td.ok { background: #e2f3e2; text-align: left; }
figure { margin: 1rem 0 1.6rem; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.9rem; color: #444; margin-top: 0.3rem; }
.note { color: #7a4b00; background: #fff7e6; padding: 0.3rem 0.5rem; }
dl.settings { display: grid; grid-template-columns: minmax(8rem, max-content) 1fr;
              gap: 0.1rem 1rem; }
dl.settings dt { font-weight: 600; }
dl.settings dd { margin: 0; }
nav ul { columns: 2; }
"""


@dataclass(frozen=True)
class Section:
    """One section of the page.

    Attributes
    ----------
    anchor : str
        ``id`` of the heading (letters, digits, ``-``), the target of the contents link.
    title : str
        Heading text (escaped on output).
    body : str
        HTML of the section, already escaped.
    """

    anchor: str
    title: str
    body: str

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9-]*", self.anchor):
            raise ValueError(f"anchor must be letters, digits and '-', got {self.anchor!r}")


@dataclass(frozen=True)
class TextTable:
    """A table parsed from command-line text.

    Attributes
    ----------
    title : str
        The line above the table ("" if none), e.g. ``"validation VAF"``.
    corner : str
        Header of the row-name column (``"Sensor output"``).
    column_title : str
        What the columns are (``"Roving sensor position"``).
    columns : tuple of str
    rows : tuple of (str, tuple of str)
        Row name and its cells as printed (``"93%"``).
    """

    title: str
    corner: str
    column_title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, tuple[str, ...]], ...]


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height of a PNG from its IHDR chunk.

    Raises
    ------
    ValueError
        If ``data`` is not a PNG (signature, IHDR) or has a zero dimension.
    """
    if not isinstance(data, bytes | bytearray):
        raise TypeError(f"data must be bytes, got {type(data).__name__}")
    if len(data) < 33 or data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR":
        raise ValueError("data is not a PNG image (no PNG signature and IHDR chunk)")
    width, height = struct.unpack(">II", data[16:24])
    if width == 0 or height == 0:
        raise ValueError(f"PNG has an empty image ({width} x {height} px)")
    return int(width), int(height)


def png_data_uri(data: bytes) -> str:
    """``data:image/png;base64,...`` of PNG bytes.

    Raises
    ------
    ValueError
        If :func:`png_size` refuses the bytes, or the file is cut short (no ``IEND``
        chunk at its end: a browser would draw a broken image).
    """
    png_size(data)
    if not bytes(data[-12:]).endswith(_PNG_END):
        raise ValueError("PNG is cut short (no IEND chunk at its end)")
    return "data:image/png;base64," + base64.b64encode(bytes(data)).decode("ascii")


def svg_data_uri(data: bytes) -> str:
    """``data:image/svg+xml;base64,...`` of SVG bytes.

    Raises
    ------
    ValueError
        If ``data`` has no ``<svg`` element in its first 4 kB.
    """
    if b"<svg" not in bytes(data[:4096]):
        raise ValueError("data is not an SVG image (no <svg element)")
    return "data:image/svg+xml;base64," + base64.b64encode(bytes(data)).decode("ascii")


def figure_data_uri(fig: Figure, *, dpi: float = 110) -> str:
    """Render a matplotlib figure to a PNG data URI (no file, no pyplot state)."""
    if not isinstance(fig, Figure):
        raise TypeError(f"fig must be a matplotlib Figure, got {type(fig).__name__}")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return png_data_uri(buf.getvalue())


def _cell(value: object) -> tuple[str, str]:
    """``(text, css class)`` of a table cell given as text or ``(text, class)``."""
    if isinstance(value, tuple):
        text, cls = value
        return str(text), str(cls)
    return str(value), ""


def html_table(
    header: Sequence[str],
    rows: Sequence[Sequence[object]],
    *,
    caption: str = "",
    row_names: bool = True,
    table_class: str = "",
) -> str:
    """An escaped ``<table>`` in a horizontally scrolling box.

    Parameters
    ----------
    header : sequence of str
        Column headings.
    rows : sequence of sequences
        Cells: text, or ``(text, css_class)`` (``text``, ``low``, ``ok``, ...).
    caption : str
    row_names : bool
        The first cell of each row is a row heading (``<th>``).
    table_class : str
        ``class`` of the table element (what the page's checks look for).

    Raises
    ------
    ValueError
        If a row's length differs from the header's.
    """
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = []
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise ValueError(f"rows[{i}] has {len(row)} cells, the header {len(header)}")
        cells = []
        for k, value in enumerate(row):
            text, cls = _cell(value)
            tag = "th" if row_names and k == 0 else "td"
            cls = "row" if tag == "th" else cls
            attr = f' class="{html.escape(cls)}"' if cls else ""
            cells.append(f"<{tag}{attr}>{html.escape(text)}</{tag}>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    # The caption is a paragraph above the table, not a <caption>: that one is as narrow
    # as the table and folds a long caption over a two-column table into a tall strip.
    cap = f'<p class="caption">{html.escape(caption)}</p>' if caption else ""
    cls = f' class="{html.escape(table_class)}"' if table_class else ""
    return (
        f'{cap}<div class="scroll"><table{cls}><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table></div>"
    )


def html_settings(settings: Mapping[str, object]) -> str:
    """A definition list of settings (keys and values escaped; values as text)."""
    items = "".join(
        f"<dt>{html.escape(str(k))}</dt><dd><code>{html.escape(str(v))}</code></dd>"
        for k, v in settings.items()
    )
    return f'<dl class="settings">{items}</dl>'


def html_figure(uri: str, caption: str, *, alt: str = "") -> str:
    """A ``<figure>`` with an embedded image and its caption.

    Raises
    ------
    ValueError
        If ``uri`` is not a ``data:image/`` URI (the page must stay self-contained).
    """
    if not uri.startswith("data:image/"):
        raise ValueError("uri must be a data:image/ URI: the report embeds every figure")
    return (
        f'<figure><img src="{uri}" alt="{html.escape(alt or caption)}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def html_pre(text: str) -> str:
    """Preformatted, escaped text (scrolls sideways rather than widening the page)."""
    return f"<pre>{html.escape(text)}</pre>"


def _split_blocks(lines: list[str]) -> list[tuple[int, int]]:
    """``(start, stop)`` of every table block: header with ``|``, columns with ``|``, a
    rule of dashes, then rows with ``|``."""
    blocks, i = [], 0
    while i + 2 < len(lines):
        a, b, rule = lines[i], lines[i + 1], lines[i + 2].strip()
        if " | " in a and "|" in b and rule and set(rule) == {"-"}:
            j = i + 3
            while j < len(lines) and "|" in lines[j] and lines[j].strip():
                j += 1
            blocks.append((i, j))
            i = j
        else:
            i += 1
    return blocks


def parse_text_tables(text: str) -> list[TextTable]:
    """The ``Sensor output | Roving sensor position`` tables in command-line output.

    Blocks of one table that the printer split over several lines of columns (more than
    seven positions, as thesis Table 2-2) are joined back into one table.

    Parameters
    ----------
    text : str
        E.g. ``vaf_table.txt`` of the demo or the saved output of ``cvip-sim identify``.

    Returns
    -------
    list of TextTable
        In the order of the text; empty if there is none.
    """
    lines = text.splitlines()
    tables: list[TextTable] = []
    last_stop = 0
    for start, stop in _split_blocks(lines):
        corner, column_title = (s.strip() for s in lines[start].split("|", 1))
        columns = tuple(lines[start + 1].split("|", 1)[1].split())
        rows = []
        for line in lines[start + 3 : stop]:
            name, cells = line.split("|", 1)
            rows.append((name.strip(), tuple(cells.split())))
        title = ""
        k = start - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        if k >= last_stop:  # a line between the previous table and this one
            title = lines[k].strip()
        prev = tables[-1] if tables else None
        joined = (  # the printer separates the blocks of one table by one blank line
            prev is not None
            and start == last_stop + 1
            and not title
            and (prev.corner, prev.column_title) == (corner, column_title)
            and [r[0] for r in prev.rows] == [r[0] for r in rows]
        )
        if joined:
            merged = tuple(
                (name, old + new) for (name, old), (_, new) in zip(prev.rows, rows, strict=True)
            )
            tables[-1] = TextTable(
                prev.title, corner, column_title, prev.columns + columns, merged
            )
        else:
            tables.append(TextTable(title, corner, column_title, columns, tuple(rows)))
        last_stop = stop
    return tables


_MODE_ROW = re.compile(
    r"^\s*(\d+)\s+([-+\d.eE]+)\s+([-+\d.eE]+)\s+([-+\d.eE]+)\s+([-+\d.eE]+)\s+(.*\S)\s*$"
)


def parse_modal_table(text: str) -> list[tuple[str, ...]]:
    """Rows of the modal table ``cvip-sim modes`` prints (:meth:`cvip_sim.sim.modes`).

    Returns
    -------
    list of tuple of str
        ``(#, f [Hz], zeta, f_d [Hz], err %, dominant motion)`` per mode; empty if the
        text has no ``f [Hz] ... zeta`` header.
    """
    lines = text.splitlines()
    head = next(
        (i for i, ln in enumerate(lines) if "f [Hz]" in ln and "zeta" in ln and "#" in ln),
        None,
    )
    if head is None:
        return []
    rows = []
    for line in lines[head + 1 :]:
        m = _MODE_ROW.match(line)
        if m is None:
            break
        rows.append(m.groups())
    return rows


def render_page(title: str, header: str, sections: Sequence[Section]) -> str:
    """The whole page: title, header HTML, contents and sections.

    Parameters
    ----------
    title : str
        Page and ``<h1>`` title (escaped).
    header : str
        HTML under the title (the command, settings and versions), already escaped.
    sections : sequence of Section

    Raises
    ------
    ValueError
        If two sections share an anchor.
    """
    anchors = [s.anchor for s in sections]
    if len(set(anchors)) != len(anchors):
        raise ValueError(f"section anchors must be distinct, got {anchors}")
    toc = "".join(f'<li><a href="#{s.anchor}">{html.escape(s.title)}</a></li>' for s in sections)
    body = "".join(
        f'<section id="{s.anchor}"><h2>{html.escape(s.title)}</h2>{s.body}</section>'
        for s in sections
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>"
        f"<body><header><h1>{html.escape(title)}</h1>{header}</header>"
        f"<nav><h2>Contents</h2><ul>{toc}</ul></nav>{body}</body></html>\n"
    )
