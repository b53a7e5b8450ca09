"""ident: PO-MOESP subspace identification with sensor roving (numpy/scipy only).

Implements thesis sections 2-1 and 2-2-3 .. 2-2-8 (P.J. Prins, "Control for a Cryo
Vibration Isolation Platform", TU Delft 2017) and its MATLAB Listings B.1-B.28.
This package never imports MuJoCo or ``cvip_sim``: lab data in the dataset layout of
``ident.data`` can be identified without the simulator installed.

Public API
----------
identify_roving, RovingModel, roving_singular_values
    PO-MOESP with sensor roving in one call (merging Ia/Ib/IIa/IIb, (B, D) by
    Algorithm 1 or 2, output weights, validation tables).
po_moesp, PoMoespResult
    Ordinary PO-MOESP of one experiment, with inputs or output-only (with Kalman gain).
RovingExperiment, check_campaign
    The in-memory form of a roving experiment.
compress, merge, bd_compressed, bd_regression, ac_from_observability
    The steps of the pipeline, for users who want to inspect or replace one.
estimate_x0, lsim, vaf, vaf_table
    Validation.
save_roving_model, load_roving_model, load_roving_file
    A RovingModel to ``.npz`` and back, with everything it recorded and its preprocessing.
"""

from ident.bd import bd_compressed, bd_regression
from ident.compress import CompressedData, CompressionWarning, compress
from ident.experiment import RovingExperiment, check_campaign
from ident.hankel import (
    block_hankel,
    block_hankel_permutation,
    global_obsv_permutation,
    hankel_gramian,
)
from ident.merge import MergeResult, merge
from ident.pomoesp import PoMoespResult, po_moesp
from ident.roving import (
    ReferenceObservabilityWarning,
    RovingModel,
    RovingSettings,
    identify_roving,
    roving_singular_values,
)
from ident.roving_file import (
    RovingModelFile,
    load_roving_file,
    load_roving_model,
    save_roving_model,
)
from ident.shift import StabilityWarning, ac_from_observability
from ident.simulate import estimate_x0, lsim, vaf, vaf_table

__version__ = "0.1.0"

__all__ = [
    "CompressedData",
    "CompressionWarning",
    "MergeResult",
    "PoMoespResult",
    "ReferenceObservabilityWarning",
    "RovingExperiment",
    "RovingModel",
    "RovingModelFile",
    "RovingSettings",
    "StabilityWarning",
    "ac_from_observability",
    "bd_compressed",
    "bd_regression",
    "block_hankel",
    "block_hankel_permutation",
    "check_campaign",
    "compress",
    "estimate_x0",
    "global_obsv_permutation",
    "hankel_gramian",
    "identify_roving",
    "load_roving_file",
    "load_roving_model",
    "lsim",
    "merge",
    "po_moesp",
    "roving_singular_values",
    "save_roving_model",
    "vaf",
    "vaf_table",
]
