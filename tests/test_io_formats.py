"""Dispatch by extension, the shared signal checks, atomic output and the error hierarchy."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

import rpc.io as rio
from rpc.io import hdf5
from rpc.io._atomic import atomic_output
from rpc.io.errors import (
    CSVError,
    FileFormatError,
    OutputExistsError,
    RPC3Error,
    SchemaError,
    SignalDataError,
    UnsupportedFormatError,
)
from plant.signals import TimeHistory


@pytest.fixture
def th() -> TimeHistory:
    rng = np.random.default_rng(3)
    return TimeHistory(rng.standard_normal((2, 300)), 200.0, ("FL", "FR"), ("m/s^2", "m/s^2"), 0.25)


def test_public_api_is_exported():
    for name in rio.__all__:
        assert hasattr(rio, name), name
    for name in ("write_signals", "read_signals", "read_timehistory", "write_frf", "read_frf",
                 "write_run", "read_run", "validate", "check", "read_rpc3", "write_rpc3",
                 "read_csv", "write_csv", "read_timehistory_any", "write_timehistory_any",
                 "FileFormatError", "FRFData"):
        assert name in rio.__all__


@pytest.mark.parametrize("name, fmt", [
    ("a.h5", "hdf5"), ("a.HDF5", "hdf5"), ("a.rsp", "rpc3"), ("a.DRV", "rpc3"), ("a.tim", "rpc3"),
    ("a.rpc", "rpc3"), ("dir.v2/a.csv", "csv"),
])
def test_format_of(name, fmt):
    assert rio.format_of(name) == fmt


@pytest.mark.parametrize("name, match", [
    ("a.txt", r"a\.txt: unknown file extension '\.txt'; known: \.csv \.drv \.h5"),
    ("noext", r"noext: unknown file extension '\(none\)'"),
])
def test_unknown_extension(tmp_path, th, name, match):
    with pytest.raises(UnsupportedFormatError, match=match):
        rio.read_timehistory_any(name)
    with pytest.raises(UnsupportedFormatError, match=match):
        rio.write_timehistory_any(tmp_path / name, th)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, exact", [("x.h5", True), ("x.csv", True), ("x.rsp", False), ("x.tim", False)])
def test_any_round_trip(tmp_path, th, name, exact):
    path = rio.write_timehistory_any(tmp_path / name, th)
    if name.endswith(".h5"):
        assert hdf5.validate(path) == []
    back = rio.read_timehistory_any(path)
    assert back.names == th.names and back.units == th.units and back.fs == th.fs
    assert back.t0 == th.t0 and back.n_samples == th.n_samples
    if exact:
        np.testing.assert_array_equal(back.data, th.data)
    else:  # int16 default: within half a count of SCALE = max|x| / 32752
        scale = np.abs(th.data).max(axis=1, keepdims=True) / rio.rpc3.INT16_MAX_COUNTS
        assert np.all(np.abs(back.data - th.data) <= scale / 2 * (1 + 1e-12))


def test_any_options(tmp_path, th):
    p = rio.write_timehistory_any(tmp_path / "x.rsp", th, data_type="float32", byte_order="big")
    assert rio.read_rpc3_header(p)["FORMAT"] == "BINARY_IEEE_BIG_END"
    np.testing.assert_array_equal(rio.read_timehistory_any(p).data, th.data.astype(np.float32))
    with pytest.raises(TypeError, match=r"options \['data_type'\] apply to RPC III files only, not csv"):
        rio.write_timehistory_any(tmp_path / "x.csv", th, data_type="float32")
    with pytest.raises(ValueError, match=r"group= applies to HDF5 files only"):
        rio.write_timehistory_any(tmp_path / "y.rsp", th, group="g")
    with pytest.raises(ValueError, match=r"group= applies to HDF5 files only"):
        rio.read_timehistory_any(p, group="g")
    with pytest.raises(ValueError, match=r"default_unit applies to RPC III and CSV files only"):
        rio.read_timehistory_any(tmp_path / "z.h5", default_unit="m")
    h = rio.write_timehistory_any(tmp_path / "g.h5", th, group="drives")
    assert hdf5.validate(h) == []
    assert list(rio.read_signals(h)) == ["drives"]
    assert rio.read_timehistory_any(h, group="drives").names == th.names


def test_content_mismatch_between_extension_and_bytes(tmp_path, th):
    h5 = rio.write_timehistory_any(tmp_path / "x.h5", th)
    assert hdf5.validate(h5) == []
    fake = tmp_path / "x.rsp"
    fake.write_bytes(h5.read_bytes())
    with pytest.raises(RPC3Error, match=r"x\.rsp: not an RPC III file"):
        rio.read_timehistory_any(fake)
    fake_csv = tmp_path / "x.csv"
    fake_csv.write_bytes(h5.read_bytes())
    with pytest.raises(CSVError, match=r"x\.csv: not UTF-8 text"):
        rio.read_timehistory_any(fake_csv)


# ---------------------------------------------------------------------------
# shared checks
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("data, units, match", [
    (np.zeros((2, 0)), ("m", "m"), r"f\.x: zero-length signal \(0 samples\)"),
    (np.array([[0.0, np.nan], [1.0, 2.0]]), ("m", "m"),
     r"channel 'FL' has a non-finite value \(nan\) at sample 1 \(t = 0\.005 s\)"),
    (np.array([[0.0, 1.0], [np.inf, 2.0]]), ("m", "m"), r"channel 'FR' has a non-finite value \(inf\) at sample 0"),
    (np.zeros((2, 3)), ("m", ""), r"channel 'FR' has no unit \(units are required; use '1' for dimensionless\)"),
])
def test_check_signal(data, units, match):
    bad = TimeHistory(data, 200.0, ("FL", "FR"), units)
    with pytest.raises(SignalDataError, match=match):
        rio.check_signal(bad, "f.x")


def test_check_signal_accepts_good(th):
    rio.check_signal(th, "f.x", "/responses")


def test_stack_channels():
    out = rio.stack_channels("f.x", [np.arange(3), np.ones(3)], ["a", "b"])
    assert out.shape == (2, 3) and out.dtype == np.float64
    with pytest.raises(SignalDataError, match=r"f\.x: channels have unequal lengths \('a': 3, 'b': 2\)"):
        rio.stack_channels("f.x", [np.arange(3), np.ones(2)], ["a", "b"])
    with pytest.raises(SignalDataError, match=r"no channels"):
        rio.stack_channels("f.x", [], [])


# ---------------------------------------------------------------------------
# atomic output and errors
# ---------------------------------------------------------------------------
def test_atomic_output_success_and_permissions(tmp_path):
    target = tmp_path / "out.bin"
    with atomic_output(target) as tmp:
        assert tmp.parent == tmp_path and tmp.exists() and not target.exists()
        tmp.write_bytes(b"abc")
    assert target.read_bytes() == b"abc"
    assert list(tmp_path.iterdir()) == [target]
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask  # not mkstemp's 0600


def test_atomic_output_failure_keeps_target(tmp_path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="half way"):
        with atomic_output(target, force=True) as tmp:
            tmp.write_bytes(b"partial")
            raise RuntimeError("half way")
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]


def test_atomic_output_no_clobber_race(tmp_path):
    """A file that appears while writing is not overwritten without force."""
    target = tmp_path / "out.bin"
    with pytest.raises(OutputExistsError, match=r"out\.bin: file exists"):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"mine")
            target.write_bytes(b"theirs")
    assert target.read_bytes() == b"theirs" and list(tmp_path.iterdir()) == [target]


def test_atomic_output_bad_targets(tmp_path):
    with pytest.raises(IsADirectoryError, match="is a directory"):
        with atomic_output(tmp_path, force=True):
            pass
    with pytest.raises(FileNotFoundError, match=r"parent folder .* does not exist"):
        with atomic_output(tmp_path / "nope" / "x.h5"):
            pass


def test_error_hierarchy_and_one_line_messages():
    for cls in (UnsupportedFormatError, SchemaError, RPC3Error, CSVError, SignalDataError):
        assert issubclass(cls, FileFormatError) and issubclass(cls, ValueError)
    assert issubclass(OutputExistsError, FileExistsError)
    e = SchemaError("a.h5", "bad\nthing   here", "/responses")
    assert str(e) == "a.h5: /responses: bad thing here"
    assert (e.path, e.obj, e.problem) == ("a.h5", "/responses", "bad thing here")
    assert str(OutputExistsError("b.h5")) == "b.h5: file exists; refusing to overwrite (use force=True / --force)"


def test_select_keeps_the_history_when_nothing_changes():
    """Selecting a history's own channels in its order is the history itself (no copy of a long
    record); any other selection is a new one with those rows."""
    from plant.signals import TimeHistory

    th = TimeHistory(np.arange(12.0).reshape(3, 4), 1024.0, ("a", "b", "c"), ("m",) * 3)
    assert th.select(["a", "b", "c"]) is th
    sub = th.select(["c", "a"])
    assert sub.names == ("c", "a") and np.array_equal(sub.data, th.data[[2, 0]])
