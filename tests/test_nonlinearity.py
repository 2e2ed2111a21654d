"""The specimen's nonlinearity as a study axis (issue 16): damper and air-spring blends in
plant.parameters (blended_damper, blended_spring, scaled_bus(damper_nonlinearity=,
spring_nonlinearity=))."""

import numpy as np
import pytest

from plant.parameters import (DAMPER_NONLINEARITY_MAX, DAMPER_REFERENCE_RMS_VELOCITY, ParameterError,
                              blended_damper, blended_spring, default_bus, equivalent_damping, scaled_bus)


@pytest.fixture(scope="module")
def bus():
    return default_bus()


def test_blend_one_is_the_shipped_table_exactly(bus):
    for v, f in ((bus.damper_v_front, bus.damper_f_front), (bus.damper_v_rear, bus.damper_f_rear)):
        assert np.array_equal(blended_damper(v, f, 1.0), f)
    for c, f in ((bus.spring_c_front, bus.spring_f_front), (bus.spring_c_rear, bus.spring_f_rear)):
        assert np.array_equal(blended_spring(c, f, 1.0), f)
    assert scaled_bus(bus, damper_nonlinearity=1.0, spring_nonlinearity=1.0) is bus


def test_linear_damper_is_linear_symmetric_and_of_the_same_energy(bus):
    v, f = np.asarray(bus.damper_v_front), np.asarray(bus.damper_f_front)
    lin = blended_damper(v, f, 0.0)
    slopes = lin[v != 0] / v[v != 0]
    # one slope everywhere (rounding only): linear through the origin, hence symmetric
    assert np.ptp(slopes) < 1e-9 * abs(slopes[0])
    assert np.allclose(lin, -lin[::-1], rtol=0, atol=1e-9)
    # same mean dissipated power as the table under the reference Gaussian velocity
    s = DAMPER_REFERENCE_RMS_VELOCITY
    vv = np.linspace(-6 * s, 6 * s, 20001)
    w = np.exp(-0.5 * (vv / s) ** 2)
    p_table = np.sum(w * np.interp(vv, v, f) * vv)
    p_lin = np.sum(w * np.interp(vv, v, lin) * vv)
    assert p_lin == pytest.approx(p_table, rel=1e-3)       # grid quadrature of the same integral
    # the equivalent lies between the compression and the rebound low-speed slopes
    c = equivalent_damping(v, f)
    assert 600 / 0.05 < c < 1200 / 0.05


def test_exaggerated_damper_is_more_asymmetric_and_keeps_the_odd_part(bus):
    v, f = np.asarray(bus.damper_v_rear), np.asarray(bus.damper_f_rear)
    i = int(np.flatnonzero(np.isclose(v, 0.1))[0])
    j = int(np.flatnonzero(np.isclose(v, -0.1))[0])
    ratios = []
    for b in (1.0, 1.5, 2.0, DAMPER_NONLINEARITY_MAX):
        t = blended_damper(v, f, b)
        assert np.allclose((t - t[::-1]) / 2, (f - f[::-1]) / 2)
        ratios.append(t[i] / -t[j])
    assert ratios[0] == pytest.approx(2.0)                  # the shipped rebound/compression ratio
    assert np.all(np.diff(ratios) > 0)


def test_linear_spring_keeps_the_ride_height_force_and_rate(bus):
    c, f = np.asarray(bus.spring_c_front), np.asarray(bus.spring_f_front)
    lin = blended_spring(c, f, 0.0)
    i = int(np.flatnonzero(c == 0)[0])
    assert lin[i] == f[i]
    k = np.diff(lin) / np.diff(c)
    assert np.ptp(k) < 1e-6 * k[0]
    assert k[0] == pytest.approx((f[i + 1] - f[i - 1]) / (c[i + 1] - c[i - 1]))
    half = blended_spring(c, f, 0.5)
    assert np.allclose(half, 0.5 * (lin + f))


def test_bad_factors_are_refused(bus):
    with pytest.raises(ParameterError, match="damper nonlinearity=3"):
        scaled_bus(bus, damper_nonlinearity=3.0)
    with pytest.raises(ParameterError, match="spring nonlinearity=1.2"):
        scaled_bus(bus, spring_nonlinearity=1.2)
    with pytest.raises(ParameterError, match="symmetric about 0"):
        blended_damper(np.array([-1.0, 0.0, 2.0]), np.array([-1.0, 0.0, 2.0]), 1.5)
    with pytest.raises(ParameterError, match="breakpoint at 0"):
        blended_spring(np.array([0.0, 1.0]), np.array([1.0, 2.0]), 0.5)


def test_linear_specimen_superposes_on_the_road():
    """The bus with linear dampers and springs is a linear system on the road (no lift-off at
    this amplitude): twice the road gives twice the response, to rounding; the shipped bus does
    not (its asymmetric dampers rectify)."""
    from plant.on_road import simulate_road

    rng = np.random.default_rng(3)
    fs = 512.0
    n = int(3 * fs)
    t = np.arange(n) / fs
    x = np.stack([np.convolve(rng.standard_normal(n), np.ones(16) / 16, mode="same") for _ in range(4)])
    x *= 0.001 / x.std() * np.sin(np.pi * t / t[-1]) ** 2           # 1 mm rms (no tyre lift-off at 2x), rest to rest
    lin = scaled_bus(default_bus(), damper_nonlinearity=0.0, spring_nonlinearity=0.0)

    def deviation(bus):
        r1 = simulate_road(x, fs=fs, bus=bus).outputs.data
        r2 = simulate_road(2 * x, fs=fs, bus=bus).outputs.data
        r0 = simulate_road(0 * x, fs=fs, bus=bus).outputs.data
        d1, d2 = r1 - r0, r2 - r0
        return np.max(np.abs(d2 - 2 * d1)) / np.max(np.abs(d2))

    assert deviation(lin) < 1e-9          # superposition to rounding (measured 1e-14)
    assert deviation(default_bus()) > 1e-2  # measured 0.05
