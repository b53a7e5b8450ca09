"""Two-sided (causal plus anti-causal) systems, adjoints and the causal part ``[G]_+``.

Wiener filters need products such as ``G1~ G2`` with the adjoint ``G~(z) = G^T(1/z)``,
whose impulse response runs backwards in time. The thesis never writes such a product
down as a system: Listings B.14 (``sscausal_adleft``) and B.15 (``sscausal_adright``)
return its causal part straight from one Stein equation (Fraanje 2004). We keep that
as the core and also keep the part B.14/B.15 throw away, in the representation

.. math::

    G(z) = G_+(z) + N^\\sim(z), \\qquad
    N^\\sim(z) = N^T(1/z) = \\sum_{k \\ge 1} N_k^T z^{k},

with ``G_+`` causal and stable (feedthrough included) and ``N`` a *strictly proper*,
stable, causal system. ``N~`` is then strictly anti-causal, the split is unique, the two
parts are orthogonal in L2 and ``[G]_+ = G_+``. Unlike a realisation with poles outside
the unit circle, this form needs no inverse of ``A``: a pure delay ``z^-d`` has adjoint
``z^d``, which is the adjoint of a shift register.

A realisation whose poles outside the unit disk stand for anti-causal dynamics (the
bilateral reading of a transfer function whose region of convergence contains the unit
circle) is converted with :func:`split_stable`.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg

from cvip_sim.control.realization import system_balance
from cvip_sim.control.statespace import (
    gain,
    h2_norm_squared,
    make_ss,
    matrices,
    negate,
    parallel,
    require_discrete,
    require_stable,
    sampling_time,
    stein,
    transpose,
)

__all__ = [
    "TwoSided",
    "adjoint",
    "causal_adleft",
    "causal_adright",
    "causal_part",
    "split_adleft",
    "split_adright",
    "split_stable",
]


def _strictly_proper(sys: control.StateSpace) -> control.StateSpace:
    A, B, C, D = matrices(sys)
    return make_ss(
        A,
        B,
        C,
        np.zeros_like(D),
        sys.dt,
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
    )


@dataclass(frozen=True)
class TwoSided:
    """A stable two-sided system ``G = causal + anticausal~``.

    Attributes
    ----------
    causal : control.StateSpace
        ``G_+``: stable, causal, discrete-time; carries the port names of ``G``.
    anticausal : control.StateSpace
        ``N``: stable, strictly proper, with inputs = outputs of ``G`` and outputs =
        inputs of ``G``; the anti-causal part of ``G`` is its adjoint ``N~``.
    """

    causal: control.StateSpace
    anticausal: control.StateSpace

    def __post_init__(self) -> None:
        require_discrete(self.causal, self.anticausal, names=["causal", "anticausal"])
        require_stable(self.causal, "TwoSided.causal")
        require_stable(self.anticausal, "TwoSided.anticausal")
        if (self.anticausal.ninputs, self.anticausal.noutputs) != (
            self.causal.noutputs,
            self.causal.ninputs,
        ):
            raise ValueError(
                "TwoSided: anticausal must map the outputs of causal back to its inputs, "
                f"got {self.anticausal.noutputs}x{self.anticausal.ninputs} for a "
                f"{self.causal.noutputs}x{self.causal.ninputs} causal part"
            )
        if np.any(self.anticausal.D != 0):
            raise ValueError("TwoSided: anticausal must be strictly proper (D = 0)")

    @property
    def dt(self) -> float:
        return float(self.causal.dt)

    @property
    def shape(self) -> tuple[int, int]:
        """(outputs, inputs)."""
        return (self.causal.noutputs, self.causal.ninputs)

    @property
    def input_labels(self) -> list[str]:
        return list(self.causal.input_labels)

    @property
    def output_labels(self) -> list[str]:
        return list(self.causal.output_labels)

    @classmethod
    def from_causal(cls, sys: control.StateSpace) -> TwoSided:
        """A stable causal system seen as a two-sided one (zero anti-causal part)."""
        dt = sampling_time(sys)
        zero = gain(
            np.zeros((sys.ninputs, sys.noutputs)),
            dt,
            inputs=list(sys.output_labels),
            outputs=list(sys.input_labels),
        )
        return cls(sys, zero)

    def freqresp(self, freqs_hz: np.ndarray) -> np.ndarray:
        """``G(e^{j w})`` of shape ``(nf, p, m)``; ``N~(e^{jw}) = N(e^{jw})^H``.

        Each part is evaluated in the realisation that balances its system matrix
        (:func:`_response`): the parts of a non-causal Wiener filter can be 100 times
        larger than their sum in the band, so they need more digits than
        :func:`cvip_sim.control.statespace.freqresp` keeps there.
        """
        anti = _response(self.anticausal, freqs_hz)
        return _response(self.causal, freqs_hz) + np.conj(np.swapaxes(anti, 1, 2))

    def h2_norm_squared(self) -> float:
        """``||G||_2^2 = ||G_+||_2^2 + ||N||_2^2`` (the two parts are orthogonal in L2)."""
        return h2_norm_squared(self.causal) + h2_norm_squared(self.anticausal)

    def causal_part(self) -> control.StateSpace:
        """``[G]_+``: the causal part, feedthrough (lag 0) included."""
        return self.causal

    def anticausal_part(self) -> TwoSided:
        """``G - [G]_+`` as a two-sided system."""
        dt = self.dt
        zero = gain(np.zeros(self.shape), dt, inputs=self.input_labels, outputs=self.output_labels)
        return TwoSided(zero, self.anticausal)

    def adjoint(self) -> TwoSided:
        """``G~``: ``(G_+ + N~)~ = (N + D_+^T) + (G_+ - D_+)~``."""
        A, B, C, D = matrices(self.causal)
        causal = parallel(self.anticausal, gain(D.T, self.dt))
        causal = _rename(causal, self.output_labels, self.input_labels)
        anti = make_ss(
            A,
            B,
            C,
            np.zeros_like(D),
            self.dt,
            inputs=self.input_labels,
            outputs=self.output_labels,
        )
        return TwoSided(causal, anti)

    def __neg__(self) -> TwoSided:
        return TwoSided(negate(self.causal), negate(self.anticausal))

    def __add__(self, other: TwoSided | control.StateSpace) -> TwoSided:
        other = _as_two_sided(other)
        if other.shape != self.shape:
            raise ValueError(f"TwoSided +: shapes differ, {self.shape} vs {other.shape}")
        return TwoSided(
            parallel(self.causal, other.causal), parallel(self.anticausal, other.anticausal)
        )

    def __sub__(self, other: TwoSided | control.StateSpace) -> TwoSided:
        return self + (-_as_two_sided(other))

    def __matmul__(self, other: TwoSided | control.StateSpace) -> TwoSided:
        """Product ``self @ other`` (``other`` acts first)."""
        return _multiply(self, _as_two_sided(other))

    def __rmatmul__(self, other: control.StateSpace) -> TwoSided:
        return _multiply(_as_two_sided(other), self)

    def apply(self, u: np.ndarray) -> np.ndarray:
        """Filter an offline record: the causal part forwards, the anti-causal backwards.

        Parameters
        ----------
        u : (n_samples, n_inputs) array

        Returns
        -------
        y : (n_samples, n_outputs) array

        Notes
        -----
        ``y_-[n] = sum_{k>=1} N_k^T u[n+k]`` is the causal response of ``N^T`` to the
        time-reversed input, reversed again. Both filters start at rest, so the first and
        last few time constants carry the usual edge transient.
        """
        u = np.asarray(u, dtype=float)
        if u.ndim != 2 or u.shape[1] != self.shape[1]:
            raise ValueError(
                f"apply: u must have shape (n_samples, {self.shape[1]}), got {u.shape}"
            )
        if not np.all(np.isfinite(u)):
            raise ValueError("apply: u has non-finite samples")
        forward = _simulate(self.causal, u)
        backward = _simulate(transpose(self.anticausal), u[::-1])[::-1]
        return forward + backward


def _response(sys: control.StateSpace, freqs_hz: np.ndarray) -> np.ndarray:
    """``G(e^{j 2 pi f dt})``, shape ``(nf, p, m)``, after balancing ``[[A, B], [C, 0]]``.

    :func:`cvip_sim.control.statespace.freqresp` balances ``A`` alone, which scales a
    state that only drives the outputs (its column of ``A`` at rounding level) by up to
    ``2^22``; on the non-causal ``C_vc`` of the default plant that cost 0.5 % of the
    response at 228-400 Hz (1e-9 with :func:`~cvip_sim.control.realization.system_balance`,
    against an evaluation in extended precision). The rest is the same: a Hessenberg
    reduction and one solve per frequency.
    """
    dt = sampling_time(sys)
    f = np.asarray(freqs_hz, dtype=float).ravel()
    A, B, C, D = matrices(sys)
    if A.shape[0] == 0:
        return np.broadcast_to(D, (f.size, *D.shape)).astype(complex)
    t = system_balance(A, B, C)
    H, Z = linalg.hessenberg(A / t[:, None] * t[None, :], calc_q=True)
    Bz, Cz = Z.T @ (B / t[:, None]), (C * t[None, :]) @ Z
    eye = np.eye(A.shape[0])
    out = np.empty((f.size, *D.shape), dtype=complex)
    for k, zk in enumerate(np.exp(2j * np.pi * f * dt)):
        out[k] = Cz @ np.linalg.solve(zk * eye - H, Bz) + D
    return out


def _simulate(sys: control.StateSpace, u: np.ndarray) -> np.ndarray:
    A, B, C, D = matrices(sys)
    y = u @ D.T
    if A.shape[0] == 0:
        return y
    # x_k = sum_j A^(k-1-j) B u_j, via the state recursion on the whole batch of inputs.
    Bu = u @ B.T
    x = np.zeros(A.shape[0])
    states = np.empty((u.shape[0], A.shape[0]))
    for k in range(u.shape[0]):
        states[k] = x
        x = A @ x + Bu[k]
    return y + states @ C.T


def _rename(sys: control.StateSpace, inputs: list[str], outputs: list[str]):
    A, B, C, D = matrices(sys)
    return make_ss(A, B, C, D, sys.dt, inputs=inputs, outputs=outputs)


def _as_two_sided(x: TwoSided | control.StateSpace) -> TwoSided:
    if isinstance(x, TwoSided):
        return x
    if isinstance(x, control.StateSpace):
        return TwoSided.from_causal(x)
    raise TypeError(f"expected TwoSided or control.StateSpace, got {type(x).__name__}")


def _multiply(left: TwoSided, right: TwoSided) -> TwoSided:
    """``(P1 + N1~)(P2 + N2~) = P1 P2 + [P1 N2~] + [N1~ P2] + (N2 N1)~``.

    The four terms share the states of the factors exactly: ``[P1 N2~]_+`` has the
    ``A`` and ``C`` of ``P1`` (Listing B.15), ``[N1~ P2]_+`` the ``A`` and ``B`` of
    ``P2`` (B.14), and likewise for the anti-causal terms. They are merged into the
    realisation of the series connection, so a product has ``n(P1) + n(P2)`` causal and
    ``n(N1) + n(N2)`` anti-causal states, by construction and without rank decisions.
    (Summing the terms and removing the duplicates with
    :func:`~cvip_sim.control.realization.minimal_realization` left most of them in: the
    non-causal ``C_vc`` of the default plant had 362 + 1328 states instead of 96 + 85
    and took a minute.)
    """
    require_discrete(left.causal, right.causal, names=["left", "right"])
    if left.shape[1] != right.shape[0]:
        raise ValueError(
            f"TwoSided @: {left.shape[1]} inputs cannot take {right.shape[0]} outputs"
        )
    p1, n1 = left.causal, left.anticausal
    p2, n2 = right.causal, right.anticausal
    a = split_adright(p1, n2)
    b = split_adleft(n1, p2)
    causal = _merged_series(p2, p1, a.causal.B, b.causal.C, a.causal.D + b.causal.D)
    anti = _merged_series(n1, n2, a.anticausal.B, b.anticausal.C, 0.0)
    return TwoSided(
        _rename(causal, right.input_labels, left.output_labels),
        _rename(anti, left.output_labels, right.input_labels),
    )


def _merged_series(
    first: control.StateSpace,
    second: control.StateSpace,
    b_second: np.ndarray,
    c_first: np.ndarray,
    d: np.ndarray | float,
) -> control.StateSpace:
    """``second first + (A_2, b_second, C_2, 0) + (A_1, B_1, c_first, 0) + d`` in one
    realisation: the states of ``first`` (acting first), then those of ``second``."""
    A1, B1, C1, D1 = matrices(first)
    A2, B2, C2, D2 = matrices(second)
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1 + np.asarray(b_second, dtype=float)])
    C = np.hstack([D2 @ C1 + np.asarray(c_first, dtype=float), C2])
    return make_ss(A, B, C, D2 @ D1 + d, first.dt)


def split_adright(g1: control.StateSpace, g2: control.StateSpace) -> TwoSided:
    """``G1 G2~`` as a two-sided system (both factors stable and causal).

    Notes
    -----
    With ``X = A1 X A2^T + B1 B2^T`` (Stein),

    .. math::

        (zI-A_1)^{-1} B_1 B_2^T (z^{-1}I-A_2^T)^{-1}
          = (zI-A_1)^{-1} A_1 X + X + X A_2^T (z^{-1}I-A_2^T)^{-1},

    so the causal part is ``(A1, B1 D2^T + A1 X C2^T, C1, D1 D2^T + C1 X C2^T)``
    (Listing B.15) and the strictly anti-causal part is ``N~`` with
    ``N = (A2, B2 D1^T + A2 X^T C1^T, C2, 0)``.

    The Stein equation is solved with both factors balanced by their system matrices
    (:func:`~cvip_sim.control.realization.system_balance`, exact powers of two), not by
    ``A`` alone; the parts keep the realisations of the factors.
    """
    dt = require_discrete(g1, g2, names=["G1", "G2"])
    require_stable(g1, "G1")
    require_stable(g2, "G2")
    if g1.ninputs != g2.ninputs:
        raise ValueError(f"G1 G2~: G1 has {g1.ninputs} inputs but G2~ has {g2.ninputs} outputs")
    A1, B1, C1, D1 = matrices(g1)
    A2, B2, C2, D2 = matrices(g2)
    X = _balanced_stein(A1, B1, C1, A2, B2, C2)
    causal = make_ss(
        A1,
        B1 @ D2.T + A1 @ X @ C2.T,
        C1,
        D1 @ D2.T + C1 @ X @ C2.T,
        dt,
        inputs=list(g2.output_labels),
        outputs=list(g1.output_labels),
    )
    anti = make_ss(
        A2,
        B2 @ D1.T + A2 @ X.T @ C1.T,
        C2,
        np.zeros((C2.shape[0], D1.shape[0])),
        dt,
        inputs=list(g1.output_labels),
        outputs=list(g2.output_labels),
    )
    return TwoSided(causal, anti)


def _balanced_stein(A1, B1, C1, A2, B2, C2) -> np.ndarray:
    """``X = A1 X A2^T + B1 B2^T`` for ``x_i = T_i x_i'`` with ``T_i`` balancing system ``i``.

    ``X = T1 X' T2`` with ``X' = A1' X' A2'^T + B1' B2'^T``; the scalings are powers of
    two, so only the solve sees the balanced matrices.
    """
    if A1.shape[0] == 0 or A2.shape[0] == 0:
        return np.zeros((A1.shape[0], A2.shape[0]))
    t1, t2 = system_balance(A1, B1, C1), system_balance(A2, B2, C2)
    A1s, A2s = A1 / t1[:, None] * t1[None, :], A2 / t2[:, None] * t2[None, :]
    Xs = stein(A1s, A2s.T, (B1 / t1[:, None]) @ (B2 / t2[:, None]).T, balance=False)
    return Xs * t1[:, None] * t2[None, :]


def split_adleft(g2: control.StateSpace, g1: control.StateSpace) -> TwoSided:
    """``G2~ G1`` as a two-sided system: the transpose of ``G1^T (G2^T)~``."""
    t = split_adright(transpose(g1), transpose(g2))
    return TwoSided(transpose(t.causal), transpose(t.anticausal))


def causal_adright(g1: control.StateSpace, g2: control.StateSpace) -> control.StateSpace:
    """``[G1 G2~]_+``, Listing B.15 ``sscausal_adright``; states and outputs of ``G1``.

    Raises
    ------
    ValueError
        Continuous-time or unstable factors, dimension or sampling-time mismatch.
    """
    return split_adright(g1, g2).causal


def causal_adleft(g2: control.StateSpace, g1: control.StateSpace) -> control.StateSpace:
    """``[G2~ G1]_+``, Listing B.14 ``sscausal_adleft``; states and inputs of ``G1``.

    Notes
    -----
    ``X21 = A2^T X21 A1 + C2^T C1``; the result is
    ``(A1, B1, D2^T C1 + B2^T X21 A1, D2^T D1 + B2^T X21 B1)``.
    """
    return split_adleft(g2, g1).causal


def adjoint(sys: control.StateSpace | TwoSided) -> TwoSided:
    """The adjoint ``G~(z) = G^T(1/z)`` (``G(e^{jw})^H`` on the unit circle).

    For a causal stable ``G = (A, B, C, D)`` this is ``D^T + (A, B, C, 0)~``: no inverse of
    ``A`` is needed. Port names swap (the adjoint maps the outputs back to the inputs).

    Raises
    ------
    ValueError
        If ``sys`` is continuous-time or unstable.
    """
    if isinstance(sys, TwoSided):
        return sys.adjoint()
    require_stable(sys, "adjoint: sys")
    return TwoSided.from_causal(sys).adjoint()


def split_stable(sys: control.StateSpace, tol: float = 1e-9) -> TwoSided:
    """Stable/anti-stable split of a realisation read bilaterally.

    Poles inside the unit disk are causal dynamics, poles outside anti-causal ones (the
    region of convergence contains the unit circle).

    Parameters
    ----------
    sys : control.StateSpace
        Discrete-time system without poles on the unit circle.
    tol : float
        Poles with ``| |z| - 1 | < tol`` are rejected.

    Returns
    -------
    TwoSided

    Raises
    ------
    ValueError
        Continuous-time system or poles on the unit circle.

    Notes
    -----
    Ordered real Schur form ``A = Z [[T11, T12], [0, T22]] Z^T`` (stable block first),
    decoupled by ``T11 Y - Y T22 = -T12``. The anti-stable part ``C2 (zI - T22)^{-1} B2 =
    -sum_{k>=0} C2 T22^{-(k+1)} B2 z^k`` contributes ``-C2 T22^{-1} B2`` at lag 0 (moved to
    the causal part) and ``N~`` with ``N = (T22^{-T}, T22^{-T} C2^T, -B2^T T22^{-T}, 0)``.
    """
    dt = sampling_time(sys, "split_stable: sys")
    A, B, C, D = matrices(sys)
    names = {"inputs": list(sys.input_labels), "outputs": list(sys.output_labels)}
    rev = {"inputs": names["outputs"], "outputs": names["inputs"]}
    if A.shape[0] == 0:
        return TwoSided.from_causal(sys)
    mags = np.abs(linalg.eigvals(A))
    if np.any(np.abs(mags - 1.0) < tol):
        raise ValueError(
            "split_stable: sys has poles on the unit circle (|z| = "
            f"{mags[np.argmin(np.abs(mags - 1))]:.12g}); no causal/anti-causal split exists"
        )
    T, Z, k = linalg.schur(A, output="real", sort="iuc")
    n = A.shape[0]
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    Y = linalg.solve_sylvester(T11, -T22, -T12) if 0 < k < n else np.zeros((k, n - k))
    S = np.block([[np.eye(k), Y], [np.zeros((n - k, k)), np.eye(n - k)]])
    Sinv = np.block([[np.eye(k), -Y], [np.zeros((n - k, k)), np.eye(n - k)]])
    Bt = Sinv @ Z.T @ B
    Ct = C @ Z @ S
    B1, B2 = Bt[:k], Bt[k:]
    C1, C2 = Ct[:, :k], Ct[:, k:]
    if n - k:
        T22inv_B2 = linalg.solve(T22, B2)
        lag0 = -C2 @ T22inv_B2
        AN = linalg.solve(T22.T, np.eye(n - k))
        N = make_ss(AN, AN @ C2.T, -B2.T @ AN, np.zeros((B.shape[1], C.shape[0])), dt, **rev)
    else:
        lag0 = np.zeros_like(D)
        N = gain(np.zeros((B.shape[1], C.shape[0])), dt, **rev)
    causal = make_ss(T11, B1, C1, D + lag0, dt, **names)
    return TwoSided(causal, N)


def causal_part(sys: control.StateSpace | TwoSided) -> control.StateSpace:
    """``[G]_+``: the causal part (lag 0 included) of a two-sided system.

    A ``control.StateSpace`` is read bilaterally (see :func:`split_stable`): poles outside
    the unit disk are anti-causal dynamics.
    """
    if isinstance(sys, TwoSided):
        return sys.causal
    return split_stable(sys).causal
