"""Innovation (Kalman predictor) model of a roving model: :func:`identify_innovation`.

Thesis 4-2-2 lists "the calculation of the Kalman gain from data obtained from a series
of sensor roving experiments" as missing: the roving PO-MOESP of 2-2-2 .. 2-2-7 gives
the deterministic ``(A, B, C, D)`` only. This module adds, for a :class:`RovingModel`,

    x(k+1) = A x(k) + B u(k) + K_j e(k),   y_j(k) = C_j x(k) + D_j u(k) + e(k),

with ``cov(e) = R_e,j``, for every experiment ``j`` on exactly the channels it recorded
(reference + roving sensor at its position), and a predictor of the reference outputs
pooled over all experiments.

Cross-experiment terms
----------------------
The outputs of two roving positions are never recorded together, so their joint noise
covariance (and therefore the Kalman gain of a filter that would see all virtual outputs
at once) is not identifiable from a roving campaign. The treatment chosen here: each
experiment gets its own steady-state predictor on its recorded channels, estimated from
its own residuals; the reference channels, recorded in every experiment with the same
state basis, get one predictor whose residual covariances are pooled over all
experiments. No value is invented for the unidentifiable blocks.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla

from ident.experiment import RovingExperiment
from ident.pomoesp import KalmanGainWarning
from ident.roving import RovingModel
from ident.simulate import estimate_x0, lsim

if TYPE_CHECKING:
    import control

__all__ = ["ExperimentPredictor", "InnovationModel", "identify_innovation"]


@dataclass(frozen=True)
class ExperimentPredictor:
    """Steady-state Kalman predictor of one set of recorded channels.

    Attributes
    ----------
    position : int or None
        Roving position of the experiment; ``None`` for the pooled reference predictor.
    rows : ndarray of int
        Rows of the model's ``C``/``D`` that the predictor sees.
    K : ndarray, shape (n, len(rows))
        Kalman gain (innovation form, predictor ``x+ = (A - K C) x + (B - K D) u + K y``).
    innovation_cov : ndarray, shape (len(rows), len(rows))
        Covariance ``R_e`` of the innovation ``e = y - y_hat``.
    noise_cov : ndarray, shape (n + len(rows), n + len(rows))
        Sample covariance ``[[Q, S], [S^T, R]]`` of the state and output residuals
        ``(w, v)`` from which ``K`` was solved.
    predictor : control.StateSpace
        The predictor with inputs ``[u, y]`` and outputs ``y_hat`` (same ``dt``).
    n_samples : int
        Residual samples behind ``noise_cov``.
    """

    position: int | None
    rows: np.ndarray
    K: np.ndarray
    innovation_cov: np.ndarray
    noise_cov: np.ndarray
    predictor: control.StateSpace
    n_samples: int


@dataclass(frozen=True)
class InnovationModel:
    """A roving model with its identified innovation (Kalman predictor) models.

    Attributes
    ----------
    model : RovingModel
        The deterministic model; :attr:`system` is its ``control.StateSpace``.
    experiments : tuple of ExperimentPredictor
        One predictor per roving position of the model, in :attr:`RovingModel.positions`
        order, on the reference + that position's roving channels.
    reference : ExperimentPredictor
        The predictor of the reference channels alone, residual covariances pooled over
        all experiments (the state basis is shared).
    past, future : int
        Horizons of the state estimate (see :func:`identify_innovation`).
    """

    model: RovingModel
    experiments: tuple[ExperimentPredictor, ...]
    reference: ExperimentPredictor
    past: int
    future: int

    @property
    def system(self) -> control.StateSpace:
        """The simulation model (``self.model.system``)."""
        return self.model.system

    def predictor_for(self, position: int | None) -> ExperimentPredictor:
        """The predictor of roving ``position`` (``None``: the pooled reference predictor)."""
        if position is None:
            return self.reference
        for p in self.experiments:
            if p.position == position:
                return p
        raise ValueError(
            f"position must be one of the model's positions {self.model.positions} or "
            f"None, got {position!r}"
        )

    def predict(
        self, experiment: RovingExperiment, steps: int = 1, *, reference_only: bool = False
    ) -> np.ndarray:
        """``steps``-step-ahead prediction ``y_hat(k | k - steps)`` of one experiment.

        Parameters
        ----------
        experiment : RovingExperiment
            Data at one of the model's positions (any position with
            ``reference_only=True``).
        steps : int
            Prediction horizon ``>= 1``; ``1`` is the Kalman one-step-ahead predictor.
        reference_only : bool
            Predict only the reference outputs with the pooled :attr:`reference`
            predictor.

        Returns
        -------
        ndarray, shape (N, l0 + lj) or (N, l0)
            Predicted outputs, reference then roving. The initial state is the least-
            squares one of the one-step prediction errors; the first ``steps - 1``
            samples are predicted from it (there is no earlier data).

        Notes
        -----
        ``x(k+1|k) = (A - K C) x(k|k-1) + (B - K D) u(k) + K y(k)``; then ``steps - 1``
        free steps ``x(k+i+1|k) = A x(k+i|k) + B u(k+i)`` and
        ``y_hat = C x(k|k-steps) + D u(k)`` (Ljung 1999, §3.2).
        """
        if not isinstance(experiment, RovingExperiment):
            raise TypeError(
                f"experiment must be a RovingExperiment, got {type(experiment).__name__}"
            )
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
        pred = self.predictor_for(None if reference_only else int(experiment.position))
        u, y = _data(self.model, experiment, pred.rows)
        a, b = self.model.A, self.model.B
        c, d = self.model.C[pred.rows], self.model.D[pred.rows]
        k = pred.K
        a_p, b_p = a - k @ c, np.hstack([b - k @ d, k])
        d_p = np.hstack([d, np.zeros((len(pred.rows), len(pred.rows)))])
        uy = np.hstack([u, y])
        # x0 minimising the one-step prediction errors: the predictor is an LTI system
        # from [u, y] to y_hat, and y - y_hat is linear in x0.
        x0 = estimate_x0(a_p, b_p, c, d_p, uy, y)
        x = lsim(a_p, b_p, np.eye(a.shape[0]), np.zeros((a.shape[0], uy.shape[1])), uy, x0)
        for _ in range(int(steps) - 1):
            x_next = x.copy()
            x_next[1:] = x[:-1] @ a.T + u[:-1] @ b.T
            x = x_next
        return x @ c.T + u @ d.T

    def residuals(
        self, experiment: RovingExperiment, steps: int = 1, *, reference_only: bool = False
    ) -> np.ndarray:
        """Prediction errors ``y - y_hat`` of :meth:`predict` (same arguments)."""
        y_hat = self.predict(experiment, steps, reference_only=reference_only)
        y = np.hstack([experiment.y_ref, experiment.y_rov])
        return y[:, : y_hat.shape[1]] - y_hat


def _data(
    model: RovingModel, experiment: RovingExperiment, rows: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    m = model.B.shape[1]
    if experiment.u.shape[1] != m or experiment.l0 != model.l0:
        raise ValueError(
            f"experiment has m = {experiment.u.shape[1]}, l0 = {experiment.l0}; the model "
            f"has m = {m}, l0 = {model.l0}"
        )
    y = np.hstack([experiment.y_ref, experiment.y_rov])
    if len(rows) > model.l0 and experiment.lj != model.lj:
        raise ValueError(f"experiment has lj = {experiment.lj}, the model has {model.lj}")
    return np.asarray(experiment.u, dtype=float), y[:, : len(rows)]


def _obsv(a: np.ndarray, c: np.ndarray, f: int) -> np.ndarray:
    out, cak = [], c
    for _ in range(f):
        out.append(cak)
        cak = cak @ a
    return np.vstack(out)


def _state_residuals(
    a: np.ndarray, c: np.ndarray, r: np.ndarray, past: int, future: int
) -> tuple[np.ndarray, np.ndarray]:
    """State and output residuals ``(w, v)`` of the stochastic part ``r`` of one record.

    ``r = y - (deterministic response)`` follows ``z+ = A z + w``, ``r = C z + v``. The
    Kalman state from the last ``past`` samples is ``z_hat(k) = O_f^+ E[r_f(k) | r_p(k)]``
    (the future is ``O_f z(k)`` plus noise orthogonal to the past), estimated by the
    least-squares regression of the future windows on the past windows (the N4SID state
    sequence, Van Overschee & De Moor 1996, §4.3); then ``w = z_hat(k+1) - A z_hat(k)``
    and ``v = r(k) - C z_hat(k)``.
    """
    l = r.shape[1]
    win = np.lib.stride_tricks.sliding_window_view(r, past + future, axis=0)
    win = win.transpose(0, 2, 1).reshape(win.shape[0], (past + future) * l)
    rp, rf = win[:, : past * l], win[:, past * l :]
    # The regression by the Gramian of the windows (the Cholesky compression of
    # ident.compress; a tall QR is ~10x slower under BLAS thread contention), with a
    # least-squares fallback if the past windows are (numerically) dependent.
    gram = win.T @ win
    pl = past * l
    try:
        theta = sla.solve(gram[:pl, :pl], gram[:pl, pl:], assume_a="pos", check_finite=False)
    except np.linalg.LinAlgError:
        theta = sla.lstsq(rp, rf, check_finite=False)[0]
    proj = rp @ theta
    # Left inverse of O_f once (fl x n least squares with fl right-hand sides), not one
    # least-squares solve per sample.
    obs = _obsv(a, c, future)
    left = sla.lstsq(obs, np.eye(obs.shape[0]), check_finite=False)[0]
    z = proj @ left.T
    w = z[1:] - z[:-1] @ a.T
    v = rf[:-1, :l] - z[:-1] @ c.T
    return w, v


def _kalman(
    a: np.ndarray, c: np.ndarray, cov: np.ndarray, where: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(K, R_e)`` of the Riccati equation of ``(A, C, Q, S, R)`` (as ``dmodpo``)."""
    n = a.shape[0]
    q, s, r = cov[:n, :n], cov[:n, n:], cov[n:, n:]
    try:
        p = sla.solve_discrete_are(a.T, c.T, q, r, s=s)
        re = c @ p @ c.T + r
        k = sla.solve(re, (a @ p @ c.T + s).T, assume_a="pos").T
    except (np.linalg.LinAlgError, ValueError) as exc:
        warnings.warn(
            f"{where}: the Riccati equation of the Kalman gain has no stabilising solution "
            f"({exc}); using K = S R^-1 (the regression of the state residual on the output "
            "residual), which is not the steady-state gain",
            KalmanGainWarning,
            stacklevel=3,
        )
        re = r
        k = sla.solve(r, s.T, assume_a="pos").T
    return k, (re + re.T) / 2


