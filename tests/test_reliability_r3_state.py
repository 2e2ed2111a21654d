"""Issue 25 (reliability, round three), the saved state: a run file's content is checked by its
SHA-256 (case 5), a resumed run on the realistic rig is the uninterrupted run bit for bit (the
rig's oil temperature and noise run are saved, case 6), and a killed ``rpc compare`` leaves no
workers and no staging folder behind (case 7)."""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from cli_checks import assert_one_line, run_in  # noqa: E402


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


# -- inputs: the short road target and the ideal rig's FRF (tests/conftest.py) --------------------
@pytest.fixture(scope="module")
def files(tmp_path_factory, short_road_target, ideal_nlc_frf) -> dict[str, Path]:
    from rpc.io import write_frf
    from rpc.targets import write_road_target

    d = tmp_path_factory.mktemp("r3state")
    out = {"dir": d, "target": d / "target.h5", "frf": d / "frf.h5"}
    write_road_target(out["target"], short_road_target)      # 100 m at 20 m/s (conftest.py)
    write_frf(out["frf"], ideal_nlc_frf)
    return out


@pytest.fixture(scope="module")
def run_file(files, tmp_path_factory) -> Path:
    """One drive on the ideal rig, its run file (the FRF given: no identification)."""
    d = tmp_path_factory.mktemp("r3run")
    res = run_in(["iterate", "--target", files["target"], "--frf", files["frf"], "--rig", "ideal",
                "--max-iter", "1", "-o", "run.h5"], d)
    assert res.exit_code == 4, res.output
    return d / "run.h5"


