"""``rpc iri`` through click's CliRunner: real file vs. reference, JSON contract, bad input."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner

from plant.road import generate_profile
from rpc.cli._road import iri_cmd
from rpc.io import write_profile


@pytest.fixture
def sorel_path(research_data):
    return str(research_data / "road_profiles" / "sorel_iri_profile_1.txt")


def _ref(research_data, seg):
    path = research_data / "road_profiles" / "sorel_iri_profile_1_IRI_reference.csv"
    with path.open() as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    return [r for r in rows if float(r["segment_length_m"]) == seg]


@pytest.mark.parametrize("seg_text, seg", [("20m", 20.0), ("100m", 100.0), ("0.54km", 540.0)])
def test_json_matches_reference(sorel_path, research_data, seg_text, seg):
    res = CliRunner().invoke(iri_cmd, [sorel_path, "--segment", seg_text, "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    ref = _ref(research_data, seg)
    assert len(out["segments"]) == len(ref)
    for got, want in zip(out["segments"], ref):
        assert got["start_m"] == pytest.approx(float(want["start_m"]))
        assert got["end_m"] == pytest.approx(float(want["end_m"]))
        assert got["iri_m_per_km"] == pytest.approx(float(want["iri_sayers_m_per_km"]), rel=0.005)
        assert got["iri_in_per_mile"] == pytest.approx(got["iri_m_per_km"] * 63.36)
    assert out["segments"][0]["start_m"] == pytest.approx(478.0)      # first sample
    # whole length is the full file (478-1022 m), which the reference does not tabulate
    assert out["start_m"] == 478.0 and out["end_m"] == 1022.0
    # a regression anchor, not a derived value: the toolkit's own IRI of the full file (the
    # segments, above, are the ones checked against the authors' reference)
    assert out["iri_m_per_km"] == pytest.approx(3.3355, abs=1e-3)
    assert out["iri_in_per_mile"] == pytest.approx(out["iri_m_per_km"] * 63.36)


def test_human_output(sorel_path):
    res = CliRunner().invoke(iri_cmd, [sorel_path, "--segment", "100m"])
    assert res.exit_code == 0
    assert "IRI whole length: 3.335" in res.stdout
    assert "in/mile" in res.stdout
    assert "   478.00     578.00   3.2985" in res.stdout
    assert len(res.stdout.strip().splitlines()) == 2 + 1 + 5


def test_no_segment_gives_whole_length_only(sorel_path):
    res = CliRunner().invoke(iri_cmd, [sorel_path, "--json"])
    out = json.loads(res.stdout)
    assert out["segments"] == [] and out["segment_length_m"] is None


def test_two_track_erd(tmp_path):
    g = generate_profile(length_m=120.0, seed=7)
    path = write_profile(g, tmp_path / "two.erd")
    res = CliRunner().invoke(iri_cmd, [str(path), "--segment", "40m", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    tr = g.iri_tracks()
    assert out["n_tracks"] == 2
    assert out["tracks"]["left"]["iri_m_per_km"] == pytest.approx(tr["left"], rel=1e-6)
    assert out["tracks"]["right"]["iri_m_per_km"] == pytest.approx(tr["right"], rel=1e-6)
    assert out["iri_m_per_km"] == pytest.approx(tr["mean"], rel=1e-6)
    assert len(out["segments"]) == 3
    seg_l = np.array([s["iri_m_per_km"] for s in out["tracks"]["left"]["segments"]])
    seg_r = np.array([s["iri_m_per_km"] for s in out["tracks"]["right"]["segments"]])
    np.testing.assert_allclose([s["iri_m_per_km"] for s in out["segments"]], 0.5 * (seg_l + seg_r))


@pytest.mark.parametrize("content, match", [
    ("0 0\n0.25 x\n0.5 0\n", "line 2: non-numeric value 'x'"),
    ("0 0\n0.25 0\n0.7 0\n0.75 0\n", "non-uniform spacing"),
    ("0 0\n0.25 0\n", "too short"),
    ("0 0\n0.25 nan\n0.5 0\n", "NaN/Inf not allowed"),
    ("\n".join(f"{0.25 * i} 0" for i in range(20)), "too short for IRI"),
])
def test_bad_file_one_line_no_traceback(tmp_path, content, match):
    p = tmp_path / "bad.txt"
    p.write_text(content)
    res = CliRunner().invoke(iri_cmd, [str(p), "--json"])
    assert res.exit_code == 1
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("error: ") and str(p) in lines[0] and match in lines[0]
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


def test_missing_file_and_bad_segment(tmp_path, sorel_path):
    res = CliRunner().invoke(iri_cmd, [str(tmp_path / "none.txt")])
    assert res.exit_code == 1
    assert "cannot read file" in res.stderr
    res = CliRunner().invoke(iri_cmd, [sorel_path, "--segment", "100"])
    assert res.exit_code == 2                        # click usage error
    assert "has no unit" in res.stderr
    res = CliRunner().invoke(iri_cmd, [sorel_path, "--segment", "10.1m"])
    assert res.exit_code == 1
    assert "not a whole number of samples" in res.stderr


def test_command_name():
    assert iri_cmd.name == "iri"
