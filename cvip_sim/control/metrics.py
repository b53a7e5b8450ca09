"""Figures of merit for vibration isolation: pure functions of arrays and state-space models.

Time-domain records (``x`` of shape ``(N, channels)``, time along axis 0, at a sample rate
in Hz) give RMS values, Welch PSDs, reductions in dB against a reference, the weighted
objective of thesis 3-2 (``e = J a_pl``) and the H1 transmissibility estimate. Discrete
``control.StateSpace`` models give the feedback interconnection with a controller, its
poles, a stability verdict and the frequency/damping of the modes that dominate a chosen
transfer path. Nothing here knows about MuJoCo or the plant; :mod:`cvip_sim.control.closed_loop`
puts these together for a run.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy import linalg, signal

__all__ = [
    "ActuatorUsage",
    "ModeEstimate",
    "Stability",
    "Transmissibility",
    "actuator_usage",
    "band_peak_db",
    "dominant_modes",
    "feedback_interconnection",
    "frequency_response",
    "pole_frequency_damping",
    "psd",
    "reduction_db",
    "rms",
    "stability",
    "transmissibility_exact",
    "transmissibility_h1",
    "weighted_signal",
]


def _record(name: str, x: object, *, min_rows: int = 2) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (N, channels), got {arr.shape}")
    if arr.shape[0] < min_rows:
        raise ValueError(f"{name} has {arr.shape[0]} samples; at least {min_rows} are needed")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _rate(sample_rate: float) -> float:
    if not (np.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate must be > 0 Hz, got {sample_rate!r}")
    return float(sample_rate)


def rms(x: np.ndarray, *, detrend: bool = True) -> np.ndarray:
    """Root mean square per column.

    Parameters
    ----------
    x : array_like, shape (N,) or (N, channels)
    detrend : bool
        Remove each column's mean first (gravity in proper acceleration, sensor offsets),
        i.e. return the standard deviation.

    Returns
    -------
    ndarray, shape (channels,)
    """
    arr = _record("x", x)
    if detrend:
        arr = arr - arr.mean(axis=0)
    return np.sqrt(np.mean(arr**2, axis=0))


def psd(
    x: np.ndarray, sample_rate: float, *, nperseg: int = 1024
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD per column (Hann window, 50 % overlap, mean removed).

    Returns ``(f, P)`` with ``P`` of shape ``(len(f), channels)`` in unit^2/Hz; ``nperseg``
    is shortened to ``N`` for short records.
    """
    arr = _record("x", x, min_rows=8)
    fs = _rate(sample_rate)
    nper = int(min(nperseg, arr.shape[0]))
    f, p = signal.welch(arr, fs=fs, nperseg=nper, axis=0, detrend="constant")
    return f, p


def reduction_db(reference: np.ndarray, controlled: np.ndarray) -> np.ndarray:
    """``20 log10(reference / controlled)`` elementwise: positive = an improvement.

    For RMS values (or amplitudes). Raises ``ValueError`` on shape mismatch or values that
    are not positive and finite.
    """
    ref = np.asarray(reference, dtype=float)
    ctl = np.asarray(controlled, dtype=float)
    if ref.shape != ctl.shape:
        raise ValueError(f"reference {ref.shape} and controlled {ctl.shape} differ in shape")
    for name, arr in (("reference", ref), ("controlled", ctl)):
        if not np.all(np.isfinite(arr) & (arr > 0)):
            raise ValueError(f"{name} must be positive and finite, got {arr}")
    return 20.0 * np.log10(ref / ctl)


