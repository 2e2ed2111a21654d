"""Profile files: column text and ERD v2 (read, write, round trip), refusals, detrending."""

from __future__ import annotations

import numpy as np
import pytest

from plant.road import RoadError, RoadProfile, generate_profile
from rpc.io import ProfileFormatError, read_profile, write_profile


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_read_shared_file(research_data):
    p = read_profile(research_data / "road_profiles" / "sorel_iri_profile_1.txt")
    assert p.n_samples == 2177
    assert p.dx == pytest.approx(0.25)
    assert p.start_m == pytest.approx(478.0)
    assert p.distance[-1] == pytest.approx(1022.0)
    assert p.n_tracks == 1
    np.testing.assert_array_equal(p.left, p.right)
    assert p.left[0] == pytest.approx(583.1370)


def test_text_round_trip_two_tracks(tmp_path):
    g = generate_profile(length_m=50.0, seed=1)
    path = write_profile(g, tmp_path / "road.txt")
    back = read_profile(path)
    assert back.n_tracks == 2
    assert back.dx == pytest.approx(g.dx, rel=1e-9)
    np.testing.assert_allclose(back.left, g.left, rtol=1e-8, atol=1e-15)
    np.testing.assert_allclose(back.right, g.right, rtol=1e-8, atol=1e-15)


def test_erd_round_trip(tmp_path):
    g = generate_profile(length_m=50.0, seed=2)
    shifted = RoadProfile.from_arrays(g.left, g.right, dx=g.dx, start_m=120.5, meta={"name": "t"})
    path = write_profile(shifted, tmp_path / "road.erd")
    first = path.read_text().splitlines()
    assert first[0] == "ERDFILEV2.00"
    assert "END" in first
    back = read_profile(path)
    assert back.meta["format"] == "ERD"
    assert back.n_tracks == 2
    assert back.start_m == pytest.approx(120.5)
    assert back.dx == pytest.approx(g.dx)
    np.testing.assert_allclose(back.left, g.left, rtol=1e-8, atol=1e-15)
    np.testing.assert_allclose(back.right, g.right, rtol=1e-8, atol=1e-15)
    assert back.iri("right").iri_m_per_km == pytest.approx(g.iri("right").iri_m_per_km, rel=1e-6)


def test_write_refuses_overwrite(tmp_path):
    g = generate_profile(length_m=20.0, seed=2)
    path = write_profile(g, tmp_path / "r.txt")
    with pytest.raises(FileExistsError, match=r"r\.txt: file exists; refusing to overwrite \(use force=True"):
        write_profile(g, path)
    write_profile(g, path, force=True)
    assert [q.name for q in tmp_path.iterdir()] == ["r.txt"]   # no temp file left behind


def test_profile_errors_are_file_format_errors():
    """One format-error type: a profile refusal is a FileFormatError (and still a RoadError)."""
    from plant.errors import ToolkitError
    from rpc.io.errors import FileFormatError

    assert issubclass(ProfileFormatError, FileFormatError)
    assert issubclass(ProfileFormatError, RoadError)
    assert issubclass(ProfileFormatError, ToolkitError)
    err = ProfileFormatError("road.txt", "line 3: non-numeric value 'x'")
    assert str(err) == "road.txt: line 3: non-numeric value 'x'"
    assert err.path == "road.txt"


@pytest.mark.parametrize("name", ["keep.txt", "keep.erd"])
def test_write_refuses_existing_file_and_leaves_it_untouched(tmp_path, name):
    from rpc.io import OutputExistsError

    path = tmp_path / name
    path.write_bytes(b"precious\n")
    g = generate_profile(length_m=20.0, seed=3)
    with pytest.raises(OutputExistsError) as info:
        write_profile(g, path)
    assert "\n" not in str(info.value) and name in str(info.value)
    assert path.read_bytes() == b"precious\n"
    assert [q.name for q in tmp_path.iterdir()] == [name]     # no temp file left behind
    write_profile(g, path, force=True)
    assert read_profile(path).n_samples == g.n_samples


