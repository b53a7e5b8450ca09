"""ident: PO-MOESP subspace identification with sensor roving (numpy/scipy only).

Implements thesis sections 2-1 and 2-2-3 .. 2-2-8 (P.J. Prins, "Control for a Cryo
Vibration Isolation Platform", TU Delft 2017) and its MATLAB Listings B.1-B.28.
This package never imports MuJoCo or ``cvip_sim``: lab data in the dataset layout of
``ident.data`` can be identified without the simulator installed.
"""

__version__ = "0.1.0"
