"""``validate`` and ``convert`` commands through click's CliRunner.

Contract (DESIGN.md §6): one-line errors on stderr, non-zero exit, never a traceback, never
a partially written or overwritten OUT; ``--json`` gives a machine-readable summary.
"""

from __future__ import annotations

import json
import re
import shutil

import click
import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from rpc.cli._data import EXIT_EXISTS, EXIT_INVALID, convert_cmd, validate_cmd
from rpc.io import hdf5, read_csv, read_rpc3, read_rpc3_header, write_csv, write_frf, write_run, write_signals
from plant.signals import TimeHistory


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture
def real(tmp_path, research_data):
    dst = tmp_path / "real.rsp"
    shutil.copyfile(research_data / "rpc3/pyRPC3_test1.rsp", dst)
    return dst


@pytest.fixture
def th() -> TimeHistory:
    rng = np.random.default_rng(5)
    return TimeHistory(rng.standard_normal((2, 100)), 100.0, ("FL", "FR"), ("m", "m"))


def assert_one_line_failure(result, code: int, match: str) -> str:
    assert result.exit_code == code, (result.exit_code, result.output)
    assert isinstance(result.exception, SystemExit)  # not an uncaught exception
    err = result.stderr
    assert "Traceback" not in result.output and "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert re.search(match, err), err
    return err


def test_commands_are_named_click_commands():
    assert isinstance(validate_cmd, click.Command) and validate_cmd.name == "validate"
    assert isinstance(convert_cmd, click.Command) and convert_cmd.name == "convert"


# ---------------------------------------------------------------------------
# validate
# ---------------------------------------------------------------------------
def test_validate_real_rpc3(runner, real):
    result = runner.invoke(validate_cmd, [str(real)])
    assert result.exit_code == 0
    assert result.stdout == (f"{real}: valid (RPC III time_history, 5 channels x 2048 samples at 250 Hz, "
                             f"SHORT_INTEGER, little endian)\n")


def test_validate_hdf5_kinds(runner, tmp_path, th):
    p = write_signals(tmp_path / "a.h5", {"responses": th, "wheel_inputs": th})
    assert hdf5.validate(p) == []
    r = runner.invoke(validate_cmd, [str(p)])
    assert r.exit_code == 0
    assert r.stdout == (f"{p}: valid (HDF5 time_history, 2 signal groups: responses 2 ch x 100 samples "
                        f"at 100 Hz; wheel_inputs 2 ch x 100 samples at 100 Hz)\n")
    f = write_frf(tmp_path / "f.h5", freq=[1.0, 2.0], H=np.ones((3, 2, 2)), input_names=("a", "b"),
                  output_names=("x", "y", "z"), input_units=("m", "m"), output_units=("g", "g", "g"))
    assert hdf5.validate(f) == []
    r = runner.invoke(validate_cmd, [str(f)])
    assert r.exit_code == 0 and "valid (HDF5 frf, 3 outputs x 2 inputs x 2 lines)" in r.stdout
    run = write_run(tmp_path / "r.h5", {"err": np.zeros(3)}, {"target": th}, {"beta": 0.5})
    assert hdf5.validate(run) == []
    r = runner.invoke(validate_cmd, [str(run)])
    assert r.exit_code == 0 and "valid (HDF5 iteration_run, 1 arrays, 1 signal group: target" in r.stdout


def test_validate_json(runner, tmp_path, th):
    p = write_csv(tmp_path / "a.csv", th)
    r = runner.invoke(validate_cmd, [str(p), "--json"])
    assert r.exit_code == 0
    out = json.loads(r.stdout)
    assert out["valid"] is True and out["format"] == "csv" and out["n_samples"] == 100
    assert out["channel_names"] == ["FL", "FR"]


def test_validate_invalid_hdf5_one_line(runner, tmp_path, th):
    p = write_signals(tmp_path / "a.h5", {"responses": th, "drives": th})
    assert hdf5.validate(p) == []
    with h5py.File(p, "r+") as f:
        f["responses"].attrs["fs"] = -5.0
        f["drives"]["data"][0, 3] = np.inf
    r = runner.invoke(validate_cmd, [str(p)])
    assert_one_line_failure(r, EXIT_INVALID, rf"^error: {p}: /responses: fs=.*must be a finite number > 0 Hz "
                                             r"\(\+1 more; use --all\)$")
    r = runner.invoke(validate_cmd, [str(p), "--all"])
    assert r.exit_code == EXIT_INVALID and r.stderr.count("\n") == 2
    assert "/drives/data: non-finite value at index (0, 3)" in r.stderr
    r = runner.invoke(validate_cmd, [str(p), "--json"])
    assert r.exit_code == EXIT_INVALID
    out = json.loads(r.stdout)
    assert out["ok"] is False and len(out["problems"]) == 2


