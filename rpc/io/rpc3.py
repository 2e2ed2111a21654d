"""MTS RPC III time-history files (``.rsp``, ``.drv``, ``.tim``, any extension).

Layout (see ``docs/file-formats.md``, "RPC III"):

* **Header**: ``NUM_HEADER_BLOCKS`` blocks of 512 bytes, each holding four
  128-byte entries: a 32-byte keyword and a 96-byte value, ASCII text padded
  with NUL or spaces.  The first three entries are ``FORMAT``,
  ``NUM_HEADER_BLOCKS`` and ``NUM_PARAMS`` (the number of entries in use).
* **Data**: frames of ``PTS_PER_FRAME`` points, grouped in groups of
  ``PTS_PER_GROUP`` points (a whole number of frames).  Within a group all
  ``PTS_PER_GROUP`` values of channel 1 come first, then those of channel 2,
  and so on (demultiplexed).  The last group is padded to full size.
  ``DATA_TYPE`` ``SHORT_INTEGER`` stores int16 counts (engineering value =
  count × ``SCALE.CHAN_n``), ``FLOATING_POINT`` stores float32 engineering
  values.  ``FORMAT`` ``BINARY`` and ``BINARY_IEEE_LITTLE_END`` mean little
  endian, ``BINARY_IEEE_BIG_END`` big endian.
* **Length**: ``PTS_PER_FRAME × FRAMES`` points per channel, minus half a
  frame when ``HALF_FRAMES`` = 1.

Missing optional keys take the defaults in :data:`HEADER_DEFAULTS`
(``DATA_TYPE`` = ``SHORT_INTEGER``, ``INT_FULL_SCALE`` = 32768, ...).

Toolkit extension keys (ignored by other readers, which is harmless):
``RPCTK_NUM_SAMPLES`` (true number of samples, when the signal does not fill
the last frame or half frame) and ``RPCTK_T0`` (time of the first sample, s).
"""

from __future__ import annotations

import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal, Mapping

import numpy as np

from .. import __version__
from plant.signals import TimeHistory
from ._atomic import atomic_output
from ._checks import check_input_file, check_read_memory, check_signal, make_timehistory
from .errors import PathLike, RPC3Error

__all__ = [
    "HEADER_DEFAULTS",
    "INT16_MAX_COUNTS",
    "read_rpc3",
    "read_rpc3_header",
    "write_rpc3",
]

BLOCK_BYTES = 512
ENTRY_BYTES = 128
KEY_BYTES = 32
VALUE_BYTES = ENTRY_BYTES - KEY_BYTES
ENTRIES_PER_BLOCK = BLOCK_BYTES // ENTRY_BYTES

INT16_MAX_COUNTS = 32752
"""Counts the largest |sample| of a channel maps to when writing int16.

``SCALE.CHAN_n = max|x| / 32752``.  Keeping 15 counts (0.05 %) below the int16
limit 32767 means rounding, and the decimal printing of ``SCALE`` in the
header, can never push a sample out of range, and -32768 is never used (some
tools treat it as an overflow marker)."""

HEADER_DEFAULTS: dict[str, str] = {
    "FILE_TYPE": "TIME_HISTORY",
    "DATA_TYPE": "SHORT_INTEGER",
    "INT_FULL_SCALE": "32768",
    "HALF_FRAMES": "0",
    "REPEATS": "1",
    "BYPASS_FILTER": "0",
    "PARTITIONS": "1",
}
"""Values assumed for optional header keys that a file omits."""

_REQUIRED = ("CHANNELS", "DELTA_T", "PTS_PER_FRAME", "PTS_PER_GROUP", "FRAMES")
_BYTE_ORDER = {"BINARY": "<", "BINARY_IEEE_LITTLE_END": "<", "BINARY_IEEE_BIG_END": ">"}
_DTYPES = {"SHORT_INTEGER": "i2", "FLOATING_POINT": "f4"}
_ENCODING = "cp1252"  # header text; nCode writes e.g. "°C" as 0xB0


# ---------------------------------------------------------------------------
# header text
# ---------------------------------------------------------------------------
def _decode(raw: bytes) -> str:
    raw = raw.split(b"\0", 1)[0]
    try:
        text = raw.decode(_ENCODING)
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text.replace("\r", "").replace("\n", "").strip()


