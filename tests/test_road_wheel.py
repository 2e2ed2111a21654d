"""Four wheel inputs: corner order, rear lag, contact smoothing, taper, derivatives, errors."""

from __future__ import annotations

import numpy as np
import pytest

from plant.road import (
    RoadError,
    RoadProfile,
    paper_road,
    wheel_input_velocities,
    wheel_inputs,
)
from plant.signals import TimeHistory
from rpc.io import read_profile


@pytest.fixture(scope="module")
def road():
    return paper_road()


def test_channels_and_duration(road):
    v, wb, fs = 24.6, 6.0, 512.0
    th = wheel_inputs(road, v, wb, fs=fs)
    assert isinstance(th, TimeHistory)
    assert th.names == ("road_FL", "road_FR", "road_RR", "road_RL")
    assert th.units == ("m",) * 4
    assert th.fs == fs and th.t0 == 0.0
    assert th.duration == pytest.approx((road.length_m + wb) / v, abs=2.0 / fs)
    assert th.meta["rear_lag_s"] == pytest.approx(wb / v)
    vel = wheel_input_velocities(road, v, wb, fs=fs)
    assert vel.names == ("road_FL_vel", "road_FR_vel", "road_RR_vel", "road_RL_vel")
    assert vel.units == ("m/s",) * 4
    acc = wheel_inputs(road, v, wb, fs=fs, derivative=2)
    assert acc.names[0] == "road_FL_acc" and acc.units[0] == "m/s^2"
    assert vel.data.shape == th.data.shape == acc.data.shape


def test_tracks_per_corner(road):
    th = wheel_inputs(road, 20.0, 5.0, fs=1000.0)
    # FL and RL run on the left track, FR and RR on the right (lag 250 samples)
    np.testing.assert_allclose(th["road_RL"][250:], th["road_FL"][:-250], atol=1e-12)
    np.testing.assert_allclose(th["road_RR"][250:], th["road_FR"][:-250], atol=1e-12)
    assert not np.allclose(th["road_FL"], th["road_FR"])


def _xcorr_lag(a, b):
    """Lag (samples, sub-sample by parabolic fit) that maximises sum a(t) b(t + lag)."""
    n = a.size + b.size
    c = np.fft.irfft(np.conj(np.fft.rfft(a, n)) * np.fft.rfft(b, n), n)
    k = int(np.argmax(c))
    y0, y1, y2 = c[k - 1], c[k], c[(k + 1) % n]
    return k + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)


@pytest.mark.parametrize("speed, wheelbase, fs", [(15.6, 5.95, 1024.0), (24.6, 6.1, 512.0)])
def test_rear_lag_by_cross_correlation(road, speed, wheelbase, fs):
    th = wheel_inputs(road, speed, wheelbase, fs=fs)
    for front, rear in (("road_FL", "road_RL"), ("road_FR", "road_RR")):
        lag = _xcorr_lag(th[front], th[rear])
        # 0.1 sample: parabolic interpolation of a broadband correlation peak
        assert lag / fs == pytest.approx(wheelbase / speed, abs=0.1 / fs)


def test_starts_and_ends_at_rest(road):
    v = 24.6
    for d in (0, 1, 2):
        th = wheel_inputs(road, v, 6.0, fs=1024.0, derivative=d)
        scale = np.abs(th.data).max()
        assert np.all(np.abs(th.data[:, 0]) <= 1e-9 * scale)
        assert np.all(np.abs(th.data[:, -1]) <= 1e-9 * scale)
        # 10 ms into the taper (0.25 m of 12.3 m) the signal is still tiny: septic onset ~ u^4
        k = int(0.01 * 1024)
        assert np.all(np.abs(th.data[:2, k]) <= 1e-3 * scale)