def weighted_signal(
    weighting: control.StateSpace, z: np.ndarray, sample_rate: float
) -> np.ndarray:
    """``e = J z``: a record filtered by a discrete weighting filter, from zero state.

    Parameters
    ----------
    weighting : control.StateSpace
        ``J``, discrete with ``dt = 1 / sample_rate`` and ``z.shape[1]`` inputs.
    z : array_like, shape (N, inputs)
        The weighted quantity (e.g. POI accelerations with the mean removed: a constant
        such as gravity would ring through ``J``'s transient).
    sample_rate : float

    Returns
    -------
    ndarray, shape (N, outputs)
    """
    if not isinstance(weighting, control.StateSpace):
        raise TypeError(f"weighting must be a control.StateSpace, got {type(weighting).__name__}")
    fs = _rate(sample_rate)
    if not weighting.isdtime(strict=True) or abs(float(weighting.dt) * fs - 1) > 1e-9:
        raise ValueError(
            f"weighting must be discrete with dt = {1 / fs:g} s, got {weighting.dt!r}"
        )
    arr = _record("z", z)
    if arr.shape[1] != weighting.ninputs:
        raise ValueError(f"z has {arr.shape[1]} columns, weighting has {weighting.ninputs} inputs")
    a, b, c, d = (
        np.asarray(m, dtype=float) for m in (weighting.A, weighting.B, weighting.C, weighting.D)
    )
    if a.size == 0:
        return arr @ d.T
    _, y, _ = signal.dlsim((a, b, c, d, 1.0 / fs), arr)
    return np.asarray(y).reshape(arr.shape[0], -1)


@dataclass(frozen=True)
class Transmissibility:
    """An H1 frequency-response estimate ``H(f)`` from ``x`` to ``y``.

    Attributes
    ----------
    freqs : ndarray, shape (F,)
        Hz.
    h : ndarray, shape (F, ny, nx)
        ``y = H x`` in the least-squares sense at each frequency.
    input_singular_values : ndarray, shape (F, nx)
        Singular values of the input cross-spectral matrix ``S_xx`` of the inputs scaled
        to unit RMS (descending, (unit RMS)^2/Hz): how many
        independent directions the excitation had. Directions below ``rcond`` times the
        largest are not identified (the estimate is the minimum-norm one there).
    rank : ndarray of int, shape (F,)
        Identified rank per frequency.
    coherence : ndarray, shape (F, ny)
        Multiple coherence of each output with all inputs, in [0, 1].
    """

    freqs: np.ndarray
    h: np.ndarray
    input_singular_values: np.ndarray
    rank: np.ndarray
    coherence: np.ndarray

    def magnitude_db(self, output: int, inp: int) -> np.ndarray:
        """``20 log10 |H[:, output, inp]|``."""
        return 20.0 * np.log10(np.maximum(np.abs(self.h[:, output, inp]), 1e-300))


def _cross_spectra(x: np.ndarray, y: np.ndarray, fs: float, nperseg: int):
    # scipy's csd(a, b) = E[conj(A) B]; S_yx[i, j] = E[Y_i conj(X_j)] = csd(x_j, y_i).
    f, s_yx = signal.csd(x.T[None, :, :], y.T[:, None, :], fs=fs, nperseg=nperseg, axis=-1)
    _, s_xx = signal.csd(x.T[None, :, :], x.T[:, None, :], fs=fs, nperseg=nperseg, axis=-1)
    _, s_yy = signal.welch(y.T, fs=fs, nperseg=nperseg, axis=-1)
    return f, np.moveaxis(s_yx, -1, 0), np.moveaxis(s_xx, -1, 0), s_yy.T


