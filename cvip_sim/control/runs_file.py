"""The closed-loop run file and the controller file: how runs and controllers are stored.

A closed-loop run (:class:`cvip_sim.control.closed_loop.LoopRecord`, thesis 3-2: the CVIP
feedback ``C_pa`` against the plant, the voice coils driven by the disturbance of 3-1) and
its open-loop reference are written together by :func:`save_runs` and read back by
:func:`load_runs`; a controller on its own goes to ``.npz`` through
:func:`save_controller` / :func:`load_controller` (what ``cvip-sim closed-loop
--controller FILE`` runs).

Why not the roving-campaign schema of :mod:`ident.data`: that file is keyed by roving
position ``pos02..pos14`` and phase, has no place for a controller or for the pairing of a
closed-loop run with its open-loop reference, and every ident reader would take a
closed-loop run for identification data (closed-loop data are biased for the open-loop
PO-MOESP there). A closed-loop run is therefore stored in its own small layout:

HDF5 layout (format ``"cvip-closed-loop-runs"``, version 1)
------------------------------------------------------------
=====================================  ========  ==========================================
path                                   kind      content
=====================================  ========  ==========================================
``/``                                  attrs     ``format``, ``format_version`` (int),
                                                 ``labels`` (str[R], the runs in order)
``/runs/<label>``                      attrs     ``sample_rate`` (Hz), ``seed`` (JSON),
                                                 ``saturation_limits`` (3, 2) (V),
                                                 ``saturated`` (int[3]), ``has_controller``,
                                                 ``divergence`` (str, "" if complete)
``/runs/<label>/<array>``              (N, 6)    ``u``, ``y_ref``, ``cold_plate_acc``,
                                                 ``poi_acc``; attrs ``names``, ``units``
``/runs/<label>/disturbance``          attrs     ``kind``, ``description``, ``seed`` (JSON);
                                                 the voice-coil signal is ``u[:, :3]``
``/runs/<label>/controller``           group     only if ``has_controller``: ``A``, ``B``,
                                                 ``C``, ``D``; attrs ``dt``, ``name``,
                                                 ``input_names``, ``output_names``
=====================================  ========  ==========================================

A label is letters, digits, ``_`` or ``-``. The file is written under a temporary name in
the target directory and renamed when complete.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from pathlib import Path

import control
import numpy as np

from cvip_sim.control.closed_loop import Disturbance, LoopRecord
from cvip_sim.control.discrete_controller import DiscreteController, _readonly
from cvip_sim.control.ports import ACTUATOR_NAMES, SENSOR_NAMES, VOICE_COIL_NAMES
from cvip_sim.sim.plant import INPUT_NAMES
from ident.atomic import atomic_target

__all__ = [
    "load_controller",
    "load_runs",
    "save_controller",
    "save_runs",
]

FORMAT = "cvip-closed-loop-runs"
FORMAT_VERSION = 1
_LABEL = re.compile(r"^[A-Za-z0-9_-]+$")
_ARRAYS = ("u", "y_ref", "cold_plate_acc", "poi_acc")


def _names_units(rec: LoopRecord, key: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    if key == "u":
        return rec.input_names, rec.input_units
    if key == "y_ref":
        return rec.ref_names, rec.ref_units
    return rec.truth_names, rec.truth_units


def _seed_json(seed: object) -> str:
    if seed is None or isinstance(seed, (int, np.integer)):
        return json.dumps(None if seed is None else int(seed))
    return json.dumps(repr(seed))


def save_runs(path: str | os.PathLike, runs: Mapping[str, LoopRecord]) -> Path:
    """Write labelled runs (e.g. ``{"open_loop": ..., "iff": ...}``) to one HDF5 file.

    Parameters
    ----------
    path : path-like
        Target file; replaced atomically.
    runs : mapping of str to LoopRecord
        At least one run; labels of letters, digits, ``_`` and ``-``.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        No runs, a bad label; TypeError for a value that is not a LoopRecord.
    """
    import h5py

    if not runs:
        raise ValueError("runs is empty: nothing to save")
    for label, rec in runs.items():
        if not isinstance(label, str) or not _LABEL.match(label):
            raise ValueError(f"run label {label!r} must be letters, digits, '_' or '-'")
        if not isinstance(rec, LoopRecord):
            raise TypeError(f"runs[{label!r}] must be a LoopRecord, got {type(rec).__name__}")
    target = Path(path)
    with atomic_target(target) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["labels"] = np.array(list(runs), dtype=h5py.string_dtype())
        for label, rec in runs.items():
            g = f.create_group(f"runs/{label}")
            g.attrs["sample_rate"] = rec.sample_rate
            g.attrs["seed"] = _seed_json(rec.seed)
            g.attrs["saturation_limits"] = rec.saturation_limits
            g.attrs["saturated"] = rec.saturated
            g.attrs["has_controller"] = rec.controller is not None
            g.attrs["divergence"] = rec.divergence or ""
            for key in _ARRAYS:
                ds = g.create_dataset(key, data=getattr(rec, key), compression="gzip")
                names, units = _names_units(rec, key)
                ds.attrs["names"] = np.array(names, dtype=h5py.string_dtype())
                ds.attrs["units"] = np.array(units, dtype=h5py.string_dtype())
            dg = g.create_group("disturbance")
            dg.attrs["kind"] = rec.disturbance.kind
            dg.attrs["description"] = rec.disturbance.description
            dg.attrs["seed"] = _seed_json(rec.disturbance.seed)
            if rec.controller is not None:
                cg = g.create_group("controller")
                for key in ("a", "b", "c", "d"):
                    cg.create_dataset(key.upper(), data=getattr(rec.controller, key))
                cg.attrs["dt"] = rec.controller.dt
                cg.attrs["name"] = rec.controller.name
                cg.attrs["input_names"] = np.array(SENSOR_NAMES, dtype=h5py.string_dtype())
                cg.attrs["output_names"] = np.array(ACTUATOR_NAMES, dtype=h5py.string_dtype())
    return target


def _strs(values) -> tuple[str, ...]:
    return tuple(v.decode() if isinstance(v, bytes) else str(v) for v in values)


def load_runs(path: str | os.PathLike) -> dict[str, LoopRecord]:
    """Read a file written by :func:`save_runs`; runs in their saved order.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not this format (or another version), a missing group or array, inconsistent
        shapes or names (the message names the path inside the file).
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no closed-loop run file at {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path}: not a readable HDF5 file ({exc})") from exc

    def bad(where: str, what: str) -> ValueError:
        return ValueError(f"{path}: {where}: {what}")

    with f:
        if f.attrs.get("format") != FORMAT:
            raise bad("/", f"format attribute is {f.attrs.get('format')!r}, expected {FORMAT!r}")
        if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
            raise bad(
                "/", f"format_version {f.attrs.get('format_version')!r} is not {FORMAT_VERSION}"
            )
        out: dict[str, LoopRecord] = {}
        for label in _strs(f.attrs["labels"]):
            where = f"/runs/{label}"
            if where not in f:
                raise bad(where, "group missing")
            g = f[where]
            arrays = {}
            for key in _ARRAYS:
                if key not in g:
                    raise bad(f"{where}/{key}", "dataset missing")
                arr = np.asarray(g[key], dtype=float)
                if arr.ndim != 2 or arr.shape[1] != 6:
                    raise bad(f"{where}/{key}", f"shape {arr.shape}, expected (N, 6)")
                if not np.all(np.isfinite(arr)):
                    raise bad(f"{where}/{key}", "contains NaN or inf")
                arrays[key] = arr
                names = _strs(g[key].attrs.get("names", ()))
                if len(names) != 6:
                    raise bad(f"{where}/{key}", f"names attribute {names} does not name 6 columns")
            lengths = {a.shape[0] for a in arrays.values()}
            if len(lengths) != 1:
                raise bad(where, f"arrays of different lengths {sorted(lengths)}")
            rate = float(g.attrs["sample_rate"])
            u_names = _strs(g["u"].attrs["names"])
            if u_names != INPUT_NAMES:
                raise bad(f"{where}/u", f"names {u_names}, expected {INPUT_NAMES}")
            dg = g["disturbance"]
            vc = arrays["u"][:, [u_names.index(nm) for nm in VOICE_COIL_NAMES]]
            dist = Disturbance(
                vc=vc,
                sample_rate=rate,
                kind=str(dg.attrs["kind"]),
                description=str(dg.attrs["description"]),
                seed=json.loads(dg.attrs["seed"]),
            )
            ctrl = None
            if bool(g.attrs["has_controller"]):
                if "controller" not in g:
                    raise bad(f"{where}/controller", "group missing")
                cg = g["controller"]
                try:
                    ctrl = DiscreteController(
                        *(np.asarray(cg[k], dtype=float) for k in ("A", "B", "C", "D")),
                        dt=float(cg.attrs["dt"]),
                        name=str(cg.attrs["name"]),
                    )
                except (KeyError, ValueError) as exc:
                    raise bad(f"{where}/controller", str(exc)) from exc
            out[label] = LoopRecord(
                time=_readonly(np.arange(arrays["u"].shape[0]) / rate),
                u=_readonly(arrays["u"]),
                y_ref=_readonly(arrays["y_ref"]),
                cold_plate_acc=_readonly(arrays["cold_plate_acc"]),
                poi_acc=_readonly(arrays["poi_acc"]),
                saturated=np.asarray(g.attrs["saturated"], dtype=np.int64),
                saturation_limits=_readonly(np.asarray(g.attrs["saturation_limits"])),
                disturbance=dist,
                controller=ctrl,
                sample_rate=rate,
                seed=json.loads(g.attrs["seed"]),
                divergence=str(g.attrs.get("divergence", "")) or None,
                ref_names=_strs(g["y_ref"].attrs["names"]),
                ref_units=_strs(g["y_ref"].attrs["units"]),
                truth_names=_strs(g["poi_acc"].attrs["names"]),
                truth_units=_strs(g["poi_acc"].attrs["units"]),
            )
        return out


