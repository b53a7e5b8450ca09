"""Discrete-time state-space algebra on ``control.StateSpace`` with named ports.

The synthesis code of :mod:`cvip_sim.control` multiplies, stacks and inverts many small
systems. python-control's operators drop the port names and accept continuous systems
silently, so this module holds the few operations the synthesis needs, each of which
checks that every operand is discrete-time with the same sampling time and keeps the
names a user will look the ports up by: building and combining systems, stability,
frequency response, the Stein/Lyapunov solver :func:`stein` and the H2 norm.
Closing loops is in :mod:`cvip_sim.control.interconnect`, rescaled and minimal
realisations in :mod:`cvip_sim.control.realization`.

Products are written in the order of the mathematics: ``series(G1, G2)`` is ``G1 G2``,
i.e. ``G2`` acts first.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np
from scipy import linalg

__all__ = [
    "block_diag",
    "freqresp",
    "gain",
    "h2_norm_squared",
    "hstack",
    "is_stable",
    "make_ss",
    "matrices",
    "modal_damping",
    "negate",
    "parallel",
    "peak_gain",
    "relabel",
    "require_discrete",
    "require_stable",
    "sampling_time",
    "scaled",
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
    return scaled(sys, -1.0)


def scaled(sys: control.StateSpace, k: float, name: str | None = None) -> control.StateSpace:
    """``k G``: the outputs scaled by ``k`` (``k C``, ``k D``), ports kept, optionally renamed."""
    A, B, C, D = matrices(sys)
    return make_ss(
        A,
        B,
        k * C,
        k * D,
        sampling_time(sys),
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
        name=name,
    )


def relabel(
    sys: control.StateSpace,
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
) -> control.StateSpace:
    """The same realisation with new port names (None keeps that side's names)."""
    A, B, C, D = matrices(sys)
    return make_ss(
        A,
        B,
        C,
        D,
        sampling_time(sys),
        inputs=list(inputs) if inputs is not None else list(sys.input_labels),
        outputs=list(outputs) if outputs is not None else list(sys.output_labels),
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


def stein(A: np.ndarray, B: np.ndarray, Q: np.ndarray, *, balance: bool = True) -> np.ndarray:
    """Solve the Stein (discrete Sylvester) equation ``X = A X B + Q``.

    The one Lyapunov/Stein solver of the project: Gramians (``B = A^T``), H2 norms and
    the causal parts of two-sided systems (``B`` the transposed ``A`` of another
    system) all come from here.

    Parameters
    ----------
    A : (n, n) array
    B : (m, m) array
    Q : (n, m) array
    balance : bool
        Balance ``A`` and ``B`` first (below). A caller that knows the systems behind the
        equation balances them with their input and output matrices instead
        (:func:`cvip_sim.control.realization.system_balance`) and passes False.

    Returns
    -------
    X : (n, m) array, real when the data are real; symmetric when ``B = A^T`` and ``Q``
        is symmetric.

    Raises
    ------
    ValueError
        If ``lambda_i(A) lambda_j(B) = 1`` for some pair (no unique solution).

    Notes
    -----
    ``A`` (and ``B``) are first balanced by exact power-of-two diagonal similarities
    (:func:`scipy.linalg.matrix_balance`, ``A = T_a A_b T_a^{-1}``); the equation for
    ``Y = T_a^{-1} X T_b`` has the balanced matrices and ``T_a^{-1} Q T_b``, and
    ``X = T_a Y T_b^{-1}``. Plant realisations with positions in m next to filter states
    have ``||A|| ~ 1e10`` with O(1) poles; balanced, the solvers below are accurate to
    rounding, unbalanced they lose up to seven digits. Balancing ``A`` alone can also
    lose digits: a state whose column of ``A`` is at rounding level (one that only
    drives the outputs, after an orthogonal reduction) is scaled by up to ``2^22``. For
    ``P_o^+ P_i~`` of the default plant's voice-coil block, balanced by its system
    matrices (``B`` equal to ``A^T`` up to rounding, poles at ``|z| = 0.9992``), balancing
    ``A`` again made the relative residual 3e-9 instead of 1e-14 and the product 0.6 %
    off at the 228 Hz table resonance; :func:`cvip_sim.control.twosided.split_adright`
    therefore passes ``balance=False``.

    * ``B = A^T`` (a Lyapunov equation): :func:`scipy.linalg.solve_discrete_lyapunov`
      (Kronecker below 10 states, otherwise its bilinear map to a continuous Lyapunov
      equation and Bartels-Stewart).
    * General ``B``: the same bilinear (Cayley) map for two matrices,
      ``S = (A + I)^{-1} (A - I)``, ``T = (B - I)(B + I)^{-1}``, turns the equation into
      the Sylvester equation ``S X + X T = -2 (A + I)^{-1} Q (B + I)^{-1}``
      (:func:`scipy.linalg.solve_sylvester`).

    The bilinear map needs ``A + I`` and ``B + I`` well conditioned; when an eigenvalue
    lies near ``-1`` the equation is solved for ``(w A, B / w)`` (the same ``X``) with a
    unit ``w`` (``-1`` or ``i``) that moves the eigenvalues away from ``-1``. This is
    what ``dlyap(A, B, C)`` computes in Listings B.14/B.15 (MATLAB's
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
    lyapunov = A.shape == B.shape and np.array_equal(B, A.T)
    sa = np.ones(n)
    if balance:
        _, (sa, _) = linalg.matrix_balance(A, permute=False, separate=True)
    Ab = A / sa[:, None] * sa[None, :]
    if lyapunov:
        sb, Bb = 1.0 / sa, Ab.T
    else:
        sb = np.ones(m)
        if balance:
            _, (sb, _) = linalg.matrix_balance(B, permute=False, separate=True)
        Bb = B / sb[:, None] * sb[None, :]
    la = linalg.eigvals(Ab)
    lb = la if lyapunov else linalg.eigvals(Bb)
    if np.min(np.abs(1.0 - np.outer(la, lb))) < 1e-13:
        raise ValueError(
            "stein: A and B have reciprocal eigenvalues; the equation X = A X B + Q "
            "has no unique solution"
        )
    w = _rotation(la, lb)
    Qb = Q / sa[:, None] * sb[None, :]
    if lyapunov:
        # w A X (w A)^H = A X A^T for |w| = 1: still a Lyapunov equation.
        Y = linalg.solve_discrete_lyapunov(w * Ab, Qb)
        if np.array_equal(Q, Q.T):
            Y = 0.5 * (Y + Y.conj().T)
    else:
        Y = _cayley_stein(w * Ab, Bb / w, Qb)
    return np.real(Y) * sa[:, None] / sb[None, :]


def _rotation(la: np.ndarray, lb: np.ndarray) -> complex:
    """Unit ``w`` keeping ``w la`` and ``lb / w`` away from ``-1`` (1 unless needed)."""

    def margin(w):
        return min(np.min(np.abs(1.0 + w * la)), np.min(np.abs(1.0 + lb / w)))

    if margin(1.0) >= 0.1:
        return 1.0
    return max((1.0, -1.0, 1j), key=margin)


def _cayley_stein(A: np.ndarray, B: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``X = A X B + Q`` as ``S X + X T = -2 (A + I)^{-1} Q (B + I)^{-1}`` (see stein)."""
    ia = np.eye(A.shape[0])
    ib = np.eye(B.shape[0])
    S = linalg.solve(A + ia, A - ia)
    T = linalg.solve((B + ib).T, (B - ib).T).T
    R = -2.0 * linalg.solve(A + ia, linalg.solve((B + ib).T, Q.T).T)
    return linalg.solve_sylvester(S, T, R)


def h2_norm_squared(sys: control.StateSpace) -> float:
    """Squared H2 norm ``trace sum_k h_k h_k^T``: the output variance for unit white input.

    Raises
    ------
    ValueError
        If the system is not stable.

    Notes
    -----
    ``||G||_2^2 = trace(C P C^T + D D^T)`` with ``P = A P A^T + B B^T`` the controllability
    Gramian (solved by :func:`stein`).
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
