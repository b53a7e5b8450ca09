"""One point of a sweep: campaign -> identify, as a pure function of (spec, index).

:func:`run_point` is the task every engine runs (in this process, a process pool or a
Dask cluster): it simulates the point's campaign in memory
(:func:`cvip_sim.experiments.campaign.run_experiment`, no file), identifies it with
:func:`ident.identify_roving` on the leading ``train_fraction`` of every record and scores
the model on the rest (validation VAF, thesis Tables 2-1 .. 2-10), after the thesis'
preprocessing as ``cvip-sim identify`` does it (detrend, 3 Hz high-pass, removal of the
2-sample delay; ``identify.preprocess = "none"`` skips it). Whatever a point
raises becomes a row with status ``"failed"`` and the error text, so one bad point never
stops a sweep.
"""

from __future__ import annotations

import traceback
import warnings
from typing import Any

import numpy as np

from cvip_sim.sweep.spec import SweepSpec

__all__ = ["STATUS_FAILED", "STATUS_OK", "run_point"]

STATUS_OK = "ok"
STATUS_FAILED = "failed"


def _campaign(spec: SweepSpec, point, phase: str | None):
    from cvip_sim.experiments.campaign import run_experiment

    cspec = spec.campaign_spec(point)
    params = spec.platform_params(point)
    phase = phase or cspec.phases[0]
    results = [run_experiment(cspec, p, phase, params) for p in cspec.positions]
    figures = {"clipped": float(sum(sum(r.clipped.values()) for r in results))}
    return [r.experiment for r in results], figures


def _identify(experiments, settings: dict[str, Any]) -> dict[str, float]:
    from ident import identify_roving

    if settings["preprocess"] == "thesis":
        from ident.preprocess import preprocess

        steps = [
            ("detrend", {"type": "linear"}),
            ("highpass", {"cutoff": float(settings["highpass"])}),
            ("remove_delay", {"delay": int(settings["delay"])}),
        ]
        experiments = list(preprocess(experiments, steps).experiments)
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
    return {
        "vaf_min": float(np.min(vaf)),
        "vaf_median": float(np.median(vaf)),
        "vaf_roving_min": float(np.min(vaf[l0:])),
        "vaf_roving_median": float(np.median(vaf[l0:])),
        "vaf_reference_median": float(np.median(vaf[:l0])),
        "fit_median": float(np.median(fit)),
        "order": float(model.A.shape[0]),
        "spectral_radius": float(np.max(np.abs(np.linalg.eigvals(model.A)))),
    }


def run_point(spec: SweepSpec, index: int) -> dict[str, Any]:
    """Run point ``index`` of ``spec`` and return its row.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    index : int
        Point index, ``0 <= index < len(spec)``.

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
        settings = spec.identify_settings(point)
        experiments, figures = _campaign(spec, point, settings["phase"] or None)
        if "identify" in spec.pipeline:
            figures.update(_identify(experiments, settings))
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
