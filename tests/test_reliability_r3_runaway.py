"""Issue 25, reliability round three: runaway memory and time.

Each case is refused in one line before the work that ran away (nothing allocated, read or
expanded), or made bounded with the same numbers.  The files that stand for 10-hour records
are sparse or tiny: the limits are brought down with ``$RPC_MEMORY_BYTES`` (rpc._guard), and
the work that must not happen (reading the data, simulating, expanding a grid) is replaced by a
function that fails the test, so that a test fails quickly, never by exhausting the machine.

The device-file cases run under a temporary address-space limit (:func:`_memory_cap`): without
the refusal the reader runs into it (MemoryError) in a fraction of a second.
"""

from __future__ import annotations

import contextlib
import os
import resource
import tracemalloc

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from plant.channels import drive_channels
from plant.errors import InputError
from plant.signals import TimeHistory
from rpc.cli import main
from rpc.io import write_csv, write_rpc3, write_signals
from rpc.io.rpc3 import BLOCK_BYTES, ENTRY_BYTES, KEY_BYTES, read_rpc3_header

SPINDLES = tuple(f"spindle_{c}_acc" for c in ("FL", "FR", "RR", "RL"))


def _fail(*_a, **_k):
    raise AssertionError("the work the guard must prevent was started")


def _one_error_line(r, *words):
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 1, r.output
    assert len(lines) == 1 and lines[0].startswith(("rpc: error: ", "error: ")), r.output
    for w in words:
        assert w in lines[0], r.output