def _predictor(model: RovingModel, rows: np.ndarray, k: np.ndarray) -> control.StateSpace:
    import control  # python-control pulls in scipy.signal: only when a model is built

    sys = model.system
    a, b, c, d = model.A, model.B, model.C[rows], model.D[rows]
    names = [sys.output_labels[i] for i in rows]
    return control.ss(
        a - k @ c,
        np.hstack([b - k @ d, k]),
        c,
        np.hstack([d, np.zeros((len(rows), len(rows)))]),
        sys.dt,
        inputs=[*sys.input_labels, *(f"y_{n}" for n in names)],
        outputs=[f"yhat_{n}" for n in names],
    )


def identify_innovation(
    model: RovingModel,
    experiments: Sequence[RovingExperiment],
    *,
    past: int | None = None,
    future: int | None = None,
) -> InnovationModel:
    """Kalman gains and innovation covariances of a roving model from its experiments.

    Parameters
    ----------
    model : RovingModel
        Deterministic model from :func:`ident.identify_roving`.
    experiments : sequence of RovingExperiment
        Experiments at every position of the model (the training campaign, or another
        with the same positions), each used only on the channels it recorded.
    future : int, optional
        Future horizon ``f`` of the state estimate; ``f l0 >= n`` is needed so
        that ``O_f`` has full column rank on the reference channels alone
        (default ``model.settings.s``).
    past : int, optional
        Past horizon ``p`` (samples of memory of the state estimate; the predictor's
        ``(A - K C)^p`` must be small). Default ``2 f``.

    Returns
    -------
    InnovationModel

    Raises
    ------
    TypeError
        ``model`` is not a RovingModel or an element of ``experiments`` is not a
        RovingExperiment.
    ValueError
        Positions missing, repeated or not in the model, mismatched channel counts,
        bad horizons, or records too short for them.

    Warns
    -----
    KalmanGainWarning
        The Riccati equation of one predictor has no stabilising solution (named).

    Notes
    -----
    Per experiment ``j`` with recorded rows ``C_j, D_j`` (thesis Eq. 2-4): the initial
    state by least squares (Listing B.5), the stochastic part
    ``r = y - lsim(A, B, C_j, D_j, u, x0)``, its state sequence and residuals
    ``w(k) = x(k+1) - A x(k) - B u(k)``, ``v(k) = y(k) - C_j x(k) - D_j u(k)`` as in
    N4SID (:func:`_state_residuals`), their covariance ``[[Q, S], [S^T, R]]`` and the
    Riccati equation ``P = A P A^T + Q - (A P C^T + S)(C P C^T + R)^{-1}(.)^T`` with
    ``K = (A P C^T + S) R_e^{-1}``, ``R_e = C P C^T + R`` (``scipy.linalg.
    solve_discrete_are``). Each channel is scaled to unit RMS for the regressions, so
    nothing depends on units. The reference predictor stacks the residuals of the
    reference channels of all experiments before one covariance and one Riccati solve.
    Outputs of different positions are never recorded together: their cross-covariance
    is not identifiable and is not estimated (module docstring).

    References
    ----------
    Thesis 4-2-2; P. van Overschee, B. De Moor, "Subspace Identification for Linear
    Systems", 1996, §4.3; L. Ljung, "System Identification", 1999, §3.2.
    """
    if not isinstance(model, RovingModel):
        raise TypeError(f"model must be a RovingModel, got {type(model).__name__}")
    if isinstance(experiments, RovingExperiment):
        raise TypeError("experiments must be a sequence of RovingExperiment, not one")
    experiments = list(experiments)
    for i, e in enumerate(experiments):
        if not isinstance(e, RovingExperiment):
            raise TypeError(f"experiments[{i}] must be a RovingExperiment, got {type(e).__name__}")
    got = [int(e.position) for e in experiments]
    if sorted(got) != sorted(model.positions):
        raise ValueError(
            f"experiments must cover the model's positions {model.positions} once each, "
            f"got positions {tuple(got)}"
        )
    n = model.A.shape[0]
    if future is None:
        future = int(model.settings.s)
    if isinstance(future, bool) or not isinstance(future, int | np.integer) or future < 1:
        raise ValueError(f"future must be a positive integer, got {future!r}")
    if future * model.l0 < n:
        raise ValueError(
            f"future must satisfy future l0 >= n = {n} (l0 = {model.l0}), got {future}"
        )
    if past is None:
        past = 2 * int(future)
    if isinstance(past, bool) or not isinstance(past, int | np.integer) or past < 1:
        raise ValueError(f"past must be a positive integer, got {past!r}")
    a, b = model.A, model.B
    by_position = {int(e.position): e for e in experiments}
    preds, ref_res = [], []
    for pos in model.positions:
        e = by_position[pos]
        rows = model.output_rows(pos)
        u, y = _data(model, e, rows)
        if y.shape[0] < 4 * (past + future) * y.shape[1]:
            raise ValueError(
                f"experiments: the record at position {pos} has {y.shape[0]} samples, "
                f"too few for past = {past}, future = {future} with {y.shape[1]} outputs "
                f"(needs {4 * (past + future) * y.shape[1]})"
            )
        scale = np.sqrt(np.mean(y**2, axis=0))
        scale[scale == 0] = 1.0
        c, d = model.C[rows], model.D[rows]
        x0 = estimate_x0(a, b, c / scale[:, None], d / scale[:, None], u, y / scale)
        r = (y - lsim(a, b, c, d, u, x0)) / scale
        cs = c / scale[:, None]
        w, v = _state_residuals(a, cs, r, past, future)
        res = np.hstack([w, v])
        k_s, re_s = _kalman(a, cs, res.T @ res / len(res), f"position {pos}")
        t = np.diag(np.r_[np.ones(n), scale])
        preds.append(
            ExperimentPredictor(
                position=pos,
                rows=rows,
                K=k_s / scale[None, :],
                innovation_cov=scale[:, None] * re_s * scale[None, :],
                noise_cov=t @ (res.T @ res / len(res)) @ t,
                predictor=_predictor(model, rows, k_s / scale[None, :]),
                n_samples=len(res),
            )
        )
        # The reference channels alone, in the same (shared) state basis: pooled below.
        l0 = model.l0
        w0, v0 = _state_residuals(a, cs[:l0], r[:, :l0], past, future)
        ref_res.append((np.hstack([w0, v0]), scale[:l0]))
    # Scale the pooled reference residuals by one common per-channel scale.
    scale0 = np.sqrt(np.mean([s**2 for _, s in ref_res], axis=0))
    pooled = np.vstack([res * np.r_[np.ones(n), s / scale0] for res, s in ref_res])
    rows0 = np.arange(model.l0)
    cov0 = pooled.T @ pooled / len(pooled)
    k0, re0 = _kalman(a, model.C[rows0] / scale0[:, None], cov0, "reference pool")
    t0 = np.diag(np.r_[np.ones(n), scale0])
    reference = ExperimentPredictor(
        position=None,
        rows=rows0,
        K=k0 / scale0[None, :],
        innovation_cov=scale0[:, None] * re0 * scale0[None, :],
        noise_cov=t0 @ cov0 @ t0,
        predictor=_predictor(model, rows0, k0 / scale0[None, :]),
        n_samples=len(pooled),
    )
    return InnovationModel(
        model=model,
        experiments=tuple(preds),
        reference=reference,
        past=int(past),
        future=int(future),
    )
