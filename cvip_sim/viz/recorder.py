"""Write a cvip-sim run to a rerun ``.rrd`` file: 3D motion, signals and analysis.

The recorder holds its own :class:`rerun.RecordingStream` (never rerun's global one), so
several recordings can be written side by side and nothing leaks between tests. Bulk
data goes through ``send_columns`` (one call per entity, not one ``log`` per sample).
Headless by default: the file is the product; a viewer can be spawned or served on
request.
"""

from __future__ import annotations

import os
import uuid
import weakref
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Literal

import mujoco
import numpy as np
import rerun as rr

from cvip_sim.viz import layout
from cvip_sim.viz.model_geometry import BodyGeometry, mesh_arrays, model_geometry
from cvip_sim.viz.pose import magnify_poses, mean_pose
from ident.experiment import RovingExperiment

#: Colour (RGBA, 0..255) and size factor of the active roving sensor.
ACTIVE_SITE_RGBA = np.array([255, 0, 200, 255], dtype=np.uint8)
ACTIVE_SITE_SCALE = 3.0
#: Colours of the singular values kept (model order) and discarded.
KEPT_RGBA = (31, 119, 180, 255)
DISCARDED_RGBA = (170, 170, 170, 255)

RestLike = Literal["first", "mean", "model"] | tuple[np.ndarray, np.ndarray]


def _times(name: str, value: object, *, nonnegative: bool = False) -> np.ndarray:
    t = np.array(value, dtype=float, copy=True)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name} contains NaN or inf")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise ValueError(f"{name} must be strictly increasing")
    if nonnegative and t[0] < 0:
        raise ValueError(f"{name} must be >= 0, got minimum {t[0]:g}")
    return t


