"""Model order from the data: held-out validation, information criteria, thesis 4-2-2.

:func:`scan_orders` identifies a roving campaign at every order of a range from one
compression of the estimation part of each experiment and one set of SVDs
(:class:`ident.merge_scan.MergeBasis`: the ``(A, C)`` of every order come from the same
singular vectors), and scores each order by

- the validation VAF of the merged model on a held-out part of every experiment (the
  last ``holdout`` fraction; ``x0`` fitted on it, as in thesis 2-2-9);
- AIC and BIC of the simulation errors on the estimation part (formulas in
  :func:`scan_orders`), as MATLAB's ``n4sid``/``aic`` and SIPPY's ``IC`` options offer;
- the thesis' future-work measure (4-2-2): the share of the roving data that the
  reference-observed state leaves unexplained (:func:`ident.observability.unexplained_shares`);
- a stabilisation diagram (:class:`StabilisationDiagram`): pole frequency and damping
  against the order, with poles marked stable (``|z| < 1``) and consistent (found again
  at the previous order).

It stops once the held-out loss has not improved for ``patience`` orders and records
which criterion chose the order and why.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ident.bd import bd_compressed, bd_regression
from ident.compress import CompressionWarning, compress, input_records
from ident.merge_scan import MergeBasis
from ident.observability import unexplained_shares
from ident.shift import StabilityWarning, ac_from_observability, stabilize
from ident.simulate import estimate_x0, lsim, vaf

__all__ = ["CRITERIA", "OrderScan", "StabilisationDiagram", "scan_orders", "stabilisation_diagram"]

CRITERIA = ("validation", "aic", "bic", "unexplained")


@dataclass(frozen=True)
class StabilisationDiagram:
    """Poles of the models of an order scan, one entry per pole (upper half plane).

    Attributes
    ----------
    order : ndarray of int, shape (P,)
        Model order of every pole.
    frequency : ndarray, shape (P,)
        ``|ln z| f_s / (2 pi)`` in Hz.
    damping : ndarray, shape (P,)
        ``-Re(ln z) / |ln z|``.
    magnitude : ndarray, shape (P,)
        ``|z|``.
    stable : ndarray of bool, shape (P,)
        ``|z| < 1``.
    consistent : ndarray of bool, shape (P,)
        A pole of the previous scanned order lies within ``freq_tol`` (relative) in
        frequency and ``damping_tol`` (relative, at least ``damping_tol * 0.01``) in
        damping: the classic "stable pole" of a stabilisation diagram.
    sample_rate : float
    freq_tol, damping_tol : float
    """

    order: np.ndarray
    frequency: np.ndarray
    damping: np.ndarray
    magnitude: np.ndarray
    stable: np.ndarray
    consistent: np.ndarray
    sample_rate: float
    freq_tol: float
    damping_tol: float


def stabilisation_diagram(
    orders: Sequence[int],
    a_matrices: Sequence[np.ndarray],
    sample_rate: float,
    *,
    freq_tol: float = 0.01,
    damping_tol: float = 0.05,
) -> StabilisationDiagram:
    """Stabilisation diagram of a sequence of models (one ``A`` per order).

    Parameters
    ----------
    orders : sequence of int
        Increasing model orders.
    a_matrices : sequence of ndarray
        ``A`` of every order (``None`` for an order without a model).
    sample_rate : float
        Samples per second (poles ``z`` map to ``s = f_s ln z``).
    freq_tol, damping_tol : float
        Relative tolerances for a pole to count as consistent with the previous order.

    Returns
    -------
    StabilisationDiagram
    """
    if not (np.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate must be a positive number, got {sample_rate!r}")
    if len(orders) != len(a_matrices):
        raise ValueError(f"{len(orders)} orders but {len(a_matrices)} A matrices")
    rows, prev = [], None
    for order, a in zip(orders, a_matrices, strict=True):
        if a is None or np.asarray(a).size == 0:
            prev = None
            continue
        z = np.linalg.eigvals(np.asarray(a, dtype=float))
        z = z[(z.imag >= 0) & (np.abs(z) > 1e-12)]  # one of each conjugate pair
        lam = np.log(z.astype(complex)) * sample_rate
        f = np.abs(lam) / (2 * np.pi)
        zeta = -lam.real / np.maximum(np.abs(lam), np.finfo(float).tiny)
        cons = np.zeros(z.size, dtype=bool)
        if prev is not None and prev[0].size:
            df = np.abs(f[:, None] - prev[0][None, :]) <= freq_tol * np.maximum(f[:, None], 1e-12)
            dz = np.abs(zeta[:, None] - prev[1][None, :]) <= damping_tol * np.maximum(
                np.abs(zeta[:, None]), 0.01
            )
            cons = np.any(df & dz, axis=1)
        rows.append((np.full(z.size, int(order)), f, zeta, np.abs(z), np.abs(z) < 1, cons))
        prev = (f, zeta)
    cat = [np.concatenate([r[k] for r in rows]) if rows else np.zeros(0) for k in range(6)]
    return StabilisationDiagram(
        order=cat[0].astype(int),
        frequency=cat[1].astype(float),
        damping=cat[2].astype(float),
        magnitude=cat[3].astype(float),
        stable=cat[4].astype(bool),
        consistent=cat[5].astype(bool),
        sample_rate=float(sample_rate),
        freq_tol=float(freq_tol),
        damping_tol=float(damping_tol),
    )


@dataclass(frozen=True)
class OrderScan:
    """Result of :func:`scan_orders` (one entry per scanned order).

    Attributes
    ----------
    orders : ndarray of int, shape (K,)
    spectral_radius : ndarray, shape (K,)
        Of ``A`` as estimated (before any stabilisation); NaN where no model.
    vaf_mean, vaf_min : ndarray, shape (K,)
        Held-out VAF in percent, mean and minimum over every output of every
        experiment; NaN for unstable (not stabilised) models or failed ``(B, D)``.
    aic, bic : ndarray, shape (K,)
        Information criteria on the estimation part (formulas in :func:`scan_orders`).
    n_parameters : ndarray of int, shape (K,)
    unexplained : ndarray, shape (K, J)
        Unexplained share of every experiment's roving data per order.
    order : int
        The chosen order.
    criterion : str
        The criterion that chose it (one of :data:`CRITERIA`).
    choices : dict
        The order every criterion would choose (``None`` if it has no valid order).
    reason : str
        Why the scan chose ``order`` and why it stopped.
    stopped : str
        Why the scan stopped.
    diagram : StabilisationDiagram
    singular_values : ndarray
        Of the merge's order-selection SVD (estimation part).
    positions : tuple of int
    holdout : float
    observability_tol : float
    notes : tuple of str
        Per-order problems (failed ``(B, D)``, ...).
    """

    orders: np.ndarray
    spectral_radius: np.ndarray
    vaf_mean: np.ndarray
    vaf_min: np.ndarray
    aic: np.ndarray
    bic: np.ndarray
    n_parameters: np.ndarray
    unexplained: np.ndarray
    order: int
    criterion: str
    choices: dict
    reason: str
    stopped: str
    diagram: StabilisationDiagram
    singular_values: np.ndarray
    positions: tuple[int, ...]
    holdout: float
    observability_tol: float
    notes: tuple[str, ...]

    def table(self) -> str:
        """The scan as a text table, the chosen order marked ``*``, unstable ``!``."""
        d_aic = self.aic - np.nanmin(self.aic) if np.isfinite(self.aic).any() else self.aic
        d_bic = self.bic - np.nanmin(self.bic) if np.isfinite(self.bic).any() else self.bic
        head = (
            f"{'order':>6} {'radius':>7} {'held-out VAF mean':>17} {'min':>6} "
            f"{'dAIC':>10} {'dBIC':>10} {'unexplained max':>15}"
        )
        lines = [head, "-" * len(head)]
        for k, n in enumerate(self.orders):
            mark = "*" if n == self.order else ("!" if self.spectral_radius[k] >= 1 else " ")
            lines.append(
                f"{n:>5}{mark} {self.spectral_radius[k]:>7.4f} {self.vaf_mean[k]:>16.2f}% "
                f"{self.vaf_min[k]:>5.1f}% {d_aic[k]:>10.4g} {d_bic[k]:>10.4g} "
                f"{100 * np.max(self.unexplained[k], initial=0.0):>14.2f}%"
            )
        return "\n".join(lines)


def _n_parameters(n: int, m: int, lv: int, n_exp: int) -> int:
    # (A, B, C, D) up to a similarity transform, and one initial state per experiment.
    return n * (m + lv) + lv * m + n_exp * n


def _log_det(e: np.ndarray, y: np.ndarray) -> float:
    """``log det(E^T E / N)`` of the errors scaled by each output's RMS (unit-free)."""
    rms = np.sqrt(np.mean(y**2, axis=0))
    en = e / np.where(rms > 0, rms, 1.0)
    cov = en.T @ en / e.shape[0]
    return float(np.linalg.slogdet(cov + 1e-15 * np.eye(cov.shape[0]))[1])


