"""ident: PO-MOESP subspace identification with sensor roving (numpy/scipy only).

Implements thesis sections 2-1 and 2-2-3 .. 2-2-8 (P.J. Prins, "Control for a Cryo
Vibration Isolation Platform", TU Delft 2017) and its MATLAB Listings B.1-B.28.
This package never imports MuJoCo or ``cvip_sim``: lab data in the dataset layout of
``ident.data`` can be identified without the simulator installed.

Public API
----------
po_moesp
    Ordinary PO-MOESP of one experiment, with inputs or output-only (with Kalman gain).
RovingExperiment, check_campaign
    The in-memory form of a roving experiment.
"""

from ident.compress import CompressedData, CompressionWarning, compress
from ident.experiment import RovingExperiment, check_campaign
from ident.pomoesp import PoMoespResult, po_moesp
from ident.shift import StabilityWarning

__version__ = "0.1.0"

__all__ = [
    "CompressedData",
    "CompressionWarning",
    "PoMoespResult",
    "RovingExperiment",
    "StabilityWarning",
    "check_campaign",
    "compress",
    "po_moesp",
]