def test_read_ltpp_style_erd_in_mm(tmp_path):
    """Header layout of LTPP-distributed text ERD files: 3 channels, mm, dx in field 6."""
    rows = "\n".join(f"{i * 0.1:.2f} {-i * 0.1:.2f} {i * 0.05:.2f}" for i in range(40))
    text = ("ERDFILEV2.00\n"
            "      3,     40,     -1,      1,      5,       0.0250,     -1,\n"
            "TITLE   LTPP SPS test section\n"
            "SHORTNAMLeft    Right   Center\n"
            "UNITSNAMmm      mm      mm\n"
            "XUNITS  m\n"
            "DATE    11/Apr/1997\n"
            "\n"
            "END\n" + rows + "\n")
    path = _write(tmp_path, "ltpp.erd", text)
    with pytest.raises(ProfileFormatError, match=r"ltpp\.erd: ERD holds 3 channels; say which"):
        read_profile(path)
    p = read_profile(path, channels=(0, 1))
    assert p.n_samples == 40
    assert p.dx == pytest.approx(0.025)
    assert p.left[10] == pytest.approx(1.0e-3)      # 1.0 mm
    assert p.right[10] == pytest.approx(-1.0e-3)
    assert p.meta["channel_names"] == ["Left", "Right", "Center"]
    assert p.meta["title"] == "LTPP SPS test section"
    assert p.meta["erd_fields"][2] == -1


def test_read_erd_feet_and_inches(tmp_path):
    rows = "\n".join(f"{0.01 * i:.4f}" for i in range(30))
    text = ("ERDFILEV2.00\n     1,     30,     -1,      1,      5,   0.5000,     -1,\n"
            "UNITSNAMin\nXUNITS  ft\nEND\n" + rows + "\n")
    p = read_profile(_write(tmp_path, "ft.erd", text))
    assert p.dx == pytest.approx(0.5 * 0.3048)
    assert p.left[3] == pytest.approx(0.03 * 0.0254)
    assert p.n_tracks == 1


BAD_TEXT = [
    ("0 0\n0.25 0.1\n0.5 abc\n0.75 0\n", r"bad\.txt: line 3: non-numeric value 'abc'"),
    ("0 0\n0.25 0.1\n0.6 0.2\n0.75 0\n1.0 0\n", r"bad\.txt: non-uniform spacing: step 0\.35 m at line 3"),
    ("0 0\n0.25 0.1\n", r"bad\.txt: too short: 2 data lines, need at least 3"),
    ("0 0\n0.25 nan\n0.5 0\n0.75 0\n", r"bad\.txt: line 2: column 2 is nan \(NaN/Inf not allowed\)"),
    ("0 0\n0.25 0.1\n0.25 0.1\n0.5 0\n", r"bad\.txt: line 3: distance 0\.25 m does not increase"),
    ("0 0 0 0\n1 0 0 0\n2 0 0 0\n", r"bad\.txt: line 1: 4 columns; expected 2"),
    ("0 0\n1 0 5\n2 0\n", r"bad\.txt: line 2: 3 columns, previous lines have 2"),
    ("", r"bad\.txt: too short: 0 data lines"),
]


@pytest.mark.parametrize("text, match", BAD_TEXT)
def test_malformed_text_refused(tmp_path, text, match):
    with pytest.raises(ProfileFormatError, match=match) as info:
        read_profile(_write(tmp_path, "bad.txt", text))
    assert "\n" not in str(info.value)


_HEAD = "ERDFILEV2.00\n     1,      4,     -1,      1,      5,   0.2500,     -1,\nUNITSNAMm\n"
BAD_ERD = [
    (_HEAD + "0\n1\n2\n3\n", r"bad\.erd: ERD header has no END line"),
    (_HEAD + "END\n0\n1\n2\n", r"bad\.erd: ERD data holds 3 numbers; header declares 4 points x 1"),
    (_HEAD + "END\n0\n1\nx2\n3\n", r"bad\.erd: line 7: non-numeric value 'x2'"),
    (_HEAD + "END\n0\n1\nnan\n3\n", r"bad\.erd: ERD point 3, channel 1 is nan"),
    (_HEAD + "END\n", r"bad\.erd: ERD file has no data after END"),
    ("ERDFILEV2.00\n 1, 4, -1, 1, 5, 0.0, -1,\nEND\n0\n1\n2\n3\n", r"bad\.erd: ERD: sample interval .* is 0\.0"),
    ("ERDFILEV2.00\n 1, 2, -1, 1, 5, 0.25, -1,\nEND\n0\n1\n", r"bad\.erd: too short: ERD header declares 2 points"),
    ("ERDFILEV2.00\n 1, 4, -1\nEND\n0\n1\n2\n3\n", r"bad\.erd: ERD line 2 has 3 fields; need at least 6"),
    ("ERDFILEV2.00\nfour, 4\nEND\n", r"bad\.erd: ERD line 2 is not a comma-separated list"),
    ("ERDFILEV2.00\n 1, 4, -1, 1, 5, 0.25, -1,\nUNITSNAMfurlong\nEND\n0\n1\n2\n3\n",
     r"bad\.erd: ERD: unsupported elevation unit 'furlong'"),
]


