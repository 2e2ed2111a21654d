"""Issue 14: no silent data loss, no traceback, no runaway memory, under any input or fault.

A table of bad inputs and faults, each run through the ``rpc`` command: the exit code, one
``rpc: error:`` line naming the problem, no traceback, and every file that existed before is
byte-for-byte unchanged.  Then the faults that need a real run (resume, locks, Ctrl-C, disk
full), the pickling of every toolkit error, and property-based tests of the parsers and readers.
"""

from __future__ import annotations

import errno
import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest


# -- fixtures: small real inputs ------------------------------------------------------------------
@pytest.fixture(scope="module")
def files(tmp_path_factory, short_road_target) -> dict[str, Path]:
    """A short road target, a second one of the same length, bad FRFs, a profile in mm, ..."""
    from identification import FrequencyResponse
    from plant.channels import SPINDLE_CHANNELS, drive_channels
    from plant.road import paper_road
    from plant.signals import TimeHistory
    from rpc.io import write_frf, write_signals
    from rpc.targets import make_road_target, write_road_target

    d = tmp_path_factory.mktemp("rel")
    out = {"dir": d}
    out["target"] = d / "target.h5"
    write_road_target(out["target"], short_road_target)      # 100 m at 20 m/s (conftest.py)
    out["target2"] = d / "target2.h5"
    write_road_target(out["target2"], make_road_target(length_m=100, speed_mps=20, fs=1024, seed=7))
    f = np.arange(0.25, 60.01, 0.25)
    H = np.ones((4, 4, f.size), complex)
    kw = dict(input_units=("m",) * 4, output_names=SPINDLE_CHANNELS, output_units=("m/s^2",) * 4)
    for name, freq, h, inputs in (("frf_zero", f, 0 * H, drive_channels()),
                                  ("frf_inputs", f, H, ("a", "b", "c", "d")),
                                  ("frf_narrow", f[(f >= 5) & (f <= 20)], H[..., (f >= 5) & (f <= 20)],
                                   drive_channels())):
        out[name] = d / f"{name}.h5"
        write_frf(out[name], FrequencyResponse(freq, h, tuple(inputs), **kw))
    prof = paper_road(length_m=120)
    out["profile_mm"] = d / "profile_mm.txt"
    out["profile_mm"].write_text("\n".join(f"{x:.4f} {h * 1000:.6f}"
                                           for x, h in zip(prof.distance, prof.left)) + "\n")
    out["profile_flat"] = d / "profile_flat.txt"
    out["profile_flat"].write_text("\n".join(f"{0.25 * i:.2f} 0" for i in range(400)) + "\n")
    # a target whose wheel inputs are in mm but labelled m
    from rpc.targets import read_target

    tg = read_target(out["target"])
    w = tg.wheel_inputs
    out["wheels_mm"] = d / "wheels_mm.h5"
    write_signals(out["wheels_mm"], {"responses": tg.responses,
                                     "wheel_inputs": TimeHistory(w.data * 1000, w.fs, w.names, w.units)},
                  meta=tg.meta)
    out["bad_h5"] = d / "bad.h5"
    out["bad_h5"].write_bytes(b"this is not an HDF5 file\n" * 20)
    out["study_long"] = d / "long.toml"
    out["study_long"].write_text('[study]\nname = "long"\nroad_length = "1e9m"\n'
                                 '[[controller]]\ntype = "pid"\n')
    out["study_iri"] = d / "iri.toml"
    out["study_iri"].write_text('[study]\nname = "iri"\n[[controller]]\ntype = "pid"\n'
                                '[[road]]\niri = "1e6m/km"\n')
    return out


