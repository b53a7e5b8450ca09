"""The physics integration settings (timestep, integrator, the piezo hold correction)."""

from __future__ import annotations

from dataclasses import dataclass

from cvip_sim.sim.params.base import _check_positive

__all__ = ["SimulationParams"]


@dataclass(frozen=True)
class SimulationParams:
    """Physics integration settings.

    Attributes
    ----------
    timestep : float
        1e-4 s (10 kHz, the AD/DA rate of thesis 2-2-9 footnote 5).
    integrator : str
        "implicitfast". Why: MuJoCo's semi-implicit Euler treats the spring forces
        explicitly, which warps a mode at f upwards by about (omega dt)^2 / 24, while
        the implicit velocity (damping) treatment shifts it slightly down and keeps the
        damping of the lightly damped modes right ("rk4" is accepted here but slow, and
        mjd_transitionFD, hence :func:`cvip_sim.sim.model.physics_jacobians`, rejects it).
        Measured with ``cvip-sim modes`` at dt = 1e-4 s (tightened table): every mode
        below 500 Hz within 0.09 % of the continuous (M, C, K) analysis (-0.085 % at
        372 Hz, +0.010 % at 400 Hz), damping ratios within 0.6 %, so 1e-4 s meets the
        0.5 % budget at half the cost of 5e-5 s.
        Above the 500 Hz band the warp grows: +1.9 % at 1.25 kHz, +3.3 % at 1.5 kHz,
        +5.1 % at 1.83 kHz, +9 % at 2.4 kHz (stack modes; filtered away by the 500 Hz
        anti-alias passband). Stability needs omega dt < 2, i.e. every mode below
        3.2 kHz; the highest here is 2.4 kHz. At 2.5e-4 s the 400 Hz modes already miss
        the budget and the stack modes go unstable (tests/test_model_modes.py).
    piezo_hold_correction : bool
        True (default): :func:`cvip_sim.sim.model.stack_forces` adds k dt / 2 dL/dt to the
        tendon force k (L0 - L) - c dL/dt + k d V, the zero-order hold's half-step lag of
        the stack extension that the semi-implicit step misses (derivation there). Only
        the reading changes, not the dynamics. Why: below 400 Hz the collocated sensor
        reads 0.1-10 % of the blocked force, a small difference of two large terms, so
        the half-step lead of the computed extension was a reading error of order 1. With
        the term the piezo -> piezo readings converge: RMS error at 1e-4 s vs 2.5e-5 s
        3.0 % (Butterworth chain) and 2.5 % (FIR chain) instead of 75 % and 169 %; the
        2.5e-5 s reference is 0.08 % from 1.25e-5 s (9-14 % without). The tuned leaky IFF
        (tests/test_closed_loop_runner.py) adds 3.4-3.9x the passive damping with the
        term at both 1e-4 s and 2.5e-5 s; without it 7.3-8.3x at 1e-4 s but only
        4.0-4.3x at 2.5e-5 s: that surplus was the timestep error's. False gives the
        uncorrected reading (kept to reproduce older datasets).
    """

    timestep: float = 1.0e-4
    integrator: str = "implicitfast"
    piezo_hold_correction: bool = True

    def __post_init__(self) -> None:
        _check_positive(self, "timestep")
        if not isinstance(self.piezo_hold_correction, bool):
            raise TypeError(
                f"SimulationParams.piezo_hold_correction must be a bool, got "
                f"{self.piezo_hold_correction!r}"
            )
        allowed = ("euler", "implicit", "implicitfast", "rk4")
        if self.integrator not in allowed:
            raise ValueError(
                f"SimulationParams.integrator must be one of {allowed}, got {self.integrator!r}"
            )