def _min_norm_solve(
    a: np.ndarray, b: np.ndarray, rcond: float, max_rank: int | None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Minimum-norm least-squares ``a x = b`` on at most ``max_rank`` singular directions.

    Returns ``(x, singular values of a, rank used)``; directions below ``rcond * s_max``
    are dropped as well. Through the SVD (no explicit inverse).
    """
    u, sv, vh = np.linalg.svd(a, full_matrices=False)
    keep = int(np.sum(sv > rcond * sv[0])) if sv.size and sv[0] > 0 else 0
    if max_rank is not None:
        keep = min(keep, int(max_rank))
    x = vh[:keep].conj().T @ ((u[:, :keep].conj().T @ b) / sv[:keep, None])
    return x, sv, keep


def transmissibility_h1(
    x: np.ndarray,
    y: np.ndarray,
    sample_rate: float,
    *,
    nperseg: int = 1024,
    rcond: float = 1e-6,
    max_rank: int | None = None,
) -> Transmissibility:
    """H1 estimate ``H = S_yx S_xx^{-1}`` of the transmissibility from ``x`` to ``y``.

    Parameters
    ----------
    x : array_like, shape (N, nx)
        Input motion (e.g. the 6-DOF pedestal-bottom acceleration).
    y : array_like, shape (N, ny)
        Output motion (e.g. the 6-DOF POI acceleration).
    sample_rate : float
    nperseg : int
        Welch segment length (Hann, 50 % overlap).
    rcond : float
        Relative cut-off of ``S_xx``'s singular values (see Notes).
    max_rank : int, optional
        At most this many directions of ``S_xx`` are used: the number of independent
        sources that drive ``x`` (three voice coils), when it is known. Without it a
        rank-deficient excitation is cut by ``rcond`` alone, and the spectral leakage of
        a finite record leaves the unexcited directions well above any useful ``rcond``
        (1e-4 .. 1e-3 of the largest for a lightly damped plant): their inverse then
        dominates ``H``.

    Returns
    -------
    Transmissibility

    Raises
    ------
    ValueError
        Shapes, NaN, records shorter than two segments, ``rcond`` not in (0, 1),
        ``max_rank`` not in ``1..nx``.

    Notes
    -----
    With cross-spectral matrices ``S_yx = E[Y X^H]`` and ``S_xx = E[X X^H]`` from
    ``scipy.signal.csd`` (Welch averaging), the H1 estimator solves ``H S_xx = S_yx``,
    i.e. ``S_xx^T H^T = S_yx^T`` by least squares (``numpy.linalg.lstsq``, SVD-based,
    no explicit inverse). It is unbiased for noise on ``y`` only. If the excitation spans
    fewer independent directions than ``nx`` (three voice coils moving a 6-DOF pedestal:
    ``S_xx`` has rank 3) the system is underdetermined; singular values below
    ``rcond * s_max`` are dropped and ``H`` is the minimum-norm solution, exact on the
    excited subspace. That minimum norm is taken with every input channel scaled to unit
    RMS (and ``H`` scaled back), so it does not depend on the inputs' units. The multiple
    coherence is
    ``gamma_i^2 = (S_yx S_xx^+ S_xy)_ii / S_yy,ii``.

    References
    ----------
    J. S. Bendat and A. G. Piersol, *Random Data*, 4th ed., Wiley, 2010, ch. 7.
    """
    xa, ya = _record("x", x), _record("y", y)
    if xa.shape[0] != ya.shape[0]:
        raise ValueError(f"x and y must have the same length, got {xa.shape[0]} and {ya.shape[0]}")
    fs = _rate(sample_rate)
    if not (0 < rcond < 1):
        raise ValueError(f"rcond must be in (0, 1), got {rcond!r}")
    if max_rank is not None and not (
        isinstance(max_rank, int | np.integer) and 1 <= max_rank <= xa.shape[1]
    ):
        raise ValueError(f"max_rank must be an int in 1..{xa.shape[1]} or None, got {max_rank!r}")
    nper = int(nperseg)
    if nper < 8 or xa.shape[0] < 2 * nper:
        raise ValueError(
            f"need nperseg >= 8 and at least two segments (N >= {2 * nper}), got "
            f"nperseg={nperseg}, N={xa.shape[0]}"
        )
    xa = xa - xa.mean(axis=0)
    ya = ya - ya.mean(axis=0)
    # Solve in input channels of unit RMS, so that the minimum-norm solution of a
    # rank-deficient S_xx does not depend on the units of the inputs (m/s^2 against
    # rad/s^2 in a 6-DOF record); H is scaled back afterwards.
    scale = np.sqrt(np.mean(xa**2, axis=0))
    if np.any(scale == 0):
        raise ValueError(f"x has constant columns {np.flatnonzero(scale == 0).tolist()}")
    xa = xa / scale
    f, s_yx, s_xx, s_yy = _cross_spectra(xa, ya, fs, nper)
    nf, ny, nx = s_yx.shape
    h = np.empty((nf, ny, nx), dtype=complex)
    sv = np.empty((nf, nx))
    rank = np.empty(nf, dtype=int)
    coh = np.empty((nf, ny))
    for k in range(nf):
        sol, sv[k], rank[k] = _min_norm_solve(s_xx[k].T, s_yx[k].T, rcond, max_rank)
        explained = np.real(np.einsum("ij,ij->i", sol.T @ s_xx[k], sol.T.conj()))
        coh[k] = np.clip(explained / np.maximum(s_yy[k], 1e-300), 0.0, 1.0)
        h[k] = sol.T / scale
    return Transmissibility(freqs=f, h=h, input_singular_values=sv, rank=rank, coherence=coh)


def band_peak_db(
    freqs: np.ndarray, magnitude: np.ndarray, band: tuple[float, float]
) -> tuple[float, float]:
    """Largest ``20 log10 |magnitude|`` in ``band`` (Hz) and its frequency.

    Raises ``ValueError`` when the band holds no frequency.
    """
    f = np.asarray(freqs, dtype=float)
    mag = np.abs(np.asarray(magnitude))
    if f.shape != mag.shape or f.ndim != 1:
        raise ValueError(f"freqs {f.shape} and magnitude {mag.shape} must be equal 1-D shapes")
    lo, hi = band
    sel = np.flatnonzero((f >= lo) & (f <= hi))
    if sel.size == 0:
        raise ValueError(f"band {band} Hz holds none of the frequencies {f.min():g}..{f.max():g}")
    k = sel[np.argmax(mag[sel])]
    return float(20 * np.log10(max(mag[k], 1e-300))), float(f[k])


@dataclass(frozen=True)
class ActuatorUsage:
    """Actuator effort of a run.

    Attributes
    ----------
    rms : ndarray
        RMS command per channel (mean not removed).
    peak : ndarray
        Largest ``|command|`` per channel.
    saturated_fraction : ndarray
        Fraction of samples at or beyond a limit, per channel.
    range_fraction : ndarray
        ``peak`` relative to the limit on that side's magnitude.
    """

    rms: np.ndarray
    peak: np.ndarray
    saturated_fraction: np.ndarray
    range_fraction: np.ndarray


def actuator_usage(u: np.ndarray, low: np.ndarray, high: np.ndarray) -> ActuatorUsage:
    """RMS, peak and saturation of actuator commands ``u`` (N, channels) against limits."""
    arr = _record("u", u, min_rows=1)
    lo = np.broadcast_to(np.asarray(low, dtype=float), (arr.shape[1],))
    hi = np.broadcast_to(np.asarray(high, dtype=float), (arr.shape[1],))
    if np.any(lo >= hi):
        raise ValueError(f"need low < high for every channel, got low={lo}, high={hi}")
    sat = np.mean((arr <= lo) | (arr >= hi), axis=0)
    limit = np.maximum(np.abs(lo), np.abs(hi))
    peak = np.max(np.abs(arr), axis=0)
    return ActuatorUsage(
        rms=np.sqrt(np.mean(arr**2, axis=0)),
        peak=peak,
        saturated_fraction=sat,
        range_fraction=peak / limit,
    )


# ------------------------------------------------------------------------ linear models
def _discrete(sys: control.StateSpace, name: str) -> float:
    if not isinstance(sys, control.StateSpace):
        raise TypeError(f"{name} must be a control.StateSpace, got {type(sys).__name__}")
    if not sys.isdtime(strict=True):
        raise ValueError(f"{name} must be discrete-time with a numeric dt, got dt={sys.dt!r}")
    return float(sys.dt)


def feedback_interconnection(
    plant: control.StateSpace, controller: control.StateSpace
) -> control.StateSpace:
    """Close ``u = K y`` (positive feedback) around ``plant``, matching ports by name.

    Parameters
    ----------
    plant : control.StateSpace
        Discrete; its inputs include the controller's outputs and its outputs include the
        controller's inputs.
    controller : control.StateSpace
        Discrete with the same ``dt``; ``u = K y`` with no implied minus sign.

    Returns
    -------
    control.StateSpace
        State ``[x_plant; x_controller]``; inputs the plant inputs the controller does not
        drive (exogenous, e.g. the voice coils), outputs all plant outputs then the
        controller outputs (named ``"<name>"`` as the plant input they drive, prefixed with
        ``"cmd:"``).

    Raises
    ------
    KeyError
        A controller port that the plant does not have.
    ValueError
        Different sampling times, or an ill-posed loop (``I - D_K D_yu`` singular).

    Notes
    -----
    With ``y = C_y x + D_yw w + D_yu u`` and ``u = C_K x_K + D_K y``:
    ``u = M^{-1} (C_K x_K + D_K C_y x + D_K D_yw w)``, ``M = I - D_K D_yu``.
    """
    dt = _discrete(plant, "plant")
    dtk = _discrete(controller, "controller")
    if abs(dt - dtk) > 1e-12 * dt:
        raise ValueError(f"plant dt {dt} and controller dt {dtk} differ")
    p_in, p_out = list(plant.input_labels), list(plant.output_labels)
    k_in, k_out = list(controller.input_labels), list(controller.output_labels)
    missing = [nm for nm in k_out if nm not in p_in] + [nm for nm in k_in if nm not in p_out]
    if missing:
        raise KeyError(
            f"controller ports {missing} are not plant ports "
            f"(plant inputs {p_in}, outputs {p_out})"
        )
    iu = [p_in.index(nm) for nm in k_out]
    iw = [i for i in range(len(p_in)) if i not in iu]
    iy = [p_out.index(nm) for nm in k_in]
    a, b, c, d = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    ak, bk, ck, dk = (
        np.asarray(m, dtype=float)
        for m in (controller.A, controller.B, controller.C, controller.D)
    )
    n, nk = a.shape[0], ak.shape[0]
    bu, bw = b[:, iu], b[:, iw]
    cy = c[iy]
    dyu, dyw = d[np.ix_(iy, iu)], d[np.ix_(iy, iw)]
    mm = np.eye(len(iu)) - dk @ dyu
    if np.linalg.cond(mm) > 1e12:
        raise ValueError("ill-posed feedback loop: I - D_K D_yu is singular")
    # u = Gx x + Gk xk + Gw w
    rhs = np.hstack([dk @ cy, ck.reshape(len(iu), nk), dk @ dyw])
    sol = np.linalg.solve(mm, rhs)
    gx, gk, gw = sol[:, :n], sol[:, n : n + nk], sol[:, n + nk :]
    # y as a map of the state and w (for the controller's update).
    yx, yk, yw = cy + dyu @ gx, dyu @ gk, dyw + dyu @ gw
    a_cl = np.block(
        [[a + bu @ gx, bu @ gk], [bk.reshape(nk, -1) @ yx, ak + bk.reshape(nk, -1) @ yk]]
    )
    b_cl = np.vstack([bw + bu @ gw, bk.reshape(nk, -1) @ yw])
    c_all = np.vstack([np.hstack([c + d[:, iu] @ gx, d[:, iu] @ gk]), np.hstack([gx, gk])])
    d_all = np.vstack([d[:, iw] + d[:, iu] @ gw, gw])
    return control.ss(
        a_cl,
        b_cl,
        c_all,
        d_all,
        dt,
        inputs=[p_in[i] for i in iw],
        outputs=p_out + [f"cmd:{nm}" for nm in k_out],
    )


def frequency_response(
    sys: control.StateSpace,
    freqs_hz: np.ndarray,
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
) -> np.ndarray:
    """``G(e^{j 2 pi f dt})`` of a discrete model on a frequency grid, shape ``(F, p, m)``.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete model.
    freqs_hz : array_like, shape (F,)
        Frequencies in ``[0, Nyquist]``, Hz.
    inputs, outputs : sequence of str, optional
        The ports (default all), in the order of the result's axes.

    Returns
    -------
    ndarray of complex, shape (F, len(outputs), len(inputs))

    Raises
    ------
    KeyError
        Unknown port names.
    ValueError
        Continuous time, frequencies outside ``[0, Nyquist]`` or not finite.

    Notes
    -----
    ``A`` is balanced by an exact power-of-two diagonal scaling and brought to complex
    Schur form ``A = Q T Q^H`` once; then ``G(z) = C Q (z I - T)^{-1} Q^H B + D`` needs one
    triangular solve per frequency, ``O(n^2)`` instead of the ``O(n^3)`` of a dense solve.
    Both steps are backward stable, so a fine grid over the lightly damped modes of a
    200-state loop costs seconds, not minutes.
    """
    dt = _discrete(sys, "sys")
    f = np.asarray(freqs_hz, dtype=float).ravel()
    if f.size == 0 or not np.all(np.isfinite(f)) or f.min() < 0 or f.max() > 0.5 / dt:
        raise ValueError(f"freqs_hz must be finite, non-empty and in [0, {0.5 / dt:g}] Hz")
    # Imported here: the cvip_sim.control package pulls in the designs and ident.
    from cvip_sim.control.statespace import matrices, select

    a, b, c, d = matrices(select(sys, inputs=inputs, outputs=outputs))
    if a.shape[0] == 0:
        return np.broadcast_to(d, (f.size, *d.shape)).astype(complex)
    _, (scale, _) = linalg.matrix_balance(a, permute=False, separate=True)
    a = a / scale[:, None] * scale[None, :]
    t, q = linalg.schur(a, output="complex")
    bq = q.conj().T @ (b / scale[:, None])
    cq = (c * scale[None, :]) @ q
    z = np.exp(2j * np.pi * f * dt)
    out = np.empty((f.size, d.shape[0], d.shape[1]), dtype=complex)
    diag = np.diag_indices(a.shape[0])
    for k, zk in enumerate(z):
        m = -t
        m[diag] += zk
        out[k] = cq @ linalg.solve_triangular(m, bq, check_finite=False) + d
    return out


def transmissibility_exact(
    sys: control.StateSpace,
    freqs_hz: np.ndarray,
    *,
    inputs: Sequence[str],
    x_outputs: Sequence[str],
    y_outputs: Sequence[str],
    x_scale: np.ndarray | None = None,
    rcond: float = 1e-10,
) -> Transmissibility:
    """The transmissibility from ``x`` to ``y`` of a linear model driven at ``inputs``.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete model (e.g. the plant's linearisation, or its feedback interconnection
        with a controller) with the excitation ``inputs`` (the voice coils) and outputs
        ``x_outputs`` (the pedestal-bottom motion) and ``y_outputs`` (the POI motion).
    freqs_hz : array_like, shape (F,)
        Frequency grid, Hz.
    inputs, x_outputs, y_outputs : sequence of str
        Port names.
    x_scale : array_like, shape (nx,), optional
        Positive scale of every ``x`` channel for the minimum-norm choice (see Notes);
        pass the RMS of the ``x`` columns of a record to get exactly the quantity that
        :func:`transmissibility_h1` estimates from it. Default: ones (``x`` in its units).
    rcond : float
        Relative cut-off of the singular values of the scaled ``G_x``.

    Returns
    -------
    Transmissibility
        ``h`` exact; ``input_singular_values`` the singular values of the scaled input
        response ``diag(1 / x_scale) G_x`` (an amplitude, not a spectrum), ``rank`` their
        count above ``rcond``, ``coherence`` one (a noise-free model).

    Raises
    ------
    KeyError, ValueError
        Unknown names, a bad grid (:func:`frequency_response`), a non-positive scale.

    Notes
    -----
    With ``x = G_x w`` and ``y = G_y w`` for the excitation ``w``, the transmissibility is
    the ``H`` with ``H G_x = G_y``. When ``x`` has more channels than there are
    independent inputs (six pedestal-bottom DOF, three voice coils) this only fixes ``H``
    on the excited subspace; the minimum-norm solution in channels scaled by
    ``D = diag(1 / x_scale)``, ``H = G_y (D G_x)^+ D``, is the limit of the H1 estimate
    ``S_yx S_xx^+`` for any full-rank input spectrum (``S_xx = G_x S_ww G_x^H``), which is
    why the estimator's scaling is an argument here. With as many ``x`` channels as
    inputs (e.g. the three linear pedestal-bottom accelerations against three coils)
    ``H = G_y G_x^{-1}`` is unique and ``x_scale`` does not matter. Solved per frequency
    by the SVD (no explicit inverse).
    """
    ins, xs, ys = list(inputs), list(x_outputs), list(y_outputs)
    if not (0 < rcond < 1):
        raise ValueError(f"rcond must be in (0, 1), got {rcond!r}")
    g = frequency_response(sys, freqs_hz, inputs=ins, outputs=xs + ys)
    gx, gy = g[:, : len(xs)], g[:, len(xs) :]
    scale = np.ones(len(xs)) if x_scale is None else np.asarray(x_scale, dtype=float)
    if scale.shape != (len(xs),) or not np.all(np.isfinite(scale) & (scale > 0)):
        raise ValueError(
            f"x_scale must hold {len(xs)} positive finite values, got {np.shape(x_scale)}"
        )
    nf = g.shape[0]
    h = np.empty((nf, len(ys), len(xs)), dtype=complex)
    sv = np.empty((nf, min(len(xs), len(ins))))
    rank = np.empty(nf, dtype=int)
    for k in range(nf):
        # H' (D G_x) = G_y  <=>  (D G_x)^T H'^T = G_y^T; H = H' D.
        sol, s_k, rank[k] = _min_norm_solve((gx[k] / scale[:, None]).T, gy[k].T, rcond, None)
        sv[k] = s_k
        h[k] = sol.T / scale
    f = np.asarray(freqs_hz, dtype=float).ravel()
    return Transmissibility(
        freqs=f, h=h, input_singular_values=sv, rank=rank, coherence=np.ones((nf, len(ys)))
    )


def pole_frequency_damping(poles: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequency (Hz) and damping ratio of discrete poles via ``s = log(z) / dt``.

    A pole at ``z = 0`` (a pure delay) gets ``inf`` Hz and damping 1; real negative
    poles map to Nyquist.
    """
    z = np.asarray(poles, dtype=complex)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0, got {dt!r}")
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) / dt
        wn = np.abs(s)
        zeta = np.where(wn > 0, -s.real / wn, 1.0)
    zeta = np.where(np.abs(z) == 0, 1.0, zeta)
    return wn / (2 * np.pi), zeta


