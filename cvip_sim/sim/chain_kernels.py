"""Compiled kernels of the batched plant's control period (optional: numba).

A control period of :class:`cvip_sim.sim.batch.PlantBatch` is 10 converter samples: in
numpy and scipy its signal chain and bookkeeping are some 60 calls on arrays of a few
dozen numbers, each costing more in call overhead than in arithmetic (1.7x the physics,
``benchmarks/bench_env.py``). These kernels do each side in one call: the DA side
(:func:`reconstruct_period`), the period's sensors, truth and divergence after the
rollout (:func:`finish_period`, :func:`period_tail`), the AD side
(:func:`acquire_period`, from the sensors: :func:`acquire_physical`), all of a period
after its rollout in one call (:func:`finish_acquire`), and, for the env, the reward
filter's step (:func:`statespace_step`); :func:`sosfilt_axis1` and :func:`lfilter_axis1`
are scipy's filters on the chain's layout ``(copies, samples, channels)``. The kernels
write into arrays they are given (returning an array from a kernel costs about 0.6 us,
more than most of their arithmetic); a call's cost is mostly its arguments' unboxing,
about 0.08 us each.

Same bits: each is written operation for operation as the numpy and scipy code it
replaces (``sosfilt``: ``scipy/signal/_sosfilt.pyx``; ``lfilter``: the direct form II
transposed of ``scipy/signal/_lfilter.c``, coefficients divided by ``a[0]`` first; the
reductions in numpy's order: ``np.add.reduce`` over a non-last axis adds in order, over
a last axis pairwise), and numba, without ``fastmath``, neither reorders nor fuses
floating-point operations (no FMA). The stack-force products are BLAS calls (with FMA)
in numpy and in :func:`finish_acquire` (numba's ``np.dot``, scipy's BLAS): used only
where :func:`dot_matches` finds numpy's bits. The users check on a test block that a kernel
returns exactly what the code it replaces returns, and fall back on that code if not
(:mod:`cvip_sim.sim.batch_chain`'s ``_probe``, :class:`envs.task.JFilter`);
``tests/test_envs_fast_path.py`` compares whole trajectories.

numba is an optional dependency (``pip install cvip-sim[fast]``); without it
:data:`AVAILABLE` is False, the kernels are None and :class:`cvip_sim.sim.batch.PlantBatch`
runs its reference path (the per-substep loop, scipy's filters: the same numbers,
slower; with numpy forms of these kernels the period's bookkeeping cost as much as the
rollout saved, measured).
"""

from __future__ import annotations

import numpy as np

try:  # optional: the chain falls back on scipy's kernels
    import numba
except ImportError:  # pragma: no cover - exercised where numba is not installed
    numba = None

__all__ = [
    "AVAILABLE",
    "acquire_period",
    "acquire_physical",
    "dot",
    "dot_matches",
    "finish_acquire",
    "finish_period",
    "lfilter_axis1",
    "period_tail",
    "reconstruct_period",
    "sosfilt_axis1",
    "statespace_step",
]

#: True when numba is importable (then the kernels below are compiled).
AVAILABLE = numba is not None


def _sosfilt_axis1(sos, x, zi):
    """``sosfilt`` along axis 1 of ``x`` (m, L, p) with state ``zi`` (k, m, 2, p)."""
    m, length, p = x.shape
    k = sos.shape[0]
    y = np.empty_like(x)
    zf = zi.copy()
    for i in range(m):
        for c in range(p):
            for n in range(length):
                x_cur = x[i, n, c]
                for s in range(k):
                    x_new = sos[s, 0] * x_cur + zf[s, i, 0, c]
                    zf[s, i, 0, c] = sos[s, 1] * x_cur - sos[s, 4] * x_new + zf[s, i, 1, c]
                    zf[s, i, 1, c] = sos[s, 2] * x_cur - sos[s, 5] * x_new
                    x_cur = x_new
                y[i, n, c] = x_cur
    return y, zf


