"""The drive's quintic spline as Taylor pieces (plant.drive.quintic_taylor): its compiled
evaluation at the knots gives scipy's numbers bit for bit."""

import math

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from plant.drive import _quintic_interpolant, quintic_taylor


def _scipy_taylor(data: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """The Taylor pieces from scipy's own evaluation, one call per derivative order."""
    spline = make_interp_spline(np.arange(data.shape[1]) / fs, data, k=5, axis=1)
    breaks = np.unique(spline.t[5:-5])
    coef = np.empty((breaks.size - 1, data.shape[0], 6))
    for m in range(6):
        coef[:, :, m] = (spline(breaks[:-1], nu=m) / math.factorial(m)).T
    return breaks, coef


@pytest.mark.parametrize("n_ch, n, fs", [(4, 6, 1024.0), (4, 7, 100.0), (1, 11, 409.6),
                                         (4, 3001, 1024.0), (2, 2048, 3000.0)])
def test_taylor_pieces_are_scipys_bit_for_bit(n_ch, n, fs):
    rng = np.random.default_rng(n)
    data = np.cumsum(rng.standard_normal((n_ch, n)), axis=1) * 1e-3
    data[0, n // 2] = 0.0                       # zeros and a step among the samples
    if n > 20:
        data[-1, 10:] += 0.05
    breaks, coef = quintic_taylor(data, fs)
    want_b, want_c = _scipy_taylor(data, fs)
    assert np.array_equal(breaks, want_b)
    assert coef.shape == want_c.shape
    assert np.array_equal(coef.view(np.int64), want_c.view(np.int64))   # signed zeros too


@pytest.mark.parametrize("n, fs", [(6, 1024.0), (13, 50.0), (4097, 1024.0)])
def test_interpolant_is_make_interp_splines_bit_for_bit(n, fs):
    data = np.random.default_rng(n).standard_normal((4, n)) * 1e-2
    t, c = _quintic_interpolant(data, fs)
    spline = make_interp_spline(np.arange(n) / fs, data, k=5, axis=1)
    assert np.array_equal(t, spline.t)
    assert c.shape == spline.c.shape
    assert np.array_equal(c.view(np.int64), spline.c.view(np.int64))
