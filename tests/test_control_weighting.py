"""The default objective weighting J (band emphasis 10-40 Hz with a floor)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg

from cvip_sim.control.statespace import freqresp, is_stable
from cvip_sim.control.weighting import band_weighting

DT = 1e-3


def test_band_weighting_shape_and_names():
    j = band_weighting(["poi_az", "poi_rx"], DT)
    assert list(j.input_labels) == ["poi_az", "poi_rx"]
    assert list(j.output_labels) == ["J:poi_az", "J:poi_rx"]
    assert is_stable(j)
    g = np.abs(freqresp(j, [20.0, 10.0, 40.0, 0.0, 499.0]))[:, 0, 0]
    assert g[0] == pytest.approx(1.0, abs=1e-9)  # unit gain at sqrt(10 * 40) Hz
    # band edges at -3 dB of the band-pass term (floor included: within 0.1 dB)
    assert np.all(np.abs(20 * np.log10(g[1:3]) + 3.0) < 0.1)
    assert g[3] == pytest.approx(0.01, rel=1e-6) and g[4] < 0.02
    off = np.abs(freqresp(j, [20.0]))[0]
    assert off[0, 1] == 0 and off[1, 0] == 0


def test_band_weighting_has_no_zeros_on_the_unit_circle():
    j = band_weighting(["a"], DT)
    M = np.block([[j.A, j.B], [j.C, j.D]])
    N = linalg.block_diag(np.eye(j.nstates), 0.0)
    zeros = linalg.eigvals(M, N)
    zeros = zeros[np.isfinite(zeros)]
    # the floor puts a real zero near z = 1 (at s = -f w0^2 / wb), but strictly inside
    assert np.all(np.abs(zeros) < 1.0 - 1e-4)
    f = np.linspace(0, 500, 2001)
    assert np.min(np.abs(freqresp(j, f))) >= 0.01 - 1e-9


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"low_hz": 50.0, "high_hz": 40.0}, "low_hz"),
        ({"high_hz": 600.0}, "Nyquist"),
        ({"floor": 1.0}, "floor"),
        ({"floor": -0.1}, "floor"),
    ],
)
def test_band_weighting_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        band_weighting(["a"], DT, **kwargs)


def test_band_weighting_rejects_bad_names_and_dt():
    with pytest.raises(ValueError, match="names"):
        band_weighting("poi_az", DT)
    with pytest.raises(ValueError, match="repeated"):
        band_weighting(["a", "a"], DT)
    with pytest.raises(ValueError, match="dt"):
        band_weighting(["a"], 0.0)
