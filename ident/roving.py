"""PO-MOESP with sensor roving in one call: :func:`identify_roving` -> :class:`RovingModel`.

Thesis 2-2-2 .. 2-2-7 and Listing B.27: compression of every experiment, order
selection by singular values, merging (Ia, Ib, IIa, IIb), ``(A, C)`` by shift
invariance, ``(B, D)`` by Algorithm 1 or 2, static output weights compensated in
``(C, D)``, and validation in the layout of Tables 2-1 .. 2-10. The defaults are the
robust choices (issue 14): Algorithm 2, every input and output scaled to unit RMS
(:mod:`ident.conditioning`), a stable ``A`` with the moved poles reported.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ident.bd import bd_compressed, bd_regression
from ident.compress import compress
from ident.conditioning import input_weights_of, stable_ac
from ident.experiment import RovingExperiment, check_campaign
from ident.factorise import local_factorisation, reference_factorisation
from ident.merge import MERGE_METHODS
from ident.merge import merge as merge_observability
from ident.observability import ObservabilityCheck, check_reference_observability
from ident.order_selection import OrderScan, scan_orders
from ident.simulate import estimate_x0, lsim, vaf, vaf_table
from ident.validation import fit_percent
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
    # Input scaling (u_s = u * input_weights, compensated in B and D); empty for models
    # saved before inputs were scaled by default (their inputs were not scaled).
    input_weights: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        # Files store the tuples as JSON lists; keep the settings comparable.
        for name in ("weights", "input_weights"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))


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
        Share (energy fraction) of each experiment's roving data that the
        reference-observed state does not explain, measured on the merge's own result
        (:func:`ident.observability.unexplained_shares`).
    unobservable_positions : tuple of int
        Positions with ``unexplained > settings.observability_tol``: the reference pool
        cannot observe a mode that these roving sensors see, so their outputs (and the
        model) are unreliable at this order.
    x0_train : ndarray or None
        Initial states of the training experiments (Algorithm 2 only), ``(J, n)``.
    compression : str
        ``"cholesky"`` or ``"rq"`` (the fallback).
    order_scan : OrderScan or None
        The order scan of ``order="auto"`` (:func:`ident.order_selection.scan_orders`).
    observability : ObservabilityCheck or None
        The reference observability check behind :attr:`unexplained`
        (:func:`ident.observability.check_reference_observability`).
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
    order_scan: OrderScan | None = None
    observability: ObservabilityCheck | None = None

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
        """Simulated ``[y_ref, y_rov]`` per experiment, from a least-squares ``x0`` each.

        Raises
        ------
        ValueError
            If a simulation overflows (an unstable model diverging over the record):
            the message names the experiment, the spectral radius of ``A`` and the growth
            over the record, so that no validation figure is computed from overflow.
        """
        self._check(experiments)
        a, b, c, d = self.A, self.B, self.C, self.D
        w_all = np.asarray(self.settings.weights, dtype=float)
        if w_all.size != c.shape[0]:
            w_all = np.ones(c.shape[0])
        out = []
        for e in experiments:
            rows = self.output_rows(e.position)
            y = np.hstack([e.y_ref, e.y_rov])
            # x0 by least squares on the outputs weighted as in the identification, so
            # that one channel's units cannot dominate the fit (Listing B.5 is unweighted;
            # with weights=None it is the same). An unstable A overflows here; the result
            # is checked instead of warning on every sample.
            w = w_all[rows]
            with np.errstate(all="ignore"):
                x0 = estimate_x0(a, b, c[rows] * w[:, None], d[rows] * w[:, None], e.u, y * w)
                y_est = lsim(a, b, c[rows], d[rows], e.u, x0)
                # The VAF and fit need the squares of y_est: they must not overflow.
                energy = float(np.sum(y_est**2)) + float(np.sum(x0**2))
            if not np.isfinite(energy):
                rho = float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0
                growth = e.n_samples * np.log10(rho) if rho > 0 else -np.inf
                raise ValueError(
                    f"cannot validate on the experiment at position {e.position}: the "
                    f"simulation of {e.n_samples} samples overflows (spectral radius "
                    f"of A {rho:.4g}, growth 10^{growth:.0f} over the record); identify "
                    "with stabilize=True or a different order"
                )
            out.append(y_est)
        return out

    def vaf(self, experiments: Sequence[RovingExperiment]) -> np.ndarray:
        """VAF in percent, shape ``(l0 + lj, J)``: a row per output, a column per experiment."""
        sims = self.simulate(experiments)
        cols = [
            vaf(np.hstack([e.y_ref, e.y_rov]), y_est)
            for e, y_est in zip(experiments, sims, strict=True)
        ]
        return np.stack(cols, axis=1)

    def fit(self, experiments: Sequence[RovingExperiment]) -> np.ndarray:
        """Normalised RMS fit in percent (:func:`ident.validation.fit_percent`), shape
        ``(l0 + lj, J)`` like :meth:`vaf` (MATLAB ``compare``'s NRMSE fit)."""
        sims = self.simulate(experiments)
        cols = [
            fit_percent(np.hstack([e.y_ref, e.y_rov]), y_est)
            for e, y_est in zip(experiments, sims, strict=True)
        ]
        return np.stack(cols, axis=1)

    def output_names(self) -> list[str]:
        """Row names of :meth:`vaf` and :meth:`fit`: reference, then ``roving <channel>``."""
        return [*self.ref_names, *(f"roving {r}" for r in self.rov_names)]

    def vaf_table(self, experiments: Sequence[RovingExperiment], **kwargs: int) -> str:
        """:meth:`vaf` in the layout of thesis Tables 2-1 .. 2-10 (:func:`ident.vaf_table`)."""
        values = self.vaf(experiments)
        return vaf_table(values, self.output_names(), [e.position for e in experiments], **kwargs)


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
        if e.n_samples != first.n_samples:
            raise ValueError(
                f"experiments[{k}] has {e.n_samples} samples but experiments[0] has "
                f"{first.n_samples}: every experiment needs input and output records of "
                "one length (cut them with RovingExperiment.segment)"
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


def _scaled_inputs(
    experiments: Sequence[RovingExperiment], input_weights: object
) -> tuple[np.ndarray | list[np.ndarray], np.ndarray]:
    """The scaled input and the input scale ``v`` (``"rms"``: over all records): one array
    when every experiment has the same input record (thesis 2-2-2, its fast path), else a
    list of every experiment's own record (issue 16, item 5)."""
    first = experiments[0]
    if all(np.array_equal(e.u, first.u) for e in experiments[1:]):
        v_in = input_weights_of(first.u, input_weights)
        return first.u * v_in, v_in
    v_in = input_weights_of(np.vstack([e.u for e in experiments]), input_weights)
    return [e.u * v_in for e in experiments], v_in


def _active_columns(u: np.ndarray | list[np.ndarray], active: np.ndarray) -> object:
    """``u[:, active]`` of the shared input or of every experiment's."""
    if isinstance(u, list):
        return [x[:, active] for x in u]
    return u[:, active]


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
    weights: object = "rms",
    input_weights: object = "rms",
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
    data = compress(_scaled_inputs(experiments, input_weights)[0], ys_w, s, l0)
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
    order: int | str,
    s: int,
    merge: str = "IIb",
    bd: str = "regression",
    weights: object = "rms",
    input_weights: object = "rms",
    base: int = 0,
    stabilize: bool = True,
    observability_tol: float = 0.1,
    on_unobservable: str = "warn",
    scan_options: Mapping[str, object] | None = None,
) -> RovingModel:
    """Identify one model of all virtual sensors from a roving campaign.

    Parameters
    ----------
    experiments : sequence of RovingExperiment
        The campaign, one roving position per experiment (positions must be unique),
        all records of one length. The thesis uses the same input sequence in every
        experiment (2-2-2); each experiment may also have its own input record, for the
        compression, the merge, both ``(B, D)`` algorithms and ``order="auto"``. Equal
        records take the thesis' path, with the same result.
    order : int or "auto"
        Model order ``n`` (``1 <= n <= s l0``), or ``"auto"``: chosen by the held-out
        validation of :func:`ident.order_selection.scan_orders` (kept in
        :attr:`RovingModel.order_scan`), then identified on all of ``experiments``.
    s : int
        PO-MOESP block rows of past and future.
    merge : {"Ia", "Ib", "IIa", "IIb"}
        Merging algorithm (:func:`ident.merge.merge`).
    bd : {"regression", "compressed"}
        ``(B, D)`` by Algorithm 2 (regression with one ``x0`` per experiment, the
        default) or Algorithm 1 (compressed data, the thesis' Listing B.27 setting).
        Algorithm 2 minimises the simulation error on the training data given
        ``(A, C)``; Algorithm 1 is faster but not robust to a model structure that
        does not fit (thesis 2-2-7): on undermodelled or slightly nonlinear data it was
        measured tens of VAF points worse, never more than a few tenths better.
    weights : "rms", None or array_like
        Static output weights (Listing B.27): ``"rms"`` (default) weights every output
        by ``1 / RMS``, so that the result does not depend on the units of any channel;
        ``None`` is the thesis' unweighted fit; or ``l0 + lj`` values (the same at every
        position) or ``l0 + J lj`` (one per virtual output). The returned model is
        compensated and maps to the unweighted outputs.
    input_weights : "rms", None or array_like
        Static input scaling ``u_s = u diag(v)``, compensated in ``B`` and ``D`` and
        recorded in :attr:`RovingSettings.input_weights`: ``"rms"`` (default, ``1 / RMS``
        per actuated input, over the records of all experiments), ``None`` (none, the
        thesis), or ``m`` positive values.
    base : int
        Index of the experiment that provides the basis for Ia, Ib and IIa.
    stabilize : bool
        Move eigenvalues of ``A`` on or outside the unit circle radially to
        ``|z| = 1 - 1e-8`` (Listing B.27) before ``(B, D)`` are estimated, with a
        :class:`ident.StabilityWarning` that lists every moved pole (frequency, ``|z|``
        before and after). Default ``True``; ``False`` keeps the unstable estimate
        (warns; its validation then raises if the simulation diverges).
    observability_tol : float
        Threshold on :attr:`RovingModel.unexplained` (an energy share in ``(0, 1)``,
        :func:`ident.observability.unexplained_shares`) above which a position is
        reported as seeing modes the reference pool cannot observe.
    on_unobservable : {"warn", "raise"}
        What to do when such a position is found: warn with
        :class:`ReferenceObservabilityWarning` and flag it in
        :attr:`RovingModel.unobservable_positions`, or raise ``ValueError``; the message
        names positions, shares and the order at which the shares pass (scan or search).
    scan_options : mapping, optional
        More keywords of :func:`ident.order_selection.scan_orders` for ``order="auto"``.

    Returns
    -------
    RovingModel

    Raises
    ------
    ValueError
        Unknown ``merge``/``bd``/``on_unobservable``, different record lengths or sample
        rates across experiments, inputs that do not excite the same channels in every
        experiment, repeated positions, mismatched
        channel counts, data too short for ``s``, ``order`` outside ``[1, s l0]``, bad
        weights or input weights, ``(B, D)`` that overflow (an unstable ``A`` kept with
        ``stabilize=False``), or (with ``on_unobservable="raise"``) modes unobservable
        from the reference pool.
    TypeError
        If an element of ``experiments`` is not a RovingExperiment.

    Notes
    -----
    The pipeline is that of Listing B.27: weight the outputs (and scale the inputs);
    compress every experiment (Eq. 2-18); merge into ``O_s(A, [C_0; ...; C_J]) T``
    (Eqs. 2-23 .. 2-56); ``(A, C)`` by shift invariance (2-2-6), stabilised; ``(B, D)``
    by Eqs. (2-70) .. (2-76) or Eq. (2-66); then ``C = W^{-1} C_w``,
    ``D = W^{-1} D_w V``, ``B = B_s V`` with ``V = diag(input_weights)``.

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
    if isinstance(order, str):
        if order != "auto":
            raise ValueError(f"order must be an integer or 'auto', got {order!r}")
    elif not isinstance(order, int | np.integer) or not 1 <= order <= s * l0:
        raise ValueError(
            f"order must be an integer in [1, s l0] = [1, {s * l0}] (the state must be "
            f"observable from the reference pool) or 'auto', got {order!r}"
        )
    lv = l0 + n_exp * lj
    if not isinstance(order, str) and (s - 1) * lv < order:
        raise ValueError(f"shift invariance needs (s-1)(l0 + J lj) >= order, got s = {s}")
    if not 0 <= base < n_exp:
        raise ValueError(f"base must index an experiment in [0, {n_exp}), got {base}")

    ys_w, w = _weighted_outputs(experiments, weights, l0, lj)
    u_s, v_in = _scaled_inputs(experiments, input_weights)
    scan = None
    if isinstance(order, str):
        scan = scan_orders(
            u_s,
            ys_w,
            l0,
            s=s,
            positions=positions,
            merge=merge,
            bd=bd,
            base=base,
            stabilize_a=stabilize,
            observability_tol=observability_tol,
            sample_rate=first.sample_rate,
            **dict(scan_options or {}),
        )
        order = scan.order
    data = compress(u_s, ys_w, s, l0)
    merged = merge_observability(data, order, merge, base=base)
    # The assumption of every merge (thesis 2-2-5), measured on this merge's own result.
    observability = check_reference_observability(
        data,
        merged.os_ord,
        positions,
        method=merge,
        base=base,
        tol=observability_tol,
        scan=scan,
        sample_rate=first.sample_rate,
        channel_names=roving_labels(experiments),
    )
    a, c_w = stable_ac(merged.os_ord, lv, stabilize, 1.0 / first.sample_rate)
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
            # An unstable A (stabilize=False) makes the regressors C A^k overflow; the
            # result is checked below instead of warning on every overflow.
            with np.errstate(over="ignore", invalid="ignore"):
                b_act, d_act, x0 = bd_regression(a, c_w, _active_columns(u_s, active), ys_w, l0)
        if not (np.all(np.isfinite(b_act)) and np.all(np.isfinite(d_act))):
            rho = float(np.max(np.abs(np.linalg.eigvals(a))))
            raise ValueError(
                f"(B, D) by {bd} are not finite: the estimated A has spectral radius "
                f"{rho:.4g}, so its response over {first.n_samples} samples overflows; "
                "identify with stabilize=True (the default) or a different order"
            )
        b[:, active] = b_act
        d_w[:, active] = d_act
    c, d = unweight(c_w, d_w * v_in, w)
    b = b * v_in

    flagged = observability.flagged
    if flagged:
        msg = observability.message()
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
        tuple(float(v) for v in v_in),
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
        unexplained=observability.shares,
        unobservable_positions=flagged,
        x0_train=x0,
        compression=method,
        order_scan=scan,
        observability=observability,
    )
