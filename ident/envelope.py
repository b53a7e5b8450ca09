"""Periodic envelope of the pulse-tube-modulated input noise (thesis 2-1-3, Figure 2-5).

The independent input noise ``s`` of the noise-generating model is white but not
stationary: its standard deviation follows the pumping of the pulse tube. The envelope is
the magnitude of the analytic signal of ``s`` ([8, Method 2]); because it is periodic it is
represented by a truncated Fourier series whose order maximises the variance accounted for
(VAF) on validation data. Every step is one function, as in Listing B.19 lines 319-656:

``highpass`` -> ``hilbert_fir`` / ``analytic_signal`` -> ``envelope_period`` ->
``fit_periodic_envelope``, combined by :func:`detect_envelope`; :func:`evaluate_envelope`
turns the result into samples at any time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.fft import irfft, next_fast_len, rfft

__all__ = [
    "PeriodicEnvelope",
    "analytic_signal",
    "detect_envelope",
    "envelope_period",
    "evaluate_envelope",
    "fit_periodic_envelope",
    "highpass",
    "hilbert_fir",
    "mean_square",
    "vaf",
]


def _as_signal(name: str, value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] == 0:
        raise ValueError(f"{name} must be an (N, channels) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value}")
    return value


def vaf(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    """Variance accounted for per column, in percent: ``100 (1 - var(y - y_hat) / var(y))``.

    Parameters
    ----------
    y, y_hat : array_like, shape (N,) or (N, c)

    Returns
    -------
    ndarray, shape (c,)
    """
    y, y_hat = _as_signal("y", y), _as_signal("y_hat", y_hat)
    if y.shape != y_hat.shape:
        raise ValueError(f"y has shape {y.shape} but y_hat has shape {y_hat.shape}")
    var_y = np.var(y, axis=0)
    if np.any(var_y == 0):
        raise ValueError("y has a constant column: VAF is undefined")
    return 100.0 * (1.0 - np.var(y - y_hat, axis=0) / var_y)


def highpass(x: np.ndarray, sample_rate: float, *, order: int = 8, cutoff: float = 30.0):
    """Causal Butterworth high-pass that removes drift before envelope detection.

    Parameters
    ----------
    x : array_like, shape (N, c)
    sample_rate : float
    order : int
        Filter order (Listing B.19 line 374: 8).
    cutoff : float
        -3 dB frequency [Hz] (line 375: 30 Hz).

    Returns
    -------
    ndarray, shape (N, c)

    Notes
    -----
    Method 2 of [8] is very sensitive to drift (thesis 2-1-3). The filter is applied
    causally (``sosfilt``) like MATLAB's ``filter``; second-order sections keep an 8th-order
    filter with a low corner accurate.
    """
    x = _as_signal("x", x)
    fs = _positive("sample_rate", sample_rate)
    if not 0 < cutoff < fs / 2:
        raise ValueError(f"cutoff must lie in (0, {fs / 2}) Hz, got {cutoff}")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be a positive integer, got {order}")
    sos = signal.butter(int(order), cutoff, btype="highpass", fs=fs, output="sos")
    return signal.sosfilt(sos, x, axis=0)


def hilbert_fir(sample_rate: float, *, transition: float = 6.0, ripple_db: float = 1.0):
    """Type III FIR Hilbert transformer (odd length, antisymmetric) by the Kaiser window.

    Parameters
    ----------
    sample_rate : float
    transition : float
        Double-sided width [Hz] of the transition regions at DC and Nyquist (Listing B.19
        line 409: 6 Hz).
    ripple_db : float
        Peak-to-peak passband ripple [dB] (line 410: 1 dB).

    Returns
    -------
    h : ndarray, shape (2 g + 1,)
        Filter taps; its group delay is exactly ``g`` samples at every frequency.

    Notes
    -----
    The thesis designs an equiripple filter (``fdesign.hilbert``); here the ideal
    response :math:`h[n] = 2/(\\pi n)` for odd ``n`` (zero for even ``n``) is windowed by a
    Kaiser window whose length and shape follow from Kaiser's formulas for the ripple
    :math:`\\delta` with :math:`20\\log_{10}((1+\\delta)/(1-\\delta)) = A_p` and transition
    width ``transition`` (``scipy.signal.kaiserord``). This needs no iterative design, so
    it cannot fail to converge for the thousand-tap filters a 6 Hz transition at kHz rates
    asks for.
    """
    fs = _positive("sample_rate", sample_rate)
    transition = _positive("transition", transition)
    ripple_db = _positive("ripple_db", ripple_db)
    if transition >= fs / 2:
        raise ValueError(f"transition must be below {fs / 2} Hz, got {transition}")
    delta = (10 ** (ripple_db / 20) - 1) / (10 ** (ripple_db / 20) + 1)
    numtaps, beta = signal.kaiserord(-20 * np.log10(delta), transition / (fs / 2))
    half = numtaps // 2
    n = np.arange(-half, half + 1)
    h = np.zeros(n.size)
    odd = n % 2 != 0
    h[odd] = 2.0 / (np.pi * n[odd])
    return h * np.kaiser(n.size, beta)


def analytic_signal(x: np.ndarray, taps: np.ndarray) -> np.ndarray:
    """Analytic signal by an FIR Hilbert estimate with group-delay compensation.

    Parameters
    ----------
    x : array_like, shape (N, c)
        Real (high-passed) signal.
    taps : array_like, shape (2 g + 1,)
        Type III Hilbert transformer, e.g. :func:`hilbert_fir`.

    Returns
    -------
    w : ndarray, shape (N - g, c), complex
        ``w[k] = x[k] + j (h * x)[k + g]``: the real part is delayed by the filter's group
        delay ``g`` instead of advancing the filtered part (Listing B.19 lines 419-429),
        so ``w[k]`` belongs to the time of ``x[k]``.

    Raises
    ------
    ValueError
        If ``taps`` is not odd-length antisymmetric, or ``x`` is not longer than ``g``.
    """
    x = _as_signal("x", x)
    taps = np.asarray(taps, dtype=float)
    if taps.ndim != 1 or taps.size % 2 == 0 or not np.allclose(taps, -taps[::-1]):
        raise ValueError("taps must be an odd-length antisymmetric (type III) FIR")
    g = taps.size // 2
    if x.shape[0] <= g:
        raise ValueError(f"x has {x.shape[0]} samples, not more than the Hilbert delay {g}")
    imag = signal.oaconvolve(x, taps[:, None], mode="full", axes=0)[: x.shape[0]]
    return x[: x.shape[0] - g] + 1j * imag[g:]


def _unbiased_autocorr(x: np.ndarray, max_lag: int) -> np.ndarray:
    n = x.size
    nfft = next_fast_len(2 * n, real=True)
    spec = rfft(x, n=nfft)
    r = irfft(spec * np.conj(spec), n=nfft)[: max_lag + 1]
    return r / (n - np.arange(max_lag + 1))


def envelope_period(
    magnitude: np.ndarray,
    sample_rate: float,
    *,
    cycle_estimate: float = 0.7,
    min_width: float = 0.05,
) -> int:
    """Period of the envelope, in samples, from the peaks of its autocorrelation.

    Parameters
    ----------
    magnitude : array_like, shape (N, c)
        Envelope magnitude ``|w|`` per channel.
    sample_rate : float
    cycle_estimate : float
        Expected period [s] (Listing B.19 line 502: 0.7 s); the autocorrelation is
        evaluated up to 1.5 times this lag and the peak nearest to it is taken.
    min_width : float
        Minimum peak width [s] (line 503: 0.05 s); also sets the Gaussian smoothing.

    Returns
    -------
    int
        Period in samples (an integer, so that an FFT window of whole cycles exists).

    Raises
    ------
    ValueError
        If the data is shorter than 1.5 estimated cycles or no peak is found.

    Notes
    -----
    The channels are combined by their root sum of squares (line 508), the mean is
    removed (it only adds a constant to the unbiased autocorrelation, and without it the
    peaks are tiny ripples on a large offset), and the unbiased autocorrelation is smoothed
    with a Gaussian of standard deviation ``min_width / 2`` (``gausswin(2d+1, 2d/(w fs))``
    on line 511) before peak detection.
    """
    mag = _as_signal("magnitude", magnitude)
    fs = _positive("sample_rate", sample_rate)
    cycle_estimate = _positive("cycle_estimate", cycle_estimate)
    min_width = _positive("min_width", min_width)
    max_lag = round(1.5 * cycle_estimate * fs)
    if mag.shape[0] <= max_lag + 1:
        raise ValueError(
            f"magnitude has {mag.shape[0]} samples ({mag.shape[0] / fs:.3g} s); the period "
            f"search needs more than 1.5 estimated cycles ({1.5 * cycle_estimate:.3g} s)"
        )
    combined = np.sqrt(np.sum(mag**2, axis=1))
    r = _unbiased_autocorr(combined - combined.mean(), max_lag)
    sigma = min_width * fs / 2
    half = max_lag
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    smooth = np.convolve(np.concatenate([r[:0:-1], r]), kernel, mode="same")[max_lag:]
    peaks, _ = signal.find_peaks(smooth, width=min_width * fs)
    peaks = peaks[peaks > 0]
    if peaks.size == 0:
        raise ValueError(
            "no periodic envelope found: the autocorrelation of the envelope has no peak "
            f"of width >= {min_width} s within {1.5 * cycle_estimate:.3g} s"
        )
    return int(peaks[np.argmin(np.abs(peaks / fs - cycle_estimate))])


@dataclass(frozen=True)
class PeriodicEnvelope:
    """A periodic envelope as a truncated Fourier series per channel.

    Attributes
    ----------
    coefficients : ndarray, shape (c, n_max), complex
        :math:`\\epsilon_j(t) = \\mathrm{Re} \\sum_k \\alpha_{jk} e^{j 2\\pi k t / T}`,
        ``k = 0 .. n_max - 1``; channel ``j`` uses its first ``orders[j]`` terms (the rest
        are zero). Time ``t = 0`` is the first sample of the analysed signal.
    period : float
        ``T`` [s].
    orders : tuple of int
        Number of Fourier terms (DC included) kept per channel.
    vaf_validation : tuple of float
        VAF [%] of the truncated series against ``|w|`` on the validation data.
    normalised : bool
        True if each channel was scaled to unit mean square over one period.
    """

    coefficients: np.ndarray
    period: float
    orders: tuple[int, ...]
    vaf_validation: tuple[float, ...]
    normalised: bool

    def __post_init__(self) -> None:
        coef = np.array(self.coefficients, dtype=complex, copy=True)
        if coef.ndim != 2 or coef.shape[1] < 1:
            raise ValueError(f"coefficients must be (channels, terms), got shape {coef.shape}")
        if not np.all(np.isfinite(coef)):
            raise ValueError("coefficients contain NaN or inf")
        _positive("period", self.period)
        if len(self.orders) != coef.shape[0] or len(self.vaf_validation) != coef.shape[0]:
            raise ValueError("orders and vaf_validation need one entry per channel")
        coef.setflags(write=False)
        object.__setattr__(self, "coefficients", coef)
        object.__setattr__(self, "orders", tuple(int(o) for o in self.orders))
        object.__setattr__(self, "vaf_validation", tuple(float(v) for v in self.vaf_validation))

    def __call__(self, t: object) -> np.ndarray:
        """Envelope at times ``t`` [s], shape ``(len(t), c)``; see :func:`evaluate_envelope`."""
        return evaluate_envelope(self.coefficients, self.period, t)

    @property
    def mean_square(self) -> np.ndarray:
        """Mean square of each channel over one period, shape ``(c,)`` (:func:`mean_square`)."""
        return mean_square(self.coefficients)


def mean_square(coefficients: np.ndarray) -> np.ndarray:
    """Mean square over one period of ``Re sum_k alpha_k e^{j 2 pi k t / T}``, per row.

    Parseval: ``Re(alpha_0)^2 + sum_{k >= 1} |alpha_k|^2 / 2`` (the DC term's imaginary
    part never shows in the real envelope). ``coefficients`` has shape ``(c, n)`` or
    ``(n,)``; the result ``(c,)`` or a scalar array.
    """
    coef = np.asarray(coefficients, dtype=complex)
    return np.real(coef[..., 0]) ** 2 + 0.5 * np.sum(np.abs(coef[..., 1:]) ** 2, axis=-1)


def evaluate_envelope(coefficients: np.ndarray, period: float, t: object) -> np.ndarray:
    """Evaluate :math:`\\mathrm{Re}\\sum_k \\alpha_{jk} e^{j2\\pi k t/T}` at times ``t``.

    Parameters
    ----------
    coefficients : array_like, shape (c, n), complex
    period : float
    t : array_like, shape (N,)

    Returns
    -------
    ndarray, shape (N, c)

    Notes
    -----
    The time is first reduced modulo the period so that long simulations (any ``t``) do
    not lose phase accuracy.
    """
    coef = np.asarray(coefficients, dtype=complex)
    if coef.ndim != 2:
        raise ValueError(f"coefficients must be (channels, terms), got shape {coef.shape}")
    period = _positive("period", period)
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise ValueError("t must be a finite 1-D array of times")
    phase = np.exp(2j * np.pi * np.mod(t, period) / period)
    out = np.zeros((t.size, coef.shape[0]))
    term = np.ones(t.size, dtype=complex)
    for k in range(coef.shape[1]):
        # Powers of the unit phasor, one harmonic at a time: O(N c) memory.
        out += np.real(term[:, None] * coef[None, :, k])
        term = term * phase
    return out


def fit_periodic_envelope(
    magnitude: np.ndarray,
    cycle: int,
    sample_rate: float,
    *,
    train_fraction: float = 2 / 3,
    max_terms: int = 200,
    normalise: bool = True,
) -> PeriodicEnvelope:
    """Truncated-order DFT representation of a periodic envelope (thesis 2-1-3).

    Parameters
    ----------
    magnitude : array_like, shape (N, c)
        Envelope magnitude ``|w|``.
    cycle : int
        Period in samples (:func:`envelope_period`).
    sample_rate : float
    train_fraction : float
        About this fraction of the data, rounded up to whole cycles and taken from the end,
        is the training data; the rest (the beginning) validates (Listing B.19 l. 540-545).
    max_terms : int
        Largest number of Fourier terms (DC included) tried (line 549: 200).
    normalise : bool
        Scale each channel to unit mean square over one period (see Notes).

    Returns
    -------
    PeriodicEnvelope

    Raises
    ------
    ValueError
        If the data holds fewer than two whole cycles, or leaves no validation data.

    Notes
    -----
    The FFT window is ``n_t`` whole cycles, so every periodic component falls exactly in
    bin ``k n_t``; all other bins (non-periodic, e.g. the high-frequency content of
    ``|w|``) are set to zero, and ``c_k = F[k n_t] / n_t`` is the DFT of one period. For
    each order ``n`` the series of the first ``n`` terms is validated against ``|w|`` and
    the order with the largest VAF is kept, per channel.

    Normalisation (beyond the thesis): ``|w|`` of Gaussian noise of local standard
    deviation :math:`\\sigma(t)` has mean :math:`\\sigma(t)\\sqrt{\\pi/2}`, so the raw
    series overstates the level by :math:`10\\log_{10}(\\pi/2) = 1.96` dB if it multiplies
    unit noise directly (Listing B.20). The input noise ``s`` has unit variance by
    construction (Eq. 2-3), so the envelope that multiplies unit white noise must have unit
    mean square; with ``normalise=True`` it does.
    """
    mag = _as_signal("magnitude", magnitude)
    fs = _positive("sample_rate", sample_rate)
    if int(cycle) != cycle or cycle < 2:
        raise ValueError(f"cycle must be an integer number of samples >= 2, got {cycle}")
    cycle = int(cycle)
    if not 0 < train_fraction < 1:
        raise ValueError(f"train_fraction must lie in (0, 1), got {train_fraction}")
    if int(max_terms) != max_terms or max_terms < 1:
        raise ValueError(f"max_terms must be a positive integer, got {max_terms}")
    n_samples, n_chan = mag.shape
    n_full = n_samples // cycle
    if n_full < 2:
        raise ValueError(
            f"magnitude holds {n_samples / fs:.3g} s, fewer than two envelope periods "
            f"({2 * cycle / fs:.3g} s): nothing to train and validate on"
        )
    n_train = int(np.ceil(train_fraction * n_full))
    if n_train >= n_full:
        n_train = n_full - 1
    start = n_samples - n_train * cycle
    spec = np.fft.fft(mag[start:], axis=0)
    n_max = min(int(max_terms), (cycle + 1) // 2)
    c = spec[np.arange(n_max) * n_train] / n_train  # (n_max, chan), DFT of one period

    # Contribution of each term to one period, referenced to the training start.
    tau = np.arange(cycle)
    weight = np.where(np.arange(n_max) == 0, 1.0, 2.0) / cycle
    basis = np.exp(2j * np.pi * np.outer(np.arange(n_max), tau) / cycle)  # (n_max, cycle)
    val_idx = np.arange(start)
    tau_val = np.mod(val_idx - start, cycle)
    orders, vafs, alphas = [], [], np.zeros((n_chan, n_max), dtype=complex)
    for j in range(n_chan):
        terms = np.real(weight[:, None] * c[:, j : j + 1] * basis)  # (n_max, cycle)
        partial = np.cumsum(terms, axis=0)[:, tau_val]  # (n_max, n_val)
        target = mag[val_idx, j]
        resid = np.var(target[None, :] - partial, axis=1)
        score = 100.0 * (1.0 - resid / np.var(target))
        best = int(np.argmax(score))
        orders.append(best + 1)
        vafs.append(float(score[best]))
        # Move the time origin from the training start to the first sample.
        t0 = start / fs
        period = cycle / fs
        k = np.arange(best + 1)
        alpha = weight[: best + 1] * c[: best + 1, j] * np.exp(-2j * np.pi * k * t0 / period)
        if normalise:
            alpha = alpha / np.sqrt(mean_square(alpha))
        alphas[j, : best + 1] = alpha
    return PeriodicEnvelope(
        coefficients=alphas[:, : max(orders)],
        period=cycle / fs,
        orders=tuple(orders),
        vaf_validation=tuple(vafs),
        normalised=bool(normalise),
    )


def detect_envelope(
    s: np.ndarray,
    sample_rate: float,
    *,
    hp_order: int = 8,
    hp_cutoff: float = 30.0,
    hilbert_transition: float = 6.0,
    hilbert_ripple_db: float = 1.0,
    cycle_estimate: float = 0.7,
    min_width: float = 0.05,
    train_fraction: float = 2 / 3,
    max_terms: int = 200,
    normalise: bool = True,
) -> PeriodicEnvelope:
    """The envelope detection algorithm of Figure 2-5 (Listing B.19 lines 367-603).

    Parameters
    ----------
    s : array_like, shape (N, c)
        Independent input noise of the noise-generating model.
    sample_rate : float
    hp_order, hp_cutoff : see :func:`highpass`
    hilbert_transition, hilbert_ripple_db : see :func:`hilbert_fir`
    cycle_estimate, min_width : see :func:`envelope_period`
    train_fraction, max_terms, normalise : see :func:`fit_periodic_envelope`

    Returns
    -------
    PeriodicEnvelope
        Referenced to the first sample of ``s``.
    """
    s = _as_signal("s", s)
    fs = _positive("sample_rate", sample_rate)
    s_hp = highpass(s, fs, order=hp_order, cutoff=hp_cutoff)
    w = analytic_signal(
        s_hp, hilbert_fir(fs, transition=hilbert_transition, ripple_db=hilbert_ripple_db)
    )
    mag = np.abs(w)
    cycle = envelope_period(mag, fs, cycle_estimate=cycle_estimate, min_width=min_width)
    return fit_periodic_envelope(
        mag, cycle, fs, train_fraction=train_fraction, max_terms=max_terms, normalise=normalise
    )
