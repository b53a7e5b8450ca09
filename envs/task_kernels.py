"""The isolation task's per-step arithmetic in one compiled call (optional: numba).

After the physics, a step of :class:`envs.isolation.IsolationEnv` (or of every copy of
:class:`envs.vector.IsolationVectorEnv`) forms the POI acceleration, the ``J`` filter's
step, the reward terms, the stroke check and the ``info`` arrays: in numpy some twenty
calls on arrays of a few numbers, each costing more in call overhead than in arithmetic.
:func:`task_step` does them in one call, operation for operation as
:meth:`envs.core.IsolationCore.evaluate` (the numpy form, which runs where numba is
not installed or a check below fails), so with the same bits:

- ``J``: :func:`cvip_sim.sim.chain_kernels.statespace_step` (numpy's pairwise sums), used
  where :class:`envs.task.JFilter` found it exact;
- ``||e||^2`` as ``np.einsum("ij,ij->i", e, e)`` sums it: two interleaved lanes (numpy's
  SIMD sum of products on the x86-64 baseline), then the lanes added; used only where
  :func:`sum_squares_matches` finds einsum's bits on random rows of the lengths in use
  (another numpy build may sum differently: then the numpy form runs).
"""

from __future__ import annotations

import numpy as np

from cvip_sim.sim import chain_kernels

__all__ = ["AVAILABLE", "fill_inputs", "sum_squares", "sum_squares_matches", "task_step"]

AVAILABLE = chain_kernels.AVAILABLE
numba = chain_kernels.numba


def _sum_squares(v, n):
    """``np.einsum("i,i->", v[:n], v[:n])`` for a row ``v``: two lanes, then their sum."""
    s0 = 0.0
    s1 = 0.0
    i = 0
    while i + 1 < n:
        s0 = s0 + v[i] * v[i]
        s1 = s1 + v[i + 1] * v[i + 1]
        i += 2
    if i < n:
        s0 = s0 + v[i] * v[i]
    return s0 + s1


def _sum_squares_rows(x):
    """:func:`sum_squares` of each row of ``x`` (n, m)."""
    n, m = x.shape
    out = np.empty(n)
    for b in range(n):
        out[b] = sum_squares(x[b], m)
    return out


def _fill_inputs(u, record, steps, max_steps, a, scale):
    """The plant inputs of a step: ``u[b] = [record[b, min(steps[b], max_steps - 1)],
    a[b] * scale]`` (the coil currents replayed, the piezo voltages)."""
    n = u.shape[0]
    for b in range(n):
        k = min(steps[b], max_steps - 1)
        for j in range(3):
            u[b, j] = record[b, k, j]
            u[b, 3 + j] = a[b, j] * scale[j]


def _task_step(
    poi_acc, cold_acc, stroke, poi_eq, cold_eq, jm, xa, inputs, nx, p, neg_inv_scale,
    ctrl_weight, a, u, ctrl_peak, stroke_limit, diverged, steps, max_steps, dt, vec, sat,
    scal, flags,
):  # fmt: skip
    """One task step of ``n`` copies after the physics (see the module docstring).

    Inputs: ``poi_acc``, ``cold_acc`` (n, 6) and ``stroke`` (n, 3) as
    :meth:`cvip_sim.sim.batch.PlantBatch.step_arrays` gives them; the ``J`` step
    ``jm``, its state ``xa`` (updated) and the POI columns ``inputs`` it takes; the checked
    actions ``a`` (n, 3) and the plant inputs ``u`` (n, 6); ``diverged`` (n,); ``steps``
    (n,) is incremented. Outputs: ``vec`` (n, 27) = ``poi_acc``, ``table_acc``,
    ``piezo_voltage``, ``disturbance``, ``piezo_stroke``, ``ctrl_peak`` (copies: the
    physics' arrays are its buffers); ``sat`` (n, 3) = ``|a| >= 1``; ``scal`` (5, n) =
    reward, ``reward_poi``, ``reward_ctrl``, ``poi_power``, ``time``; ``flags`` (4, n) =
    stroke violation, terminated, truncated, diverged.
    """
    n = poi_acc.shape[0]
    ni = inputs.size
    uj = np.empty((n, ni))
    per_copy = poi_eq.shape[0] > 1
    for b in range(n):
        e_b = b if per_copy else 0
        for j in range(6):
            vec[b, j] = poi_acc[b, j] - poi_eq[e_b, j]
        for j in range(ni):
            uj[b, j] = vec[b, inputs[j]]
    e = chain_kernels.statespace_step(jm, xa, uj, nx, p)
    for b in range(n):
        power = sum_squares(e[b], p)
        reward_poi = power * neg_inv_scale
        reward_ctrl = -ctrl_weight * sum_squares(a[b], 3) if ctrl_weight != 0.0 else 0.0
        scal[0, b] = reward_poi + reward_ctrl
        scal[1, b] = reward_poi
        scal[2, b] = reward_ctrl
        scal[3, b] = power
        steps[b] += 1
        scal[4, b] = steps[b] * dt
        e_b = b if per_copy else 0
        for j in range(6):
            vec[b, 6 + j] = cold_acc[b, j] - cold_eq[e_b, j]
        for j in range(3):
            vec[b, 12 + j] = u[b, 3 + j]
            vec[b, 15 + j] = u[b, j]
            vec[b, 18 + j] = stroke[b, j]
            sat[b, j] = abs(a[b, j]) >= 1.0
        for j in range(6):
            vec[b, 21 + j] = ctrl_peak[b, j]
        # max |stroke| > limit with numpy's NaN propagation: a NaN makes it False.
        peak = 0.0
        nan = False
        for j in range(3):
            s = abs(stroke[b, j])
            if s != s:
                nan = True
            elif s > peak:
                peak = s
        over = (not nan) and peak > stroke_limit
        flags[0, b] = over
        flags[1, b] = over or diverged[b]
        flags[2, b] = steps[b] >= max_steps
        flags[3, b] = diverged[b]


def sum_squares_matches(n: int, lengths: tuple[int, ...]) -> bool:
    """True when :func:`sum_squares` gives ``np.einsum("ij,ij->i", x, x)``'s bits on random
    ``(n, m)`` blocks for each ``m`` in ``lengths`` (magnitudes over twelve decades)."""
    if not AVAILABLE:
        return False
    rng = np.random.default_rng(0)
    for m in lengths:
        x = rng.standard_normal((max(n, 64), m)) * 10.0 ** rng.integers(-6, 6, (max(n, 64), 1))
        if not np.array_equal(sum_squares_rows(x), np.einsum("ij,ij->i", x, x)):
            return False
        x = x[:n]
        if not np.array_equal(sum_squares_rows(x), np.einsum("ij,ij->i", x, x)):
            return False
    return True


if AVAILABLE:
    sum_squares = numba.njit(cache=True, nogil=True)(_sum_squares)
    sum_squares_rows = numba.njit(cache=True, nogil=True)(_sum_squares_rows)
    task_step = numba.njit(cache=True, nogil=True)(_task_step)
    fill_inputs = numba.njit(cache=True, nogil=True)(_fill_inputs)
else:  # pragma: no cover - where numba is not installed
    sum_squares = sum_squares_rows = task_step = fill_inputs = None