def save_controller(path: str | os.PathLike, controller: control.StateSpace) -> Path:
    """Write a controller to ``.npz``: arrays ``A, B, C, D``, ``dt``, ``inputs``, ``outputs``,
    ``name`` (atomically). :func:`load_controller` reads it back; ``cvip-sim closed-loop
    --controller FILE`` runs it."""
    if not isinstance(controller, control.StateSpace):
        raise TypeError(
            f"controller must be a control.StateSpace, got {type(controller).__name__}"
        )
    target = Path(path)
    if target.suffix != ".npz":
        raise ValueError(f"controller file must end in .npz, got {target.name!r}")
    with atomic_target(target, suffix=".npz") as tmp:
        np.savez(
            tmp,
            A=np.asarray(controller.A, dtype=float),
            B=np.asarray(controller.B, dtype=float),
            C=np.asarray(controller.C, dtype=float),
            D=np.asarray(controller.D, dtype=float),
            dt=np.float64(controller.dt),
            inputs=np.array(controller.input_labels, dtype=str),
            outputs=np.array(controller.output_labels, dtype=str),
            name=np.array(controller.name or "controller"),
        )
    return target


def load_controller(path: str | os.PathLike) -> control.StateSpace:
    """Read a controller written by :func:`save_controller` (or by hand, same keys).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Missing keys or matrices of inconsistent shapes.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no controller file at {path}")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable .npz controller file ({exc})") from exc
    with data:
        missing = [k for k in ("A", "B", "C", "D", "dt", "inputs", "outputs") if k not in data]
        if missing:
            raise ValueError(f"{path}: controller file lacks {missing}")
        a, b, c, d = (np.atleast_2d(np.asarray(data[k], dtype=float)) for k in "ABCD")
        ins = [str(x) for x in data["inputs"]]
        outs = [str(x) for x in data["outputs"]]
        name = str(data["name"]) if "name" in data else path.stem
        dt = float(data["dt"])
    n = a.shape[0] if a.size else 0
    a = a.reshape(n, n)
    b = b.reshape(n, len(ins))
    c = c.reshape(len(outs), n)
    if d.shape != (len(outs), len(ins)):
        raise ValueError(f"{path}: D has shape {d.shape}, expected {(len(outs), len(ins))}")
    return control.ss(a, b, c, d, dt, inputs=ins, outputs=outs, name=name)