def _matrix(name: str, value: object, rows: int, *, dtype: type = float) -> np.ndarray:
    v = np.array(value, dtype=dtype, copy=True)
    if v.ndim == 1:
        v = v[:, None]
    if v.ndim != 2 or v.shape[0] != rows or v.shape[1] == 0:
        raise ValueError(f"{name} must have shape ({rows}, channels) or ({rows},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        bad = np.argwhere(~np.isfinite(v))[0]
        raise ValueError(f"{name} contains NaN or inf (first at row {bad[0]}, column {bad[1]})")
    return v


def _labels(name: str, value: Sequence[str], count: int) -> tuple[str, ...]:
    if isinstance(value, str):
        raise TypeError(f"{name} must be a sequence of str, not a single str")
    labels = tuple(value)
    if len(labels) != count or not all(isinstance(s, str) for s in labels):
        raise ValueError(f"{name} must hold {count} strings, got {labels!r}")
    return labels


def _rgba8(rgba: np.ndarray) -> np.ndarray:
    return np.round(np.clip(rgba, 0.0, 1.0) * 255).astype(np.uint8)


def _time_column(seconds: np.ndarray) -> rr.TimeColumn:
    # rerun truncates float seconds to whole nanoseconds (0.004 - 2e-18 s -> 3999999 ns);
    # rounding here keeps sample times on their exact nanosecond grid.
    ns = np.round(seconds * 1e9).astype(np.int64).astype("timedelta64[ns]")
    return rr.TimeColumn(layout.TIME, duration=ns)


def _frequency_index(freqs: np.ndarray) -> np.ndarray:
    mhz = np.round(freqs * 1000.0).astype(np.int64)
    if np.any(np.diff(mhz) <= 0):
        raise ValueError(
            "freqs must be spaced by at least 1 mHz (the frequency timeline is in integer mHz)"
        )
    return mhz


class Recorder:
    """A rerun recording of one cvip-sim run, written atomically to an ``.rrd`` file.

    Parameters
    ----------
    path : str or Path or None
        Final ``.rrd`` path. Data goes to a temporary file in the same directory and is
        renamed on :meth:`close`; on an exception inside a ``with`` block the temporary
        file is removed and nothing appears under ``path``. ``None`` (only with ``spawn``
        or ``serve``) writes no file.
    app_id : str
        Rerun application id.
    spawn : bool
        Also start a native viewer process (``rerun.spawn``) and stream to it.
    serve : bool
        Also host a gRPC server on ``127.0.0.1:port`` that viewers connect to
        (``rerun rerun+http://127.0.0.1:<port>/proxy``); see :attr:`server_uri`.
    port : int
        Port of the spawned viewer or of the server.
    recording_id : str, optional
        Rerun recording id (random by default).

    Raises
    ------
    ValueError
        If ``path`` does not end in ``.rrd``, if neither a path nor a viewer is given, or
        if both ``spawn`` and ``serve`` are set (they would share the port).
    FileNotFoundError
        If the directory of ``path`` does not exist.

    Notes
    -----
    What goes where (entity paths in :mod:`cvip_sim.viz.layout`):

    ========================  =====================================================
    method                    logged as
    ========================  =====================================================
    ``log_model``             primitives per body, sites as points, rest pose at t=0
    ``log_trajectory``        ``Transform3D`` columns per body (magnified motion)
    ``log_active_site``       site colour/size over time (the roving sensor)
    ``log_series``            ``Scalars`` columns + ``SeriesLines`` names per group
    ``log_experiment``        a ``RovingExperiment`` as inputs/reference/roving series
    ``log_psd``               ``10 log10 S`` on the ``frequency_mHz`` timeline
    ``log_transmissibility``  ``20 log10 |T|`` on the ``frequency_mHz`` timeline
    ``log_singular_values``   ``BarChart`` of ``log10 sigma``, kept/discarded
    ``log_vaf_table``         markdown ``TextDocument``
    ========================  =====================================================

    Time-domain data share the ``time`` timeline (seconds, stored in whole
    nanoseconds). Rerun's time-series views plot against the active timeline, so PSDs
    and transmissibilities sit on their own ``frequency_mHz`` timeline: select it in the
    viewer's time panel to read the analysis tab (rerun issue 6828 asks for per-view
    timelines). Bar charts and text documents are static and always visible.

    Examples
    --------
    >>> with Recorder("run.rrd") as rec:                        # doctest: +SKIP
    ...     rec.log_model(model, magnification=1e4, active_site="mount_8")
    ...     rec.log_trajectory(t, xpos, xquat)
    ...     rec.log_series("inputs", t, u, ["pz_1"], ["V"])
    ...     rec.log_singular_values(sv, order=7)
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None,
        app_id: str = "cvip-sim",
        *,
        spawn: bool = False,
        serve: bool = False,
        port: int = 9876,
        recording_id: str | None = None,
    ) -> None:
        if spawn and serve:
            raise ValueError("spawn and serve are exclusive (both use port); choose one")
        if path is None and not (spawn or serve):
            raise ValueError("path is None: give an .rrd path, or spawn=True / serve=True")
        self._path: Path | None = None
        self._tmp: Path | None = None
        if path is not None:
            final = Path(path)
            if final.suffix != ".rrd":
                raise ValueError(f"path must end in .rrd, got {str(final)!r}")
            if not final.parent.is_dir():
                raise FileNotFoundError(f"directory of path does not exist: {final.parent}")
            self._path = final
            self._tmp = final.with_name(f".{final.name}.{uuid.uuid4().hex[:12]}.tmp")
        self._stream = rr.RecordingStream(app_id, recording_id=recording_id)
        self._server_uri: str | None = None
        self._closed = False
        self._series_meta: dict[str, tuple[tuple[str, ...], int]] = {}
        self._model: _ModelInfo | None = None
        # A recorder dropped without close() must not leave its temporary file behind.
        self._finalizer = weakref.finalize(self, _discard, self._stream, self._tmp)
        try:
            sinks: list = []
            if self._tmp is not None:
                sinks.append(rr.FileSink(self._tmp))
            if spawn:
                rr.spawn(port=port, connect=False, hide_welcome_screen=True)
                sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
            if serve:
                server = rr.GrpcServerSink(bind_ip="127.0.0.1", port=port)
                self._server_uri = server.uri
                sinks.append(server)
            self._stream.set_sinks(*sinks)
            if spawn or serve:
                # A live viewer gets a layout at once; the final one follows on close.
                self._stream.send_blueprint(layout.make_blueprint())
        except BaseException:
            self.abort()
            raise

    # ----------------------------------------------------------------- lifecycle
    @property
    def stream(self) -> rr.RecordingStream:
        """The underlying recording stream, for logging anything this class does not."""
        return self._stream

    @property
    def path(self) -> Path | None:
        """The final ``.rrd`` path (exists only after :meth:`close`)."""
        return self._path

    @property
    def server_uri(self) -> str | None:
        """URI of the hosted gRPC server when ``serve=True``."""
        return self._server_uri

    def close(self) -> None:
        """Send the final blueprint, flush, close the sinks and rename the file.

        The blueprint is sent here, once, so that its 3D view's title carries the
        magnification of the logged model; the file then holds exactly one blueprint
        store (two with a live viewer, the last one in effect).
        """
        if self._closed:
            return
        self._closed = True
        self._finalizer.detach()
        magnification = None if self._model is None else self._model.magnification
        try:
            self._stream.send_blueprint(layout.make_blueprint(magnification))
            self._stream.flush()
            self._stream.disconnect()
            if self._tmp is not None and self._path is not None:
                os.replace(self._tmp, self._path)
        except BaseException:
            _discard(self._stream, self._tmp)
            raise

    def abort(self) -> None:
        """Close the sinks and delete the temporary file; nothing is left at ``path``."""
        if self._closed:
            return
        self._closed = True
        self._finalizer.detach()
        _discard(self._stream, self._tmp)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the recorder is closed")

    # --------------------------------------------------------------------- model
    def log_model(
        self,
        model: mujoco.MjModel,
        *,
        magnification: float = 1000.0,
        active_site: str | None = None,
        site_radius: float = 0.004,
    ) -> None:
        """Log the model's geometry, its rest pose and its sensor sites.

        Parameters
        ----------
        model : mujoco.MjModel
            Boxes, spheres, ellipsoids, cylinders, capsules, planes and meshes are drawn
            under their body's entity; height fields and SDFs are listed as skipped in
            the ``model/summary`` document.
        magnification : float
            Factor applied by :meth:`log_trajectory` to the deviation from the rest pose
            (position and rotation vector); shown in the 3D view's title.
        active_site : str, optional
            Site of the roving sensor, highlighted from time 0 (see
            :meth:`log_active_site` for a schedule).
        site_radius : float
            Radius in metres of the points that mark sites.

        Raises
        ------
        RuntimeError
            If a model was already logged or the recorder is closed.
        KeyError
            If ``active_site`` is not a site of the model.
        ValueError
            On a non-positive ``magnification`` or ``site_radius``.

        Notes
        -----
        The rest pose (MuJoCo kinematics at ``qpos0``) is logged at time 0, so the model
        is drawn in place before any trajectory arrives.
        """
        self._check_open()
        if self._model is not None:
            raise RuntimeError("log_model was already called on this recorder")
        if not np.isfinite(magnification) or magnification <= 0:
            raise ValueError(f"magnification must be a finite number > 0, got {magnification}")
        if not np.isfinite(site_radius) or site_radius <= 0:
            raise ValueError(f"site_radius must be > 0, got {site_radius}")
        bodies = model_geometry(model)
        info = _ModelInfo.from_model(model, bodies, float(magnification), float(site_radius))
        if active_site is not None:
            info.check_site(active_site)
        s = self._stream
        s.log(layout.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for body in bodies:
            self._log_body_geometry(model, body)
        self._model = info
        self._send_poses(
            np.zeros(1),
            info.rest_pos[None],
            info.rest_quat[None],
            rest=(info.rest_pos, info.rest_quat),
        )
        self._send_site_styles(np.zeros(1), [active_site])
        s.log(
            layout.SUMMARY,
            rr.TextDocument(info.summary(), media_type="text/markdown"),
            static=True,
        )

    def _log_body_geometry(self, model: mujoco.MjModel, body: BodyGeometry) -> None:
        s = self._stream
        for g in body.groups:
            path = layout.geom_path(body.name, g.kind)
            colors = _rgba8(g.rgba)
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

    # ---------------------------------------------------------------- trajectory
    def log_trajectory(
        self,
        times: np.ndarray,
        body_pos: np.ndarray,
        body_quat: np.ndarray,
        *,
        rest: RestLike = "first",
    ) -> None:
        """Log body poses over time, magnified about a rest pose.

        Parameters
        ----------
        times : array_like, shape (T,)
            Seconds, strictly increasing.
        body_pos : array_like, shape (T, nbody, 3)
            World positions of every body frame, as MuJoCo's ``data.xpos`` (body 0,
            the world, included and ignored).
        body_quat : array_like, shape (T, nbody, 4)
            World orientations, scalar-first, as ``data.xquat``.
        rest : {"first", "mean", "model"} or (rest_pos, rest_quat)
            Pose the deviation is magnified from: the first sample (right when the run
            starts at equilibrium), the time average, the model's ``qpos0`` pose, or
            explicit arrays of shape (nbody, 3) and (nbody, 4).

        Raises
        ------
        RuntimeError
            If :meth:`log_model` was not called first.
        ValueError
            On shapes that do not match the model, non-finite values, non-unit
            quaternions or an unknown ``rest``.

        Notes
        -----
        Displayed pose (see :func:`cvip_sim.viz.pose.magnify_poses`):
        ``p_s = p_0 + m (p - p_0)`` and ``R_s = exp(m log(R R_0^T)) R_0``. One
        ``send_columns`` call per body carries all ``T`` transforms.
        """
        self._check_open()
        info = self._require_model()
        t = _times("times", times)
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
                raise ValueError(
                    f"rest must be 'first', 'mean', 'model' or (pos, quat), got {rest!r}"
                )
        elif isinstance(rest, tuple) and len(rest) == 2:
            rest_pose = (np.asarray(rest[0], dtype=float), np.asarray(rest[1], dtype=float))
        else:
            raise ValueError(f"rest must be 'first', 'mean', 'model' or (pos, quat), got {rest!r}")
        self._send_poses(t, pos, quat, rest=rest_pose)

    def _send_poses(
        self,
        t: np.ndarray,
        pos: np.ndarray,
        quat: np.ndarray,
        *,
        rest: tuple[np.ndarray, np.ndarray],
    ) -> None:
        info = self._require_model()
        shown_pos, shown_quat = magnify_poses(pos, quat, rest[0], rest[1], info.magnification)
        index = [_time_column(t)]
        for b in range(1, info.nbody):
            self._stream.send_columns(
                layout.body_path(info.body_names[b]),
                indexes=index,
                columns=rr.Transform3D.columns(
                    translation=shown_pos[:, b], quaternion=shown_quat[:, b]
                ),
            )

    def log_active_site(self, times: np.ndarray, sites: Sequence[str | None]) -> None:
        """Highlight the roving sensor's site over time.

        Parameters
        ----------
        times : array_like, shape (K,)
            Seconds at which the roving sensor moves, strictly increasing.
        sites : sequence of str or None, length K
            Site carrying the roving sensor from ``times[k]`` on; ``None`` for none.

        Raises
        ------
        KeyError
            On a name that is not a site of the logged model.
        """
        self._check_open()
        self._require_model()
        t = _times("times", times)
        names = list(sites)
        if len(names) != t.size:
            raise ValueError(f"sites must have {t.size} entries (one per time), got {len(names)}")
        self._send_site_styles(t, names)

    def _send_site_styles(self, t: np.ndarray, active: Sequence[str | None]) -> None:
        info = self._require_model()
        for name in active:
            if name is not None:
                info.check_site(name)
        index = [_time_column(t)]
        for site, (body, rgba) in info.sites.items():
            on = np.array([a == site for a in active])
            colors = np.where(on[:, None], ACTIVE_SITE_RGBA, _rgba8(rgba))
            radii = np.where(on, ACTIVE_SITE_SCALE * info.site_radius, info.site_radius)
            self._stream.send_columns(
                layout.site_path(body, site),
                indexes=index,
                columns=rr.Points3D.columns(colors=colors.astype(np.uint8), radii=radii),
            )

    def _require_model(self) -> _ModelInfo:
        if self._model is None:
            raise RuntimeError("call log_model(model) before logging poses or sites")
        return self._model

    # -------------------------------------------------------------- time series
    def log_series(
        self,
        group: str,
        times: np.ndarray,
        values: np.ndarray,
        names: Sequence[str],
        units: Sequence[str],
        *,
        label: str | None = None,
    ) -> str:
        """Log a block of time series with names and units.

        Parameters
        ----------
        group : str
            Panel: one of ``inputs``, ``reference``, ``roving``, ``ground_truth``,
            ``controller``.
        times : array_like, shape (T,)
            Seconds, strictly increasing.
        values : array_like, shape (T, n) or (T,)
        names, units : sequence of str, length n
            Shown in the legend as ``"name [unit]"``.
        label : str, optional
            Sub-entity within the group (e.g. ``"poi"`` and ``"pedestal"`` under
            ``ground_truth``).

        Returns
        -------
        str
            The entity path written.

        Raises
        ------
        KeyError
            On an unknown ``group``.
        ValueError
            On mismatched shapes, non-finite values, or names/units that differ from an
            earlier block on the same entity (later blocks append in time).
        """
        self._check_open()
        path = layout.series_path(group, label)
        t = _times("times", times)
        v = _matrix("values", values, t.size)
        n = v.shape[1]
        legend = tuple(
            f"{a} [{b}]" if b else a
            for a, b in zip(_labels("names", names, n), _labels("units", units, n), strict=True)
        )
        self._send_scalars(path, layout.TIME, t, v, legend)
        return path

    def log_experiment(
        self,
        experiment: RovingExperiment,
        *,
        t0: float = 0.0,
        site: str | None = None,
    ) -> np.ndarray:
        """Log one roving experiment's inputs, reference and roving outputs.

        Parameters
        ----------
        experiment : ident.experiment.RovingExperiment
            Channel names and units are taken from it.
        t0 : float
            Time of its first sample in seconds; give successive experiments of a
            campaign successive ``t0`` so they follow each other on the time line.
        site : str, optional
            Site carrying the roving sensor during this experiment (e.g. ``"mount_8"``),
            highlighted from ``t0`` on; needs :meth:`log_model` first.

        Returns
        -------
        ndarray, shape (N,)
            The sample times used.

        Raises
        ------
        TypeError
            If ``experiment`` is not a ``RovingExperiment``.
        KeyError
            If ``site`` is not a site of the logged model.
        """
        if not isinstance(experiment, RovingExperiment):
            raise TypeError(
                f"experiment must be a RovingExperiment, got {type(experiment).__name__}"
            )
        if not np.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0}")
        self._check_open()
        if site is not None:
            self._require_model().check_site(site)
        e = experiment
        t = t0 + np.arange(e.n_samples) / e.sample_rate
        if e.m:
            self.log_series("inputs", t, e.u, e.input_names, e.input_units)
        self.log_series("reference", t, e.y_ref, e.ref_names, e.ref_units)
        if e.lj:
            # One entity per position: each mounted triad has its own channel names.
            label = f"pos{e.position:02d}"
            self.log_series("roving", t, e.y_rov, e.rov_names, e.rov_units, label=label)
        if site is not None:
            self.log_active_site([t0], [site])
        return t

    def _send_scalars(
        self, path: str, timeline: str, index: np.ndarray, v: np.ndarray, legend: tuple[str, ...]
    ) -> None:
        known = self._series_meta.get(path)
        if known is not None and known != (legend, v.shape[1]):
            raise ValueError(
                f"{path} was first logged with channels {known[0]}, now {legend}: "
                "use a different label for different channels"
            )
        if known is None:
            self._stream.log(path, rr.SeriesLines(names=list(legend)), static=True)
            self._series_meta[path] = (legend, v.shape[1])
        if timeline == layout.TIME:
            col = _time_column(index)
        else:
            col = rr.TimeColumn(timeline, sequence=index)
        self._stream.send_columns(path, indexes=[col], columns=rr.Scalars.columns(scalars=v))

    # ------------------------------------------------------------------ analysis
    def log_psd(
        self,
        freqs: np.ndarray,
        psd: np.ndarray,
        names: Sequence[str],
        units: Sequence[str],
        *,
        source: str = "data",
    ) -> str:
        """Log power spectral densities in dB on the ``frequency_mHz`` timeline.

        Parameters
        ----------
        freqs : array_like, shape (F,)
            Hz, >= 0, strictly increasing, at least 1 mHz apart.
        psd : array_like, shape (F, n)
            One-sided PSDs in ``unit**2/Hz``, > 0.
        names, units : sequence of str, length n
            Channel names and the units of the signals (not of the PSD).
        source : str
            What produced them (``"data"``, ``"model"``, ...); one entity per source so
            data and model overlay in the PSD panel.

        Returns
        -------
        str
            The entity path written.

        Notes
        -----
        Logged value: ``10 log10(S(f))`` dB re 1 ``unit**2/Hz``. A rerun time-series
        view plots against a timeline, so frequency is the sequence timeline
        ``frequency_mHz`` (``round(1000 f)``); pick it in the viewer's time panel.
        """
        self._check_open()
        f = _times("freqs", freqs, nonnegative=True)
        p = _matrix("psd", psd, f.size)
        if np.any(p <= 0):
            raise ValueError("psd must be > 0 everywhere (it is shown in dB)")
        n = p.shape[1]
        legend = tuple(
            f"{a} ({source}) [dB re 1 ({b})^2/Hz]"
            for a, b in zip(_labels("names", names, n), _labels("units", units, n), strict=True)
        )
        path = layout.psd_path(source)
        self._send_scalars(path, layout.FREQUENCY, _frequency_index(f), 10 * np.log10(p), legend)
        return path

    def log_transmissibility(
        self,
        freqs: np.ndarray,
        open_loop: np.ndarray,
        closed_loop: np.ndarray,
        names: Sequence[str],
    ) -> tuple[str, str]:
        """Log open- and closed-loop transmissibility magnitudes in dB.

        Parameters
        ----------
        freqs : array_like, shape (F,)
            Hz, as for :meth:`log_psd`.
        open_loop, closed_loop : array_like, shape (F, n)
            Transmissibilities (complex or magnitudes), nonzero.
        names : sequence of str, length n
            Names of the transmissibility paths (e.g. ``"pedestal z -> POI z"``).

        Returns
        -------
        tuple of str
            The open- and closed-loop entity paths.

        Notes
        -----
        Logged value: ``20 log10 |T(f)|`` on the ``frequency_mHz`` timeline.
        """
        self._check_open()
        f = _times("freqs", freqs, nonnegative=True)
        ol = np.abs(_matrix("open_loop", open_loop, f.size, dtype=complex))
        cl = np.abs(_matrix("closed_loop", closed_loop, f.size, dtype=complex))
        if ol.shape != cl.shape:
            raise ValueError(
                f"open_loop and closed_loop must have the same shape, got {ol.shape}, {cl.shape}"
            )
        if np.any(ol == 0) or np.any(cl == 0):
            raise ValueError("transmissibility magnitudes must be nonzero (they are shown in dB)")
        labels = _labels("names", names, ol.shape[1])
        idx = _frequency_index(f)
        paths = []
        for loop, mag in (("open_loop", ol), ("closed_loop", cl)):
            path = layout.transmissibility_path(loop)
            legend = tuple(f"{a} ({loop.replace('_', ' ')}) [dB]" for a in labels)
            self._send_scalars(path, layout.FREQUENCY, idx, 20 * np.log10(mag), legend)
            paths.append(path)
        return paths[0], paths[1]

    def log_singular_values(self, sv: np.ndarray, *, order: int | None = None) -> None:
        """Log singular values as a bar chart of ``log10`` values (thesis Fig. 2-2).

        Parameters
        ----------
        sv : array_like, shape (s,)
            Singular values, > 0, non-increasing.
        order : int, optional
            Chosen model order ``n``: bars ``1..n`` go to ``.../kept`` (coloured),
            the rest to ``.../discarded`` (grey). Without it, all go to ``.../all``.

        Raises
        ------
        ValueError
            On non-positive, non-finite or increasing values, or ``order`` outside
            ``1..s``.
        """
        self._check_open()
        s = np.array(sv, dtype=float, copy=True)
        if s.ndim != 1 or s.size == 0:
            raise ValueError(f"sv must be a non-empty 1-D array, got shape {s.shape}")
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError("sv must be finite and > 0 (shown as log10)")
        if np.any(np.diff(s) > 0):
            raise ValueError("sv must be non-increasing (singular values in SVD order)")
        idx = np.arange(1, s.size + 1, dtype=float)
        logs = np.log10(s)
        if order is None:
            self._stream.log(
                layout.singular_values_path("all"),
                rr.BarChart(logs, abscissa=idx, color=KEPT_RGBA),
                static=True,
            )
            return
        if isinstance(order, bool) or not isinstance(order, int | np.integer):
            raise TypeError(f"order must be an int, got {type(order).__name__}")
        if not 1 <= order <= s.size:
            raise ValueError(f"order must be in 1..{s.size}, got {order}")
        self._stream.log(
            layout.singular_values_path("kept"),
            rr.BarChart(logs[:order], abscissa=idx[:order], color=KEPT_RGBA),
            static=True,
        )
        if order < s.size:
            self._stream.log(
                layout.singular_values_path("discarded"),
                rr.BarChart(logs[order:], abscissa=idx[order:], color=DISCARDED_RGBA),
                static=True,
            )

    def log_vaf_table(
        self,
        table: str | np.ndarray,
        *,
        row_labels: Sequence[str] | None = None,
        col_labels: Sequence[str] | None = None,
        title: str | None = None,
        key: str = "vaf",
    ) -> str:
        """Log a VAF table (thesis Tables 2-1 .. 2-10) as a markdown document.

        Parameters
        ----------
        table : str or array_like, shape (outputs, positions)
            Ready markdown, or VAF values in percent.
        row_labels, col_labels : sequence of str
            Output names and column headers (e.g. roving positions); required with an
            array, refused with a string.
        title : str, optional
            Heading above the table.
        key : str
            Entity name under ``analysis/vaf`` (one document per key).

        Returns
        -------
        str
            The markdown logged.
        """
        self._check_open()
        if isinstance(table, str):
            if row_labels is not None or col_labels is not None:
                raise ValueError("row_labels/col_labels apply to an array table, not markdown")
            text = table
        else:
            if row_labels is None or col_labels is None:
                raise ValueError("an array table needs row_labels and col_labels")
            vaf = np.array(table, dtype=float, copy=True)
            if vaf.ndim != 2 or vaf.size == 0:
                raise ValueError(f"table must be a 2-D array (outputs, columns), got {vaf.shape}")
            if not np.all(np.isfinite(vaf)):
                raise ValueError("table contains NaN or inf")
            text = vaf_markdown(vaf, row_labels, col_labels)
        if title:
            text = f"### {title}\n\n{text}"
        self._stream.log(
            layout.vaf_path(key), rr.TextDocument(text, media_type="text/markdown"), static=True
        )
        return text


def _discard(stream: rr.RecordingStream, tmp: Path | None) -> None:
    try:
        stream.disconnect()
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)


def vaf_markdown(vaf: np.ndarray, row_labels: Sequence[str], col_labels: Sequence[str]) -> str:
    """Format a VAF array (percent) as a markdown table, one row per output."""
    rows = _labels("row_labels", row_labels, vaf.shape[0])
    cols = _labels("col_labels", col_labels, vaf.shape[1])
    lines = [
        "| output | " + " | ".join(cols) + " |",
        "|---|" + "---:|" * len(cols),
    ]
    for name, row in zip(rows, vaf, strict=True):
        lines.append(f"| {name} | " + " | ".join(f"{x:.1f} %" for x in row) + " |")
    return "\n".join(lines) + "\n"


class _ModelInfo:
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
    ) -> _ModelInfo:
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
