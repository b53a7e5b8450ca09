"""The simulator: the CVIP 2 on its shaker table behind the rig's signal chain.

The bottom layer of ``cvip_sim``: it imports nothing above it (only ``ident``'s data
types, when a record is turned into an experiment). From the parameters up:

- ``params``: the physical parameters, one source of truth with every derivation (a
  package, one module per subsystem); ``records``: their plain-data form for files;
- ``geometry``: the 14 accelerometer mounts; ``model``: the MJCF built and read by name
  (``resources`` finds the shipped assets); ``modes``: modal analysis;
- ``signal_chain``: the converters and filters between the controller and the physics
  (its configuration; ``chain_filters``: the filter design; ``chain_stages``: the
  streaming stages);
- ``plant_setup``, ``plant``, ``batch``, ``truth``: the plant (one copy, open loop or
  stepped) and ``n`` copies stepped together (``batch_chain``: the signal chain on a batch
  axis), and how both form the ground truth;
- ``linearize``: the plant's discrete-time LTI model; ``errors``: what a run raises when
  it stops making physical sense.
"""