@dataclass(frozen=True)
class Stability:
    """Stability verdict of a discrete closed loop.

    Attributes
    ----------
    stable : bool
        Every pole strictly inside the unit circle (radius below ``1 - tol``).
    spectral_radius : float
        Largest pole magnitude.
    worst_pole : complex
        The pole of largest magnitude.
    worst_frequency_hz, worst_damping : float
        Its frequency and damping ratio.
    unstable_poles : int
        Number of poles on or outside ``1 - tol``.
    """

    stable: bool
    spectral_radius: float
    worst_pole: complex
    worst_frequency_hz: float
    worst_damping: float
    unstable_poles: int


def stability(poles: np.ndarray, dt: float, *, tol: float = 1e-9) -> Stability:
    """Verdict from the poles of a discrete LTI loop (e.g. ``eig`` of the interconnection)."""
    z = np.asarray(poles, dtype=complex).ravel()
    if z.size == 0:
        return Stability(True, 0.0, 0j, 0.0, 1.0, 0)
    if not np.all(np.isfinite(z)):
        raise ValueError("poles contain NaN or inf")
    mag = np.abs(z)
    k = int(np.argmax(mag))
    f, zeta = pole_frequency_damping(z[k : k + 1], dt)
    n_bad = int(np.sum(mag >= 1.0 - tol))
    return Stability(
        stable=n_bad == 0,
        spectral_radius=float(mag[k]),
        worst_pole=complex(z[k]),
        worst_frequency_hz=float(f[0]),
        worst_damping=float(zeta[0]),
        unstable_poles=n_bad,
    )