def test_velocity_and_acceleration_are_derivatives(road):
    fs = 5000.0
    x = wheel_inputs(road, 15.6, 6.0, fs=fs)
    v = wheel_input_velocities(road, 15.6, 6.0, fs=fs)
    a = wheel_inputs(road, 15.6, 6.0, fs=fs, derivative=2)
    dv = np.gradient(x.data, 1 / fs, axis=1)
    da = np.gradient(v.data, 1 / fs, axis=1)
    # central differences at 5 kHz: error well below 1 % of rms for this band-limited input
    assert np.sqrt(np.mean((dv - v.data) ** 2)) < 0.01 * np.sqrt(np.mean(v.data ** 2))
    assert np.sqrt(np.mean((da - a.data) ** 2)) < 0.03 * np.sqrt(np.mean(a.data ** 2))


def test_contact_patch_smoothing_gain():
    """A 2 m sine seen through a 0.25 m box has amplitude sinc(0.25 / 2)."""
    dx = 0.01
    x = np.arange(0.0, 200.0 + dx / 2, dx)
    prof = RoadProfile.from_arrays(0.01 * np.sin(2 * np.pi * x / 2.0), dx=dx)
    v, fs = 10.0, 2000.0
    th = wheel_inputs(prof, v, 5.0, fs=fs, contact_length_m=0.25, detrend="none")
    mid = (th.time > 5.0) & (th.time < 15.0)              # well inside the tapers
    t = th.time[mid]
    expected = 0.01 * np.sinc(0.25 / 2.0) * np.sin(2 * np.pi * v * t / 2.0)
    np.testing.assert_allclose(th["road_FL"][mid], expected, atol=1e-7)
    raw = wheel_inputs(prof, v, 5.0, fs=fs, contact_length_m=0.0, detrend="none")
    # cubic spline of a 200-points-per-wavelength sine: error ~ 1e-9 m
    np.testing.assert_allclose(raw["road_FL"][mid], 0.01 * np.sin(2 * np.pi * v * t / 2.0), atol=1e-8)


def test_measured_profile_absolute_height_removed(research_data):
    p = read_profile(research_data / "road_profiles" / "sorel_iri_profile_1.txt")
    th = wheel_inputs(p, 24.6, 6.0, fs=512.0)
    assert np.abs(th.data).max() < 0.2          # not 583 m
    assert th.data[0, 0] == 0.0
    assert "high-pass" in th.meta["detrend"]
    assert th.meta["profile_start_m"] == pytest.approx(478.0)
    # single-track profile: left and right corners see the same input
    np.testing.assert_array_equal(th["road_FL"], th["road_FR"])


@pytest.mark.parametrize("kwargs, match", [
    (dict(speed_mps=0.0), r"speed_mps=0\.0 must be positive"),
    (dict(wheelbase_m=-1.0), r"wheelbase_m=-1\.0 must be positive"),
    (dict(fs=0.0), r"fs=0\.0 must be a positive sample rate"),
    (dict(contact_length_m=-0.1), r"contact_length_m=-0\.1 must be >= 0"),
    (dict(taper_s=30.0), r"taper_s=30\.0 s at 24\.6 m/s needs 2 x 738 m of road"),
    (dict(derivative=3), r"derivative=3 must be 0, 1 or 2"),
    (dict(detrend="poly"), r"detrend='poly' must be 'highpass', 'line' or 'none'"),
])
def test_wheel_input_errors(road, kwargs, match):
    args = dict(speed_mps=24.6, wheelbase_m=6.0, fs=512.0)
    args.update(kwargs)
    with pytest.raises(RoadError, match=match):
        wheel_inputs(road, args.pop("speed_mps"), args.pop("wheelbase_m"), **args)


def test_meta_is_json_serialisable(road, research_data):
    """HDF5 writers store meta as JSON: wheel-input meta must serialise without a fallback."""
    import json
    for prof in (road, read_profile(research_data / "road_profiles" / "sorel_iri_profile_1.txt")):
        th = wheel_inputs(prof, 24.6, 6.0, fs=512.0)
        json.dumps(dict(th.meta), allow_nan=False)
