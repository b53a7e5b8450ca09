"""The plant's discrete-time LTI model at the control rate, around the loaded equilibrium.

This is the ground truth that identification and controller design are checked against:
the same timing as :class:`cvip_sim.sim.plant.Plant` (inputs held per control sample, the
reconstruction filter, one converter clock of DA latency, the physics, the charge
amplifier, the anti-alias filter and the decimation), made linear and lifted to 1 kHz.
Noise, clipping and quantisation are not linear and are left out; with those stages off
the model reproduces :meth:`Plant.run` to the accuracy of the finite-difference Jacobians.
The ground-truth outputs are the plant's: the difference of the mean velocities of the
two control periods before ``t_k``, over ``T`` (a triangular mean of the physics-step
accelerations, see :mod:`cvip_sim.sim.plant`, "Ground truth"), lifted into the 1 kHz model
with two states per truth output (it depends on two periods' inputs, so ``C`` and ``D``
alone cannot hold it).
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import mujoco
import numpy as np

from cvip_sim.sim.chain_filters import charge_amplifier_coefficients, highpass_state_space
from cvip_sim.sim.plant import INPUT_NAMES, TRUTH_COMPONENTS, Plant
from cvip_sim.sim.signal_chain import stage_filter

__all__ = ["lift", "linearize", "output_names"]

_MOUNTS = range(1, 15)


def output_names() -> tuple[str, ...]:
    """Every output :func:`linearize` can give, in its default order.

    ``piezo_1..3``, ``acc_<j>_x/y/z`` for mounts 1..14, then the ground truth
    ``cold_plate_<c>`` and ``poi_<c>`` with ``c`` in ``alpha_x, alpha_y, alpha_z, a_x, a_y,
    a_z`` (thesis Eq. 2-102 order).
    """
    names = [f"piezo_{i}" for i in (1, 2, 3)]
    names += [f"acc_{j}_{a}" for j in _MOUNTS for a in "xyz"]
    names += [f"{body}_{c}" for body in ("cold_plate", "poi") for c in TRUTH_COMPONENTS]
    return tuple(names)


def lift(a: np.ndarray, b: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Lift ``x+ = A x + B u`` over ``steps`` steps with the input held.

    Returns ``(A^steps, sum_{i < steps} A^i B)``, computed by repeated squaring of the
    augmented matrix ``[[A, B], [0, I]]`` (``log2(steps)`` products).
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    aug[n:, n:] = np.eye(m)
    power = np.linalg.matrix_power(aug, steps)
    return power[:n, :n], power[:n, n:]


def _equilibrium_data(plant: Plant) -> mujoco.MjData:
    data = mujoco.MjData(plant.model)
    mujoco.mj_setState(plant.model, data, plant._x0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    data.ctrl[:] = 0.0
    mujoco.mj_forward(plant.model, data)
    return data


def linearize(
    plant: Plant,
    *,
    signal_chain: bool = True,
    outputs: Sequence[str] | None = None,
) -> control.StateSpace:
    """Discrete-time linear model of ``plant`` at the control rate.

    Parameters
    ----------
    plant : Plant
        The plant (model, equilibrium, sensor channels and signal-chain configuration).
    signal_chain : bool
        True: the model of what :meth:`Plant.run` returns (reconstruction filters, DA
        latency, physics, charge amplifier, anti-alias filters, decimation, as switched in
        ``plant.chain``). False: the physics alone, inputs held over each control period and
        outputs sampled at its start, ``y_k = C x_k + D u_k`` (the piezo outputs are the
        stack force times the charge-amplifier gain, without its high-pass; the triads
        the mean of the physics steps either side of ``t_k``; the truth, as with the
        chain, the triangular mean over the two periods before ``t_k``, so ``D = 0`` on
        its rows).
    outputs : sequence of str, optional
        Output names to keep, from :func:`output_names` (default: all of them). Fewer
        outputs give fewer anti-alias filter states.

    Returns
    -------
    control.StateSpace
        ``dt = 1 / control_rate``, inputs ``vc_1..3`` (A), ``pz_1..3`` (V), the requested
        outputs (V for piezo sensors, m/s^2 and rad/s^2 for accelerations), all as
        deviations from the loaded equilibrium readings.

    Raises
    ------
    KeyError
        An unknown output name.

    Notes
    -----
    From the physics Jacobians at the timestep ``dt`` (``mjd_transitionFD`` via
    :func:`cvip_sim.sim.model.physics_jacobians`), ``x+ = A x + B c``, ``s = C x + D c``:

    0. the triad rows read ``(s_n + s_{n-1}) / 2`` over physics steps, as the plant
       reads them: one delay state per such row, ``q+ = C_a x + D_a c``, with
       ``s_a = (C_a x + D_a c + q) / 2`` (``q = 0``: the equilibrium's reading). Each
       truth row ``s_t = C_t x + D_t c`` gets two accumulators, ``c+ = c + s_t`` and
       ``d+ = d + c + s_t``: over the ``L = R S`` steps of period ``k`` from zero they
       end at ``c = P_k = sum_i s_{kL+i}`` and ``d = sum_i (L - i) s_{kL+i}``;
    1. converter rate (``S = T_c / dt`` steps, ctrl held): ``(A^S, sum A^i B)``;
    2. chain at the converter rate, input ``v[n] = u[floor(n / R)]``, state
       ``[reconstruction filters; w[n-1]; x; high-pass; anti-alias filters]``:
       ``w = F_r(v)``, physics driven by ``w[n-1]``, ``a = G_s s + G_c w[n-1]`` (stack
       forces by the central-difference Jacobians of ``stack_forces``, times the sensor
       gain; triads selected), ``g = HP(a)`` on the piezo channels, ``y = F_a(g)``;
       no feedthrough from ``v[n]`` because of the DA latency. ``F_r``, ``F_a`` are the
       state-space forms of :func:`cvip_sim.sim.signal_chain.stage_filter` (FIR delay lines or
       second-order sections, plus the analogue filters when switched on);
    3. control rate: :func:`lift` over ``R`` converter samples (the hold of ``u_k``), and
       ``y_k`` the output at converter sample ``kR`` (the decimation). The accumulators
       restart from zero every period and feed nothing but themselves, so they are
       replaced by two states per truth row, ``h = L c - d = Q_k = sum_i i s_{kL+i}``
       (the weights of the earlier period) and ``g = Q_{k-1} + d`` (the truth times
       ``L^2``); the truth is ``g / L^2``, no anti-alias filter, no feedthrough.
    """
    from cvip_sim.sim.model import physics_jacobians

    known = output_names()
    wanted = known if outputs is None else tuple(outputs)
    for name in wanted:
        if name not in known:
            raise KeyError(f"unknown output {name!r}; known outputs: {known}")
    model, cfg = plant.model, plant.chain
    data = _equilibrium_data(plant)
    a_p, b_p, c_p, d_p = (np.asarray(x, dtype=float) for x in physics_jacobians(model, data))
    nx, nu = b_p.shape
    js, jc = plant._force_js.T, plant._force_jc.T
    slices = plant._slices
    index = np.arange(model.nsensordata)
    gain = plant.channels[0].gain  # the three piezo channels share the amplifier gain

    # Rows of the sensed quantities, as maps of (sensordata, ctrl).
    rows_s, rows_c, kinds = [], [], []
    for name in wanted:
        if name.startswith("piezo_"):
            i = int(name.split("_")[1]) - 1
            rows_s.append(gain * js[i])
            rows_c.append(gain * jc[i])
            kinds.append("piezo")
            continue
        row = np.zeros(model.nsensordata)
        if name.startswith("acc_"):
            _, j, axis = name.split("_")
            row[index[slices[f"acc_{j}"]]["xyz".index(axis)]] = 1.0
            kinds.append("acc")
        else:
            body = "cold_plate" if name.startswith("cold_plate_") else "poi"
            comp = name[len(body) + 1 :]
            ci = TRUTH_COMPONENTS.index(comp)
            key = f"{body}_{'angacc' if ci < 3 else 'linacc'}"
            row[index[slices[key]][ci % 3]] = 1.0
            kinds.append("truth")
        rows_s.append(row)
        rows_c.append(np.zeros(nu))
    g_s, g_c = np.array(rows_s), np.array(rows_c)
    p = len(wanted)
    r, s = cfg.decimation, plant.substeps
    dt = 1.0 / cfg.control_rate

    # The triad rows read (s_n + s_{n-1}) / 2 over physics steps (Plant.run's reading at
    # the hold's mid-point): a delay state q_n = s_{n-1} per such row, at the physics
    # rate. The truth rows: two accumulators per row at the physics rate, c+ = c + s and
    # d+ = d + c + s (after L = R S steps from zero, c = P_k and d = L P_k - Q_k of
    # cvip_sim.sim.truth.truth_moments), turned into two control-rate states by _hold_truth.
    sens_x, sens_c = g_s @ c_p, g_s @ d_p + g_c
    avg = np.array([i for i, k in enumerate(kinds) if k == "acc"], dtype=int)
    tru = np.array([i for i, k in enumerate(kinds) if k == "truth"], dtype=int)
    nq, nz = avg.size, tru.size
    eye, zq = np.eye(nz), np.zeros((nz, nq))
    a_p = np.block(
        [
            [a_p, np.zeros((nx, nq + 2 * nz))],
            [sens_x[avg], np.zeros((nq, nq + 2 * nz))],
            [sens_x[tru], zq, eye, 0 * eye],
            [sens_x[tru], zq, eye, eye],
        ]
    )
    b_p = np.vstack([b_p, sens_c[avg], sens_c[tru], sens_c[tru]])
    sens_x = np.hstack([sens_x, np.zeros((p, nq + 2 * nz))])
    sens_x[avg] *= 0.5
    sens_x[avg, nx + np.arange(nq)] = 0.5
    cols_c = nx + nq + np.arange(nz)  # the accumulators, in the physics block
    cols_d = cols_c + nz
    steps = r * s
    sens_x[tru] = 0.0  # read from _hold_truth's states
    sens_c = sens_c.copy()
    sens_c[avg] *= 0.5
    sens_c[tru] = 0.0
    nx += nq + 2 * nz

    if not signal_chain:
        a_l, b_l = lift(a_p, b_p, steps)
        a_l, b_l, c_l = _hold_truth(a_l, b_l, sens_x, cols_c, cols_d, tru, steps)
        return control.ss(
            a_l, b_l, c_l, sens_c, dt, inputs=list(INPUT_NAMES), outputs=list(wanted)
        )

    a_ps, b_ps = lift(a_p, b_p, s)
    # Reconstruction filters (per input: FIR or IIR sections, then the analogue filter),
    # the identity when switched off.
    ar, br, cr, dr = stage_filter(cfg, "reconstruction").state_space(nu)
    # Sensed quantity a = Ma_x x + Ma_c cp (cp = w[n-1], the DA latency register).
    ma_x, ma_c = sens_x, sens_c
    # Charge amplifier high-pass on the piezo rows.
    hp_rows = [i for i, k in enumerate(kinds) if k == "piezo" and cfg.charge_amplifier]
    nh = len(hp_rows)
    ah = np.zeros((nh, nh))
    bh = np.zeros((nh, p))
    ch = np.zeros((p, nh))
    dh = np.eye(p)
    for q, i in enumerate(hp_rows):
        hb, ha = charge_amplifier_coefficients(plant.channels[i].highpass, cfg.converter_rate)
        a1, b1, c1, d1 = highpass_state_space(hb, ha)
        ah[q, q], bh[q, i], ch[i, q], dh[i, i] = a1[0, 0], b1[0, 0], c1[0, 0], d1[0, 0]
    # Anti-alias filters (analogue and digital) on the acquired rows only (the ground
    # truth is not filtered). Linear, so their order relative to each other does not
    # matter here; the streaming stage puts noise and quantisation between them.
    acq_rows = [i for i, k in enumerate(kinds) if k != "truth"]
    aa, ba, ca, da = stage_filter(cfg, "anti_alias").state_space(len(acq_rows))
    sel = np.zeros((len(acq_rows), p))
    sel[np.arange(len(acq_rows)), acq_rows] = 1.0
    truth_rows = [i for i, k in enumerate(kinds) if k == "truth"]

    nr, na_ = ar.shape[0], aa.shape[0]
    sizes = [nr, nu, nx, nh, na_]
    offs = np.cumsum([0, *sizes])
    n = offs[-1]
    zr_, cp_, x_, h_, a_ = (slice(offs[i], offs[i + 1]) for i in range(5))
    # g = Ch zh + Dh a, with a = ma_x x + ma_c cp: as a map of the state.
    g_x = np.zeros((p, n))
    g_x[:, x_] = dh @ ma_x
    g_x[:, cp_] = dh @ ma_c
    g_x[:, h_] = ch
    a_x = np.zeros((p, n))
    a_x[:, x_] = ma_x
    a_x[:, cp_] = ma_c

    a_c = np.zeros((n, n))
    b_c = np.zeros((n, nu))
    a_c[zr_, zr_] = ar
    b_c[zr_] = br
    a_c[cp_, zr_] = cr
    b_c[cp_] = dr
    a_c[x_, x_] = a_ps
    a_c[x_, cp_] = b_ps
    a_c[h_] = bh @ a_x
    a_c[h_, h_] += ah
    a_c[a_] = ba @ sel @ g_x
    a_c[a_, a_] += aa

    c_c = np.zeros((p, n))
    c_c[acq_rows] = da @ sel @ g_x
    c_c[np.ix_(acq_rows, np.arange(offs[4], offs[5]))] += ca
    c_c[truth_rows] = a_x[truth_rows]
    a_l, b_l = lift(a_c, b_c, r)
    a_l, b_l, c_c = _hold_truth(a_l, b_l, c_c, offs[2] + cols_c, offs[2] + cols_d, tru, steps)
    d = np.zeros((p, nu))
    return control.ss(a_l, b_l, c_c, d, dt, inputs=list(INPUT_NAMES), outputs=list(wanted))


def _hold_truth(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    cols_c: np.ndarray,
    cols_d: np.ndarray,
    rows: np.ndarray,
    steps: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Control-rate part of the truth: two states per truth row replace the accumulators.

    The accumulators (state columns ``cols_c``, ``cols_d`` of the lifted ``a``) restart
    from zero every period and feed nothing but themselves, so their values at ``t_{k+1}``
    are ``c = a_c X_k + b_c u_k`` and ``d = a_d X_k + b_d u_k`` over the other states
    ``X``. They are replaced by ``g_k = Q_{k-2} + d`` (read by the truth rows ``rows`` as
    ``g / L^2``) and ``h_k = L c - d = Q_{k-1}``:
    ``g_{k+1} = h_k + a_d X_k + b_d u_k``, ``h_{k+1} = (L a_c - a_d) X_k + (L b_c - b_d) u_k``.
    The returned state is ``[X; g; h]``.
    """
    n, nz = a.shape[0], cols_c.size
    keep = np.setdiff1d(np.arange(n), np.concatenate([cols_c, cols_d]))
    m = keep.size
    a_d, b_d = a[np.ix_(cols_d, keep)], b[cols_d]
    a_h, b_h = steps * a[np.ix_(cols_c, keep)] - a_d, steps * b[cols_c] - b[cols_d]
    g, h = m + np.arange(nz), m + nz + np.arange(nz)
    a_e = np.zeros((m + 2 * nz, m + 2 * nz))
    a_e[:m, :m] = a[np.ix_(keep, keep)]
    a_e[m : m + nz, :m] = a_d
    a_e[g, h] = 1.0
    a_e[m + nz :, :m] = a_h
    b_e = np.vstack([b[keep], b_d, b_h])
    c_e = np.zeros((c.shape[0], m + 2 * nz))
    c_e[:, :m] = c[:, keep]
    c_e[rows, g] = 1.0 / steps**2
    return a_e, b_e, c_e
