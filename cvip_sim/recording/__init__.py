"""Rerun recordings of cvip-sim runs: 3D motion, signals and identification results.

``Recorder`` writes a headless ``.rrd`` file (optionally also to a spawned or served
viewer) with a blueprint laid out for the platform: a 3D view of the model with magnified
motion, time-series panels per signal group and an analysis tab (PSDs, transmissibility,
singular values, VAF tables). ``layout`` holds every entity path and the blueprint,
``geometry`` reads drawable primitives out of an ``MjModel`` and ``pose`` does the motion
magnification.
"""

from cvip_sim.recording.layout import FREQUENCY, SERIES_GROUPS, TIME, make_blueprint
from cvip_sim.recording.pose import magnify_poses, mean_pose
from cvip_sim.recording.recorder import Recorder, vaf_markdown

__all__ = [
    "FREQUENCY",
    "SERIES_GROUPS",
    "TIME",
    "Recorder",
    "magnify_poses",
    "make_blueprint",
    "mean_pose",
    "vaf_markdown",
]
