"""Issue 25, reliability round three: files lost or overwritten, CSV formula injection, one JSON
document per call.

Each case runs the ``rpc`` command the way the issue's report did: the exit code, one error line
naming the problem, and every file that existed before byte for byte as it was (or the right
result).  The refusals come before any work, so these tests play no drive; the disk-full cases
drive one external iteration call on a synthetic target and FRF (a few seconds).
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest

from plant.channels import SPINDLE_CHANNELS, drive_channels
from plant.signals import TimeHistory
from cli_checks import assert_one_line, run_in, snapshot  # noqa: E402


def _no_work(monkeypatch) -> None:
    """Any identification or rig run fails the test: a refusal must come before the work."""
    import rpc.identify
    import rpc.lab.play

    def boom(*a, **k):
        raise AssertionError("work started before the refusal")
    monkeypatch.setattr(rpc.identify, "identify_rig", boom)
    monkeypatch.setattr(rpc.lab.play, "play_on_simulated_rig", boom)


def _drive(seconds: float = 2.0, fs: float = 1024.0) -> TimeHistory:
    t = np.arange(int(seconds * fs)) / fs
    fade = np.sin(np.pi * t / t[-1]) ** 2
    return TimeHistory(np.array([1e-3 * np.sin(2 * np.pi * f * t) * fade for f in (1.5, 2.0, 2.5, 3.0)]),
                       fs, drive_channels(), ("m",) * 4)


def _frf(path: Path) -> Path:
    """A diagonal FRF, accelerations over positions ((2 pi f)^2), 0.25-60 Hz."""
    from identification import FrequencyResponse
    from rpc.io import write_frf

    f = np.arange(0.25, 60.01, 0.25)
    H = (np.eye(4)[:, :, None] * (2 * np.pi * f) ** 2).astype(complex)
    write_frf(path, FrequencyResponse(f, H, drive_channels(), input_units=("m",) * 4,
                                      output_names=SPINDLE_CHANNELS, output_units=("m/s^2",) * 4))
    return path


def _target(path: Path, seconds: float = 6.0, fs: float = 1024.0) -> Path:
    """Band-limited (5-30 Hz) spindle accelerations, 1 m/s^2 rms: a target the FRF can follow
    within the drive limits."""
    from scipy.signal import butter, sosfiltfilt

    from rpc.io import write_signals

    sos = butter(4, [5, 30], btype="band", fs=fs, output="sos")
    y = sosfiltfilt(sos, np.random.default_rng(0).standard_normal((4, int(seconds * fs))), axis=1)
    y /= np.std(y, axis=1, keepdims=True)
    write_signals(path, {"responses": TimeHistory(y, fs, SPINDLE_CHANNELS, ("m/s^2",) * 4)})
    return path


@pytest.fixture
def play_files(tmp_path) -> dict[str, Path]:
    from rpc.io import write_timehistory_any

    d = tmp_path / "in"
    d.mkdir()
    drv = Path(write_timehistory_any(d / "drive.drv", _drive()))
    return {"dir": d, "drive": drv, "frf": _frf(d / "frf.h5")}


# -- 1. rpc play: the output is the drive or the FRF ------------------------------------------------
@pytest.mark.parametrize("which, label", [("drive", "drive"), ("frf", "FRF")])
@pytest.mark.parametrize("how", ["same", "symlink"])
def test_play_output_is_an_input_refused_even_with_force(play_files, tmp_path, monkeypatch, which, label,
                                                         how):
    _no_work(monkeypatch)
    before = snapshot(play_files["dir"])
    out = play_files[which]
    if how == "symlink":
        out = tmp_path / ("link" + out.suffix)
        out.symlink_to(play_files[which])
    args = ["play", play_files["drive"], "-o", out, "--force", "--rig", "ideal"]
    if which == "frf":
        args += ["--frf", play_files["frf"]]
    res = run_in(args, tmp_path)
    assert_one_line(res, 1, f"the output is the {label} file")
    assert snapshot(play_files["dir"]) == before


# -- 2. identify --external: the output is the lab's recording (or drive) --------------------------
@pytest.fixture
def lab(tmp_path) -> Path:
    """A lab folder with an identification drive and its recorded response (content not read:
    every refusal comes first)."""
    from rpc.io import write_signals, write_timehistory_any

    d = tmp_path / "lab"
    d.mkdir()
    write_timehistory_any(d / "excitation.drv", _drive())
    write_signals(d / "excitation_response.h5",
                  {"responses": TimeHistory(np.zeros((4, 2048)), 1024.0, SPINDLE_CHANNELS, ("m/s^2",) * 4)})
    return d


@pytest.mark.parametrize("how", ["same", "symlink", "hardlink", "not-yet-recorded"])
def test_identify_external_output_is_the_recording_refused(lab, tmp_path, monkeypatch, how):
    _no_work(monkeypatch)
    rec = lab / "excitation_response.h5"
    before = snapshot(lab)
    out = rec
    if how == "symlink":
        out = tmp_path / "frf.h5"
        out.symlink_to(rec)
    elif how == "hardlink":
        out = tmp_path / "frf.h5"
        os.link(rec, out)
    elif how == "not-yet-recorded":       # the first call: the lab will record it there
        rec.unlink()
        before = snapshot(lab)
    res = run_in(["identify", "--external", lab, "-o", out, "--force", "--no-plots"], tmp_path)
    assert_one_line(res, 1, "the output is the lab's recorded response file")
    assert snapshot(lab) == before


def test_identify_external_output_is_the_target_refused(lab, tmp_path, monkeypatch):
    _no_work(monkeypatch)
    tg = _target(tmp_path / "t.h5")
    before = snapshot(tmp_path)
    res = run_in(["identify", "--external", lab, "--target", tg, "-o", tg, "--force"], tmp_path)
    assert_one_line(res, 1, "the output is the target file")
    assert snapshot(tmp_path) == before


# -- 3. files written beside -o follow -o's no-overwrite rule ------------------------------------------
@pytest.mark.parametrize("plot", ["p_frf.png", "p_coherence.png", "p_distortion.png"])
def test_identify_refuses_an_existing_plot_before_any_work(tmp_path, monkeypatch, plot):
    _no_work(monkeypatch)
    (tmp_path / "id").mkdir()
    (tmp_path / "id" / plot).write_bytes(b"an earlier plot\n")
    before = snapshot(tmp_path)
    res = run_in(["identify", "--controller", "nlc", "--rig", "ideal", "-o", "id/p.h5"], tmp_path)
    assert_one_line(res, 3, f"id/{plot}: file exists; refusing to overwrite")
    assert snapshot(tmp_path) == before
    # --no-plots writes none of them: nothing to refuse (the work starts, here it is stopped)
    res = run_in(["identify", "--controller", "nlc", "--rig", "ideal", "-o", "id/p.h5", "--no-plots"], tmp_path)
    assert "work started" in res.stderr


def test_identify_both_refuses_an_existing_plot_of_either(tmp_path, monkeypatch):
    _no_work(monkeypatch)
    (tmp_path / "p_pid_coherence.png").write_bytes(b"an earlier plot\n")
    before = snapshot(tmp_path)
    res = run_in(["identify", "--controller", "both", "--rig", "ideal", "-o", "p.h5"], tmp_path)
    assert_one_line(res, 3, "p_pid_coherence.png: file exists")
    assert snapshot(tmp_path) == before


def test_identify_external_refuses_an_existing_plot_before_writing_the_drive(tmp_path):
    (tmp_path / "p_frf.png").write_bytes(b"an earlier plot\n")
    before = snapshot(tmp_path)
    res = run_in(["identify", "--external", "lab", "-o", "p.h5"], tmp_path)
    assert_one_line(res, 3, "p_frf.png: file exists")
    assert snapshot(tmp_path) == before and not (tmp_path / "lab").exists()


def test_write_identification_refuses_an_existing_plot_and_writes_nothing(tmp_path):
    """The library's rule is the command's: the plot is checked before the FRF file is written
    (the check comes before the result is even looked at)."""
    from rpc.identify import plot_files, write_identification
    from rpc.io import OutputExistsError

    out = tmp_path / "p.h5"
    assert [p.name for p in plot_files(out)] == ["p_frf.png", "p_coherence.png", "p_distortion.png"]
    (tmp_path / "p_distortion.png").write_bytes(b"an earlier plot\n")
    with pytest.raises(OutputExistsError, match="p_distortion.png"):
        write_identification(None, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p_distortion.png"]


def test_iterate_external_refuses_a_stale_safety_sidecar(tmp_path):
    """The external loop writes drive_NNN.safety.json beside each drive: a fresh run refuses a
    folder that holds one (as it refuses a drive or a response), with or without --force."""
    tg, frf = _target(tmp_path / "t.h5"), _frf(tmp_path / "frf.h5")
    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "drive_001.safety.json").write_text('{"an": "earlier run"}\n')
    before = snapshot(tmp_path)
    for force in ([], ["--force"]):
        res = run_in(["iterate", "--target", tg, "--frf", frf, "--external", "lab", "-o", "run.h5",
                    "--taper", "0", "--band", "5-30Hz", *force], tmp_path)
        assert_one_line(res, 3, "already holds drive_001.safety.json")
        assert snapshot(tmp_path) == before


@pytest.mark.parametrize("how", ["response name", "link to a response"])
def test_iterate_external_run_file_is_not_a_response(tmp_path, how):
    """Related to case 2 (an output that is the lab's recording): the run file may not take a
    response's name in the lab folder, directly or through a link."""
    tg, frf = _target(tmp_path / "t.h5"), _frf(tmp_path / "frf.h5")
    (tmp_path / "lab").mkdir()
    run = tmp_path / "lab" / "response_001.h5"
    if how == "link to a response":
        run = tmp_path / "run.h5"
        run.symlink_to(tmp_path / "lab" / "response_001.h5")     # the lab will record there
    before = snapshot(tmp_path)
    res = run_in(["iterate", "--target", tg, "--frf", frf, "--external", "lab", "-o", run,
                "--taper", "0", "--band", "5-30Hz"], tmp_path)
    assert_one_line(res, 1, "the run file is named as a response")
    assert snapshot(tmp_path) == before and not list((tmp_path / "lab").iterdir())


def test_iterate_drive_file_is_not_the_run_file_through_a_link(tmp_path, monkeypatch):
    import rpc.iteration

    def boom(*a, **k):
        raise AssertionError("work started before the refusal")
    monkeypatch.setattr(rpc.iteration, "iterate", boom)
    tg = _target(tmp_path / "t.h5")
    (tmp_path / "link.h5").symlink_to(tmp_path / "run.h5")
    res = run_in(["iterate", "--target", tg, "-o", "run.h5", "--drive", "link.h5", "--rig", "ideal"], tmp_path)
    assert_one_line(res, 1, "the output is the run file")


# -- 4. rpc road writes HDF5 only -------------------------------------------------------------------
@pytest.mark.parametrize("name", ["x.rsp", "x.drv", "x.csv", "x.txt"])
def test_road_refuses_a_non_hdf5_name_before_simulating(tmp_path, monkeypatch, name):
    import rpc.targets

    def boom(*a, **k):
        raise AssertionError("the road was simulated before the refusal")
    monkeypatch.setattr(rpc.targets, "make_road_target", boom)
    res = run_in(["road", "--length", "100m", "-o", name], tmp_path)
    assert_one_line(res, 1, f"{name}: a road target is written as HDF5")
    assert "rpc convert" in res.stderr
    assert not list(tmp_path.iterdir())


def test_write_road_target_refuses_a_non_hdf5_name(tmp_path, short_road_target):
    from plant.errors import InputError
    from rpc.targets import write_road_target

    with pytest.raises(InputError, match="HDF5"):
        write_road_target(tmp_path / "x.rsp", short_road_target)
    assert not list(tmp_path.iterdir())


# -- 8. disk full during an external iterate call: nothing of the call is left ---------------------
@pytest.fixture
def ext(tmp_path) -> dict[str, Path]:
    return {"dir": tmp_path, "target": _target(tmp_path / "t.h5"), "frf": _frf(tmp_path / "frf.h5")}


def _iterate_ext(ext, *extra):
    return run_in(["iterate", "--target", ext["target"], "--frf", ext["frf"], "--external", "lab",
                 "-o", "run.h5", "--taper", "0", "--band", "5-30Hz", *extra], ext["dir"])


def _enospc(*a, **k):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "run.h5")


