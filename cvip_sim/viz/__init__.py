"""What a person looks at: rerun recordings, campaign recordings and static figures.

The top layer below the command line: it reads the simulator (``cvip_sim.sim``) and the
experiments (``cvip_sim.experiments``) and writes files; nothing below imports it.

- ``recorder``: :class:`~cvip_sim.viz.recorder.Recorder` writes a headless ``.rrd`` file
  (optionally also to a spawned or served viewer) with a blueprint laid out for the
  platform: a 3D view of the model with magnified motion, time-series panels per signal
  group and an analysis tab (PSDs, transmissibility, singular values, VAF tables);
  what it logs is built by ``rerun_scene`` (geometry, poses, sensor sites) and
  ``rerun_signals`` (series, spectra, bar charts, tables);
- ``layout``: every entity path, the timelines and the blueprint;
- ``model_geometry``: the drawable primitives of an ``MjModel``; ``pose``: the motion
  magnification;
- ``campaign``: a roving campaign recorded and plotted while it runs;
- ``plots``: the static figures of identification and control results.

The package face imports nothing, so that ``import cvip_sim.viz.plots`` does not load
rerun and ``import cvip_sim.viz.recorder`` does not load matplotlib.
"""