# (id, args with {placeholders} for the fixture files, exit code, text of the one line)
CASES = [
    # tolerances
    ("tol-no-unit", ["iterate", "--target", "{target}", "--tol", "0.02", "-o", "o.h5"], 1, "unit is required"),
    ("tol-150", ["iterate", "--target", "{target}", "--tol", "150%", "-o", "o.h5"], 1, "below 100 %"),
    ("tol-100", ["iterate", "--target", "{target}", "--tol", "100%", "-o", "o.h5"], 1, "below 100 %"),
    ("tol-inf", ["iterate", "--target", "{target}", "--tol", "inf%", "-o", "o.h5"], 1, "finite"),
    ("tol-nan", ["iterate", "--target", "{target}", "--tol", "nan%", "-o", "o.h5"], 1, "finite"),
    ("tol-zero", ["iterate", "--target", "{target}", "--tol", "0%", "-o", "o.h5"], 1, "above 0"),
    ("tol-text", ["iterate", "--target", "{target}", "--tol", "two%", "-o", "o.h5"], 1, "percentage"),
    ("floor-tol-bare", ["compare", "--target", "{target}", "--floor-tol", "0.5", "-o", "c"], 1, "unit is required"),
    # bands
    ("band-no-line", ["iterate", "--target", "{target}", "--band", "0.01-0.02Hz", "-o", "o.h5"], 1, "line(s)"),
    ("band-two-lines", ["iterate", "--target", "{target}", "--band", "1-1.3Hz", "-o", "o.h5"], 1, "at least 3"),
    ("band-nyquist", ["iterate", "--target", "{target}", "--band", "1-600Hz", "-o", "o.h5"], 1, "band"),
    ("band-garbage", ["iterate", "--target", "{target}", "--band", "low-high", "-o", "o.h5"], 1, "band"),
    ("band-outside-frf", ["iterate", "--target", "{target}", "--frf", "{frf_narrow}", "-o", "o.h5"], 1,
     "not the band"),
    # FRFs
    ("frf-zero", ["iterate", "--target", "{target}", "--frf", "{frf_zero}", "-o", "o.h5"], 1, "zero"),
    ("frf-not-drives", ["iterate", "--target", "{target}", "--frf", "{frf_inputs}", "-o", "o.h5"], 1,
     "rig's drives"),
    ("frf-not-hdf5", ["iterate", "--target", "{target}", "--frf", "{bad_h5}", "-o", "o.h5"], 1, "bad.h5"),
    # outputs that are inputs
    ("out-is-target", ["iterate", "--target", "{target}", "-o", "{target}", "--force"], 1, "is the target"),
    ("out-is-frf", ["iterate", "--target", "{target}", "--frf", "{frf_zero}", "-o", "{frf_zero}", "--force"],
     1, "is the FRF"),
    ("identify-out-is-target", ["identify", "--controller", "nlc", "--target", "{target}", "-o", "{target}",
                                "--force"], 1, "is the target"),
    ("convert-in-place", ["convert", "{target}", "{target}", "--force"], 1, "is the input"),
    ("compare-target-inside", ["compare", "--target", "{dir}/target.h5", "-o", "{dir}", "--force"], 1,
     "holds the target"),
    # bad targets (compare: in the parent, no worker pool traceback)
    ("compare-bad-target", ["compare", "--target", "{bad_h5}", "-o", "cmp"], 1, "bad.h5"),
    ("iterate-bad-target", ["iterate", "--target", "{bad_h5}", "-o", "o.h5"], 1, "bad.h5"),
    ("compare-missing-target", ["compare", "--target", "{dir}/none.h5", "-o", "cmp"], 1, "no such file"),
    ("wheels-in-mm", ["identify", "--controller", "nlc", "--target", "{wheels_mm}", "-o", "f.h5"], 1,
     "mm read as m"),
    # memory
    ("road-1e9m", ["road", "--length", "1e9m", "-o", "r.h5"], 1, "memory"),
    ("road-1e6m", ["road", "--length", "1e6m", "-o", "r.h5"], 1, "memory"),
    ("identify-1e6s", ["identify", "--controller", "nlc", "--excitation", "random", "--duration", "1e6",
                       "-o", "f.h5"], 1, "memory"),
    ("identify-multisine-1e6s", ["identify", "--controller", "nlc", "--duration", "1e6", "-o", "f.h5"], 1,
     "memory"),
    ("identify-neg-duration", ["identify", "--controller", "nlc", "--duration", "-5", "-o", "f.h5"], 1,
     "positive"),
    ("identify-inf-duration", ["identify", "--controller", "nlc", "--duration", "inf", "-o", "f.h5"], 1,
     "finite"),
    ("paper-1e9m", ["paper", "--length", "1e9m", "-o", "p"], 1, "memory"),
    ("study-1e9m", ["study", "{study_long}", "-o", "s"], 1, "memory"),
    # roads
    ("road-iri-1e6", ["road", "--iri", "1e6m/km", "-o", "r.h5"], 1, "not a road"),
    ("road-profile-mm", ["road", "--profile", "{profile_mm}", "-o", "r.h5"], 1, "mm read as m"),
    ("iri-profile-mm", ["iri", "{profile_mm}"], 1, "mm read as m"),
    ("iri-flat-profile", ["iri", "{profile_flat}"], 1, "IRI"),
    ("road-out-is-profile", ["road", "--profile", "{profile_mm}", "-o", "{profile_mm}", "--force"], 1,
     "is the profile"),
    ("study-iri-1e6", ["study", "{study_iri}", "-o", "s"], 1, "not a road"),
    # resume with nothing to resume
    ("resume-missing", ["iterate", "--target", "{target}", "--resume", "-o", "none.h5"], 1, "nothing to resume"),
]


