"""Write a cvip-sim run to a rerun ``.rrd`` file: 3D motion, signals and analysis.

The recorder holds its own :class:`rerun.RecordingStream` (never rerun's global one), so
several recordings can be written side by side and nothing leaks between tests. Bulk
data goes through ``send_columns`` (one call per entity, not one ``log`` per sample).
Headless by default: the file is the product; a viewer can be spawned or served on
request.

This module holds the recording's life cycle and its public ``log_*`` methods; what they
log is built by :mod:`cvip_sim.viz.rerun_scene` (model geometry, poses, sensor sites)
and :mod:`cvip_sim.viz.rerun_signals` (series, spectra, bar charts, tables).
"""

from __future__ import annotations

import os
import uuid
import weakref
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

import mujoco
import numpy as np
import rerun as rr

from cvip_sim.viz import layout
from cvip_sim.viz.rerun_scene import (
    ModelInfo,
    RestLike,
    checked_poses,
    log_scene,
    send_poses,
    send_site_styles,
)
from cvip_sim.viz.rerun_signals import (
    sample_times,
    send_psd,
    send_series,
    send_transmissibility,
    singular_value_charts,
    vaf_document,
)
from ident.experiment import RovingExperiment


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
    ``log_trajectory``        ``Transform3D`` columns per body (magnified motion;
                              runs replayed by :mod:`~cvip_sim.viz.rerun_motion`)
    ``log_active_site``       site colour/size over time (the roving sensor)
    ``log_series``            ``Scalars`` columns + ``SeriesLines`` names per group
    ``log_experiment``        a ``RovingExperiment`` as inputs/reference/roving series
    ``log_psd``               ``10 log10 S`` on the ``frequency_mHz`` timeline, and on
                              a log grid (:mod:`~cvip_sim.viz.rerun_spectra`)
    ``log_transmissibility``  ``20 log10 |T|`` on the ``frequency_mHz`` timeline
    ``log_singular_values``   ``BarChart`` of ``log10 sigma``, kept/discarded
    ``log_vaf_table``         markdown ``TextDocument``
    ========================  =====================================================

    Time-domain data share the ``time`` timeline (seconds, stored in whole
    nanoseconds). Rerun's time-series views plot against the active timeline, so PSDs
    and transmissibilities sit on their own ``frequency_mHz`` timeline: select it in the
    viewer's time panel to read the analysis tab (rerun issue 6828 asks for per-view
    timelines); each spectrum is also a static bar chart against ``log10 f`` (the
    overview tab, visible on any timeline) and a line on the ``log10_f_x100`` timeline.
    Bar charts and text documents are static and always visible.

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
        self._model: ModelInfo | None = None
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
                # Renamed RelayServerSink in rerun 0.4x; the old name warns there and is
                # all that the supported floor (0.41) has.
                server_sink = getattr(rr, "RelayServerSink", None) or rr.GrpcServerSink
                server = server_sink(bind_ip="127.0.0.1", port=port)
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
    def body_names(self) -> tuple[str, ...]:
        """Bodies of the logged model, world first (poses are given in this order)."""
        return self._require_model().body_names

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
        self._model = log_scene(
            self._stream,
            model,
            magnification=magnification,
            active_site=active_site,
            site_radius=site_radius,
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
        t = sample_times("times", times)
        pos, quat, rest_pose = checked_poses(info, t, body_pos, body_quat, rest)
        send_poses(self._stream, info, t, pos, quat, rest=rest_pose)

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
        info = self._require_model()
        t = sample_times("times", times)
        names = list(sites)
        if len(names) != t.size:
            raise ValueError(f"sites must have {t.size} entries (one per time), got {len(names)}")
        send_site_styles(self._stream, info, t, names)

    def _require_model(self) -> ModelInfo:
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
        return send_series(
            self._stream, self._series_meta, group, times, values, names, units, label=label
        )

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

    # ------------------------------------------------------------------ analysis
    def log_psd(
        self,
        freqs: np.ndarray,
        psd: np.ndarray,
        names: Sequence[str],
        units: Sequence[str],
        *,
        source: str = "data",
        bars: bool = True,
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
        bars : bool
            Also draw them as static bar charts in the overview (False for detail, e.g.
            one source per roving position, kept to the spectra tab).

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
        return send_psd(
            self._stream, self._series_meta, freqs, psd, names, units, source=source, bars=bars
        )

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
        return send_transmissibility(
            self._stream, self._series_meta, freqs, open_loop, closed_loop, names
        )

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
        for path, chart in singular_value_charts(sv, order):
            self._stream.log(path, chart, static=True)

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
        text = vaf_document(table, row_labels, col_labels, title)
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
