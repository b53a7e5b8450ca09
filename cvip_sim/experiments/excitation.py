"""Excitation signals for identification experiments (thesis 2-2-9).

The thesis excited the rig with white noise at 1 kHz, "partly correlated between the
actuators of the same kind, because independent noise sequences excite too little
movement in the z direction". Three actuators of one kind at 120 degrees that receive a
common component push the platform in piston; the independent parts excite the tilts
and the horizontal motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Actuator kinds and the input columns they drive (u = [vc_1..3, pz_1..3]).
ACTUATOR_COLUMNS: dict[str, tuple[int, ...]] = {"voice_coil": (0, 1, 2), "piezo": (3, 4, 5)}

#: Which actuator kinds each phase excites (thesis 2-2-9: all, then piezo only, then
#: voice coils only).
PHASE_KINDS: dict[str, tuple[str, ...]] = {
    "all": ("voice_coil", "piezo"),
    "piezo": ("piezo",),
    "voice_coil": ("voice_coil",),
}


@dataclass(frozen=True)
class WhiteNoiseExcitation:
    """Partly correlated white noise per actuator kind.

    Parameters
    ----------
    rms_voice_coil : float
        RMS coil current per voice coil, A (default 0.3 A: peaks of 1.05 A inside the
        +-2 A coil range).
    rms_piezo : float
        RMS voltage per piezo actuator, V (default 12 V: peaks of 42 V inside the +-50 V
        stack range).
    correlation : float
        Correlation coefficient ``rho`` in [0, 1) between the actuators of one kind.
    peak_factor : float
        Samples are clipped at ``peak_factor * rms``: Gaussian noise is unbounded, the
        actuators are not (the plant raises on an input beyond an actuator's range). At
        3.5 one sample in about 2000 is clipped, which leaves the spectrum white to within
        0.1 %.

    Notes
    -----
    Each actuator of a kind gets ``sqrt(rho) * c + sqrt(1 - rho) * e_i`` with a common
    unit sequence ``c`` and independent unit sequences ``e_i``, scaled to the RMS of the
    kind, so that ``corr(u_i, u_k) = rho`` for ``i != k`` and the RMS is exact in
    expectation.
    """

    rms_voice_coil: float = 0.3
    rms_piezo: float = 12.0
    correlation: float = 0.5
    peak_factor: float = 3.5

    def __post_init__(self) -> None:
        for name in ("rms_voice_coil", "rms_piezo"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if not (np.isfinite(self.peak_factor) and self.peak_factor > 0):
            raise ValueError(f"peak_factor must be a positive number, got {self.peak_factor}")
        if not (np.isfinite(self.correlation) and 0.0 <= self.correlation < 1.0):
            raise ValueError(f"correlation must be in [0, 1), got {self.correlation}")

    def rms(self, kind: str) -> float:
        """Return the RMS of actuator ``kind`` ("voice_coil" or "piezo")."""
        if kind not in ACTUATOR_COLUMNS:
            raise KeyError(f"unknown actuator kind {kind!r}; known: {sorted(ACTUATOR_COLUMNS)}")
        return self.rms_voice_coil if kind == "voice_coil" else self.rms_piezo

    def generate(self, n_samples: int, phase: str, rng: np.random.Generator) -> np.ndarray:
        """Return an input record of shape ``(n_samples, 6)`` for one phase.

        Parameters
        ----------
        n_samples : int
            Number of samples at the control rate.
        phase : str
            One of ``PHASE_KINDS``: ``"all"``, ``"piezo"``, ``"voice_coil"``.
        rng : numpy.random.Generator
            Source of the noise; the same generator state gives the same record.

        Returns
        -------
        numpy.ndarray
            Columns ``[vc_1, vc_2, vc_3, pz_1, pz_2, pz_3]``; unexcited kinds are zero.
        """
        if phase not in PHASE_KINDS:
            raise KeyError(f"unknown phase {phase!r}; known: {sorted(PHASE_KINDS)}")
        if int(n_samples) != n_samples or n_samples < 1:
            raise ValueError(f"n_samples must be a positive integer, got {n_samples}")
        n_samples = int(n_samples)
        u = np.zeros((n_samples, 6))
        # Draw every kind even when the phase leaves it silent, so that the piezo
        # sequence of phase "piezo" equals the piezo part of phase "all" for one seed.
        for kind, cols in ACTUATOR_COLUMNS.items():
            common = rng.standard_normal((n_samples, 1))
            own = rng.standard_normal((n_samples, len(cols)))
            if kind in PHASE_KINDS[phase]:
                rho = self.correlation
                mixed = np.sqrt(rho) * common + np.sqrt(1.0 - rho) * own
                u[:, cols] = self.rms(kind) * np.clip(mixed, -self.peak_factor, self.peak_factor)
        return u
