"""The run's report in the browser (``rpc report``, :mod:`rpc.campaigns.html_report`): the run
file's record of every drive, the self-contained page, and the page opened in headless Chromium
(its plots drawn without a script error, a screenshot that is not blank).

The browser test skips only when no Chromium is installed and ``RPC_REQUIRE_BROWSER`` is unset;
``.ci/run`` installs it and sets the variable, so CI fails instead of skipping.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rpc.campaigns.html_report import ReportError, html_report, run_section, write_html_report
from rpc.cli import main
from rpc.io import read_run, validate, write_run
from rpc.iteration import iterate
from rpc.iteration._state import load_state

from test_iterate import STAND_IN, LinearRig, _target

#: the plots of one run's section on the stand-in run below: 5 criteria, 4 time, 4 PSD, 3 damage
#: bars, 4 rainflow, 3 of the final drive, the predicted error and the pre-play peak and rms
PLOTS_PER_RUN = 5 + 4 + 4 + 3 + 4 + 3 + 1 + 2


@pytest.fixture(scope="module")
def stand_in_run(tmp_path_factory) -> dict:
    """Three drives of the improved law on the linear stand-in (a 4 s target, the 1 s taper),
    saved to a run file; the stand-in keeps the drives it played."""
    d = tmp_path_factory.mktemp("report")
    rig = LinearRig()
    path = d / "run.h5"
    res = iterate(_target(rig), frf=rig.frf(phase_error_deg=20.0), simulate=rig, method="improved",
                  tol_pct=0.01, max_iter=3, state_path=path, **STAND_IN)
    assert res.iterations == 3 and not res.converged
    return {"dir": d, "path": path, "rig": rig, "result": res}


def test_run_file_keeps_every_drive_played(stand_in_run):
    run = read_run(stand_in_run["path"])
    rig = stand_in_run["rig"]
    assert validate(stand_in_run["path"]) == []
    names = sorted(k for k in run.arrays if k.startswith(("response_", "drive_")))
    assert names == ["drive_001", "drive_002", "drive_003", "response_001", "response_002", "response_003"]
    layout = run.meta["played"]
    assert layout["iterations"] == [1, 2, 3] and layout["dtype"] == "float32"
    for k in (1, 2, 3):
        drive, resp = run.arrays[f"drive_{k:03d}"], run.arrays[f"response_{k:03d}"]
        assert drive.dtype == np.float32 and resp.dtype == np.float32
        played = rig.drives[k - 1]
        assert drive.shape == played.shape == resp.shape
        # float32: 2^-24 of the peak (one rounding)
        scale = np.abs(played).max()
        assert np.abs(drive - played).max() <= 2 ** -23 * scale
        y = rig.response(played)
        assert np.abs(resp - y).max() <= 2 ** -23 * np.abs(y).max()
    # the final drive is drive 3's or the best one's: the record's
    fin = run.signals["drive_final"].data
    assert any(np.abs(run.arrays[f"drive_{k:03d}"] - fin).max() <= 2 ** -23 * np.abs(fin).max() for k in (1, 2, 3))
    # a resume reads the state, not the record of each drive
    st, *_ = load_state(stand_in_run["path"])
    assert sorted(st["played_arrays"]) == names and not any(k.startswith(("response_", "drive_")) for k in st)


def test_resumed_run_carries_the_earlier_drives(stand_in_run, tmp_path):
    path = tmp_path / "run.h5"
    path.write_bytes(stand_in_run["path"].read_bytes())
    before = read_run(path)
    rig = LinearRig()
    res = iterate(_target(rig), frf=rig.frf(phase_error_deg=20.0), simulate=rig, method="improved",
                  tol_pct=0.01, max_iter=4, state_path=path, resume=True, **STAND_IN)
    assert res.iterations == 4 and rig.calls == 1
    after = read_run(path)
    assert after.meta["played"]["iterations"] == [1, 2, 3, 4]
    for k in (1, 2, 3):
        for kind in ("drive", "response"):
            n = f"{kind}_{k:03d}"
            assert np.array_equal(after.arrays[n], before.arrays[n]), n
    assert np.abs(after.arrays["drive_004"] - rig.drives[0]).max() <= 2 ** -23 * np.abs(rig.drives[0]).max()
    assert "after 4 iterations" in after.meta["message"]     # not the saved run's "after 3"


def _without_records(src: Path, dst: Path) -> None:
    """``src`` as a run file of before the record of each drive (no response_NNN, drive_NNN)."""
    run = read_run(src)
    meta = {k: v for k, v in run.meta.items() if k not in ("played", "rig")}
    write_run(dst, arrays={k: v for k, v in run.arrays.items() if not k.startswith(("response_", "drive_"))},
              signals=run.signals, meta=meta)


def test_report_of_an_old_run_file_shows_the_final_drive(stand_in_run, tmp_path):
    old = tmp_path / "old.h5"
    _without_records(stand_in_run["path"], old)
    sec = run_section(old)
    res = stand_in_run["result"]
    best = max((r for r in res.records if r.accepted), key=lambda r: (-r.mean_error_pct, r.iteration))
    assert sec["iterations"] == [best.iteration] and not sec["head"]["records_kept"]
    assert sec["rest"]["per_drive"] == {} and sec["rest"]["final"]["ok"]
    assert sec["head"]["rig"] is None                                   # not recorded then
    page = html_report([old])
    assert "keeps the result's responses only" in page


def test_section_numbers(stand_in_run):
    sec = run_section(stand_in_run["path"])
    res = stand_in_run["result"]
    assert sec["iterations"] == [1, 2, 3] and sec["head"]["drives_played"] == 3
    assert sec["head"]["converged"] is False and sec["head"]["method"] == "improved"
    assert len(sec["records"]) == 3
    assert sec["records"][2]["error_pct"] == pytest.approx(res.records[2].error_pct, rel=1e-4)
    # every drive of the stand-in is tapered: at rest at both ends
    assert all(v["ok"] for v in sec["rest"]["per_drive"].values()) and sec["rest"]["final"]["ok"]
    t = sec["time"]
    assert not t["envelope"] and len(t["target"]) == 4 and sorted(t["drives"]) == ["1", "2", "3"]
    # the embedded error of the drive shown, decoded as the page decodes it, is the one measured
    import base64

    def dec(tr):
        return np.frombuffer(base64.b64decode(tr["b"]), "<i2") * tr["s"]
    k = sec["head"]["shown"]
    w0, w1 = (int(round(v * t["fs"])) for v in t["window_s"])
    for j, c in enumerate(sec["channels"]):
        e = dec(t["drives"][str(k)][j])[w0:w1] - dec(t["target"][j])[w0:w1]
        tgt = dec(t["target"][j])[w0:w1]
        got = 100 * np.sqrt(np.mean(e ** 2)) / np.sqrt(np.mean(tgt ** 2))
        # 16-bit quantisation: 3e-5 of the peak per sample, far below the 0.5 % asked here
        assert got == pytest.approx(res.records[k - 1].error_pct[c], rel=5e-3, abs=2e-3), c


def test_trace_budget_gives_envelopes(stand_in_run):
    sec = run_section(stand_in_run["path"], budget=1000, n_traces_total=4)
    t = sec["time"]
    assert t["envelope"] and sec["cap"] == 4096
    import base64
    tr = t["target"][0]
    assert len(base64.b64decode(tr["b"])) // 2 <= 4096 and tr["env"]
    # min then max of each bucket: the envelope holds the trace's extremes
    full = run_section(stand_in_run["path"])["time"]["target"][0]
    env = np.frombuffer(base64.b64decode(tr["b"]), "<i2") * tr["s"]
    raw = np.frombuffer(base64.b64decode(full["b"]), "<i2") * full["s"]
    assert env.max() == pytest.approx(raw.max(), rel=1e-3) and env.min() == pytest.approx(raw.min(), rel=1e-3)
    # the error of the result's drive is embedded then (a difference of envelopes is none)
    assert len(t["error"]) == 4 and t["error"][0]["env"]
    assert "error" not in run_section(stand_in_run["path"])["time"]


_EXTERNAL = re.compile(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", re.I)


def _check_self_contained(page: str) -> None:
    assert not _EXTERNAL.search(page), _EXTERNAL.search(page)
    assert "<link" not in page.lower() and not re.search(r"<script[^>]*\bsrc\s*=", page, re.I)
    assert "@import" not in page and "url(" not in page


def test_report_is_self_contained_and_small(stand_in_run, tmp_path):
    out = write_html_report(stand_in_run["path"], tmp_path / "report.html")
    page = out.read_text(encoding="utf-8")
    _check_self_contained(page)
    # 4 channels x (target + 3 drives) + 4 drive corners, 6144 samples (4 s + 2 x 1 s) at 16 bits
    assert out.stat().st_size < 1_000_000
    data = json.loads(re.search(r'<script type="application/json" id="rpc-data">(.*?)</script>', page, re.S)
                      .group(1).replace("<\\/", "</"))
    assert len(data["runs"]) == 1
    with pytest.raises(FileExistsError):
        write_html_report(stand_in_run["path"], out)
    # the checker catches what it is for
    for bad in ('<img src="https://example.org/x.png">', "<script src='//cdn.example.org/x.js'></script>"):
        with pytest.raises(AssertionError):
            _check_self_contained(page + bad)


def test_rpc_report_cli(stand_in_run, tmp_path):
    r = CliRunner()
    out = tmp_path / "r.html"
    res = r.invoke(main, ["report", str(stand_in_run["path"]), "-o", str(out)])
    assert res.exit_code == 0 and out.exists(), res.output
    res = r.invoke(main, ["report", str(stand_in_run["path"]), "-o", str(out)])
    assert res.exit_code == 3 and "--force" in res.output
    assert r.invoke(main, ["report", str(stand_in_run["path"]), "-o", str(out), "--force"]).exit_code == 0
    res = r.invoke(main, ["report", str(tmp_path / "none.h5"), "-o", str(tmp_path / "x.html")])
    assert res.exit_code == 1 and "no such file" in res.output and "Traceback" not in res.output
    empty = tmp_path / "empty"
    empty.mkdir()
    res = r.invoke(main, ["report", str(empty), "-o", str(tmp_path / "x.html")])
    assert res.exit_code == 1 and "no run file" in res.output
    with pytest.raises(ReportError, match="one of the run files"):
        write_html_report(stand_in_run["path"], stand_in_run["path"], force=True)


def test_report_of_a_folder(stand_in_run, tmp_path):
    d = tmp_path / "cmp"
    d.mkdir()
    shutil.copy(stand_in_run["path"], d / "run_nlc_improved_55mph.h5")
    _without_records(stand_in_run["path"], d / "run_nlc_classic_55mph.h5")
    (d / "results.json").write_text(json.dumps({"results": [
        {"controller": "nlc", "speed": "55mph", "method": "improved", "iterations_played": 3,
         "iterations_to_5pct": 2, "iterations_to_2pct": None, "final_error_pct": 2.5, "contraction": 0.4,
         "run_file": str(d / "run_nlc_improved_55mph.h5")}]}))
    (d / "notes.h5").write_bytes(b"not hdf5")          # not a run file: left out
    res = CliRunner().invoke(main, ["report", str(d), "-o", str(tmp_path / "cmp.html"), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert [Path(p).name for p in info["runs"]] == ["run_nlc_classic_55mph.h5", "run_nlc_improved_55mph.h5"]
    page = (tmp_path / "cmp.html").read_text()
    data = json.loads(re.search(r'<script type="application/json" id="rpc-data">(.*?)</script>', page, re.S)
                      .group(1).replace("<\\/", "</"))
    assert [r["head"]["file"] for r in data["runs"]] == ["run_nlc_classic_55mph.h5", "run_nlc_improved_55mph.h5"]
    assert data["results"][0]["iterations_played"] == 3 and data["results"][0]["iterations_to_2pct"] is None


# --- the browser ---------------------------------------------------------------------------------
def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def browser() -> str:
    path = _chromium()
    if path is None:
        if os.environ.get("RPC_REQUIRE_BROWSER"):
            pytest.fail("RPC_REQUIRE_BROWSER is set and no chromium is installed (apt-get install chromium)")
        pytest.skip("no chromium installed (set RPC_REQUIRE_BROWSER=1 to fail instead)")
    return path


def _headless(browser: str, page: Path, *args: str) -> subprocess.CompletedProcess:
    """``page`` opened in headless Chromium (its own profile folder), ``args`` the action."""
    profile = page.parent / f".chromium-{page.stem}"
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--hide-scrollbars",
           "--disable-extensions", "--disable-background-networking", f"--user-data-dir={profile}",
           "--window-size=1400,2200", "--virtual-time-budget=15000", *args, page.resolve().as_uri()]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _status(dom: str) -> tuple[int, int, int, str]:
    m = re.search(r'<div id="status"[^>]*>rendered (\d+) of (\d+) plots, (\d+) errors([^<]*)</div>', dom)
    assert m, "no status marker in the page: " + dom[:300]
    return int(m.group(1)), int(m.group(2)), int(m.group(3)), m.group(4)


#: dragged across the middle fifth of the first time plot, then double-clicked
_ZOOM_TEST = """<script>(function(){
var p=window.rpcReport.plots.filter(function(q){return q.o.group==="time0";})[0],c=p.c,r=c.getBoundingClientRect();
function ev(t,f){(t==="mouseup"?window:c).dispatchEvent(new MouseEvent(t,{clientX:r.left+f*r.width,clientY:r.top+r.height/2,bubbles:true}));}
ev("mousedown",0.4);ev("mousemove",0.5);ev("mouseup",0.6);
var v=p.view,peers=p.peers(),same=peers.length>1&&peers.every(function(q){return q.view&&q.view[0]===v[0]&&q.view[1]===v[1];});
c.dispatchEvent(new MouseEvent("dblclick",{bubbles:true}));
var d=document.createElement("div");d.id="zoomtest";
d.textContent="zoom "+(v?v[0].toFixed(4)+" "+v[1].toFixed(4):"none")+" together "+same+" reset "+peers.every(function(q){return q.view===null;});
document.body.appendChild(d);})();</script>"""


def test_report_renders_in_headless_chromium(browser, stand_in_run, tmp_path):
    page = write_html_report(stand_in_run["path"], tmp_path / "report.html")
    zoom = tmp_path / "zoom.html"
    zoom.write_text(page.read_text().replace("</body>", _ZOOM_TEST + "</body>"))
    out = _headless(browser, zoom, "--dump-dom")
    assert out.returncode == 0, out.stderr[-2000:]
    drawn, total, errors, why = _status(out.stdout)
    assert errors == 0, why
    assert drawn == total == PLOTS_PER_RUN
    # a drag zooms every channel's time plot to what it covered; a double-click resets them
    m = re.search(r'<div id="zoomtest">zoom ([-\d.]+) ([-\d.]+) together (\w+) reset (\w+)</div>', out.stdout)
    assert m, out.stdout[-500:]
    a, b = float(m.group(1)), float(m.group(2))
    span = stand_in_run["result"].meta["test_samples"] / 1024.0 + 2.0      # 4 s + the two 1 s pads
    assert 0.3 * span < a < b < 0.7 * span and b - a < 0.3 * span
    assert m.group(3) == "true" and m.group(4) == "true"
    shot = tmp_path / "report.png"
    out = _headless(browser, page, f"--screenshot={shot}")
    assert out.returncode == 0 and shot.is_file(), out.stderr[-2000:]
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from matplotlib.image import imread

    img = imread(shot)[..., :3]
    assert img.shape[0] == 2200 and img.shape[1] == 1400
    # not blank: many pixels away from the background, and colour (the plots' lines)
    background = np.median(img.reshape(-1, 3), axis=0)
    away = np.abs(img - background).sum(axis=2) > 0.1
    assert away.mean() > 0.05
    chroma = img.max(axis=2) - img.min(axis=2)
    assert (chroma > 0.3).mean() > 0.002


def test_status_marker_counts_script_errors(browser, stand_in_run, tmp_path):
    """The marker the browser test reads does see an error: a page whose data lacks a field, and
    a script error after the report's own script."""
    page = tmp_path / "broken.html"
    text = html_report([stand_in_run["path"]])
    text = text.replace('"psd":{"f":', '"psd_gone":{"f":', 1)
    page.write_text(text.replace("</body>", "<script>null.x;</script></body>"))
    out = _headless(browser, page, "--dump-dom")
    drawn, total, errors, why = _status(out.stdout)
    assert errors >= 2 and why, out.stdout[-500:]


@pytest.mark.rig
def test_rpc_iterate_html(short_road_target, ideal_nlc_frf, tmp_path, monkeypatch):
    """``rpc iterate --html``: the report beside the run file (the ideal rig, the 5 s road, the
    FRF given: two drives, no identification)."""
    from rpc.io import write_frf
    from rpc.targets import write_road_target

    write_road_target(tmp_path / "target.h5", short_road_target)
    write_frf(tmp_path / "frf.h5", ideal_nlc_frf)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "r.html").write_text("old")
    args = ["iterate", "--target", "target.h5", "--frf", "frf.h5", "--rig", "ideal", "--max-iter", "2",
            "-o", "run.h5", "--html", "r.html"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 3 and not (tmp_path / "run.h5").exists()      # refused before any work
    res = CliRunner().invoke(main, args + ["--force"])
    assert res.exit_code in (0, 4), res.output
    assert "wrote r.html" in res.output
    sec = run_section(tmp_path / "run.h5")
    assert sec["head"]["rig"] == "ideal" and sec["head"]["vehicle"] and sec["iterations"] == [1, 2]
    _check_self_contained((tmp_path / "r.html").read_text())