def _free_fit(a: np.ndarray, c: np.ndarray, resid: np.ndarray) -> np.ndarray:
    """``resid - C A^k x0`` with the least-squares ``x0`` (Listing B.5 on the residual)."""
    n, l = a.shape[0], c.shape[0]
    none_in = np.zeros((n, 0)), np.zeros((l, 0)), np.zeros((resid.shape[0], 0))
    x0 = estimate_x0(a, none_in[0], c, none_in[1], none_in[2], resid)
    return resid - lsim(a, none_in[0], c, none_in[1], none_in[2], x0)


def _max_order(basis: MergeBasis, s: int, l0: int, lj: int, n_exp: int, bd: str) -> int:
    lv = l0 + n_exp * lj
    limit = min(basis.max_order, (s - 1) * lv)  # shift invariance: (s - 1) lv >= n
    if bd == "compressed":
        # Algorithm 1 needs s l_k >= n + l_k for every sensor pool (Eq. 2-68).
        limit = min(limit, (s - 1) * (min(l0, lj) if lj else l0))
    return int(limit)


def _score_order(
    basis: MergeBasis,
    n: int,
    fit: list[np.ndarray],
    ys: list[np.ndarray],
    u_fit: list[np.ndarray],
    u_val: list[np.ndarray],
    index: np.ndarray,
    bd: str,
    stabilize_a: bool,
    notes: list[str],
) -> tuple:
    """One row of the scan: (order, radius, vaf mean, vaf min, AIC, BIC, d, shares, A).

    ``u_fit``/``u_val`` hold the distinct input records (one for the thesis' shared
    input), ``u_fit[index[j]]`` is experiment ``j``'s."""
    data = basis.data
    l0, lj, n_exp = data.l0, data.lj, data.n_experiments
    lv = l0 + n_exp * lj
    active = data.active_inputs
    m_act, m_all = int(active.sum()), u_fit[0].shape[1]
    n_fit = u_fit[0].shape[0]
    os_n = basis.os_ord(n)
    shares = unexplained_shares(data, os_n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StabilityWarning)
        a, c = ac_from_observability(os_n, lv)
    radius = float(np.max(np.abs(np.linalg.eigvals(a))))
    a_raw = a  # the diagram shows the poles as estimated, unstable ones included
    if stabilize_a and radius >= 1:
        a = stabilize(a)
    d_par = _n_parameters(n, m_act, lv, n_exp)
    failed = (n, radius, np.nan, np.nan, np.nan, np.nan, d_par, shares, a_raw)
    if radius >= 1 and not stabilize_a:
        return failed  # an unstable model cannot be simulated on the held-out part
    b = np.zeros((n, m_all))
    d = np.zeros((lv, m_all))
    try:
        if m_act and bd == "compressed":
            b[:, active], d[:, active] = bd_compressed(a, c, data)
        elif m_act:
            u_act = [u_fit[g][:, active] for g in index] if len(u_fit) > 1 else u_fit[0][:, active]
            b_a, d_a, _ = bd_regression(a, c, u_act, fit, l0)
            b[:, active], d[:, active] = b_a, d_a
    except (ValueError, np.linalg.LinAlgError) as exc:
        notes.append(f"order {n}: (B, D) failed: {exc}")
        return failed
    vafs, v_sum = [], 0.0
    with np.errstate(all="ignore"):
        # One zero-state response of all virtual outputs per input record and part (with
        # the thesis' shared input: one for the campaign); each experiment then only fits
        # its free response C_j A^k x0 (a model without inputs), which is what
        # estimate_x0 + lsim per experiment give.
        zero_fit = [lsim(a, b, c, d, u) for u in u_fit]
        zero_val = [lsim(a, b, c, d, u) for u in u_val]
        for j in range(n_exp):
            r = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
            yv = ys[j][n_fit:]
            e_val = _free_fit(a, c[r], yv - zero_val[index[j]][:, r])
            vafs.append(vaf(yv, yv - e_val))
            e_fit = _free_fit(a, c[r], fit[j] - zero_fit[index[j]][:, r])
            v_sum += n_fit * _log_det(e_fit, fit[j])
    cells = np.concatenate(vafs)
    if not np.all(np.isfinite(cells)):
        notes.append(f"order {n}: the simulation overflowed")
        return failed
    aic = v_sum + 2 * d_par
    bic = v_sum + d_par * np.log(n_exp * n_fit)
    return (n, radius, float(cells.mean()), float(cells.min()), aic, bic, d_par, shares, a_raw)


