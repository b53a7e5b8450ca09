"""Geometry of the 14 accelerometer mounts (thesis Figure 2-7, Eqs. 2-78 and 2-79).

Positions 1..7 lie on the shaker-table top, 8..14 on the top dummy mass of the payload.
Each grid has a centre mount (1 or 8) whose frame is the grid frame, and six rim mounts;
rim mount ``j`` of a grid with radius ``r`` and azimuth index ``i = j - 2`` (table) or
``i = j - 9`` (payload) sits at

    p_j = (-r cos a_i, -r sin a_i, 0),   a_i = i pi / 3,

in the centre-mount frame, rotated by ``a_i`` about z (Eq. 2-79 homogeneous matrix
``H_sj^s``), so that every rim x-axis points at the grid centre and every rim y-axis along
the negative azimuthal direction (the thesis remark under Eq. 2-91). The same convention is
used by :mod:`ident.rigid_body`, so datasets can carry this geometry to identification.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "MOUNT_POSITIONS",
    "MountGeometry",
    "mount_geometry",
    "mount_local_frame",
    "triad_rotation",
]

#: Valid mount positions.
MOUNT_POSITIONS: tuple[int, ...] = tuple(range(1, 15))


def _check_position(position: int) -> None:
    if isinstance(position, bool) or not isinstance(position, int | np.integer):
        raise TypeError(f"position must be an int in 1..14, got {position!r}")
    if position not in MOUNT_POSITIONS:
        raise ValueError(f"position must be one of 1..14, got {position}")


def mount_local_frame(position: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation of one mount in its grid's centre-mount frame (Eq. 2-79).

    Parameters
    ----------
    position : int
        Mount number 1..14.
    radius : float
        Rim radius of the mount's grid, m (``r_s`` on the table).

    Returns
    -------
    p : ndarray, shape (3,)
        Mount origin in the centre-mount frame.
    R : ndarray, shape (3, 3)
        Rotation from the mount frame to the centre-mount frame, ``R_sj^s``.

    Raises
    ------
    ValueError
        Position outside 1..14 or radius not > 0.
    """
    _check_position(position)
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a finite number > 0, got {radius!r}")
    centre = 1 if position <= 7 else 8
    if position == centre:
        return np.zeros(3), np.eye(3)
    a = (position - centre - 1) * np.pi / 3.0
    c, s = np.cos(a), np.sin(a)
    p = np.array([-radius * c, -radius * s, 0.0])
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return p, rot


@dataclass(frozen=True)
class MountGeometry:
    """Nominal (undeformed) frames of the 14 mounts.

    Attributes
    ----------
    positions : ndarray, shape (14, 3)
        Mount origins in the world frame (z up, sensor-plane centre of the table at 0), m.
    rotations : ndarray, shape (14, 3, 3)
        Mount frame to world rotations.
    local_positions : ndarray, shape (14, 3)
        Mount origins in their grid's centre-mount frame (Eq. 2-79), m.
    bodies : tuple of str
        Body that carries each mount: ``"table"`` (1..7) or ``"payload"`` (8..14).
    table_radius, payload_radius : float
        Rim radii of the two grids, m.
    payload_height : float
        World height of the payload sensor plane (mount 8), m.
    """

    positions: np.ndarray
    rotations: np.ndarray
    local_positions: np.ndarray
    bodies: tuple[str, ...]
    table_radius: float
    payload_radius: float
    payload_height: float

    def frame(self, position: int) -> tuple[np.ndarray, np.ndarray]:
        """World (position, rotation) of mount ``position`` (1..14)."""
        _check_position(position)
        return self.positions[position - 1].copy(), self.rotations[position - 1].copy()


def mount_geometry(
    table_radius: float, payload_radius: float, payload_height: float
) -> MountGeometry:
    """Frames of all 14 mounts for the given grid radii and payload sensor-plane height.

    Parameters
    ----------
    table_radius : float
        ``r_s`` of the table grid (positions 2..7), m.
    payload_radius : float
        Rim radius of the payload grid (positions 9..14), m.
    payload_height : float
        World z of the payload sensor plane (mount 8), m; the table plane is z = 0.

    Returns
    -------
    MountGeometry
    """
    if not np.isfinite(payload_height):
        raise ValueError(f"payload_height must be finite, got {payload_height!r}")
    pos = np.zeros((14, 3))
    rot = np.zeros((14, 3, 3))
    local = np.zeros((14, 3))
    bodies = []
    for j in MOUNT_POSITIONS:
        on_table = j <= 7
        p, r = mount_local_frame(j, table_radius if on_table else payload_radius)
        local[j - 1] = p
        pos[j - 1] = p + (0.0 if on_table else np.array([0.0, 0.0, payload_height]))
        rot[j - 1] = r
        bodies.append("table" if on_table else "payload")
    for a in (pos, rot, local):
        a.setflags(write=False)
    return MountGeometry(
        positions=pos,
        rotations=rot,
        local_positions=local,
        bodies=tuple(bodies),
        table_radius=float(table_radius),
        payload_radius=float(payload_radius),
        payload_height=float(payload_height),
    )


def triad_rotation(rotvec_deg) -> np.ndarray:
    """Rotation of a triad's measuring axes in its mount frame, from a rotation vector in deg.

    A misaligned triad reads ``R^T a_mount``; to first order in the angles its z element
    reads ``a_z + phi_y a_x - phi_x a_y`` (see ``AccelerometerParams.misalignment_deg``).
    """
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.radians(np.asarray(rotvec_deg, dtype=float))).as_matrix()
