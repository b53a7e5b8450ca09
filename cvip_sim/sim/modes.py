"""Modal analysis of the compiled model: continuous (M, C, K) and the discrete-time check.

:func:`modes` linearises the model at its loaded static equilibrium
(:func:`cvip_sim.sim.model.equilibrium_state`), solves the damped eigenproblem of
M q'' + C q' + K q = 0, labels every mode by the body and direction that holds most of its
kinetic energy, and compares each mode with the eigenvalue of the physics-rate discrete
linearisation (``mjd_transitionFD``) mapped back to continuous time, s = log(z) / dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import linear_sum_assignment

from cvip_sim.sim.model import equilibrium_state, physics_jacobians

__all__ = ["DOF_LABELS", "ModalTable", "mass_damping_stiffness", "modes"]

#: Direction labels of the kinetic-energy shares, per body.
DOF_LABELS: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class ModalTable:
    """Natural frequencies, damping ratios and dominant motions of a model's modes.

    Attributes
    ----------
    frequencies_hz : ndarray (n,)
        Undamped natural frequencies |s| / (2 pi) of the continuous model, ascending.
    damping_ratios : ndarray (n,)
        -Re(s) / |s|.
    labels : tuple of str
        Dominant motion, e.g. ``"payload z"``, ``"table x"``: the body and direction with
        the largest kinetic-energy share.
    energy_shares : ndarray (n, len(share_names))
        Kinetic-energy share of every body and direction (rows sum to 1).
    share_names : tuple of str
        ``"<body> <dof>"`` for the columns of ``energy_shares``.
    timestep : float
        Physics timestep of the discrete check, s.
    discrete_frequencies_hz, discrete_damping_ratios : ndarray (n,)
        The same modes from the eigenvalues z of the discrete transition matrix A,
        s = log(z) / dt (NaN where no discrete eigenvalue could be matched).
    """

    frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    labels: tuple[str, ...]
    energy_shares: np.ndarray
    share_names: tuple[str, ...]
    timestep: float
    discrete_frequencies_hz: np.ndarray
    discrete_damping_ratios: np.ndarray

    @property
    def relative_errors(self) -> np.ndarray:
        """(f_discrete - f_continuous) / f_continuous per mode."""
        return self.discrete_frequencies_hz / self.frequencies_hz - 1.0

    def max_relative_error(self, below_hz: float) -> float:
        """Largest |relative error| of the modes below ``below_hz``.

        NaN when one of those modes has no discrete counterpart (an unstable or aliased
        discrete eigenvalue, e.g. omega dt > 2 for the semi-implicit integrator), so a
        comparison with a tolerance fails rather than passes.
        """
        sel = self.frequencies_hz < below_hz
        if not np.any(sel):
            raise ValueError(f"no mode below {below_hz} Hz")
        err = np.abs(self.relative_errors[sel])
        return float("nan") if np.any(np.isnan(err)) else float(np.max(err))

    def share(self, mode: int, name: str) -> float:
        """Kinetic-energy share of ``name`` (e.g. ``"payload z"``) in mode ``mode``."""
        if name not in self.share_names:
            raise KeyError(f"unknown share {name!r}; known: {self.share_names}")
        return float(self.energy_shares[mode, self.share_names.index(name)])

    def body_share(self, mode: int, body: str) -> float:
        """Kinetic-energy share of all directions of ``body`` in mode ``mode``."""
        cols = [i for i, n in enumerate(self.share_names) if n.split(" ")[0] == body]
        if not cols:
            raise KeyError(f"unknown body {body!r}")
        return float(self.energy_shares[mode, cols].sum())

    def find(self, label: str) -> np.ndarray:
        """Indices of the modes whose dominant motion is ``label``."""
        return np.flatnonzero(np.array(self.labels) == label)

    def in_band(self, nyquist_hz: float) -> np.ndarray:
        """Boolean mask of the modes below ``nyquist_hz`` (those an identification at
        twice that rate must model; the anti-alias filters suppress the others)."""
        if not (np.isfinite(nyquist_hz) and nyquist_hz > 0):
            raise ValueError(f"nyquist_hz must be a number > 0, got {nyquist_hz!r}")
        return self.frequencies_hz < nyquist_hz

    def format(self, max_freq: float | None = None, nyquist_hz: float | None = None) -> str:
        """A printable table (modes up to ``max_freq`` Hz, all by default).

        With ``nyquist_hz`` every mode is marked ``in band`` (below it: the data of an
        experiment sampled at 2 ``nyquist_hz`` contain it, so the identified model must
        hold it) or ``above`` (the anti-alias filters suppress it), and a footer says
        which shaker-table modes are in band (thesis 2-2-9: "a couple of severe shaker
        table modes near 225 Hz" stay in the model at 1 kHz sampling).
        """
        band = "band     " if nyquist_hz is not None else ""
        lines = [
            f"{'#':>3} {'f [Hz]':>10} {'zeta':>7} {'f_d [Hz]':>10} {'err %':>8}  "
            f"{band}dominant motion (kinetic-energy share)",
        ]
        inside = self.in_band(nyquist_hz) if nyquist_hz is not None else None
        for i, f in enumerate(self.frequencies_hz):
            if max_freq is not None and f > max_freq:
                break
            order = np.argsort(self.energy_shares[i])[::-1][:2]
            parts = [
                f"{self.share_names[k]} {100 * self.energy_shares[i, k]:.0f}%"
                for k in order
                if self.energy_shares[i, k] >= 0.05
            ]
            lines.append(
                f"{i + 1:>3} {f:>10.2f} {self.damping_ratios[i]:>7.4f} "
                f"{self.discrete_frequencies_hz[i]:>10.2f} {100 * self.relative_errors[i]:>+8.3f}"
                f"  {_band_mark(inside, i)}{self.labels[i]:<12} ({', '.join(parts)})"
            )
        lines.append(f"discrete check at dt = {self.timestep:g} s: f_d from s = log(z) / dt")
        if inside is not None:
            table = [i for i, lab in enumerate(self.labels) if lab.startswith("table")]
            kept = [
                f"{self.labels[i]} {self.frequencies_hz[i]:.0f} Hz" for i in table if inside[i]
            ]
            lines.append(
                f"band: below the {nyquist_hz:g} Hz Nyquist frequency of "
                f"{2 * nyquist_hz:g} Hz sampling, the identified model must hold the mode; "
                "above it the anti-alias filters suppress it (thesis 2-2-9)."
            )
            lines.append(
                f"table modes in band: {', '.join(kept) if kept else 'none'} "
                f"({len(table) - len(kept)} of {len(table)} above)"
            )
        return "\n".join(lines)


def _band_mark(inside: np.ndarray | None, i: int) -> str:
    if inside is None:
        return ""
    return "in band  " if inside[i] else "above    "


def _net_force(model: mujoco.MjModel, data: mujoco.MjData, qpos, qvel) -> np.ndarray:
    """qfrc_inverse - qfrc_actuator at (qpos, qvel) with zero acceleration."""
    data.qpos[:] = qpos
    data.qvel[:] = qvel
    data.qacc[:] = 0.0
    mujoco.mj_inverse(model, data)
    mujoco.mj_fwdActuation(model, data)
    return data.qfrc_inverse - data.qfrc_actuator


def mass_damping_stiffness(
    model: mujoco.MjModel, data: mujoco.MjData | None = None, *, eps: float = 1e-7
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, C, K) of the linearised equations of motion at ``data`` (default: equilibrium).

    Notes
    -----
    With f(q, v) = qfrc_inverse(q, v, a = 0) - qfrc_actuator = c(q, v) - f_passive(q, v)
    (bias, springs, dampers, gravity, actuators at the current ctrl), the linearised
    motion is M dq'' + C dq' + K dq = 0 with C = df/dv, K = df/dq by centred differences
    (step ``eps``) and M = ``mj_fullM``. Centred, because the stack tendons' length is
    quadratic in the payload's lateral motion: a one-sided difference (as in
    ``mjd_inverseFD``) leaves a spurious, asymmetric 3 k eps / L = 750 N/m coupling.
    K includes the gravity (geometric) stiffness. ``data`` is not modified.
    """
    base = equilibrium_state(model) if data is None else data
    work = mujoco.MjData(model)
    work.ctrl[:] = base.ctrl
    work.act[:] = base.act
    nv = model.nv
    q0, v0 = base.qpos.copy(), base.qvel.copy()
    stiff = np.zeros((nv, nv))
    damp = np.zeros((nv, nv))
    for i in range(nv):
        dq = np.zeros(nv)
        dq[i] = eps
        qp, qm = q0.copy(), q0.copy()
        mujoco.mj_integratePos(model, qp, dq, 1.0)
        mujoco.mj_integratePos(model, qm, -dq, 1.0)
        stiff[:, i] = (_net_force(model, work, qp, v0) - _net_force(model, work, qm, v0)) / (
            2 * eps
        )
        vp, vm = v0.copy(), v0.copy()
        vp[i] += eps
        vm[i] -= eps
        damp[:, i] = (_net_force(model, work, q0, vp) - _net_force(model, work, q0, vm)) / (
            2 * eps
        )
    work.qpos[:] = q0
    work.qvel[:] = v0
    mujoco.mj_forward(model, work)
    mass = np.zeros((nv, nv))
    mujoco.mj_fullM(model, work, mass)
    return mass, damp, stiff


def _owner(model: mujoco.MjModel, body: int) -> int:
    """The nearest ancestor of ``body`` (itself included) that has joints, or -1."""
    while body > 0:
        if model.body_dofnum[body] > 0:
            return body
        body = int(model.body_parentid[body])
    return -1


def _energy_shares(
    model: mujoco.MjModel, data: mujoco.MjData, shapes: np.ndarray
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Kinetic-energy share per body and direction of each (complex) mode shape column.

    Bodies without joints of their own (the pedestal on the table, the roving sensor on
    its mount) count towards the body that carries them, so a mode reads "table x" rather
    than "pedestal x". Directions are world axes at the body's centre of mass (body frames
    are aligned with the world at equilibrium, up to micro-radians).
    """
    owners: dict[int, np.ndarray] = {}
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    for b in range(1, model.nbody):
        owner = _owner(model, b)
        if owner < 0:
            continue
        mujoco.mj_jacBodyCom(model, data, jacp, jacr, b)
        rot = data.ximat[b].reshape(3, 3)
        v = jacp @ shapes
        # Angular velocity in the body's principal frame, where its inertia is diagonal.
        w = rot.T @ (jacr @ shapes)
        energy = np.vstack(
            [model.body_mass[b] * np.abs(v) ** 2, model.body_inertia[b][:, None] * np.abs(w) ** 2]
        )
        owners[owner] = owners.get(owner, 0.0) + energy
    names: list[str] = []
    rows: list[np.ndarray] = []
    for owner in sorted(owners):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, owner)
        names.extend(f"{name} {d}" for d in DOF_LABELS)
        rows.append(owners[owner])
    energy = np.vstack(rows).T
    return energy / energy.sum(axis=1, keepdims=True), tuple(names)


def modes(model: mujoco.MjModel, data: mujoco.MjData | None = None) -> ModalTable:
    """Modal table of ``model`` linearised at ``data`` (default: loaded static equilibrium).

    Parameters
    ----------
    model : mujoco.MjModel
        A model from :func:`cvip_sim.sim.model.build_model` (or any model with scalar joints).
    data : mujoco.MjData, optional
        Linearisation point; default :func:`cvip_sim.sim.model.equilibrium_state`.

    Returns
    -------
    ModalTable

    Notes
    -----
    Continuous: the eigenvalues s of [[0, I], [-M^-1 K, -M^-1 C]] with Im s > 0; natural
    frequency |s| / 2 pi, damping ratio -Re s / |s|. Discrete: eigenvalues z of the
    transition matrix A at the physics timestep dt, mapped by s = log(z) / dt and matched
    one to one to the continuous modes by least total distance (Hungarian assignment). A
    real integrator warps the frequencies; MuJoCo's semi-implicit Euler warps a mode at
    omega by about +(omega dt)^2 / 24 (sin(omega_d dt / 2) = omega dt / 2).
    """
    work = equilibrium_state(model) if data is None else data
    if model.nq != model.nv:
        raise ValueError("modes() needs scalar joints only (nq == nv); free/ball joints found")
    nv = model.nv
    m, c, k = mass_damping_stiffness(model, work)
    state = np.block(
        [[np.zeros((nv, nv)), np.eye(nv)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]]
    )
    lam, vec = np.linalg.eig(state)
    keep = lam.imag > 0
    if np.count_nonzero(keep) != nv:
        raise ValueError(
            f"expected {nv} oscillating modes, found {np.count_nonzero(keep)} (a rigid-body "
            "or overdamped mode: is every joint suspended?)"
        )
    lam, vec = lam[keep], vec[:nv, keep]
    order = np.argsort(np.abs(lam))
    lam, vec = lam[order], vec[:, order]
    shares, names = _energy_shares(model, work, vec)
    labels = tuple(names[i] for i in np.argmax(shares, axis=1))

    dt = float(model.opt.timestep)
    a, _, _, _ = physics_jacobians(model, work)
    z = np.linalg.eigvals(a)
    z = z[z.imag > 0]
    s_d = np.log(z.astype(complex)) / dt
    cost = np.abs(s_d[None, :] - lam[:, None])
    rows, cols = linear_sum_assignment(cost)
    f_d = np.full(nv, np.nan)
    zeta_d = np.full(nv, np.nan)
    f_d[rows] = np.abs(s_d[cols]) / (2 * np.pi)
    zeta_d[rows] = -s_d[cols].real / np.abs(s_d[cols])
    return ModalTable(
        frequencies_hz=np.abs(lam) / (2 * np.pi),
        damping_ratios=-lam.real / np.abs(lam),
        labels=labels,
        energy_shares=shares,
        share_names=names,
        timestep=dt,
        discrete_frequencies_hz=f_d,
        discrete_damping_ratios=zeta_d,
    )