def _lfilter_axis1(b, a, x, axis, zi):
    """``lfilter(b, a, x, axis=1, zi=zi)`` for ``x`` (m, L, c), ``zi`` (m, len(b) - 1, c)."""
    a0 = a[0]
    bn = b / a0
    an = a / a0
    m, length, p = x.shape
    nb = bn.size
    y = np.empty_like(x)
    zf = zi.copy()
    for i in range(m):
        for c in range(p):
            for k in range(length):
                xn = x[i, k, c]
                if nb > 1:
                    yn = zf[i, 0, c] + bn[0] * xn
                    for j in range(nb - 2):
                        zf[i, j, c] = zf[i, j + 1, c] + xn * bn[j + 1] - yn * an[j + 1]
                    zf[i, nb - 2, c] = xn * bn[nb - 1] - yn * an[nb - 1]
                else:
                    yn = xn * bn[0]
                y[i, k, c] = yn
    return y, zf


def _period_tail(ext, sens, acc_lo, acc_hi, tr_lo, tr_hi, rest, truth_q):
    """The sensors of one control period from its physics steps' raw sensors, in place.

    For one physics step per converter sample. ``sens`` (n, R, ns) holds the raw
    sensors at the converter samples ``kR + 1 .. (k + 1)R`` (each under its ctrl),
    ``ext[:, 0]`` those at ``kR``. Writes ``ext[:, 1:]``: the raw sensors with the triad
    columns ``acc_lo:acc_hi`` as the mean of the steps either side, ``(s_n + s_{n-1}) /
    2``, and the truth columns ``tr_lo:tr_hi`` of the last row as the truth at
    ``t_{k+1}`` (the sums of :func:`cvip_sim.sim.truth.truth_moments`, added in the same
    order, and :func:`~cvip_sim.sim.truth.truth_from_moments`, with ``truth_q`` the
    ``Q`` of the period before, updated); then ``ext[:, 0]`` = the raw ``sens[:, -1]``
    for the next period. The IEEE operations of
    :meth:`cvip_sim.sim.batch.PlantBatch.simulate`'s loop path, so the same bits.
    """
    n, r, ns = sens.shape
    c = tr_hi - tr_lo
    for b in range(n):
        for i in range(r):
            for j in range(ns):
                ext[b, i + 1, j] = sens[b, i, j]
            for j in range(acc_lo, acc_hi):
                prev = ext[b, 0, j] if i == 0 else sens[b, i - 1, j]
                ext[b, i + 1, j] = (sens[b, i, j] + prev) * 0.5
        for j in range(c):
            col = tr_lo + j
            dev = ext[b, 0, col] - rest[j]
            p = dev
            q = dev * 0.0
            for i in range(1, r):
                dev = sens[b, i - 1, col] - rest[j]
                p = p + dev
                q = q + dev * float(i)
            ext[b, r, col] = rest[j] + ((truth_q[b, j] + r * p) - q) / (r * r)
            truth_q[b, j] = q
        for j in range(ns):
            ext[b, 0, j] = sens[b, r - 1, j]


def _finish_period(
    out, state, qpos, qvel, sim_time, k, rate, qpos_eq, max_excursion, w, w_prev, truth_index,
    stack_eq, ext, sens, acc_lo, acc_hi, tr_lo, tr_hi, rest, truth_q, truth, peak, diverged,
    force_cols, sub,
):  # fmt: skip
    """The bookkeeping of a period on :class:`cvip_sim.sim.batch.PlantBatch`'s lead path.

    After the period's rollout (states ``out`` (n, R, nstate), raw sensors ``sens``):
    the next rollout's start ``state`` (``out[:, -1]``), the state at ``t_{k+1}``
    (``qpos``, ``qvel``, ``sim_time`` from ``out[:, -2]``), ``k += 1``, the sensors of
    the period (:func:`period_tail` on ``ext``), ``w_prev`` = the period's last
    converter sample. Writes ``truth`` (n, nt): the truth columns ``truth_index`` of
    the last row (the last three, the stack lengths, minus ``stack_eq``), ``peak`` (n,
    nu): the peak ``|w|`` per actuator (NaN propagating, as ``np.max``), ``diverged``
    (n,): NaN or ``|qpos - qpos_eq| > max_excursion``, or a clock off ``k / rate`` by more
    than 1e-6 s per s, as :meth:`~cvip_sim.sim.batch.PlantBatch.read` forms them; and
    ``sub`` (n R, len(force_cols)): the period's sensor columns ``force_cols`` (the
    stack-force map's, gathered for its product; none when empty).
    """
    n, r, nstate = out.shape
    nq = qpos.shape[1]
    nv = qvel.shape[1]
    nu = w.shape[2]
    for b in range(n):
        for j in range(nstate):
            state[b, j] = out[b, r - 1, j]
        for j in range(nq):
            qpos[b, j] = out[b, r - 2, 1 + j]
        for j in range(nv):
            qvel[b, j] = out[b, r - 2, 1 + nq + j]
        sim_time[b] = out[b, r - 2, 0]
        k[b] += 1
    period_tail(ext, sens, acc_lo, acc_hi, tr_lo, tr_hi, rest, truth_q)  # the compiled one
    nt = truth_index.size
    nf = force_cols.size
    for b in range(n):
        for i in range(r):
            for j in range(nf):
                sub[b * r + i, j] = ext[b, 1 + i, force_cols[j]]
        runaway = False
        for j in range(nq):
            if not abs(qpos[b, j] - qpos_eq[j]) <= max_excursion:
                runaway = True
        expected = k[b] / rate
        diverged[b] = runaway or abs(sim_time[b] - expected) > 1e-6 * max(1.0, expected)
        for j in range(nt):
            truth[b, j] = ext[b, r, truth_index[j]]
        for j in range(nt - 3, nt):
            truth[b, j] = truth[b, j] - stack_eq[j - nt + 3]
        for c in range(nu):
            m = abs(w[b, 0, c])
            for i in range(1, r):
                v = abs(w[b, i, c])
                if v > m or v != v:
                    m = v
            peak[b, c] = m
            w_prev[b, c] = w[b, r - 1, c]


