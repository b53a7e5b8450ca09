"""Prediction-error refinement of a roving model across experiments: :func:`refine_roving`.

Thesis 4-2-2 lists a prediction-error refinement of the subspace model (the LTI
toolbox's ``doptlti``) as missing. Starting from the :class:`ident.RovingModel` of
:func:`ident.identify_roving`, this module minimises the summed squared simulation error
(default) or one-step prediction error of exactly the channels each experiment recorded
(reference + its roving sensor), with one initial state per experiment as in thesis
Algorithm 2 (Eqs. 2-70 .. 2-76), by ``scipy.optimize.least_squares`` (trust-region
reflective) or Levenberg-Marquardt on analytic normal equations.

Weighting
---------
The residuals are those of the identification's weighted outputs (unit RMS per virtual
output by default), and by default each (experiment, channel) block is scaled so that
every virtual output of the merged model, reference or roving, has the same total
weight (:func:`residual_scales`): without it a reference output, recorded by all ``J``
experiments, counts ``J`` times as much as a roving output and the fit trades the
roving outputs' accuracy for the references' (``weighting="channel"`` keeps that cost).

Parameterisation
----------------
``A`` in real modal (block-diagonal) form, ``(B, C, D)`` and every ``x0`` free. Each
complex pole pair ``rho exp(+-i theta)`` is the 2x2 block ``[[s, w], [-w, s]]`` with
``s = rho cos theta``, ``w = rho sin theta``; each real pole is ``+-rho``; and
``rho = r_max exp(-exp(p))``, so every value of the parameter ``p`` gives a pole strictly
inside the circle of radius ``r_max < 1`` (the model stays stable by construction, no
projection step) and ``p`` is the log of the log-distance to that circle, which resolves
the lightly damped modes of a vibration isolation platform (``1 - rho ~ 1e-3``) with
relative, not absolute, resolution. Why modal: each ``A`` parameter moves one pole and
nothing else (the full-``A`` parameterisation has ``n^2`` parameters of which
``n^2 - n`` only change the basis, and a rank-deficient Jacobian), and the structure is
that of the structural dynamics being identified. Each mode's state is scaled so that
its rows of ``B`` and columns of ``C`` have equal norms (a per-mode balancing), and the
outputs and inputs are weighted as in the identification (``settings.weights``,
``settings.input_weights``), so no channel's units condition the problem. The modal
form is ill-conditioned for a (nearly) defective ``A`` (repeated poles); the condition
number of the eigenvector basis is checked and such a model is returned unrefined with
the reason. Real poles keep their sign (a real pole cannot cross zero).

Jacobian
--------
Finite differences with the structural sparsity pattern (``jac_sparsity``): a row of
``C`` or ``D`` moves only its own channel's simulation error, an ``x0`` only its own
experiment, so ``least_squares`` groups those columns into few evaluations; the ``A``
and ``B`` columns are dense, so its memory, ``(N sum_j l_j) x (n + n m)`` dense entries,
limits the thesis scale (15.7 GB). ``method="gauss-newton"`` never forms it: forward
sensitivity recursions per mode give ``J^T J`` and ``J^T r`` experiment by experiment
(:mod:`ident.refine_gn`; see ``benchmarks/bench_refine.py``). The Jacobian at the
optimum is kept in :attr:`RefinementResult.optimum` for :mod:`ident.uncertainty`.

Length: the parameterisation, its weighting, its Jacobian pattern and the record of the
optimum belong together (the uncertainty needs the exact parameter layout the optimiser
used).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ident.experiment import RovingExperiment
from ident.refine_gn import R_MAX
from ident.roving import RovingModel
from ident.simulate import estimate_x0, lsim, vaf_table

__all__ = [
    "CRITERIA",
    "METHODS",
    "WEIGHTINGS",
    "RefinementOptimum",
    "RefinementResult",
    "refine_roving",
    "residual_scales",
]

CRITERIA = ("simulation", "prediction")
METHODS = ("auto", "trf", "gauss-newton")
WEIGHTINGS = ("output", "channel")

# Above this condition number of the eigenvector basis the modal form is not used.
_MAX_COND = 1e8


@dataclass(frozen=True)
class RefinementOptimum:
    """The least-squares optimum of :func:`refine_roving`, as :mod:`ident.uncertainty` needs it.

    All in the weighted, scaled modal coordinates of the refinement (module docstring):
    ``theta = [p (n), B[:, active] (n x ma), C (lv x n), D[:, active] (lv x ma),
    x0 (J x n)]``, row-major, split at :attr:`offsets`.

    Attributes
    ----------
    theta : ndarray, shape (p,)
    jacobian : scipy.sparse.csr_matrix, shape (r, p), or None
        ``d residuals / d theta`` at ``theta`` (the finite-difference Jacobian of the
        last accepted ``least_squares`` iterate); ``None`` with ``method="gauss-newton"``,
        which never forms it.
    residuals : ndarray, shape (r,)
        Weighted residuals at ``theta``, experiments stacked, each time-major.
    channels : ndarray of int, shape (r,)
        Virtual output (row of ``C``) of every residual.
    sizes, signs : modal block sizes (1 or 2) and the sign of every real pole.
    offsets : tuple of int
        Start of the ``A``, ``B``, ``C``, ``D``, ``x0`` parts of ``theta`` and its end.
    active : ndarray of int
        Inputs whose ``B``/``D`` columns are free (excited in some experiment).
    b_fixed, d_fixed : ndarray
        Weighted ``B``, ``D`` of the start (the columns of inactive inputs stay).
    output_weights, input_weights : ndarray
        ``y_w = w y``, ``u_s = v u``.
    dt : float
        Sample time, s.
    criterion : str
    samples : tuple of int
        Training samples of every experiment (the residuals are ``samples[j] x l_j``).
    gram, gram_weighted : ndarray, shape (p, p), or None
        ``J^T J`` and ``J^T S J`` (``S`` the residual mean square of every experiment's
        channel) of ``method="gauss-newton"``, which has them instead of the Jacobian.
    weighting : str
        The ``weighting`` of :func:`refine_roving`.
    residual_scales : tuple of ndarray
        Per experiment, the factor ``s_ji`` of every recorded channel ``i`` in
        ``r_ji = s_ji (y_w - y_hat_w)`` (:func:`residual_scales`); empty means all 1.
    """

    theta: np.ndarray
    jacobian: object
    residuals: np.ndarray
    channels: np.ndarray
    sizes: tuple[int, ...]
    signs: np.ndarray
    offsets: tuple[int, ...]
    active: np.ndarray
    b_fixed: np.ndarray
    d_fixed: np.ndarray
    output_weights: np.ndarray
    input_weights: np.ndarray
    dt: float
    criterion: str
    samples: tuple[int, ...] = ()
    gram: np.ndarray | None = None
    gram_weighted: np.ndarray | None = None
    weighting: str = "channel"
    residual_scales: tuple[np.ndarray, ...] = ()

    def matrices(
        self, theta: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Weighted modal ``(A, B, C, D, x0 (J, n))`` at ``theta`` (default the optimum)."""
        th = self.theta if theta is None else np.asarray(theta, dtype=float)
        o, n, ma = self.offsets, self.b_fixed.shape[0], len(self.active)
        a = _modal_a(_Modal(self.sizes, self.signs, np.eye(n), th[: o[1]]), th[: o[1]])
        b = self.b_fixed.copy()
        b[:, self.active] = th[o[1] : o[2]].reshape(n, ma)
        c = th[o[2] : o[3]].reshape(-1, n)
        d = self.d_fixed.copy()
        d[:, self.active] = th[o[3] : o[4]].reshape(-1, ma)
        return a, b, c, d, th[o[4] :].reshape(-1, n)


