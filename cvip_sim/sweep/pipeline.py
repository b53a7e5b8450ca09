"""One point of a sweep: campaign -> identify -> design -> closed loop, a pure function
of (spec, index).

:func:`run_point` is the task every engine runs (in this process, a process pool or a
Dask cluster): it simulates the point's campaign in memory
(:func:`cvip_sim.experiments.campaign.run_experiment`, no file), identifies it with
:func:`ident.identify_roving` on the leading ``train_fraction`` of every record and scores
the model on the rest (validation VAF, thesis Tables 2-1 .. 2-10), after the thesis'
preprocessing as ``cvip-sim identify`` does it (detrend, 3 Hz high-pass, removal of the
2-sample delay; ``identify.preprocess = "none"`` skips it). The ``vaf_single_*`` figures
identify each experiment alone with ordinary PO-MOESP (:func:`ident.po_moesp`, all its
outputs, thesis Table 2-3 Step 3) at the merged model's order and score it on the same
validation data: the merged model's roving VAF against them is the thesis' Tables 2-2 /
2-4 finding as numbers. The design and closed-loop stages are
:mod:`cvip_sim.sweep.loop_stages`. Whatever a point raises becomes a row with status
``"failed"`` and the error text, so one bad point never stops a sweep.
"""

from __future__ import annotations

import os
import traceback
import warnings
from typing import Any

import numpy as np

from cvip_sim.sweep.spec import SweepSpec

__all__ = ["STATUS_FAILED", "STATUS_OK", "run_point"]

STATUS_OK = "ok"
STATUS_FAILED = "failed"


def _campaign(spec: SweepSpec, point, phase: str | None, artefacts=None):
    from cvip_sim.experiments.campaign import run_experiment

    cspec = spec.campaign_spec(point)
    params = spec.platform_params(point)
    phase = phase or cspec.phases[0]
    results = [run_experiment(cspec, p, phase, params) for p in cspec.positions]
    figures = {"clipped": float(sum(sum(r.clipped.values()) for r in results))}
    experiments = [r.experiment for r in results]
    if artefacts is not None:
        _save_campaign(artefacts, point.index, cspec, params, phase, experiments)
    return experiments, figures


def _save_campaign(artefacts, index: int, cspec, params, phase: str, experiments) -> None:
    import dataclasses
    from pathlib import Path

    from cvip_sim.experiments.campaign import campaign_meta
    from ident.campaign_writer import write_campaign

    # The point simulated one phase and no true models (a linearisation per position
    # would cost more than the point), so the file holds the records and the spec and
    # parameters that reproduce them; `cvip-sim identify` reads it.
    meta = dataclasses.replace(
        campaign_meta(dataclasses.replace(cspec, phases=(phase,)), params), has_truth=False
    )
    folder = Path(artefacts)
    folder.mkdir(parents=True, exist_ok=True)
    write_campaign(folder / f"point-{index:05d}-campaign.h5", meta, experiments, overwrite=True)


def _single_vafs(train, valid, order: int, settings: dict[str, Any]) -> np.ndarray:
    """VAF (%) per output (rows) and experiment (columns) of one PO-MOESP model each."""
    from ident import estimate_x0, lsim, po_moesp, vaf

    cols = []
    for tr, va in zip(train, valid, strict=True):
        u, y = tr.u, np.hstack([tr.y_ref, tr.y_rov])
        # Unit-invariant scaling as identify_roving's weights="rms": the SVD would
        # otherwise be dominated by the channels with the largest numbers.
        su = (
            np.sqrt(np.mean(u**2, axis=0)) if settings["weights"] == "rms" else np.ones(u.shape[1])
        )
        sy = (
            np.sqrt(np.mean(y**2, axis=0)) if settings["weights"] == "rms" else np.ones(y.shape[1])
        )
        su, sy = np.where(su > 0, su, 1.0), np.where(sy > 0, sy, 1.0)
        a, b, c, d, _ = po_moesp(
            u / su,
            y / sy,
            int(settings["s"]),
            order,
            bd=settings["bd"],
            stabilize=bool(settings["stabilize"]),
        )
        uv, yv = va.u / su, np.hstack([va.y_ref, va.y_rov]) / sy
        with np.errstate(all="ignore"):
            x0 = estimate_x0(a, b, c, d, uv, yv)
            cols.append(vaf(yv, lsim(a, b, c, d, uv, x0)))  # VAF is scale-free per output
    return np.stack(cols, axis=1)


