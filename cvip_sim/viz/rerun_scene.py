"""The 3D scene of a rerun recording: model geometry, magnified body poses, sensor sites.

Plain functions that :class:`cvip_sim.viz.recorder.Recorder` calls, and
:class:`ModelInfo`, what the recorder keeps of the model it logged. The series and
analysis entities are :mod:`cvip_sim.viz.rerun_signals`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import mujoco
import numpy as np
import rerun as rr

from cvip_sim.viz import layout
from cvip_sim.viz.model_geometry import BodyGeometry, mesh_arrays, model_geometry
from cvip_sim.viz.pose import magnify_poses, mean_pose
from cvip_sim.viz.rerun_signals import time_column

__all__ = [
    "ACTIVE_SITE_RGBA",
    "ACTIVE_SITE_SCALE",
    "ModelInfo",
    "RestLike",
    "checked_poses",
    "log_body_geometry",
    "log_scene",
    "rgba8",
    "send_poses",
    "send_site_styles",
]

#: Colour (RGBA, 0..255) and size factor of the active roving sensor.
ACTIVE_SITE_RGBA = np.array([255, 0, 200, 255], dtype=np.uint8)
ACTIVE_SITE_SCALE = 3.0

RestLike = Literal["first", "mean", "model"] | tuple[np.ndarray, np.ndarray]


def rgba8(rgba: np.ndarray) -> np.ndarray:
    """RGBA in 0..1 (MuJoCo) as 0..255 bytes (rerun)."""
    return np.round(np.clip(rgba, 0.0, 1.0) * 255).astype(np.uint8)


class ModelInfo:
    """What the recorder keeps of a logged model: names, rest pose, site styles."""

    def __init__(
        self,
        body_names: tuple[str, ...],
        rest_pos: np.ndarray,
        rest_quat: np.ndarray,
        sites: dict[str, tuple[str, np.ndarray]],
        skipped: tuple[str, ...],
        magnification: float,
        site_radius: float,
    ) -> None:
        self.body_names = body_names
        self.nbody = len(body_names)
        self.rest_pos = rest_pos
        self.rest_quat = rest_quat
        self.sites = sites
        self.skipped = skipped
        self.magnification = magnification
        self.site_radius = site_radius

    @classmethod
    def from_model(
        cls,
        model: mujoco.MjModel,
        bodies: tuple[BodyGeometry, ...],
        magnification: float,
        site_radius: float,
    ) -> ModelInfo:
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        names = tuple(b.name for b in bodies)
        if len(set(names)) != len(names):
            raise ValueError(f"body names must be unique to name entities, got {names}")
        sites: dict[str, tuple[str, np.ndarray]] = {}
        for b in bodies:
            for name, rgba in zip(b.sites.names, b.sites.rgba, strict=True):
                if name in sites:
                    raise ValueError(f"site names must be unique, {name!r} repeats")
                sites[name] = (b.name, rgba)
        skipped = tuple(f"{b.name}: {s}" for b in bodies for s in b.skipped)
        return cls(
            names,
            np.array(data.xpos),
            np.array(data.xquat),
            sites,
            skipped,
            magnification,
            site_radius,
        )

    def check_site(self, name: str) -> None:
        if name not in self.sites:
            raise KeyError(f"unknown site {name!r}; the model's sites are {sorted(self.sites)}")

    def summary(self) -> str:
        lines = [
            f"**Motion magnified x{self.magnification:g}** about the rest pose "
            "(position and rotation vector).",
            "",
            f"Bodies ({self.nbody - 1} moving): " + ", ".join(self.body_names[1:]),
            "",
            f"Sites: {len(self.sites)}; the active roving sensor is drawn magenta and "
            f"{ACTIVE_SITE_SCALE:g}x larger.",
        ]
        if self.skipped:
            lines += ["", "Not drawn: " + "; ".join(self.skipped)]
        return "\n".join(lines) + "\n"


def log_scene(
    stream: rr.RecordingStream,
    model: mujoco.MjModel,
    *,
    magnification: float,
    active_site: str | None,
    site_radius: float,
) -> ModelInfo:
    """Log the world frame, every body's geometry, the rest pose at time 0, the site
    styles (``active_site`` highlighted) and the ``model/summary`` document.

    The work of :meth:`cvip_sim.viz.recorder.Recorder.log_model`, whose parameters
    these are.

    Returns
    -------
    ModelInfo
        What later poses and site schedules are checked against.

    Raises
    ------
    KeyError
        If ``active_site`` is not a site of the model.
    ValueError
        On a non-positive ``magnification`` or ``site_radius``.
    """
    if not np.isfinite(magnification) or magnification <= 0:
        raise ValueError(f"magnification must be a finite number > 0, got {magnification}")
    if not np.isfinite(site_radius) or site_radius <= 0:
        raise ValueError(f"site_radius must be > 0, got {site_radius}")
    bodies = model_geometry(model)
    info = ModelInfo.from_model(model, bodies, float(magnification), float(site_radius))
    if active_site is not None:
        info.check_site(active_site)
    stream.log(layout.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for body in bodies:
        log_body_geometry(stream, model, body)
    send_poses(
        stream,
        info,
        np.zeros(1),
        info.rest_pos[None],
        info.rest_quat[None],
        rest=(info.rest_pos, info.rest_quat),
    )
    send_site_styles(stream, info, np.zeros(1), [active_site])
    stream.log(
        layout.SUMMARY,
        rr.TextDocument(info.summary(), media_type="text/markdown"),
        static=True,
    )
    return info


def log_body_geometry(
    stream: rr.RecordingStream, model: mujoco.MjModel, body: BodyGeometry
) -> None:
    """Log one body's primitives, meshes and site points as static entities."""
    s = stream
    for g in body.groups:
        path = layout.geom_path(body.name, g.kind)
        colors = rgba8(g.rgba)
        if g.kind in ("box", "plane"):
            arch = rr.Boxes3D(
                half_sizes=g.dims,
                centers=g.centers,
                quaternions=g.quats_xyzw,
                colors=colors,
                labels=list(g.names),
                fill_mode="solid",
            )
        elif g.kind == "ellipsoid":
            arch = rr.Ellipsoids3D(
                half_sizes=g.dims,
                centers=g.centers,
                quaternions=g.quats_xyzw,
                colors=colors,
                labels=list(g.names),
                fill_mode="solid",
            )
        elif g.kind == "cylinder":
            arch = rr.Cylinders3D(
                lengths=g.dims[:, 0],
                radii=g.dims[:, 1],
                centers=g.centers,
                quaternions=g.quats_xyzw,
                colors=colors,
                labels=list(g.names),
                fill_mode="solid",
            )
        elif g.kind == "capsule":
            arch = rr.Capsules3D(
                lengths=g.dims[:, 0],
                radii=g.dims[:, 1],
                translations=g.centers,
                quaternions=g.quats_xyzw,
                colors=colors,
                labels=list(g.names),
                fill_mode="solid",
            )
        else:  # mesh: one entity per geom, placed by its own static transform
            for i, name in enumerate(g.names):
                verts, faces = mesh_arrays(model, int(g.mesh_ids[i]))
                mpath = layout.mesh_path(body.name, name)
                s.log(
                    mpath,
                    rr.Transform3D(translation=g.centers[i], quaternion=g.quats_xyzw[i]),
                    static=True,
                )
                s.log(
                    mpath,
                    rr.Mesh3D(
                        vertex_positions=verts,
                        triangle_indices=faces,
                        albedo_factor=colors[i],
                    ),
                    static=True,
                )
            continue
        s.log(path, arch, static=True)
    sites = body.sites
    for i, name in enumerate(sites.names):
        s.log(
            layout.site_path(body.name, name),
            rr.Points3D.from_fields(positions=sites.positions[i : i + 1], labels=[name]),
            static=True,
        )


