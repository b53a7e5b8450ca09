"""PO-MOESP with sensor roving in one call: :func:`identify_roving` -> :class:`RovingModel`.

Thesis 2-2-2 .. 2-2-7 and Listing B.27: compression of every experiment, order
selection by singular values, merging (Ia, Ib, IIa, IIb), ``(A, C)`` by shift
invariance, ``(B, D)`` by Algorithm 1 or 2, static output weights compensated in
``(C, D)``, and validation in the layout of Tables 2-1 .. 2-10.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ident.bd import bd_compressed, bd_regression
from ident.compress import compress
from ident.experiment import RovingExperiment, check_campaign
from ident.factorise import local_factorisation, reference_factorisation
from ident.merge import MERGE_METHODS
from ident.merge import merge as merge_observability
from ident.shift import ac_from_observability
from ident.simulate import estimate_x0, lsim, vaf, vaf_table
from ident.weighting import rms_weights, unweight, virtual_weights, weight_outputs

if TYPE_CHECKING:
    import control

__all__ = [
    "BD_METHODS",
    "ReferenceObservabilityWarning",
    "RovingModel",
    "RovingSettings",
    "identify_roving",
    "roving_singular_values",
]

BD_METHODS = ("compressed", "regression")


class ReferenceObservabilityWarning(UserWarning):
    """Some roving data is not explained by the state the reference pool observes."""


@dataclass(frozen=True)
class RovingSettings:
    """Settings of :func:`identify_roving` (recorded with the model)."""

    order: int
    s: int
    merge: str
    bd: str
    base: int
    weights: tuple[float, ...]
    stabilize: bool
    observability_tol: float


@dataclass(frozen=True)
class RovingModel:
    """A model identified from a roving campaign.

    Attributes
    ----------
    system : control.StateSpace
        Discrete model (``dt = 1 / sample_rate``) with named inputs and one output per
        virtual sensor: the reference outputs once, then every roving position's
        outputs as ``"pos<position>_<channel>"`` (python-control reserves ``.`` in
        signal names; a ``.`` in a channel name becomes ``_``).
    singular_values : ndarray
        Singular values for order selection (see :class:`ident.merge.MergeResult`).
    settings : RovingSettings
    positions : tuple of int
        Roving position of every training experiment, in output order.
    l0, lj : int
        Reference and roving outputs per experiment.
    ref_names, rov_names : tuple of str
        Channel names of the reference pool and of the roving sensor.
    unexplained : ndarray, shape (J,)
        Fraction of each experiment's roving data that the reference-observed state
        does not explain (:class:`ident.merge.MergeResult`).
    unobservable_positions : tuple of int
        Positions with ``unexplained > settings.observability_tol``: the reference pool
        cannot observe a mode that these roving sensors see, so their outputs (and the
        model) are unreliable at this order.
    x0_train : ndarray or None
        Initial states of the training experiments (Algorithm 2 only), ``(J, n)``.
    compression : str
        ``"cholesky"`` or ``"rq"`` (the fallback).
    """

    system: control.StateSpace
    singular_values: np.ndarray
    settings: RovingSettings
    positions: tuple[int, ...]
    l0: int
    lj: int
    ref_names: tuple[str, ...]
    rov_names: tuple[str, ...]
    unexplained: np.ndarray
    unobservable_positions: tuple[int, ...]
    x0_train: np.ndarray | None
    compression: str

    @property
    def reference_observable(self) -> bool:
        """False if any position is in :attr:`unobservable_positions`."""
        return not self.unobservable_positions

    @property
    def A(self) -> np.ndarray:
        return np.asarray(self.system.A)

    @property
    def B(self) -> np.ndarray:
        return np.asarray(self.system.B)

    @property
    def C(self) -> np.ndarray:
        return np.asarray(self.system.C)

    @property
    def D(self) -> np.ndarray:
        return np.asarray(self.system.D)

    def output_rows(self, position: int) -> np.ndarray:
        """Rows of ``C``/``D`` of an experiment at ``position``: reference, then roving."""
        if position not in self.positions:
            raise KeyError(f"position {position} is not in the model (has {self.positions})")
        j = self.positions.index(position)
        return np.concatenate(
            [np.arange(self.l0), self.l0 + j * self.lj + np.arange(self.lj)]
        ).astype(int)

    def _check(self, experiments: Sequence[RovingExperiment]) -> None:
        m, l0, lj = check_campaign(experiments)
        if (m, l0, lj) != (self.B.shape[1], self.l0, self.lj):
            raise ValueError(
                f"experiments have (m, l0, lj) = {(m, l0, lj)}, the model has "
                f"{(self.B.shape[1], self.l0, self.lj)}"
            )

    def simulate(self, experiments: Sequence[RovingExperiment]) -> list[np.ndarray]:
        """Simulated ``[y_ref, y_rov]`` per experiment, from a least-squares ``x0`` each."""
        self._check(experiments)
        a, b, c, d = self.A, self.B, self.C, self.D
        out = []
        for e in experiments:
            rows = self.output_rows(e.position)
            y = np.hstack([e.y_ref, e.y_rov])
            x0 = estimate_x0(a, b, c[rows], d[rows], e.u, y)
            out.append(lsim(a, b, c[rows], d[rows], e.u, x0))
        return out

    def vaf(self, experiments: Sequence[RovingExperiment]) -> np.ndarray:
        """VAF in percent, shape ``(l0 + lj, J)``: a row per output, a column per experiment."""
        sims = self.simulate(experiments)
        cols = [
            vaf(np.hstack([e.y_ref, e.y_rov]), y_est)
            for e, y_est in zip(experiments, sims, strict=True)
        ]
        return np.stack(cols, axis=1)

    def vaf_table(self, experiments: Sequence[RovingExperiment], **kwargs: int) -> str:
        """:meth:`vaf` in the layout of thesis Tables 2-1 .. 2-10 (:func:`ident.vaf_table`)."""
        values = self.vaf(experiments)
        names = [*self.ref_names, *(f"roving {r}" for r in self.rov_names)]
        return vaf_table(values, names, [e.position for e in experiments], **kwargs)


def _check_experiments(
    experiments: Sequence[RovingExperiment], s: object
) -> tuple[list[RovingExperiment], tuple[int, ...]]:
    """Campaign checks shared by the public entry points; returns the list and positions."""
    if isinstance(experiments, RovingExperiment):
        raise TypeError("experiments must be a sequence of RovingExperiment, not one")
    experiments = list(experiments)
    check_campaign(experiments)
    first = experiments[0]
    n_exp = len(experiments)
    for k, e in enumerate(experiments[1:], start=1):
        if e.n_samples != first.n_samples or not np.array_equal(e.u, first.u):
            raise ValueError(
                f"experiments[{k}] has a different input sequence than experiments[0]: "
                "roving PO-MOESP needs the same input in every experiment (thesis 2-2-2)"
            )
        if e.sample_rate != first.sample_rate:
            raise ValueError(
                f"experiments[{k}] has sample_rate {e.sample_rate}, "
                f"experiments[0] has {first.sample_rate}"
            )
    positions = tuple(int(e.position) for e in experiments)
    if len(set(positions)) != n_exp:
        raise ValueError(f"roving positions must be unique, got {positions}")
    if not isinstance(s, int | np.integer) or s < 2:
        raise ValueError(f"s must be an integer >= 2, got {s!r}")
    return experiments, positions


def _weighted_outputs(
    experiments: Sequence[RovingExperiment], weights: object, l0: int, lj: int
) -> tuple[list[np.ndarray], np.ndarray]:
    ys = [np.hstack([e.y_ref, e.y_rov]) for e in experiments]
    if isinstance(weights, str):
        if weights != "rms":
            raise ValueError(f"weights must be None, 'rms' or an array, got {weights!r}")
        w = rms_weights(ys, l0)
    else:
        w = virtual_weights(weights, l0, lj, len(experiments))
    ys_w = weight_outputs(ys, w, l0, lj)

    return ys_w, w


def roving_singular_values(
    experiments: Sequence[RovingExperiment],
    *,
    s: int,
    merge: str = "IIb",
    base: int = 0,
    weights: object = None,
) -> np.ndarray:
    """Singular values for choosing the order before :func:`identify_roving` (Listing B.22).

    Parameters are those of :func:`identify_roving`. Returns the singular values of the
    reference data of all experiments (``"IIa"``, ``"IIb"``, Eq. 2-42) or of the base
    experiment's data (``"Ia"``, ``"Ib"``, Eq. 2-21), largest first.
    """
    if merge not in MERGE_METHODS:
        raise ValueError(f"merge must be one of {MERGE_METHODS}, got {merge!r}")
    experiments, _ = _check_experiments(experiments, s)
    _, l0, lj = check_campaign(experiments)
    if not 0 <= base < len(experiments):
        raise ValueError(f"base must index an experiment in [0, {len(experiments)}), got {base}")
    ys_w, _ = _weighted_outputs(experiments, weights, l0, lj)
    data = compress(experiments[0].u, ys_w, s, l0)
    if merge in ("IIa", "IIb"):
        return reference_factorisation(data, 1).singular_values
    return local_factorisation(data, base, 1).singular_values


def _signal(name: str) -> str:
    return name.replace(".", "_")


def roving_labels(experiments: Sequence[RovingExperiment]) -> tuple[str, ...]:
    """Channel labels the roving outputs of all ``experiments`` share.

    Lab data name the roving triad the same in every experiment (``"x", "y", "z"``);
    the simulator names it after its mount (``"acc_3_x"`` at position 3), so the shared
    part is the suffix after the last ``_``. Failing both, ``rov1..``.
    """
    names = {tuple(e.rov_names) for e in experiments}
    if len(names) == 1:
        return names.pop()
    suffixes = {tuple(n.rsplit("_", 1)[-1] for n in e.rov_names) for e in experiments}
    if len(suffixes) == 1:
        return suffixes.pop()
    return tuple(f"rov{i + 1}" for i in range(experiments[0].lj))


def identify_roving(
    experiments: Sequence[RovingExperiment],
    *,
    order: int,
    s: int,
    merge: str = "IIb",
    bd: str = "compressed",
    weights: object = None,
    base: int = 0,
    stabilize: bool = False,
    observability_tol: float = 0.1,
    on_unobservable: str = "warn",
) -> RovingModel:
    """Identify one model of all virtual sensors from a roving campaign.

    Parameters
    ----------
    experiments : sequence of RovingExperiment
        The campaign: the same input sequence in every experiment (thesis 2-2-2), one
        roving position per experiment (positions must be unique).
    order : int
        Model order ``n`` (``1 <= n <= s l0``).
    s : int
        PO-MOESP block rows of past and future.
    merge : {"Ia", "Ib", "IIa", "IIb"}
        Merging algorithm (:func:`ident.merge.merge`).
    bd : {"compressed", "regression"}
        ``(B, D)`` by Algorithm 1 (compressed data) or Algorithm 2 (regression with one
        ``x0`` per experiment).
    weights : None, "rms" or array_like
        Static output weights (Listing B.27): ``l0 + lj`` values (the same at every
        position) or ``l0 + J lj`` (one per virtual output); ``"rms"`` weights every
        output by ``1 / RMS`` so that channels in different units count equally. The
        returned model is compensated and maps to the unweighted outputs.
    base : int
        Index of the experiment that provides the basis for Ia, Ib and IIa.
    stabilize : bool
        Move marginally unstable eigenvalues of ``A`` inside the unit circle (warns).
    observability_tol : float
        Threshold on :attr:`RovingModel.unexplained` above which a position is reported
        as seeing modes the reference pool cannot observe.
    on_unobservable : {"warn", "raise"}
        What to do when such a position is found: warn with
        :class:`ReferenceObservabilityWarning` and flag it in
        :attr:`RovingModel.unobservable_positions`, or raise ``ValueError``.

    Returns
    -------
    RovingModel

    Raises
    ------
    ValueError
        Unknown ``merge``/``bd``/``on_unobservable``, different inputs or sample rates
        across experiments, repeated positions, mismatched channel counts, data too
        short for ``s``, ``order`` outside ``[1, s l0]``, bad weights, or (with
        ``on_unobservable="raise"``) modes unobservable from the reference pool.
    TypeError
        If an element of ``experiments`` is not a RovingExperiment.

    Notes
    -----
    The pipeline is that of Listing B.27: weight the outputs; compress every experiment
    (Eq. 2-18); merge into ``O_s(A, [C_0; ...; C_J]) T`` (Eqs. 2-23 .. 2-56); ``(A, C)``
    by shift invariance (2-2-6); ``(B, D)`` by Eq. (2-66) or Eqs. (2-70) .. (2-76); then
    ``C = W^{-1} C_w``, ``D = W^{-1} D_w``.

    A mode that a roving sensor sees but the reference pool does not cannot be placed
    in a common basis (thesis 2-2-5, 2-2-9 Step 4). It shows as roving data outside the
    row space of the reference-observed state sequence; the fraction is reported per
    experiment and positions above ``observability_tol`` are flagged. Increasing the
    order may recover such modes (thesis Step 4 found ``n = 90`` instead of 60).

    References
    ----------
    Thesis 2-2-2 .. 2-2-7, Listings B.21 .. B.27.
    """
    if merge not in MERGE_METHODS:
        raise ValueError(f"merge must be one of {MERGE_METHODS}, got {merge!r}")
    if bd not in BD_METHODS:
        raise ValueError(f"bd must be one of {BD_METHODS}, got {bd!r}")
    if on_unobservable not in ("warn", "raise"):
        raise ValueError(f"on_unobservable must be 'warn' or 'raise', got {on_unobservable!r}")
    experiments, positions = _check_experiments(experiments, s)
    m_all, l0, lj = check_campaign(experiments)
    first = experiments[0]
    n_exp = len(experiments)
    if not isinstance(order, int | np.integer) or not 1 <= order <= s * l0:
        raise ValueError(
            f"order must be an integer in [1, s l0] = [1, {s * l0}] (the state must be "
            f"observable from the reference pool), got {order!r}"
        )
    lv = l0 + n_exp * lj
    if (s - 1) * lv < order:
        raise ValueError(f"shift invariance needs (s-1)(l0 + J lj) >= order, got s = {s}")
    if not 0 <= base < n_exp:
        raise ValueError(f"base must index an experiment in [0, {n_exp}), got {base}")

    ys_w, w = _weighted_outputs(experiments, weights, l0, lj)
    data = compress(first.u, ys_w, s, l0)
    merged = merge_observability(data, order, merge, base=base)
    a, c_w = ac_from_observability(merged.os_ord, lv, stabilize_a=stabilize)
    n = a.shape[0]
    b = np.zeros((n, m_all))
    d_w = np.zeros((lv, m_all))
    x0 = None
    active = data.active_inputs
    m_active, method = data.m, data.method
    if m_active:
        if bd == "compressed":
            b_act, d_act = bd_compressed(a, c_w, data)
        else:
            del data  # the compressed data (GBs at thesis scale) is not needed any more
            b_act, d_act, x0 = bd_regression(a, c_w, first.u[:, active], ys_w, l0)
        b[:, active] = b_act
        d_w[:, active] = d_act
    c, d = unweight(c_w, d_w, w)

    flagged = tuple(
        p for p, h in zip(positions, merged.unexplained, strict=True) if h > observability_tol
    )
    if flagged:
        msg = (
            f"roving positions {flagged} see dynamics the reference pool does not observe "
            f"at order {order} (unexplained fractions "
            f"{np.round(merged.unexplained, 3).tolist()}, tolerance {observability_tol}); "
            "their outputs are unreliable: add reference sensors or raise the order"
        )
        if on_unobservable == "raise":
            raise ValueError(msg)
        warnings.warn(msg, ReferenceObservabilityWarning, stacklevel=2)

    # python-control reserves '.' in signal names (subsystem.signal), hence "pos3_x".
    rov_labels = roving_labels(experiments)
    out_names = [_signal(r) for r in first.ref_names]
    out_names += [f"pos{p}_{_signal(r)}" for p in positions for r in rov_labels]
    # python-control pulls in scipy.signal (seconds on a loaded machine): import it only
    # when a model is built, so that ``import ident`` stays fast.
    import control

    system = control.ss(
        a,
        b,
        c,
        d,
        1.0 / first.sample_rate,
        inputs=[_signal(i) for i in first.input_names],
        outputs=out_names,
    )
    settings = RovingSettings(
        int(order),
        int(s),
        merge,
        bd,
        int(base),
        tuple(float(v) for v in w),
        bool(stabilize),
        float(observability_tol),
    )
    return RovingModel(
        system=system,
        singular_values=merged.singular_values,
        settings=settings,
        positions=positions,
        l0=l0,
        lj=lj,
        ref_names=tuple(first.ref_names),
        rov_names=rov_labels,
        unexplained=merged.unexplained,
        unobservable_positions=flagged,
        x0_train=x0,
        compression=method,
    )
