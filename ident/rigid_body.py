"""From accelerometer-triad readings on a planar grid to 6-DOF rigid-body acceleration.

Thesis 2-2-8 (Eqs. 2-77 .. 2-102), Appendix A-3 (Lemmas 15-17) and Listing B.9
(``local2global.m``). The conversion is a static gain, so it applies equally to measured
data (:func:`triads_to_rigid_body`) and to the outputs of an identified model
(:func:`rigid_body_gain`, :func:`apply_output_gain`).

Conventions
-----------
Mount numbering follows thesis Figure 2-7: positions 1..7 on the shaker-table top
(1 in the centre), 8..14 on the top dummy mass of the payload (8 in the centre). Rim mount
``j`` sits at ``p_j = (-r cos a_j, -r sin a_j, 0)`` in the centre-mount frame and is
rotated by ``a_j`` about z (Eq. 2-79), with ``a_j = (j - 2) pi / 3`` on the table and
``a_j = (j - 9) pi / 3`` on the payload, so every rim x-axis points at the centre.

The 6-DOF acceleration vector is ordered ``[alpha_x, alpha_y, alpha_z, a_x, a_y, a_z]``
(:data:`DOF_NAMES`): angular first, as the thesis writes it (Eqs. 2-91 and 2-102), so the
matrices here are the thesis' matrices row for row. The simulator's ground truth, the
campaign datasets (:mod:`ident.campaign_format`) and the closed-loop records use the
same order.

Accelerometers read proper acceleration (an upright triad at rest reads +9.81 m/s^2 on
z). Gravity is the same vector at every mount, so it enters the linear acceleration only
and leaves the angular accelerations untouched.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import qr, solve_triangular

__all__ = [
    "DOF_NAMES",
    "DOF_UNITS",
    "GRID_POSITIONS",
    "MEASURABLE_NAMES",
    "MountFrames",
    "apply_output_gain",
    "height_transfer_gain",
    "measurable_gain",
    "measurable_to_rigid_body",
    "mount_frames",
    "rigid_body_gain",
    "rotate_to_centre",
    "transfer_to_height",
    "triads_to_rigid_body",
]

#: Names of the 6-DOF acceleration components, in the order every function here uses:
#: angular first, as thesis Eq. 2-102.
DOF_NAMES: tuple[str, ...] = ("alpha_x", "alpha_y", "alpha_z", "a_x", "a_y", "a_z")
#: SI units of :data:`DOF_NAMES`.
DOF_UNITS: tuple[str, ...] = ("rad/s^2",) * 3 + ("m/s^2",) * 3
#: The elements of ``y_s = vec(A(1:3, [1, 2, 4]))`` (Eq. 2-83), ``A`` the acceleration
#: matrix of Eq. 2-80: its first two columns and its translational column.
MEASURABLE_NAMES: tuple[str, ...] = ("A11", "A21", "A31", "A12", "A22", "A32", "a_x", "a_y", "a_z")
#: Mount positions of each sensor grid, centre mount first (thesis Figure 2-7).
GRID_POSITIONS: dict[str, tuple[int, ...]] = {
    "table": tuple(range(1, 8)),
    "payload": tuple(range(8, 15)),
}

# A grid counts as planar when every mount lies within this fraction of the grid size of
# the plane z = 0; MuJoCo site positions at equilibrium carry round-off of ~1e-12 m.
_PLANAR_RTOL = 1e-6
# Relative singular-value threshold below which the mount positions are called collinear.
_RANK_RTOL = 1e-8


def _rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class MountFrames:
    """Positions and orientations of a set of accelerometer-triad mounts.

    Parameters
    ----------
    positions : sequence of int
        Mount numbers (thesis Figure 2-7), unique.
    origins : array_like, shape (K, 3)
        Mount origins ``p_j`` in the reference frame, m (Eq. 2-79).
    rotations : array_like, shape (K, 3, 3)
        Rotations ``R_j`` from the mount frame to the reference frame (Eq. 2-78): a
        reading ``r`` in the mount frame is ``R_j @ r`` in the reference frame.

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values, repeated positions or a rotation that is not
        proper orthogonal (to 1e-9).
    """

    positions: tuple[int, ...]
    origins: np.ndarray
    rotations: np.ndarray

    def __post_init__(self) -> None:
        positions = tuple(int(p) for p in self.positions)
        if len(set(positions)) != len(positions):
            raise ValueError(f"positions must be unique, got {positions}")
        k = len(positions)
        origins = np.array(self.origins, dtype=float, copy=True)
        rotations = np.array(self.rotations, dtype=float, copy=True)
        if origins.shape != (k, 3):
            raise ValueError(f"origins must have shape ({k}, 3), got {origins.shape}")
        if rotations.shape != (k, 3, 3):
            raise ValueError(f"rotations must have shape ({k}, 3, 3), got {rotations.shape}")
        if not (np.all(np.isfinite(origins)) and np.all(np.isfinite(rotations))):
            raise ValueError("origins and rotations must be finite")
        for pos, rot in zip(positions, rotations, strict=True):
            if np.max(np.abs(rot.T @ rot - np.eye(3))) > 1e-9 or np.linalg.det(rot) < 0:
                raise ValueError(f"rotations for position {pos} is not a proper rotation")
        origins.setflags(write=False)
        rotations.setflags(write=False)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "origins", origins)
        object.__setattr__(self, "rotations", rotations)

    @property
    def n_triads(self) -> int:
        """Number of mounts ``K``."""
        return len(self.positions)

    def index(self, position: int) -> int:
        """Row of ``position`` in :attr:`origins` / :attr:`rotations`."""
        try:
            return self.positions.index(int(position))
        except ValueError:
            raise KeyError(f"position {position} is not among {self.positions}") from None

    def select(self, positions: Sequence[int]) -> MountFrames:
        """Return the mounts ``positions`` (in that order).

        Raises
        ------
        KeyError
            If a position is not in this set.
        """
        rows = [self.index(p) for p in positions]
        return MountFrames(tuple(positions), self.origins[rows], self.rotations[rows])

    def relative_to(self, position: int) -> MountFrames:
        """Express every mount in the frame of mount ``position`` (Eq. 2-77's ``Psi_s``).

        With frames given in a world frame (e.g. the simulator's sites), this gives the
        grid-centre frames the conversion expects:
        ``p'_j = R_c^T (p_j - p_c)``, ``R'_j = R_c^T R_j``.
        """
        i = self.index(position)
        rc = self.rotations[i]
        origins = (self.origins - self.origins[i]) @ rc
        rotations = np.einsum("ba,kbc->kac", rc, self.rotations)
        return MountFrames(self.positions, origins, rotations)


def mount_frames(radius: float, grid: str = "table") -> MountFrames:
    """Mount frames of one sensor grid in its centre-mount frame (thesis Eq. 2-79).

    Parameters
    ----------
    radius : float
        Centre-to-rim distance, m (``r_s`` for the table, ``r_p`` for the payload).
    grid : {"table", "payload"}
        ``"table"`` gives positions 1..7, ``"payload"`` positions 8..14.

    Returns
    -------
    MountFrames
        Centre mount at the origin with identity rotation; rim mount ``j`` at
        ``(-r c_j, -r s_j, 0)`` rotated by ``a_j`` about z.

    Raises
    ------
    ValueError
        If ``radius`` is not a positive finite number or ``grid`` is unknown.

    Notes
    -----
    The homogeneous transformation of Eq. 2-79 is

    .. math:: H_{sj}^s = \\begin{bmatrix} c_j & -s_j & 0 & -r c_j \\\\
              s_j & c_j & 0 & -r s_j \\\\ 0 & 0 & 1 & 0 \\\\ 0 & 0 & 0 & 1\\end{bmatrix},
              \\quad c_j = \\cos a_j,\\ s_j = \\sin a_j.
    """
    if grid not in GRID_POSITIONS:
        raise ValueError(f"grid must be one of {sorted(GRID_POSITIONS)}, got {grid!r}")
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive number of metres, got {radius}")
    positions = GRID_POSITIONS[grid]
    angles = np.concatenate([[0.0], np.arange(6) * np.pi / 3])
    origins = np.zeros((7, 3))
    origins[1:, 0] = -radius * np.cos(angles[1:])
    origins[1:, 1] = -radius * np.sin(angles[1:])
    rotations = np.stack([_rotation_z(a) for a in angles])
    return MountFrames(positions, origins, rotations)


def _readings(name: str, value: Any, k: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3 * k:
        raise ValueError(
            f"{name} must have shape (..., {3 * k}) for {k} triads, got {np.shape(value)}"
        )
    return arr


def rotate_to_centre(readings: Any, frames: MountFrames) -> np.ndarray:
    """Rotate stacked triad readings into the reference frame (thesis Eq. 2-78).

    Parameters
    ----------
    readings : array_like, shape (..., 3K)
        Readings ``[x_1, y_1, z_1, x_2, ...]`` of the mounts in ``frames``, each in its own
        mount frame.
    frames : MountFrames
        The K mounts, in the order of the readings.

    Returns
    -------
    ndarray, shape (..., 3K)
        ``R_sV y_sensors`` with ``R_sV = blkdiag(R_1, ..., R_K)`` (Eq. 2-83).

    Raises
    ------
    ValueError
        If the last axis is not ``3K`` long.
    """
    arr = _readings("readings", readings, frames.n_triads)
    triads = arr.reshape(*arr.shape[:-1], frames.n_triads, 3)
    return np.einsum("kab,...kb->...ka", frames.rotations, triads).reshape(arr.shape)


def _check_planar(frames: MountFrames) -> None:
    scale = max(float(np.max(np.abs(frames.origins[:, :2]))), np.finfo(float).tiny)
    off = np.abs(frames.origins[:, 2])
    if np.any(off > _PLANAR_RTOL * scale):
        bad = [p for p, z in zip(frames.positions, off, strict=True) if z > _PLANAR_RTOL * scale]
        raise ValueError(
            f"mounts {bad} are not in the plane z = 0 of the reference frame; the "
            "conversion of thesis 2-2-8 needs a planar grid (use MountFrames.relative_to)"
        )


def measurable_gain(frames: MountFrames) -> np.ndarray:
    """Least-squares gain from triad readings to the measurable acceleration-matrix entries.

    Parameters
    ----------
    frames : MountFrames
        Three or more mounts in the plane ``z = 0`` of the reference frame, not all on
        one line.

    Returns
    -------
    W : ndarray, shape (9, 3K)
        ``y_s_hat = W @ y_sensors`` with ``y_s = vec(A(1:3, [1, 2, 4]))``
        (:data:`MEASURABLE_NAMES`).

    Raises
    ------
    ValueError
        If the mounts are not coplanar with the reference frame's xy-plane, or if they are
        collinear (fewer than three non-collinear positions): the message names them.

    Notes
    -----
    Rotating each reading into the reference frame (Eq. 2-78) gives, for a rigid body with
    acceleration matrix ``A`` (Eq. 2-80) and mounts at ``(x_j, y_j, 0)``,

    .. math:: R_j \\ddot p_j = A(1{:}3, [1, 2, 4]) \\, [x_j, y_j, 1]^\\top ,

    so the third column of ``A`` is invisible to a planar grid (Eq. 2-81) and
    ``R_sV y_sensors = (\\Lambda^\\top \\otimes I_3) y_s`` (Eq. 2-83) with
    ``\\Lambda = [[x_j], [y_j], [1]]``. The least-squares estimate is
    ``W = ((\\Lambda^\\top)^\\dagger \\otimes I_3) R_sV`` (Eq. 2-84, Lemma 8). The
    pseudo-inverse is taken through a QR factorisation of ``\\Lambda^\\top`` and a
    triangular solve, so any well-posed subset of mounts is handled; for the full
    seven-mount grid it equals the closed form ``diag(-2/(6 r), -2/(6 r), 1/7) C`` of
    Lemma 15/16 and Listing B.9.

    With noise-free rigid-body readings the estimate is exact for every well-posed subset;
    with noisy readings a subset averages fewer sensors.

    References
    ----------
    Thesis Eqs. (2-77)-(2-84), Lemmas 15-16, Listing B.9 (``local2global.m``).
    """
    if frames.n_triads < 3:
        raise ValueError(
            f"positions {frames.positions}: at least 3 triads are needed to resolve the "
            f"rigid-body acceleration, got {frames.n_triads}"
        )
    _check_planar(frames)
    lam_t = np.column_stack([frames.origins[:, 0], frames.origins[:, 1], np.ones(frames.n_triads)])
    # Scale the length columns to the grid size so the rank test does not depend on units.
    scale = max(float(np.max(np.abs(lam_t[:, :2]))), np.finfo(float).tiny)
    scaled = lam_t / np.array([scale, scale, 1.0])
    sv = np.linalg.svd(scaled, compute_uv=False)
    if sv[-1] <= _RANK_RTOL * sv[0]:
        raise ValueError(
            f"positions {frames.positions} are collinear: a planar grid needs at least three "
            "mounts not on one line to resolve the angular accelerations (Eq. 2-83 is "
            "rank-deficient)"
        )
    q, r = qr(scaled, mode="economic")
    pinv_scaled = solve_triangular(r, q.T)
    pinv = pinv_scaled / np.array([scale, scale, 1.0])[:, None]
    r_v = np.zeros((3 * frames.n_triads, 3 * frames.n_triads))
    for k, rot in enumerate(frames.rotations):
        r_v[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = rot
    return np.kron(pinv, np.eye(3)) @ r_v


def measurable_to_rigid_body(height: float = 0.0) -> np.ndarray:
    """Gain from ``y_s`` to the 6-DOF acceleration at height ``h`` on the grid axis.

    Parameters
    ----------
    height : float
        Height of the point above the sensor plane along the centre mount's z-axis, m
        (``h_st^s`` of Eq. 2-92; negative below the plane).

    Returns
    -------
    S : ndarray, shape (6, 9)
        ``[alpha_x, alpha_y, alpha_z, a_x, a_y, a_z] ~= S @ y_s`` (the matrix of Eq. 2-102).

    Notes
    -----
    With ``y_s`` numbered 1..9 as in the thesis (Eqs. 2-85 .. 2-101):

    =============  ==========================================
    ``alpha_x``    ``y_6``          (drops ``omega_y omega_z``)
    ``alpha_y``    ``-y_3``         (drops ``omega_x omega_z``)
    ``alpha_z``    ``(y_2 - y_4)/2``  (exact)
    ``a_x``        ``y_7 - h y_3``
    ``a_y``        ``y_8 - h y_6``
    ``a_z``        ``y_9 + h (y_1 + y_5)``
    =============  ==========================================

    The angular-acceleration rows hold when ``omega_z`` is negligible, the thesis'
    condition of Eqs. 2-85/2-86. The height shift (Eq. 2-93, Lemma 17) needs the third
    column of ``A``, which a planar grid cannot measure; with ``omega_z ~= 0`` it is
    rebuilt from measured entries as ``[-y_3, -y_6, y_1 + y_5]`` (Eqs. 2-94/2-95). The
    errors against exact kinematics are, to all orders,
    ``alpha_x: +omega_y omega_z``, ``alpha_y: -omega_x omega_z``,
    ``a_x: -2 h omega_x omega_z``, ``a_y: -2 h omega_y omega_z``, ``a_z: -2 h omega_z^2``.
    For ``h = 0`` the linear rows are exact.

    References
    ----------
    Thesis Eqs. (2-85)-(2-102), Lemma 17.
    """
    h = float(height)
    if not np.isfinite(h):
        raise ValueError(f"height must be a finite number of metres, got {height}")
    s = np.zeros((6, 9))
    s[0, 5] = 1.0  # alpha_x (2-96)
    s[1, 2] = -1.0  # alpha_y (2-97)
    s[2, 1], s[2, 3] = 0.5, -0.5  # alpha_z (2-98)
    s[3, 6], s[3, 2] = 1.0, -h  # a_x   (2-99)
    s[4, 7], s[4, 5] = 1.0, -h  # a_y   (2-100)
    s[5, 8], s[5, 0], s[5, 4] = 1.0, h, h  # a_z  (2-101)
    return s


def rigid_body_gain(frames: MountFrames, height: float = 0.0) -> np.ndarray:
    """Static gain ``T`` from stacked triad readings to 6-DOF acceleration (Eq. 2-102).

    Parameters
    ----------
    frames : MountFrames
        The mounts whose readings are stacked, in the reference (grid-centre) frame.
    height : float
        Height of the target point above the sensor plane on the centre axis, m.

    Returns
    -------
    T : ndarray, shape (6, 3K)
        ``acc = T @ y_sensors``. For a model ``G`` whose outputs are the stacked triads,
        ``T * G`` (python-control's gain-times-system) or :func:`apply_output_gain` gives
        the 6-DOF model.

    Raises
    ------
    ValueError
        As :func:`measurable_gain`, or for a non-finite height.

    Notes
    -----
    ``T = S(h) W`` with ``S`` from :func:`measurable_to_rigid_body` and ``W`` from
    :func:`measurable_gain`. For the full grid and ``h = 0`` the rows reproduce Eq. 2-91.
    """
    return measurable_to_rigid_body(height) @ measurable_gain(frames)


def triads_to_rigid_body(readings: Any, frames: MountFrames, height: float = 0.0) -> np.ndarray:
    """Apply :func:`rigid_body_gain` to data.

    Parameters
    ----------
    readings : array_like, shape (..., 3K)
        Stacked triad readings, e.g. (N samples, 3K channels).
    frames : MountFrames
        The mounts, in the order of the readings.
    height : float
        Height of the target point on the centre axis, m.

    Returns
    -------
    ndarray, shape (..., 6)
        ``[alpha_x, alpha_y, alpha_z, a_x, a_y, a_z]`` per sample (:data:`DOF_NAMES`).

    Raises
    ------
    ValueError
        If the last axis is not ``3K`` long, on NaN/inf, or as :func:`rigid_body_gain`.
    """
    arr = _readings("readings", readings, frames.n_triads)
    if not np.all(np.isfinite(arr)):
        raise ValueError("readings contain NaN or inf")
    return arr @ rigid_body_gain(frames, height).T


def height_transfer_gain(height: float) -> np.ndarray:
    """Gain moving a 6-DOF acceleration from a point to one ``height`` above it.

    Parameters
    ----------
    height : float
        Offset along the body z-axis, m.

    Returns
    -------
    ndarray, shape (6, 6)
        ``acc_P = G @ acc_O`` with ``a_P = a_O + alpha x r``, ``r = (0, 0, h)``;
        the angular acceleration is the same at every point of a rigid body.

    Notes
    -----
    This is Eq. 2-93 for a 6-DOF vector that carries no angular-velocity information:
    the centripetal term ``omega x (omega x r)`` is dropped, as the thesis drops the
    quadratic angular-velocity terms. :func:`measurable_to_rigid_body` keeps the
    ``h (y_1 + y_5)`` term of Eq. 2-101, which is of that same second order.
    """
    h = float(height)
    if not np.isfinite(h):
        raise ValueError(f"height must be a finite number of metres, got {height}")
    g = np.eye(6)
    g[3, 1] = h  # a_x += h alpha_y
    g[4, 0] = -h  # a_y -= h alpha_x
    return g


def transfer_to_height(acc: Any, height: float) -> np.ndarray:
    """Apply :func:`height_transfer_gain` to 6-DOF acceleration data of shape (..., 6)."""
    arr = np.asarray(acc, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 6:
        raise ValueError(f"acc must have shape (..., 6), got {np.shape(acc)}")
    return arr @ height_transfer_gain(height).T


def apply_output_gain(
    sys: Any,
    gain: Any,
    outputs: Sequence[str],
    names: Sequence[str] = DOF_NAMES,
) -> Any:
    """Replace a model's named outputs by a static combination of them.

    Parameters
    ----------
    sys : control.StateSpace
        Model with named outputs.
    gain : array_like, shape (p, len(outputs))
        E.g. :func:`rigid_body_gain`.
    outputs : sequence of str
        The outputs the gain acts on, in the order of its columns (the stacked triads).
    names : sequence of str
        Names of the ``p`` new outputs (default :data:`DOF_NAMES`).

    Returns
    -------
    control.StateSpace
        Same states, inputs and time base; outputs ``gain @ y[outputs]`` named ``names``.

    Raises
    ------
    KeyError
        If an output name is not in ``sys``.
    ValueError
        If the gain's shape does not match ``outputs`` and ``names``.
    """
    import control

    g = np.asarray(gain, dtype=float)
    if g.shape != (len(names), len(outputs)):
        raise ValueError(
            f"gain must have shape ({len(names)}, {len(outputs)}) for {len(names)} names and "
            f"{len(outputs)} outputs, got {g.shape}"
        )
    labels = list(sys.output_labels)
    missing = [o for o in outputs if o not in labels]
    if missing:
        raise KeyError(f"outputs {missing} are not outputs of the model ({labels})")
    rows = [labels.index(o) for o in outputs]
    c = g @ np.asarray(sys.C)[rows]
    d = g @ np.asarray(sys.D)[rows]
    return control.ss(
        sys.A, sys.B, c, d, sys.dt, inputs=list(sys.input_labels), outputs=list(names)
    )
