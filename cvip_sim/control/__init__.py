"""Controller synthesis for the CVIP 2 and its shaker table (thesis chapter 3).

Every model and controller is a discrete-time ``control.StateSpace`` with named ports.
Sign convention of every feedback controller: ``u = C y`` (the controller output is the
actuator command as it is; no minus sign is implied by the closed loop).

Modules
-------
statespace      algebra on named discrete systems, frequency response, Stein solver, H2 norm
interconnect    closing a loop u = K y around a plant (closed-loop system, poles)
realization     exact state rescalings and minimal realisations
twosided        two-sided systems, adjoints, causal parts (Listings B.14, B.15)
factorization   inner-outer, outer-inner, pseudo-inverse (Listings B.16 .. B.18)
wiener          causal / non-causal Wiener filters, IMC conversion (Eqs. 3-6, 3-9)
feedforward     shaker-table feedforward C_vc (Eq. 3-2)
feedback        CVIP feedback C_pa: nominal and cautious Wiener (Eqs. 3-3 .. 3-22)
weighting       the objective weighting J (band emphasis, 10-40 Hz by default)
iff             integral force feedback: controllers, single-mode and passive-modes tuners
baselines       direct velocity feedback
reduction       square-root balanced truncation (designs on reduced generalised plants)
identified      the design plant from an identified roving model (Eq. 2-102 per grid)
disturbances    the cold-plate model G_n and the voice-coil noise shaping filter
"""

from cvip_sim.control.baselines import tune_dvf, velocity_feedback_controller
from cvip_sim.control.factorization import inner_outer, outer_inner, pinv
from cvip_sim.control.feedback import (
    AugmentedProblem,
    FeedbackOptions,
    Uncertainty,
    augmented_problem,
    cautious_wiener,
    nominal_wiener,
    uncertainty_from_models,
)
from cvip_sim.control.feedforward import (
    FeedforwardOptions,
    coil_rms,
    delay_line,
    effort_filter,
    reproduction_db,
    shaker_feedforward,
    shaker_feedforward_noncausal,
    shaker_feedforward_offline,
)
from cvip_sim.control.identified import identified_plant
from cvip_sim.control.iff import GainTuning, iff_controller, leaky_integrator, tune_iff
from cvip_sim.control.interconnect import close_loop, closed_loop_poles
from cvip_sim.control.problem import CvipProblem, cvip_problem
from cvip_sim.control.reduction import (
    BalancedReduction,
    balanced_truncation,
    hankel_singular_values,
)
from cvip_sim.control.statespace import freqresp, h2_norm_squared
from cvip_sim.control.twosided import TwoSided, adjoint, causal_adleft, causal_adright, causal_part
from cvip_sim.control.weighting import band_weighting
from cvip_sim.control.wiener import (
    causal_wiener,
    imc_controller,
    noncausal_wiener,
    wiener_error,
    youla_parameter,
)

__all__ = [
    "AugmentedProblem",
    "BalancedReduction",
    "CvipProblem",
    "FeedbackOptions",
    "FeedforwardOptions",
    "GainTuning",
    "TwoSided",
    "Uncertainty",
    "adjoint",
    "augmented_problem",
    "balanced_truncation",
    "band_weighting",
    "causal_adleft",
    "causal_adright",
    "causal_part",
    "causal_wiener",
    "cautious_wiener",
    "close_loop",
    "closed_loop_poles",
    "coil_rms",
    "cvip_problem",
    "delay_line",
    "effort_filter",
    "freqresp",
    "h2_norm_squared",
    "hankel_singular_values",
    "identified_plant",
    "iff_controller",
    "imc_controller",
    "inner_outer",
    "leaky_integrator",
    "nominal_wiener",
    "noncausal_wiener",
    "outer_inner",
    "pinv",
    "reproduction_db",
    "shaker_feedforward",
    "shaker_feedforward_noncausal",
    "shaker_feedforward_offline",
    "tune_dvf",
    "tune_iff",
    "uncertainty_from_models",
    "velocity_feedback_controller",
    "wiener_error",
    "youla_parameter",
]