@contextlib.contextmanager
def _memory_cap(extra: float = 600e6):
    """The process may map at most ``extra`` more bytes while the block runs."""
    with open("/proc/self/statm") as f:
        used = int(f.read().split()[0]) * resource.getpagesize()
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (int(used + extra), hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _long_rpc3(path, seconds, names, units, fs=1024.0):
    """An RPC III file whose header says ``seconds`` (its data sparse zeros)."""
    th = TimeHistory(np.zeros((len(names), 2048)), fs, tuple(names), tuple(units))
    write_rpc3(path, th, pts_per_frame=1024, force=True)
    n = int(seconds * fs)
    frames = -(-n // 1024)
    raw = bytearray(open(path, "rb").read())
    hdr = read_rpc3_header(path)
    nb, npar = int(hdr["NUM_HEADER_BLOCKS"]), int(hdr["NUM_PARAMS"])
    new = {"FRAMES": str(frames), "HALF_FRAMES": "0", "RPCTK_NUM_SAMPLES": str(frames * 1024)}
    for i in range(npar):
        key = raw[i * ENTRY_BYTES:i * ENTRY_BYTES + KEY_BYTES].split(b"\0")[0].decode()
        if key in new:
            raw[i * ENTRY_BYTES + KEY_BYTES:(i + 1) * ENTRY_BYTES] = new[key].encode().ljust(
                ENTRY_BYTES - KEY_BYTES, b"\0")
    with open(path, "wb") as f:
        f.write(raw[:nb * BLOCK_BYTES])
        f.truncate(nb * BLOCK_BYTES + -(-frames // 2) * 2048 * len(names) * 2)
    return path


def _long_h5(path, seconds, names, units, fs=1024.0):
    """An HDF5 time history whose dataset's shape says ``seconds`` (no data stored)."""
    th = TimeHistory(np.zeros((len(names), 2048)), fs, tuple(names), tuple(units))
    write_signals(path, {"responses": th}, force=True)
    with h5py.File(path, "r+") as f:
        del f["responses"]["data"]
        f["responses"].create_dataset("data", shape=(len(names), int(seconds * fs)), dtype="f8",
                                      fillvalue=0.0)
    return path


# -- 1. rpc play of a drive too long for the memory ---------------------------------------------
def test_play_refuses_a_ten_hour_drive_from_its_header(tmp_path, monkeypatch):
    import rpc.io

    drive = _long_rpc3(tmp_path / "long.drv", 36000, drive_channels(), ["m"] * 4)
    monkeypatch.setenv("RPC_MEMORY_BYTES", "20e9")
    monkeypatch.setattr(rpc.io, "read_timehistory_any", _fail)     # the drive is never read
    r = CliRunner().invoke(main, ["play", str(drive), "-o", str(tmp_path / "out.rsp"), "--rig", "ideal"])
    _one_error_line(r, "36000 s drive", "needs about", "memory")
    assert not (tmp_path / "out.rsp").exists()


def test_play_on_simulated_rig_refuses_a_drive_too_long_before_simulating(monkeypatch):
    from innerloop import Rig
    from rpc.lab.play import play_on_simulated_rig

    monkeypatch.setenv("RPC_MEMORY_BYTES", "2e9")           # about 156 s of play fit
    monkeypatch.setattr(Rig, "simulate", _fail)
    d = TimeHistory(np.zeros((4, 300 * 1024)), 1024.0, drive_channels(), ("m",) * 4)
    with pytest.raises(InputError, match=r"a 300 s drive played on the simulated rig .* needs about"):
        play_on_simulated_rig(d, rig="ideal")


# -- 2. devices, FIFOs: refused before they are read ---------------------------------------------
@pytest.mark.parametrize("name, device", [("zero.csv", "/dev/zero"), ("zero.rsp", "/dev/zero"),
                                          ("zero.h5", "/dev/zero")])
def test_readers_refuse_a_link_to_a_device(tmp_path, name, device):
    from rpc.io import read_timehistory_any
    from rpc.io.errors import FileFormatError

    link = tmp_path / name
    link.symlink_to(device)
    with _memory_cap():                  # the CSV reader, without the check, runs into the cap
        with pytest.raises(FileFormatError, match=r"is a character device \(/dev/zero\), not a regular file"):
            read_timehistory_any(link)
        r = CliRunner().invoke(main, ["validate", str(link)])
    _one_error_line(r, name, "not a regular file")


def test_profile_reader_and_iri_refuse_a_link_to_urandom(tmp_path):
    from rpc.io import ProfileFormatError, read_profile

    link = tmp_path / "road.txt"
    link.symlink_to("/dev/urandom")
    with _memory_cap():
        with pytest.raises(ProfileFormatError, match="not a regular file"):
            read_profile(link)
        r = CliRunner().invoke(main, ["iri", str(link)])
    _one_error_line(r, "road.txt", "not a regular file")


def test_toml_readers_refuse_a_link_to_a_device(tmp_path):
    from plant.parameters import ParameterError, load_actuator, load_bus, load_rig_settings
    from plant.imperfections import load_imperfections
    from rpc.campaigns.study import StudyError, load_study
    from rpc.iteration._lawsettings import load_law_settings

    link = tmp_path / "spec.toml"
    link.symlink_to("/dev/zero")
    with _memory_cap():
        for load in (load_bus, load_actuator, load_rig_settings, load_imperfections, load_law_settings):
            with pytest.raises(ParameterError, match="not a regular file"):
                load(link)
        with pytest.raises(StudyError, match="not a regular file"):
            load_study(link)
        r = CliRunner().invoke(main, ["study", str(link), "-o", str(tmp_path / "out")])
    _one_error_line(r, "spec.toml", "not a regular file")
    assert not (tmp_path / "out").exists()


def test_toml_readers_bound_what_they_read(tmp_path):
    from plant.parameters import ParameterError, load_bus

    big = tmp_path / "big.toml"                  # plant.files.MAX_TOML_BYTES is 4 MB
    big.write_text("# " + "x" * 4_000_000 + "\n")
    with pytest.raises(ParameterError, match="more than 4 MB"):
        load_bus(big)


# -- 3. the CSV reader: bounded, the length checked before the data ------------------------------
def _csv(tmp_path, seconds, fs=1024.0, n_ch=4, name="t.csv"):
    rng = np.random.default_rng(3)
    th = TimeHistory(rng.standard_normal((n_ch, int(seconds * fs))), fs, SPINDLES[:n_ch], ("m/s^2",) * n_ch)
    return write_csv(tmp_path / name, th), th


def test_csv_reader_holds_about_the_files_size(tmp_path):
    from rpc.io import read_csv

    path, th = _csv(tmp_path, 200.0)
    size = path.stat().st_size                         # 18 MB; the list-per-cell reader held 10x
    tracemalloc.start()
    try:
        back = read_csv(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert np.array_equal(back.data, th.data) and back.fs == th.fs
    assert peak < 3.0 * size, (peak, size)


def test_csv_reader_refuses_a_record_too_large_before_parsing(tmp_path, monkeypatch):
    import rpc.io.csv as csv_mod
    from rpc.io import read_csv

    path, _ = _csv(tmp_path, 60.0)
    monkeypatch.setenv("RPC_MEMORY_BYTES", "1e7")          # 5 MB for a 61440 x 5 record
    monkeypatch.setattr(csv_mod, "make_timehistory", _fail)
    with pytest.raises(InputError, match=r"t\.csv: reading 4 channels x up to 61440 samples needs about"):
        read_csv(path)


def test_csv_reader_reads_the_same_numbers_from_every_layout(tmp_path):
    """Regression guard of the chunked reader: CRLF, a BOM, comments and blank lines inside the
    data, quoted cells and a missing last newline give the same record as the plain file."""
    from rpc.io import read_csv

    path, th = _csv(tmp_path, 10.0, n_ch=2)
    text = path.read_text()
    lines = text.split("\n")
    variants = {
        "crlf": text.replace("\n", "\r\n"), "bom": "\ufeff" + text, "nolast": text.rstrip("\n"),
        "comment": "\n".join(lines[:500] + ["# a, b, c", "", ",,"] + lines[500:]),
        "quoted": "\n".join(lines[:700] + ['"' + lines[700].replace(",", '","') + '"'] + lines[701:]),
    }
    for name, body in variants.items():
        p = tmp_path / f"{name}.csv"
        p.write_bytes(body.encode())
        back = read_csv(p)
        assert back.data.tobytes() == th.data.tobytes() and back.fs == th.fs and back.t0 == th.t0, name
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines[:900] + ["1.0,abc,2"] + lines[900:]))
    from rpc.io import CSVError
    with pytest.raises(CSVError, match=r"line 901: column 'spindle_FL_acc': 'abc' is not a number"):
        read_csv(bad)


# -- 4. long RPC III, HDF5, CSV targets: refused from the header ----------------------------------
@pytest.mark.parametrize("fmt", ["rsp", "h5", "csv"])
def test_long_targets_are_refused_from_their_header(tmp_path, monkeypatch, fmt):
    import rpc.io.csv as csv_mod
    import rpc.io.hdf5 as hdf5_mod
    from rpc.targets import read_target

    seconds = 900.0                           # with 2 GB "available", 600 s are the most
    if fmt == "rsp":
        path = _long_rpc3(tmp_path / "t.rsp", seconds, SPINDLES, ["m/s^2"] * 4)
        monkeypatch.setattr(np, "fromfile", _fail)
    elif fmt == "h5":
        path = _long_h5(tmp_path / "t.h5", seconds, SPINDLES, ["m/s^2"] * 4)
        monkeypatch.setattr(hdf5_mod, "_finite_problem", _fail)
        monkeypatch.setattr(hdf5_mod, "_read_signal_group", _fail)
    else:
        path, _ = _csv(tmp_path, seconds, fs=256.0, n_ch=1)
        monkeypatch.setattr(csv_mod, "make_timehistory", _fail)
    monkeypatch.setenv("RPC_MEMORY_BYTES", "2e9")
    with pytest.raises(InputError, match=r"a 900 s target \(drives played in segments\) needs about"):
        read_target(path)
    r = CliRunner().invoke(main, ["iterate", "--target", str(path), "--rig", "ideal",
                                  "-o", str(tmp_path / "run.h5")])
    _one_error_line(r, "a 900 s target", "cut the target into shorter sections")
    assert not (tmp_path / "run.h5").exists()


def test_readers_refuse_a_record_too_large_for_the_memory_from_the_header(tmp_path, monkeypatch):
    import rpc.io.hdf5 as hdf5_mod

    rsp = _long_rpc3(tmp_path / "t.rsp", 36000, SPINDLES, ["m/s^2"] * 4)
    h5 = _long_h5(tmp_path / "t.h5", 36000, SPINDLES, ["m/s^2"] * 4)
    monkeypatch.setenv("RPC_MEMORY_BYTES", "4e9")
    monkeypatch.setattr(np, "fromfile", _fail)
    monkeypatch.setattr(hdf5_mod, "_finite_problem", _fail)
    monkeypatch.setattr(hdf5_mod, "_read_signal_group", _fail)
    for path in (rsp, h5):
        r = CliRunner().invoke(main, ["convert", str(path), str(tmp_path / "out.csv")])
        _one_error_line(r, "4 channels x 36864000 samples needs about")


# -- 5. --abort-ramp: bounded, and the ramp-down within the stroke -------------------------------
def test_abort_ramp_is_bounded():
    from innerloop import AbortLevels
    from innerloop.abort import MAX_ABORT_RAMP_S
    from plant.parameters import ParameterError
    from rpc.cli._safety import safety_from_options
    from rpc.iteration import IterationError

    assert MAX_ABORT_RAMP_S == 5.0
    for bad in (2000.0, 1e9, float("nan")):
        with pytest.raises(ParameterError, match="ramp_s"):
            AbortLevels({"spindle_FL_acc": 1.0}, ramp_s=bad)
    for text in ("2000s", "1e9s", "5.01s"):
        with pytest.raises(IterationError, match=r"ramp_s = \S+ s must be > 0 and <= 5 s"):
            safety_from_options((), "2", None, "1.5", text)
    r = CliRunner().invoke(main, ["iterate", "--abort-ramp", "2000s", "--rig", "ideal", "-o", "never.h5"])
    _one_error_line(r, "ramp_s = 2000 s must be > 0 and <= 5 s")
    assert not os.path.exists("never.h5")
    assert safety_from_options((), "2", None, "1.5", "5s").ramp_s == 5.0
    r = CliRunner().invoke(main, ["iterate", "--help"])
    assert "at most 5 s" in " ".join(r.output.split())


def _ramp(rig, start, ramp_s):
    from innerloop import AbortLevels

    out = rig._ramp_reference(np.asarray(start, float), AbortLevels({"spindle_FL_acc": 1.0}, ramp_s=ramp_s))
    return out if not isinstance(out, tuple) else out[0]


def test_the_ramp_down_stays_within_the_stroke():
    from innerloop import NLC, Rig
    from plant.parameters import default_rig_settings

    rig = Rig(NLC.paper_road())
    limit = default_rig_settings().drive_limits.stroke_fraction * rig.actuator.half_stroke  # 100 mm
    start = [[0.05, 0.2, 0.0], [0.0, -0.3, 0.0], [0.09, 0.1, 5.0], [-0.02, 0.0, 0.0]]
    for ramp_s in (0.2, 1.0, 5.0):              # a 5 s quintic from 0.2 m/s coasts 0.2 m further
        r = _ramp(rig, start, ramp_s)
        assert r.shape[0] == int(round((ramp_s + 0.5) * rig.fs)) + 1
        assert np.max(np.abs(r[:, :, 0])) <= limit + 1e-12
        assert np.all(r[-1, :, :3] == 0.0)      # at rest at the end
    # the default ramp of a slow abort is the ramp it always was, sample for sample
    from plant.drive import ramp_to_rest
    slow = [[0.01, 0.01, 0.0], [0.0, 0.0, 0.0], [-0.02, 0.0, 1.0], [0.0, 0.0, 0.0]]
    np.testing.assert_array_equal(_ramp(rig, slow, 0.2), ramp_to_rest(np.asarray(slow), 0.2, rig.fs,
                                                                      int(round(0.7 * rig.fs)) + 1))


def test_an_aborted_run_with_a_long_ramp_does_not_hit_the_end_stop():
    from innerloop import NLC, AbortLevels, Rig, RigAbortError

    fs = 1024.0
    t = np.arange(int(2.0 * fs)) / fs
    fade = np.clip(t / 0.5, 0, 1) ** 3
    data = np.array([0.06 * np.sin(2 * np.pi * 1.5 * t + j * np.pi / 2) * fade for j in range(4)])
    drive = TimeHistory(data, fs, drive_channels(), ("m",) * 4)
    rig = Rig(NLC.paper_road())
    with pytest.raises(RigAbortError) as ei:      # a servo error level reached while moving fast
        rig.simulate(drive, abort=AbortLevels({"spindle_FL_acc": 3.0}, ramp_s=5.0))
    e = ei.value
    ref = e.partial.reference.data
    assert np.max(np.abs(ref)) <= 0.8 * rig.actuator.half_stroke + 1e-12
    assert "ramped down to rest in" in str(e) and "\n" not in str(e)
    assert np.all(ref[:, -10:] == 0.0)


# -- 6. a study grid counted before it is expanded ------------------------------------------------
def test_study_grid_is_counted_before_it_is_expanded(tmp_path, monkeypatch):
    import rpc.campaigns.study._spec as spec_mod
    from rpc.campaigns.study import StudyError, load_study

    monkeypatch.setattr(spec_mod, "point_key", _fail)         # no grid point is ever made
    kp = ", ".join(f"{0.01 * (i + 1):.2f}" for i in range(1000))
    speeds = ", ".join(f'"{40 + 0.01 * i:.2f}mph"' for i in range(2000))
    big = tmp_path / "big.toml"
    big.write_text(f'[study]\nrig = "ideal"\nspeeds = [{speeds}]\n[[controller]]\ntype = "pid"\n'
                   f'kp_scale = [{kp}]\n')
    with pytest.raises(StudyError, match=r"big\.toml: 2000000 grid points; at most 2000"):
        load_study(big)
    kdp = ", ".join(f"{0.01 * (i + 1):.2f}" for i in range(100))
    product = tmp_path / "product.toml"
    product.write_text(f'[study]\nrig = "ideal"\n[[controller]]\ntype = "pid"\nkp_scale = [{kdp}]\n'
                       f'kdp_scale = [{kdp}]\n')
    with pytest.raises(StudyError, match=r"10000 grid points; at most 2000"):
        load_study(product)
    r = CliRunner().invoke(main, ["study", str(big), "-o", str(tmp_path / "out")])
    _one_error_line(r, "2000000 grid points; at most 2000")
    assert not (tmp_path / "out").exists()


def test_study_count_equals_the_grid_it_allows(tmp_path):
    """The count is the expansion's: a grid just inside the bound (PID and NLC points, mismatches
    that PID points skip, levels a PID point strips) loads, with as many points as counted."""
    from rpc.campaigns.study import load_study
    from rpc.campaigns.study._spec import MAX_POINTS

    kp = ", ".join(f"{0.05 * (i + 1):.2f}" for i in range(10))
    spec = tmp_path / "edge.toml"
    spec.write_text('[study]\nrig = "realistic"\nspeeds = ["40mph", "50mph"]\n'
                    f'[[controller]]\ntype = "pid"\nkp_scale = [{kp}]\n'
                    '[[controller]]\ntype = "nlc"\npole_scale = [0.5, 1.0]\n'
                    '[[mismatch]]\n[[mismatch]]\nnlc_model = { bulk_modulus = 0.8 }\n')
    n = len(load_study(spec).points)
    assert n == 10 * 2 + 2 * 2 * 2 <= MAX_POINTS


# -- 7. rpc bench --repeats bounded in the option's type ------------------------------------------
def test_bench_repeats_is_bounded(monkeypatch):
    import rpc.bench
    from rpc.bench import MAX_REPEATS, run_bench

    monkeypatch.setattr(rpc.bench, "run_bench", _fail)
    monkeypatch.setattr(rpc.bench, "bench_drive", _fail)
    r = CliRunner().invoke(main, ["bench", "--repeats", "1000000000"])
    assert r.exit_code == 2 and f"1<=x<={MAX_REPEATS}" in r.output, r.output
    assert f"1 to {MAX_REPEATS}" in " ".join(CliRunner().invoke(main, ["bench", "--help"]).output.split())
    with pytest.raises(InputError, match="repeats"):
        run_bench(1.0, repeats=10 ** 9)


def test_the_memory_guard_counts_a_process_limit(tmp_path, monkeypatch):
    """Under ``ulimit -v`` (or a container's cgroup limit) the guard counts what this process may
    still map, not only the machine's memory: a 1-hour record is refused from its header in the
    guard's one line (before: the reader ran into MemoryError, "internal error")."""
    from rpc._guard import available_memory

    monkeypatch.delenv("RPC_MEMORY_BYTES", raising=False)
    rsp = _long_rpc3(tmp_path / "t.rsp", 3600, SPINDLES, ["m/s^2"] * 4)
    with _memory_cap(400e6):
        assert available_memory() <= 400e6
        r = CliRunner().invoke(main, ["validate", str(rsp)])
    _one_error_line(r, "4 channels x 3686400 samples needs about", "available")
