"""Preprocessing of roving experiments as in thesis 2-2-9, with a record of every step.

The thesis: "The response data was shaved, detrended and highpass filtered at 3 Hz to
remove spikes and drift ... an input-output delay of 2 samples between every
actuator-sensor pair ... is removed from the data"; the first 40 s of each experiment
identify the model and the remaining 20 s validate it.

Every step is a function ``step(experiments, **parameters)`` that returns new
:class:`~ident.experiment.RovingExperiment` objects (the inputs are never modified) and a
frozen :class:`StepRecord` holding the step's name and *all* its parameters, defaults
included, so a history stored in a dataset (``CampaignMeta.history``) replays exactly with
:func:`preprocess`.

=================  =====================================================================
step               what it does
=================  =====================================================================
``detrend``        remove a least-squares line (or the mean) per channel
``highpass``       Butterworth high-pass, zero-phase (default) or causal
``remove_delay``   shift outputs ``d`` samples earlier relative to the inputs
``split``          first ``train_seconds`` to train, the rest (or the last
                   ``validation_seconds``) to validate; must be the last step
=================  =====================================================================

Which signals are filtered (``signals=``): the thesis names the *response* data
(``signals="outputs"`` reproduces that literally). The default ``"all"`` applies the
same detrend/filter to the inputs as well. A common scalar filter ``F`` commutes with the
plant (``F G u = G F u`` for any MIMO ``G``), so filtering every channel leaves the
input-output map unchanged, whereas filtering the outputs only identifies ``F G``: the
model then needs extra states for a 3 Hz high-pass that is not part of the plant.
Spike shaving is not implemented here.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from ident.experiment import RovingExperiment, check_campaign

__all__ = [
    "SIGNALS",
    "STEP_NAMES",
    "THESIS_STEPS",
    "Preprocessed",
    "StepRecord",
    "detrend",
    "highpass",
    "history_from_json",
    "history_to_json",
    "preprocess",
    "remove_delay",
    "split",
]

#: Choices for the ``signals`` option of :func:`detrend` and :func:`highpass`.
SIGNALS: tuple[str, ...] = ("all", "outputs")


@dataclass(frozen=True)
class StepRecord:
    """What one preprocessing step did: its name and every parameter it used.

    Parameters
    ----------
    name : str
        Step name, one of :data:`STEP_NAMES`.
    parameters : mapping or sequence of (key, value)
        JSON-compatible scalar parameters; stored as a sorted tuple of pairs so the record
        is hashable and immutable.
    """

    name: str
    parameters: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        params = self.parameters
        items = params.items() if isinstance(params, Mapping) else params
        pairs = tuple(sorted((str(k), v) for k, v in items))
        for k, v in pairs:
            if not (v is None or isinstance(v, (bool, int, float, str))):
                raise TypeError(
                    f"parameter {k!r} of step {self.name!r} must be a scalar, got {v!r}"
                )
        object.__setattr__(self, "parameters", pairs)

    @property
    def params(self) -> dict[str, Any]:
        """The parameters as a fresh dict."""
        return dict(self.parameters)

    def as_dict(self) -> dict[str, Any]:
        """``{"name": ..., "parameters": {...}}`` (JSON-serialisable)."""
        return {"name": self.name, "parameters": self.params}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StepRecord:
        """Inverse of :meth:`as_dict`."""
        if set(d) != {"name", "parameters"}:
            raise ValueError(
                f"a step record needs exactly 'name' and 'parameters', got {sorted(d)}"
            )
        return cls(str(d["name"]), dict(d["parameters"]))


def history_to_json(history: Sequence[StepRecord]) -> str:
    """Serialise a history for ``CampaignMeta.history``."""
    return json.dumps([r.as_dict() for r in history], sort_keys=True, allow_nan=False)


def history_from_json(text: str) -> tuple[StepRecord, ...]:
    """Parse a history stored by :func:`history_to_json`."""
    data = json.loads(text)
    if not isinstance(data, list):
        raise ValueError("a preprocessing history must be a JSON list")
    return tuple(StepRecord.from_dict(d) for d in data)


def _experiments(experiments: Sequence[RovingExperiment]) -> list[RovingExperiment]:
    if isinstance(experiments, RovingExperiment):
        raise TypeError("experiments must be a sequence of RovingExperiment, got a single one")
    exps = list(experiments)
    check_campaign(exps)
    return exps


def _check_signals(signals: str) -> None:
    if signals not in SIGNALS:
        raise ValueError(f"signals must be one of {SIGNALS}, got {signals!r}")


def _map_signals(
    e: RovingExperiment, signals: str, fn: Callable[[np.ndarray], np.ndarray]
) -> RovingExperiment:
    def apply(x: np.ndarray) -> np.ndarray:
        return x if x.size == 0 else fn(x)

    u = apply(e.u) if signals == "all" else e.u
    return dataclasses.replace(e, u=u, y_ref=apply(e.y_ref), y_rov=apply(e.y_rov))


def detrend(
    experiments: Sequence[RovingExperiment], *, type: str = "linear", signals: str = "all"
) -> tuple[list[RovingExperiment], StepRecord]:
    """Remove a per-channel trend.

    Parameters
    ----------
    experiments : sequence of RovingExperiment
    type : {"linear", "constant"}
        Least-squares straight line, or the mean only.
    signals : {"all", "outputs"}
        Channels treated (see the module notes).

    Returns
    -------
    list of RovingExperiment, StepRecord

    Raises
    ------
    ValueError
        On an unknown ``type`` or ``signals``.

    References
    ----------
    Thesis 2-2-9 ("detrended"); :func:`scipy.signal.detrend`.
    """
    if type not in ("linear", "constant"):
        raise ValueError(f"type must be 'linear' or 'constant', got {type!r}")
    _check_signals(signals)
    exps = _experiments(experiments)
    out = [_map_signals(e, signals, lambda x: signal.detrend(x, axis=0, type=type)) for e in exps]
    return out, StepRecord("detrend", {"type": type, "signals": signals})


def highpass(
    experiments: Sequence[RovingExperiment],
    *,
    cutoff: float = 3.0,
    order: int = 4,
    zero_phase: bool = True,
    signals: str = "all",
) -> tuple[list[RovingExperiment], StepRecord]:
    """Butterworth high-pass filter, by default zero-phase.

    Parameters
    ----------
    experiments : sequence of RovingExperiment
    cutoff : float
        -3 dB frequency of the designed filter, Hz (3 Hz in the thesis); must lie in
        ``(0, fs/2)`` for every experiment.
    order : int
        Order of the designed Butterworth filter (second-order sections).
    zero_phase : bool
        ``True``: forward-backward filtering (:func:`scipy.signal.sosfiltfilt`): no phase
        shift, so the input-output delay seen by the identification is unchanged, and
        ``|H|^2`` of the design (twice the attenuation in dB; -6 dB at ``cutoff``); needs
        the whole record. ``False``: causal :func:`scipy.signal.sosfilt` as a real-time
        filter would act, with the design's phase lag; it starts in the steady state
        for the first sample (:func:`scipy.signal.sosfilt_zi`), so a constant offset
        causes no start-up transient.
    signals : {"all", "outputs"}
        Channels filtered (see the module notes).

    Returns
    -------
    list of RovingExperiment, StepRecord

    Raises
    ------
    ValueError
        On a cutoff outside ``(0, fs/2)``, a non-positive order, unknown ``signals``, or a
        record too short for forward-backward filtering.

    Notes
    -----
    With the defaults (order 4, zero-phase, 3 Hz) a 0.5 Hz drift is attenuated by about
    ``2 * 20 log10(6^4) = 124`` dB and a 20 Hz signal by ``2e-6`` dB.

    References
    ----------
    Thesis 2-2-9 ("highpass filtered at 3 Hz to remove ... drift").
    """
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}")
    if not isinstance(zero_phase, (bool, np.bool_)):
        raise ValueError(f"zero_phase must be True or False, got {zero_phase!r}")
    _check_signals(signals)
    exps = _experiments(experiments)
    cutoff = float(cutoff)
    out = []
    for k, e in enumerate(exps):
        if not (np.isfinite(cutoff) and 0 < cutoff < e.sample_rate / 2):
            raise ValueError(
                f"cutoff must be in (0, {e.sample_rate / 2}) Hz for experiments[{k}], got {cutoff}"
            )
        sos = signal.butter(int(order), cutoff, btype="highpass", fs=e.sample_rate, output="sos")
        if zero_phase:
            padlen = 3 * (2 * len(sos) + 1)
            if e.n_samples <= padlen:
                raise ValueError(
                    f"experiments[{k}] has {e.n_samples} samples; zero-phase filtering of "
                    f"order {order} needs more than {padlen}"
                )

            def fn(x: np.ndarray, sos: np.ndarray = sos) -> np.ndarray:
                return signal.sosfiltfilt(sos, x, axis=0)
        else:
            zi0 = signal.sosfilt_zi(sos)

            def fn(x: np.ndarray, sos: np.ndarray = sos, zi0: np.ndarray = zi0) -> np.ndarray:
                # Start in the steady state for the first sample, as a filter that has
                # been running: no step transient from an offset at t = 0.
                zi = zi0[:, :, None] * x[0][None, None, :]
                return signal.sosfilt(sos, x, axis=0, zi=zi)[0]

        out.append(_map_signals(e, signals, fn))
    record = StepRecord(
        "highpass",
        {
            "cutoff": cutoff,
            "order": int(order),
            "zero_phase": bool(zero_phase),
            "signals": signals,
        },
    )
    return out, record


def remove_delay(
    experiments: Sequence[RovingExperiment], *, delay: int = 2
) -> tuple[list[RovingExperiment], StepRecord]:
    """Remove a known input-output delay of ``delay`` samples.

    Parameters
    ----------
    experiments : sequence of RovingExperiment
    delay : int
        Samples by which every output lags the inputs (2 in the thesis).

    Returns
    -------
    list of RovingExperiment, StepRecord
        ``u[k] = u_old[k]``, ``y[k] = y_old[k + delay]`` for ``k < N - delay``: the
        first ``delay`` output samples and the last ``delay`` input samples are dropped.

    Raises
    ------
    ValueError
        If ``delay`` is not a non-negative integer smaller than ``N - 1``.

    References
    ----------
    Thesis 2-2-9 ("an input-output delay of 2 samples ... removed").
    """
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
        raise ValueError(f"delay must be a non-negative integer number of samples, got {delay!r}")
    d = int(delay)
    exps = _experiments(experiments)
    out = []
    for k, e in enumerate(exps):
        if d >= e.n_samples - 1:
            raise ValueError(
                f"delay {d} leaves no data in experiments[{k}] ({e.n_samples} samples)"
            )
        n = e.n_samples - d
        out.append(
            dataclasses.replace(e, u=e.u[:n], y_ref=e.y_ref[d : d + n], y_rov=e.y_rov[d : d + n])
        )
    return out, StepRecord("remove_delay", {"delay": d})


def _samples(name: str, seconds: float, fs: float, k: int) -> int:
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"{name} must be a positive number of seconds, got {seconds}")
    exact = seconds * fs
    n = round(exact)
    if not math.isclose(n, exact, rel_tol=1e-9, abs_tol=1e-6):
        raise ValueError(
            f"{name}={seconds} s is not a whole number of samples at {fs} Hz (experiments[{k}])"
        )
    return n


def split(
    experiments: Sequence[RovingExperiment],
    *,
    train_seconds: float = 40.0,
    validation_seconds: float | None = None,
) -> tuple[list[RovingExperiment], list[RovingExperiment], StepRecord]:
    """Split every experiment into a training and a validation part.

    Parameters
    ----------
    experiments : sequence of RovingExperiment
    train_seconds : float
        Length of the training part, taken from the start (40 s in the thesis).
    validation_seconds : float or None
        Length of the validation part, taken from the end; ``None`` takes everything after
        the training part ("the remaining 20 s").

    Returns
    -------
    train, validation : list of RovingExperiment
    record : StepRecord

    Raises
    ------
    ValueError
        If a length is not a positive whole number of samples, the training part is not
        shorter than the record, or the two parts would overlap.

    References
    ----------
    Thesis 2-2-9 (first 40 s identify, remaining 20 s validate).
    """
    exps = _experiments(experiments)
    train, val = [], []
    for k, e in enumerate(exps):
        n = e.n_samples
        n_train = _samples("train_seconds", train_seconds, e.sample_rate, k)
        if n_train >= n:
            raise ValueError(
                f"train_seconds={train_seconds} takes {n_train} samples, experiments[{k}] has "
                f"only {n}: nothing is left to validate"
            )
        start = n_train
        if validation_seconds is not None:
            n_val = _samples("validation_seconds", validation_seconds, e.sample_rate, k)
            start = n - n_val
            if start < n_train:
                raise ValueError(
                    f"train ({n_train}) and validation ({n_val}) samples overlap in "
                    f"experiments[{k}] of {n} samples"
                )
        train.append(e.segment(0, n_train))
        val.append(e.segment(start, n))
    params = {
        "train_seconds": float(train_seconds),
        "validation_seconds": None if validation_seconds is None else float(validation_seconds),
    }
    return train, val, StepRecord("split", params)


_STEPS: dict[str, Callable[..., Any]] = {
    "detrend": detrend,
    "highpass": highpass,
    "remove_delay": remove_delay,
    "split": split,
}
#: Names accepted by :func:`preprocess`.
STEP_NAMES: tuple[str, ...] = tuple(_STEPS)

#: The thesis pipeline of 2-2-9 (without spike shaving).
THESIS_STEPS: tuple[StepRecord, ...] = (
    StepRecord("detrend", {"type": "linear"}),
    StepRecord("highpass", {"cutoff": 3.0}),
    StepRecord("remove_delay", {"delay": 2}),
    StepRecord("split", {"train_seconds": 40.0, "validation_seconds": None}),
)


@dataclass(frozen=True)
class Preprocessed:
    """Result of :func:`preprocess`.

    Attributes
    ----------
    experiments : tuple of RovingExperiment
        The processed experiments; after a ``split`` step, the training parts.
    validation : tuple of RovingExperiment
        The validation parts after a ``split`` step, else empty.
    history : tuple of StepRecord
        Every step as run, with all parameters (store with :func:`history_to_json`).
    """

    experiments: tuple[RovingExperiment, ...]
    validation: tuple[RovingExperiment, ...]
    history: tuple[StepRecord, ...]


StepSpec = StepRecord | str | tuple[str, Mapping[str, Any]] | Mapping[str, Any]


def _as_record(step: StepSpec, k: int) -> StepRecord:
    if isinstance(step, StepRecord):
        return step
    if isinstance(step, str):
        return StepRecord(step)
    if isinstance(step, Mapping):
        return StepRecord.from_dict(step)
    if isinstance(step, tuple) and len(step) == 2 and isinstance(step[1], Mapping):
        return StepRecord(str(step[0]), step[1])
    raise TypeError(
        f"steps[{k}] must be a StepRecord, a name, (name, parameters) or a record dict, "
        f"got {step!r}"
    )


def preprocess(
    experiments: Sequence[RovingExperiment], steps: Sequence[StepSpec] = THESIS_STEPS
) -> Preprocessed:
    """Run preprocessing steps in order and record what they did.

    Parameters
    ----------
    experiments : sequence of RovingExperiment
    steps : sequence
        Each a :class:`StepRecord`, a step name (default parameters), a
        ``(name, parameters)`` pair, or a dict as from :meth:`StepRecord.as_dict` (so a
        stored history replays). ``split`` may only be last. Default :data:`THESIS_STEPS`.

    Returns
    -------
    Preprocessed

    Raises
    ------
    ValueError
        On an unknown step or parameter name, or ``split`` before the last step.
    """
    records = [_as_record(s, k) for k, s in enumerate(steps)]
    exps = _experiments(experiments)
    validation: list[RovingExperiment] = []
    history = []
    for k, rec in enumerate(records):
        if rec.name not in _STEPS:
            raise ValueError(f"steps[{k}]: unknown step {rec.name!r}; choose from {STEP_NAMES}")
        if rec.name == "split" and k != len(records) - 1:
            raise ValueError(f"steps[{k}]: 'split' must be the last step")
        fn = _STEPS[rec.name]
        params = inspect.signature(fn).parameters.values()
        known = {p.name for p in params if p.kind == p.KEYWORD_ONLY}
        unknown = sorted(set(rec.params) - known)
        if unknown:
            raise ValueError(
                f"steps[{k}] ({rec.name}): unknown parameters {unknown}; expected {sorted(known)}"
            )
        result = fn(exps, **rec.params)
        if rec.name == "split":
            exps, validation, done = result
        else:
            exps, done = result
        history.append(done)
    return Preprocessed(tuple(exps), tuple(validation), tuple(history))
