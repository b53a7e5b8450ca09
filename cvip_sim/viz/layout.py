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
``series/<group>[/<label>]``       time series (``Scalars`` + ``SeriesLines`` names);
                                   ``acceleration`` / ``angular_acceleration`` hold the
                                   ground truth split by unit, the mean removed
``world/bodies/<body>/actuators/<name>``  ``Arrows3D``: actuator command over time
``analysis/psd/<source>``          PSDs in dB on the ``frequency_mHz`` timeline
``analysis/transmissibility/<loop>``  magnitudes in dB on the ``frequency_mHz`` timeline
``analysis/log/<psd|transmissibility>/<source>``  the same on a log grid, on the
                                   ``log10_f_x100`` timeline (:mod:`~cvip_sim.viz.rerun_spectra`)
``analysis/bars/<kind>/<source>/<channel>``  the same as static ``BarChart`` against
                                   ``log10(f / 1 Hz)``, visible on any timeline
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
#: Sequence timeline of the log-grid spectra: index ``100 log10(f / 1 Hz)`` (0 = 1 Hz,
#: 100 = 10 Hz, 200 = 100 Hz), so the plot's x axis is a log frequency axis.
FREQUENCY_LOG = "log10_f_x100"

#: Groups of time series, each a panel of the blueprint, with their panel titles.
SERIES_GROUPS: dict[str, str] = {
    "inputs": "Inputs",
    "reference": "Reference outputs",
    "roving": "Roving outputs",
    "ground_truth": "Ground truth as recorded (rad/s^2 and m/s^2, gravity on a_z)",
    "controller": "Controller signals",
    "acceleration": "Acceleration, mean removed [m/s^2]",
    "angular_acceleration": "Angular acceleration, mean removed [rad/s^2]",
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


def log_spectrum_path(kind: str, source: str) -> str:
    """Entity of a spectrum on the log grid (``kind``: ``psd`` or ``transmissibility``)."""
    return f"analysis/log/{kind}/{rr.escape_entity_path_part(source)}"


def bars_path(kind: str, source: str, channel: str) -> str:
    """Entity of one channel's static bar chart on the log grid."""
    parts = (source, channel)
    return f"analysis/bars/{kind}/" + "/".join(rr.escape_entity_path_part(p) for p in parts)


def singular_values_path(part: str) -> str:
    return f"analysis/singular_values/{part}"


def vaf_path(key: str) -> str:
    return f"analysis/vaf/{rr.escape_entity_path_part(key)}"


SUMMARY = "model/summary"


def make_blueprint(magnification: float | None = None) -> rrb.Blueprint:
    """Return the viewer layout, opening on the overview tab.

    Tabs: *Overview* (the 3D motion, the POI and pedestal accelerations split into
    translational and rotational with the mean removed, and the spectra as bar charts
    on a log frequency axis, all visible on the default ``time`` timeline), *Signals*
    (every series group), *Spectra* (line plots on the ``log10_f_x100`` and
    ``frequency_mHz`` timelines, shown once that timeline is picked) and
    *Identification* (singular values, VAF, model summary).

    Parameters
    ----------
    magnification : float, optional
        Shown in the 3D view's title so nobody mistakes the exaggerated motion for
        the real one.
    """
    title = "3D" if magnification is None else f"3D, motion magnified x{magnification:g}"
    bars_x = "vs log10(f / 1 Hz): 1 = 10 Hz, 2 = 100 Hz"
    overview = rrb.Horizontal(
        rrb.Spatial3DView(origin=WORLD, name=title),
        rrb.Vertical(
            rrb.TimeSeriesView(origin="series/acceleration", name=SERIES_GROUPS["acceleration"]),
            rrb.TimeSeriesView(
                origin="series/angular_acceleration", name=SERIES_GROUPS["angular_acceleration"]
            ),
            rrb.BarChartView(origin="analysis/bars/psd", name=f"PSD [dB] {bars_x}"),
            rrb.BarChartView(
                origin="analysis/bars/transmissibility", name=f"Transmissibility [dB] {bars_x}"
            ),
        ),
        column_shares=[3, 2],
        name="Overview",
    )
    signals = rrb.Vertical(
        *(
            rrb.TimeSeriesView(origin=f"series/{group}", name=name)
            for group, name in SERIES_GROUPS.items()
            if group not in ("acceleration", "angular_acceleration")
        ),
        name="Signals",
    )
    log_x = f"(timeline {FREQUENCY_LOG}: 100 = 10 Hz, 200 = 100 Hz)"
    spectra = rrb.Grid(
        rrb.TimeSeriesView(origin="analysis/log/psd", name=f"PSD [dB] {log_x}"),
        rrb.TimeSeriesView(
            origin="analysis/log/transmissibility", name=f"Transmissibility [dB] {log_x}"
        ),
        rrb.TimeSeriesView(origin="analysis/psd", name=f"PSD [dB] (timeline {FREQUENCY})"),
        rrb.TimeSeriesView(
            origin="analysis/transmissibility",
            name=f"Transmissibility [dB] (timeline {FREQUENCY})",
        ),
        name="Spectra",
    )
    identification = rrb.Grid(
        rrb.BarChartView(origin="analysis/singular_values", name="log10 singular values"),
        rrb.TextDocumentView(origin="analysis/vaf", name="VAF"),
        rrb.TextDocumentView(origin=SUMMARY, name="Model"),
        name="Identification",
    )
    return rrb.Blueprint(
        rrb.Tabs(overview, signals, spectra, identification, active_tab=0),
        rrb.TimePanel(timeline=TIME),
        collapse_panels=False,
    )