def _entry(raw: bytes) -> tuple[str, str]:
    return _decode(raw[:KEY_BYTES]), _decode(raw[KEY_BYTES:ENTRY_BYTES])


def _int(path: PathLike, header: dict[str, str], key: str) -> int:
    text = header[key]
    try:
        return int(text)
    except ValueError:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not value.is_integer():
            raise RPC3Error(path, f"{key}={text!r} is not an integer", "header") from None
        return int(value)


def _float(path: PathLike, header: dict[str, str], key: str) -> float:
    text = header[key]
    try:
        value = float(text)
    except ValueError:
        raise RPC3Error(path, f"{key}={text!r} is not a number", "header") from None
    if not math.isfinite(value):
        raise RPC3Error(path, f"{key}={text!r} is not finite", "header")
    return value


def _significant_digits(text: str) -> int:
    mantissa = text.strip().lstrip("+-").upper().split("E")[0].replace(".", "").lstrip("0")
    return max(1, len(mantissa))


def _fs_from_delta_t(text: str, dt: float) -> float:
    """``1/DELTA_T``, snapped to a whole number of Hz when the printed precision allows.

    ``DELTA_T`` is decimal text (nCode prints 7 significant digits), so e.g.
    3000 Hz comes back as 1/3.333333E-04 = 3000.0003 Hz.  If a whole number of
    Hz lies within the printed precision of ``DELTA_T`` (half a unit in its
    last digit, at least 4 float64 ulps) it is taken as the sample rate.
    """
    fs = 1.0 / dt
    rel = max(0.5 * 10.0 ** (1 - _significant_digits(text)), 4 * np.finfo(float).eps)
    whole = round(fs)
    if whole >= 1 and abs(whole - fs) <= rel * fs:
        return float(whole)
    # 1/(1/fs) may miss fs by an ulp: of the neighbours giving the same DELTA_T, take the
    # one with the shortest decimal form (e.g. 1234.5 rather than 1234.4999999999998)
    candidates = [fs]
    for direction in (np.inf, -np.inf):
        c = fs
        for _ in range(2):
            c = float(np.nextafter(c, direction))
            candidates.append(c)
    same = [c for c in candidates if 1.0 / c == dt]
    return min(same or [fs], key=lambda c: (len(repr(c)), abs(c - fs)))


def _fmt_float(x: float, min_digits: int = 7) -> str:
    """Shortest ``d.dddE±dd`` text (at least ``min_digits`` digits) that reads back as ``x``."""
    for digits in range(min_digits, 18):
        text = f"{x:.{digits - 1}E}"
        if float(text) == x:
            return text
    return f"{x:.16E}"