@pytest.mark.parametrize("fault", ["run file", "safety sidecar"])
def test_external_iterate_disk_full_leaves_nothing(ext, monkeypatch, fault):
    import rpc.io
    import rpc.lab.drivefile

    if fault == "run file":
        monkeypatch.setattr(rpc.io, "write_run", _enospc)
    else:
        monkeypatch.setattr(rpc.lab.drivefile, "write_safety_sidecar", _enospc)
    before = snapshot(ext["dir"])
    res = _iterate_ext(ext)
    assert_one_line(res, 1, "no space left on device")
    lab = ext["dir"] / "lab"
    assert sorted(p.name for p in lab.iterdir()) == [], "the call left files behind"
    assert snapshot(ext["dir"]) == before
    monkeypatch.undo()                     # space freed: the same command starts the run
    res = _iterate_ext(ext)
    assert res.exit_code == 5, res.output + res.stderr
    assert sorted(p.name for p in lab.iterdir()) == ["drive_001.drv", "drive_001.safety.json"]


def test_external_iterate_disk_full_at_convergence_leaves_the_run_as_it_was(ext, monkeypatch):
    import shutil

    import rpc.io

    assert _iterate_ext(ext).exit_code == 5
    shutil.copy(ext["target"], ext["dir"] / "lab" / "response_001.h5")    # a perfect response
    before = snapshot(ext["dir"])
    monkeypatch.setattr(rpc.io, "write_run", _enospc)
    res = _iterate_ext(ext)
    assert_one_line(res, 1, "no space left on device")
    assert snapshot(ext["dir"]) == before           # no drive_final.drv, the run file unchanged
    monkeypatch.undo()
    res = _iterate_ext(ext, "--json")
    assert res.exit_code == 0, res.output + res.stderr
    assert json.loads(res.stdout)["external"]["status"] == "converged"
    assert (ext["dir"] / "lab" / "drive_final.drv").exists()


