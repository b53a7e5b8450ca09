"""Figures of merit of linear loops: interconnection, poles, stability, dominant modes.

Discrete ``control.StateSpace`` models give the feedback interconnection with a
controller, its poles, a stability verdict and the frequency/damping of the modes that
dominate a chosen transfer path.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg

from cvip_sim.control.metrics._checks import _discrete

__all__ = [
    "ModeEstimate",
    "Stability",
    "dominant_modes",
    "feedback_interconnection",
    "pole_frequency_damping",
    "stability",
]


def feedback_interconnection(
    plant: control.StateSpace, controller: control.StateSpace
) -> control.StateSpace:
    """Close ``u = K y`` (positive feedback) around ``plant``, matching ports by name.

    Parameters
    ----------
    plant : control.StateSpace
        Discrete; its inputs include the controller's outputs and its outputs include the
        controller's inputs.
    controller : control.StateSpace
        Discrete with the same ``dt``; ``u = K y`` with no implied minus sign.

    Returns
    -------
    control.StateSpace
        State ``[x_plant; x_controller]``; inputs the plant inputs the controller does not
        drive (exogenous, e.g. the voice coils), outputs all plant outputs then the
        controller outputs (named ``"<name>"`` as the plant input they drive, prefixed with
        ``"cmd:"``).

    Raises
    ------
    KeyError
        A controller port that the plant does not have.
    ValueError
        Different sampling times, or an ill-posed loop (``I - D_K D_yu`` singular).

    Notes
    -----
    With ``y = C_y x + D_yw w + D_yu u`` and ``u = C_K x_K + D_K y``:
    ``u = M^{-1} (C_K x_K + D_K C_y x + D_K D_yw w)``, ``M = I - D_K D_yu``.
    """
    dt = _discrete(plant, "plant")
    dtk = _discrete(controller, "controller")
    if abs(dt - dtk) > 1e-12 * dt:
        raise ValueError(f"plant dt {dt} and controller dt {dtk} differ")
    p_in, p_out = list(plant.input_labels), list(plant.output_labels)
    k_in, k_out = list(controller.input_labels), list(controller.output_labels)
    missing = [nm for nm in k_out if nm not in p_in] + [nm for nm in k_in if nm not in p_out]
    if missing:
        raise KeyError(
            f"controller ports {missing} are not plant ports "
            f"(plant inputs {p_in}, outputs {p_out})"
        )
    iu = [p_in.index(nm) for nm in k_out]
    iw = [i for i in range(len(p_in)) if i not in iu]
    iy = [p_out.index(nm) for nm in k_in]
    a, b, c, d = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    ak, bk, ck, dk = (
        np.asarray(m, dtype=float)
        for m in (controller.A, controller.B, controller.C, controller.D)
    )
    n, nk = a.shape[0], ak.shape[0]
    # A static controller has empty A/B/C that numpy cannot reshape from size 0 with -1;
    # give them their shapes from the port counts.
    bk = bk.reshape(nk, len(k_in))
    ck = ck.reshape(len(k_out), nk)
    bu, bw = b[:, iu], b[:, iw]
    cy = c[iy]
    dyu, dyw = d[np.ix_(iy, iu)], d[np.ix_(iy, iw)]
    mm = np.eye(len(iu)) - dk @ dyu
    if np.linalg.cond(mm) > 1e12:
        raise ValueError("ill-posed feedback loop: I - D_K D_yu is singular")
    # u = Gx x + Gk xk + Gw w
    rhs = np.hstack([dk @ cy, ck, dk @ dyw])
    sol = np.linalg.solve(mm, rhs)
    gx, gk, gw = sol[:, :n], sol[:, n : n + nk], sol[:, n + nk :]
    # y as a map of the state and w (for the controller's update).
    yx, yk, yw = cy + dyu @ gx, dyu @ gk, dyw + dyu @ gw
    a_cl = np.block([[a + bu @ gx, bu @ gk], [bk @ yx, ak + bk @ yk]])
    b_cl = np.vstack([bw + bu @ gw, bk @ yw])
    c_all = np.vstack([np.hstack([c + d[:, iu] @ gx, d[:, iu] @ gk]), np.hstack([gx, gk])])
    d_all = np.vstack([d[:, iw] + d[:, iu] @ gw, gw])
    return control.ss(
        a_cl,
        b_cl,
        c_all,
        d_all,
        dt,
        inputs=[p_in[i] for i in iw],
        outputs=p_out + [f"cmd:{nm}" for nm in k_out],
    )


def pole_frequency_damping(poles: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequency (Hz) and damping ratio of discrete poles via ``s = log(z) / dt``.

    A pole at ``z = 0`` (a pure delay) gets ``inf`` Hz and damping 1; real negative
    poles map to Nyquist.
    """
    z = np.asarray(poles, dtype=complex)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0, got {dt!r}")
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) / dt
        wn = np.abs(s)
        zeta = np.where(wn > 0, -s.real / wn, 1.0)
    zeta = np.where(np.abs(z) == 0, 1.0, zeta)
    return wn / (2 * np.pi), zeta


@dataclass(frozen=True)
class Stability:
    """Stability verdict of a discrete closed loop.

    Attributes
    ----------
    stable : bool
        Every pole strictly inside the unit circle (radius below ``1 - tol``).
    spectral_radius : float
        Largest pole magnitude.
    worst_pole : complex
        The pole of largest magnitude.
    worst_frequency_hz, worst_damping : float
        Its frequency and damping ratio.
    unstable_poles : int
        Number of poles on or outside ``1 - tol``.
    """

    stable: bool
    spectral_radius: float
    worst_pole: complex
    worst_frequency_hz: float
    worst_damping: float
    unstable_poles: int


