"""Is the state that the reference pool observes enough for the roving data? (thesis 2-2-5)

Every merging algorithm assumes that the plant is observable from the reference pool
(thesis 2-2-5, Eq. 2-25): the roving data of experiment ``j`` must be the roving
observability matrix times the state the reference sensors see. Where a mode that a
roving sensor sees is not (or, at this order, only below the noise) observable from the
reference pool, part of the roving data is left unexplained. The thesis proposes the
normalised residue of the roving step (Eq. 2-50) as an early indicator (4-2-2); this
module measures it from what each merge method actually produced, so that coloured
sensor noise is not taken for a missing mode:

- The merged ``O_s^forall T`` of the method (Ia, Ib, IIa or IIb) gives the reference block
  ``O_0`` and the roving block ``O_j``; the reference-observed state of experiment ``j`` is
  the least-squares fit ``X_j = O_0^dagger R_52:54^(0,j)`` and the roving data it explains
  is ``O_j X_j``. For IIb this is the residue of Eq. (2-50) exactly; for Ia it is carried
  through the local SVD of every experiment (Eq. 2-26).
- Only the columns of the past inputs and past reference outputs (``U_p, Y_p^(0)``) are
  used. The roving sensor's own noise is independent of them, so a coloured roving noise
  (predictable from the roving sensor's own past, the ``Y_p^(j)`` columns) cannot look
  like unexplained dynamics, while a mode driven by the input still can.
- The expected energy of white noise in those columns, ``||R_66^(j,j)||_F^2 (c - n) / M``
  (``c`` columns, ``M`` Hankel columns), is subtracted.

The share is an energy fraction, like ``1 - VAF / 100``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ident.compress import CompressedData
from ident.hankel import global_obsv_permutation
from ident.merge_scan import MergeBasis

__all__ = [
    "MissedDynamics",
    "ObservabilityCheck",
    "check_reference_observability",
    "fix_order",
    "missed_dynamics",
    "unexplained_shares",
]


def _global_from_ordinary(data: CompressedData, os_ord: np.ndarray) -> np.ndarray:
    idx = global_obsv_permutation(data.s, data.l0, data.lj, data.n_experiments)
    out = np.empty_like(os_ord)
    out[idx] = os_ord
    return out


def unexplained_shares(data: CompressedData, os_ord: np.ndarray) -> np.ndarray:
    """Share of every experiment's roving data that the reference-observed state misses.

    Parameters
    ----------
    data : CompressedData
        The compressed campaign the model was merged from.
    os_ord : ndarray, shape (s (l0 + J lj), n)
        The merged ordinary extended observability matrix (``MergeResult.os_ord``).

    Returns
    -------
    ndarray, shape (J,)
        ``max(||E_j||_F^2 - f_j, 0) / ||R_62:63^(j,j)||_F^2`` in ``[0, 1]`` with
        ``E_j = R_62:63^(j,j) - O_j O_0^dagger R_52:53^(0,j)`` (columns ``U_p, Y_p^(0)``)
        and ``f_j = ||R_66^(j,j)||_F^2 (s (m + l0) - n) / M`` the white-noise floor;
        0 for an experiment without roving channels.

    Notes
    -----
    Thesis Eq. (2-50) and 4-2-2 ("a normalised residue of the step in which the roving
    sensor data is combined"), evaluated on the merge's own ``O_0, O_j`` (module notes).
    """
    glob = _global_from_ordinary(data, np.asarray(os_ord, dtype=float))
    n, cols = glob.shape[1], data.s * (data.m + data.l0)
    out = np.zeros(data.n_experiments)
    for j in range(data.n_experiments if data.lj else 0):
        resid, rov = _residual(data, glob, j)
        total = float(np.sum(rov**2))
        if total == 0:
            continue
        r66 = data.r_y[j, data.row("Yfj"), data.col("Yfj")]
        floor = float(np.sum(r66**2)) * max(cols - n, 0) / data.n_columns
        out[j] = min(max(float(np.sum(resid**2)) - floor, 0.0) / total, 1.0)
    return out


def _residual(data: CompressedData, glob: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray]:
    """``(E_j, R_62:63^(j,j))`` on the columns ``U_p, Y_p^(0)`` (:func:`unexplained_shares`)."""
    s, l0, lj = data.s, data.l0, data.lj
    cols = s * (data.m + l0)  # U_p and Y_p^(0): no roving-sensor noise in these columns
    sl0 = s * l0
    rov = data.rov_data(j)[:, :cols]
    ref = data.ref_data(j)[:, :cols]
    oj = glob[sl0 + j * s * lj : sl0 + (j + 1) * s * lj]
    x = sla.lstsq(glob[:sl0], ref, check_finite=False, lapack_driver="gelsy")[0]
    return rov - oj @ x, rov


#: A roving channel holding at least this part of the unexplained energy is named.
_CHANNEL_NAMED = 0.25


@dataclass(frozen=True)
class MissedDynamics:
    """What the reference-observed state leaves out of one experiment's roving data.

    Attributes
    ----------
    frequency, damping : ndarray
        Poles of the dominant unexplained part (upper half plane), in Hz and as damping
        ratios, largest contribution first.
    channel_shares : ndarray, shape (lj,)
        Per roving channel, its part of the unexplained energy ``||E_j||_F^2`` (the
        parts sum to 1): where the missed dynamics show. Not the share of the channel's
        own data: the least-squares fit on the reference pool minimises the total, so
        one channel's residual can exceed that channel's data.
    """

    frequency: np.ndarray
    damping: np.ndarray
    channel_shares: np.ndarray


def missed_dynamics(
    data: CompressedData,
    os_ord: np.ndarray,
    j: int,
    sample_rate: float,
    *,
    energy: float = 0.9,
) -> MissedDynamics:
    """Name the dynamics that the reference pool misses in experiment ``j``.

    The unexplained part ``E_j`` of :func:`unexplained_shares` is, for a mode the
    reference sensors do not see, that mode's roving observability matrix times its
    state: the leading left singular vectors of ``E_j`` (those holding ``energy`` of it)
    are shift invariant like Eq. (2-53), so shift invariance (thesis 2-2-6) on them gives
    the missed poles ``z``, reported as ``f = |ln z| f_s / 2 pi`` and
    ``zeta = -Re(ln z) / |ln z|``.

    Parameters
    ----------
    data, os_ord
        As :func:`unexplained_shares`.
    j : int
        Experiment index.
    sample_rate : float
        Samples per second.
    energy : float
        Fraction of ``||E_j||_F^2`` the subspace must hold, in ``(0, 1]``.

    Returns
    -------
    MissedDynamics
    """
    if not 0 < energy <= 1:
        raise ValueError(f"energy must be in (0, 1], got {energy!r}")
    if not 0 <= j < data.n_experiments:
        raise ValueError(f"j must index an experiment in [0, {data.n_experiments}), got {j}")
    s, lj = data.s, data.lj
    glob = _global_from_ordinary(data, np.asarray(os_ord, dtype=float))
    resid, _ = _residual(data, glob, j)
    per = np.sum(resid.reshape(s, lj, -1) ** 2, axis=(0, 2))
    total = float(per.sum())
    shares = per / total if total > 0 else np.zeros_like(per)
    u, sv = np.linalg.svd(resid, full_matrices=False)[:2]
    if lj == 0 or sv.size == 0 or sv[0] == 0:
        return MissedDynamics(np.zeros(0), np.zeros(0), shares)
    cum = np.cumsum(sv**2) / np.sum(sv**2)
    r = min(int(np.searchsorted(cum, energy) + 1), (s - 1) * lj)
    ur = u[:, :r]
    a = sla.lstsq(ur[:-lj], ur[lj:], check_finite=False, lapack_driver="gelsy")[0]
    z, vec = np.linalg.eig(a)
    keep = (z.imag >= 0) & (np.abs(z) > 1e-12)
    # Contribution of each pole: the weight of its eigenvector in the leading directions.
    weight = np.abs(vec[:, keep]).T @ sv[:r] if r else np.zeros(0)
    lam = np.log(z[keep].astype(complex)) * sample_rate
    order = np.argsort(-weight)
    f = np.abs(lam) / (2 * np.pi)
    zeta = -lam.real / np.maximum(np.abs(lam), np.finfo(float).tiny)
    return MissedDynamics(f[order], zeta[order], shares)


def fix_order(
    basis: MergeBasis, order: int, tol: float, *, max_order: int | None = None
) -> tuple[int | None, int]:
    """Smallest order above ``order`` at which every share is at most ``tol``.

    Orders grow by 25 % per step from ``order + 1`` until the shares pass, then the
    last step is bisected (the share falls with the order, not always monotonically).

    Returns
    -------
    order : int or None
        The order found, ``None`` if none up to the limit.
    limit : int
        The largest order searched.
    """
    limit = basis.max_order if max_order is None else min(max_order, basis.max_order)

    def ok(k: int) -> bool:
        os_k = basis.os_ord(k)
        return bool(np.all(unexplained_shares(basis.data, os_k) <= tol))

    lo, k = order, order + 1
    while k <= limit:
        if ok(k):
            while k - lo > 1:
                mid = (lo + k) // 2
                lo, k = (lo, mid) if ok(mid) else (mid, k)
            return k, limit
        if k == limit:
            break
        lo, k = k, min(limit, max(k + 1, math.ceil(1.25 * k)))
    return None, limit


@dataclass(frozen=True)
class ObservabilityCheck:
    """Result of :func:`check_reference_observability`.

    Attributes
    ----------
    order : int
        Model order checked.
    method : str
        Merging algorithm whose result was measured.
    tol : float
        Tolerance on the unexplained share.
    positions : tuple of int
        Roving position of every experiment.
    shares : ndarray, shape (J,)
        Unexplained share per experiment (:func:`unexplained_shares`).
    flagged : tuple of int
        Positions with ``share > tol``.
    fix_order : int or None
        Smallest order above ``order`` at which every share is at most ``tol``
        (``None``: none found up to ``searched_to``, or nothing flagged).
    searched_to : int
        Largest order considered for ``fix_order`` (0 if no search was needed).
    source : str
        Where ``fix_order`` comes from: ``"scan"`` (the order scan of
        :func:`ident.order_selection.scan_orders`), ``"search"`` or ``""``.
    missed : MissedDynamics or None
        The dynamics missed at the flagged position with the largest share
        (:func:`missed_dynamics`; needs the sample rate).
    missed_position : int or None
        That position.
    channel_names : tuple of str
        Names of the roving channels (for the message).
    """

    order: int
    method: str
    tol: float
    positions: tuple[int, ...]
    shares: np.ndarray
    flagged: tuple[int, ...]
    fix_order: int | None
    searched_to: int
    source: str
    missed: MissedDynamics | None = None
    missed_position: int | None = None
    channel_names: tuple[str, ...] = ()

    @property
    def observable(self) -> bool:
        """True if no position is flagged."""
        return not self.flagged

    def message(self) -> str:
        """The warning text: positions, shares, and the order that fixes it (if any)."""
        if not self.flagged:
            return (
                f"the reference pool observes the dynamics of every roving position at "
                f"order {self.order} (largest unexplained share {self.shares.max():.3g})"
            )
        parts = ", ".join(
            f"{p}: {100 * h:.1f} %"
            for p, h in zip(self.positions, self.shares, strict=True)
            if p in self.flagged
        )
        if self.fix_order is not None:
            where = "the order scan" if self.source == "scan" else "a search over orders"
            fix = (
                f"the share falls below the tolerance at order {self.fix_order} ({where}): "
                f"raise the order to {self.fix_order}"
            )
        else:
            fix = (
                f"the share stays above the tolerance up to order {self.searched_to}: the "
                "reference pool misses a mode these sensors see; add a reference sensor "
                "that sees it"
            )
        return (
            f"roving positions {self.flagged} see dynamics the reference pool does not "
            f"observe at order {self.order} (merge {self.method}): unexplained share of "
            f"the roving data {parts} (tolerance {100 * self.tol:.1f} %){self._named()}; {fix}"
        )

    def _named(self) -> str:
        """``", at position p mostly a mode near f Hz ... in channel y"`` or ``""``."""
        if self.missed is None or self.missed.frequency.size == 0:
            return ""
        modes = " and ".join(
            f"{f:.1f} Hz (damping {z:.3f})"
            for f, z in zip(self.missed.frequency[:2], self.missed.damping[:2], strict=True)
        )
        shares = self.missed.channel_shares
        names = self.channel_names or tuple(f"{k + 1}" for k in range(shares.size))
        worst = [k for k in np.argsort(-shares) if shares[k] >= _CHANNEL_NAMED][:2] or [
            int(np.argmax(shares))
        ]
        chans = ", ".join(f"{names[k]} ({100 * shares[k]:.0f} %)" for k in worst)
        return f"; at position {self.missed_position} it is mostly {modes}, in roving {chans}"


def check_reference_observability(
    data: CompressedData,
    os_ord: np.ndarray,
    positions: Sequence[int],
    *,
    method: str,
    base: int = 0,
    tol: float = 0.1,
    scan: object | None = None,
    search: bool = True,
    sample_rate: float | None = None,
    channel_names: Sequence[str] = (),
) -> ObservabilityCheck:
    """Check the reference observability assumption of a merged model (thesis 2-2-5).

    Parameters
    ----------
    data : CompressedData
        The compressed campaign the model was merged from.
    os_ord : ndarray
        The merged ordinary extended observability matrix at the model order.
    positions : sequence of int
        Roving position of every experiment.
    method : {"Ia", "Ib", "IIa", "IIb"}
        The merging algorithm that produced ``os_ord``.
    base : int
        Its base experiment (Ia, Ib, IIa).
    tol : float
        Largest acceptable unexplained share (energy fraction, ``0 < tol < 1``).
    scan : OrderScan, optional
        An order scan (:func:`ident.order_selection.scan_orders`): the fixing order is
        taken from its ``orders`` and ``unexplained`` when one above the model order
        passes.
    search : bool
        Otherwise search higher orders (:func:`fix_order`) when a position is flagged.
    sample_rate : float, optional
        Samples per second: with it the missed dynamics of the worst flagged position
        are named (:func:`missed_dynamics`).
    channel_names : sequence of str
        Roving channel names for the message.

    Returns
    -------
    ObservabilityCheck

    Raises
    ------
    ValueError
        If ``tol`` is not in ``(0, 1)`` or ``positions`` does not have one entry per
        experiment.
    """
    if not 0 < tol < 1:
        raise ValueError(f"observability_tol must be in (0, 1), got {tol!r}")
    positions = tuple(int(p) for p in positions)
    if len(positions) != data.n_experiments:
        raise ValueError(
            f"positions has {len(positions)} entries for {data.n_experiments} experiments"
        )
    order = int(np.asarray(os_ord).shape[1])
    shares = unexplained_shares(data, os_ord)
    flagged = tuple(p for p, h in zip(positions, shares, strict=True) if h > tol)
    fixed, limit, source = None, 0, ""
    if flagged and scan is not None:
        orders, rows = np.asarray(scan.orders), np.asarray(scan.unexplained)
        passing = [
            int(k) for k, r in zip(orders, rows, strict=True) if k > order and max(r) <= tol
        ]
        if passing:
            fixed, limit, source = min(passing), int(orders.max()), "scan"
    if flagged and fixed is None and search:
        fixed, limit = fix_order(MergeBasis(data, method, base=base), order, tol)
        source = "search"
    missed, worst = None, None
    if flagged and sample_rate:
        k = int(np.argmax(shares))
        missed, worst = missed_dynamics(data, os_ord, k, sample_rate), positions[k]
    return ObservabilityCheck(
        missed=missed,
        missed_position=worst,
        channel_names=tuple(channel_names),
        order=order,
        method=method,
        tol=float(tol),
        positions=positions,
        shares=shares,
        flagged=flagged,
        fix_order=fixed,
        searched_to=int(limit),
        source=source,
    )
