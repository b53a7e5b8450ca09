"""Discrete-time state-space algebra on ``control.StateSpace`` with named ports.

The synthesis code of :mod:`cvip_sim.control` multiplies, stacks and inverts many small
systems. python-control's operators drop the port names and accept continuous systems
silently, so this module holds the few operations the synthesis needs, each of which
checks that every operand is discrete-time with the same sampling time and keeps the
names a user will look the ports up by.

Products are written in the order of the mathematics: ``series(G1, G2)`` is ``G1 G2``,
i.e. ``G2`` acts first.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np
from scipy import linalg

__all__ = [
    "balance_states",
    "block_diag",
    "close_loop",
    "closed_loop_poles",
    "diagonal_scaling",
    "freqresp",
    "gain",
    "h2_norm_squared",
    "hstack",
    "is_stable",
    "make_ss",
    "matrices",
    "minimal_realization",
    "modal_damping",
    "negate",
    "parallel",
    "peak_gain",
    "require_discrete",
    "require_stable",
    "sampling_time",
    "select",
    "series",
    "stein",
    "transpose",
    "vstack",
]


def sampling_time(sys: control.StateSpace, name: str = "sys") -> float:
    """Return the sampling time of a discrete-time system, or raise.

    Raises
    ------
    TypeError
        If ``sys`` is not a ``control.StateSpace``.
    ValueError
        If ``sys`` is continuous-time or has an unspecified sampling time (``dt=True``).
    """
    if not isinstance(sys, control.StateSpace):
        raise TypeError(f"{name}: expected a control.StateSpace, got {type(sys).__name__}")
    dt = sys.dt
    if dt is None or dt is True or dt is False or not np.isfinite(dt) or dt <= 0:
        raise ValueError(
            f"{name}: expected a discrete-time system with a positive sampling time, "
            f"got dt={dt!r} (continuous-time systems must be discretised first)"
        )
    return float(dt)


def require_discrete(*systems: control.StateSpace, names: Sequence[str] | None = None) -> float:
    """Check that all systems are discrete-time with one sampling time and return it.

    Raises
    ------
    ValueError
        If a system is continuous-time, or the sampling times differ (relative 1e-12).
    """
    if not systems:
        raise ValueError("require_discrete: no systems given")
    labels = list(names) if names is not None else [f"system {i}" for i in range(len(systems))]
    dts = [sampling_time(s, n) for s, n in zip(systems, labels, strict=True)]
    for dt, label in zip(dts[1:], labels[1:], strict=True):
        if abs(dt - dts[0]) > 1e-12 * dts[0]:
            raise ValueError(
                f"sampling time mismatch: {labels[0]} has dt={dts[0]!r}, {label} has dt={dt!r}"
            )
    return dts[0]


def matrices(sys: control.StateSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return float copies of ``(A, B, C, D)``; the caller's system is never aliased."""
    return tuple(np.array(m, dtype=float, copy=True) for m in (sys.A, sys.B, sys.C, sys.D))


def make_ss(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    dt: float,
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    name: str | None = None,
) -> control.StateSpace:
    """Build a discrete ``control.StateSpace`` with named ports (any state count, even 0)."""
    D = np.atleast_2d(np.asarray(D, dtype=float))
    p, m = D.shape
    if p == 0 or m == 0:
        raise ValueError(
            f"make_ss: a system needs at least one input and one output, got D of shape "
            f"{D.shape} (python-control cannot represent empty port lists)"
        )
    n = np.asarray(A).shape[0] if np.size(A) else 0
    A = np.asarray(A, dtype=float).reshape(n, n)
    B = np.asarray(B, dtype=float).reshape(n, m)
    C = np.asarray(C, dtype=float).reshape(p, n)
    for label, mat in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(mat)):
            raise ValueError(f"make_ss: matrix {label} has non-finite entries")
    kwargs = {}
    if inputs is not None:
        if len(inputs) != m:
            raise ValueError(f"make_ss: {len(inputs)} input names for {m} inputs")
        kwargs["inputs"] = list(inputs)
    if outputs is not None:
        if len(outputs) != p:
            raise ValueError(f"make_ss: {len(outputs)} output names for {p} outputs")
        kwargs["outputs"] = list(outputs)
    if name is not None:
        kwargs["name"] = name
    return control.ss(A, B, C, D, dt, **kwargs)