def _overwrite_middle(path: Path, dataset: str, data: bytes) -> None:
    """Overwrite the middle of ``dataset``'s stored bytes with ``data`` (the file's layout kept)."""
    with h5py.File(path, "r") as f:
        ds = f[dataset]
        off, size = ds.id.get_offset(), ds.id.get_storage_size()
    assert off is not None and size > 2 * len(data)
    with open(path, "r+b") as fh:
        fh.seek(off + size // 2 - (size // 2) % 16)
        fh.write(data)


# -- case 5: a damaged run file is refused by validate and by --resume ---------------------------
@pytest.mark.rig
def test_damaged_run_file_is_refused_by_validate_and_resume(files, run_file, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(run_file.read_bytes())
    # 4 KB of the drive spectrum replaced by finite values: a 5.65e9 m drive, every sample valid
    _overwrite_middle(bad, "arrays/U", np.full(512, 5.65e9).tobytes())
    before = _sha(bad)
    res = run_in(["validate", bad], tmp_path)
    line = assert_one_line(res, 1, str(bad), "SHA-256")
    assert "damaged or edited" in line
    res = run_in(["iterate", "--target", files["target"], "--rig", "ideal", "--max-iter", "2", "--resume",
                "-o", bad], tmp_path)
    assert_one_line(res, 1, str(bad), "SHA-256")
    assert _sha(bad) == before                       # not rewritten
    # the samples of a signal, the settings in the metadata: all under the SHA-256
    sig = tmp_path / "sig.h5"
    sig.write_bytes(run_file.read_bytes())
    _overwrite_middle(sig, "signals/drive_final/data", np.full(4, 1e-3).tobytes())
    from rpc.io import SchemaError, read_run, validate

    assert any("SHA-256" in p for p in validate(sig))
    meta = tmp_path / "meta.h5"
    meta.write_bytes(run_file.read_bytes())
    with h5py.File(meta, "r+") as f:
        f.attrs["meta_json"] = f.attrs["meta_json"].replace('"tol_pct": 2.0', '"tol_pct": 20.0')
    with pytest.raises(SchemaError, match=re.escape(str(meta)) + ".*SHA-256"):
        read_run(meta)
    # the intact file is valid and says it was checked
    res = run_in(["validate", run_file], tmp_path)
    assert res.exit_code == 0 and "SHA-256 checked" in res.stdout, res.output


@pytest.mark.rig
def test_run_file_without_sha256_is_resumed_with_a_warning(files, run_file, tmp_path):
    """A run file of an earlier version (no SHA-256) is valid and resumes, saying it is unchecked."""
    old = tmp_path / "old.h5"
    old.write_bytes(run_file.read_bytes())
    with h5py.File(old, "r+") as f:
        del f.attrs["content_sha256"]
    res = run_in(["validate", old], tmp_path)
    assert res.exit_code == 0 and "no SHA-256" in res.stdout, res.output
    res = run_in(["iterate", "--target", files["target"], "--rig", "ideal", "--max-iter", "2", "--resume",
                "-o", old], tmp_path)
    assert res.exit_code in (0, 4), res.output
    assert "has no SHA-256" in res.stderr and "resumed unchecked" in res.stderr, res.stderr
    res = run_in(["validate", old], tmp_path)           # rewritten by this version: checked now
    assert res.exit_code == 0 and "SHA-256 checked" in res.stdout, res.output


def test_run_sha256_covers_arrays_signals_and_meta(tmp_path):
    from plant.signals import TimeHistory
    from rpc.io import SchemaError, read_run, validate, write_run

    th = TimeHistory(np.arange(12.0).reshape(2, 6), 100.0, ("a", "b"), ("m", "m"))
    p = write_run(tmp_path / "r.h5", {"U": np.arange(4) + 1j, "k": np.int64(3)}, {"target": th},
                  {"settings": {"tol_pct": 2.0}})
    assert validate(p) == [] and re.fullmatch(r"[0-9a-f]{64}", read_run(p).sha256)
    edits = [lambda f: f["arrays/U"].__setitem__(0, 2 + 1j),
             lambda f: f["arrays/k"].__setitem__((), 4),
             lambda f: f["signals/target/data"].__setitem__((0, 0), 0.5),
             lambda f: f["signals/target"].attrs.__setitem__("fs", 200.0),
             lambda f: f.attrs.__setitem__("meta_json", '{"settings": {"tol_pct": 20.0}}'),
             lambda f: f.attrs.__setitem__("content_sha256", "0" * 64),
             lambda f: f.attrs.__setitem__("content_sha256", "not a hash")]
    for i, edit in enumerate(edits):
        q = tmp_path / f"e{i}.h5"
        q.write_bytes(p.read_bytes())
        with h5py.File(q, "r+") as f:
            edit(f)
        problems = validate(q)
        assert len(problems) == 1 and "content_sha256" in problems[0], (i, problems)
        with pytest.raises(SchemaError, match=re.escape(str(q))):
            read_run(q)


# -- case 6: resume on the realistic rig == the uninterrupted run -------------------------------
def test_realistic_rig_state_carries_over(short_road_target):
    from innerloop import make_rig

    rig = make_rig("pid", "realistic")
    assert rig.carried_state() == {"seconds_played": 0.0, "runs": 0}
    other = make_rig("pid", "realistic")
    other.restore_carried_state({"seconds_played": 600.0, "runs": 7})
    assert other.carried_state() == {"seconds_played": 600.0, "runs": 7}
    assert other.oil_temperature > rig.oil_temperature
    for bad in ({"seconds_played": -1.0, "runs": 0}, {"seconds_played": 1.0, "runs": 1.5},
                {"seconds_played": float("nan"), "runs": 0}, {"runs": 2}, {"seconds_played": 1.0, "runs": 1, "x": 0}):
        with pytest.raises(ValueError):
            other.restore_carried_state(bad)
    ideal = make_rig("pid", "ideal")
    assert ideal.carried_state() == {}
    with pytest.raises(ValueError):
        ideal.restore_carried_state({"seconds_played": 1.0, "runs": 1})


@pytest.mark.parametrize("method", ["classic", "improved"])
@pytest.mark.rig
def test_resume_on_the_realistic_rig_is_the_uninterrupted_run(short_road_target, ideal_nlc_frf, tmp_path,
                                                              method):
    """Stopped after drive 2 (max_iter), resumed to 3: the same errors, drive and responses, bit
    for bit, as 3 drives in one go (before: the resumed rig restarted cold, run 0)."""
    from rpc.io import read_run, write_run
    from rpc.iteration import iterate

    tg = short_road_target.responses
    kw = dict(controller="nlc", rig="realistic", method=method, tol_pct=0.01)
    full = iterate(tg, frf=ideal_nlc_frf, max_iter=3, **kw)
    state = tmp_path / "run.h5"
    part = iterate(tg, frf=ideal_nlc_frf, max_iter=2, state_path=state, **kw)
    assert part.iterations == 2
    two = tmp_path / "two.h5"
    two.write_bytes(state.read_bytes())
    rest = iterate(tg, max_iter=3, state_path=state, resume=True, **kw)
    assert rest.iterations == 3
    for a, b in zip(full.history, rest.history):
        assert a["error_pct"] == b["error_pct"], (a["iteration"], a["error_pct"], b["error_pct"])
    np.testing.assert_array_equal(full.drive.data, rest.drive.data)
    np.testing.assert_array_equal(full.responses.data, rest.responses.data)
    saved = read_run(two).meta["rig_state"]
    assert saved["runs"] == 2 and saved["seconds_played"] > 0
    assert read_run(state).meta["rig_state"]["runs"] == 3
    if method != "classic":
        return
    old = tmp_path / "old.h5"                  # the same file as an earlier version wrote it
    run = read_run(two)
    meta = {k: v for k, v in run.meta.items() if k != "rig_state"}
    write_run(old, arrays=run.arrays, signals=run.signals, meta=meta)
    # a run file without the rig's state resumes, saying the rig restarts cold
    said: list[str] = []
    cold = iterate(tg, max_iter=3, state_path=old, resume=True, progress=said.append, **kw)
    assert any("does not hold the rig's state" in m for m in said), said
    assert cold.history[2]["error_pct"] != full.history[2]["error_pct"]


# -- case 7: a killed compare leaves no workers and no staging folder ----------------------------
def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (OSError, IndexError):
        return False


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
@pytest.mark.rig
def test_killed_compare_leaves_no_workers_and_the_next_run_cleans_up(files, tmp_path):
    out = tmp_path / "cmp"
    code = "import sys; from rpc.cli import main; sys.argv[0] = 'rpc'; main()"
    p = subprocess.Popen([sys.executable, "-c", code, "compare", "--target", str(files["target"]),
                          "--controllers", "nlc,pid", "--methods", "classic", "--max-iter", "1",
                          "--rig", "ideal", "--jobs", "2", "-o", str(out)],
                         cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 600 and p.poll() is None:
            workers = _children(p.pid)
            if len(workers) >= 2:
                break
            time.sleep(0.1)
        assert len(workers) >= 2 and p.poll() is None, "the workers did not start"
        time.sleep(1.0)                       # at work on their tasks
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 10 and any(_running(w) for w in workers):
            time.sleep(0.1)
        alive = [w for w in workers if _running(w)]
        assert not alive, f"workers {alive} outlived their killed parent"
    finally:
        for w in workers:
            if _running(w):
                os.kill(w, signal.SIGKILL)
        if p.poll() is None:
            p.kill()
            p.wait()
    staged = sorted(tmp_path.glob(".cmp.*.tmp"))
    assert staged, "the killed run had a staging folder"
    assert all(f".cmp.{p.pid}." in s.name for s in staged), staged     # its pid in the name
    # the next run (here one refused after it started) removes it and says so
    res = run_in(["compare", "--target", files["target"], "--methods", "nosuch", "--rig", "ideal",
                "-o", out], tmp_path)
    assert_one_line(res, 1, "unknown method")
    assert not any(s.exists() for s in staged), staged
    assert all(f"removed {s}" in res.stderr for s in staged), res.stderr
    assert not list(tmp_path.glob(".cmp.*"))


def test_staged_folder_removes_only_dead_runs_folders(tmp_path):
    from rpc.io._lock import StagedFolder

    final = tmp_path / "rep"
    dead, live = _dead_pid(), os.getppid()
    stale_tmp = tmp_path / f".rep.{dead}.abc123_x.tmp"
    stale_old = tmp_path / f".rep.{dead}.zz9.old"
    running = tmp_path / f".rep.{live}.qwerty12.tmp"
    earlier = tmp_path / ".rep.k2j4h5g6.tmp"
    other = tmp_path / f".report.{dead}.abcdefgh.tmp"          # another output's
    for d in (stale_tmp, stale_old, running, earlier, other):
        d.mkdir()
        (d / "f.txt").write_text("x")
    said: list[str] = []
    with StagedFolder(final, progress=said.append) as stage:
        assert re.fullmatch(rf"\.rep\.{os.getpid()}\.[A-Za-z0-9_]+\.tmp", stage.path.name)
    assert not stale_tmp.exists() and running.exists() and earlier.exists() and other.exists()
    # an aside copy of the previous folder is its only copy while the folder is missing
    assert stale_old.exists() and any("rename it back" in m and str(stale_old) in m for m in said), said
    final.mkdir()
    said.clear()
    with StagedFolder(final, progress=said.append):
        pass
    assert not stale_old.exists() and any(f"removed {stale_old}" in m for m in said), said
    assert any(str(running) in m and "still running" in m for m in said), said
    assert any(str(earlier) in m and "earlier version" in m for m in said), said