@pytest.mark.parametrize("text, match", BAD_ERD)
def test_malformed_erd_refused(tmp_path, text, match):
    with pytest.raises(ProfileFormatError, match=match) as info:
        read_profile(_write(tmp_path, "bad.erd", text))
    assert "\n" not in str(info.value)


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(ProfileFormatError, match=r"nope\.txt: cannot read file"):
        read_profile(tmp_path / "nope.txt")
    b = tmp_path / "b.txt"
    b.write_bytes(b"\x00\x01\x02")
    with pytest.raises(ProfileFormatError, match=r"b\.txt: binary content"):
        read_profile(b)
    e = _write(tmp_path, "x.txt", "0 0\n1 1\n2 2\n")
    with pytest.raises(ProfileFormatError, match=r"x\.txt: not an ERD v2 file"):
        read_profile(e, format="erd")
    assert issubclass(ProfileFormatError, ValueError)


def test_detrend_removes_height_grade_and_long_waves(research_data):
    p = read_profile(research_data / "road_profiles" / "sorel_iri_profile_1.txt")
    d = p.detrended(highpass_wavelength_m=100.0)
    assert abs(d.left.mean()) < 5e-3                      # 583 m absolute height gone
    assert np.max(np.abs(d.left)) < 0.2
    assert np.polyfit(d.distance - d.distance.mean(), d.left, 1)[0] == pytest.approx(0.0, abs=5e-5)  # grade < 0.005 %
    # IRI hardly depends on waves longer than ~50 m: change < 0.5 %
    assert d.iri().iri_m_per_km == pytest.approx(p.iri().iri_m_per_km, rel=0.005)
    # line removal alone leaves the IRI unchanged up to the initial-slope term
    only_line = p.detrended(highpass_wavelength_m=None)
    assert only_line.iri().iri_m_per_km == pytest.approx(p.iri().iri_m_per_km, rel=0.005)


def test_detrend_highpass_gain():
    """A 400 m wave is attenuated by |H|^2 = r^4/(1+r^4), r = 100/400 (filtfilt, order 2)."""
    x = np.arange(0, 4000, 0.5)
    prof = RoadProfile.from_arrays(0.01 * np.sin(2 * np.pi * x / 400.0), dx=0.5)
    out = prof.detrended(highpass_wavelength_m=100.0)
    mid = slice(2000, 6000)
    r = 0.25 ** 4
    gain = np.std(out.left[mid]) / np.std(prof.left[mid])
    assert gain == pytest.approx(r / (1 + r), rel=0.05)


def test_profile_validation():
    with pytest.raises(RoadError, match=r"dx=-1\.0 m must be positive"):
        RoadProfile.from_arrays(np.zeros(5), dx=-1.0)
    with pytest.raises(RoadError, match=r"left has a non-finite value at sample 2"):
        RoadProfile.from_arrays(np.array([0, 0, np.inf, 0.0]), dx=0.1)
    with pytest.raises(RoadError, match=r"distance is not uniform"):
        RoadProfile(0.1, np.array([0, 0.1, 0.3]), np.zeros(3), np.zeros(3))
    with pytest.raises(RoadError, match=r"track='middle'"):
        RoadProfile.from_arrays(np.zeros(5), dx=0.1).track("middle")
    p = RoadProfile.from_arrays(np.zeros(5), dx=0.1)
    with pytest.raises(ValueError):
        p.left[0] = 1.0                                   # read-only arrays
