"""cvip-sim: a MuJoCo testbed for the CVIP 2 active vibration isolator on a shaker table.

The physics (``cvip_sim.model``, ``cvip_sim.plant``) is separate from the experiments
(roving campaigns, closed-loop runs) and from the identification package ``ident``,
which never imports this package.
"""

__version__ = "0.1.0"
