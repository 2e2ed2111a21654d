"""IRI (ASTM E1926): real measured profile vs. the authors' reference, analytic sinusoids, internals."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from plant.road import (
    IN_PER_MILE_PER_M_PER_KM,
    golden_car_gain,
    iri,
)
from plant.road._iri import _stroke_slope, _stroke_slope_loop
from rpc.io import read_profile

# The task's acceptance tolerance; our implementation actually agrees to < 5e-5 relative.
REL_TOL = 0.005


def _reference(research_data):
    path = research_data / "road_profiles" / "sorel_iri_profile_1_IRI_reference.csv"
    with path.open() as fh:
        rows = [r for r in csv.reader(line for line in fh if not line.startswith("#"))]
    head, body = rows[0], rows[1:]
    return [dict(zip(head, map(float, r))) for r in body]


@pytest.fixture
def sorel(research_data):
    return read_profile(research_data / "road_profiles" / "sorel_iri_profile_1.txt")


@pytest.mark.parametrize("seg", [20.0, 100.0, 540.0])
def test_segments_match_reference(sorel, research_data, seg):
    ref = [r for r in _reference(research_data) if r["segment_length_m"] == seg]
    res = sorel.iri(segment_length_m=seg)
    assert res.n_segments == len(ref)                 # trailing partial segment dropped
    np.testing.assert_allclose(res.segment_start_m, [r["start_m"] for r in ref])
    np.testing.assert_allclose(res.segment_end_m, [r["end_m"] for r in ref])
    np.testing.assert_allclose(res.segment_iri_m_per_km, [r["iri_sayers_m_per_km"] for r in ref],
                               rtol=REL_TOL)


def test_whole_reference_length(sorel):
    # the reference's "whole length" is 478-1018 m (the 540 m segment): 3.30898 m/km
    whole = sorel.segment(478.0, 1018.0).iri().iri_m_per_km
    assert whole == pytest.approx(3.30898, rel=REL_TOL)
    # and the 540 m segment of the full run gives the same number
    assert sorel.iri(segment_length_m=540.0).segment_iri_m_per_km[0] == pytest.approx(3.30898, rel=REL_TOL)


def test_reinitialising_each_segment_does_not_reproduce_reference(sorel, research_data):
    """The reference runs the car once over the whole profile; restarting per segment differs."""
    ref = [r for r in _reference(research_data) if r["segment_length_m"] == 20.0]
    second = sorel.segment(498.0, 518.0).iri().iri_m_per_km
    assert abs(second / ref[1]["iri_sayers_m_per_km"] - 1) > 0.01


def test_units_and_in_per_mile(sorel):
    res = sorel.iri(segment_length_m=100.0)
    assert res.iri_in_per_mile == pytest.approx(res.iri_m_per_km * 63.36)
    assert IN_PER_MILE_PER_M_PER_KM == 63.36
    np.testing.assert_allclose(res.segment_iri_in_per_mile, res.segment_iri_m_per_km * 63.36)


@pytest.mark.parametrize("wavelength", [2.0, 5.0, 10.0, 30.0])
def test_sinusoid_matches_frequency_response(wavelength):
    """Steady state: IRI = (2/pi) * slope amplitude * |H| * filter gains.

    dx = 0.05 m, so the 250 mm moving average acts: a 5-sample average followed
    by a one-interval slope is a 0.25 m box on the slope, gain sinc(0.25 n).
    The 0.5 % tolerance covers the decaying start transient over 3 km and the
    discrete sampling of |.| (measured: < 0.25 %).
    """
    dx, a, length = 0.05, 0.005, 3000.0
    x = np.arange(0.0, length + dx / 2, dx)
    n = 1.0 / wavelength
    got = iri(a * np.sin(2 * np.pi * n * x), dx).iri_m_per_km
    expected = (2 / np.pi) * (2 * np.pi * n * a) * abs(golden_car_gain(n)[0]) * 1000.0
    expected *= np.sinc(n * 0.25)     # 5-sample moving average then 1-sample slope = 0.25 m box
    assert got == pytest.approx(expected, rel=0.005)


def test_golden_car_gain_peaks():
    """The golden car's stroke response peaks near its body (~1 Hz) and wheel hop (~10 Hz) modes."""
    n = np.linspace(0.01, 1.0, 2000)
    g = np.abs(golden_car_gain(n))
    f = n * 80 / 3.6
    body = f[np.argmax(np.where(f < 3, g, 0))]
    wheel = f[np.argmax(np.where(f > 5, g, 0))]
    assert 0.8 < body < 1.8
    assert 8.0 < wheel < 13.0


def test_iri_homogeneous_degree_one(sorel):
    y = sorel.left - sorel.left.mean()
    r1 = iri(y, sorel.dx).iri_m_per_km
    assert iri(3.7 * y, sorel.dx).iri_m_per_km == pytest.approx(3.7 * r1, rel=1e-12)


def test_prefilter_noop_at_quarter_metre(sorel):
    a = iri(sorel.left, 0.25, prefilter=True)
    b = iri(sorel.left, 0.25, prefilter=False)
    assert a.meta["prefilter_samples"] == 1
    assert a.iri_m_per_km == b.iri_m_per_km


def test_prefilter_acts_below_quarter_metre():
    rng = np.random.default_rng(0)
    y = np.cumsum(rng.normal(size=4000)) * 1e-4
    res = iri(y, 0.05)
    assert res.meta["prefilter_samples"] == 5
    assert res.meta["prefilter_length_m"] == pytest.approx(0.25)
    assert res.iri_m_per_km < iri(y, 0.05, prefilter=False).iri_m_per_km


def test_fast_recursion_equals_astm_loop():
    rng = np.random.default_rng(1)
    s = rng.normal(size=3000) * 1e-3
    z0 = np.array([2e-3, 0.0, 2e-3, 0.0])
    np.testing.assert_allclose(_stroke_slope(s, z0, 0.25 / (80 / 3.6)),
                               _stroke_slope_loop(s, z0, 0.25 / (80 / 3.6)), rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("kwargs, match", [
    (dict(elevation=np.zeros(20), dx=0.25), r"too short .* 11 m"),
    (dict(elevation=np.zeros(100), dx=0.0), r"dx=0\.0 m must be positive"),
    (dict(elevation=np.r_[np.zeros(100), np.nan], dx=0.25), r"non-finite value at sample 100"),
    (dict(elevation=np.zeros(100), dx=0.25, segment_length_m=10.1), r"segment_length_m=10\.1 m is not a whole"),
    (dict(elevation=np.zeros((2, 100)), dx=0.25), r"must be 1-D"),
])
def test_iri_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        iri(**kwargs)