def gain(
    D: np.ndarray,
    dt: float,
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
) -> control.StateSpace:
    """A static gain as a discrete state-space system without states."""
    D = np.atleast_2d(np.asarray(D, dtype=float))
    return make_ss(
        np.zeros((0, 0)),
        np.zeros((0, D.shape[1])),
        np.zeros((D.shape[0], 0)),
        D,
        dt,
        inputs=inputs,
        outputs=outputs,
    )


def select(
    sys: control.StateSpace,
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
) -> control.StateSpace:
    """Sub-system with the named inputs and outputs, in the order given.

    Raises
    ------
    KeyError
        If a name is not among the system's port names (the message lists them).
    """
    sampling_time(sys)

    def indices(names: Sequence[str] | None, labels: list[str], kind: str) -> list[int]:
        if names is None:
            return list(range(len(labels)))
        if isinstance(names, str):
            raise TypeError(f"select: {kind} must be a sequence of names, not a string")
        out = []
        for nm in names:
            if nm not in labels:
                raise KeyError(f"select: unknown {kind} name {nm!r}; available: {labels}")
            out.append(labels.index(nm))
        return out

    ii = indices(inputs, list(sys.input_labels), "input")
    oo = indices(outputs, list(sys.output_labels), "output")
    A, B, C, D = matrices(sys)
    return make_ss(
        A,
        B[:, ii],
        C[oo, :],
        D[np.ix_(oo, ii)],
        sys.dt,
        inputs=[sys.input_labels[i] for i in ii],
        outputs=[sys.output_labels[i] for i in oo],
    )


def series(*systems: control.StateSpace) -> control.StateSpace:
    """Product ``G1 G2 ... Gk`` (``Gk`` acts first); names: inputs of Gk, outputs of G1.

    Raises
    ------
    ValueError
        On a dimension or sampling-time mismatch.
    """
    if not systems:
        raise ValueError("series: no systems given")
    dt = require_discrete(*systems)
    result = systems[-1]
    for left in reversed(systems[:-1]):
        if left.ninputs != result.noutputs:
            raise ValueError(
                f"series: {left.ninputs} inputs cannot take {result.noutputs} outputs"
            )
        A1, B1, C1, D1 = matrices(result)  # acts first
        A2, B2, C2, D2 = matrices(left)
        n1, n2 = A1.shape[0], A2.shape[0]
        A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
        B = np.vstack([B1, B2 @ D1])
        C = np.hstack([D2 @ C1, C2])
        result = make_ss(
            A,
            B,
            C,
            D2 @ D1,
            dt,
            inputs=list(result.input_labels),
            outputs=list(left.output_labels),
        )
    return result


def parallel(*systems: control.StateSpace, signs: Sequence[float] | None = None):
    """Sum ``s1 G1 + s2 G2 + ...`` of systems with equal dimensions (names of G1)."""
    dt = require_discrete(*systems)
    signs = [1.0] * len(systems) if signs is None else list(signs)
    first = systems[0]
    for s in systems[1:]:
        if (s.noutputs, s.ninputs) != (first.noutputs, first.ninputs):
            raise ValueError(
                f"parallel: shapes differ, {(first.noutputs, first.ninputs)} vs "
                f"{(s.noutputs, s.ninputs)}"
            )
    mats = [matrices(s) for s in systems]
    A = linalg.block_diag(*[m[0] for m in mats])
    B = np.vstack([m[1] for m in mats])
    C = np.hstack([sg * m[2] for sg, m in zip(signs, mats, strict=True)])
    D = sum(sg * m[3] for sg, m in zip(signs, mats, strict=True))
    return make_ss(
        A, B, C, D, dt, inputs=list(first.input_labels), outputs=list(first.output_labels)
    )


def negate(sys: control.StateSpace) -> control.StateSpace:
    """``-G`` with the same names."""
    A, B, C, D = matrices(sys)
    return make_ss(
        A,
        B,
        -C,
        -D,
        sampling_time(sys),
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
    )