def stability(poles: np.ndarray, dt: float, *, tol: float = 1e-9) -> Stability:
    """Verdict from the poles of a discrete LTI loop (e.g. ``eig`` of the interconnection)."""
    z = np.asarray(poles, dtype=complex).ravel()
    if z.size == 0:
        return Stability(True, 0.0, 0j, 0.0, 1.0, 0)
    if not np.all(np.isfinite(z)):
        raise ValueError("poles contain NaN or inf")
    mag = np.abs(z)
    k = int(np.argmax(mag))
    f, zeta = pole_frequency_damping(z[k : k + 1], dt)
    n_bad = int(np.sum(mag >= 1.0 - tol))
    return Stability(
        stable=n_bad == 0,
        spectral_radius=float(mag[k]),
        worst_pole=complex(z[k]),
        worst_frequency_hz=float(f[0]),
        worst_damping=float(zeta[0]),
        unstable_poles=n_bad,
    )


@dataclass(frozen=True)
class ModeEstimate:
    """The mode that dominates a transfer path in one frequency band.

    Attributes
    ----------
    band : (float, float)
        The band searched, Hz.
    frequency_hz, damping : float
        Natural frequency and damping ratio of the dominant pole (nan if the band has none).
    pole : complex
    peak : float
        ``||R|| / (1 - |z|)``: the height of that pole's resonance term in the frequency
        response (``R`` the residue matrix of the path, Frobenius norm).
    """

    band: tuple[float, float]
    frequency_hz: float
    damping: float
    pole: complex
    peak: float


def dominant_modes(
    sys: control.StateSpace,
    bands: Sequence[tuple[float, float]],
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    cluster_tol: float = 1e-6,
) -> list[ModeEstimate]:
    """The pole with the largest resonance peak on a path, per frequency band.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete model (e.g. :func:`feedback_interconnection` of plant and controller).
    bands : sequence of (low, high)
        Frequency bands, Hz (e.g. around the passive piston and tilt modes).
    inputs, outputs : sequence of str, optional
        The path (default: all ports), e.g. voice coils to POI acceleration.
    cluster_tol : float
        Poles closer than this (absolute, in ``z``) are one cluster whose residues add.

    Returns
    -------
    list of ModeEstimate, one per band.

    Notes
    -----
    With ``A = V diag(z_i) V^{-1}`` (right and left eigenvectors ``v_i, w_i``,
    ``w_i^H v_i`` normalised to 1) the path's transfer function is
    ``D + sum_i R_i / (z - z_i)`` with ``R_i = C v_i w_i^H B``; near its resonance the term
    of a light pole peaks at about ``||R_i|| / (1 - |z_i|)``. Ranking the poles of a band by
    that number picks the mode that is *seen* on the path: a controller built on an
    internal model (IMC, the Wiener designs of thesis Eq. 3-9) keeps the plant's own
    poles in the closed loop but cancels them from the disturbance path, and it is the new
    dominant pole whose damping matters. Nearly repeated poles (the plant and its internal
    model) have ill-conditioned eigenvectors; their residues are summed per cluster, which
    is the well-conditioned quantity.
    """
    dt = _discrete(sys, "sys")
    ins = list(sys.input_labels) if inputs is None else list(inputs)
    outs = list(sys.output_labels) if outputs is None else list(outputs)
    p_in, p_out = list(sys.input_labels), list(sys.output_labels)
    for nm in ins:
        if nm not in p_in:
            raise KeyError(f"unknown input {nm!r}; inputs: {p_in}")
    for nm in outs:
        if nm not in p_out:
            raise KeyError(f"unknown output {nm!r}; outputs: {p_out}")
    for band in bands:
        if len(band) != 2 or not (0 <= band[0] < band[1]):
            raise ValueError(
                f"each band must be (low, high) Hz with 0 <= low < high, got {band!r}"
            )
    a = np.asarray(sys.A, dtype=float)
    b = np.asarray(sys.B, dtype=float)[:, [p_in.index(nm) for nm in ins]]
    c = np.asarray(sys.C, dtype=float)[[p_out.index(nm) for nm in outs]]
    z, w, v = linalg.eig(a, left=True, right=True)
    scale = np.einsum("ij,ij->j", w.conj(), v)
    cv = c @ v
    # Defective eigenvalues (the FIR delay chains at z = 0) have w^H v = 0; they lie
    # outside every band and get no residue.
    with np.errstate(divide="ignore", invalid="ignore"):
        wb = (w.conj().T @ b) / scale[:, None]
    freqs, zetas = pole_frequency_damping(z, dt)
    upper = z.imag >= 0
    out = []
    for band in bands:
        sel = np.flatnonzero(upper & (freqs >= band[0]) & (freqs <= band[1]))
        best = None
        done = np.zeros(z.size, dtype=bool)
        for i in sel:
            if done[i]:
                continue
            members = np.flatnonzero((np.abs(z - z[i]) < cluster_tol) & ~done)
            done[members] = True
            res = sum(np.outer(cv[:, j], wb[j]) for j in members)
            peak = float(np.linalg.norm(res) / max(1.0 - abs(z[i]), 1e-12))
            if best is None or peak > best[1]:
                best = (i, peak)
        if best is None:
            out.append(ModeEstimate(tuple(band), float("nan"), float("nan"), complex("nan"), 0.0))
        else:
            i, peak = best
            out.append(
                ModeEstimate(tuple(band), float(freqs[i]), float(zetas[i]), complex(z[i]), peak)
            )
    return out