def _acquire_period(
    g, gain, hp_lo, hp_hi, hp_b, hp_a, hp_zi, asos, azi, noise, noise_row, sigma, has_noise,
    adc, limit, lim_min, clipped, quant, lsb, dsos, dzi, y,
):  # fmt: skip
    """The AD side of one block (n, m, p), in place on ``g``; the readings into ``y`` (n, p).

    :meth:`cvip_sim.sim.batch_chain.BatchAcquisition.process` in one pass per stage
    group, operation for operation: gain; the charge amplifier's high-pass on channels
    ``hp_lo:hp_hi`` (``lfilter``'s recursion, state ``hp_zi`` (n, nb - 1, hp_hi -
    hp_lo)); the analogue sections ``asos`` (state ``azi`` (k, n, 2, p), none when
    k = 0); the noise ``noise * sigma``; then, where the block's max or min passes
    ``lim_min`` (NaN nowhere), the ADC range ``limit`` with clips counted in
    ``clipped``; quantisation to ``lsb``; the digital sections ``dsos`` (state ``dzi``),
    whose last output is the reading. Copy ``b``'s noise is the rows ``noise_row[b] ..
    noise_row[b] + m - 1`` of ``noise[b]`` (its generator's next draws; ``noise_row[b]``
    advances by ``m``).
    """
    n, m, p = g.shape
    nb = hp_b.size
    bn = hp_b / hp_a[0]
    an = hp_a / hp_a[0]
    ka = asos.shape[0]
    kd = dsos.shape[0]
    mx = -np.inf
    mn = np.inf
    nan = False
    for b in range(n):
        for c in range(p):
            for k in range(m):
                v = g[b, k, c] * gain[c]
                if hp_lo <= c < hp_hi:
                    h = c - hp_lo
                    yn = hp_zi[b, 0, h] + bn[0] * v
                    for j in range(nb - 2):
                        hp_zi[b, j, h] = hp_zi[b, j + 1, h] + v * bn[j + 1] - yn * an[j + 1]
                    hp_zi[b, nb - 2, h] = v * bn[nb - 1] - yn * an[nb - 1]
                    v = yn
                for s in range(ka):
                    v_new = asos[s, 0] * v + azi[s, b, 0, c]
                    azi[s, b, 0, c] = asos[s, 1] * v - asos[s, 4] * v_new + azi[s, b, 1, c]
                    azi[s, b, 1, c] = asos[s, 2] * v - asos[s, 5] * v_new
                    v = v_new
                if has_noise:
                    v = v + noise[b, noise_row[b] + k, c] * sigma[c]
                if v != v:
                    nan = True
                mx = max(mx, v)
                mn = min(mn, v)
                g[b, k, c] = v
    # numpy's max / min of the whole block, all copies (NaN propagates: then no clip).
    clip = adc and not nan and (mx > lim_min or mn < -lim_min)
    for b in range(n):
        for c in range(p):
            for k in range(m):
                v = g[b, k, c]
                if clip and abs(v) > limit[c]:
                    clipped[b, c] += 1
                    v = limit[c] if v > 0 else -limit[c]
                if quant:
                    v = np.rint(v / lsb[c]) * lsb[c]
                for s in range(kd):
                    v_new = dsos[s, 0] * v + dzi[s, b, 0, c]
                    dzi[s, b, 0, c] = dsos[s, 1] * v - dsos[s, 4] * v_new + dzi[s, b, 1, c]
                    dzi[s, b, 1, c] = dsos[s, 2] * v - dsos[s, 5] * v_new
                    v = v_new
                y[b, c] = v
        if has_noise:
            noise_row[b] += m