def vstack(*systems: control.StateSpace, outputs: Sequence[str] | None = None):
    """``[G1; G2; ...]``: same inputs (names of G1), outputs concatenated."""
    dt = require_discrete(*systems)
    m = systems[0].ninputs
    if any(s.ninputs != m for s in systems):
        raise ValueError(f"vstack: input counts differ: {[s.ninputs for s in systems]}")
    mats = [matrices(s) for s in systems]
    A = linalg.block_diag(*[x[0] for x in mats])
    B = np.vstack([x[1] for x in mats])
    C = linalg.block_diag(*[x[2] for x in mats])
    C = C.reshape(sum(s.noutputs for s in systems), A.shape[0])
    D = np.vstack([x[3] for x in mats])
    names = outputs if outputs is not None else _unique_names(systems, "output")
    return make_ss(A, B, C, D, dt, inputs=list(systems[0].input_labels), outputs=names)


def hstack(*systems: control.StateSpace, inputs: Sequence[str] | None = None):
    """``[G1, G2, ...]``: same outputs (names of G1), inputs concatenated."""
    dt = require_discrete(*systems)
    p = systems[0].noutputs
    if any(s.noutputs != p for s in systems):
        raise ValueError(f"hstack: output counts differ: {[s.noutputs for s in systems]}")
    mats = [matrices(s) for s in systems]
    A = linalg.block_diag(*[x[0] for x in mats])
    B = linalg.block_diag(*[x[1] for x in mats])
    B = B.reshape(A.shape[0], sum(s.ninputs for s in systems))
    C = np.hstack([x[2] for x in mats])
    D = np.hstack([x[3] for x in mats])
    names = inputs if inputs is not None else _unique_names(systems, "input")
    return make_ss(A, B, C, D, dt, inputs=names, outputs=list(systems[0].output_labels))


def block_diag(*systems: control.StateSpace) -> control.StateSpace:
    """``diag(G1, G2, ...)`` with the ports concatenated (names made unique)."""
    dt = require_discrete(*systems)
    mats = [matrices(s) for s in systems]
    A = linalg.block_diag(*[x[0] for x in mats])
    n = A.shape[0]
    p = sum(s.noutputs for s in systems)
    m = sum(s.ninputs for s in systems)
    B = linalg.block_diag(*[x[1] for x in mats]).reshape(n, m)
    C = linalg.block_diag(*[x[2] for x in mats]).reshape(p, n)
    D = linalg.block_diag(*[x[3] for x in mats]).reshape(p, m)
    return make_ss(
        A,
        B,
        C,
        D,
        dt,
        inputs=_unique_names(systems, "input"),
        outputs=_unique_names(systems, "output"),
    )


def _unique_names(systems: Sequence[control.StateSpace], kind: str) -> list[str]:
    names = []
    for s in systems:
        names.extend(s.input_labels if kind == "input" else s.output_labels)
    if len(set(names)) == len(names):
        return names
    # Repeated blocks (e.g. the zero padding of augmented Wiener problems) get numbered.
    return [f"{nm}#{i}" for i, nm in enumerate(names)]


def transpose(sys: control.StateSpace) -> control.StateSpace:
    """The transposed system ``G^T(z) = D^T + B^T (zI - A^T)^{-1} C^T``."""
    A, B, C, D = matrices(sys)
    return make_ss(
        A.T,
        C.T,
        B.T,
        D.T,
        sampling_time(sys),
        inputs=list(sys.output_labels),
        outputs=list(sys.input_labels),
    )


def is_stable(sys: control.StateSpace, margin: float = 0.0) -> bool:
    """True when every pole lies strictly inside the circle of radius ``1 - margin``."""
    sampling_time(sys)
    if sys.nstates == 0:
        return True
    return bool(np.max(np.abs(linalg.eigvals(sys.A))) < 1.0 - margin)


def require_stable(sys: control.StateSpace, name: str = "sys") -> None:
    """Raise ``ValueError`` naming ``name`` when ``sys`` has a pole on or outside |z| = 1."""
    if not is_stable(sys):
        rho = float(np.max(np.abs(linalg.eigvals(sys.A))))
        raise ValueError(
            f"{name}: expected a stable system, but its spectral radius is {rho:.6g} >= 1"
        )