@dataclass(frozen=True)
class ModeEstimate:
    """The mode that dominates a transfer path in one frequency band.

    Attributes
    ----------
    band : (float, float)
        The band searched, Hz.
    frequency_hz, damping : float
        Natural frequency and damping ratio of the dominant pole (nan if the band has none).
    pole : complex
    peak : float
        ``||R|| / (1 - |z|)``: the height of that pole's resonance term in the frequency
        response (``R`` the residue matrix of the path, Frobenius norm).
    """

    band: tuple[float, float]
    frequency_hz: float
    damping: float
    pole: complex
    peak: float


def dominant_modes(
    sys: control.StateSpace,
    bands: Sequence[tuple[float, float]],
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    cluster_tol: float = 1e-6,
) -> list[ModeEstimate]:
    """The pole with the largest resonance peak on a path, per frequency band.

    Parameters
    ----------
    sys : control.StateSpace
        Discrete model (e.g. :func:`feedback_interconnection` of plant and controller).
    bands : sequence of (low, high)
        Frequency bands, Hz (e.g. around the passive piston and tilt modes).
    inputs, outputs : sequence of str, optional
        The path (default: all ports), e.g. voice coils to POI acceleration.
    cluster_tol : float
        Poles closer than this (absolute, in ``z``) are one cluster whose residues add.

    Returns
    -------
    list of ModeEstimate, one per band.

    Notes
    -----
    With ``A = V diag(z_i) V^{-1}`` (right and left eigenvectors ``v_i, w_i``,
    ``w_i^H v_i`` normalised to 1) the path's transfer function is
    ``D + sum_i R_i / (z - z_i)`` with ``R_i = C v_i w_i^H B``; near its resonance the term
    of a light pole peaks at about ``||R_i|| / (1 - |z_i|)``. Ranking the poles of a band by
    that number picks the mode that is *seen* on the path: a controller built on an
    internal model (IMC, the Wiener designs of thesis Eq. 3-9) keeps the plant's own
    poles in the closed loop but cancels them from the disturbance path, and it is the new
    dominant pole whose damping matters. Nearly repeated poles (the plant and its internal
    model) have ill-conditioned eigenvectors; their residues are summed per cluster, which
    is the well-conditioned quantity.
    """
    dt = _discrete(sys, "sys")
    ins = list(sys.input_labels) if inputs is None else list(inputs)
    outs = list(sys.output_labels) if outputs is None else list(outputs)
    p_in, p_out = list(sys.input_labels), list(sys.output_labels)
    for nm in ins:
        if nm not in p_in:
            raise KeyError(f"unknown input {nm!r}; inputs: {p_in}")
    for nm in outs:
        if nm not in p_out:
            raise KeyError(f"unknown output {nm!r}; outputs: {p_out}")
    for band in bands:
        if len(band) != 2 or not (0 <= band[0] < band[1]):
            raise ValueError(
                f"each band must be (low, high) Hz with 0 <= low < high, got {band!r}"
            )
    a = np.asarray(sys.A, dtype=float)
    b = np.asarray(sys.B, dtype=float)[:, [p_in.index(nm) for nm in ins]]
    c = np.asarray(sys.C, dtype=float)[[p_out.index(nm) for nm in outs]]
    z, w, v = linalg.eig(a, left=True, right=True)
    scale = np.einsum("ij,ij->j", w.conj(), v)
    cv = c @ v
    # Defective eigenvalues (the FIR delay chains at z = 0) have w^H v = 0; they lie
    # outside every band and get no residue.
    with np.errstate(divide="ignore", invalid="ignore"):
        wb = (w.conj().T @ b) / scale[:, None]
    freqs, zetas = pole_frequency_damping(z, dt)
    upper = z.imag >= 0
    out = []
    for band in bands:
        sel = np.flatnonzero(upper & (freqs >= band[0]) & (freqs <= band[1]))
        best = None
        done = np.zeros(z.size, dtype=bool)
        for i in sel:
            if done[i]:
                continue
            members = np.flatnonzero((np.abs(z - z[i]) < cluster_tol) & ~done)
            done[members] = True
            res = sum(np.outer(cv[:, j], wb[j]) for j in members)
            peak = float(np.linalg.norm(res) / max(1.0 - abs(z[i]), 1e-12))
            if best is None or peak > best[1]:
                best = (i, peak)
        if best is None:
            out.append(ModeEstimate(tuple(band), float("nan"), float("nan"), complex("nan"), 0.0))
        else:
            i, peak = best
            out.append(
                ModeEstimate(tuple(band), float(freqs[i]), float(zetas[i]), complex(z[i]), peak)
            )
    return out