# -- 9. CSV formula injection ------------------------------------------------------------------------
NAMES = ('=HYPERLINK("http://example.com/x","click")', "+SUM(A1)", "-2+3", "@cmd", "\tTAB", "'quoted",
         "''=two", "plain", "a=b")


def test_csv_escapes_formula_names_and_reads_them_back(tmp_path):
    import csv

    from rpc.io import read_csv, write_csv

    th = TimeHistory(np.arange(2 * len(NAMES), dtype=float).reshape(len(NAMES), 2), 100.0, NAMES,
                     ("m",) * len(NAMES))
    p = write_csv(tmp_path / "a.csv", th)
    header = next(r for r in csv.reader(p.read_text().splitlines()) if not r[0].startswith("#"))
    # what a spreadsheet sees: no cell starts with a formula character
    assert all(not c.startswith(("=", "+", "-", "@", "\t", "\r")) for c in header), header
    assert header[1:] == ["'" + n if n[0] in "=+-@\t'" else n for n in NAMES]
    back = read_csv(p)
    assert back.names == NAMES and np.array_equal(back.data, th.data)


def test_csv_without_the_toolkit_line_keeps_its_names(tmp_path):
    from rpc.io import read_csv

    p = tmp_path / "foreign.csv"
    p.write_text("time,'=x,'y\n[s],[m],[m]\n0,1,2\n0.01,1,2\n")
    assert read_csv(p).names == ("'=x", "'y")


