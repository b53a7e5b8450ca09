"""Models of the disturbances the closed-loop runs and the Wiener designs share.

The cold-plate vibration ``G_n`` (thesis 2-1: the noise-generating model identified from
a reference cold-plate recording, at the loop's rate) that the shaker feedforward
``C_vc`` replicates, and the voice-coil noise shaping filter that stands in for ``C_vc``
when the disturbance is band-limited coil noise. The CLI (``cvip-sim closed-loop``), the
demo and the Gymnasium env use the same ones.
"""

from __future__ import annotations

import control
import numpy as np
from scipy import signal

from cvip_sim.control.ports import VOICE_COIL_NAMES
from cvip_sim.control.statespace import stein

__all__ = [
    "COLD_PLATE_OUTPUTS",
    "coldplate_noise_model",
    "identify_coldplate_model",
    "noise_model_statespace",
    "noise_shaping_filter",
]

#: Linear-model outputs of the pedestal bottom (cold-plate point) that ``G_n`` drives.
COLD_PLATE_OUTPUTS = ("cold_plate_a_x", "cold_plate_a_y", "cold_plate_a_z")


def identify_coldplate_model(*, seed: int = 0, sample_rate: float = 1000.0):
    """The noise-generating model (thesis 2-1) at ``sample_rate``, as an ``ident`` NoiseModel.

    Identified from a 10 s reference cold-plate recording
    (:func:`cvip_sim.experiments.coldplate.record`)
    with PO-MOESP on 100 block rows (the recording at 1 kHz is too short for the default
    250). Save it with :func:`ident.noise_model.save_noise_model` and pass the file to
    ``--noise-model`` to reuse it.
    """
    from cvip_sim.experiments import coldplate
    from ident.noise_model import NoiseModelSettings, identify_noise_model

    rec = coldplate.record(seed=seed)
    return identify_noise_model(
        rec.acceleration,
        rec.sample_rate,
        NoiseModelSettings(target_rate=sample_rate, block_rows=100),
    )


def noise_model_statespace(model, sample_rate: float) -> control.StateSpace:
    """``G_n`` of a NoiseModel as a StateSpace: inputs ``s1..s3``, outputs cold-plate a_x..z.

    Raises
    ------
    ValueError
        If the model's sample rate is not the loop's ``sample_rate`` (a model identified at
        the thesis' 5 kHz cannot drive a 1 kHz loop; identify one at the loop's rate).
    """
    if not np.isclose(model.sample_rate, sample_rate):
        raise ValueError(
            f"noise model is at {model.sample_rate:g} Hz but the loop runs at {sample_rate:g} Hz: "
            "identify it at the loop's rate (cvip-sim closed-loop --save-noise-model FILE)"
        )
    if model.c.shape[0] != 3 or model.b.shape[1] != 3:
        raise ValueError(
            f"noise model must have 3 inputs and 3 outputs (x, y, z), got "
            f"{model.b.shape[1]} and {model.c.shape[0]}"
        )
    return control.ss(
        model.a,
        model.b,
        model.c,
        model.d,
        1.0 / sample_rate,
        inputs=["s1", "s2", "s3"],
        outputs=list(COLD_PLATE_OUTPUTS),
        name="G_n",
    )


def coldplate_noise_model(*, seed: int = 0, sample_rate: float = 1000.0) -> control.StateSpace:
    """``G_n`` at ``sample_rate``, identified from a reference cold-plate recording (2-1).

    Inputs ``s1..s3`` (unit white noise), outputs :data:`COLD_PLATE_OUTPUTS` (m/s^2); see
    :func:`identify_coldplate_model`. The envelope found on the way is not used here
    (``s`` is stationary).
    """
    model = identify_coldplate_model(seed=seed, sample_rate=sample_rate)
    return noise_model_statespace(model, sample_rate)


def noise_shaping_filter(
    rms: float, band: tuple[float, float] | None, sample_rate: float = 1000.0
) -> control.StateSpace:
    """The voice-coil noise of :func:`cvip_sim.control.closed_loop.noise_disturbance` as a filter.

    From unit white ``s1..s3`` to ``vc_1..3``: ``rms * I`` for white noise, otherwise the
    same 4th-order Butterworth band-pass per coil scaled to ``rms`` stationary RMS (the
    ``C_vc`` stand-in of the Wiener designs).
    """
    n = len(VOICE_COIL_NAMES)
    names = {"inputs": [f"s{i + 1}" for i in range(n)], "outputs": list(VOICE_COIL_NAMES)}
    if band is None:
        return control.ss([], [], [], rms * np.eye(n), 1.0 / sample_rate, **names)
    a, b, c, d = _sos_state_space(
        signal.butter(4, band, btype="bandpass", fs=sample_rate, output="sos")
    )
    gram = stein(a, a.T, b @ b.T)
    power = float((c @ gram @ c.T + d @ d.T)[0, 0])
    c, d = c * rms / np.sqrt(power), d * rms / np.sqrt(power)
    eye = np.eye(n)
    return control.ss(
        np.kron(eye, a),
        np.kron(eye, b),
        np.kron(eye, c),
        np.kron(eye, d),
        1.0 / sample_rate,
        **names,
    )


def _sos_state_space(sos: np.ndarray) -> tuple[np.ndarray, ...]:
    """Series connection of second-order sections as one SISO state space.

    One 2-state direct form per section, cascaded: well conditioned, unlike the
    companion form of the expanded polynomial (``zpk2ss`` of an 8th-order band-pass has a
    condition number of 1e17 and a Lyapunov solution that is not even positive).
    """
    a = np.zeros((0, 0))
    b = np.zeros((0, 1))
    c = np.zeros((1, 0))
    d = np.ones((1, 1))
    for b0, b1, b2, a0, a1, a2 in np.asarray(sos, dtype=float):
        b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        a_s = np.array([[-a1, -a2], [1.0, 0.0]])
        b_s = np.array([[1.0], [0.0]])
        c_s = np.array([[b1 - b0 * a1, b2 - b0 * a2]])
        d_s = np.array([[b0]])
        # Cascade: this section is driven by the output so far, y = c x + d u.
        n = a.shape[0]
        a = np.block([[a, np.zeros((n, 2))], [b_s @ c, a_s]])
        b = np.vstack([b, b_s @ d])
        c = np.hstack([d_s @ c, c_s])
        d = d_s @ d
    return a, b, c, d
