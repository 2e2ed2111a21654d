"""The external rig (issue 13): ``rpc play``, ``rpc identify --external``, ``rpc iterate --external``.

``rpc play`` stands in for the lab: the loop of files must give what the simulated loop gives,
and every bad response must be refused with one line, the run file byte for byte as it was.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from plant.imperfections import DEFAULT_RIG
import pytest
from click.testing import CliRunner

from plant.channels import PLATE_CHANNELS, SPINDLE_CHANNELS, drive_channels
from plant.signals import TimeHistory
from rpc.cli import main
from rpc.io import read_frf, read_rpc3, read_run, read_timehistory_any, write_timehistory_any
from rpc.targets import TARGET_CHANNELS, make_road_target, write_road_target


def rpc(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def road(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("road") / "road.h5"
    write_road_target(p, make_road_target(length_m=200.0))
    return p


def small_drive(seconds=4.0, fs=1024.0) -> TimeHistory:
    t = np.arange(int(seconds * fs)) / fs
    fade = np.sin(np.pi * t / t[-1]) ** 2
    data = np.array([1e-3 * np.sin(2 * np.pi * f * t) * fade for f in (1.5, 2.0, 2.5, 3.0)])
    return TimeHistory(data, fs, drive_channels(), ("m",) * 4)


# -- rpc play --------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".rsp", ".h5", ".csv"])
def test_play_round_trip(tmp_path, suffix):
    from rpc.lab import play_on_simulated_rig

    drv = write_timehistory_any(tmp_path / "d.drv", small_drive(), data_type="float32")
    out = tmp_path / f"r{suffix}"
    res = rpc("play", drv, "-o", out, "--controller", "pid", "--seed", 3, "--json")
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["seed"] == 3 and info["rig"] == DEFAULT_RIG and info["limits_ok"]
    got = read_timehistory_any(out)
    want, _ = play_on_simulated_rig(read_rpc3(drv), controller="pid", seed=3)     # the same seed: the same noise
    # a lab's record: the responses and the plates' LVDTs (the improved law's physical model)
    assert got.names == TARGET_CHANNELS + PLATE_CHANNELS and got.units == want.units
    assert got.fs == 1024.0 and got.n_samples == 4096
    tol = np.max(np.abs(want.data), axis=1, keepdims=True) / 32752 if suffix == ".rsp" else 1e-12
    assert np.all(np.abs(got.data - want.data) <= tol + 1e-15)
    assert rpc("play", "--rig", "ideal", drv, "-o", out).exit_code == 3          # exists


def test_play_refusals(tmp_path):
    drv = write_timehistory_any(tmp_path / "d.drv", small_drive())
    assert rpc("play", drv, "-o", tmp_path / "r.rsp", "--rig", "lab").exit_code == 2   # realistic exists (docs/realistic.md)
    big = small_drive()
    big = TimeHistory(big.data * 200, big.fs, big.names, big.units)       # 200 mm peaks
    bad = write_timehistory_any(tmp_path / "big.drv", big)
    res = rpc("play", "--rig", "ideal", bad, "-o", tmp_path / "r.rsp")
    assert res.exit_code == 1 and "over the limit" in res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("rpc: error: drive over the limit")
    assert not (tmp_path / "r.rsp").exists()
    other = TimeHistory(small_drive().data, 1024.0, ("a", "b", "c", "d"), ("m",) * 4)
    res = rpc("play", "--rig", "ideal", write_timehistory_any(tmp_path / "o.drv", other), "-o", tmp_path / "r.rsp")
    assert res.exit_code == 1 and "drive_FL_pos" in res.stderr


# -- the loop of files ------------------------------------------------------------------------
def identify_external(road, lab, frf, controller):
    res = rpc("identify", "--external", lab, "--target", road, "-o", frf, "--no-plots")
    assert res.exit_code == 5, res.output
    assert "excitation.drv" in res.stdout and "excitation_response.rsp" in res.stdout
    drv = read_rpc3(lab / "excitation.drv")
    assert np.allclose(drv.data[:, [0, -1]], 0, atol=1e-9)           # starts and ends at rest
    assert rpc("identify", "--external", lab, "--target", road, "-o", frf).exit_code == 5   # no response yet
    assert rpc("play", "--rig", "ideal", lab / "excitation.drv", "-o", lab / "excitation_response.rsp",
               "--controller", controller).exit_code == 0
    res = rpc("identify", "--external", lab, "--target", road, "-o", frf, "--no-plots", "--json")
    assert res.exit_code == 0, res.output
    meta = read_frf(frf).meta
    assert [f["role"] for f in meta["external"]["files"]] == ["drive", "response"]
    assert all(len(f["sha256"]) == 64 for f in meta["external"]["files"])


def external_loop(road, lab, frf, run, controller, method, max_calls=12):
    for k in range(1, max_calls + 1):
        res = rpc("iterate", "--target", road, "--frf", frf, "--external", lab, "--method", method,
                  "-o", run)
        if res.exit_code != 5:
            return res, k
        assert f"drive_{k:03d}.drv" in res.stdout and f"response_{k:03d}.rsp" in res.stdout
        assert rpc("play", "--rig", "ideal", lab / f"drive_{k:03d}.drv", "-o", lab / f"response_{k:03d}.rsp",
                   "--controller", controller).exit_code == 0
    raise AssertionError("no end")


@pytest.mark.slow
@pytest.mark.parametrize("controller,method", [("pid", "classic"), ("nlc", "classic"), ("pid", "improved")])
@pytest.mark.rig
def test_end_to_end_matches_simulated_loop(tmp_path, road, controller, method):
    from rpc.iteration import iterate
    from rpc.targets import read_target

    lab, frf, run = tmp_path / "lab", tmp_path / "frf.h5", tmp_path / "run.h5"
    identify_external(road, lab, frf, controller)
    res, calls = external_loop(road, lab, frf, run, controller, method)
    assert res.exit_code == 0, res.output
    meta = read_run(run).meta
    ext_hist = meta["history"]
    # the simulated loop as the external one sees the rig: drives in, responses and plates out
    # (no model of the lab's inner loop: the improved law's plates follow its drives linearly)
    from innerloop import make_rig
    from rpc.iteration import rig_simulator

    rig = make_rig(controller, "ideal")
    simulate, _ = rig_simulator(rig, SPINDLE_CHANNELS, plates=True)
    sim = iterate(read_target(road).responses, controller=rig, simulate=simulate, frf=read_frf(frf),
                  method=method)
    assert sim.converged
    if method == "improved":
        models = [h.get("model_next") for h in ext_hist]
        assert models[0] == "specimen" and models == [h.get("model_next") for h in sim.history]
    assert len(ext_hist) == sim.iterations                      # as few drives as the simulated loop
    assert calls == sim.iterations + 1
    for a, b in zip(ext_hist, sim.history):                     # int16 files: same numbers to ~1e-3 %
        assert abs(a["max_error_pct"] - b["max_error_pct"]) < 0.02
    roles = [(f["iteration"], f["role"]) for f in meta["external"]["files"]]
    n = sim.iterations
    assert roles == ([(k, r) for k in range(1, n + 1) for r in ("drive", "safety", "response")]
                     + [(n, "final_drive")])
    assert (lab / "drive_final.drv").exists()
    # beside each drive: its abort levels and predicted peaks, for the lab's controller
    side = json.loads((lab / "drive_001.safety.json").read_text())
    assert set(side["abort_levels"]["responses"]) == set(SPINDLE_CHANNELS)
    assert side["preplay"]["basis"] == "frf" and set(side["preplay"]["predicted_peak"]) == set(SPINDLE_CHANNELS)
    hdr = read_rpc3(lab / "drive_002.drv").meta["rpc3_header"]
    assert hdr["RPCTK_SAFETY"] == "drive_002.safety.json"
    assert float(hdr["RPCTK_ABORT_SPINDLE_FL_ACC"]) == pytest.approx(
        json.loads((lab / "drive_002.safety.json").read_text())["abort_levels"]["responses"]["spindle_FL_acc"], rel=1e-5)
    again = rpc("iterate", "--target", road, "--frf", frf, "--external", lab, "--method", method, "-o", run)
    assert again.exit_code == 0                                  # a finished run stays finished


# -- refusals ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def waiting_run(tmp_path_factory, road):
    """An external PID run waiting for response_002 (response_001 played and used)."""
    from rpc.identify import identify_rig, write_identification

    base = tmp_path_factory.mktemp("waiting")
    frf = base / "frf.h5"
    write_identification(identify_rig("pid", rig="ideal", target=str(road)), frf, plots=False)
    lab, run = base / "lab", base / "run.h5"
    assert rpc("iterate", "--target", road, "--frf", frf, "--external", lab, "-o", run).exit_code == 5
    assert rpc("play", "--rig", "ideal", lab / "drive_001.drv", "-o", lab / "response_001.rsp", "--controller", "pid").exit_code == 0
    res = rpc("iterate", "--target", road, "--frf", frf, "--external", lab, "-o", run)
    assert res.exit_code == 5 and "response_002.rsp" in res.stdout
    return base


def _copy(base, tmp_path):
    shutil.copytree(base, tmp_path / "w")
    return tmp_path / "w"


def _refused(w, road, code=1, text=""):
    state = (w / "run.h5").read_bytes()
    res = rpc("iterate", "--target", road, "--external", w / "lab", "-o", w / "run.h5")
    assert res.exit_code == code, res.output
    if code == 1:
        errors = [ln for ln in res.stderr.splitlines() if ln.startswith("rpc: error:")]
        assert len(errors) == 1 and text in errors[0], res.stderr
        assert "Traceback" not in res.output
    assert (w / "run.h5").read_bytes() == state                 # the state as it was
    return res


def _response(w, k=1):
    return read_timehistory_any(w / "lab" / f"response_{k:03d}.rsp")


@pytest.mark.rig
def test_missing_response_waits(tmp_path, waiting_run, road):
    w = _copy(waiting_run, tmp_path)
    res = _refused(w, road, code=5)
    assert "response_002.rsp" in res.stdout


@pytest.mark.rig
def test_run_file_keeps_the_drive_played_and_its_response(waiting_run):
    """The external loop saves through the engine: drive 1 and the lab's response to it are in
    the run file (float32, issue 27) as they were played and read."""
    run = read_run(waiting_run / "run.h5")
    assert run.meta["played"]["iterations"] == [1]
    drive = read_timehistory_any(waiting_run / "lab" / "drive_001.drv").data
    resp = read_timehistory_any(waiting_run / "lab" / "response_001.rsp").select(SPINDLE_CHANNELS).data
    got_d, got_r = run.arrays["drive_001"], run.arrays["response_001"]
    assert got_d.dtype == np.float32 and got_r.shape[0] == len(SPINDLE_CHANNELS)
    # the drive file is 16-bit: the played drive within one of its steps
    assert np.abs(got_d[:, :drive.shape[1]] - drive).max() <= 1e-3 * np.abs(drive).max()
    n = min(resp.shape[1], got_r.shape[1])
    assert np.abs(got_r[:, :n] - resp[:, :n]).max() <= 1e-3 * np.abs(resp).max()


@pytest.mark.parametrize("case", ["channels", "length", "rate", "twice", "out_of_order", "several",
                                  "consumed_changed", "drive_changed"])
@pytest.mark.rig
def test_bad_responses_refused(tmp_path, waiting_run, road, case):
    w = _copy(waiting_run, tmp_path)
    lab = w / "lab"
    r = _response(w)
    r2 = TimeHistory(r.data * 0.9, r.fs, r.names, r.units)            # a plausible second response
    text = {"channels": "no channel(s) spindle_FL_acc", "length": "samples, the drive has",
            "rate": "sampled at 1000 Hz", "twice": "arrived twice", "out_of_order": "not been written",
            "several": "several responses", "consumed_changed": "already used for iteration 1",
            "drive_changed": "drive_002.drv is missing or changed"}[case]
    if case == "channels":
        keep = tuple(n for n in r.names if n != "spindle_FL_acc")
        write_timehistory_any(lab / "response_002.rsp", r2.select(keep))
    elif case == "length":
        write_timehistory_any(lab / "response_002.rsp",
                              TimeHistory(r2.data[:, :-100], r.fs, r.names, r.units))
    elif case == "rate":
        write_timehistory_any(lab / "response_002.csv", TimeHistory(r2.data, 1000.0, r.names, r.units))
    elif case == "twice":
        shutil.copy(lab / "response_001.rsp", lab / "response_002.rsp")
    elif case == "out_of_order":
        write_timehistory_any(lab / "response_003.rsp", r2)
    elif case == "several":
        write_timehistory_any(lab / "response_002.rsp", r2)
        write_timehistory_any(lab / "response_002.csv", r2)
    elif case == "consumed_changed":
        write_timehistory_any(lab / "response_001.rsp", r2, force=True)
        write_timehistory_any(lab / "response_002.rsp", r)
    elif case == "drive_changed":
        write_timehistory_any(lab / "drive_002.drv", small_drive(r.duration), force=True)
        write_timehistory_any(lab / "response_002.rsp", r2)
    _refused(w, road, 1, text)


@pytest.mark.rig
def test_other_rate_resampled(tmp_path, waiting_run, road):
    """A response recorded at another rate (>= 256 Hz, same duration) is resampled, as targets are."""
    from plant.signals import resample_history

    w = _copy(waiting_run, tmp_path)
    r = _response(w)
    r = TimeHistory(r.data * 0.9, r.fs, r.names, r.units)    # not response_001 again (a replay is refused)
    write_timehistory_any(w / "lab" / "response_002.h5", resample_history(r, 2048.0))
    res = rpc("iterate", "--target", road, "--external", w / "lab", "-o", w / "run.h5")
    assert res.exit_code == 5 and "drive_003.drv" in res.stdout


@pytest.mark.rig
def test_fresh_run_refuses_used_folder(tmp_path, waiting_run, road):
    w = _copy(waiting_run, tmp_path)
    res = rpc("iterate", "--target", road, "--frf", w / "frf.h5", "--external", w / "lab", "-o", w / "new.h5")
    assert res.exit_code == 3 and "empty folder" in res.stderr
    assert not (w / "new.h5").exists()
    res = rpc("iterate", "--target", road, "--external", w / "lab2", "-o", w / "new.h5")
    assert res.exit_code == 1 and "--frf" in res.stderr