#: Held-out loss (100 - mean VAF, percent points) below which the model explains the
#: data and the default patience is :data:`_PATIENCE` orders.
_EXPLAINED_LOSS = 1.0
_PATIENCE = 8
#: Smallest drop of the held-out loss, in percent points, that counts as an improvement.
_MIN_GAIN = 0.05


def _improves(loss: float, best: float, rtol: float, atol: float) -> bool:
    """A drop beyond the choice's own tolerance: ``loss`` would not be chosen as "within
    rtol of ``best``" the other way round, and it is more than :data:`_MIN_GAIN` points
    (the last digits of a VAF near 100 % move with every order)."""
    if best == np.inf:
        return True
    return loss * (1 + rtol) + atol < best and best - loss > max(_MIN_GAIN, atol)


def _default_patience(best: float, best_order: int) -> int:
    """Orders to scan past the best one when ``patience`` is None (see scan_orders)."""
    if best <= _EXPLAINED_LOSS:
        return _PATIENCE
    return max(_PATIENCE, 2 * best_order)


def scan_orders(
    u: np.ndarray,
    ys: Sequence[np.ndarray],
    l0: int,
    *,
    s: int,
    positions: Sequence[int],
    merge: str = "IIb",
    bd: str = "compressed",
    base: int = 0,
    orders: Sequence[int] | None = None,
    holdout: float = 0.25,
    criterion: str = "validation",
    rtol: float = 0.1,
    atol: float = 1e-4,
    patience: int | None = None,
    stabilize_a: bool = False,
    observability_tol: float = 0.1,
    sample_rate: float = 1.0,
) -> OrderScan:
    """Scan model orders of a roving campaign and choose one from the data.

    Parameters
    ----------
    u : ndarray, shape (N, m), or list or tuple of J such arrays
        Input shared by all experiments (thesis 2-2-2), or one record per experiment
        (:func:`ident.compress.input_records`).
    ys : sequence of ndarray, each (N, l0 + lj)
        Outputs per experiment (reference channels first), as identified (weighted).
    l0 : int
        Reference outputs.
    s : int
        PO-MOESP block rows.
    positions : sequence of int
        Roving position of every experiment.
    merge, bd, base, stabilize_a
        As :func:`ident.identify_roving` (``stabilize_a`` moves unstable poles inside
        the unit circle before ``(B, D)``).
    orders : sequence of int, optional
        Orders to scan; default ``1 .. n_max`` with ``n_max`` the largest order the
        data, shift invariance (``(s-1)(l0 + J lj) >= n``) and, for Algorithm 1, Eq.
        (2-68) (``(s-1) l_k >= n``) allow.
    holdout : float
        Trailing fraction of every experiment held out for validation, in ``(0, 0.9]``.
    criterion : {"validation", "aic", "bic", "unexplained"}
        What chooses the order (the others are reported).
    rtol, atol : float
        ``"validation"`` chooses the smallest order whose held-out loss
        ``L(n) = 100 - mean VAF`` (percent points) satisfies
        ``L(n) <= (1 + rtol) min L + atol``, among the orders whose estimated ``A`` is
        stable if there are any (else among the stabilised ones).
    patience : int, optional
        Stop when ``L`` has not improved for this many scanned orders; an improvement
        is a drop beyond the choice's own tolerance (``L (1 + rtol) + atol`` below the
        best) and by more than 0.05 points. None (default): 8 orders once the best
        ``L`` is under 1 point (the model explains the data), else ``max(8, 2 n_best)``
        past the best order ``n_best``. A structure's modes come in groups, and the
        loss can stay flat over many orders before the next group enters: on a 60 s
        ideal campaign (positions 2-7, s = 30) it stayed at 10-11 % from order 13 to 27
        and fell to 0.17 % at 33, where a fixed patience of 8 stopped the scan at 26.
    observability_tol : float
        Tolerance on the unexplained share (for ``"unexplained"`` and the report).
    sample_rate : float
        For the stabilisation diagram.

    Returns
    -------
    OrderScan

    Raises
    ------
    ValueError
        Bad ``criterion``, ``holdout``, ``orders``, data too short, or no order gave a
        model the criterion can rank.

    Notes
    -----
    Information criteria, with ``e_j`` the simulation error of experiment ``j`` on its
    estimation part (``N_e`` samples, ``x0`` fitted by least squares), every output
    divided by its RMS, ``d(n) = n (m + l_v) + l_v m + J n`` the free parameters (the
    model up to a similarity transform and one ``x0`` per experiment) and
    ``V(n) = sum_j N_e ln det(e_j^T e_j / N_e)`` (``-2 ln L`` of Gaussian errors up to a
    constant; MATLAB ``aic``'s ``N log det(E'E/N)``)::

        AIC(n) = V(n) + 2 d(n)
        BIC(n) = V(n) + d(n) ln(J N_e)

    The model of every order is simulated, not predicted: the roving model has no
    Kalman gain (thesis 4-2-2 lists it as future work).

    References
    ----------
    Thesis 4-2-2; Akaike (1974); Schwarz (1978); Ljung, System Identification (1999),
    §16.4 (order selection, cross-validation); Peeters & De Roeck (2001) for the
    stabilisation diagram.
    """
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    if not 0 < holdout <= 0.9:
        raise ValueError(f"holdout must be in (0, 0.9], got {holdout!r}")
    if patience is not None and (not isinstance(patience, int | np.integer) or patience < 1):
        raise ValueError(f"patience must be a positive integer or None, got {patience!r}")
    ys = [np.asarray(y, dtype=float) for y in ys]
    records, index = input_records(u, len(ys))
    n_exp, n_samples = len(ys), records[0].shape[0]
    positions = tuple(int(p) for p in positions)
    if len(positions) != n_exp:
        raise ValueError(f"positions has {len(positions)} entries for {n_exp} experiments")
    n_fit = n_samples - round(holdout * n_samples)
    if n_samples - n_fit < 10:
        raise ValueError(
            f"holdout {holdout} leaves {n_samples - n_fit} held-out samples of {n_samples}: "
            "need at least 10"
        )
    lj = ys[0].shape[1] - l0
    u_fit, u_val = [r[:n_fit] for r in records], [r[n_fit:] for r in records]
    fit = [y[:n_fit] for y in ys]
    with warnings.catch_warnings():
        # The final identification reports these; the scan's are about the same data.
        warnings.simplefilter("ignore", CompressionWarning)
        data = compress(u_fit[0] if len(records) == 1 else [u_fit[g] for g in index], fit, s, l0)
    basis = MergeBasis(data, merge, base=base)
    n_max = _max_order(basis, s, l0, lj, n_exp, bd)
    if orders is None:
        orders = range(1, n_max + 1)
    orders = sorted({int(k) for k in orders})
    if not orders or orders[0] < 1 or orders[-1] > n_max:
        raise ValueError(f"orders must lie in [1, {n_max}] for this data, got {orders}")
    rows = []  # (order, radius, vaf_mean, vaf_min, aic, bic, d, shares, A or None)
    notes: list[str] = []
    best, best_order, since = np.inf, 0, 0
    stopped = f"every order up to {orders[-1]} scanned"
    for n in orders:
        row = _score_order(basis, n, fit, ys, u_fit, u_val, index, bd, stabilize_a, notes)
        rows.append(row)
        loss = 100.0 - row[2]
        if np.isfinite(loss) and _improves(loss, best, rtol, atol):
            best, best_order, since = loss, n, 0
        else:
            since += 1
        wait = patience if patience is not None else _default_patience(best, best_order)
        if np.isfinite(best) and since >= wait and n != orders[-1]:
            stopped = (
                f"stopped after order {n}: the held-out loss has not improved for {wait} orders"
            )
            break

    cols = list(zip(*rows, strict=True))
    o = np.array(cols[0], dtype=int)
    radius = np.array(cols[1], dtype=float)
    vmean, vmin = np.array(cols[2], dtype=float), np.array(cols[3], dtype=float)
    aic, bic = np.array(cols[4], dtype=float), np.array(cols[5], dtype=float)
    shares = np.array(cols[7], dtype=float).reshape(len(rows), n_exp)
    loss = 100.0 - vmean
    choices: dict[str, int | None] = dict.fromkeys(CRITERIA)
    why: dict[str, str] = {}
    # Orders whose estimated A is stable compete first: a stabilised model is a repair.
    stable = np.isfinite(loss) & (radius < 1)
    pool = stable if stable.any() else np.isfinite(loss)
    kind = "stable " if stable.any() else ""
    if pool.any():
        ranked = np.where(pool, loss, np.inf)
        k_best = int(np.argmin(ranked))
        ok = np.flatnonzero(ranked <= (1 + rtol) * loss[k_best] + atol)
        choices["validation"] = int(o[ok[0]])
        why["validation"] = (
            f"smallest {kind}order whose held-out loss {loss[ok[0]]:.3g} % is within "
            f"{100 * rtol:.0f} % (+{atol} points) of the best {kind}order's, "
            f"{loss[k_best]:.3g} % at order {o[k_best]}"
        )
    for name, values in (("aic", aic), ("bic", bic)):
        ranked = np.where(pool & np.isfinite(values), values, np.inf)
        if np.isfinite(ranked).any():
            choices[name] = int(o[int(np.argmin(ranked))])
            why[name] = f"smallest {name.upper()} over the scanned {kind}orders"
    passing = np.flatnonzero(np.all(shares <= observability_tol, axis=1) & pool)
    if passing.size:
        choices["unexplained"] = int(o[passing[0]])
        why["unexplained"] = (
            f"smallest order whose unexplained shares are all at most "
            f"{100 * observability_tol:.1f} %"
        )
    chosen = choices[criterion]
    if chosen is None:
        raise ValueError(
            f"no scanned order gave a model that criterion {criterion!r} can rank "
            f"(orders {o.tolist()}; {'; '.join(notes) or 'all unstable: try stabilize=True'})"
        )
    others = ", ".join(f"{k} {v}" for k, v in choices.items() if k != criterion)
    reason = (
        f"order {chosen} chosen by {criterion}: {why[criterion]}; {stopped}; "
        f"the other criteria would choose: {others}"
    )
    diagram = stabilisation_diagram(o, list(cols[8]), sample_rate)
    return OrderScan(
        orders=o,
        spectral_radius=radius,
        vaf_mean=vmean,
        vaf_min=vmin,
        aic=aic,
        bic=bic,
        n_parameters=np.array(cols[6], dtype=int),
        unexplained=shares,
        order=int(chosen),
        criterion=criterion,
        choices=choices,
        reason=reason,
        stopped=stopped,
        diagram=diagram,
        singular_values=np.asarray(basis.singular_values),
        positions=positions,
        holdout=float(holdout),
        observability_tol=float(observability_tol),
        notes=tuple(notes),
    )