@dataclass(frozen=True)
class RefinementResult:
    """Outcome of :func:`refine_roving`.

    Attributes
    ----------
    model : RovingModel
        The returned model: :attr:`refined` if it is better on the validation data,
        else :attr:`start`.
    start : RovingModel
        The subspace model refinement started from.
    refined : RovingModel or None
        The optimised candidate (``None`` if no optimisation was possible).
    returned : str
        ``"refined"`` or ``"start"``.
    reason : str
        Why :attr:`model` was returned (the validation comparison, or the failure).
    criterion : str
        ``"simulation"`` or ``"prediction"``.
    start_vaf, refined_vaf : ndarray, shape (l0 + lj, J)
        Validation VAF in percent per output and validation experiment (as
        :meth:`RovingModel.vaf`); ``refined_vaf`` is NaN where the candidate could not
        be validated.
    output_names : tuple of str
    positions : tuple of int
        Positions of the validation experiments (columns of the VAFs).
    cost_history : tuple of float
        Training cost ``0.5 sum r^2`` (weighted residuals) at the start and after every
        accepted trust-region iteration.
    iterations : int
        Accepted iterations.
    n_evaluations : int
        Residual evaluations of the trust-region steps (each finite-difference Jacobian
        costs one per column group of the sparsity pattern on top).
    seconds : float
        Wall time of the refinement (optimisation and validation).
    n_parameters : int
    message : str
        ``least_squares``' termination message.
    optimum : RefinementOptimum or None
        Parameters, Jacobian and residuals at the optimum of :attr:`refined` (``None``
        if no optimisation was possible); the input of
        :func:`ident.uncertainty.refinement_uncertainty`.
    weighting : str
        ``"output"`` or ``"channel"`` (:func:`refine_roving`).
    """

    model: RovingModel
    start: RovingModel
    refined: RovingModel | None
    returned: str
    reason: str
    criterion: str
    start_vaf: np.ndarray
    refined_vaf: np.ndarray
    output_names: tuple[str, ...]
    positions: tuple[int, ...]
    cost_history: tuple[float, ...]
    iterations: int
    n_evaluations: int
    seconds: float
    n_parameters: int
    message: str
    optimum: RefinementOptimum | None = None
    weighting: str = "output"

    def summary(self) -> str:
        """Before/after validation VAF tables and one line on what was returned."""
        lines = [
            f"refinement ({self.criterion} error, {self.weighting} weighting, "
            f"{self.n_parameters} parameters): "
            f"{self.iterations} iterations, {self.n_evaluations} evaluations, "
            f"{self.seconds:.1f} s, training cost {self.cost_history[0]:.4g} -> "
            f"{self.cost_history[-1]:.4g}",
            "validation VAF before refinement",
            vaf_table(self.start_vaf, self.output_names, self.positions, decimals=1),
        ]
        if np.all(np.isfinite(self.refined_vaf)):
            lines += [
                "validation VAF after refinement",
                vaf_table(self.refined_vaf, self.output_names, self.positions, decimals=1),
            ]
        lines.append(
            f"lowest validation VAF {np.min(self.start_vaf):.2f} % -> "
            f"{np.min(self.refined_vaf):.2f} %, mean {np.mean(self.start_vaf):.2f} % -> "
            f"{np.mean(self.refined_vaf):.2f} %; returned the {self.returned} model: "
            f"{self.reason}"
        )
        return "\n".join(lines)


