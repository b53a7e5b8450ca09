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
scan_orders, OrderScan, stabilisation_diagram, StabilisationDiagram, MergeBasis
    Order from the data: held-out validation, AIC/BIC, thesis 4-2-2's unexplained share.
check_reference_observability, ObservabilityCheck, unexplained_shares
    The reference observability assumption of the merge, measured (thesis 2-2-5).
estimate_x0, lsim, vaf, vaf_table
    Validation.
fit_percent, compare_frequency_response, compare_roving_model
    Validation beyond VAF: normalised RMS fit, frequency-response error (ident.validation).
identify_innovation, InnovationModel, ExperimentPredictor
    Kalman gains and innovation covariances of a roving model; k-step prediction.
residual_analysis, roving_residuals, ResidualAnalysis
    Whiteness and input-independence tests of residuals (MATLAB ``resid``).
refine_roving, RefinementResult
    Prediction-error (or simulation-error) refinement of a roving model by least squares.
refinement_uncertainty, frequency_response_bands, modal_uncertainty
    Covariance of the refined parameters, confidence bands on |G| and phase, modes with std.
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
from ident.innovation import ExperimentPredictor, InnovationModel, identify_innovation
from ident.merge import MergeResult, ScalingConditionWarning, merge
from ident.merge_scan import MergeBasis
from ident.observability import (
    ObservabilityCheck,
    check_reference_observability,
    unexplained_shares,
)
from ident.order_selection import (
    OrderScan,
    StabilisationDiagram,
    scan_orders,
    stabilisation_diagram,
)
from ident.pomoesp import KalmanGainWarning, PoMoespResult, po_moesp
from ident.refine import RefinementResult, refine_roving
from ident.residuals import ResidualAnalysis, residual_analysis, roving_residuals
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
from ident.uncertainty import (
    FrequencyResponseBands,
    ModalUncertainty,
    RefinementUncertainty,
    frequency_response_bands,
    modal_uncertainty,
    refinement_uncertainty,
)
from ident.validation import compare_frequency_response, compare_roving_model, fit_percent

__version__ = "0.1.0"

__all__ = [
    "CompressedData",
    "CompressionWarning",
    "ExperimentPredictor",
    "FrequencyResponseBands",
    "InnovationModel",
    "KalmanGainWarning",
    "MergeBasis",
    "MergeResult",
    "ModalUncertainty",
    "ObservabilityCheck",
    "OrderScan",
    "PoMoespResult",
    "ReferenceObservabilityWarning",
    "RefinementResult",
    "RefinementUncertainty",
    "ResidualAnalysis",
    "RovingExperiment",
    "RovingModel",
    "RovingModelFile",
    "RovingSettings",
    "ScalingConditionWarning",
    "StabilisationDiagram",
    "StabilityWarning",
    "ac_from_observability",
    "bd_compressed",
    "bd_regression",
    "block_hankel",
    "block_hankel_permutation",
    "check_campaign",
    "check_reference_observability",
    "compare_frequency_response",
    "compare_roving_model",
    "compress",
    "estimate_x0",
    "fit_percent",
    "frequency_response_bands",
    "global_obsv_permutation",
    "hankel_gramian",
    "identify_innovation",
    "identify_roving",
    "load_roving_file",
    "load_roving_model",
    "lsim",
    "merge",
    "modal_uncertainty",
    "po_moesp",
    "refine_roving",
    "refinement_uncertainty",
    "residual_analysis",
    "roving_residuals",
    "roving_singular_values",
    "save_roving_model",
    "scan_orders",
    "stabilisation_diagram",
    "unexplained_shares",
    "vaf",
    "vaf_table",
]
