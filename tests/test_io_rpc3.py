"""MTS RPC III: the real nCode file, hand-built files, write -> read round trips, refusals.

Layers:
1. the real nCode-written file against the values in tests/data/README.md;
2. small files built byte by byte here (an independent encoder of the layout) to test
   header defaults, demultiplexing, half frames, partial groups and every refusal;
3. the writer's bytes decoded by an independent loop decoder, then full round trips.

Tolerances: int16 files hold round(x / SCALE) counts, so a value comes back within half
a count, SCALE/2 (plus 1e-12 relative for the float64 arithmetic); float32 files come
back exactly as ``x.astype(float32)``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from rpc.io.errors import FileFormatError, OutputExistsError, RPC3Error, SignalDataError
from rpc.io.rpc3 import INT16_MAX_COUNTS, read_rpc3, read_rpc3_header, write_rpc3
from plant.signals import TimeHistory

REAL = "rpc3/pyRPC3_test1.rsp"

# tests/data/README.md, "Expected values": strings so the tolerance follows the printed digits
EXPECTED = [
    # DESC, UNITS, SCALE, max, min, mean, rms, argmax, argmin
    ("FDO_54xLoc_sh", "N", "7.384259E-03", "241.960", "-220.723", "12.8782", "70.1318", 530, 1962),
    ("ACC_76zGlob", "m/s^2", "3.518849E-03", "115.302", "88.133", "99.7333", "99.8770", 438, 169),
    ("FFG_78zGlob", "N", "3.784186E-03", "123.996", "93.504", "107.843", "108.013", 259, 170),
    ("FAD_7yknc", "N", "4.735968E-03", "155.184", "103.831", "125.410", "125.717", 1149, 1237),
    ("D_23magLo", "mm", "3.056326E-02", "1001.466", "-85.577", "392.085", "438.468", 1605, 1625),
]


def half_unit(text: str) -> float:
    """Half a unit in the last printed decimal of ``text`` (the rounding of a printed value)."""
    decimals = len(text.partition(".")[2])
    return 0.5 * 10.0 ** (-decimals)


# ---------------------------------------------------------------------------
# 1. the real file
# ---------------------------------------------------------------------------
@pytest.fixture
def real(research_data):
    return research_data / REAL


def test_real_file_channels_and_layout(real):
    th = read_rpc3(real)
    assert th.names == tuple(e[0] for e in EXPECTED)
    assert th.units == tuple(e[1] for e in EXPECTED)
    assert th.fs == 250.0  # DELTA_T = 4.000000E-03 s
    assert th.n_samples == 2048 and th.duration == pytest.approx(8.192)
    h = th.meta["rpc3_header"]
    assert len(h) == 59 and "DATA_TYPE" not in h and "INT_FULL_SCALE" not in h
    assert th.meta["rpc3_data_type"] == "SHORT_INTEGER"  # the spec default
    assert th.meta["rpc3_byte_order"] == "little"
    assert [h[f"SCALE.CHAN_{i + 1}"] for i in range(5)] == [e[2] for e in EXPECTED]


def test_real_file_values_match_readme(real):
    """README values to their printed digits, plus one int16 count (SCALE).

    The README figures agree with nCode's header statistics, which nCode computed before
    int16 quantisation (its max of channel 1 is count 32768, which int16 cannot hold);
    e.g. channel 3's decoded min is 93.50345, the README prints 93.504.  One count covers it.
    """
    d = read_rpc3(real).data
    for i, (_, _, scale, mx, mn, mean, rms, amax, amin) in enumerate(EXPECTED):
        x = d[i]
        for got, want in ((x.max(), mx), (x.min(), mn), (x.mean(), mean), (np.sqrt(np.mean(x**2)), rms)):
            assert abs(got - float(want)) <= half_unit(want) + float(scale), (i, got, want)
        assert int(np.argmax(x)) == amax and int(np.argmin(x)) == amin
    assert abs(d[0].std(ddof=1) - 68.956) <= half_unit("68.956")


def test_real_file_matches_ncode_statistics(real):
    """nCode's own stats in the header: max, min, mean, std(n-1), rms and 1-based argmax/argmin.

    nCode computed them before int16 quantisation (channel 1's max is 32768 counts, one more
    than int16 holds), so they agree with the decoded data to about one count: atol = 1.5 x
    SCALE (one count plus the 7-digit printing of SCALE over 32768 counts).
    """
    th = read_rpc3(real)
    h = th.meta["rpc3_header"]
    for i in range(5):
        stat = [float(v) for v in h[f"NCODE_STAT1_CHAN_{i + 1}"].split(",")]
        x = th.data[i]
        np.testing.assert_allclose([x.max(), x.min(), x.mean(), x.std(ddof=1), np.sqrt(np.mean(x**2))],
                                   stat, rtol=0, atol=1.5 * float(EXPECTED[i][2]))
        imax, imin, _ = (int(v) for v in h[f"NCODE_STAT2_CHAN_{i + 1}"].split(","))
        assert (int(np.argmax(x)) + 1, int(np.argmin(x)) + 1) == (imax, imin)


def test_real_file_scaled_counts(real):
    """Engineering value = int16 count x SCALE: every value is an integer multiple of its scale."""
    th = read_rpc3(real)
    for i, e in enumerate(EXPECTED):
        counts = th.data[i] / float(e[2])
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        assert np.abs(counts).max() <= 32767


# ---------------------------------------------------------------------------
# 2. hand-built files
# ---------------------------------------------------------------------------
def header_bytes(entries: list[tuple[str, str]], n_blocks: int | None = None,
                 n_params: int | None = None) -> bytes:
    """Encode header entries; NUM_HEADER_BLOCKS/NUM_PARAMS values of None are filled in."""
    n_params = len(entries) if n_params is None else n_params
    need = -(-len(entries) // 4)
    n_blocks = need if n_blocks is None else n_blocks
    out = bytearray(max(n_blocks, need) * 512)
    for i, (k, v) in enumerate(entries):
        if k == "NUM_HEADER_BLOCKS" and v is None:
            v = str(n_blocks)
        if k == "NUM_PARAMS" and v is None:
            v = str(n_params)
        out[i * 128:i * 128 + 32] = k.encode().ljust(32, b"\0")
        out[i * 128 + 32:(i + 1) * 128] = v.encode().ljust(96, b" ")  # space padding, also legal
    return bytes(out[:n_blocks * 512])


def base_entries(**over: str | None) -> list[tuple[str, str]]:
    """2 channels, 4 points per frame, 8 per group, 3 frames -> 2 groups, the last one half used."""
    e = {"FORMAT": "BINARY", "NUM_HEADER_BLOCKS": None, "NUM_PARAMS": None,
         "FILE_TYPE": "TIME_HISTORY", "DELTA_T": "1.0E-02", "CHANNELS": "2",
         "PTS_PER_FRAME": "4", "PTS_PER_GROUP": "8", "FRAMES": "3",
         "DESC.CHAN_1": "left", "UNITS.CHAN_1": "mm", "SCALE.CHAN_1": "0.5",
         "DESC.CHAN_2": "right", "UNITS.CHAN_2": "N", "SCALE.CHAN_2": "2.0"}
    for k, v in over.items():
        k = k.replace("__", ".")
        if v is None:
            e.pop(k, None)
        else:
            e[k] = v
    return list(e.items())


COUNTS = np.array([np.arange(1, 13), -np.arange(1, 13) * 100])  # (2 ch, 12 points = 3 frames)


def data_bytes(counts: np.ndarray = COUNTS, ppg: int = 8, dtype: str = "<i2", pad_to: int = 16) -> bytes:
    """Demultiplex (n_ch, n) counts into groups of ``ppg`` points per channel, zero-padded."""
    n_ch, n = counts.shape
    padded = np.zeros((n_ch, pad_to), dtype=dtype)
    padded[:, :n] = counts
    out = b""
    for g in range(pad_to // ppg):
        for c in range(n_ch):
            out += padded[c, g * ppg:(g + 1) * ppg].tobytes()
    return out


def write_file(tmp_path, name="f.rsp", entries=None, data=None, **kw) -> Path:
    path = tmp_path / name
    path.write_bytes(header_bytes(entries if entries is not None else base_entries(), **kw)
                     + (data_bytes() if data is None else data))
    return path


def test_handmade_defaults_and_partial_group(tmp_path):
    th = read_rpc3(write_file(tmp_path))
    np.testing.assert_array_equal(th.data, COUNTS * np.array([[0.5], [2.0]]))
    assert th.fs == 100.0 and th.names == ("left", "right") and th.units == ("mm", "N")
    assert th.meta["rpc3_data_type"] == "SHORT_INTEGER"


def test_handmade_half_frame(tmp_path):
    th = read_rpc3(write_file(tmp_path, entries=base_entries(HALF_FRAMES="1")))
    assert th.n_samples == 10  # 3 frames x 4 points - half a frame
    np.testing.assert_array_equal(th.data, (COUNTS * np.array([[0.5], [2.0]]))[:, :10])


def test_handmade_compact_last_group_is_tolerated(tmp_path):
    """Some writers stop after the last used frame instead of padding the group."""
    full = data_bytes()
    compact = full[:2 * 8 * 2] + COUNTS[0, 8:].astype("<i2").tobytes() + COUNTS[1, 8:].astype("<i2").tobytes()
    th = read_rpc3(write_file(tmp_path, data=compact))
    np.testing.assert_array_equal(th.data, COUNTS * np.array([[0.5], [2.0]]))


@pytest.mark.parametrize("fmt, order", [("BINARY_IEEE_LITTLE_END", "<"), ("BINARY_IEEE_BIG_END", ">")])
def test_handmade_float32_byte_orders(tmp_path, fmt, order):
    values = np.array([[0.25, -1.5, 3.0, 1e-3] * 3, [7.0, 8.0, -9.0, 0.0] * 3], dtype=np.float32)
    entries = base_entries(FORMAT=fmt, DATA_TYPE="FLOATING_POINT")
    th = read_rpc3(write_file(tmp_path, entries=entries, data=data_bytes(values, dtype=order + "f4")))
    np.testing.assert_array_equal(th.data, values.astype(float))  # SCALE is not applied to floats
    assert th.meta["rpc3_byte_order"] == ("little" if order == "<" else "big")


def test_handmade_missing_names_default(tmp_path):
    th = read_rpc3(write_file(tmp_path, entries=base_entries(DESC__CHAN_2=None)))
    assert th.names == ("left", "CHAN_2") and th.meta["rpc3_names_defaulted"] == ["CHAN_2"]


def test_empty_units_policy(tmp_path):
    path = write_file(tmp_path, entries=base_entries(UNITS__CHAN_2=""))
    with pytest.raises(RPC3Error, match=r"UNITS\.CHAN_2 of channel 'right' is missing or empty; "
                                        r"the toolkit requires units"):
        read_rpc3(path)
    th = read_rpc3(path, default_unit="V")
    assert th.units == ("mm", "V") and th.meta["rpc3_units_defaulted"] == ["right"]


def test_header_reader(tmp_path):
    h = read_rpc3_header(write_file(tmp_path))
    assert list(h)[:3] == ["FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS"]
    assert h["NUM_HEADER_BLOCKS"] == "4" and h["UNITS.CHAN_1"] == "mm"


def _f32_with(value: float) -> bytes:
    v = np.ones((2, 12), dtype=np.float32)
    v[1, 6] = value
    return data_bytes(v, dtype="<f4")


BAD_FILES = [
    # (entries, header kwargs, data or None, exception, match)
    (base_entries(FORMAT="ASCII"), {}, None, RPC3Error, r"header: FORMAT='ASCII' is not supported"),
    (base_entries(CHANNELS=None), {}, None, RPC3Error, r"missing required header key 'CHANNELS'"),
    (base_entries(DELTA_T=None), {}, None, RPC3Error, r"missing required header key 'DELTA_T'"),
    (base_entries(), {"n_blocks": 2}, None, RPC3Error,
     r"NUM_HEADER_BLOCKS=2 is too small for NUM_PARAMS=15 \(4 blocks of 4 entries needed\)"),
    (base_entries(CHANNELS="two"), {}, None, RPC3Error, r"CHANNELS='two' is not an integer"),
    (base_entries(CHANNELS="0"), {}, None, RPC3Error, r"CHANNELS=0 must be >= 1"),
    (base_entries(FRAMES="0"), {}, None, RPC3Error, r"FRAMES=0: the file holds no data \(zero length\)"),
    (base_entries(DELTA_T="0.0"), {}, None, RPC3Error, r"DELTA_T='0.0' must be > 0 s"),
    (base_entries(DELTA_T="nan"), {}, None, RPC3Error, r"DELTA_T='nan' is not finite"),
    (base_entries(PTS_PER_GROUP="6"), {}, None, RPC3Error,
     r"PTS_PER_GROUP=6 is not a whole number of frames \(PTS_PER_FRAME=4\)"),
    (base_entries(HALF_FRAMES="2"), {}, None, RPC3Error, r"HALF_FRAMES=2 must be 0 or 1"),
    (base_entries(DATA_TYPE="DOUBLE"), {}, None, RPC3Error, r"DATA_TYPE='DOUBLE' is not supported"),
    (base_entries(FILE_TYPE="CONFIGURATION"), {}, None, RPC3Error,
     r"FILE_TYPE='CONFIGURATION': only TIME_HISTORY files are supported"),
    (base_entries(SCALE__CHAN_2=None), {}, None, RPC3Error,
     r"missing SCALE\.CHAN_2 \(required for SHORT_INTEGER data\)"),
    (base_entries(SCALE__CHAN_1="0"), {}, None, RPC3Error, r"SCALE\.CHAN_1=0 would zero channel 'left'"),
    (base_entries(UNITS__CHAN_1=None), {}, None, RPC3Error, r"UNITS\.CHAN_1 of channel 'left' is missing"),
    (base_entries(DESC__CHAN_2="left"), {}, None, SignalDataError, r"duplicate channel name 'left'"),
    (base_entries(RPCTK_NUM_SAMPLES="13"), {}, None, RPC3Error,
     r"RPCTK_NUM_SAMPLES=13 is outside 1\.\.12"),
    (base_entries(), {}, b"", RPC3Error, r"truncated data: 64 bytes expected .*, 0 found"),
    (base_entries(), {}, data_bytes()[:20], RPC3Error,
     r"truncated data: 64 bytes expected after the 2048-byte header \(2 channels x 2 groups x 8 "
     r"points x 2 bytes\), 20 found"),
    (base_entries(DATA_TYPE="FLOATING_POINT"), {}, data_bytes(), RPC3Error,
     r"128 bytes expected .* 64 found \(the size fits SHORT_INTEGER data: is DATA_TYPE missing or wrong\?\)"),
    (base_entries(DATA_TYPE="FLOATING_POINT"), {}, _f32_with(np.nan), SignalDataError,
     r"channel 'right' has a non-finite value \(nan\) at sample 6 \(t = 0\.06 s\)"),
    (base_entries(DATA_TYPE="FLOATING_POINT"), {}, _f32_with(-np.inf), SignalDataError,
     r"channel 'right' has a non-finite value \(-inf\) at sample 6"),
]


@pytest.mark.parametrize("entries, kw, data, exc, match",
                         BAD_FILES)
def test_bad_files_refused_in_one_line(tmp_path, entries, kw, data, exc, match):
    path = write_file(tmp_path, entries=entries, data=data, **kw)
    with pytest.raises(exc, match=match) as info:
        read_rpc3(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    assert isinstance(info.value, FileFormatError) and isinstance(info.value, ValueError)


def test_extra_trailing_bytes_are_ignored(tmp_path):
    th = read_rpc3(write_file(tmp_path, data=data_bytes() + b"\0" * 448))
    assert th.n_samples == 12


@pytest.mark.parametrize("raw, match", [
    (b"", r"empty file \(0 bytes\)"),
    (b"FORMAT" + b"\0" * 100, r"too short for an RPC III header \(106 bytes"),
    (b"\x89HDF\r\n\x1a\n" + b"\0" * 1000, r"not an RPC III file: header entry 1 is .*expected 'FORMAT'"),
    (b"time,a\n[s],[m]\n" + b"0,1\n" * 200, r"not an RPC III file: header entry 1 is"),
])
def test_not_rpc3(tmp_path, raw, match):
    path = tmp_path / "x.rsp"
    path.write_bytes(raw)
    with pytest.raises(RPC3Error, match=match) as info:
        read_rpc3(path)
    assert "\n" not in str(info.value)


def test_header_order_and_duplicates(tmp_path):
    e = base_entries()
    swapped = [e[0], e[2], e[1]] + e[3:]
    with pytest.raises(RPC3Error, match=r"header entry 2 is 'NUM_PARAMS', expected 'NUM_HEADER_BLOCKS'"):
        read_rpc3(write_file(tmp_path, entries=swapped))
    dup = e + [("UNITS.CHAN_1", "m")]
    with pytest.raises(RPC3Error, match=r"header: duplicate header key 'UNITS\.CHAN_1' \(entry 16\)"):
        read_rpc3(write_file(tmp_path, entries=dup))
    path = tmp_path / "short.rsp"
    path.write_bytes(header_bytes(base_entries(), n_blocks=8)[:2048])  # claims 8 blocks, has 4
    with pytest.raises(RPC3Error, match=r"truncated header: NUM_HEADER_BLOCKS=8 needs 4096 bytes, file has 2048"):
        read_rpc3(path)


# ---------------------------------------------------------------------------
# 3. writer
# ---------------------------------------------------------------------------
@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


def make_th(rng, n_ch=3, n=2048, fs=1024.0, t0=0.0) -> TimeHistory:
    amp = np.array([1.0, 250.0, 1e-4, 3.0, 0.5])[:n_ch, None]  # very different channel ranges
    return TimeHistory(amp * rng.standard_normal((n_ch, n)), fs,
                       tuple(f"spindle_{c}_acc" for c in "ABCDE"[:n_ch]), ("m/s^2", "N", "m", "V", "°C")[:n_ch], t0)


def decode_independently(path) -> tuple[dict[str, str], np.ndarray]:
    """Loop decoder (not the module's reshape) for the padded layout the writer promises."""
    raw = path.read_bytes()
    head = {}
    for i in range(0, 512 * int(raw[160:256].split(b"\0")[0]), 128):
        key = raw[i:i + 32].split(b"\0")[0].decode("cp1252")
        if key:
            head[key] = raw[i + 32:i + 128].split(b"\0")[0].decode("cp1252")
    n_ch, ppg = int(head["CHANNELS"]), int(head["PTS_PER_GROUP"])
    dt = ("<" if head["FORMAT"] == "BINARY" else ">") + ("i2" if head["DATA_TYPE"] == "SHORT_INTEGER" else "f4")
    size = np.dtype(dt).itemsize
    body = raw[512 * int(head["NUM_HEADER_BLOCKS"]):]
    n_groups = len(body) // (n_ch * ppg * size)
    assert len(body) == n_groups * n_ch * ppg * size  # whole, padded groups
    chans = [[] for _ in range(n_ch)]
    pos = 0
    for _ in range(n_groups):
        for c in range(n_ch):
            chans[c].extend(np.frombuffer(body[pos:pos + ppg * size], dtype=dt).tolist())
            pos += ppg * size
    return head, np.array(chans)


def test_writer_bytes_layout(tmp_path):
    """Channel c, sample k = 100 c + k written as float32, 4 points/frame, 8/group, 11 samples."""
    data = np.array([[100.0 * c + k for k in range(11)] for c in range(3)])
    th = TimeHistory(data, 10.0, ("a", "b", "c"), ("m", "m", "m"))
    path = write_rpc3(tmp_path / "x.rsp", th, data_type="float32", pts_per_frame=4, pts_per_group=8)
    raw = path.read_bytes()
    head, decoded = decode_independently(path)
    assert raw[:6] == b"FORMAT" and raw[32:38] == b"BINARY"
    assert raw[128:145] == b"NUM_HEADER_BLOCKS" and raw[256:266] == b"NUM_PARAMS"
    n_params, n_blocks = int(head["NUM_PARAMS"]), int(head["NUM_HEADER_BLOCKS"])
    assert n_blocks == -(-n_params // 4) and len(head) == n_params
    for key in ("FILE_TYPE", "TIME_TYPE", "DELTA_T", "CHANNELS", "PTS_PER_FRAME", "PTS_PER_GROUP",
                "FRAMES", "HALF_FRAMES", "DATA_TYPE", "INT_FULL_SCALE", "PARTITIONS", "DATE",
                "REPEATS", "BYPASS_FILTER", "PART.CHAN_1", "PART.NCHAN_1"):
        assert key in head, key
    for c in range(1, 4):
        for key in ("DESC", "UNITS", "SCALE", "UPPER_LIMIT", "LOWER_LIMIT", "MAP"):
            assert f"{key}.CHAN_{c}" in head
    # 11 samples -> 3 frames of 4 (12 points), HALF_FRAMES 0 since 3 > 4/2; 2 groups of 8
    assert (head["FRAMES"], head["HALF_FRAMES"], head["RPCTK_NUM_SAMPLES"]) == ("3", "0", "11")
    assert decoded.shape == (3, 16)
    np.testing.assert_array_equal(decoded[:, :11], data)
    np.testing.assert_array_equal(decoded[:, 11], data[:, -1])  # last frame padded by holding
    np.testing.assert_array_equal(decoded[:, 12:], 0.0)  # unused frame of the last group
    assert len(raw) == 512 * n_blocks + 3 * 16 * 4


@pytest.mark.parametrize("n, ppf, ppg, frames, half", [
    (2048, 1024, 2048, 2, 0),  # whole frames, whole group
    (1500, 1024, 2048, 2, 1),  # half frame (476 <= 512 points in the last frame)
    (1800, 1024, 2048, 2, 0),  # last frame more than half used
    (2900, 1024, 2048, 3, 0),  # partial last group (3 frames in 2 groups of 2)
    (2100, 1024, 4096, 3, 1),  # half frame inside a partial group
    (6, 4, 8, 2, 1),           # tiny frames, half frame
    (1, 256, 512, 1, 1),       # one sample
])
@pytest.mark.parametrize("data_type", ["int16", "float32"])
@pytest.mark.parametrize("byte_order", ["little", "big"])
def test_round_trip(tmp_path, rng, n, ppf, ppg, frames, half, data_type, byte_order):
    th = make_th(rng, 5, n, 409.6, t0=-0.75)
    path = write_rpc3(tmp_path / "t.drv", th, data_type=data_type, byte_order=byte_order,
                      pts_per_frame=ppf, pts_per_group=ppg)
    head = read_rpc3_header(path)
    assert (int(head["FRAMES"]), int(head["HALF_FRAMES"])) == (frames, half)
    assert head["FORMAT"] == ("BINARY" if byte_order == "little" else "BINARY_IEEE_BIG_END")
    assert head["TIME_TYPE"] == "DRIVE"  # from the .drv extension
    back = read_rpc3(path)
    assert back.names == th.names and back.units == th.units
    assert back.fs == th.fs and back.t0 == th.t0 and back.n_samples == n
    if data_type == "float32":
        np.testing.assert_array_equal(back.data, th.data.astype(np.float32).astype(float))
    else:
        scale = np.array([float(head[f"SCALE.CHAN_{c + 1}"]) for c in range(5)])
        np.testing.assert_allclose(scale, np.abs(th.data).max(axis=1) / INT16_MAX_COUNTS, rtol=1e-15)
        err = np.abs(back.data - th.data)
        assert np.all(err <= scale[:, None] / 2 * (1 + 1e-12))


def test_int16_extremes_and_zero_channel(tmp_path):
    data = np.array([[0.0, 0.0, 0.0, 0.0], [-3.0, 3.0, 1.5, 0.0], [1e-300, -2e-300, 0.0, 1e-300]])
    th = TimeHistory(data, 100.0, ("zero", "pm", "tiny"), ("m", "m", "m"))
    path = write_rpc3(tmp_path / "e.rsp", th, pts_per_frame=4)
    head, counts = decode_independently(path)
    assert head["SCALE.CHAN_1"] == "1.000000E+00"  # all-zero channel
    assert counts[1, :2].tolist() == [-INT16_MAX_COUNTS, INT16_MAX_COUNTS]
    back = read_rpc3(path)
    np.testing.assert_array_equal(back.data[0], 0.0)
    np.testing.assert_allclose(back.data[1], data[1], atol=3.0 / INT16_MAX_COUNTS / 2)


@pytest.mark.parametrize("fs", [250.0, 3000.0, 1234.5, 409.6, 1 / 0.0007, 44100.0])
def test_sample_rate_round_trip(tmp_path, fs):
    th = TimeHistory(np.zeros((1, 4)), fs, ("x",), ("m",))
    assert read_rpc3(write_rpc3(tmp_path / "fs.rsp", th, pts_per_frame=4)).fs == fs


def test_fs_snapped_for_seven_digit_delta_t(tmp_path):
    """nCode prints DELTA_T with 7 digits: 1/3.333333E-04 = 3000.0003 Hz is read as 3000 Hz."""
    path = write_file(tmp_path, entries=base_entries(DELTA_T="3.333333E-04"))
    assert read_rpc3(path).fs == 3000.0
    path = write_file(tmp_path, "g.rsp", entries=base_entries(DELTA_T="3.333000E-04"))
    # 3000.3 Hz: 3000 Hz would need DELTA_T 3.333333E-04, outside the printed 7 digits
    assert read_rpc3(path).fs == pytest.approx(1 / 3.333e-4, rel=1e-15)  # within an ulp or two


def test_writer_time_type_and_refusals(tmp_path, rng):
    th = make_th(rng, 2, 100)
    assert read_rpc3_header(write_rpc3(tmp_path / "a.rsp", th))["TIME_TYPE"] == "RESPONSE"
    path = tmp_path / "a.rsp"
    before = path.read_bytes()
    with pytest.raises(OutputExistsError, match=r"a\.rsp: file exists"):
        write_rpc3(path, th)
    assert path.read_bytes() == before
    write_rpc3(path, th, force=True, data_type="float32")
    assert read_rpc3_header(path)["DATA_TYPE"] == "FLOATING_POINT"
    with pytest.raises(ValueError, match=r"pts_per_frame=5 must be an even integer"):
        write_rpc3(tmp_path / "b.rsp", th, pts_per_frame=5)
    with pytest.raises(ValueError, match=r"pts_per_group=1000 must be a positive multiple of pts_per_frame=256"):
        write_rpc3(tmp_path / "b.rsp", th, pts_per_frame=256, pts_per_group=1000)
    with pytest.raises(ValueError, match=r"data_type='int32'"):
        write_rpc3(tmp_path / "b.rsp", th, data_type="int32")
    long = TimeHistory(th.data, th.fs, ("x" * 97, "y"), th.units)
    with pytest.raises(RPC3Error, match=r"channel name 'x+' is 97 bytes; the RPC III header allows 96"):
        write_rpc3(tmp_path / "b.rsp", long)
    arrow = TimeHistory(th.data, th.fs, th.names, ("m", "m→s"))
    with pytest.raises(RPC3Error, match=r"unit 'm→s' cannot be written in the RPC III header"):
        write_rpc3(tmp_path / "b.rsp", arrow)
    nan = TimeHistory(np.where(th.data > 1.0, np.nan, th.data), th.fs, th.names, th.units)
    with pytest.raises(SignalDataError, match=r"non-finite value"):
        write_rpc3(tmp_path / "b.rsp", nan)
    huge = TimeHistory(np.full((1, 3), 1e39), th.fs, ("x",), ("m",))
    with pytest.raises(RPC3Error, match=r"channel 'x' exceeds the float32 range"):
        write_rpc3(tmp_path / "b.rsp", huge, data_type="float32")
    nounit = TimeHistory(th.data, th.fs, th.names, ("m", " "))
    with pytest.raises(SignalDataError, match=r"channel 'spindle_B_acc' has no unit"):
        write_rpc3(tmp_path / "b.rsp", nounit)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.rsp"]  # nothing half-written


def test_written_file_readable_without_extension_keys(tmp_path, rng):
    """A reader that ignores RPCTK_* keys sees the padded record (held last value), t0 = 0."""
    th = make_th(rng, 2, 1500)
    path = write_rpc3(tmp_path / "p.rsp", th, data_type="float32")
    raw = bytearray(path.read_bytes())
    for i in range(0, 512 * int(read_rpc3_header(path)["NUM_HEADER_BLOCKS"]), 128):
        if raw[i:i + 6] == b"RPCTK_":
            raw[i:i + 128] = b"\0" * 128  # blank entry, as a foreign writer would not have it
    path.write_bytes(bytes(raw))
    back = read_rpc3(path)
    assert back.n_samples == 1536 and back.t0 == 0.0  # 2 frames - half frame
    np.testing.assert_array_equal(back.data[:, 1500:], np.repeat(back.data[:, 1499:1500], 36, axis=1))
    assert re.fullmatch(r"\d\d:\d\d:\d\d \d\d-[A-Z]{3}-\d\d", read_rpc3_header(path)["DATE"])