def checked_poses(
    info: ModelInfo,
    t: np.ndarray,
    body_pos: np.ndarray,
    body_quat: np.ndarray,
    rest: RestLike,
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Copies of the poses of :meth:`~cvip_sim.viz.recorder.Recorder.log_trajectory`,
    shape-checked against the model, and the rest pose that ``rest`` names.

    Raises
    ------
    ValueError
        On shapes that do not match ``t`` and the model, or an unknown ``rest``.
    """
    pos = np.array(body_pos, dtype=float, copy=True)
    quat = np.array(body_quat, dtype=float, copy=True)
    expect = (t.size, info.nbody)
    if pos.shape != (*expect, 3):
        raise ValueError(f"body_pos must have shape {(*expect, 3)}, got {pos.shape}")
    if quat.shape != (*expect, 4):
        raise ValueError(f"body_quat must have shape {(*expect, 4)}, got {quat.shape}")
    if isinstance(rest, str):
        if rest == "first":
            rest_pose = (pos[0], quat[0])
        elif rest == "mean":
            rest_pose = mean_pose(pos, quat)
        elif rest == "model":
            rest_pose = (info.rest_pos, info.rest_quat)
        else:
            raise ValueError(f"rest must be 'first', 'mean', 'model' or (pos, quat), got {rest!r}")
    elif isinstance(rest, tuple) and len(rest) == 2:
        rest_pose = (np.asarray(rest[0], dtype=float), np.asarray(rest[1], dtype=float))
    else:
        raise ValueError(f"rest must be 'first', 'mean', 'model' or (pos, quat), got {rest!r}")
    return pos, quat, rest_pose


def send_poses(
    stream: rr.RecordingStream,
    info: ModelInfo,
    t: np.ndarray,
    pos: np.ndarray,
    quat: np.ndarray,
    *,
    rest: tuple[np.ndarray, np.ndarray],
) -> None:
    """Send the magnified poses: one ``Transform3D`` column call per moving body."""
    shown_pos, shown_quat = magnify_poses(pos, quat, rest[0], rest[1], info.magnification)
    index = [time_column(t)]
    for b in range(1, info.nbody):
        stream.send_columns(
            layout.body_path(info.body_names[b]),
            indexes=index,
            columns=rr.Transform3D.columns(
                translation=shown_pos[:, b], quaternion=shown_quat[:, b]
            ),
        )


def send_site_styles(
    stream: rr.RecordingStream, info: ModelInfo, t: np.ndarray, active: Sequence[str | None]
) -> None:
    """Send every site's colour and radius over time, ``active[k]`` highlighted from
    ``t[k]`` on.

    Raises
    ------
    KeyError
        On a name that is not a site of the model.
    """
    for name in active:
        if name is not None:
            info.check_site(name)
    index = [time_column(t)]
    for site, (body, rgba) in info.sites.items():
        on = np.array([a == site for a in active])
        colors = np.where(on[:, None], ACTIVE_SITE_RGBA, rgba8(rgba))
        radii = np.where(on, ACTIVE_SITE_SCALE * info.site_radius, info.site_radius)
        stream.send_columns(
            layout.site_path(body, site),
            indexes=index,
            columns=rr.Points3D.columns(colors=colors.astype(np.uint8), radii=radii),
        )