def read_rpc3_header(path: PathLike) -> dict[str, str]:
    """Read the header entries of an RPC III file, in file order.

    Only the header framing is checked here (first keys, block count,
    duplicate keys); :func:`read_rpc3` checks the content.

    Parameters
    ----------
    path : str or os.PathLike
        RPC III file.

    Returns
    -------
    dict of str to str
        Keyword to value text (stripped), as stored; defaults are not added.

    Raises
    ------
    RPC3Error
        Empty or short file, first key not ``FORMAT``, ``NUM_HEADER_BLOCKS``
        too small for ``NUM_PARAMS``, duplicate keys.
    """
    p = check_input_file(path, RPC3Error)
    size = p.stat().st_size
    if size == 0:
        raise RPC3Error(path, "empty file (0 bytes)")
    with open(p, "rb") as fh:
        first = fh.read(3 * ENTRY_BYTES)
    if len(first) < 3 * ENTRY_BYTES:
        raise RPC3Error(path, f"too short for an RPC III header ({size} bytes; the first "
                        f"three entries alone take {3 * ENTRY_BYTES})")
    expected = ("FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS")
    keys = []
    for i, want in enumerate(expected):
        key, value = _entry(first[i * ENTRY_BYTES:(i + 1) * ENTRY_BYTES])
        if key != want:
            shown = key[:32] if key.isprintable() else repr(first[i * ENTRY_BYTES:i * ENTRY_BYTES + 16])
            what = "not an RPC III file: " if i == 0 else ""
            raise RPC3Error(path, f"{what}header entry {i + 1} is {shown!r}, expected {want!r}")
        keys.append((key, value))
    head = dict(keys)
    n_blocks = _int(path, head, "NUM_HEADER_BLOCKS")
    n_params = _int(path, head, "NUM_PARAMS")
    if n_params < 3:
        raise RPC3Error(path, f"NUM_PARAMS={n_params} must be >= 3", "header")
    need_blocks = -(-n_params // ENTRIES_PER_BLOCK)
    if n_blocks < need_blocks:
        raise RPC3Error(path, f"NUM_HEADER_BLOCKS={n_blocks} is too small for NUM_PARAMS={n_params} "
                        f"({need_blocks} blocks of {ENTRIES_PER_BLOCK} entries needed)", "header")
    if size < n_blocks * BLOCK_BYTES:
        raise RPC3Error(path, f"truncated header: NUM_HEADER_BLOCKS={n_blocks} needs "
                        f"{n_blocks * BLOCK_BYTES} bytes, file has {size}")
    with open(p, "rb") as fh:
        raw = fh.read(n_params * ENTRY_BYTES)
    header: dict[str, str] = {}
    for i in range(n_params):
        key, value = _entry(raw[i * ENTRY_BYTES:(i + 1) * ENTRY_BYTES])
        if not key:
            continue  # unused entry inside NUM_PARAMS: tolerated, as other readers do
        if key in header:
            raise RPC3Error(path, f"duplicate header key {key!r} (entry {i + 1})", "header")
        header[key] = value
    return header


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------
def read_rpc3(path: PathLike, *, default_unit: str | None = None) -> TimeHistory:
    """Read an RPC III time-history file.

    Parameters
    ----------
    path : str or os.PathLike
        ``.rsp``, ``.drv``, ``.tim`` or any other extension.
    default_unit : str, optional, keyword-only
        Unit for channels whose ``UNITS.CHAN_n`` is missing or empty.  Without
        it such a file is refused: the toolkit requires a unit on every channel
        (see "Signal rules" in ``docs/file-formats.md``).  The channels given
        the default are listed in ``meta["rpc3_units_defaulted"]``.

    Returns
    -------
    TimeHistory
        ``data`` (n_channels, n_samples) in engineering units, float64;
        ``fs`` = 1/``DELTA_T`` Hz; names from ``DESC.CHAN_n`` (``CHAN_n`` when
        missing); units from ``UNITS.CHAN_n``; ``meta`` holds
        ``source_format="rpc3"``, ``rpc3_header`` (the raw header, str to
        str), ``rpc3_data_type`` and ``rpc3_byte_order``.

    Raises
    ------
    RPC3Error
        Empty, truncated or not an RPC III file; inconsistent header (missing
        ``CHANNELS``, ``NUM_HEADER_BLOCKS`` too small, groups not a whole
        number of frames, ...); unsupported ``FORMAT`` / ``DATA_TYPE`` /
        ``FILE_TYPE``.
    SignalDataError
        NaN/Inf samples (float32 files), missing units, duplicate names.
    """
    raw_header = read_rpc3_header(path)
    h = dict(HEADER_DEFAULTS)
    h.update(raw_header)

    fmt = h["FORMAT"].upper()
    if fmt not in _BYTE_ORDER:
        raise RPC3Error(path, f"FORMAT={h['FORMAT']!r} is not supported "
                        f"(expected one of {', '.join(_BYTE_ORDER)})", "header")
    if h["FILE_TYPE"].upper() != "TIME_HISTORY":
        raise RPC3Error(path, f"FILE_TYPE={h['FILE_TYPE']!r}: only TIME_HISTORY files are supported",
                        "header")
    for key in _REQUIRED:
        if key not in h or not h[key]:
            raise RPC3Error(path, f"missing required header key {key!r}", "header")
    data_type = h["DATA_TYPE"].upper()
    if data_type not in _DTYPES:
        raise RPC3Error(path, f"DATA_TYPE={h['DATA_TYPE']!r} is not supported "
                        f"(SHORT_INTEGER or FLOATING_POINT)", "header")

    n_blocks = _int(path, h, "NUM_HEADER_BLOCKS")
    n_ch = _int(path, h, "CHANNELS")
    ppf = _int(path, h, "PTS_PER_FRAME")
    ppg = _int(path, h, "PTS_PER_GROUP")
    frames = _int(path, h, "FRAMES")
    half = _int(path, h, "HALF_FRAMES")
    dt = _float(path, h, "DELTA_T")
    for key, value in (("CHANNELS", n_ch), ("PTS_PER_FRAME", ppf), ("PTS_PER_GROUP", ppg)):
        if value < 1:
            raise RPC3Error(path, f"{key}={value} must be >= 1", "header")
    if frames < 1:
        raise RPC3Error(path, f"FRAMES={frames}: the file holds no data (zero length)", "header")
    if dt <= 0:
        raise RPC3Error(path, f"DELTA_T={h['DELTA_T']!r} must be > 0 s", "header")
    if ppg % ppf:
        raise RPC3Error(path, f"PTS_PER_GROUP={ppg} is not a whole number of frames "
                        f"(PTS_PER_FRAME={ppf})", "header")
    if half not in (0, 1):
        raise RPC3Error(path, f"HALF_FRAMES={half} must be 0 or 1", "header")
    if half and ppf % 2:
        raise RPC3Error(path, f"HALF_FRAMES=1 needs an even PTS_PER_FRAME, got {ppf}", "header")
    if half and frames == 1 and ppf == 1:
        raise RPC3Error(path, "HALF_FRAMES=1 with one 1-point frame leaves no data", "header")

    # per-channel keys
    names, units, scales, defaulted_units, defaulted_names = [], [], [], [], []
    for c in range(1, n_ch + 1):
        name = h.get(f"DESC.CHAN_{c}", "")
        if not name:
            name = f"CHAN_{c}"
            defaulted_names.append(name)
        unit = h.get(f"UNITS.CHAN_{c}", "")
        if not unit.strip():
            if default_unit is None:
                raise RPC3Error(path, f"UNITS.CHAN_{c} of channel {name!r} is missing or empty; "
                                f"the toolkit requires units (pass default_unit= / --default-unit)",
                                "header")
            unit = default_unit
            defaulted_units.append(name)
        if data_type == "SHORT_INTEGER":
            if f"SCALE.CHAN_{c}" not in h:
                raise RPC3Error(path, f"missing SCALE.CHAN_{c} (required for SHORT_INTEGER data)",
                                "header")
            scale = _float(path, h, f"SCALE.CHAN_{c}")
            if scale == 0:
                raise RPC3Error(path, f"SCALE.CHAN_{c}=0 would zero channel {name!r}", "header")
        else:
            scale = 1.0  # float32 values are engineering values; SCALE is not applied
        names.append(name)
        units.append(unit)
        scales.append(scale)

    # data layout
    item = np.dtype(_DTYPES[data_type]).itemsize
    fpg = ppg // ppf
    n_groups = -(-frames // fpg)
    last_frames = frames - (n_groups - 1) * fpg
    padded = n_groups * ppg * n_ch * item
    compact = ((n_groups - 1) * ppg + last_frames * ppf) * n_ch * item
    offset = n_blocks * BLOCK_BYTES
    available = Path(path).stat().st_size - offset
    if available >= padded:
        layout = "padded"
    elif available >= compact:
        layout = "compact"  # last group holds only its frames (tolerated on read)
    else:
        hint = ""
        other = "FLOATING_POINT" if data_type == "SHORT_INTEGER" else "SHORT_INTEGER"
        if available == padded * np.dtype(_DTYPES[other]).itemsize // item:
            hint = f" (the size fits {other} data: is DATA_TYPE missing or wrong?)"
        raise RPC3Error(path, f"truncated data: {padded} bytes expected after the {offset}-byte "
                        f"header ({n_ch} channels x {n_groups} groups x {ppg} points x {item} "
                        f"bytes), {available} found{hint}")

    n_valid = _n_valid(frames, ppf, half)
    check_read_memory(path, n_ch * n_valid, f"{n_ch} channels x {n_valid} samples")   # before the data
    dtype = np.dtype(_BYTE_ORDER[fmt] + _DTYPES[data_type])
    count = (padded if layout == "padded" else compact) // item
    raw = np.fromfile(path, dtype=dtype, count=count, offset=offset)
    full = raw[:(n_groups - 1) * ppg * n_ch] if layout == "compact" else raw
    blocks = full.reshape(-1, n_ch, ppg).transpose(1, 0, 2).reshape(n_ch, -1)
    if layout == "compact":
        tail = raw[(n_groups - 1) * ppg * n_ch:].reshape(n_ch, last_frames * ppf)
        blocks = np.concatenate([blocks, tail], axis=1)
    n_samples = n_valid
    if "RPCTK_NUM_SAMPLES" in h:
        n_samples = _int(path, h, "RPCTK_NUM_SAMPLES")
        if not 1 <= n_samples <= n_valid:
            raise RPC3Error(path, f"RPCTK_NUM_SAMPLES={n_samples} is outside 1..{n_valid} "
                            f"(points in FRAMES/HALF_FRAMES)", "header")
    t0 = _float(path, h, "RPCTK_T0") if "RPCTK_T0" in h else 0.0
    data = blocks[:, :n_samples].astype(np.float64)
    if data_type == "SHORT_INTEGER":
        with np.errstate(over="ignore"):          # an overflow is refused below, by name
            data *= np.asarray(scales)[:, None]
        for c in range(n_ch):
            if not np.isfinite(data[c]).all():    # the counts are finite: the SCALE overflowed
                raise RPC3Error(path, f"SCALE.CHAN_{c + 1}={h[f'SCALE.CHAN_{c + 1}']} makes channel "
                                f"{names[c]!r} non-finite (counts x SCALE overflow float64)", "header")
    meta: dict[str, Any] = {
        "source_format": "rpc3",
        "rpc3_header": raw_header,
        "rpc3_data_type": data_type,
        "rpc3_byte_order": "little" if _BYTE_ORDER[fmt] == "<" else "big",
    }
    if defaulted_units:
        meta["rpc3_units_defaulted"] = defaulted_units
    if defaulted_names:
        meta["rpc3_names_defaulted"] = defaulted_names
    return make_timehistory(path, data, _fs_from_delta_t(h["DELTA_T"], dt), names, units, t0, meta)


def _n_valid(frames: int, ppf: int, half: int) -> int:
    """Points per channel that ``FRAMES`` (``HALF_FRAMES``) of ``PTS_PER_FRAME`` describe."""
    return frames * ppf - (ppf // 2 if half else 0)


def rpc3_extent(path: PathLike) -> tuple[int, int, float] | None:
    """(channels, samples, sample rate in Hz) of an RPC III file from its header alone, without
    reading its data: what :func:`read_rpc3` would return, or None when the header does not say
    (then :func:`read_rpc3` refuses the file in its own words)."""
    try:
        h = dict(HEADER_DEFAULTS)
        h.update(read_rpc3_header(path))
        n_ch, frames = _int(path, h, "CHANNELS"), _int(path, h, "FRAMES")
        ppf, half, dt = _int(path, h, "PTS_PER_FRAME"), _int(path, h, "HALF_FRAMES"), _float(path, h, "DELTA_T")
        n = _n_valid(frames, ppf, half)
        if "RPCTK_NUM_SAMPLES" in h:
            n = min(n, _int(path, h, "RPCTK_NUM_SAMPLES"))
    except (KeyError, ValueError, OSError):
        return None
    if n_ch < 1 or n < 1 or not dt > 0:
        return None
    return n_ch, n, _fs_from_delta_t(h["DELTA_T"], dt)


# ---------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------
def _encode_field(path: PathLike, text: str, size: int, what: str) -> bytes:
    try:
        raw = text.encode(_ENCODING)
    except UnicodeEncodeError:
        raise RPC3Error(path, f"{what} {text!r} cannot be written in the RPC III header "
                        f"({_ENCODING} text only)") from None
    if len(raw) > size:
        raise RPC3Error(path, f"{what} {text!r} is {len(raw)} bytes; the RPC III header allows {size}")
    return raw.ljust(size, b"\0")


def write_rpc3(path: PathLike, th: TimeHistory, *,
               data_type: Literal["int16", "float32"] = "int16",
               byte_order: Literal["little", "big"] = "little",
               pts_per_frame: int = 1024, pts_per_group: int | None = None,
               time_type: str | None = None, force: bool = False,
               extra_header: Mapping[str, str] | None = None) -> Path:
    """Write a time history as an RPC III file.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    th : TimeHistory
        Signal, data shape (n_channels, n_samples); names and units go to
        ``DESC.CHAN_n`` / ``UNITS.CHAN_n`` (at most 96 bytes each).
    data_type : {"int16", "float32"}, keyword-only
        ``"int16"`` (``SHORT_INTEGER``): per channel ``SCALE.CHAN_n =
        max|x| / 32752`` (see :data:`INT16_MAX_COUNTS`; 1.0 for an all-zero
        channel) and counts ``round(x / SCALE)``, so each sample is within
        half a count (SCALE/2) of its value.  ``"float32"``
        (``FLOATING_POINT``): values rounded to float32, ``SCALE`` = 1.
    byte_order : {"little", "big"}, keyword-only
        ``FORMAT=BINARY`` (little endian, what nCode and most tools write) or
        ``FORMAT=BINARY_IEEE_BIG_END``.
    pts_per_frame : int, keyword-only
        ``PTS_PER_FRAME``, even (half frames), default 1024.
    pts_per_group : int, optional, keyword-only
        ``PTS_PER_GROUP``, a multiple of ``pts_per_frame``; default two frames.
    time_type : str, optional, keyword-only
        ``TIME_TYPE``; default ``DRIVE`` for a ``.drv`` file, else ``RESPONSE``.
    force : bool, keyword-only
        Replace an existing file.
    extra_header : mapping, optional, keyword-only
        More header entries, keyword -> text (at most 32 / 96 bytes, cp1252), written after the
        toolkit's ``RPCTK_*`` keys; a keyword the writer sets itself is refused.  Other readers
        ignore unknown keys; :func:`read_rpc3` returns them in ``meta["rpc3_header"]``.  The
        external-rig workflow records the identification drive's design this way.

    Returns
    -------
    pathlib.Path

    Notes
    -----
    The record is padded to the next half or whole frame by holding each
    channel's last value (no step for a rig replaying the file); ``FRAMES``
    and ``HALF_FRAMES`` describe the padded length and ``RPCTK_NUM_SAMPLES``
    the true one, which :func:`read_rpc3` restores.  Unused frames of the last
    group are zero.  ``t0`` goes to ``RPCTK_T0``.  ``meta`` is not stored.
    """
    check_signal(th, path)
    if data_type not in ("int16", "float32"):
        raise ValueError(f"data_type={data_type!r} must be 'int16' or 'float32'")
    if byte_order not in ("little", "big"):
        raise ValueError(f"byte_order={byte_order!r} must be 'little' or 'big'")
    ppf = int(pts_per_frame)
    if ppf < 2 or ppf % 2:
        raise ValueError(f"pts_per_frame={pts_per_frame!r} must be an even integer >= 2")
    ppg = 2 * ppf if pts_per_group is None else int(pts_per_group)
    if ppg < ppf or ppg % ppf:
        raise ValueError(f"pts_per_group={pts_per_group!r} must be a positive multiple of "
                         f"pts_per_frame={ppf}")
    if time_type is None:
        time_type = "DRIVE" if Path(path).suffix.lower() == ".drv" else "RESPONSE"

    n_ch, n = th.data.shape
    frames = -(-n // ppf)
    rem = n - (frames - 1) * ppf
    half = 1 if rem <= ppf // 2 else 0
    fpg = ppg // ppf
    n_groups = -(-frames // fpg)
    buf = np.zeros((n_ch, n_groups * ppg))
    buf[:, :n] = th.data
    buf[:, n:frames * ppf] = th.data[:, -1:]

    if data_type == "int16":
        scale_text = []
        counts = np.empty(buf.shape, dtype=np.int16)
        for c in range(n_ch):
            maxabs = float(np.max(np.abs(th.data[c])))
            text = _fmt_float(maxabs / INT16_MAX_COUNTS if maxabs > 0 else 1.0)
            scale = float(text)
            q = np.rint(buf[c] / scale)
            if np.max(np.abs(q)) > 32767:  # cannot happen with the 15-count margin; belt and braces
                raise RPC3Error(path, f"channel {th.names[c]!r} overflows int16 with SCALE={text}")
            counts[c] = q.astype(np.int16)
            scale_text.append(text)
        stored = counts
        dtype = np.dtype(("<" if byte_order == "little" else ">") + "i2")
    else:
        with np.errstate(over="ignore"):
            stored = buf.astype(np.float32)
        if not np.all(np.isfinite(stored)):
            c = int(np.argwhere(~np.isfinite(stored))[0][0])
            raise RPC3Error(path, f"channel {th.names[c]!r} exceeds the float32 range (|x| > 3.4e38)")
        scale_text = ["1.0"] * n_ch
        dtype = np.dtype(("<" if byte_order == "little" else ">") + "f4")

    now = datetime.now(timezone.utc)
    entries: list[tuple[str, str]] = [
        ("FORMAT", "BINARY" if byte_order == "little" else "BINARY_IEEE_BIG_END"),
        ("NUM_HEADER_BLOCKS", ""),  # filled below
        ("NUM_PARAMS", ""),
        ("FILE_TYPE", "TIME_HISTORY"),
        ("TIME_TYPE", str(time_type)),
        ("DELTA_T", _fmt_float(1.0 / th.fs)),
        ("CHANNELS", str(n_ch)),
        ("DATE", now.strftime("%H:%M:%S %d-%b-%y").upper()),
        ("OPERATION", f"rpc-toolkit {__version__} write_rpc3"),
        ("PTS_PER_FRAME", str(ppf)),
        ("PTS_PER_GROUP", str(ppg)),
        ("FRAMES", str(frames)),
        ("HALF_FRAMES", str(half)),
        ("REPEATS", "1"),
        ("BYPASS_FILTER", "0"),
        ("DATA_TYPE", "SHORT_INTEGER" if data_type == "int16" else "FLOATING_POINT"),
        ("INT_FULL_SCALE", "32768"),
        ("PARTITIONS", "1"),
        ("PART.CHAN_1", "1"),
        ("PART.NCHAN_1", str(n_ch)),
        ("RPCTK_NUM_SAMPLES", str(n)),
        ("RPCTK_T0", _fmt_float(th.t0) if th.t0 else "0.0"),
    ]
    taken = {k for k, _ in entries}
    for key, value in (extra_header or {}).items():
        key = str(key).strip().upper()
        if not key or key in taken or key.split(".")[0] in ("DESC", "UNITS", "SCALE", "UPPER_LIMIT",
                                                            "LOWER_LIMIT", "MAP"):
            raise ValueError(f"extra_header key {key!r} is empty or set by the writer")
        entries.append((key, str(value)))
        taken.add(key)
    for c in range(n_ch):
        k = c + 1
        entries += [
            (f"DESC.CHAN_{k}", th.names[c]),
            (f"UNITS.CHAN_{k}", th.units[c]),
            (f"SCALE.CHAN_{k}", scale_text[c]),
            (f"UPPER_LIMIT.CHAN_{k}", "1.0"),
            (f"LOWER_LIMIT.CHAN_{k}", "-1.0"),
            (f"MAP.CHAN_{k}", str(k)),
        ]
    n_params = len(entries)
    n_blocks = -(-n_params // ENTRIES_PER_BLOCK)
    entries[1] = ("NUM_HEADER_BLOCKS", str(n_blocks))
    entries[2] = ("NUM_PARAMS", str(n_params))
    header = bytearray(n_blocks * BLOCK_BYTES)
    for i, (key, value) in enumerate(entries):
        start = i * ENTRY_BYTES
        header[start:start + KEY_BYTES] = _encode_field(path, key, KEY_BYTES, "header key")
        label = "channel name" if key.startswith("DESC.") else "unit" if key.startswith("UNITS.") else key
        header[start + KEY_BYTES:start + ENTRY_BYTES] = _encode_field(path, value, VALUE_BYTES, label)
    body = stored.astype(dtype).reshape(n_ch, n_groups, ppg).transpose(1, 0, 2)
    with atomic_output(path, force=force) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(bytes(header))
            fh.write(np.ascontiguousarray(body).tobytes())
    return Path(path)
