"""The ground truth of a control period from its physics steps (see :mod:`cvip_sim.sim.plant`).

Every path (:meth:`~cvip_sim.sim.plant.Plant.run`, :class:`~cvip_sim.sim.batch.PlantBatch`)
forms the 6-DOF truth at ``t_k`` as the triangular mean of the step readings of the two
periods before it, through these two functions, so they agree bit for bit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["truth_from_moments", "truth_moments"]

_FEW_VALUES = 256


def truth_moments(steps: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-period sums of the ground-truth readings of the physics steps.

    Parameters
    ----------
    steps : ndarray, shape (m, L, c)
        The readings ``s_{kL + i}`` of the ``L = R S`` physics steps of ``m`` control
        periods (the state before step ``kL + i`` under its ctrl).
    rest : ndarray, shape (c,)
        The equilibrium's reading (removed first: the sums hold small deviations).

    Returns
    -------
    P, Q : ndarray, shape (m, c)
        ``P_k = sum_i (s_{kL+i} - rest)``, ``Q_k = sum_i i (s_{kL+i} - rest)``.

    Notes
    -----
    Every path (:meth:`Plant.run`, :class:`cvip_sim.sim.batch.PlantBatch`) forms the truth
    from these and :func:`truth_from_moments`, so they agree bit for bit: a cumulative sum
    adds the ``L`` rows strictly in order whatever the array's shape (``np.sum`` switches
    between sequential and pairwise order with the layout: measured, the paths then
    differed by 1 ulp). Both branches below do the same IEEE operations in the same order
    (``P = ((d_0 + d_1) + d_2) + ..``, ``Q = ((0 d_0 + 1 d_1) + 2 d_2) + ..``), so the
    choice between them, made for speed, does not change a bit. Columns are independent:
    their order does not matter.
    """
    m, n, c = steps.shape
    if m * c <= _FEW_VALUES:
        # A period of a few copies (PlantBatch): both sums in one cumulative pass over
        # [dev, i dev], the fewest numpy calls.
        both = np.empty((m, n, 2 * c))
        dev = np.subtract(steps, rest, out=both[:, :, :c])
        np.multiply(dev, np.arange(n, dtype=float)[:, None], out=both[:, :, c:])
        sums = np.add.accumulate(both, axis=1)[:, -1]
        return sums[:, :c], sums[:, c:]
    # Many periods (Plant.run's chunks; ``steps`` may be a strided view): the same
    # additions in the same order, row by row, 3x faster than accumulating along axis 1.
    dev = steps - rest
    p = dev[:, 0].copy()
    q = dev[:, 0] * 0.0
    for i in range(1, n):
        p += dev[:, i]
        q += dev[:, i] * float(i)
    return p, q


def truth_from_moments(
    q_prev: np.ndarray, p: np.ndarray, q: np.ndarray, rest: np.ndarray, steps: int
) -> np.ndarray:
    """The truth at the end of period ``k`` from :func:`truth_moments` of periods k-1, k.

    ``rest + (Q_{k-1} + L P_k - Q_k) / L^2``: the triangular mean of the ``2L - 1``
    physics steps ``s_{(k-1)L+1} .. s_{kL+L-1}`` (weight ``i`` for step ``i`` of period
    ``k - 1``, ``L - i`` for step ``i`` of period ``k``), i.e. the difference of the two
    periods' mean velocities over ``T`` (see the module's "Ground truth").
    """
    return rest + ((q_prev + steps * p) - q) / (steps * steps)