def _acquire_physical(
    ext, forces, coupling, offset, acc_index, x, gain, hp_lo, hp_hi, hp_b, hp_a, hp_zi, asos,
    azi, noise, noise_row, sigma, has_noise, adc, limit, lim_min, clipped, quant, lsb, dsos,
    dzi, y,
):  # fmt: skip
    """The AD side of the period from its sensors: the physical values, then
    :func:`acquire_period`.

    ``x`` (n, R, 3 + len(acc_index)) gets what the plant's ``_physical`` forms from the
    sensors ``ext[:, 1:]`` (see :func:`finish_period`): the stack forces ``(forces +
    coupling) + offset`` (the rows of the two products of the stack-force map, on the
    gathered sensor columns and on the converter samples, added as ``_physical`` adds
    them), then the triad columns ``acc_index``; then the AD side runs in place on it.
    """
    n, r = x.shape[:2]
    na = acc_index.size
    for b in range(n):
        for i in range(r):
            row = b * r + i
            for j in range(3):
                x[b, i, j] = (forces[row, j] + coupling[row, j]) + offset[j]
            for j in range(na):
                x[b, i, 3 + j] = ext[b, 1 + i, acc_index[j]]
    acquire_period(
        x, gain, hp_lo, hp_hi, hp_b, hp_a, hp_zi, asos, azi, noise, noise_row, sigma,
        has_noise, adc, limit, lim_min, clipped, quant, lsb, dsos, dzi, y,
    )  # fmt: skip


def _dot(a, b):
    """``a @ b`` through numba's BLAS binding (scipy's BLAS); used only where it gives
    numpy's bits (checked on the shapes in use: :func:`dot_matches`)."""
    return np.dot(a, b)


def _finish_acquire(
    out, state, qpos, qvel, sim_time, k, rate, qpos_eq, max_excursion, w, w_prev, truth_index,
    stack_eq, ext, sens, acc_lo, acc_hi, tr_lo, tr_hi, rest, truth_q, truth, peak, diverged,
    force_cols, sub, js, jc, offset, acc_index, x, gain, hp_lo, hp_hi, hp_b, hp_a, hp_zi, asos,
    azi, noise, noise_row, sigma, has_noise, adc, limit, lim_min, clipped, quant, lsb, dsos,
    dzi, y,
):  # fmt: skip
    """All of a lead-path period after its rollout in one call: :func:`finish_period`, the
    plant's two stack-force products (``sub @ js``, ``w @ jc``, as numpy's ``matmul``
    forms them where :func:`dot_matches`), :func:`acquire_physical`."""
    finish_period(
        out, state, qpos, qvel, sim_time, k, rate, qpos_eq, max_excursion, w, w_prev,
        truth_index, stack_eq, ext, sens, acc_lo, acc_hi, tr_lo, tr_hi, rest, truth_q, truth,
        peak, diverged, force_cols, sub,
    )  # fmt: skip
    n, r, nu = w.shape
    forces = np.dot(sub, js)
    coupling = np.dot(w.reshape((n * r, nu)), jc)
    acquire_physical(
        ext, forces, coupling, offset, acc_index, x, gain, hp_lo, hp_hi, hp_b, hp_a, hp_zi,
        asos, azi, noise, noise_row, sigma, has_noise, adc, limit, lim_min, clipped, quant,
        lsb, dsos, dzi, y,
    )  # fmt: skip


def dot_matches(*pairs: tuple[np.ndarray, np.ndarray]) -> bool:
    """True when the compiled ``a @ b`` equals numpy's bit for bit on each ``(a, b)``.

    The kernels' BLAS (scipy's, through numba) and numpy's may be different builds; the
    products of :func:`finish_acquire` are used only where they agree on random blocks of
    the shapes in use (else the products stay in numpy).
    """
    if not AVAILABLE:
        return False
    rng = np.random.default_rng(0)
    for a_shape, b in pairs:
        for scale in (1e-6, 1.0, 1e6):
            a = rng.standard_normal(a_shape) * scale
            bb = np.ascontiguousarray(b)
            if not np.array_equal(dot(a, bb), a @ bb):
                return False
    return True


