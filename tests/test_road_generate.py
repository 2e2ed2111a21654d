"""ISO 8608 generation: PSD level and waviness, left/right coherence, seeds, IRI scaling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import coherence

from plant.road import (
    ISO8608_CLASSES,
    RoadError,
    generate_profile,
    iso8608_class,
    iso8608_psd,
    paper_road,
    parse_iri,
    scale_to_iri,
    track_coherence,
)


@pytest.fixture(scope="module")
def long_road():
    # 5 km at dx = 0.05 m: ~100 Welch averages with 100 m segments (light: 100k samples)
    return generate_profile(length_m=5000.0, roughness="C", dx=0.05, band=(0.01, 5.0), seed=3)


def test_class_levels():
    assert ISO8608_CLASSES["A"] == pytest.approx(16e-6)
    assert ISO8608_CLASSES["C"] == pytest.approx(256e-6)
    assert ISO8608_CLASSES["H"] == pytest.approx(262144e-6)
    assert iso8608_class(256e-6) == "C"
    assert iso8608_class(100e-6) == "B"     # B spans 32e-6 .. 128e-6
    assert iso8608_class(140e-6) == "C"
    assert iso8608_psd(0.1, gd_n0=1e-4) == pytest.approx(1e-4)
    assert iso8608_psd(0.2, gd_n0=1e-4, waviness=2) == pytest.approx(0.25e-4)


@pytest.mark.parametrize("track", ["left", "right"])
def test_psd_level_and_waviness(long_road, track):
    """Fit log Gd = log Gd(n0) - w log(n/n0) to a Welch estimate over 0.05-2 cycles/m.

    Tolerances: 10 % on Gd(n0) and 0.1 on w.  The amplitudes are deterministic, so
    the scatter is small; the residual +2..4 % bias is Hann-window leakage of the
    steep spectrum into the lowest fitted bins (50 m segments, 0.02 cycles/m).
    """
    n, g = long_road.psd(track, segment_m=50.0)
    sel = (n >= 0.05) & (n <= 2.0)
    slope, icept = np.polyfit(np.log(n[sel] / 0.1), np.log(g[sel]), 1)
    assert -slope == pytest.approx(2.0, abs=0.1)
    assert np.exp(icept) == pytest.approx(256e-6, rel=0.10)


def test_waviness_and_numeric_level():
    p = generate_profile(length_m=3000.0, roughness=1e-4, waviness=2.5, dx=0.05,
                         band=(0.01, 5.0), seed=11)
    n, g = p.psd(segment_m=50.0)
    sel = (n >= 0.05) & (n <= 2.0)
    slope, icept = np.polyfit(np.log(n[sel] / 0.1), np.log(g[sel]), 1)
    assert -slope == pytest.approx(2.5, abs=0.1)
    assert np.exp(icept) == pytest.approx(1e-4, rel=0.10)


def test_variance_matches_band_integral():
    """Parseval: the record spans one FFT period, so var = sum_k Gd(n_k) dn exactly."""
    p = generate_profile(length_m=2000.0, roughness="B", dx=0.05, band=(0.02, 5.0), seed=5)
    dn = p.meta["line_spacing_cycles_per_m"]
    nk = dn * np.arange(1, int(5.0 / dn) + 2)
    nk = nk[(nk >= 0.02) & (nk <= 5.0)]
    assert nk.size == p.meta["n_harmonics"]
    var = np.sum(iso8608_psd(nk, gd_n0=64e-6)) * dn
    assert np.var(p.left) == pytest.approx(var, rel=1e-9)
    assert np.var(p.right) == pytest.approx(var, rel=1e-9)   # same amplitudes on both tracks
    # and within 2 % of the continuous band integral (discrete lines from ~0.02 cycles/m)
    nn = np.linspace(0.02, 5.0, 200001)
    assert var == pytest.approx(np.trapezoid(iso8608_psd(nn, gd_n0=64e-6), nn), rel=0.02)


def test_band_limits_respected():
    p = generate_profile(length_m=1000.0, roughness="B", dx=0.05, band=(0.05, 1.0), seed=2)
    spec = np.abs(np.fft.rfft(p.left)) ** 2
    n = np.fft.rfftfreq(p.n_samples, p.dx)
    inside = spec[(n > 0.06) & (n < 0.9)].sum()
    outside = spec[(n > 1.2) | (n < 0.04)].sum()
    assert outside < 1e-3 * inside        # leakage only: the record is not exactly periodic


def test_coherence_matches_model(long_road):
    """scipy.signal.coherence vs exp(-rho n B), band-averaged; +/- 0.05 absolute.

    With ~100 Welch averages the estimator's positive bias is ~(1 - coh)/100 and its
    scatter a few hundredths; 0.05 leaves margin (measured worst |diff| ~ 0.03 over seeds).
    """
    f, c = coherence(long_road.left, long_road.right, fs=1 / long_road.dx, nperseg=2000)
    for lo, hi in [(0.02, 0.05), (0.05, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, 0.8), (0.8, 1.6)]:
        sel = (f >= lo) & (f < hi)
        model = track_coherence(f[sel], track_width_m=2.0, rho=2.0).mean()
        assert c[sel].mean() == pytest.approx(model, abs=0.05), (lo, hi)


def test_coherence_limits():
    same = generate_profile(length_m=500.0, coherence_rho=0.0, seed=4)
    np.testing.assert_allclose(same.left, same.right, atol=1e-15)
    wide = generate_profile(length_m=2000.0, dx=0.05, band=(0.01, 5.0),
                            track_width_m=50.0, seed=4)
    f, c = coherence(wide.left, wide.right, fs=20.0, nperseg=1000)
    assert c[(f > 0.2) & (f < 4)].mean() < 0.1


def test_seed_reproducible():
    a = generate_profile(length_m=200.0, seed=42)
    b = generate_profile(length_m=200.0, seed=42)
    c = generate_profile(length_m=200.0, seed=43)
    np.testing.assert_array_equal(a.left, b.left)
    np.testing.assert_array_equal(a.right, b.right)
    assert not np.allclose(a.left, c.left)
    d = generate_profile(length_m=200.0)
    e = generate_profile(length_m=200.0, seed=d.meta["seed"])
    np.testing.assert_array_equal(d.left, e.left)


def test_scaling_hits_target():
    p = generate_profile(length_m=500.0, roughness="C", seed=9)
    for conv in ("mean", "left", "right", "max"):
        s = scale_to_iri(p, 2.5, convention=conv)
        tr = s.iri_tracks()
        got = max(tr["left"], tr["right"]) if conv == "max" else tr[conv]
        assert got == pytest.approx(2.5, rel=1e-3)
        assert s.meta["iri_m_per_km"][conv if conv != "max" else "mean"] == pytest.approx(
            tr[conv if conv != "max" else "mean"], rel=1e-9)


def test_paper_road():
    road = paper_road()
    assert road.length_m == pytest.approx(500.0)
    tr = road.iri_tracks()
    target = parse_iri("170in/mi")
    # 1 m/km = (1 / 0.0254) in per (1 / 1.609344) mi = 63.36 in/mi (the inch and the mile exactly)
    assert target == pytest.approx(170.0 * 0.0254 / 1.609344, rel=1e-12)
    assert tr["mean"] == pytest.approx(target, rel=1e-3)
    assert road.meta["iri_in_per_mile"]["mean"] == pytest.approx(170.0, rel=1e-3)
    assert road.meta["iri_scaling_convention"] == "mean"
    assert 0.9 < tr["left"] / tr["right"] < 1.1
    np.testing.assert_array_equal(road.left, paper_road().left)


@pytest.mark.parametrize("kwargs, match", [
    (dict(roughness="Z"), r"roughness='Z' is not an ISO 8608 class"),
    (dict(roughness=-1.0), r"roughness=-1\.0: Gd\(n0\) must be a positive"),
    (dict(band=(0.01, 30.0)), r"band=\(0\.01, 30\.0\) .*Nyquist 20"),
    (dict(dx=0.0), r"dx=0\.0 m must be positive"),
    (dict(length_m=0.1), r"length_m=0\.1 m must be at least"),
    (dict(track_width_m=0.0), r"track_width_m=0\.0 m must be positive"),
    (dict(waviness=0.0), r"waviness=0\.0 must be positive"),
])
def test_generate_errors(kwargs, match):
    with pytest.raises(RoadError, match=match):
        generate_profile(**kwargs)


def test_scale_errors():
    p = generate_profile(length_m=100.0, seed=1)
    with pytest.raises(ValueError, match=r"target_m_per_km=-1\.0 must be positive"):
        scale_to_iri(p, -1.0)
    with pytest.raises(ValueError, match=r"convention='median'"):
        scale_to_iri(p, 2.0, convention="median")