def test_convert_escapes_a_formula_channel(tmp_path):
    from rpc.io import read_csv, write_signals

    th = TimeHistory(np.ones((2, 8)), 100.0, ("=HYPERLINK(\"http://x\")", "ok"), ("m", "m"))
    write_signals(tmp_path / "in.h5", {"signals": th})
    res = run_in(["convert", "in.h5", "out.csv"], tmp_path)
    assert res.exit_code == 0, res.output + res.stderr
    assert "\"'=HYPERLINK(\"\"http://x\"\")\",ok" in (tmp_path / "out.csv").read_text()
    assert read_csv(tmp_path / "out.csv").names == th.names


# -- 10. --json: exactly one document ----------------------------------------------------------------
@pytest.mark.parametrize("args", [["validate", "--json", "nosuch.h5"], ["validate", "--json", "bad.h5"],
                                  ["convert", "--json", "nosuch.h5", "o.csv"]])
def test_json_error_is_one_document(tmp_path, args):
    (tmp_path / "bad.h5").write_bytes(b"not an HDF5 file\n" * 8)
    res = run_in(args, tmp_path)
    assert res.exit_code == 1
    doc = json.loads(res.stdout)                 # raises on a second document
    assert doc["ok"] is False and doc["exit_code"] == 1 and args[2] in doc["error"]
    assert res.stderr.count("error:") == 1


def test_json_waiting_call_is_one_document(tmp_path):
    # the FRF in the lab folder, which the first call creates: the plots' check lets it be
    res = run_in(["identify", "--external", "lab", "-o", "lab/p.h5", "--json"], tmp_path)
    assert res.exit_code == 5, res.output + res.stderr
    assert json.loads(res.stdout)["status"] == "waiting"


def test_convert_disk_full_is_the_common_one_line(tmp_path, monkeypatch):
    """``rpc convert`` on a full disk says what every command says (the public name, no temporary
    file's name, no errno text), and leaves nothing behind."""
    import rpc.io.formats

    src = tmp_path / "in.csv"
    th = TimeHistory(np.zeros((1, 64)) + np.arange(64.0), 256.0, ["spindle_FL_acc"], ["m/s^2"])
    rpc.io.write_csv(src, th)
    before = snapshot(tmp_path)

    def full(path, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), os.fspath(tmp_path / ".out.h5.ab12cd34.tmp"))
    monkeypatch.setattr(rpc.io.formats, "write_timehistory_any", full)
    res = run_in(["convert", src, tmp_path / "out.h5"], tmp_path)
    assert_one_line(res, 1, "no space left on device")
    assert ".tmp" not in res.output and "Errno" not in res.output, res.output
    assert snapshot(tmp_path) == before
