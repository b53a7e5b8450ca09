"""Magnify small rigid-body motions about a rest pose so they can be seen in 3D.

The platform moves by micrometres and microradians: drawn to scale nothing moves. The
displayed pose exaggerates the deviation from a rest pose by a factor ``m`` in both
translation and rotation, so the mode shapes stay recognisable.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def _check_poses(name_pos: str, pos: object, name_quat: str, quat: object):
    p = np.array(pos, dtype=float, copy=True)
    q = np.array(quat, dtype=float, copy=True)
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"{name_pos} must have shape (..., 3), got {p.shape}")
    if q.shape != (*p.shape[:-1], 4):
        raise ValueError(
            f"{name_quat} must have shape {(*p.shape[:-1], 4)} to match {name_pos}, got {q.shape}"
        )
    for name, arr in ((name_pos, p), (name_quat, q)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN or inf")
    norms = np.linalg.norm(q, axis=-1)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        worst = float(np.max(np.abs(norms - 1.0)))
        raise ValueError(f"{name_quat} must hold unit quaternions; largest |norm - 1| = {worst:g}")
    return p, q


def mean_pose(pos: np.ndarray, quat_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the time-average pose of trajectories of shape (T, nbody, 3) / (T, nbody, 4).

    Notes
    -----
    The position is the arithmetic mean. The rotation is the chordal L2 mean (the
    dominant eigenvector of ``sum q q^T``, Markley et al. 2007), which is sign-invariant
    and, for the small rotations recorded here, equals the mean rotation vector to first
    order.

    References
    ----------
    F. L. Markley, Y. Cheng, J. L. Crassidis, Y. Oshman, "Averaging quaternions",
    J. Guidance, Control, and Dynamics 30(4), 2007.
    """
    p, q = _check_poses("pos", pos, "quat_wxyz", quat_wxyz)
    if p.ndim != 3:
        raise ValueError(f"pos must have shape (T, nbody, 3), got {p.shape}")
    rest_q = np.empty(q.shape[1:])
    for b in range(q.shape[1]):
        rest_q[b] = (
            Rotation.from_quat(q[:, b], scalar_first=True).mean().as_quat(scalar_first=True)
        )
    return p.mean(axis=0), rest_q


def magnify_poses(
    pos: np.ndarray,
    quat_wxyz: np.ndarray,
    rest_pos: np.ndarray,
    rest_quat_wxyz: np.ndarray,
    magnification: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Exaggerate the deviation of poses from a rest pose.

    Parameters
    ----------
    pos : array_like, shape (..., nbody, 3)
        World positions of the body frames (MuJoCo ``xpos``).
    quat_wxyz : array_like, shape (..., nbody, 4)
        World orientations, scalar-first unit quaternions (MuJoCo ``xquat``).
    rest_pos : array_like, shape (nbody, 3)
    rest_quat_wxyz : array_like, shape (nbody, 4)
        The rest pose the deviation is measured from.
    magnification : float
        Factor ``m > 0``; 1 shows the true motion.

    Returns
    -------
    pos_shown : ndarray, shape (..., nbody, 3)
    quat_shown_xyzw : ndarray, shape (..., nbody, 4)
        Scalar-last (rerun's order), with non-negative scalar part.

    Raises
    ------
    ValueError
        On mismatched shapes, non-finite values, non-unit quaternions or ``m <= 0``.

    Notes
    -----
    With ``R`` the orientation and ``R_0`` the rest orientation, the world-frame
    increment ``dR = R R_0^{-1}`` has rotation vector ``r = log(dR)``; the displayed
    pose is

    .. math:: p_s = p_0 + m (p - p_0), \\qquad R_s = \\exp(m\\, r^\\wedge)\\, R_0 .

    For ``m |r| > pi`` the exaggerated rotation wraps around; with micro-radian motion
    that needs ``m`` above about 1e6.
    """
    if not np.isfinite(magnification) or magnification <= 0:
        raise ValueError(f"magnification must be a finite number > 0, got {magnification}")
    p, q = _check_poses("pos", pos, "quat_wxyz", quat_wxyz)
    p0, q0 = _check_poses("rest_pos", rest_pos, "rest_quat_wxyz", rest_quat_wxyz)
    if p0.ndim != 2 or p.shape[-2:] != p0.shape:
        raise ValueError(
            f"rest_pos must have shape {p.shape[-2:]} (nbody, 3) to match pos, got {p0.shape}"
        )
    lead = p.shape[:-2]
    nbody = p0.shape[0]
    p_shown = p0 + magnification * (p - p0)
    rot = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)
    rest = Rotation.from_quat(
        np.broadcast_to(q0, (*lead, nbody, 4)).reshape(-1, 4), scalar_first=True
    )
    rotvec = (rot * rest.inv()).as_rotvec()
    shown = Rotation.from_rotvec(magnification * rotvec) * rest
    quat_shown = shown.as_quat(canonical=True).reshape((*lead, nbody, 4))
    return p_shown, quat_shown
