"""Random stable systems and roving campaigns for the ident tests (seeded, no global state)."""

import numpy as np

from ident.experiment import RovingExperiment


def random_stable(n, m, l, rng, radius=(0.5, 0.95)):
    """Random real (A, B, C, D), eigenvalues in the annulus ``radius``, seeded by rng."""
    blocks = []
    k = 0
    while k < n:
        r = rng.uniform(*radius)
        if n - k >= 2 and rng.random() < 0.7:
            th = rng.uniform(0.1, 3.0)
            blocks.append(r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
            k += 2
        else:
            blocks.append(np.array([[r * rng.choice([-1, 1])]]))
            k += 1
    a0 = np.zeros((n, n))
    i = 0
    for b in blocks:
        a0[i : i + len(b), i : i + len(b)] = b
        i += len(b)
    t = rng.standard_normal((n, n)) + 3 * np.eye(n)
    a = np.linalg.solve(t, a0 @ t)
    return a, rng.standard_normal((n, m)), rng.standard_normal((l, n)), rng.standard_normal((l, m))


def simulate(a, b, c, d, u, x0=None):
    x = np.zeros(a.shape[0]) if x0 is None else np.array(x0, dtype=float)
    y = np.empty((u.shape[0], c.shape[0]))
    for k in range(u.shape[0]):
        y[k] = c @ x + d @ u[k]
        x = a @ x + b @ u[k]
    return y


def markov(a, b, c, d, count=8):
    out = [d]
    ak_b = b
    for _ in range(count):
        out.append(c @ ak_b)
        ak_b = a @ ak_b
    return np.stack(out)


def campaign(n, m, l0, lj, n_exp, n_samples, rng, *, noise=0.0, system=None):
    """A roving campaign of a random (or given) system; returns ``(a, b, c, d), experiments``.

    ``c``/``d`` have ``l0 + J lj`` rows (all virtual outputs). Every experiment starts
    from its own random initial state; ``noise`` is white output noise relative to
    each channel's standard deviation.
    """
    lv = l0 + n_exp * lj
    a, b, c, d = random_stable(n, m, lv, rng) if system is None else system
    u = rng.standard_normal((n_samples, m))
    exps = []
    for j in range(n_exp):
        y = simulate(a, b, c, d, u, rng.standard_normal(a.shape[0]))
        rows = np.r_[0:l0, l0 + j * lj : l0 + (j + 1) * lj]
        yj = y[:, rows]
        yj = yj + noise * yj.std(axis=0) * rng.standard_normal(yj.shape)
        exps.append(RovingExperiment(u=u, y_ref=yj[:, :l0], y_rov=yj[:, l0:], position=j + 2))
    return (a, b, c, d), exps
