"""Roving models on disk: :class:`ident.roving.RovingModel` to ``.npz`` and back.

The file keeps everything :func:`ident.identify_roving` recorded, so that a model
identified once (``cvip-sim identify --out``) can be validated, turned into a design
plant (:func:`cvip_sim.control.identified.identified_plant`) or compared later without
the campaign. The arrays ``A, B, C, D, dt, inputs, outputs, singular_values`` sit at the
top level under those names, readable by a plain ``numpy.load``; the rest is one JSON
member ``meta`` with a format name and version.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ident.npzfile import check_abcd, npz_path, read_npz, write_npz_atomic
from ident.result_codec import decode_result, encode_result
from ident.roving import RovingModel, RovingSettings

if TYPE_CHECKING:  # ident.preprocess pulls in scipy.signal; ``import ident`` stays fast
    from ident.preprocess import StepRecord

__all__ = ["RovingModelFile", "load_roving_file", "load_roving_model", "save_roving_model"]


@dataclass(frozen=True)
class RovingModelFile:
    """What a roving-model file holds (:func:`load_roving_file`).

    Attributes
    ----------
    model : RovingModel
    preprocessing : tuple of StepRecord
        The steps the identification data went through, in order (empty if none or not
        recorded). A removed delay, for instance, is not in the model's dynamics.
    """

    model: RovingModel
    preprocessing: tuple[StepRecord, ...] = ()


_FORMAT = "cvip-sim roving model"
_FORMAT_VERSION = 1
#: Optional result fields of RovingModel kept in the file (absent in older files).
_RESULTS = ("order_scan", "observability")
_ARRAY_KEYS = ("A", "B", "C", "D", "dt", "inputs", "outputs", "singular_values", "unexplained")


def save_roving_model(
    model: RovingModel,
    path: str | os.PathLike[str],
    *,
    preprocessing: Sequence[StepRecord] = (),
) -> Path:
    """Write ``model`` to an ``.npz`` file atomically (temporary file, then ``os.replace``).

    Parameters
    ----------
    model : RovingModel
    path : str or path-like
        ``.npz`` is appended if missing. An existing file is replaced only once the new
        one is complete.
    preprocessing : sequence of StepRecord
        The preprocessing history of the identification data
        (:attr:`ident.preprocess.Preprocessed.history`), kept with the model.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    TypeError
        ``model`` is not a :class:`RovingModel`.
    """
    if not isinstance(model, RovingModel):
        raise TypeError(f"model must be an ident RovingModel, got {type(model).__name__}")
    from ident.preprocess import StepRecord

    steps = list(preprocessing)
    if not all(isinstance(r, StepRecord) for r in steps):
        raise TypeError("preprocessing must be a sequence of ident.preprocess.StepRecord")
    path = npz_path(path)
    sys_ = model.system
    meta = {
        "format": _FORMAT,
        "version": _FORMAT_VERSION,
        "settings": asdict(model.settings),
        "positions": [int(p) for p in model.positions],
        "l0": int(model.l0),
        "lj": int(model.lj),
        "ref_names": list(model.ref_names),
        "rov_names": list(model.rov_names),
        "unobservable_positions": [int(p) for p in model.unobservable_positions],
        "compression": model.compression,
        "has_x0_train": model.x0_train is not None,
        "preprocessing": [r.as_dict() for r in steps],
    }
    arrays = {
        "A": model.A,
        "B": model.B,
        "C": model.C,
        "D": model.D,
        "dt": np.float64(sys_.dt),
        "inputs": np.array(list(sys_.input_labels)),
        "outputs": np.array(list(sys_.output_labels)),
        "singular_values": np.asarray(model.singular_values, dtype=float),
        "unexplained": np.asarray(model.unexplained, dtype=float),
        "x0_train": (
            np.zeros((0, model.A.shape[0])) if model.x0_train is None else model.x0_train
        ),
    }
    # The results that explain the model (why this order, what the reference pool
    # misses) go with it, so reports and figures need no campaign.
    for name in _RESULTS:
        result = getattr(model, name)
        meta[name] = None
        if result is not None:
            result_arrays, meta[name] = encode_result(result, name)
            arrays.update(result_arrays)
    return write_npz_atomic(path, {"meta": np.array(json.dumps(meta)), **arrays})


def load_roving_model(path: str | os.PathLike[str]) -> RovingModel:
    """The model of a file written by :func:`save_roving_model` (:func:`load_roving_file`)."""
    return load_roving_file(path).model


def load_roving_file(path: str | os.PathLike[str]) -> RovingModelFile:
    """Read a file written by :func:`save_roving_model`: the model and its preprocessing.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        Not a roving-model file (e.g. one written by an older ``cvip-sim identify
        --out``, which kept only the matrices), a corrupt file, another format version, or
        arrays whose shapes do not fit together.
    """
    path = Path(path)
    raw = read_npz(path, "roving-model")
    if "meta" not in raw:
        raise ValueError(
            f"{path} has no metadata: it holds matrices only (an older `cvip-sim identify "
            "--out`?); identify again to write a complete roving-model file"
        )
    missing = [k for k in (*_ARRAY_KEYS, "x0_train") if k not in raw]
    if missing:
        raise ValueError(f"{path} is not a roving-model file (missing {missing})")
    try:
        meta = json.loads(str(raw["meta"]))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} has corrupt metadata: {exc}") from exc
    if not isinstance(meta, dict) or (meta.get("format"), meta.get("version")) != (
        _FORMAT,
        _FORMAT_VERSION,
    ):
        got = meta if not isinstance(meta, dict) else (meta.get("format"), meta.get("version"))
        raise ValueError(
            f"{path}: expected format {_FORMAT!r} version {_FORMAT_VERSION}, got {got!r}"
        )
    from ident.preprocess import StepRecord

    try:
        return RovingModelFile(
            model=_model(raw, meta),
            preprocessing=tuple(StepRecord.from_dict(r) for r in meta["preprocessing"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path} holds an inconsistent roving model: {exc}") from exc


def _model(raw: dict[str, np.ndarray], meta: dict) -> RovingModel:
    import control

    a, b, c, d = check_abcd(*(raw[k] for k in ("A", "B", "C", "D")))
    inputs, outputs = [str(x) for x in raw["inputs"]], [str(x) for x in raw["outputs"]]
    if (len(inputs), len(outputs)) != (b.shape[1], c.shape[0]):
        raise ValueError(
            f"{len(inputs)} input and {len(outputs)} output names for a "
            f"{c.shape[0]} x {b.shape[1]} model"
        )
    positions = tuple(int(p) for p in meta["positions"])
    l0, lj = int(meta["l0"]), int(meta["lj"])
    if l0 + lj * len(positions) != len(outputs):
        raise ValueError(
            f"l0 + lj * {len(positions)} positions = {l0 + lj * len(positions)} outputs, "
            f"the matrices have {len(outputs)}"
        )
    dt = float(raw["dt"])
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive sampling time, got {dt!r}")
    for name, arr in (("A", a), ("B", b), ("C", c), ("D", d)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} has non-finite entries")
    settings = dict(meta["settings"])
    settings["weights"] = tuple(float(w) for w in settings["weights"])
    x0 = np.asarray(raw["x0_train"], dtype=float)
    return RovingModel(
        system=control.ss(a, b, c, d, dt, inputs=inputs, outputs=outputs),
        singular_values=np.asarray(raw["singular_values"], dtype=float),
        settings=RovingSettings(**settings),
        positions=positions,
        l0=l0,
        lj=lj,
        ref_names=tuple(str(x) for x in meta["ref_names"]),
        rov_names=tuple(str(x) for x in meta["rov_names"]),
        unexplained=np.asarray(raw["unexplained"], dtype=float),
        unobservable_positions=tuple(int(p) for p in meta["unobservable_positions"]),
        x0_train=x0 if meta["has_x0_train"] else None,
        compression=str(meta["compression"]),
        **_results(raw, meta),
    )


def _results(raw: dict[str, np.ndarray], meta: dict) -> dict:
    from ident.observability import MissedDynamics, ObservabilityCheck
    from ident.order_selection import OrderScan, StabilisationDiagram

    classes = {"order_scan": OrderScan, "observability": ObservabilityCheck}
    nested = {"diagram": StabilisationDiagram, "missed": MissedDynamics}
    return {
        name: decode_result(classes[name], meta[name], raw, nested)
        for name in _RESULTS
        if meta.get(name) is not None
    }
