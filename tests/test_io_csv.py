"""CSV time histories: exact round trips, sample-rate inference, every refusal.

The writer prints shortest round-trip floats, so write -> read is exact for data, fs, t0.
"""

from __future__ import annotations

import numpy as np
import pytest

from rpc.io.csv import TIME_TOLERANCE, read_csv, write_csv
from rpc.io.errors import CSVError, OutputExistsError, SignalDataError
from plant.signals import TimeHistory


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(11)


def write_text(tmp_path, text: str, name: str = "x.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("fs, t0", [(1000.0, 0.0), (1234.5, 2.5), (1 / 0.0007, -1.0), (3.0, 1e-3)])
def test_round_trip_exact(tmp_path, rng, fs, t0):
    th = TimeHistory(rng.standard_normal((3, 400)) * [[1.0], [1e-9], [1e6]], fs,
                     ("spindle_FL_acc", 'odd, "name"', "x"), ("m/s^2", "N·m", "1"), t0)
    path = write_csv(tmp_path / "a.csv", th)
    back = read_csv(path)
    np.testing.assert_array_equal(back.data, th.data)
    assert back.fs == fs and back.t0 == t0
    assert back.names == th.names and back.units == th.units
    assert back.meta == {"source_format": "csv"}


def test_written_layout(tmp_path):
    th = TimeHistory([[1.0, 2.0], [0.5, -0.25]], 10.0, ("a", "b"), ("m", "N"))
    text = write_csv(tmp_path / "a.csv", th).read_text()
    assert text == "# rpc-toolkit csv v1\ntime,a,b\n[s],[m],[N]\n0.0,1.0,0.5\n0.1,2.0,-0.25\n"


def test_foreign_file_with_rounded_times(tmp_path):
    """3 kHz printed with 6 decimals (rounding up to 0.15 % of dt): fs snaps to 3000 Hz."""
    t = np.arange(30) / 3000.0
    lines = ["Time,Force", "[s],[kN]"] + [f"{ti:.6f},{np.sin(ti * 50):.4f}" for ti in t]
    th = read_csv(write_text(tmp_path, "\n".join(lines) + "\n\n"))
    assert th.fs == 3000.0 and th.names == ("Force",) and th.units == ("kN",)


def test_comments_and_blank_lines_are_skipped(tmp_path):
    text = "# made by hand\n\ntime , a\n[s], [m]\n# a comment\n0,1\n\n0.5,2\n1.0,3\n"
    th = read_csv(write_text(tmp_path, text))
    assert th.fs == 2.0 and th.data.tolist() == [[1.0, 2.0, 3.0]]


def test_one_channel_with_t0(tmp_path):
    th = read_csv(write_text(tmp_path, "t,a\n[s],[m]\n10.0,1\n10.25,2\n"))
    assert th.t0 == 10.0 and th.fs == 4.0


BAD = [
    ("", CSVError, r"empty file"),
    ("time,a\n", CSVError, r"expected a line of column names and a line of \[units\]"),
    ("time\n[s]\n0\n", CSVError, r"line 1: 1 column: need a time column and at least one channel"),
    ("time,a\n[s]\n0,1\n", CSVError, r"line 2: 1 units for 2 columns"),
    ("time,a\ns,m\n0,1\n", CSVError, r"line 2: unit of column 'time' must be in square brackets, got 's'"),
    ("time,a\n[ms],[m]\n0,1\n1,2\n", CSVError, r"first column 'time' must be time in \[s\], got \[ms\]"),
    ("time,a\n[s],[]\n0,1\n1,2\n", CSVError, r"channel 'a' has no unit \(\[\]\); the toolkit requires units"),
    ("time,a\n[s],[m]\n", CSVError, r"no data rows \(zero-length signal\)"),
    ("time,a\n[s],[m]\n0,1\n", CSVError, r"one sample only: the sample rate cannot be inferred"),
    ("time,a\n[s],[m]\n0,1\n1,2,3\n", CSVError, r"line 4: 3 values, expected 2"),
    ("time,a\n[s],[m]\n0,1\n1,\n", CSVError, r"line 4: column 'a': empty value"),
    ("time,a\n[s],[m]\n0,1\n1,abc\n", CSVError, r"line 4: column 'a': 'abc' is not a number"),
    ("time,a\n[s],[m]\n0,1\n1,nan\n2,3\n", SignalDataError, r"channel 'a' has a non-finite value \(nan\) at sample 1"),
    ("time,a\n[s],[m]\n0,1\n1,inf\n", SignalDataError, r"channel 'a' has a non-finite value \(inf\)"),
    ("time,a\n[s],[m]\n0,1\ninf,2\n", CSVError, r"line 4: time inf is not finite"),
    ("time,a\n[s],[m]\n0,1\n1,2\n1,3\n", CSVError, r"line 5: time column is not increasing \(1\.0 then 1\.0\)"),
    ("time,a\n[s],[m]\n0,1\n0.01,2\n0.03,3\n0.04,4\n", CSVError,
     r"line 5: time column is not uniformly sampled: step 0\.02 s to t=0\.03 s is 2 x the typical "
     r"step 0\.01 s \(missing or repeated samples\?\)"),
    # slow drift: every step within 1 % of the median, but the middle stamp is 0.2 dt off the grid
    ("time,a\n[s],[m]\n" + "".join(f"{t!r},1\n" for t in np.concatenate(
        [[0.0], np.cumsum([0.0099] * 20 + [0.0101] * 20)]).tolist()),
     CSVError, r"line 23: time column is not uniformly sampled: t=0\.19[78]\d* s deviates 0\.2 sample"),
    ("time,a,a\n[s],[m],[m]\n0,1,2\n1,2,3\n", SignalDataError, r"duplicate channel name 'a'"),
]


@pytest.mark.parametrize("text, exc, match", BAD)
def test_bad_files_refused_in_one_line(tmp_path, text, exc, match):
    path = write_text(tmp_path, text)
    with pytest.raises(exc, match=match) as info:
        read_csv(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg


def test_jitter_tolerance_boundary(tmp_path):
    """A stamp off by 0.9 % of dt passes (TIME_TOLERANCE = 1 %), off by 5 % is refused."""
    assert TIME_TOLERANCE == 0.01
    ok = "time,a\n[s],[m]\n0,1\n0.1009,2\n0.2,3\n0.3,4\n"
    assert read_csv(write_text(tmp_path, ok)).n_samples == 4
    bad = "time,a\n[s],[m]\n0,1\n0.105,2\n0.2,3\n0.3,4\n"
    with pytest.raises(CSVError, match=r"line 4: time column is not uniformly sampled"):
        read_csv(write_text(tmp_path, bad, "b.csv"))


def test_default_unit(tmp_path):
    th = read_csv(write_text(tmp_path, "time,a,b\n[s],[],[m]\n0,1,2\n1,2,3\n"), default_unit="V")
    assert th.units == ("V", "m") and th.meta["csv_units_defaulted"] == ["a"]


def test_not_utf8_and_missing(tmp_path):
    path = tmp_path / "bin.csv"
    path.write_bytes(b"\xff\xfe\x00\x01garbage")
    with pytest.raises(CSVError, match=r"bin\.csv: not UTF-8 text"):
        read_csv(path)
    with pytest.raises(FileNotFoundError, match=r"none\.csv: no such file"):
        read_csv(tmp_path / "none.csv")


def test_writer_refusals(tmp_path, rng):
    th = TimeHistory(rng.standard_normal((2, 5)), 10.0, ("a", "b"), ("m", "m"))
    path = write_csv(tmp_path / "a.csv", th)
    before = path.read_bytes()
    with pytest.raises(OutputExistsError, match=r"a\.csv: file exists"):
        write_csv(path, th)
    assert path.read_bytes() == before
    write_csv(path, th, force=True)
    with pytest.raises(CSVError, match=r"a channel is called 'time'"):
        write_csv(tmp_path / "b.csv", TimeHistory(th.data, 10.0, ("time", "b"), ("s", "m")))
    with pytest.raises(CSVError, match=r"unit 'm\[2\]' cannot be written to CSV"):
        write_csv(tmp_path / "b.csv", TimeHistory(th.data, 10.0, ("a", "b"), ("m", "m[2]")))
    with pytest.raises(CSVError, match=r"channel name 'a\\nb' cannot be written to CSV"):
        write_csv(tmp_path / "b.csv", TimeHistory(th.data, 10.0, ("a\nb", "b"), ("m", "m")))
    with pytest.raises(SignalDataError, match=r"zero-length signal"):
        write_csv(tmp_path / "b.csv", TimeHistory(np.zeros((2, 0)), 10.0, ("a", "b"), ("m", "m")))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]