def freqresp(sys: control.StateSpace, freqs_hz: np.ndarray) -> np.ndarray:
    """Frequency response ``G(e^{j 2 pi f dt})`` as an array of shape ``(nf, p, m)``.

    Balances ``A`` (exact power-of-two diagonal scaling), reduces it to Hessenberg form
    once and does one linear solve per frequency, so it is accurate for lightly damped
    and badly scaled systems and cheap for a few hundred states.
    """
    dt = sampling_time(sys)
    f = np.asarray(freqs_hz, dtype=float).ravel()
    A, B, C, D = matrices(sys)
    z = np.exp(2j * np.pi * f * dt)
    if A.shape[0] == 0:
        return np.broadcast_to(D, (f.size, *D.shape)).astype(complex)
    # An exact power-of-two balancing first: realisations of IMC controllers can have
    # ||A|| ~ 1e9 with O(1) poles, where an orthogonal reduction alone loses the response.
    _, (scale, _) = linalg.matrix_balance(A, permute=False, separate=True)
    A = A * (1 / scale)[:, None] * scale[None, :]
    B = B / scale[:, None]
    C = C * scale[None, :]
    H, Q = linalg.hessenberg(A, calc_q=True)
    Bq = Q.T @ B
    Cq = C @ Q
    n = A.shape[0]
    out = np.empty((f.size, D.shape[0], D.shape[1]), dtype=complex)
    eye = np.eye(n)
    for k, zk in enumerate(z):
        out[k] = Cq @ np.linalg.solve(zk * eye - H, Bq) + D
    return out


def peak_gain(sys: control.StateSpace, n_freqs: int = 512) -> float:
    """Largest singular value of the frequency response on a log grid up to Nyquist.

    A grid estimate of the H-infinity norm, used to scale regularisation weights so that
    they do not depend on the units of the model.
    """
    dt = sampling_time(sys)
    nyq = 0.5 / dt
    f = np.concatenate([[0.0], np.geomspace(nyq * 1e-5, nyq, n_freqs)])
    resp = freqresp(sys, f)
    return float(np.max(np.linalg.svd(resp, compute_uv=False)))