def _reconstruct_period(u, ext, taps, gather, sos, zi, w):
    """The DA side of one period: :meth:`cvip_sim.sim.batch_chain.BatchReconstruction.process`.

    ``ext`` (n, kr + R, nu) holds the held command's history (updated), ``taps`` (L,)
    the FIR read through ``gather`` (L, R) and summed in tap order (``np.add.reduce``'s
    order); then the sections ``sos`` (state ``zi`` (k, n, 2, nu), none when k = 0).
    Writes ``w`` (n, R, nu).
    """
    n, rows, nu = ext.shape
    ntap, r = gather.shape
    kr = rows - r
    ks = sos.shape[0]
    for b in range(n):
        for j in range(kr):
            for c in range(nu):
                ext[b, j, c] = ext[b, j + r, c]
        for j in range(kr, rows):
            for c in range(nu):
                ext[b, j, c] = u[b, c]
        for c in range(nu):
            for j in range(r):
                v = taps[0] * ext[b, gather[0, j], c]
                for i in range(1, ntap):
                    v = v + taps[i] * ext[b, gather[i, j], c]
                for s in range(ks):
                    v_new = sos[s, 0] * v + zi[s, b, 0, c]
                    zi[s, b, 0, c] = sos[s, 1] * v - sos[s, 4] * v_new + zi[s, b, 1, c]
                    zi[s, b, 1, c] = sos[s, 2] * v - sos[s, 5] * v_new
                    v = v_new
                w[b, j, c] = v


def _pairwise_sum(a, lo, n):
    """numpy's sum of a contiguous run ``a[lo:lo + n]``, ``n <= 128`` (``np.add.reduce`` on
    a last axis): below 8 terms in order from 0, else 8 interleaved partial sums combined
    as a tree, then the rest in order. (numpy splits longer runs in halves first.)"""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


def _statespace_step(m, xa, u, nx, p):
    """One step of ``[e; x'] = m [x; u]`` for each row of ``xa`` (n, nx + nu) = ``[x, u]``,
    ``nx + nu <= 128``.

    :class:`envs.task.JFilter`'s step: the products ``m[i, j] xa[j]`` summed as
    ``np.add.reduce`` over the last axis sums them; ``xa`` takes ``u`` then ``x'``.
    Returns ``e`` (n, p).
    """
    n, cols = xa.shape
    rows = m.shape[0]
    nu = cols - nx
    e = np.empty((n, p))
    prod = np.empty(cols)
    out = np.empty(rows)
    for b in range(n):
        for j in range(nu):
            xa[b, nx + j] = u[b, j]
        for i in range(rows):
            for j in range(cols):
                prod[j] = m[i, j] * xa[b, j]
            out[i] = _pairwise_sum(prod, 0, cols)
        for i in range(p):
            e[b, i] = out[i]
        for i in range(nx):
            xa[b, i] = out[p + i]
    return e


if AVAILABLE:
    sosfilt_axis1 = numba.njit(cache=True, nogil=True)(_sosfilt_axis1)
    lfilter_axis1 = numba.njit(cache=True, nogil=True)(_lfilter_axis1)
    period_tail = numba.njit(cache=True, nogil=True)(_period_tail)
    finish_period = numba.njit(cache=True, nogil=True)(_finish_period)
    acquire_period = numba.njit(cache=True, nogil=True)(_acquire_period)
    acquire_physical = numba.njit(cache=True, nogil=True)(_acquire_physical)
    dot = numba.njit(cache=True, nogil=True)(_dot)
    finish_acquire = numba.njit(cache=True, nogil=True)(_finish_acquire)
    reconstruct_period = numba.njit(cache=True, nogil=True)(_reconstruct_period)
    _pairwise_sum = numba.njit(cache=True, nogil=True)(_pairwise_sum)
    statespace_step = numba.njit(cache=True, nogil=True)(_statespace_step)
else:  # pragma: no cover - where numba is not installed
    sosfilt_axis1 = lfilter_axis1 = period_tail = finish_period = None
    acquire_period = acquire_physical = reconstruct_period = statespace_step = None
    dot = finish_acquire = None