@pytest.mark.parametrize("name, content, match", [
    ("x.rsp", b"", r"x\.rsp: empty file \(0 bytes\)"),
    ("x.rsp", b"hello" * 100, r"not an RPC III file"),
    ("x.h5", b"hello", r"x\.h5: not a readable HDF5 file"),
    ("x.csv", b"time,a\n[s],[]\n0,1\n1,2\n", r"channel 'a' has no unit"),
    ("x.txt", b"", r"unknown file extension '\.txt'"),
])
def test_validate_bad_files(runner, tmp_path, name, content, match):
    p = tmp_path / name
    p.write_bytes(content)
    assert_one_line_failure(runner.invoke(validate_cmd, [str(p)]), EXIT_INVALID, match)


def test_validate_missing_file_and_default_unit(runner, tmp_path):
    assert_one_line_failure(runner.invoke(validate_cmd, [str(tmp_path / "no.h5")]), EXIT_INVALID,
                            r"no\.h5: no such file")
    p = tmp_path / "u.csv"
    p.write_text("time,a\n[s],[]\n0,1\n1,2\n")
    r = runner.invoke(validate_cmd, [str(p), "--default-unit", "V"])
    assert r.exit_code == 0 and "valid (CSV time_history, 1 channels x 2 samples at 1 Hz)" in r.stdout


# ---------------------------------------------------------------------------
# convert
# ---------------------------------------------------------------------------
def test_convert_chain_keeps_values(runner, tmp_path, real):
    """rsp -> h5 -> csv -> drv (float32) -> rsp (int16): the real file's values survive.

    h5 and csv are exact; float32 holds int16 x SCALE values to float32 rounding (2**-24 =
    6e-8 relative); re-encoding int16 with a new scale adds at most half a new count.
    """
    ref = read_rpc3(real)
    h5, csv, drv, rsp = (tmp_path / n for n in ("a.h5", "a.csv", "a.drv", "b.rsp"))
    for src, dst, extra in ((real, h5, []), (h5, csv, []), (csv, drv, ["--float32", "--big-endian"]),
                            (drv, rsp, ["--int16"])):
        r = runner.invoke(convert_cmd, [str(src), str(dst), *extra])
        assert r.exit_code == 0, r.output
        assert r.stdout == f"{src} -> {dst} ({ {'.h5': 'hdf5', '.csv': 'csv'}.get(dst.suffix, 'rpc3') }, " \
                           f"5 channels x 2048 samples at 250 Hz)\n"
    assert hdf5.validate(h5) == []
    np.testing.assert_array_equal(hdf5.read_timehistory(h5).data, ref.data)
    assert hdf5.read_timehistory(h5).meta["rpc3_header"]["NUM_PARAMS"] == "59"
    np.testing.assert_array_equal(read_csv(csv).data, ref.data)
    head = read_rpc3_header(drv)
    assert (head["FORMAT"], head["DATA_TYPE"], head["TIME_TYPE"]) == ("BINARY_IEEE_BIG_END", "FLOATING_POINT", "DRIVE")
    np.testing.assert_allclose(read_rpc3(drv).data, ref.data, rtol=6e-8)
    back = read_rpc3(rsp)
    assert back.names == ref.names and back.units == ref.units and back.fs == 250.0
    scale = np.array([float(read_rpc3_header(rsp)[f"SCALE.CHAN_{i}"]) for i in range(1, 6)])
    assert np.all(np.abs(back.data - ref.data) <= scale[:, None] / 2 * (1 + 1e-12) + 6e-8 * np.abs(ref.data))


def test_convert_json(runner, tmp_path, real):
    r = runner.invoke(convert_cmd, [str(real), str(tmp_path / "o.h5"), "--json", "--out-group", "responses"])
    assert r.exit_code == 0
    out = json.loads(r.stdout)
    assert out["ok"] and out["format"] == "hdf5" and out["group"] == "responses" and out["n_channels"] == 5
    assert hdf5.validate(tmp_path / "o.h5") == []
    assert list(hdf5.read_signals(tmp_path / "o.h5")) == ["responses"]


