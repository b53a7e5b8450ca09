"""Experiments on the simulated rig: roving campaigns and the cold-plate reference process.

Above the simulator (``cvip_sim.sim``), below control, viz and the command line:

- ``spec``: a roving campaign's specification (thesis 2-2-1, 2-2-2, 2-2-9);
- ``excitation``: the white-noise inputs of the identification experiments;
- ``campaign``: running a campaign and storing it as an ``ident`` dataset;
- ``coldplate``: the reference cold-plate vibration of a pulse-tube cryostat (thesis 2-1);
- ``thesis_tables``: the thesis' VAF tables 2-1 .. 2-10, cited cell by cell;
- ``calibration``: the thesis' identification steps and proof of concept rerun on the
  simulator, cell by cell against ``thesis_tables`` (``cvip-sim calibrate``).
"""
