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
    p_shown = p0 + magnification * (p - p0)
    # Quaternion algebra in numpy: scipy's Rotation composition costs ~4 us per rotation,
    # which made a 60 s, 15-body trajectory take seconds.
    dq = _qmul(q, _qconj(q0))
    rotvec = _qlog(dq)
    shown = _qmul(_qexp(magnification * rotvec), np.broadcast_to(q0, q.shape))
    shown *= np.where(shown[..., :1] < 0, -1.0, 1.0)
    return p_shown, np.concatenate([shown[..., 1:], shown[..., :1]], axis=-1)


def _qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of scalar-first quaternions, broadcast over leading axes."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    v = aw * bv + bw * av + np.cross(av, bv)
    return np.concatenate([w, v], axis=-1)


def _qlog(q: np.ndarray) -> np.ndarray:
    """Rotation vector of unit quaternions (angle in [0, pi])."""
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    w, v = q[..., 0], q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    # angle / s -> 2 / w as s -> 0 (w -> 1): no division by zero for the rest pose
    factor = np.divide(angle, s, out=2.0 / np.maximum(w, 1e-300), where=s > 1e-12)
    return factor[..., None] * v


def _qexp(r: np.ndarray) -> np.ndarray:
    """Unit quaternion of rotation vectors ``r``."""
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    # sin(theta/2) / theta = sinc(theta / 2 pi) / 2, smooth at theta = 0
    return np.concatenate([np.cos(theta / 2), 0.5 * np.sinc(theta / (2 * np.pi)) * r], axis=-1)