@pytest.mark.parametrize("case, args, code, text", CASES, ids=[c[0] for c in CASES])
def test_bad_input_one_line_nothing_changed(files, tmp_path, case, args, code, text):
    before = snapshot(files["dir"])
    res = run_in([a.format(**{k: str(v) for k, v in files.items()}) for a in args], tmp_path)
    assert_one_line(res, code, text)
    assert snapshot(files["dir"]) == before
    assert not list(tmp_path.iterdir()), list(tmp_path.iterdir())   # nothing written


def test_json_error_object_on_stdout(files, tmp_path):
    res = run_in(["iterate", "--target", files["target"], "--tol", "150%", "-o", "o.h5", "--json"], tmp_path)
    assert res.exit_code == 1
    obj = json.loads(res.stdout)
    assert obj["exit_code"] == 1 and "100 %" in obj["error"]
    res = run_in(["road", "--length", "1e9m", "--json"], tmp_path)
    assert json.loads(res.stdout)["exit_code"] == 1
    res = run_in(["iri", str(files["profile_mm"]), "--json"], tmp_path)
    assert "mm read as m" in json.loads(res.stdout)["error"]


def test_memory_refusal_names_both_numbers(files, tmp_path):
    res = run_in(["road", "--length", "60km", "-o", "r.h5"], tmp_path, env={"RPC_MEMORY_BYTES": "1e9"})
    assert_one_line(res, 1, "memory")
    line = error_lines(res)[0]
    assert "GB" in line and "1 GB this machine has available" in line


