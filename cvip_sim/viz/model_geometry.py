"""Read the drawable geometry of a compiled MuJoCo model into plain arrays.

The recorder draws every body with rerun primitives. This module does the MuJoCo side
only: it groups the geoms and sites of each body by primitive kind and converts MuJoCo's
size conventions into the ones rerun's archetypes take, so that the recorder can log each
group with one call and tests can check the conversion without a recording.

MuJoCo conventions (``mjModel`` documentation, "geom_size"): a box's size is its three
half-sizes; a sphere's is its radius; an ellipsoid's its three semi-axes; a cylinder's and
a capsule's are ``(radius, half-length)`` with the axis along the geom's local z; a plane's
are its two half-extents (0 means infinite). ``geom_pos``/``geom_quat`` and
``site_pos``/``site_quat`` are relative to the body frame (not its inertial frame), and
quaternions are scalar-first ``(w, x, y, z)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

#: MuJoCo's default geom colour; a geom with a material and this colour takes the
#: material's colour (the rule MuJoCo's own renderer applies).
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0])

#: Half-extent used for infinite planes (size 0), in metres.
INFINITE_PLANE_HALF_EXTENT = 1.0

_KIND_OF_TYPE = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
    int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
}

#: Primitive kinds, in the order they are logged.
KINDS: tuple[str, ...] = ("box", "ellipsoid", "cylinder", "capsule", "plane", "mesh")


def wxyz_to_xyzw(quat: np.ndarray) -> np.ndarray:
    """Reorder scalar-first quaternions (MuJoCo) to scalar-last ones (rerun, scipy default)."""
    quat = np.asarray(quat, dtype=float)
    return np.concatenate([quat[..., 1:], quat[..., :1]], axis=-1)


@dataclass(frozen=True)
class GeomGroup:
    """All geoms of one kind on one body, in rerun's conventions.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    geom_ids : ndarray of int, shape (k,)
        MuJoCo geom ids.
    names : tuple of str
        Geom names (``geom<id>`` for unnamed geoms).
    centers : ndarray, shape (k, 3)
        Primitive origins in the body frame. For capsules this is the centre of the
        lower end cap (rerun's capsule runs from its origin along +z); for all other
        kinds it is the geom centre.
    quats_xyzw : ndarray, shape (k, 4)
        Orientation of each primitive in the body frame, scalar-last.
    dims : ndarray, shape (k, 3)
        ``half_sizes`` for boxes, ellipsoids and planes; ``(length, radius, 0)`` for
        cylinders and capsules (full length, as rerun takes it); zeros for meshes.
    rgba : ndarray, shape (k, 4)
        Colours in 0..1.
    mesh_ids : ndarray of int, shape (k,)
        ``geom_dataid`` (the mesh id) for meshes, -1 otherwise.
    """

    kind: str
    geom_ids: np.ndarray
    names: tuple[str, ...]
    centers: np.ndarray
    quats_xyzw: np.ndarray
    dims: np.ndarray
    rgba: np.ndarray
    mesh_ids: np.ndarray


@dataclass(frozen=True)
class SiteInfo:
    """The sites of one body: names, positions in the body frame and colours."""

    site_ids: np.ndarray
    names: tuple[str, ...]
    positions: np.ndarray
    rgba: np.ndarray


@dataclass(frozen=True)
class BodyGeometry:
    """Everything drawable attached to one body.

    Attributes
    ----------
    body_id : int
    name : str
        Body name (``body<id>`` for unnamed bodies; ``world`` for body 0).
    groups : tuple of GeomGroup
        Non-empty groups, in :data:`KINDS` order.
    sites : SiteInfo
        May hold zero sites.
    skipped : tuple of str
        Geoms that cannot be drawn with rerun primitives (height fields, SDFs) or are
        fully transparent (alpha 0), as ``"name (reason)"``.
    """

    body_id: int
    name: str
    groups: tuple[GeomGroup, ...]
    sites: SiteInfo
    skipped: tuple[str, ...]


def body_name(model: mujoco.MjModel, body_id: int) -> str:
    """Return the name of body ``body_id`` with a stable fallback for unnamed bodies."""
    name = model.body(body_id).name
    if body_id == 0:
        return name or "world"
    return name or f"body{body_id}"


def _geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    rgba = np.array(model.geom_rgba[geom_id], dtype=float)
    matid = int(model.geom_matid[geom_id])
    if matid >= 0 and np.array_equal(rgba, _DEFAULT_GEOM_RGBA):
        rgba = np.array(model.mat_rgba[matid], dtype=float)
    return rgba


def _geom_dims(kind: str, size: np.ndarray) -> np.ndarray:
    if kind == "box":
        return size.copy()
    if kind == "ellipsoid":
        return size.copy()
    if kind in ("cylinder", "capsule"):
        return np.array([2.0 * size[1], size[0], 0.0])
    if kind == "plane":
        hx = size[0] if size[0] > 0 else INFINITE_PLANE_HALF_EXTENT
        hy = size[1] if size[1] > 0 else INFINITE_PLANE_HALF_EXTENT
        return np.array([hx, hy, 0.0])
    return np.zeros(3)


def model_geometry(model: mujoco.MjModel) -> tuple[BodyGeometry, ...]:
    """Group the geoms and sites of ``model`` by body and primitive kind.

    Parameters
    ----------
    model : mujoco.MjModel
        A compiled model.

    Returns
    -------
    tuple of BodyGeometry
        One entry per body, indexed by body id (entry 0 is the world body).

    Raises
    ------
    TypeError
        If ``model`` is not an ``MjModel``.

    Notes
    -----
    Spheres are drawn as ellipsoids with three equal semi-axes. A capsule of half-length
    ``h`` along its local z, centred at ``p`` with rotation ``R``, is drawn from
    ``p - R e_z h`` along +z for ``2 h`` (rerun's capsule starts at its origin).
    """
    if not isinstance(model, mujoco.MjModel):
        raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
    geom_by_body: list[list[int]] = [[] for _ in range(model.nbody)]
    for g in range(model.ngeom):
        geom_by_body[int(model.geom_bodyid[g])].append(g)
    site_by_body: list[list[int]] = [[] for _ in range(model.nbody)]
    for s in range(model.nsite):
        site_by_body[int(model.site_bodyid[s])].append(s)

    bodies = []
    for b in range(model.nbody):
        per_kind: dict[str, list[tuple]] = {k: [] for k in KINDS}
        skipped: list[str] = []
        for g in geom_by_body[b]:
            gname = model.geom(g).name or f"geom{g}"
            kind = _KIND_OF_TYPE.get(int(model.geom_type[g]))
            rgba = _geom_rgba(model, g)
            if kind is None:
                skipped.append(f"{gname} (type {mujoco.mjtGeom(int(model.geom_type[g])).name})")
                continue
            if rgba[3] == 0.0:
                skipped.append(f"{gname} (transparent)")
                continue
            size = np.array(model.geom_size[g], dtype=float)
            if int(model.geom_type[g]) == mujoco.mjtGeom.mjGEOM_SPHERE:
                size = np.full(3, size[0])  # MuJoCo stores only the radius
            quat_wxyz = np.array(model.geom_quat[g], dtype=float)
            center = np.array(model.geom_pos[g], dtype=float)
            if kind == "capsule":
                rot = np.zeros(9)
                mujoco.mju_quat2Mat(rot, quat_wxyz)
                center = center - rot.reshape(3, 3)[:, 2] * size[1]
            mesh_id = int(model.geom_dataid[g]) if kind == "mesh" else -1
            per_kind[kind].append(
                (g, gname, center, wxyz_to_xyzw(quat_wxyz), _geom_dims(kind, size), rgba, mesh_id)
            )
        groups = []
        for kind in KINDS:
            rows = per_kind[kind]
            if not rows:
                continue
            ids, names, centers, quats, dims, rgba, mesh_ids = zip(*rows, strict=True)
            groups.append(
                GeomGroup(
                    kind=kind,
                    geom_ids=np.array(ids, dtype=int),
                    names=tuple(names),
                    centers=np.array(centers),
                    quats_xyzw=np.array(quats),
                    dims=np.array(dims),
                    rgba=np.array(rgba),
                    mesh_ids=np.array(mesh_ids, dtype=int),
                )
            )
        sids = site_by_body[b]
        sites = SiteInfo(
            site_ids=np.array(sids, dtype=int),
            names=tuple(model.site(s).name or f"site{s}" for s in sids),
            positions=np.array(model.site_pos[sids], dtype=float).reshape(-1, 3),
            rgba=np.array(model.site_rgba[sids], dtype=float).reshape(-1, 4),
        )
        bodies.append(
            BodyGeometry(
                body_id=b,
                name=body_name(model, b),
                groups=tuple(groups),
                sites=sites,
                skipped=tuple(skipped),
            )
        )
    return tuple(bodies)


def mesh_arrays(model: mujoco.MjModel, mesh_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the vertices (V, 3) and triangle indices (F, 3) of mesh ``mesh_id``.

    The vertices are in the mesh frame MuJoCo compiled (already re-centred), which is the
    frame ``geom_pos``/``geom_quat`` of a mesh geom place in its body.
    """
    if not 0 <= mesh_id < model.nmesh:
        raise ValueError(f"mesh_id must be in [0, {model.nmesh}), got {mesh_id}")
    v0, nv = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    f0, nf = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
    verts = np.array(model.mesh_vert[v0 : v0 + nv], dtype=float)
    faces = np.array(model.mesh_face[f0 : f0 + nf], dtype=np.uint32)
    return verts, faces