def stein(A: np.ndarray, B: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Solve the Stein (discrete Sylvester) equation ``X = A X B + Q``.

    Parameters
    ----------
    A : (n, n) array
    B : (m, m) array
    Q : (n, m) array

    Returns
    -------
    X : (n, m) array, real when the data are real.

    Raises
    ------
    ValueError
        If ``lambda_i(A) lambda_j(B) = 1`` for some pair (no unique solution).

    Notes
    -----
    Bartels-Stewart: with complex Schur forms ``A = U S U^H`` and ``B = V T V^H`` the
    equation becomes ``Y = S Y T + U^H Q V`` with ``T`` upper triangular, solved column by
    column with triangular solves ``(I - T_jj S) y_j = q_j + S sum_{k<j} y_k T_kj``.
    This is what ``dlyap(A, B, C)`` computes in Listings B.14/B.15 (MATLAB's
    ``A X B - X + C = 0``), without needing slycot.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n, m = A.shape[0], B.shape[0]
    if Q.shape != (n, m):
        raise ValueError(f"stein: Q has shape {Q.shape}, expected {(n, m)}")
    if n == 0 or m == 0:
        return np.zeros((n, m))
    S, U = linalg.schur(A, output="complex")
    T, V = linalg.schur(B, output="complex")
    F = U.conj().T @ Q @ V
    Y = np.zeros((n, m), dtype=complex)
    eye = np.eye(n)
    sdiag = np.diag(S)
    for j in range(m):
        rhs = F[:, j] + S @ (Y[:, :j] @ T[:j, j])
        lhs = eye - T[j, j] * S
        pivots = 1.0 - T[j, j] * sdiag
        if np.min(np.abs(pivots)) < 1e-13:
            raise ValueError(
                "stein: A and B have reciprocal eigenvalues; the equation X = A X B + Q "
                "has no unique solution"
            )
        Y[:, j] = linalg.solve_triangular(lhs, rhs, lower=False)
    X = U @ Y @ V.conj().T
    return X.real


def h2_norm_squared(sys: control.StateSpace) -> float:
    """Squared H2 norm ``trace sum_k h_k h_k^T``: the output variance for unit white input.

    Raises
    ------
    ValueError
        If the system is not stable.

    Notes
    -----
    ``||G||_2^2 = trace(C P C^T + D D^T)`` with ``P = A P A^T + B B^T`` the controllability
    Gramian (solved by :func:`stein`, backward stable for poles near ``|z| = 1``).
    """
    require_stable(sys, "h2_norm_squared: sys")
    A, B, C, D = matrices(sys)
    value = float(np.sum(D * D))
    if A.shape[0]:
        P = stein(A, A.T, B @ B.T)
        value += float(np.trace(C @ P @ C.T))
    return value


def modal_damping(sys: control.StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequencies [Hz] and damping ratios of the poles, sorted by frequency.

    Each discrete pole ``z`` is mapped to ``s = log(z) / dt``; the frequency is ``|s| / 2
    pi`` and the damping ratio ``-Re(s) / |s|``. Poles at the origin (pure delays) have no
    continuous-time equivalent and are left out. Complex pairs appear twice.
    """
    dt = sampling_time(sys)
    if sys.nstates == 0:
        return np.zeros(0), np.zeros(0)
    z = linalg.eigvals(sys.A)
    z = z[np.abs(z) > 1e-10]
    s = np.log(z.astype(complex)) / dt
    wn = np.abs(s)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(wn > 0, -s.real / wn, -1.0)
    order = np.argsort(wn)
    return wn[order] / (2 * np.pi), zeta[order]


def _loop_matrices(plant, controller, u, y):
    dt = require_discrete(plant, controller, names=["plant", "controller"])
    u = list(controller.output_labels) if u is None else list(u)
    y = list(controller.input_labels) if y is None else list(y)
    K = select(controller, inputs=y, outputs=u)
    in_labels = list(plant.input_labels)
    out_labels = list(plant.output_labels)
    for nm in u:
        if nm not in in_labels:
            raise KeyError(f"close_loop: u name {nm!r} is not a plant input; inputs: {in_labels}")
    for nm in y:
        if nm not in out_labels:
            raise KeyError(
                f"close_loop: y name {nm!r} is not a plant output; outputs: {out_labels}"
            )
    w = [nm for nm in in_labels if nm not in u]
    iw = [in_labels.index(nm) for nm in w]
    iu = [in_labels.index(nm) for nm in u]
    iy = [out_labels.index(nm) for nm in y]
    A, B, C, D = matrices(plant)
    Bw, Bu, Dw, Du = B[:, iw], B[:, iu], D[:, iw], D[:, iu]
    Ak, Bk, Ck, Dk = matrices(K)
    Cy, Dyw, Dyu = C[iy], Dw[iy], Du[iy]
    M = np.eye(len(y)) - Dyu @ Dk
    if np.linalg.cond(M) > 1e12:
        raise ValueError("close_loop: the loop is ill-posed (I - D_yu D_k is singular)")
    # y = M^{-1}(Cy x + Dyu Ck xk + Dyw w);  u = Ck xk + Dk y
    Yx = np.linalg.solve(M, Cy)
    Yk = np.linalg.solve(M, Dyu @ Ck)
    Yw = np.linalg.solve(M, Dyw)
    Ux, Uk, Uw = Dk @ Yx, Ck + Dk @ Yk, Dk @ Yw
    Acl = np.block([[A + Bu @ Ux, Bu @ Uk], [Bk @ Yx, Ak + Bk @ Yk]])
    Bcl = np.vstack([Bw + Bu @ Uw, Bk @ Yw])
    Ccl = np.vstack([np.hstack([C + Du @ Ux, Du @ Uk]), np.hstack([Ux, Uk])])
    Dcl = np.vstack([Dw + Du @ Uw, Uw])
    outputs = [*out_labels, *[f"{nm}:cmd" for nm in u]]
    return (Acl, Bcl, Ccl, Dcl), dt, w, outputs


def closed_loop_poles(
    plant: control.StateSpace,
    controller: control.StateSpace,
    *,
    u: Sequence[str] | None = None,
    y: Sequence[str] | None = None,
) -> np.ndarray:
    """Poles of the loop ``u = K y`` (as :func:`close_loop`, also when no input remains)."""
    (Acl, _, _, _), _, _, _ = _loop_matrices(plant, controller, u, y)
    return linalg.eigvals(Acl) if Acl.size else np.zeros(0, dtype=complex)


def close_loop(
    plant: control.StateSpace,
    controller: control.StateSpace,
    *,
    u: Sequence[str] | None = None,
    y: Sequence[str] | None = None,
) -> control.StateSpace:
    """Close ``u = K y`` (positive feedback: the controller output is the actuator command).

    Parameters
    ----------
    plant : control.StateSpace
        Generalised plant; its inputs named ``u`` are driven by the controller, the rest
        remain closed-loop inputs (at least one must remain; see
        :func:`closed_loop_poles` otherwise).
    controller : control.StateSpace
        ``K`` with inputs ``y`` (plant output names) and outputs ``u`` (plant input names).
    u, y : sequence of str, optional
        Defaults: the controller's output and input names.

    Returns
    -------
    control.StateSpace
        From the remaining plant inputs to all plant outputs followed by the actuator
        commands (named ``"<u>:cmd"``). States: plant states, then controller states.

    Raises
    ------
    KeyError
        Unknown port names.
    ValueError
        Sampling-time mismatch, no remaining input, or an ill-posed algebraic loop
        (``I - D_yu D_k`` singular).

    Notes
    -----
    No sign is implied: ``u = K y``. A controller designed for negative feedback
    ``u = -K y`` is passed as ``negate(K)``.
    """
    (Acl, Bcl, Ccl, Dcl), dt, w, outputs = _loop_matrices(plant, controller, u, y)
    if not w:
        raise ValueError(
            "close_loop: every plant input is driven by the controller, so the closed loop "
            "has no input (python-control cannot hold such a system); use closed_loop_poles"
        )
    return make_ss(Acl, Bcl, Ccl, Dcl, dt, inputs=w, outputs=outputs)


def diagonal_scaling(sys: control.StateSpace) -> control.StateSpace:
    """Equivalent realisation with states rescaled by powers of two (no rounding error).

    Parameters
    ----------
    sys : control.StateSpace
        Stable discrete-time system.

    Returns
    -------
    control.StateSpace
        Same transfer function and ports, ``x' = T^{-1} x`` with ``T`` diagonal.

    Notes
    -----
    Physical plant states (positions in m next to velocities and filter states) and
    products with inverses of outer factors span many decades. The scaling first makes
    the diagonals of the controllability and observability Gramians equal
    (``t_i = (Wo_ii / Wc_ii)^{1/4}``, a diagonal "balancing" that stays well defined for
    non-minimal realisations, where a full balancing would divide by near-zero Hankel
    singular values), then balances the rows and columns of ``A``
    (:func:`scipy.linalg.matrix_balance`). Both are rounded to powers of two. On the test
    plants this improves the all-pass accuracy of inner factors from 1e-6 to 1e-9.
    """
    require_stable(sys, "diagonal_scaling: sys")
    A, B, C, D = matrices(sys)
    n = A.shape[0]
    if n == 0:
        return sys
    # Only the Gramian diagonals matter here: the fast LAPACK solver is accurate enough.
    wc = np.abs(np.diag(linalg.solve_discrete_lyapunov(A, B @ B.T, method="bilinear")))
    wo = np.abs(np.diag(linalg.solve_discrete_lyapunov(A.T, C.T @ C, method="bilinear")))
    ok = (wc > 0) & (wo > 0)
    t = np.ones(n)
    t[ok] = (wc[ok] / wo[ok]) ** 0.25
    t = 2.0 ** np.round(np.log2(t))
    A1 = A * (1 / t)[:, None] * t[None, :]
    _, (s, _) = linalg.matrix_balance(A1, permute=False, separate=True)
    t = t * s
    return make_ss(
        A * (1 / t)[:, None] * t[None, :],
        B / t[:, None],
        C * t[None, :],
        D,
        sys.dt,
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
    )


def _controllable_part(A, B, C, rtol):
    from scipy.linalg import lapack

    n = A.shape[0]
    A, B, C = (np.asfortranarray(M.copy()) for M in (A, B, C))
    scale = max(np.linalg.norm(A, 2), np.linalg.norm(B, 2), 1e-300)
    k = 0
    Bk = B
    while k < n and Bk.size:
        # Householder QR with column pivoting reveals the rank of the coupling; its Q is
        # applied implicitly (dormqr), so one step costs O(n^2 q), not O(n^3).
        qr, _, tau, _, info = lapack.dgeqp3(np.asfortranarray(Bk))
        if info != 0:
            raise ValueError(f"minimal_realization: QR of the staircase failed (info={info})")
        d = np.abs(np.diag(qr))
        r = int(np.sum(d > rtol * scale))
        if r == 0:
            break
        rows = slice(k, n)
        qr = np.asfortranarray(qr[:, : tau.size])
        lw = 64 * n + 64
        A[rows, :], _, _ = lapack.dormqr("L", "T", qr, tau, A[rows, :], lw)
        A[:, rows], _, _ = lapack.dormqr("R", "N", qr, tau, A[:, rows], lw)
        B[rows], _, _ = lapack.dormqr("L", "T", qr, tau, B[rows], lw)
        C[:, rows], _, _ = lapack.dormqr("R", "N", qr, tau, C[:, rows], lw)
        Bk = A[k + r :, k : k + r]
        k += r
    return np.array(A[:k, :k]), np.array(B[:k]), np.array(C[:, :k])


def _power_of_two_ratio(A: np.ndarray, M: np.ndarray) -> float:
    """``2^k`` closest to ``||A|| / ||M||`` (1 when either is zero)."""
    a, m = np.linalg.norm(A, 2), np.linalg.norm(M, 2)
    if not (a > 0 and m > 0):
        return 1.0
    return float(2.0 ** np.round(np.log2(a / m)))


def minimal_realization(sys: control.StateSpace, rtol: float = 1e-10) -> control.StateSpace:
    """Remove uncontrollable and unobservable states by orthogonal staircase reductions.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete-time system.
    rtol : float
        Rank threshold of the staircase steps, relative to ``||A||`` once ``B`` (``C``
        for the observability step) is scaled to ``||A||`` by a power of two (so that a
        large input matrix does not hide the later couplings, which are blocks of
        ``A``). A stable system is first rescaled with
        :func:`diagonal_scaling`, so that the threshold does not depend on the units of
        the states (an unscaled position state in metres would otherwise look negligible).

    Returns
    -------
    control.StateSpace
        Same transfer function (up to the removed, ``rtol``-small couplings) and ports.

    Notes
    -----
    The controllability staircase (Van Dooren 1981; Varga's ``tb01pd``) rotates the
    state space with SVDs of the successive input couplings; the states never reached
    are dropped, then the same is done on the dual ``(A^T, C^T)``. Only orthogonal
    transformations are used, so nothing is inverted. Products and stacks of systems
    that share a model (``[P_1 - P; P_2 - P]``, IMC loops) lose their duplicate states
    exactly.
    """
    dt = sampling_time(sys, "minimal_realization: sys")
    if not (np.isfinite(rtol) and 0 <= rtol < 1):
        raise ValueError(f"minimal_realization: rtol must be in [0, 1), got {rtol!r}")
    A, B, C, D = matrices(sys)
    names = {"inputs": list(sys.input_labels), "outputs": list(sys.output_labels)}
    if A.shape[0] == 0:
        return sys
    if is_stable(sys):
        A, B, C, D = matrices(diagonal_scaling(sys))
    # The staircase's threshold is relative to max(||A||, ||B||): an input (or, on the
    # dual, output) matrix 1e8 times larger than A would make every later coupling, a
    # block of A, look negligible. Scaling B and C to ||A|| by powers of two (exact)
    # keeps one threshold meaningful for every step.
    beta = _power_of_two_ratio(A, B)
    A, B, C = _controllable_part(A, B * beta, C, rtol)
    B = B / beta
    if A.shape[0]:
        gamma = _power_of_two_ratio(A, C)
        At, Ct, Bt = _controllable_part(A.T, C.T * gamma, B.T, rtol)
        A, B, C = At.T, Bt.T, Ct.T / gamma
    if A.shape[0] == 0:
        # python-control needs a realisation; one decoupled state keeps it a system.
        A, B, C = np.zeros((1, 1)), np.zeros((1, D.shape[1])), np.zeros((D.shape[0], 1))
    return make_ss(A, B, C, D, dt, **names)


def balance_states(sys: control.StateSpace) -> control.StateSpace:
    """Equivalent realisation with ``A`` balanced by an exact power-of-two diagonal scaling.

    Unlike :func:`diagonal_scaling` it needs no Gramians, so it also applies to unstable
    systems (IMC controllers may be unstable).
    """
    dt = sampling_time(sys, "balance_states: sys")
    A, B, C, D = matrices(sys)
    if A.shape[0] == 0:
        return sys
    _, (s, _) = linalg.matrix_balance(A, permute=False, separate=True)
    return make_ss(
        A * (1 / s)[:, None] * s[None, :],
        B / s[:, None],
        C * s[None, :],
        D,
        dt,
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
    )
