"""Hand-built test plants for the controller-synthesis tests (and a check of them).

One vertical axis of the CVIP on its shaker table, three masses in a chain:

    ground --(leaf spring k_t)-- table m_t --(passive spring k_s)-- ring m_r
           --(piezo stack k_a, free expansion d33*V)-- payload M

Inputs ``vc_1`` (voice-coil current, A) and ``pz_1`` (piezo voltage, V); outputs
``piezo_1`` (stack force through a 0.5 Hz charge-amplifier high-pass, N),
``cold_plate_az`` (table acceleration) and ``poi_az`` (payload acceleration). Piston mode
near 16 Hz, table mode near 225 Hz ("tightened"), stack mode near 400 Hz; ZOH at 1 kHz.
Other test files import :func:`cvip_test_plant` from here.
"""

from __future__ import annotations

import control
import numpy as np

from cvip_sim.control.feedforward import delay_line
from cvip_sim.control.statespace import make_ss, matrices, modal_damping, series

DT = 1e-3
INPUTS = ["vc_1", "pz_1"]
OUTPUTS = ["piezo_1", "cold_plate_az", "poi_az"]


def cvip_test_plant(payload_scale: float = 1.0, delay: int = 0) -> control.StateSpace:
    """Discrete (1 kHz) 3-mass plant; ``payload_scale`` scales the payload mass."""
    m_t, m_r, m_p = 20.0, 0.5, 10.0 * payload_scale
    k_t = 20.0 * (2 * np.pi * 225) ** 2
    k_s = 1.1e5
    k_a = 3.0e6
    c_t = 2 * 0.02 * np.sqrt(k_t * m_t)
    c_s = 2 * 0.01 * np.sqrt(k_s * 10.0)
    c_a = 2 * 0.01 * np.sqrt(k_a * m_r)
    k_vc, d33, w_hp = 20.0, 1e-7, 2 * np.pi * 0.5
    # states: x_t, x_r, x_p, v_t, v_r, v_p, charge-amplifier state
    K = np.array([[k_t + k_s, -k_s, 0], [-k_s, k_s + k_a, -k_a], [0, -k_a, k_a]])
    Cd = np.array([[c_t + c_s, -c_s, 0], [-c_s, c_s + c_a, -c_a], [0, -c_a, c_a]])
    Minv = np.diag([1 / m_t, 1 / m_r, 1 / m_p])
    # Forces per input: voice coil on the table; stack expansion pushes ring down, payload up.
    F = np.array([[k_vc, 0.0], [0.0, -k_a * d33], [0.0, k_a * d33]])
    A = np.zeros((7, 7))
    A[0:3, 3:6] = np.eye(3)
    A[3:6, 0:3] = -Minv @ K
    A[3:6, 3:6] = -Minv @ Cd
    B = np.zeros((7, 2))
    B[3:6] = Minv @ F
    # stack compression force T = k_a (d33 V - (x_p - x_r)) + c_a (v_r - v_p)
    T_x = np.array([0, k_a, -k_a, 0, c_a, -c_a, 0.0])
    T_u = np.array([0.0, k_a * d33])
    # high-pass s/(s + w): q' = -w q + T, out = T - w q
    A[6] = T_x
    A[6, 6] = -w_hp
    B[6] = T_u
    C = np.zeros((3, 7))
    D = np.zeros((3, 2))
    C[0] = T_x
    C[0, 6] = -w_hp
    D[0] = T_u
    C[1] = A[3]
    D[1] = B[3]
    C[2] = A[5]
    D[2] = B[5]
    cont = control.ss(A, B, C, D)
    disc = control.sample_system(cont, DT, method="zoh")
    Ad, Bd, Cd_, Dd = matrices(disc)
    sys = make_ss(Ad, Bd, Cd_, Dd, DT, inputs=INPUTS, outputs=OUTPUTS)
    if delay:
        sys = series(sys, delay_line(2, delay, DT, INPUTS))
        Ad, Bd, Cd_, Dd = matrices(sys)
        sys = make_ss(Ad, Bd, Cd_, Dd, DT, inputs=INPUTS, outputs=OUTPUTS)
    return sys


def cold_plate_noise_model() -> control.StateSpace:
    """A cold-plate-like acceleration noise model G_n: one resonance on a shelf, 1 kHz."""
    w1, z1 = 2 * np.pi * 60.0, 0.05
    w_hp = 2 * np.pi * 3.0
    hp = control.tf([1, 0, 0], [1, 2 * 0.7 * w_hp, w_hp**2])
    peak = control.tf([2 * z1 * w1 * 5, 0], [1, 2 * z1 * w1, w1**2])
    shelf = control.tf([1, 2 * np.pi * 300], [1, 2 * np.pi * 100]) * (1 / 3)
    g = 1e-3 * hp * (peak + shelf)
    disc = control.sample_system(control.ss(g), DT, method="tustin")
    A, B, C, D = matrices(disc)
    return make_ss(A, B, C, D, DT, inputs=["s_1"], outputs=["cold_plate_az"])


def test_test_plant_has_the_intended_modes():
    freqs, zeta = modal_damping(cvip_test_plant())
    osc = freqs[zeta < 0.5]
    assert np.any(np.abs(osc - 16.0) < 1.0), osc
    assert np.any(np.abs(osc - 225.0) < 15.0), osc
    piston = zeta[np.argmin(np.abs(freqs - 16.0))]
    assert piston < 0.02
    heavier = modal_damping(cvip_test_plant(1.2))[0]
    assert np.min(np.abs(heavier - 16.0 / np.sqrt(1.2))) < 0.5