def test_convert_refuses_overwrite(runner, tmp_path, real, th):
    out = write_csv(tmp_path / "o.csv", th)
    before = out.read_bytes()
    r = runner.invoke(convert_cmd, [str(real), str(out)])
    assert_one_line_failure(r, EXIT_EXISTS, r"o\.csv: file exists; refusing to overwrite")
    assert out.read_bytes() == before
    r = runner.invoke(convert_cmd, [str(real), str(out), "--force"])
    assert r.exit_code == 0 and read_csv(out).n_channels == 5


def test_convert_failure_leaves_no_output(runner, tmp_path, th):
    bad = tmp_path / "bad.rsp"
    bad.write_bytes(b"FORMAT" + b"\0" * 600)
    out = tmp_path / "o.h5"
    assert_one_line_failure(runner.invoke(convert_cmd, [str(bad), str(out)]), EXIT_INVALID,
                            r"bad\.rsp: header entry 2 is '', expected 'NUM_HEADER_BLOCKS'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.rsp"]
    old = write_csv(tmp_path / "old.csv", th)
    before = old.read_bytes()
    nounit = tmp_path / "nounit.csv"
    nounit.write_text("time,a\n[s],[]\n0,1\n1,2\n")
    assert_one_line_failure(runner.invoke(convert_cmd, [str(nounit), str(old), "--force"]), EXIT_INVALID,
                            r"channel 'a' has no unit")
    assert old.read_bytes() == before  # --force does not matter: a failed conversion never touches OUT
    r = runner.invoke(convert_cmd, [str(nounit), str(tmp_path / "ok.rsp"), "--default-unit", "V"])
    assert r.exit_code == 0 and read_rpc3(tmp_path / "ok.rsp").units == ("V",)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.rsp", "nounit.csv", "ok.rsp", "old.csv"]


@pytest.mark.parametrize("args, match", [
    (["{real}", "{tmp}/o.csv", "--float32"], r"--int16/--float32 and --big-endian/--little-endian apply to "
                                               r"RPC III output only"),
    (["{real}", "{tmp}/o.rsp", "--out-group", "g"], r"--out-group applies to HDF5 output only"),
    (["{real}", "{tmp}/o.h5", "--group", "g"], r"--group selects a signal group of an HDF5 input"),
    (["{real}", "{tmp}/o.xlsx"], r"o\.xlsx: unknown file extension '\.xlsx'"),
    (["{tmp}/missing.csv", "{tmp}/o.h5"], r"missing\.csv: no such file"),
])
def test_convert_option_errors(runner, tmp_path, real, args, match):
    argv = [a.format(real=real, tmp=tmp_path) for a in args]
    assert_one_line_failure(runner.invoke(convert_cmd, argv), EXIT_INVALID, match)
    assert not any(p.name.startswith("o.") for p in tmp_path.iterdir())


def test_convert_group_selection(runner, tmp_path, th):
    p = write_signals(tmp_path / "m.h5", {"a": th, "b": th.with_meta(which="b")})
    assert hdf5.validate(p) == []
    assert_one_line_failure(runner.invoke(convert_cmd, [str(p), str(tmp_path / "o.csv")]), EXIT_INVALID,
                            r"2 signal groups and none called 'responses'; choose one of: a, b")
    r = runner.invoke(convert_cmd, [str(p), str(tmp_path / "o.h5"), "--group", "b"])
    assert r.exit_code == 0
    assert hdf5.validate(tmp_path / "o.h5") == []
    got = hdf5.read_signals(tmp_path / "o.h5")
    assert list(got) == ["b"] and got["b"].meta == {"which": "b"}  # group name and meta carried over
    assert_one_line_failure(runner.invoke(convert_cmd, [str(p), str(tmp_path / "o2.csv"), "--group", "zz"]),
                            EXIT_INVALID, r"no signal group 'zz'; groups: a, b")


def test_convert_frf_file_is_refused(runner, tmp_path):
    f = write_frf(tmp_path / "f.h5", freq=[1.0], H=np.ones((1, 1, 1)), input_names=("a",),
                  output_names=("x",), input_units=("m",), output_units=("g",))
    assert hdf5.validate(f) == []
    assert_one_line_failure(runner.invoke(convert_cmd, [str(f), str(tmp_path / "o.csv")]), EXIT_INVALID,
                            r"content is 'frf', expected 'time_history' or 'iteration_run'")