def _identify(experiments, settings: dict[str, Any], metrics) -> tuple[dict[str, float], Any]:
    from ident import identify_roving

    if settings["preprocess"] == "thesis":
        from ident.preprocess import preprocess

        steps = [
            ("detrend", {"type": "linear"}),
            ("highpass", {"cutoff": float(settings["highpass"])}),
        ]
        if int(settings["delay"]):
            steps.append(("remove_delay", {"delay": int(settings["delay"])}))
        done = preprocess(experiments, steps)
        experiments, history = list(done.experiments), tuple(done.history)
    else:
        history = ()
    frac = float(settings["train_fraction"])
    if not 0 < frac < 1:
        raise ValueError(f"identify.train_fraction must be in (0, 1), got {frac}")
    n_train = round(experiments[0].n_samples * frac)
    train = [e.segment(0, n_train) for e in experiments]
    valid = [e.segment(n_train, e.n_samples) for e in experiments]
    weights = None if settings["weights"] == "none" else settings["weights"]
    with warnings.catch_warnings():
        # An unobservable-dynamics warning is a finding of the point, not noise on the
        # console of a sweep of hundreds; the VAF carries it.
        warnings.simplefilter("ignore")
        model = identify_roving(
            train,
            order=settings["order"],
            s=int(settings["s"]),
            merge=settings["merge"],
            bd=settings["bd"],
            base=int(settings["base"]),
            weights=weights,
            input_weights=weights,
            stabilize=bool(settings["stabilize"]),
        )
    vaf = model.vaf(valid)  # (l0 + lj, J)
    fit = model.fit(valid)
    l0 = len(model.ref_names)
    out = {
        "vaf_min": float(np.min(vaf)),
        "vaf_median": float(np.median(vaf)),
        "vaf_roving_min": float(np.min(vaf[l0:])),
        "vaf_roving_median": float(np.median(vaf[l0:])),
        "vaf_reference_median": float(np.median(vaf[:l0])),
        "fit_median": float(np.median(fit)),
        "order": float(model.A.shape[0]),
        "spectral_radius": float(np.max(np.abs(np.linalg.eigvals(model.A)))),
    }
    if any(m.startswith("vaf_single_") for m in metrics):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # as above: the VAF carries it
            single = _single_vafs(train, valid, int(model.A.shape[0]), settings)
        out["vaf_single_roving_min"] = float(np.min(single[l0:]))
        out["vaf_single_roving_median"] = float(np.median(single[l0:]))
        out["vaf_single_reference_median"] = float(np.median(single[:l0]))
    return out, (model, history)


def _save_model(artefacts, index: int, model, history) -> None:
    from pathlib import Path

    from ident import save_roving_model

    folder = Path(artefacts)
    folder.mkdir(parents=True, exist_ok=True)
    save_roving_model(model, folder / f"point-{index:05d}-model.npz", preprocessing=history)


def run_point(
    spec: SweepSpec, index: int, artefacts: str | os.PathLike[str] | None = None
) -> dict[str, Any]:
    """Run point ``index`` of ``spec`` and return its row.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    index : int
        Point index, ``0 <= index < len(spec)``.
    artefacts : path-like, optional
        A folder for the point's large artefacts: its campaign as
        ``point-<index>-campaign.h5`` (the simulated phase's records with the spec and
        parameters, no true models; ``cvip-sim identify`` reads it) and its identified
        model as ``point-<index>-model.npz`` (:func:`ident.save_roving_model`, with the
        preprocessing; ``cvip-sim closed-loop --design-model`` reads it). Written
        atomically; the row does not depend on them. Default: none are kept.

    Returns
    -------
    dict
        ``index``, ``seed``, every varied parameter, every metric of ``spec.metrics``
        (``nan`` where the point failed), ``status`` (``"ok"`` or ``"failed"``) and
        ``error`` (``""`` or ``"Type: message"``).
    """
    point = spec.point(index)
    row: dict[str, Any] = {"index": point.index, "seed": point.seed, **point.values}
    figures: dict[str, float] = {}
    try:
        settings = spec.settings(point, "identify")
        model = None
        if "campaign" in spec.pipeline:
            experiments, figures = _campaign(spec, point, settings["phase"] or None, artefacts)
        if "identify" in spec.pipeline:
            found, (model, history) = _identify(experiments, settings, spec.metrics)
            figures.update(found)
            if artefacts is not None:
                _save_model(artefacts, point.index, model, history)
        if "design" in spec.pipeline:
            from cvip_sim.sweep.loop_stages import closed_loop, design

            designs = design(spec, point, model, settings)
            if "closed_loop" in spec.pipeline:
                figures.update(closed_loop(spec, point, designs))
        status, error = STATUS_OK, ""
    except Exception as exc:  # a failed point is a result, not the end of the sweep
        status = STATUS_FAILED
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" (at {last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno})" if last else ""
        error = f"{type(exc).__name__}: {' '.join(str(exc).split())}{where}"
    for m in spec.metrics:
        row[m] = figures.get(m, float("nan")) if status == STATUS_OK else float("nan")
    row["status"] = status
    row["error"] = error
    return row
