"""``rpc compare`` (issue 6): one short run of the whole campaign through the command, plus the
figures of merit on known numbers."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rpc.cli import main
from rpc.campaigns.compare import band_limit, drive_vs_road, iterations_to, run_metrics

# Measured on this target (100 m at 20 m/s, 5 s, 4 iterations): NLC drive vs road 11.6-19.4 %
# (classic) and 14.1-24.1 % (improved) of the road's band rms per corner; PID + dp rear corners
# 53-55 %.  The short record's ends dominate (the drive is one period of an FFT, the road is not
# periodic; without the first and last second the NLC figure is 4.9-8.4 %).  35 % leaves margin
# for the 4-iteration, 5-s record while still failing a drive that is not the road (PID's rear).
NLC_DRIVE_VS_ROAD_PCT = 35.0


@pytest.fixture(scope="module")
def short_target(tmp_path_factory, short_road_target) -> Path:
    from rpc.targets import write_road_target

    p = tmp_path_factory.mktemp("cmp") / "short.h5"
    write_road_target(p, short_road_target)        # 100 m at 20 m/s, 1024 Hz (conftest.py)
    return p


@pytest.fixture(scope="module")
def compared(short_target, tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "out"
    r = CliRunner().invoke(main, ["compare", "--target", str(short_target), "--max-iter", "4",
                                  "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    return out, json.loads(r.stdout)


@pytest.mark.slow
@pytest.mark.rig
def test_json_shape(compared):
    out, js = compared
    assert set(js) >= {"results", "report"}
    res = js["results"]
    assert {(r["controller"], r["method"]) for r in res} == {(c, m) for c in ("nlc", "pid")
                                                             for m in ("classic", "improved")}
    for r in res:
        assert set(r) >= {"controller", "speed", "method", "iterations_to_5pct", "iterations_to_2pct",
                          "final_error_pct", "contraction"}
        for k in ("iterations_to_5pct", "iterations_to_2pct"):
            assert r[k] is None or (isinstance(r[k], int) and 1 <= r[k] <= 4)
        assert r["speed"] == "72kmh"
        assert 0 < r["final_error_pct"] < 30
        assert len(r["worst_error_pct"]) == r["iterations_played"] <= 4
        assert len(r["contraction_per_iteration"]) == r["iterations_played"] - 1
        assert Path(r["run_file"]).exists() and Path(r["run_file"]).name == \
            f"run_{r['controller']}_{r['method']}_72kmh.h5"
        assert Path(r["frf_file"]).exists()
        assert all(v is not None and v < 0 for v in r["distortion_db"].values())
    assert Path(js["report"]) == out / "report.md"
    assert json.loads((out / "results.json").read_text())["results"] == res


@pytest.mark.slow
@pytest.mark.rig
def test_report_html_beside_report_md(compared):
    """``DIR/report.html`` (issue 27): one section per run file, each with every drive the run
    played (the run files keep them), and results.json as its table."""
    out, js = compared
    page = (out / "report.html").read_text()
    m = re.search(r'<script type="application/json" id="rpc-data">(.*?)</script>', page, re.S)
    data = json.loads(m.group(1).replace("<\\/", "</"))
    assert sorted(r["head"]["file"] for r in data["runs"]) == sorted(Path(r["run_file"]).name for r in js["results"])
    for run in data["runs"]:
        assert run["iterations"] == list(range(1, run["head"]["drives_played"] + 1)), run["head"]["file"]
        assert run["head"]["rig"] == "realistic" and run["head"]["target"].startswith("short.h5")
    assert len(data["results"]) == len(js["results"])
    assert not re.search(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", page, re.I)


@pytest.mark.slow
@pytest.mark.rig
def test_report_references_existing_pngs(compared):
    out, _ = compared
    text = (out / "report.md").read_text()
    pngs = re.findall(r"\]\(([^)]+\.png)\)", text)
    assert len(pngs) >= 5          # error and overlay per controller, contraction
    for p in pngs:
        assert (out / p).exists(), p
    assert "Iterations to 5 % and 2 %" in text and "Final drive against the road" in text


@pytest.mark.slow
@pytest.mark.rig
def test_nlc_drive_approaches_the_road(compared):
    _, js = compared
    for r in js["results"]:
        pct = r["drive_vs_road"]["rms_diff_pct"]
        assert set(pct) == {"FL", "FR", "RR", "RL"}
        if r["controller"] == "nlc":
            assert max(pct.values()) < NLC_DRIVE_VS_ROAD_PCT, (r["method"], pct)
        else:      # PID + dp needs boosted rear drives: far from the road
            assert min(pct["RR"], pct["RL"]) > NLC_DRIVE_VS_ROAD_PCT


@pytest.mark.slow
@pytest.mark.rig
def test_refuses_to_overwrite(compared, short_target):
    out, _ = compared
    r = CliRunner().invoke(main, ["compare", "--target", str(short_target), "-o", str(out)])
    assert r.exit_code == 3
    assert "refusing to overwrite" in r.output and r.output.count("\n") == 1


def test_bad_options_one_line(short_target, tmp_path):
    for args in (["--target", str(short_target), "--speeds", "35mph,55mph"],
                 ["--controllers", "lqr"], ["--speeds", "fast"], ["--methods", "classic,magic"]):
        r = CliRunner().invoke(main, ["compare", *args, "-o", str(tmp_path / "o")])
        assert r.exit_code == 1, (args, r.output)
        assert r.output.startswith("rpc: error:") and r.output.count("\n") == 1, r.output
    assert not (tmp_path / "o" / "report.md").exists()


def test_metrics_on_known_numbers():
    hist = [{"max_error_pct": e, "error_pct": {"a": e}, "accepted": True}
            for e in (20.0, 8.0, 4.0, 1.9, 1.0, 0.99)]
    m = run_metrics(hist)
    assert m["iterations_to_5pct"] == 3 and m["iterations_to_2pct"] == 4
    assert m["floor_pct"] == 0.99 and m["floor_iteration"] == 6 and m["floor_reached_at"] == 5
    assert m["contraction"] == pytest.approx((1.0 / 20.0) ** 0.25)
    assert m["contraction_per_iteration"][0] == pytest.approx(0.4)
    assert m["stalled"] is True
    assert iterations_to([3.0], 2.0) is None


def test_drive_vs_road_known_offset():
    fs, n = 1024.0, 4096
    t = np.arange(n) / fs
    road = np.vstack([np.sin(2 * np.pi * 2 * t)] * 4) * 1e-3
    same = drive_vs_road(road, road, fs, (0.5, 50))
    assert max(same["rms_diff_mm"].values()) < 1e-12
    off = road + 0.1 * np.sin(2 * np.pi * 10 * t) * 1e-3 + 5e-3      # out-of-band DC is ignored
    d = drive_vs_road(off, road, fs, (0.5, 50))
    assert d["rms_diff_pct"]["FL"] == pytest.approx(10.0, rel=1e-6)
    assert np.allclose(band_limit(np.ones(n), fs, (0.5, 50)), 0, atol=1e-12)


def test_report_reading_is_computed_from_the_runs():
    """The 'why not half' paragraph states the runs' own numbers, not a fixed text."""
    from rpc.campaigns._compare_report import _why_not_half

    def run(method, worst, n5, n2):
        return {"controller": "nlc", "speed": "35mph", "method": method, "worst_error_pct": worst,
                "iterations_to_5pct": n5, "iterations_to_2pct": n2}

    rs = [run("classic", [30.0, 12.0, 6.0, 4.0, 1.5], 4, 5), run("improved", [30.0, 9.0, 3.0, 1.0], 3, 4)]
    (line,) = _why_not_half(rs, 0.7)
    assert "β = 0.7" in line and "1 − β = 0.30" in line
    assert "contracts it by 0.40 (classic, against 1 − β = 0.30) and 0.30 (improved)" in line
    assert "the laws part at iteration 2" in line
    assert "Halving classic's 4 iterations to 5 % would need iteration 2 within 5 %" in line
    # 5 to 2 %: halving needs iteration 2 within 2 %, one step of 2/30 from u0's 30 %
    assert "Halving classic's 5 iterations to 2 % would need iteration 2 within 2 %" in line
    assert f"a contraction of {2.0 / 30.0:.2f} per iteration" in line