@dataclass(frozen=True)
class _Modal:
    """Real modal basis of ``A``: block sizes, the transform and the start parameters."""

    sizes: tuple[int, ...]
    signs: np.ndarray  # sign of each real pole (0 for a complex block)
    t: np.ndarray  # x = t @ x_modal
    p: np.ndarray  # pole parameters, n of them


def _modal_basis(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> _Modal | str:
    """The modal form of ``a`` with per-mode balancing, or why it cannot be used."""
    w, v = np.linalg.eig(a)
    order = np.argsort(np.abs(np.angle(w)), kind="stable")
    w, v = w[order], v[:, order]
    # Conjugate pairs adjacent, positive imaginary part first (scipy.linalg.cdf2rdf).
    keep = [k for k in range(len(w)) if w[k].imag >= 0]
    ws, vs = [], []
    for k in keep:
        ws.append(w[k])
        vs.append(v[:, k])
        if w[k].imag > 0:
            ws.append(np.conj(w[k]))
            vs.append(np.conj(v[:, k]))
    if len(ws) != len(w):
        return "the eigenvalues of A do not come in conjugate pairs"
    w, v = np.array(ws), np.stack(vs, axis=1)
    _, t = sla.cdf2rdf(w, v)
    cond = np.linalg.cond(t)
    if not np.isfinite(cond) or cond > _MAX_COND:
        return f"A is (nearly) defective: its eigenvector basis has condition {cond:.3g}"
    sizes, signs, params = [], [], []
    k = 0
    while k < len(w):
        rho = float(np.clip(abs(w[k]), 1e-12, R_MAX * (1 - 1e-6)))
        p = np.log(-np.log(rho / R_MAX))
        if w[k].imag > 0:
            sizes.append(2)
            signs += [0.0, 0.0]
            params += [p, float(np.angle(w[k]))]
            k += 2
        else:
            sizes.append(1)
            signs.append(1.0 if w[k].real >= 0 else -1.0)
            params.append(p)
            k += 1
    t_inv = np.linalg.inv(t)
    bm, cm = t_inv @ b, c @ t
    scale = np.ones(len(w))
    k = 0
    for size in sizes:
        nb, nc = np.linalg.norm(bm[k : k + size]), np.linalg.norm(cm[:, k : k + size])
        if nb > 0 and nc > 0:
            scale[k : k + size] = np.sqrt(nb / nc)
        k += size
    return _Modal(tuple(sizes), np.array(signs), t * scale[None, :], np.array(params))


def _modal_a(modal: _Modal, p: np.ndarray) -> np.ndarray:
    """``A`` in modal form from the pole parameters (every pole inside ``R_MAX``)."""
    n = len(p)
    a = np.zeros((n, n))
    k = 0
    for size in modal.sizes:
        rho = R_MAX * np.exp(-np.exp(p[k]))
        if size == 2:
            s, w = rho * np.cos(p[k + 1]), rho * np.sin(p[k + 1])
            a[k : k + 2, k : k + 2] = [[s, w], [-w, s]]
        else:
            a[k, k] = modal.signs[k] * rho
        k += size
    return a


def _check(
    model: object,
    train: Sequence[RovingExperiment],
    valid: Sequence[RovingExperiment],
    criterion: str,
    max_nfev: object,
    method: str = "trf",
    weighting: str = "output",
) -> tuple[list[RovingExperiment], list[RovingExperiment]]:
    if not isinstance(model, RovingModel):
        raise TypeError(f"model must be a RovingModel, got {type(model).__name__}")
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    if method == "gauss-newton" and criterion != "simulation":
        raise ValueError("method 'gauss-newton' needs criterion 'simulation'")
    if isinstance(max_nfev, bool) or not isinstance(max_nfev, int | np.integer) or max_nfev < 1:
        raise ValueError(f"max_nfev must be a positive integer, got {max_nfev!r}")
    out = []
    for name, exps in (("train", train), ("valid", valid)):
        if isinstance(exps, RovingExperiment):
            raise TypeError(f"{name} must be a sequence of RovingExperiment, not one")
        exps = list(exps)
        for i, e in enumerate(exps):
            if not isinstance(e, RovingExperiment):
                raise TypeError(f"{name}[{i}] must be a RovingExperiment, got {type(e).__name__}")
        got = sorted(int(e.position) for e in exps)
        if name == "train" and got != sorted(model.positions):
            raise ValueError(
                f"train must cover the model's positions {model.positions} once each, "
                f"got positions {tuple(got)}"
            )
        if name == "valid" and (not got or len(set(got)) != len(got)):
            raise ValueError(f"valid must hold experiments at distinct positions, got {got}")
        missing = sorted(set(got) - set(model.positions))
        if missing:
            raise ValueError(f"{name} has positions {missing} that are not in the model")
        model._check(exps)
        out.append(exps)
    return out[0], out[1]


def refine_roving(
    model: RovingModel,
    train: Sequence[RovingExperiment],
    valid: Sequence[RovingExperiment],
    *,
    criterion: str = "simulation",
    max_nfev: int = 30,
    tol: float = 1e-8,
    method: str = "auto",
    weighting: str = "output",
) -> RefinementResult:
    """Refine a roving model by least squares on the recorded channels of every experiment.

    Parameters
    ----------
    model : RovingModel
        Start (the subspace model of :func:`ident.identify_roving`).
    train : sequence of RovingExperiment
        Training experiments, one at every position of ``model``.
    valid : sequence of RovingExperiment
        Validation experiments at positions of ``model``: the refined model is returned
        only if its mean validation VAF is higher than the start's and its lowest
        validation VAF is not lower.
    criterion : {"simulation", "prediction"}
        Minimise the simulation error (the output error of thesis Eq. 2-70, default) or
        the one-step prediction error of the Kalman predictor of every experiment
        (:func:`ident.identify_innovation` of the start model; its gains ``K_j`` are kept
        fixed in the refinement, so only ``(A, B, C, D, x0)`` are estimated).
    max_nfev : int
        Most residual evaluations of ``least_squares`` (not counting those of the
        finite-difference Jacobian).
    tol : float
        ``ftol``, ``xtol`` and ``gtol`` of ``least_squares``.
    method : {"auto", "trf", "gauss-newton"}
        ``"auto"`` (default): ``"gauss-newton"`` for the simulation criterion, ``"trf"``
        for prediction. Why: on the same start both reach the same minimum (cost equal to
        8 digits in tests/test_ident_refine.py) and Gauss-Newton is 6.7x faster at
        J = 4, n = 12 and the only one that fits in memory at the thesis scale.
        ``"trf"``: ``least_squares`` with the finite-difference Jacobian.
        ``"gauss-newton"`` (simulation criterion only): Levenberg-Marquardt on the
        analytic normal equations of :mod:`ident.refine_gn` (forward sensitivities per
        mode, ``J^T J`` accumulated per experiment; memory ``p^2`` instead of the
        Jacobian's ``N sum_j l_j p``: the thesis scale); ``max_nfev`` bounds its passes
        over the data, ``tol`` its relative cost decrease. It keeps no Jacobian
        (:attr:`RefinementOptimum.jacobian` is ``None``; ``gram``/``gram_weighted``
        serve :mod:`ident.uncertainty` instead).
    weighting : {"output", "channel"}
        How the recorded channels of the experiments are weighted against each other
        (:func:`residual_scales`). ``"output"`` (default): every virtual output of the
        merged model, reference or roving, has the same total weight. Why: on the
        default 60 s simulator campaign (positions 2-7, voice coils, n = 19) the
        refinement with ``"channel"`` raised every reference channel but lowered
        roving z at every position, on the training data too (not overfitting: a
        trade; lowest training VAF 99.29 -> 99.16 %, lowest validation VAF 98.99 ->
        98.83 %, start model returned); with ``"output"`` roving z rose on both
        (lowest training VAF 99.29 -> 99.38 %, validation 98.99 -> 99.05 %, mean
        99.51 -> 99.57 %) and the refined model is returned. The same trade shows on a small
        under-modelled campaign in tests/test_ident_refine_weighting.py.
        ``"channel"``: every recorded channel of every experiment has weight 1 (the
        reference outputs count ``J`` times as much as a roving output).

    Returns
    -------
    RefinementResult

    Raises
    ------
    TypeError
        ``model`` is not a RovingModel, or ``train``/``valid`` are not sequences of
        RovingExperiment.
    ValueError
        Unknown ``criterion``, ``method`` or ``weighting``, bad ``max_nfev``, ``train`` not
        covering the model's positions once each, ``valid`` with repeated or foreign
        positions, mismatched channel counts, or a start model that cannot be validated.

    Notes
    -----
    Cost (thesis Algorithm 2's structure, Eqs. 2-70, 2-76):
    ``V = 1/2 sum_j sum_k |S_j W_j (y_j(k) - C_j x_j(k) - D_j u_j(k))|^2``
    with ``x_j(k+1) = A x_j(k) + B u_j(k)``, ``x_j(0) = x0_j`` (simulation), or
    ``x_j(k+1) = A x_j(k) + B u_j(k) + K_j e_j(k)`` (prediction), over the rows
    ``C_j``, ``D_j`` of the channels experiment ``j`` recorded; ``W_j`` the output
    weights of the identification (unit RMS per virtual output by default) and ``S_j``
    the diagonal of ``weighting``'s :func:`residual_scales`. The parameterisation and
    the Jacobian are described in the module docstring. Inputs that no training
    experiment excites keep their ``B``/``D`` columns. The comparison on ``valid`` uses
    :meth:`RovingModel.vaf` (least-squares ``x0`` per validation experiment): the
    refined model is never returned when it is worse there, so a refinement that
    overfits the training data, or diverges, returns the start with the reason.
    """
    t_start = time.perf_counter()
    train, valid = _check(model, train, valid, criterion, max_nfev, method, weighting)
    if method == "auto":
        method = "gauss-newton" if criterion == "simulation" else "trf"
    names = tuple(model.output_names())
    positions = tuple(int(e.position) for e in valid)
    start_vaf = model.vaf(valid)
    nan_vaf = np.full_like(start_vaf, np.nan)

    def result(refined, returned, reason, history, its, nfev, n_par, msg, vaf_r, opt=None):
        return RefinementResult(
            model=refined if returned == "refined" else model,
            start=model,
            refined=refined,
            returned=returned,
            reason=reason,
            criterion=criterion,
            start_vaf=start_vaf,
            refined_vaf=vaf_r,
            output_names=names,
            positions=positions,
            cost_history=tuple(history),
            iterations=its,
            n_evaluations=nfev,
            seconds=time.perf_counter() - t_start,
            n_parameters=n_par,
            message=msg,
            optimum=opt,
            weighting=weighting,
        )

    a0, b0, c0, d0 = model.A, model.B, model.C, model.D
    n, m = b0.shape
    lv = c0.shape[0]
    modal = _modal_basis(a0, b0, c0) if n else "the model has no states"
    if isinstance(modal, str):
        return result(None, "start", f"not refined: {modal}", (np.nan,), 0, 0, 0, "", nan_vaf)

    # Weights of the identification (RMS of every virtual output by default).
    w = np.asarray(model.settings.weights, dtype=float)
    if w.size != lv:
        w = np.ones(lv)
    v = np.asarray(model.settings.input_weights, dtype=float)
    if v.size != m:
        v = np.ones(m)
    by_pos = {int(e.position): e for e in train}
    exps = [by_pos[p] for p in model.positions]
    rows = [model.output_rows(p) for p in model.positions]
    us = [np.asarray(e.u, dtype=float) * v for e in exps]
    ys = [np.hstack([e.y_ref, e.y_rov]) * w[r] for e, r in zip(exps, rows, strict=True)]
    active = np.flatnonzero(np.any([np.any(u != u[:1], axis=0) for u in us], axis=0))
    scales = residual_scales(rows, [len(u) for u in us], lv, weighting)
    ma = len(active)

    # Weighted, scaled, modal start: x = T x_m, u_s = u v, y_w = w y.
    t = modal.t
    t_inv = np.linalg.inv(t)
    b_s = t_inv @ (b0 / v[None, :])
    c_w = (c0 * w[:, None]) @ t
    d_w = d0 * w[:, None] / v[None, :]
    a_m = _modal_a(modal, modal.p)
    n_exp = len(exps)

    gains = None
    if criterion == "prediction":
        from ident.innovation import identify_innovation

        inn = identify_innovation(model, exps)
        gains = [
            t_inv @ inn.predictor_for(p).K / w[r][None, :]
            for p, r in zip(model.positions, rows, strict=True)
        ]

    def sim(a, b, c, d, j, x0):
        cj, dj = c[rows[j]], d[rows[j]]
        if gains is None:
            return lsim(a, b, cj, dj, us[j], x0)
        k = gains[j]
        uy = np.hstack([us[j], ys[j]])
        a_p, b_p = a - k @ cj, np.hstack([b - k @ dj, k])
        return lsim(a_p, b_p, cj, np.hstack([dj, np.zeros((len(rows[j]), len(rows[j])))]), uy, x0)

    def x0_of(a, b, c, d, j):
        cj, dj = c[rows[j]], d[rows[j]]
        if gains is None:
            return estimate_x0(a, b, cj, dj, us[j], ys[j])
        k = gains[j]
        uy = np.hstack([us[j], ys[j]])
        d_p = np.hstack([dj, np.zeros((len(rows[j]), len(rows[j])))])
        return estimate_x0(a - k @ cj, np.hstack([b - k @ dj, k]), cj, d_p, uy, ys[j])

    x0s = np.stack([x0_of(a_m, b_s, c_w, d_w, j) for j in range(n_exp)])
    sizes = (n, n * ma, lv * n, lv * ma, n_exp * n)
    offs = np.cumsum((0, *sizes))
    theta0 = np.concatenate(
        [modal.p, b_s[:, active].ravel(), c_w.ravel(), d_w[:, active].ravel(), x0s.ravel()]
    )

    def unpack(theta):
        a = _modal_a(modal, theta[: offs[1]])
        b = b_s.copy()
        b[:, active] = theta[offs[1] : offs[2]].reshape(n, ma)
        c = theta[offs[2] : offs[3]].reshape(lv, n)
        d = d_w.copy()
        d[:, active] = theta[offs[3] : offs[4]].reshape(lv, ma)
        return a, b, c, d, theta[offs[4] :].reshape(n_exp, n)

    def residuals(theta):
        a, b, c, d, x0 = unpack(theta)
        with np.errstate(all="ignore"):
            parts = [
                ((ys[j] - sim(a, b, c, d, j, x0[j])) * scales[j][None, :]).ravel()
                for j in range(n_exp)
            ]
        return np.concatenate(parts)

    history = [0.5 * float(np.sum(residuals(theta0) ** 2))]

    def callback(intermediate_result):
        history.append(float(intermediate_result.cost))

    import inspect

    import scipy.optimize as so  # imported here so that ``import ident`` stays fast

    options = {}
    fun = residuals
    if "callback" in inspect.signature(so.least_squares).parameters:
        options["callback"] = callback
    else:
        # scipy < 1.16 has no callback: keep the cost of every evaluation that improves on
        # the best so far (the accepted iterates, plus at most a few trial steps).
        def fun(theta):
            r = residuals(theta)
            cost = 0.5 * float(np.sum(r**2))
            if np.isfinite(cost) and cost < history[-1]:
                history.append(cost)
            return r

    import scipy.sparse as sp

    layout = RefinementOptimum(
        theta=theta0,
        jacobian=None,
        residuals=np.zeros(0),
        channels=np.concatenate([np.tile(r, len(u)) for r, u in zip(rows, us, strict=True)]),
        sizes=modal.sizes,
        signs=modal.signs,
        offsets=tuple(int(o) for o in offs),
        active=active,
        b_fixed=b_s,
        d_fixed=d_w,
        output_weights=w,
        input_weights=v,
        dt=float(model.system.dt),
        criterion=criterion,
        samples=tuple(len(u) for u in us),
        weighting=weighting,
        residual_scales=scales,
    )
    try:
        if method == "gauss-newton":
            from ident.refine_gn import levenberg_marquardt

            gn = levenberg_marquardt(layout, theta0, us, ys, rows, max_iter=max_nfev, tol=tol)
            history[:] = gn.cost_history
            sol = so.OptimizeResult(
                x=gn.x, jac=None, fun=residuals(gn.x), nfev=gn.n_evaluations, message=gn.message
            )
            layout = dataclasses.replace(layout, gram=gn.gram, gram_weighted=gn.gram_weighted)
        else:
            sol = so.least_squares(
                fun,
                theta0,
                method="trf",
                jac_sparsity=_sparsity(
                    rows, [len(u) for u in us], n, ma, lv, offs, gains is not None
                ),
                x_scale="jac",
                ftol=tol,
                xtol=tol,
                gtol=tol,
                max_nfev=int(max_nfev),
                **options,
            )
    except (ValueError, np.linalg.LinAlgError) as exc:
        return result(
            None,
            "start",
            f"not refined: the {method} optimisation failed ({exc})",
            history,
            0,
            0,
            len(theta0),
            "",
            nan_vaf,
        )
    a, b, c, d, x0 = unpack(sol.x)
    import control  # python-control pulls in scipy.signal: only when a model is built

    sys = model.system
    system = control.ss(
        a,
        b * v[None, :],
        c / w[:, None],
        d * v[None, :] / w[:, None],
        sys.dt,
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
    )
    refined = dataclasses.replace(model, system=system, x0_train=np.array(x0))
    optimum = dataclasses.replace(
        layout,
        theta=np.array(sol.x),
        jacobian=None if sol.jac is None else sp.csr_matrix(sol.jac),
        residuals=np.array(sol.fun),
    )
    n_its = len(history) - 1
    nfev = int(sol.nfev)
    try:
        refined_vaf = refined.vaf(valid)
    except ValueError as exc:
        return result(
            refined,
            "start",
            f"the refined model cannot be validated ({exc})",
            history,
            n_its,
            nfev,
            len(theta0),
            sol.message,
            nan_vaf,
            optimum,
        )
    # Better: a higher mean validation VAF without lowering the lowest one (the channel
    # the model explains worst must not get worse for a gain elsewhere).
    mean_s, mean_r = float(np.mean(start_vaf)), float(np.mean(refined_vaf))
    low_s, low_r = float(np.min(start_vaf)), float(np.min(refined_vaf))
    better = mean_r > mean_s and low_r >= low_s
    if better:
        reason = "its mean validation VAF is higher and its lowest is not lower"
    else:
        reason = (
            f"the refined model is not better on the validation data (mean VAF "
            f"{mean_s:.2f} -> {mean_r:.2f} %, lowest {low_s:.2f} -> {low_r:.2f} %): it "
            "overfits the training data or the start is already at a minimum"
        )
    return result(
        refined,
        "refined" if better else "start",
        reason,
        history,
        n_its,
        nfev,
        len(theta0),
        sol.message,
        refined_vaf,
        optimum,
    )


def residual_scales(
    rows: Sequence[np.ndarray], lengths: Sequence[int], n_outputs: int, weighting: str
) -> tuple[np.ndarray, ...]:
    """Factor of every recorded channel's residuals in the cost of :func:`refine_roving`.

    Parameters
    ----------
    rows : sequence of ndarray of int
        Per experiment ``j``, the virtual outputs (rows of ``C``) it recorded.
    lengths : sequence of int
        Per experiment, its training samples ``N_j``.
    n_outputs : int
        Virtual outputs ``l0 + J lj`` of the model.
    weighting : {"output", "channel"}
        ``"output"``: every virtual output has the same total weight, however many
        experiments recorded it. ``"channel"``: every recorded channel of every
        experiment has weight 1.

    Returns
    -------
    tuple of ndarray
        Per experiment ``j``, ``s_j`` with ``len(rows[j])`` entries.

    Raises
    ------
    ValueError
        Unknown ``weighting``, mismatched ``rows``/``lengths``, a row outside
        ``n_outputs``, or a virtual output that no experiment recorded.

    Notes
    -----
    The cost is ``V = 1/2 sum_j sum_{i in rows_j} s_ji^2 sum_k e_ji(k)^2``
    (thesis Eq. 2-70 per experiment, summed as in Algorithm 2), ``e_ji`` the weighted
    output error of channel ``i`` of experiment ``j``. With ``"channel"``
    (``s_ji = 1``) a reference output, recorded by all ``J`` experiments, counts ``J``
    times as much as a roving output, recorded by one: the least-squares fit trades
    roving accuracy for reference accuracy (seen on the default 60 s simulator
    campaign, positions 2-7: the worst roving channel's validation VAF fell while every
    reference channel's rose). ``"output"`` sets
    ``s_ji^2 = N_bar / sum_{j' records i} N_j'`` (``N_bar`` the mean record length), so
    every virtual output, reference or roving, weighs ``N_bar`` samples in all: each
    model output of the merged model is fitted with equal weight, as the thesis'
    validation (a VAF per output, Tables 2-1 .. 2-10) judges them. With equal record
    lengths a roving channel keeps weight 1 and a reference channel gets ``1 / J``.
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    rows = [np.asarray(r, dtype=int) for r in rows]
    lengths = [int(n) for n in lengths]
    if len(rows) != len(lengths) or not rows:
        raise ValueError(
            f"rows and lengths must have one entry per experiment, got {len(rows)} and "
            f"{len(lengths)}"
        )
    if any(r.size and (r.min() < 0 or r.max() >= n_outputs) for r in rows):
        raise ValueError(f"rows must index the {n_outputs} virtual outputs")
    if weighting == "channel":
        return tuple(np.ones(len(r)) for r in rows)
    recorded = np.zeros(n_outputs)
    for r, n in zip(rows, lengths, strict=True):
        np.add.at(recorded, r, n)
    if np.any(recorded == 0):
        missing = np.flatnonzero(recorded == 0).tolist()
        raise ValueError(f"virtual outputs {missing} are recorded by no experiment")
    n_bar = sum(lengths) / len(lengths)
    return tuple(np.sqrt(n_bar / recorded[r]) for r in rows)


def _sparsity(
    rows: list[np.ndarray],
    lengths: list[int],
    n: int,
    ma: int,
    lv: int,
    offs: np.ndarray,
    coupled: bool,
) -> object:
    """Which parameters move which residuals: ``(sum_j N_j l_j, p)``, 0/1.

    Per experiment ``j`` a pattern ``P_j`` (recorded channel x parameter) repeated over
    its samples (rows are time-major). ``A``, ``B`` and ``x0_j`` move every channel of
    ``j``; a row of ``C``/``D`` only its own channel in simulation, every channel of
    ``j`` in prediction (the predictor feeds the output errors back into the state).
    """
    import scipy.sparse as sp

    n_par = int(offs[-1])
    blocks = []
    for j, (r, length) in enumerate(zip(rows, lengths, strict=True)):
        p = np.zeros((len(r), n_par))
        p[:, : offs[2]] = 1.0
        p[:, offs[4] + j * n : offs[4] + (j + 1) * n] = 1.0
        for i, row in enumerate(r):
            targets = slice(None) if coupled else i
            p[targets, offs[2] + row * n : offs[2] + (row + 1) * n] = 1.0
            p[targets, offs[3] + row * ma : offs[3] + (row + 1) * ma] = 1.0
        blocks.append(sp.kron(sp.csr_matrix(np.ones((length, 1))), sp.csr_matrix(p)))
    return sp.vstack(blocks, format="csr")
