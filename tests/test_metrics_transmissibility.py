"""Exact transmissibility of a linear model, its fast frequency response, and H1 rank limits."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy import signal

from cvip_sim.control.metrics import transmissibility

DT = 1e-3


def _random_stable(n: int, m: int, p: int, seed: int) -> control.StateSpace:
    rng = np.random.default_rng(seed)
    # Light modes at scattered frequencies, in a badly scaled basis (as an IMC design).
    blocks = []
    for f, zeta in zip(rng.uniform(5, 300, n // 2), rng.uniform(0.002, 0.05, n // 2), strict=True):
        r, th = np.exp(-zeta * 2 * np.pi * f * DT), 2 * np.pi * f * DT * np.sqrt(1 - zeta**2)
        blocks.append(r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
    a = np.zeros((n, n))
    for k, blk in enumerate(blocks):
        a[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = blk
    t = np.diag(10.0 ** rng.uniform(-3, 3, n)) @ np.linalg.qr(rng.standard_normal((n, n)))[0]
    a = t @ a @ np.linalg.inv(t)
    b = t @ rng.standard_normal((n, m))
    c = rng.standard_normal((p, n)) @ np.linalg.inv(t)
    d = 0.1 * rng.standard_normal((p, m))
    return control.ss(
        a,
        b,
        c,
        d,
        DT,
        inputs=[f"w{i}" for i in range(m)],
        outputs=[f"o{i}" for i in range(p)],
    )


def test_frequency_response_equals_the_resolvent_formula_on_named_ports():
    sys = _random_stable(12, 3, 4, seed=0)
    f = np.array([0.0, 1.0, 16.0, 123.4, 499.0])
    g = transmissibility.frequency_response(sys, f, inputs=["w2", "w0"], outputs=["o3", "o1"])
    a, b, c, d = (np.asarray(x) for x in (sys.A, sys.B, sys.C, sys.D))
    for k, fk in enumerate(f):
        z = np.exp(2j * np.pi * fk * DT)
        full = c @ np.linalg.solve(z * np.eye(12) - a, b) + d
        np.testing.assert_allclose(g[k], full[np.ix_([3, 1], [2, 0])], rtol=1e-8, atol=1e-10)
    with pytest.raises(KeyError, match="w9"):
        transmissibility.frequency_response(sys, f, inputs=["w9"])
    with pytest.raises(ValueError, match="freqs_hz"):
        transmissibility.frequency_response(sys, [600.0])


def _base_and_payload() -> control.StateSpace:
    """Two sources w drive a 3-channel base x; the payload y follows x through modes."""
    base = _random_stable(8, 2, 3, seed=2)
    iso = _random_stable(10, 3, 2, seed=3)
    # y = iso(x) with x = base(w): series connection, outputs [x; y].
    both = control.interconnect(
        [
            control.ss(
                base.A, base.B, base.C, base.D, DT, inputs=["w0", "w1"], outputs=["x0", "x1", "x2"]
            ),
            control.ss(
                iso.A, iso.B, iso.C, iso.D, DT, inputs=["x0", "x1", "x2"], outputs=["y0", "y1"]
            ),
        ],
        inputs=["w0", "w1"],
        outputs=["x0", "x1", "x2", "y0", "y1"],
    )
    return control.ss(
        both.A,
        both.B,
        both.C,
        both.D,
        DT,
        inputs=["w0", "w1"],
        outputs=["x0", "x1", "x2", "y0", "y1"],
    )


def test_exact_transmissibility_is_the_minimum_norm_solution_in_scaled_channels():
    sys = _base_and_payload()
    f = np.linspace(1.0, 200.0, 40)
    scale = np.array([1.0, 30.0, 0.2])
    kw = {"inputs": ["w0", "w1"], "x_outputs": ["x0", "x1", "x2"], "y_outputs": ["y0", "y1"]}
    t = transmissibility.transmissibility_exact(sys, f, x_scale=scale, **kw)
    g = transmissibility.frequency_response(sys, f, inputs=["w0", "w1"])
    gx, gy = g[:, :3], g[:, 3:]
    # It explains the response to every excitation ...
    np.testing.assert_allclose(t.h @ gx, gy, rtol=1e-8, atol=1e-10 * np.abs(gy).max())
    # ... and, in channels divided by the scale, has no part outside the excited subspace.
    for k in range(f.size):
        gs = gx[k] / scale[:, None]
        proj = gs @ np.linalg.pinv(gs)
        h_s = t.h[k] * scale
        np.testing.assert_allclose(h_s @ (np.eye(3) - proj), 0.0, atol=1e-9 * np.abs(h_s).max())
    assert np.all(t.rank == 2) and np.all(t.coherence == 1.0)
    # Another scale gives another (equally valid) solution: the scale is part of the answer.
    other = transmissibility.transmissibility_exact(sys, f, **kw)
    assert np.max(np.abs(other.h - t.h)) > 1e-3 * np.abs(t.h).max()
    with pytest.raises(ValueError, match="x_scale"):
        transmissibility.transmissibility_exact(sys, f, x_scale=[1.0, 0.0, 1.0], **kw)


def test_h1_converges_to_the_exact_value_only_with_the_source_count_as_rank():
    sys = _base_and_payload()
    a, b, c, d = (np.asarray(x) for x in (sys.A, sys.B, sys.C, sys.D))
    rng = np.random.default_rng(7)
    w = rng.standard_normal((40_000, 2))
    out = signal.dlsim((a, b, c, d, DT), w)[1]
    x, y = out[:, :3], out[:, 3:]
    scale = np.sqrt(np.mean((x - x.mean(axis=0)) ** 2, axis=0))
    h1 = transmissibility.transmissibility_h1(x, y, 1.0 / DT, nperseg=1024, max_rank=2)
    sel = (h1.freqs > 2) & (h1.freqs < 400)
    exact = transmissibility.transmissibility_exact(
        sys,
        h1.freqs[sel],
        inputs=["w0", "w1"],
        x_outputs=["x0", "x1", "x2"],
        y_outputs=["y0", "y1"],
        x_scale=scale,
    )
    err = np.abs(h1.h[sel] - exact.h) / np.abs(exact.h).max(axis=0)
    assert np.median(err) < 0.05
    assert np.all(h1.rank == 2)
    # rcond alone keeps the leakage directions of a finite record and is far off.
    loose = transmissibility.transmissibility_h1(x, y, 1.0 / DT, nperseg=1024, rcond=1e-9)
    err_loose = np.abs(loose.h[sel] - exact.h) / np.abs(exact.h).max(axis=0)
    assert np.median(err_loose) > 5 * np.median(err)
    with pytest.raises(ValueError, match="max_rank"):
        transmissibility.transmissibility_h1(x, y, 1.0 / DT, nperseg=1024, max_rank=4)