# -- faults that need a real run --------------------------------------------------------------
@pytest.fixture(scope="module")
def run_file(files, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("run")
    res = run_in(["iterate", "--target", files["target"], "--max-iter", "2", "-o", "run.h5"], d)
    assert res.exit_code == 4, res.output
    return d / "run.h5"


@pytest.mark.rig
def test_resume_refuses_another_target_of_the_same_length(files, run_file):
    before = run_file.read_bytes()
    res = run_in(["iterate", "--target", files["target2"], "--max-iter", "3", "--resume", "-o", run_file],
               run_file.parent)
    assert_one_line(res, 1, "another target")
    assert run_file.read_bytes() == before


@pytest.mark.parametrize("extra, text", [(["--gain", "0.4"], "gain"), (["--method", "improved"], "method"),
                                         (["--controller", "pid"], "controller"),
                                         (["--band", "1-40Hz"], "band_hz")])
@pytest.mark.rig
def test_resume_refuses_other_settings(files, run_file, extra, text):
    before = run_file.read_bytes()
    res = run_in(["iterate", "--target", files["target"], "--max-iter", "3", "--resume", "-o", run_file, *extra],
               run_file.parent)
    assert_one_line(res, 1, text)
    assert run_file.read_bytes() == before


@pytest.mark.rig
def test_resume_with_nothing_left_changes_nothing(files, run_file):
    before = run_file.read_bytes()
    res = run_in(["iterate", "--target", files["target"], "--max-iter", "2", "--resume", "-o", run_file],
               run_file.parent)
    assert res.exit_code == 4, res.output
    assert "nothing left to do" in res.stdout
    assert run_file.read_bytes() == before


@pytest.mark.rig
def test_run_file_records_its_inputs(run_file):
    from rpc.io import read_run

    inputs = read_run(run_file).meta["settings"]["inputs"]
    assert all(len(inputs[k]) == 64 for k in ("target_sha256", "frf_sha256", "rig_sha256"))


def test_second_writer_refused_at_once(files, tmp_path):
    from rpc.io._lock import OutputLock

    out = tmp_path / "run.h5"
    with OutputLock(out):                      # another rpc iterate -o run.h5 is running
        res = run_in(["iterate", "--target", files["target"], "-o", out], tmp_path)
        assert_one_line(res, 1, "another rpc command")
        assert not out.exists()
    assert not (tmp_path / "run.h5.lock").exists()


def test_compare_folder_locked(files, tmp_path):
    from rpc.io._lock import OutputLock

    with OutputLock(tmp_path / "cmp"):
        res = run_in(["compare", "--target", files["target"], "-o", "cmp"], tmp_path)
    assert_one_line(res, 1, "another rpc command")


def test_lock_released_and_removed(tmp_path):
    from rpc.io._lock import OutputLock, OutputLockedError

    a = OutputLock(tmp_path / "x.h5").acquire()
    with pytest.raises(OutputLockedError, match="another rpc command"):
        OutputLock(tmp_path / "x.h5").acquire()
    a.release()
    assert not (tmp_path / "x.h5.lock").exists()
    OutputLock(tmp_path / "x.h5").acquire().release()


def _old_folder(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    old = tmp_path / "out"
    old.mkdir()
    (old / "report.md").write_text("old report\n")
    (old / "results.json").write_text("{}\n")
    return old, snapshot(old)


@pytest.mark.parametrize("fault, code, text", [
    (KeyboardInterrupt(), 130, "interrupted"),
    (OSError(errno.ENOSPC, "No space left on device", ".results.json.x1y2z3.tmp"), 1, "no space left"),
    (MemoryError(), 1, "out of memory"),
])
def test_compare_fault_leaves_old_folder(files, tmp_path, monkeypatch, fault, code, text):
    import rpc.campaigns.compare

    old, before = _old_folder(tmp_path)

    def boom(*a, **k):
        raise fault
    monkeypatch.setattr(rpc.campaigns.compare, "run_compare", boom)
    res = run_in(["compare", "--target", files["target"], "-o", old, "--force"], tmp_path)
    assert_one_line(res, code, text)
    assert snapshot(old) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]     # no staging folder, no lock
    if isinstance(fault, OSError):
        assert ".tmp" not in error_lines(res)[0]


@pytest.mark.rig
def test_compare_report_fault_leaves_old_folder(files, tmp_path, monkeypatch):
    """The work done, the report half written when the disk fills: the old folder stays."""
    import rpc.campaigns._compare_report

    old, before = _old_folder(tmp_path)

    def full(res, out_dir, **k):
        (Path(out_dir) / "report.md").write_text("half")
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(rpc.campaigns._compare_report, "write_compare_report", full)
    res = run_in(["compare", "--target", files["target"], "--controllers", "nlc", "--methods", "classic",
                "--max-iter", "1", "--jobs", "1", "-o", old, "--force"], tmp_path)
    assert_one_line(res, 1, "no space left")
    assert snapshot(old) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_iterate_ctrl_c_says_resume(files, tmp_path, monkeypatch):
    import rpc.iteration

    def during_identification(*a, **k):
        raise KeyboardInterrupt

    def after_an_iteration(*a, state_path, **k):
        Path(state_path).write_bytes(b"saved")
        raise KeyboardInterrupt
    monkeypatch.setattr(rpc.iteration, "iterate", during_identification)
    res = run_in(["iterate", "--target", files["target"], "-o", "run.h5"], tmp_path)
    assert_one_line(res, 130, "nothing was saved")
    monkeypatch.setattr(rpc.iteration, "iterate", after_an_iteration)
    res = run_in(["iterate", "--target", files["target"], "-o", "run.h5"], tmp_path)
    assert_one_line(res, 130, "add --resume")
    assert not (tmp_path / "run.h5.lock").exists()


def test_paper_unwritable_folder_fails_before_work(tmp_path, monkeypatch):
    import rpc.campaigns.paper

    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as root: permissions are not enforced")
        called = []
        monkeypatch.setattr(rpc.campaigns.paper, "run_paper", lambda **k: called.append(1))
        res = run_in(["paper", "--length", "100m", "-o", ro / "p"], tmp_path)
        assert_one_line(res, 1, "permission denied")
        assert not called
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("cmd", ["paper", "compare"])
def test_folder_under_a_file_fails_before_work(files, tmp_path, monkeypatch, cmd):
    import rpc.campaigns.compare
    import rpc.campaigns.paper

    called = []
    monkeypatch.setattr(rpc.campaigns.paper, "run_paper", lambda **k: called.append(1))
    monkeypatch.setattr(rpc.campaigns.compare, "run_compare", lambda **k: called.append(1))
    (tmp_path / "afile").write_text("x")
    extra = ["--target", files["target"]] if cmd == "compare" else ["--length", "100m"]
    res = run_in([cmd, *extra, "-o", tmp_path / "afile" / "out"], tmp_path)
    assert_one_line(res, 1, "afile")
    assert not called and (tmp_path / "afile").read_text() == "x"


def test_unexpected_error_is_one_line(files, tmp_path, monkeypatch):
    import rpc.iteration

    def bug(*a, **k):
        raise ZeroDivisionError("division by zero")
    monkeypatch.setattr(rpc.iteration, "iterate", bug)
    res = run_in(["iterate", "--target", files["target"], "-o", "run.h5"], tmp_path)
    assert_one_line(res, 1, "internal error: ZeroDivisionError")


def test_road_metadata_names_the_actual_iri():
    from plant.road import paper_road

    assert "170 in/mile" in paper_road(length_m=60).meta["name"]
    name = paper_road(length_m=60, iri_m_per_km=5.0).meta["name"]
    assert "170" not in name and "5 m/km" in name


# -- every toolkit error pickles ---------------------------------------------------------------
def _subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from _subclasses(sub)


def test_every_toolkit_error_pickles():
    import importlib
    import inspect

    for mod in ("plant.units", "plant.parameters", "plant.equilibrium", "plant.signals", "plant.road",
                "plant.on_road", "innerloop", "identification", "rpc.campaigns.compare", "rpc.campaigns.study", "rpc.io",
                "rpc.io.profile", "rpc.io._lock", "rpc.iteration", "rpc.campaigns.pipeline"):
        importlib.import_module(mod)
    from plant.errors import ToolkitError

    classes = set(_subclasses(ToolkitError)) | {ToolkitError}
    assert len(classes) >= 20
    for cls in classes:
        params = [p for p in inspect.signature(cls.__init__).parameters.values()
                  if p.name != "self" and p.default is p.empty
                  and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
        args = ["some/file.h5", "what is wrong", "/obj"][:len(params)] or ["what is wrong"]
        if cls.__name__ == "PointError":
            args = ["identify", ValueError("bad\nline")]
        exc = cls(*args)
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is cls and str(back) == str(exc), cls
        assert {k: str(v) for k, v in vars(back).items()} == {k: str(v) for k, v in vars(exc).items()}


def test_point_error_with_unpicklable_cause():
    from rpc.campaigns.pipeline import PointError

    class Local(Exception):
        pass
    exc = PointError("iterate", Local("x"))
    back = pickle.loads(pickle.dumps(exc))
    assert str(back) == "iterate: x" and "Local" in str(back.cause)


# -- property-based: parsers and readers ----------------------------------------------------------
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402
from cli_checks import assert_one_line, error_lines, run_in, snapshot  # noqa: E402

PROP = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@PROP
@given(st.text(max_size=20))
def test_parsers_raise_only_quantity_error(text):
    from plant.units import (QuantityError, parse_band, parse_iri, parse_length, parse_percent,
                             parse_speed, parse_tolerance)

    for parse in (parse_speed, parse_length, parse_iri, parse_percent, parse_tolerance):
        try:
            v = parse(text)
        except QuantityError:
            continue
        assert np.isfinite(v) and v > 0
    try:
        lo, hi = parse_band(text)
        assert 0 < lo < hi and np.isfinite(hi)
    except QuantityError:
        pass


@PROP
@given(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(["%", "", " %"]))
def test_tolerance_bounds(v, unit):
    from plant.units import QuantityError, parse_tolerance

    try:
        t = parse_tolerance(f"{v!r}{unit}")
    except QuantityError:
        assert not (unit.strip() == "%" and np.isfinite(v) and 0 < v < 100)
        return
    assert unit.strip() == "%" and 0 < t < 100


@PROP
@given(st.binary(max_size=400), st.sampled_from([".csv", ".txt", ".rsp", ".h5", ".erd"]))
def test_readers_raise_only_toolkit_errors(tmp_path, data, ext):
    from plant.errors import ToolkitError
    from rpc.io import read_timehistory_any
    from rpc.io.profile import read_profile

    p = tmp_path / f"f{ext}"
    p.write_bytes(data)
    readers = [read_profile] if ext in (".txt", ".erd") else [read_timehistory_any]
    for read in readers:
        try:
            read(p)
        except ToolkitError as exc:
            assert "\n" not in str(exc)


@PROP
@given(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=0, max_size=40))
def test_profile_reader_on_number_columns(tmp_path, rows):
    from plant.errors import ToolkitError
    from rpc.io.profile import read_profile

    p = tmp_path / "p.txt"
    p.write_text("\n".join(f"{a} {b}" for a, b in rows))
    try:
        prof = read_profile(p)
    except ToolkitError:
        return
    assert prof.n_samples >= 2
