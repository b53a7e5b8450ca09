"""The noise-model file: a :class:`~ident.noise_model.NoiseModel` to ``.npz`` and back.

The identified noise-generating model of thesis 2-1 (Listing B.19) is saved once and
loaded by the simulator (``cvip-sim closed-loop --disturbance FILE``) and the Gymnasium
environments, which run its generator (Listing B.20). Written atomically and read without
pickles through :mod:`ident.npzfile`.

Format (version 1)
------------------
``meta``
    A JSON string: ``format`` ("cvip-sim noise model"), ``version`` (1), ``sample_rate``,
    ``id_order``, ``envelope_period``, ``envelope_orders``, ``envelope_vaf``,
    ``envelope_normalised``, ``settings`` (the fields of
    :class:`~ident.noise_model.NoiseModelSettings`), ``output_names``, ``output_units``.
``a``, ``b``, ``c``, ``d``
    ``G_n = G_n,s_corr M`` (Eq. 2-3).
``mixing``
    ``M`` of Eq. (2-3).
``singular_values``
    The singular values the order was selected from (thesis Figure 2-2).
``envelope_coefficients``
    Fourier coefficients of the periodic envelope, one row per input (thesis 2-1-3).

Files of another format or version, corrupt archives and inconsistent models are refused
with the reason.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ident.envelope import PeriodicEnvelope
from ident.noise_generator import NoiseModel, NoiseModelSettings
from ident.npzfile import npz_path, read_npz, write_npz_atomic

__all__ = ["load_noise_model", "save_noise_model"]

_FORMAT_VERSION = 1

_ARRAY_KEYS = ("a", "b", "c", "d", "mixing", "singular_values", "envelope_coefficients")


def save_noise_model(model: NoiseModel, path: str | os.PathLike) -> Path:
    """Write ``model`` to an ``.npz`` file atomically (temporary file, then ``os.replace``).

    Returns the path written (``.npz`` is appended if missing).
    """
    if not isinstance(model, NoiseModel):
        raise TypeError(f"model must be a NoiseModel, got {type(model).__name__}")
    path = npz_path(path)
    meta = {
        "format": "cvip-sim noise model",
        "version": _FORMAT_VERSION,
        "sample_rate": model.sample_rate,
        "id_order": model.id_order,
        "envelope_period": model.envelope.period,
        "envelope_orders": list(model.envelope.orders),
        "envelope_vaf": list(model.envelope.vaf_validation),
        "envelope_normalised": model.envelope.normalised,
        "settings": asdict(model.settings),
        "output_names": list(model.output_names),
        "output_units": list(model.output_units),
    }
    arrays = {
        "meta": np.array(json.dumps(meta)),
        "a": model.a,
        "b": model.b,
        "c": model.c,
        "d": model.d,
        "mixing": model.mixing,
        "singular_values": model.singular_values,
        "envelope_coefficients": model.envelope.coefficients,
    }
    return write_npz_atomic(path, arrays)


def load_noise_model(path: str | os.PathLike) -> NoiseModel:
    """Read a model written by :func:`save_noise_model`.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If the file is not a noise-model file, is corrupt, or has another format version.
    """
    path = Path(path)
    members = read_npz(path, "noise-model")
    files = set(members)
    meta_raw = str(members["meta"]) if "meta" in files else None
    arrays = {k: members[k] for k in _ARRAY_KEYS if k in files}
    missing = [k for k in ("meta", *_ARRAY_KEYS) if k not in files]
    if missing:
        raise ValueError(f"{path} is not a noise-model file (missing {missing})")
    try:
        meta = json.loads(meta_raw)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} has corrupt metadata: {exc}") from exc
    if meta.get("format") != "cvip-sim noise model" or meta.get("version") != _FORMAT_VERSION:
        raise ValueError(
            f"{path}: unsupported format {meta.get('format')!r} version {meta.get('version')!r}"
        )
    try:
        envelope = PeriodicEnvelope(
            coefficients=arrays["envelope_coefficients"],
            period=meta["envelope_period"],
            orders=tuple(meta["envelope_orders"]),
            vaf_validation=tuple(meta["envelope_vaf"]),
            normalised=bool(meta["envelope_normalised"]),
        )
        return NoiseModel(
            a=arrays["a"],
            b=arrays["b"],
            c=arrays["c"],
            d=arrays["d"],
            sample_rate=meta["sample_rate"],
            envelope=envelope,
            mixing=arrays["mixing"],
            id_order=int(meta["id_order"]),
            singular_values=arrays["singular_values"],
            settings=NoiseModelSettings(**meta["settings"]),
            output_names=tuple(meta["output_names"]),
            output_units=tuple(meta["output_units"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        # A missing/unknown metadata key or inconsistent arrays: the file is not usable.
        raise ValueError(f"{path} holds an inconsistent noise model: {exc!r}") from exc