def test_report_shows_the_models_prediction_beside_the_measurement():
    from rpc.campaigns._compare_report import _prediction_section

    r = {"controller": "nlc", "speed": "55mph", "method": "improved", "accepted": [True, True],
         "error_pct": [{"a": 20.0, "b": 10.0}, {"a": 6.0, "b": 3.0}],
         "predicted_error_pct": [{"a": 0.1, "b": 0.1}, {"a": 2.0, "b": 1.0}]}
    L = _prediction_section([r, {**r, "method": "classic", "predicted_error_pct": None}])
    text = "\n".join(L)
    assert "| 1 | 20.00 / 0.10 | 10.00 / 0.10 | - |" in text
    # (20 - 6) / (20 - 2): the model predicted more change than the rig made
    assert f"| 2 | 6.00 / 2.00 | 3.00 / 1.00 | {14 / 18:.2f} |" in text
    assert text.count("**NLC 55mph**") == 1


def test_a_workers_progress_line_is_one_write(monkeypatch, tmp_path):
    """Two workers printed "[nlc 55mph] identifying the rig ...[pid 55mph] identifying ..." on
    one line: print writes the text and its newline apart.  A line is now one write(2)."""
    import os
    import sys

    from rpc.campaigns import compare as compare_mod

    calls = []
    with open(tmp_path / "err.txt", "w") as fake:
        with monkeypatch.context() as m:
            m.setattr(sys, "stderr", fake)
            m.setattr(os, "write", lambda fd, b: calls.append((fd, b)) or len(b))
            compare_mod._say_line("rpc compare: [nlc 55mph] identifying the rig ...\n")
        fd = fake.fileno()
    assert calls == [(fd, b"rpc compare: [nlc 55mph] identifying the rig ...\n")]
