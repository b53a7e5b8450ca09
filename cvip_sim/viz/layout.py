"""Entity paths, timelines and the viewer blueprint of a cvip-sim recording.

Every path the recorder writes is built here, so the blueprint and the recorder cannot
drift apart and tests can name the paths they read back.

Layout
------
``world``                          3D root (z up)
``world/bodies/<body>``            body pose over time (magnified), ``Transform3D``
``world/bodies/<body>/geoms/<kind>``  the body's boxes, ellipsoids, cylinders, capsules,
                                   planes (static, body frame); meshes one entity each
``world/bodies/<body>/sites/<site>``  sensor sites, ``Points3D``; colour and size on the
                                   time line mark the active roving sensor
``series/<group>[/<label>]``       time series (``Scalars`` + ``SeriesLines`` names)
``analysis/psd/<source>``          PSDs in dB on the ``frequency_mHz`` timeline
``analysis/transmissibility/<loop>``  magnitudes in dB on the ``frequency_mHz`` timeline
``analysis/singular_values/<all|chosen>``  ``BarChart`` of log10 singular values
``analysis/vaf/<key>``             VAF tables, markdown ``TextDocument``
``model/summary``                  markdown: bodies, magnification, skipped geoms
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

#: Time line of every time-domain quantity: elapsed simulation time.
TIME = "time"
#: Frequency-domain curves use their own sequence timeline, in integer millihertz,
#: because rerun's time-series views always plot against a timeline (rerun issue 6828).
FREQUENCY = "frequency_mHz"

#: Groups of time series, each a panel of the blueprint, with their panel titles.
SERIES_GROUPS: dict[str, str] = {
    "inputs": "Inputs",
    "reference": "Reference outputs",
    "roving": "Roving outputs",
    "ground_truth": "Ground truth (POI, pedestal)",
    "controller": "Controller signals",
}

WORLD = "world"


def body_path(body: str) -> str:
    """Entity path of a body's frame."""
    return f"{WORLD}/bodies/{rr.escape_entity_path_part(body)}"


def geom_path(body: str, kind: str) -> str:
    """Entity path of one kind of primitive on a body."""
    return f"{body_path(body)}/geoms/{kind}"


def mesh_path(body: str, geom: str) -> str:
    """Entity path of a mesh geom (each mesh has its own entity and transform)."""
    return f"{body_path(body)}/geoms/mesh/{rr.escape_entity_path_part(geom)}"


def site_path(body: str, site: str) -> str:
    """Entity path of one site."""
    return f"{body_path(body)}/sites/{rr.escape_entity_path_part(site)}"


def series_path(group: str, label: str | None = None) -> str:
    """Entity path of a block of time series; ``group`` must be in :data:`SERIES_GROUPS`."""
    if group not in SERIES_GROUPS:
        raise KeyError(f"group must be one of {sorted(SERIES_GROUPS)}, got {group!r}")
    if label is None:
        return f"series/{group}"
    return f"series/{group}/{rr.escape_entity_path_part(label)}"


def psd_path(source: str) -> str:
    return f"analysis/psd/{rr.escape_entity_path_part(source)}"


def transmissibility_path(loop: str) -> str:
    return f"analysis/transmissibility/{loop}"


def singular_values_path(part: str) -> str:
    return f"analysis/singular_values/{part}"


def vaf_path(key: str) -> str:
    return f"analysis/vaf/{rr.escape_entity_path_part(key)}"


SUMMARY = "model/summary"


def make_blueprint(magnification: float | None = None) -> rrb.Blueprint:
    """Return the viewer layout: a motion tab and an analysis tab.

    Parameters
    ----------
    magnification : float, optional
        Shown in the 3D view's title so nobody mistakes the exaggerated motion for
        the real one.
    """
    title = "3D" if magnification is None else f"3D, motion magnified x{magnification:g}"
    series = [
        rrb.TimeSeriesView(origin=f"series/{group}", name=name)
        for group, name in SERIES_GROUPS.items()
    ]
    motion = rrb.Horizontal(
        rrb.Vertical(
            rrb.Spatial3DView(origin=WORLD, name=title),
            rrb.TextDocumentView(origin=SUMMARY, name="Model"),
            row_shares=[4, 1],
        ),
        rrb.Vertical(*series),
        column_shares=[3, 2],
        name="Motion and signals",
    )
    analysis = rrb.Grid(
        rrb.TimeSeriesView(origin="analysis/psd", name="PSD [dB] (timeline frequency_mHz)"),
        rrb.TimeSeriesView(
            origin="analysis/transmissibility",
            name="Transmissibility [dB] (timeline frequency_mHz)",
        ),
        rrb.BarChartView(origin="analysis/singular_values", name="log10 singular values"),
        rrb.TextDocumentView(origin="analysis/vaf", name="VAF"),
        name="Analysis",
    )
    return rrb.Blueprint(rrb.Tabs(motion, analysis), collapse_panels=False)
