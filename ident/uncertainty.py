"""Uncertainty of a refined roving model: parameter covariance, frequency-response bands
and modal frequencies/damping with standard deviations (issue 16 item 4).

Thesis 4-2-2 lists model uncertainty among what is missing. :func:`ident.refine_roving`
ends at a least-squares optimum ``theta`` of the weighted residuals ``r(theta)`` of every
recorded channel of every experiment; its Jacobian ``J = dr/dtheta`` there
(:class:`ident.refine.RefinementOptimum`) gives the first-order (asymptotic) covariance
of ``theta`` (:func:`parameter_covariance`), which is propagated by the delta method to
``|G(e^{jw})|`` and ``arg G`` per input-output pair (:func:`frequency_response_bands`)
and to the poles as natural frequencies and damping ratios (:func:`modal_uncertainty`).
With ``method="gauss-newton"`` (thesis scale) the refinement keeps ``J^T J`` and
``J^T S J`` instead of ``J`` (:func:`covariance_from_normal`); the result is the same.

Covariance
----------
The refinement minimises ``1/2 |r|^2`` with fixed channel weights (the identification's,
RMS by default, times the residual scales of :func:`ident.refine.residual_scales`, so
that every virtual output weighs the same; the Jacobian and the residuals at the optimum
carry them), not with the inverse noise variances, so the covariance of *that*
estimator is the sandwich ``(J^T J)^+ J^T S J (J^T J)^+`` with ``S`` diagonal, the
residual variance of every row's group (``sigma_c^2``: the residual mean square of one
channel of one experiment, so experiments may differ in noise, corrected by the degrees
of freedom ``1 - p_eff / r``). With equal
``sigma_c = sigma`` it is the textbook ``sigma^2 (J^T J)^+`` (Ljung 1999, Section 9.3);
with unequal ones the sandwich is right and ``(J^T W J)^-1`` would be the covariance
of a re-weighted estimator that was not computed. The initial states ``x0_j`` are
nuisance parameters: they are estimated with the rest, and the model's covariance is
the corresponding block of the joint one (their uncertainty is accounted for, not
ignored). The formula assumes white residuals: true for the simulation criterion with
white measurement noise (an output-error model), and for the prediction criterion
when the predictor is right; with process noise and the simulation criterion the
residuals are coloured and the bands are too narrow (use ``criterion="prediction"``).

Redundant directions
--------------------
A state-space model is only determined up to a similarity transform. The refinement's
real modal form fixes ``A`` up to the transforms that commute with it: per complex
mode a scaling and a rotation of its 2x2 block (``alpha I + beta [[0, 1], [-1, 0]]``),
per real mode a scaling; ``n`` directions in all along which ``r(theta)`` is exactly
constant (``B -> T^-1 B``, ``C -> C T``, ``x0 -> T^-1 x0``), so ``J^T J`` is singular.
They are removed by an explicit projection, not by a rank threshold: with
``Q`` an orthonormal basis of the complement of these tangent directions (computed
analytically at the optimum, :func:`similarity_directions`), ``(J^T J)^+`` is replaced by
``Q (Q^T J^T J Q)^+ Q^T``, in a column-scaled basis (every ``J`` column to unit norm, so
the pseudo-inverse's threshold is not set by the parameters' units). The projection
is preferred to a plain pseudo-inverse because a finite-difference Jacobian is only
nearly singular along these directions, and a threshold that sees a direction of
slope ``1e-9`` as identifiable gives it a huge variance. Quantities that do not depend
on the basis (``G``, the poles) have zero gradient along the removed directions, so
they do not depend on this choice; the individual ``B``, ``C`` entries do.

Frequency response and poles
----------------------------
``G(z) = C (zI - A)^-1 B + D`` and its gradient are exact (analytic in the modal form):
``dG/dtheta_A = C R dA/dtheta R B`` with ``R = (zI - A)^-1``, ``dG/dB_ij = (C R)_{:, i}
e_j^T``, ``dG/dC_ri = e_r (R B)_{i, :}``, ``dG/dD_rj = e_r e_j^T``. In the modal form
each pole is a function of its own one or two parameters (``rho = R_MAX exp(-exp p)``,
angle ``theta``), so the eigenvalue sensitivity ``dlambda = w^H dA v / w^H v`` reduces
to that chain rule, and ``s = ln(lambda) / dt``, ``f_n = |s| / 2 pi``,
``zeta = -Re(s) / |s|`` follow. Bands are ``|G| +- z_{(1 + level)/2} std``: first order,
symmetric in ``|G|`` (not in dB); a band of width comparable to ``|G|`` is beyond the
linearisation.

Length: the covariance, its two sources (Jacobian or normal equations) and its two
propagations share the parameter layout and the projection; split, each would re-derive it.

References
----------
L. Ljung, System Identification: Theory for the User, 2nd ed., 1999, Sections 9.2-9.3.
R. Pintelon, J. Schoukens, System Identification: A Frequency Domain Approach, 2nd ed.,
2012 (covariance of weighted least-squares estimates, non-identifiable parameterisations).
Thesis (Prins 2017) 4-2-2 (uncertainty listed as missing); the cost is that of its
Algorithm 2, Eqs. 2-70 .. 2-76, as refined by :func:`ident.refine_roving`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.refine import R_MAX, RefinementOptimum, RefinementResult
from ident.roving import RovingModel

__all__ = [
    "FrequencyResponseBands",
    "ModalUncertainty",
    "ParameterCovariance",
    "RefinementUncertainty",
    "covariance_from_normal",
    "frequency_response_bands",
    "modal_uncertainty",
    "parameter_covariance",
    "refinement_uncertainty",
    "similarity_directions",
]


@dataclass(frozen=True)
class ParameterCovariance:
    """Outcome of :func:`parameter_covariance`.

    Attributes
    ----------
    covariance : ndarray, shape (p, p)
        First-order covariance of the parameters (redundant directions projected out).
    group_variance : ndarray, shape (g,)
        Residual variance ``sigma_c^2`` of every group (channel) ``0 .. g - 1`` (NaN for
        a group without rows).
    rank : int
        Numerical rank of the projected ``J^T J``.
    n_removed : int
        Redundant directions projected out.
    dof : int
        Residuals minus identifiable parameters.
    """

    covariance: np.ndarray
    group_variance: np.ndarray
    rank: int
    n_removed: int
    dof: int


def _finite(name: str, value: object, ndim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (it holds NaN or inf)")
    return arr


def parameter_covariance(
    jacobian: object,
    residuals: object,
    groups: object,
    *,
    free: object | None = None,
    rcond: float = 1e-10,
) -> ParameterCovariance:
    """First-order covariance of a least-squares estimate from its Jacobian at the optimum.

    Parameters
    ----------
    jacobian : array_like or scipy.sparse matrix, shape (r, p)
        ``d residuals / d theta`` at the optimum.
    residuals : array_like, shape (r,)
        Residuals at the optimum.
    groups : array_like of int, shape (r,)
        Group (channel) of every residual, ``0 <= groups``: the residual variance is
        estimated per group.
    free : array_like, shape (p, k), optional
        Directions along which the residuals are exactly constant (similarity
        transforms, :func:`similarity_directions`): projected out.
    rcond : float
        Relative threshold of the pseudo-inverse of the projected, column-scaled ``J^T J``.

    Returns
    -------
    ParameterCovariance

    Raises
    ------
    ValueError
        A non-finite or wrongly shaped argument, or negative groups.

    Notes
    -----
    ``Cov = D Q H^+ (Q^T D J^T S J D Q) H^+ Q^T D`` with ``H = Q^T D J^T J D Q``, ``D``
    the column scaling, ``Q`` an orthonormal basis of the complement of ``D^-1 free``,
    ``S = diag(sigma_c^2)`` per row (Ljung 1999, Section 9.3; the sandwich form for a
    fixed weighting; module docstring).
    """
    import scipy.sparse as sp

    j_mat = _finite("jacobian", jacobian.toarray() if sp.issparse(jacobian) else jacobian, 2)
    r, p = j_mat.shape
    res = _finite("residuals", residuals, 1)
    if res.shape != (r,):
        raise ValueError(f"residuals must have shape ({r},) like jacobian's rows, got {res.shape}")
    grp = np.asarray(groups)
    if grp.shape != (r,) or not np.issubdtype(grp.dtype, np.integer) or np.any(grp < 0):
        raise ValueError(
            f"groups must be non-negative integers of shape ({r},), got dtype {grp.dtype} "
            f"and shape {grp.shape}"
        )
    if free is None:
        f_mat = np.zeros((p, 0))
    else:
        f_mat = _finite("free", free, 2)
        if f_mat.shape[0] != p:
            raise ValueError(f"free must have shape ({p}, k), got {f_mat.shape}")
    if not (np.isfinite(rcond) and 0 < rcond < 1):
        raise ValueError(f"rcond must be in (0, 1), got {rcond!r}")
    n_groups = int(grp.max()) + 1 if r else 0
    counts = np.bincount(grp, minlength=n_groups)
    sums = np.bincount(grp, weights=res**2, minlength=n_groups)
    with np.errstate(invalid="ignore", divide="ignore"):
        ms = sums / counts
    h = j_mat.T @ j_mat
    meat = j_mat.T @ (j_mat * ms[grp][:, None])
    cov, rank, dof = _sandwich(h, meat, r, f_mat, rcond)
    return ParameterCovariance(
        covariance=cov,
        group_variance=ms * (r / dof),
        rank=rank,
        n_removed=int(f_mat.shape[1]),
        dof=dof,
    )


def _sandwich(
    h: np.ndarray, meat: np.ndarray, r: int, f_mat: np.ndarray, rcond: float
) -> tuple[np.ndarray, int, int]:
    """``D Q H^+ Q^T D meat D Q H^+ Q^T D r / dof`` (:func:`parameter_covariance`)."""
    import scipy.linalg as sla

    p = h.shape[0]
    norms = np.sqrt(np.maximum(np.diag(h), 0.0))  # the column norms of J
    scale = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 1.0)
    outer = scale[:, None] * scale[None, :]
    # Free directions in the scaled basis (theta = D theta_s): D^-1 v.
    q = sla.null_space((f_mat / scale[:, None]).T) if f_mat.shape[1] else np.eye(p)
    hq = q.T @ (h * outer) @ q
    w, v = np.linalg.eigh(0.5 * (hq + hq.T))
    keep = w > rcond * max(float(w[-1]), np.finfo(float).tiny)
    rank = int(np.count_nonzero(keep))
    h_pinv = (v[:, keep] / w[keep]) @ v[:, keep].T
    dof = max(r - rank, 1)
    cov_q = h_pinv @ (q.T @ (meat * outer) @ q) @ h_pinv * (r / dof)
    cov = (q @ cov_q @ q.T) * outer
    return 0.5 * (cov + cov.T), rank, dof


def covariance_from_normal(
    gram: object,
    gram_weighted: object,
    n_residuals: int,
    *,
    free: object | None = None,
    rcond: float = 1e-10,
) -> ParameterCovariance:
    """:func:`parameter_covariance` from ``J^T J`` and ``J^T S J`` instead of ``J``.

    Parameters
    ----------
    gram : array_like, shape (p, p)
        ``J^T J``.
    gram_weighted : array_like, shape (p, p)
        ``J^T S J``, ``S`` diagonal: every residual's group mean square (no
        degrees-of-freedom correction; :func:`ident.refine_gn.normal_equations`).
    n_residuals : int
        Rows of ``J``.
    free, rcond
        As in :func:`parameter_covariance`.

    Returns
    -------
    ParameterCovariance
        With an empty ``group_variance`` (the groups are not known here).

    Raises
    ------
    ValueError
        A non-finite, non-square or mismatched matrix, or a bad ``n_residuals``.
    """
    h = _finite("gram", gram, 2)
    p = h.shape[0]
    if h.shape != (p, p):
        raise ValueError(f"gram must be square, got shape {h.shape}")
    meat = _finite("gram_weighted", gram_weighted, 2)
    if meat.shape != (p, p):
        raise ValueError(f"gram_weighted must have shape {(p, p)} like gram, got {meat.shape}")
    if isinstance(n_residuals, bool) or not isinstance(n_residuals, int | np.integer):
        raise ValueError(f"n_residuals must be an int, got {n_residuals!r}")
    if n_residuals < 1:
        raise ValueError(f"n_residuals must be positive, got {n_residuals}")
    f_mat = np.zeros((p, 0)) if free is None else _finite("free", free, 2)
    if f_mat.shape[0] != p:
        raise ValueError(f"free must have shape ({p}, k), got {f_mat.shape}")
    if not (np.isfinite(rcond) and 0 < rcond < 1):
        raise ValueError(f"rcond must be in (0, 1), got {rcond!r}")
    cov, rank, dof = _sandwich(h, meat, int(n_residuals), f_mat, rcond)
    return ParameterCovariance(cov, np.zeros(0), rank, int(f_mat.shape[1]), dof)


def _blocks(optimum: RefinementOptimum) -> list[np.ndarray]:
    out, k = [], 0
    for size in optimum.sizes:
        out.append(np.arange(k, k + size))
        k += size
    return out


def similarity_directions(optimum: RefinementOptimum) -> np.ndarray:
    """Tangents ``(p, n)`` of the similarity transforms that keep the modal form of ``A``.

    For ``T = I + eps E`` with ``E`` commuting with ``A`` (per mode the identity on its
    block, and for a complex mode also the rotation ``[[0, 1], [-1, 0]]``):
    ``dB = -E B``, ``dC = C E``, ``dx0_j = -E x0_j``, ``dA = dD = 0``. The residuals are
    constant along every column (module docstring, Redundant directions).
    """
    a, b, c, _, x0 = optimum.matrices()
    o, act = optimum.offsets, optimum.active
    gens = []
    rot = np.array([[0.0, 1.0], [-1.0, 0.0]])
    for idx in _blocks(optimum):
        base = np.eye(len(idx))
        gens.append((idx, base))
        if len(idx) == 2:
            gens.append((idx, rot))
    out = np.zeros((o[-1], len(gens)))
    n = a.shape[0]
    for k, (idx, g) in enumerate(gens):
        e = np.zeros((n, n))
        e[np.ix_(idx, idx)] = g
        out[o[1] : o[2], k] = (-(e @ b)[:, act]).ravel()
        out[o[2] : o[3], k] = (c @ e).ravel()
        out[o[4] :, k] = (-(x0 @ e.T)).ravel()
    return out


@dataclass(frozen=True)
class RefinementUncertainty:
    """The refined model with the covariance of its parameters (:func:`refinement_uncertainty`).

    Attributes
    ----------
    model : RovingModel
        The least-squares optimum (:attr:`RefinementResult.refined`), whose uncertainty
        this is (also when the refinement returned its start).
    optimum : RefinementOptimum
    parameters : ParameterCovariance
        Over all of ``theta`` (model and initial states).
    """

    model: RovingModel
    optimum: RefinementOptimum
    parameters: ParameterCovariance


def refinement_uncertainty(result: RefinementResult) -> RefinementUncertainty:
    """Covariance of the parameters of a refined roving model (module docstring).

    Parameters
    ----------
    result : RefinementResult
        Of :func:`ident.refine_roving`; it must hold its optimum.

    Returns
    -------
    RefinementUncertainty

    Raises
    ------
    TypeError
        ``result`` is not a RefinementResult.
    ValueError
        ``result`` holds no optimum (the refinement could not run: its reason is named).
    """
    if not isinstance(result, RefinementResult):
        raise TypeError(f"result must be a RefinementResult, got {type(result).__name__}")
    opt = result.optimum
    if opt is None or result.refined is None:
        raise ValueError(f"result holds no optimum to take the uncertainty at: {result.reason}")
    free = similarity_directions(opt)
    if opt.jacobian is not None:
        # Groups: (experiment, channel), each with its own residual variance.
        n_rows = opt.residuals.size
        per_sample = n_rows // max(sum(opt.samples), 1)
        exp = np.repeat(np.arange(len(opt.samples)), np.array(opt.samples) * per_sample)
        lv = opt.output_weights.size
        groups = exp * lv + opt.channels if exp.size == n_rows else opt.channels
        cov = parameter_covariance(opt.jacobian, opt.residuals, groups, free=free)
    elif opt.gram is not None and opt.gram_weighted is not None:
        cov = covariance_from_normal(opt.gram, opt.gram_weighted, opt.residuals.size, free=free)
    else:
        raise ValueError("result holds no Jacobian and no normal equations at its optimum")
    return RefinementUncertainty(model=result.refined, optimum=opt, parameters=cov)


@dataclass(frozen=True)
class FrequencyResponseBands:
    """First-order confidence bands on ``G(e^{j 2 pi f dt})`` (:func:`frequency_response_bands`).

    Attributes
    ----------
    frequencies : ndarray, shape (F,)
        Hz.
    magnitude, magnitude_std : ndarray, shape (F, l, m)
        ``|G|`` (output units per input unit) and its standard deviation.
    phase, phase_std : ndarray, shape (F, l, m)
        ``arg G`` in rad (unwrapped along frequency) and its standard deviation.
    level : float
        Confidence level of :attr:`lower` / :attr:`upper`.
    z : float
        Their half width in standard deviations (the normal quantile of level).
    output_names, input_names : tuple of str
    """

    frequencies: np.ndarray
    magnitude: np.ndarray
    magnitude_std: np.ndarray
    phase: np.ndarray
    phase_std: np.ndarray
    level: float
    z: float
    output_names: tuple[str, ...]
    input_names: tuple[str, ...]

    @property
    def lower(self) -> np.ndarray:
        """``|G| - z std``, clipped at 0."""
        return np.maximum(self.magnitude - self.z * self.magnitude_std, 0.0)

    @property
    def upper(self) -> np.ndarray:
        """``|G| + z std``."""
        return self.magnitude + self.z * self.magnitude_std


def _check_unc(unc: object) -> RefinementUncertainty:
    if not isinstance(unc, RefinementUncertainty):
        raise TypeError(
            f"uncertainty must be a RefinementUncertainty (refinement_uncertainty), got "
            f"{type(unc).__name__}"
        )
    return unc


def _check_level(level: object) -> float:
    if isinstance(level, bool) or not isinstance(level, float | int) or not 0 < level < 1:
        raise ValueError(f"level must be a number in (0, 1), got {level!r}")
    return float(level)


def _pole_derivatives(opt: RefinementOptimum, theta: np.ndarray) -> list[list[np.ndarray]]:
    """Per modal block, ``dA_block / dtheta`` for each of its parameters."""
    out = []
    for idx in _blocks(opt):
        k = int(idx[0])
        rho = R_MAX * np.exp(-np.exp(theta[k]))
        drho = -rho * np.exp(theta[k])
        if len(idx) == 2:
            cs, sn = np.cos(theta[k + 1]), np.sin(theta[k + 1])
            rot = np.array([[cs, sn], [-sn, cs]])
            out.append([drho * rot, rho * np.array([[-sn, cs], [-cs, -sn]])])
        else:
            out.append([np.array([[opt.signs[k] * drho]])])
    return out


def frequency_response_bands(
    uncertainty: RefinementUncertainty, frequencies: object, *, level: float = 0.95
) -> FrequencyResponseBands:
    """Confidence bands on the magnitude and phase of every input-output pair.

    Parameters
    ----------
    uncertainty : RefinementUncertainty
        Of :func:`refinement_uncertainty`.
    frequencies : array_like, shape (F,)
        Frequencies in Hz, finite, in ``[0, fs / 2]``.
    level : float
        Confidence level of the bands, in (0, 1).

    Returns
    -------
    FrequencyResponseBands
        In the units of the data (the identification's weights undone).

    Raises
    ------
    TypeError
        ``uncertainty`` is not a RefinementUncertainty.
    ValueError
        ``frequencies`` not a finite 1-D array in ``[0, fs / 2]``, or ``level`` outside (0, 1).

    Notes
    -----
    Delta method: ``var |G| = g^T Cov g`` with ``g = Re(conj(G) dG/dtheta) / |G|`` and
    ``var arg G = h^T Cov h``, ``h = Im(conj(G) dG/dtheta) / |G|^2`` (module docstring
    for ``dG/dtheta``; Ljung 1999, Section 9.4, first-order propagation).
    """
    from scipy.stats import norm

    unc = _check_unc(uncertainty)
    level = _check_level(level)
    f = _finite("frequencies", frequencies, 1)
    opt = unc.optimum
    nyq = 0.5 / opt.dt
    if f.size == 0 or np.any(f < 0) or np.any(f > nyq * (1 + 1e-12)):
        raise ValueError(f"frequencies must be a non-empty 1-D array in [0, {nyq:g}] Hz")
    a, b, c, d, _ = opt.matrices()
    o, act = opt.offsets, opt.active
    n, m = b.shape
    lv, ma = c.shape[0], len(act)
    p_model = o[4]
    cov = unc.parameters.covariance[:p_model, :p_model]
    dpole = _pole_derivatives(opt, opt.theta)
    unweight = opt.input_weights[None, :] / opt.output_weights[:, None]
    mag = np.empty((f.size, lv, m))
    mag_sd, ph, ph_sd = np.empty_like(mag), np.empty_like(mag), np.empty_like(mag)
    eye = np.eye(n)
    for i, fk in enumerate(f):
        z = np.exp(2j * np.pi * fk * opt.dt)
        zi_a = z * eye - a
        rb = np.linalg.solve(zi_a, b)  # (n, m)
        lc = np.linalg.solve(zi_a.T, c.T).T  # (lv, n)
        g = (c @ rb + d) * unweight
        dg = np.zeros((lv, m, p_model), dtype=complex)
        for idx, ders in zip(_blocks(opt), dpole, strict=True):
            for q, da in enumerate(ders):
                dg[:, :, idx[0] + q] = lc[:, idx] @ da @ rb[idx, :]
        # B[i, act[jj]] -> column act[jj] of G gets (C R)[:, i].
        dgb = np.zeros((lv, m, n, ma), dtype=complex)
        dgb[:, act, :, np.arange(ma)] = lc[None, :, :]
        dg[:, :, o[1] : o[2]] = dgb.reshape(lv, m, n * ma)
        dgc = np.zeros((lv, m, lv, n), dtype=complex)
        dgc[np.arange(lv), :, np.arange(lv), :] = rb.T[None, :, :]
        dg[:, :, o[2] : o[3]] = dgc.reshape(lv, m, lv * n)
        dgd = np.zeros((lv, m, lv, ma))
        dgd[
            np.arange(lv)[:, None], act[None, :], np.arange(lv)[:, None], np.arange(ma)[None, :]
        ] = 1
        dg[:, :, o[3] : o[4]] = dgd.reshape(lv, m, lv * ma)
        dg *= unweight[:, :, None]
        absg = np.abs(g)
        safe = np.where(absg > 0, absg, np.finfo(float).tiny)
        gm = (np.real(np.conj(g)[:, :, None] * dg) / safe[:, :, None]).reshape(lv * m, -1)
        gp = (np.imag(np.conj(g)[:, :, None] * dg) / safe[:, :, None] ** 2).reshape(lv * m, -1)
        mag[i], ph[i] = absg, np.angle(g)
        mag_sd[i] = np.sqrt(np.maximum(np.sum((gm @ cov) * gm, axis=1), 0)).reshape(lv, m)
        ph_sd[i] = np.sqrt(np.maximum(np.sum((gp @ cov) * gp, axis=1), 0)).reshape(lv, m)
    model = unc.model
    return FrequencyResponseBands(
        frequencies=f,
        magnitude=mag,
        magnitude_std=mag_sd,
        phase=np.unwrap(ph, axis=0),
        phase_std=ph_sd,
        level=level,
        z=float(norm.ppf(0.5 * (1 + level))),
        output_names=tuple(model.output_names()),
        input_names=tuple(str(x) for x in model.system.input_labels),
    )


@dataclass(frozen=True)
class ModalUncertainty:
    """Poles of the refined model with standard deviations (:func:`modal_uncertainty`).

    One entry per mode (a complex pair or a real pole), in the refinement's order
    (increasing pole angle).

    Attributes
    ----------
    poles : ndarray of complex, shape (k,)
        Discrete-time poles (the member with ``Im >= 0`` of a pair).
    frequency_hz, frequency_std_hz : ndarray, shape (k,)
        Natural frequency ``|ln(lambda)| / (2 pi dt)`` and its standard deviation.
    damping, damping_std : ndarray, shape (k,)
        Damping ratio ``-Re ln(lambda) / |ln(lambda)|`` and its standard deviation.
    """

    poles: np.ndarray
    frequency_hz: np.ndarray
    frequency_std_hz: np.ndarray
    damping: np.ndarray
    damping_std: np.ndarray

    def table(self) -> str:
        """The modes as a text table: frequency and damping, each with its std."""
        lines = [f"{'mode':>4}  {'f [Hz]':>10}  {'std [Hz]':>9}  {'zeta [%]':>9}  {'std [%]':>8}"]
        for k in range(self.poles.size):
            lines.append(
                f"{k + 1:>4}  {self.frequency_hz[k]:>10.4g}  {self.frequency_std_hz[k]:>9.2g}  "
                f"{100 * self.damping[k]:>9.4g}  {100 * self.damping_std[k]:>8.2g}"
            )
        return "\n".join(lines)


def modal_uncertainty(uncertainty: RefinementUncertainty) -> ModalUncertainty:
    """Natural frequencies and damping ratios of the refined model with standard deviations.

    Parameters
    ----------
    uncertainty : RefinementUncertainty

    Returns
    -------
    ModalUncertainty

    Raises
    ------
    TypeError
        ``uncertainty`` is not a RefinementUncertainty.

    Notes
    -----
    ``lambda = rho e^{i theta}``, ``ln rho = ln R_MAX - e^p`` (the refinement's pole
    parameters), ``s = (ln rho + i theta) / dt``; ``omega_n = |s|``, ``zeta = -Re s /
    omega_n`` with gradients by the chain rule in ``(p, theta)`` of each mode only (the
    eigenvalue sensitivity in the modal form; module docstring), variances ``g^T Cov g``.
    A negative real pole has ``theta = pi``, fixed.
    """
    unc = _check_unc(uncertainty)
    opt = unc.optimum
    cov, th, dt = unc.parameters.covariance, opt.theta, opt.dt
    poles, fr, fr_sd, ze, ze_sd = [], [], [], [], []
    for idx in _blocks(opt):
        k = int(idx[0])
        ep = np.exp(th[k])
        sig = (np.log(R_MAX) - ep) / dt
        ang = th[k + 1] if len(idx) == 2 else (np.pi if opt.signs[k] < 0 else 0.0)
        wd = ang / dt
        wn = np.hypot(sig, wd)
        dsig = np.array([-ep / dt, 0.0])  # d/dp, d/dtheta
        dwd = np.array([0.0, 1.0 / dt])
        dwn = (sig * dsig + wd * dwd) / wn
        dze = -(dsig * wn - sig * dwn) / wn**2
        sub = idx if len(idx) == 2 else np.array([k])
        cs = cov[np.ix_(sub, sub)]
        gw, gz = dwn[: len(sub)], dze[: len(sub)]
        poles.append(np.exp((sig + 1j * wd) * dt))
        fr.append(wn / (2 * np.pi))
        fr_sd.append(np.sqrt(max(gw @ cs @ gw, 0.0)) / (2 * np.pi))
        ze.append(-sig / wn)
        ze_sd.append(np.sqrt(max(gz @ cs @ gz, 0.0)))
    return ModalUncertainty(
        poles=np.array(poles),
        frequency_hz=np.array(fr),
        frequency_std_hz=np.array(fr_sd),
        damping=np.array(ze),
        damping_std=np.array(ze_sd),
    )
