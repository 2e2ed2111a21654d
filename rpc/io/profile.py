"""Reading and writing measured road profiles: column text and ERD (v2, text data).

Column text
    Lines of ``distance elevation`` (m, m) or ``distance left right``,
    separated by blanks, tabs or commas; lines starting with ``#`` and blank
    lines are skipped.  The shared file ``sorel_iri_profile_1.txt`` is this
    format.

ERD (UMTRI / RoadRuf / ProVAL "ERDFILEV2.00"), text data only
    line 1      ``ERDFILEV2.00``
    line 2      comma-separated numbers; field 1 = number of channels,
                field 2 = number of points per channel, field 6 = sample
                interval in XUNITS.  Fields 3, 4, 5, 7 (and any further) are
                kept in ``meta["erd_fields"]`` but not interpreted.
    keyword lines (8-character keyword, then values in 8-character columns)
                up to a line ``END``; used: ``TITLE``, ``SHORTNAM`` (channel
                names), ``UNITSNAM`` (per-channel units: m, mm, cm, in, ft),
                ``XUNITS`` (m, ft, mm), ``XSTART`` (this toolkit's extension: the
                distance of the first point; 0 if absent).  Others are kept in
                ``meta["erd_header"]``.
    data        after ``END``: NPTS rows of NCHAN numbers.  One channel is a
                single track, two are left then right; with more channels the
                caller names the track channels.  Binary ERD data (a separate
                ``.bin`` file) is refused.

Every refusal is a :class:`ProfileFormatError` (a
:class:`~rpc.io.errors.FileFormatError`, and a :class:`plant.road.RoadError`)
whose message is one line that names the file and the problem.  The writer goes
through the same atomic, no-clobber output as every other format
(:func:`rpc.io._atomic.atomic_output`): an existing file is replaced only with
``force=True`` (CLI: ``--force``), else :class:`~rpc.io.errors.OutputExistsError`.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Literal

import numpy as np

from plant.files import read_bounded
from plant.road import RoadError, RoadProfile

from ._atomic import atomic_output, refuse_existing
from .errors import FileFormatError

__all__ = ["read_profile", "write_profile", "MIN_PROFILE_SAMPLES", "ProfileFormatError"]

#: Bytes the reader holds per byte of a text profile (the text, its lines, the numbers; measured
#: 11 on a 22 MB three-column file): a file needing more than half the memory is refused unread.
PROFILE_READ_BYTES_PER_BYTE = 16
#: Fewest samples a profile file must hold.
MIN_PROFILE_SAMPLES: int = 3
#: Relative tolerance on the sample spacing of a file (|step - dx| <= tol * dx).
_SPACING_RTOL = 1e-3

_ERD_MAGIC = "ERDFILEV2.00"
_LEN_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254, "ft": 0.3048, "km": 1e3}


class ProfileFormatError(FileFormatError, RoadError):
    """A profile file cannot be read (malformed, non-uniform, too short, NaN, ...).

    A :class:`~rpc.io.errors.FileFormatError` like every other file-format refusal (so also a
    ``ValueError``), and a :class:`plant.road.RoadError`, so ``except RoadError`` around
    road code that reads a file keeps catching it.
    """


def _fail(path: Path, problem: str) -> ProfileFormatError:
    return ProfileFormatError(path, problem)


def _check_numbers(path: Path, data: np.ndarray, lines: list[int]) -> None:
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise _fail(path, f"line {lines[r]}: column {c + 1} is {float(data[r, c])!r} (NaN/Inf not allowed)")


def _uniform_dx(path: Path, x: np.ndarray, lines: list[int]) -> float:
    step = np.diff(x)
    if np.any(step <= 0):
        k = int(np.argmax(step <= 0))
        raise _fail(path, f"line {lines[k + 1]}: distance {x[k + 1]:g} m does not increase "
                          f"(previous {x[k]:g} m)")
    dx = float(np.median(step))
    dev = np.abs(step - dx)
    if np.max(dev) > _SPACING_RTOL * dx:
        k = int(np.argmax(dev))
        raise _fail(path, f"non-uniform spacing: step {step[k]:g} m at line {lines[k + 1]} "
                          f"vs median {dx:g} m (tolerance {_SPACING_RTOL:g} x dx); resample first")
    # the mean step is more precise than the median for rounded distances
    return float((x[-1] - x[0]) / (x.size - 1))


def _read_columns(path: Path, text: str) -> RoadProfile:
    rows: list[list[float]] = []
    lines: list[int] = []
    ncol = None
    for i, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        toks = re.split(r"[\s,;]+", s)
        try:
            vals = [float(t) for t in toks]
        except ValueError:
            bad = next(t for t in toks if not _is_float(t))
            raise _fail(path, f"line {i}: non-numeric value {bad!r}") from None
        if ncol is None:
            ncol = len(vals)
            if ncol not in (2, 3):
                raise _fail(path, f"line {i}: {ncol} columns; expected 2 (distance, elevation) "
                                  f"or 3 (distance, left, right)")
        elif len(vals) != ncol:
            raise _fail(path, f"line {i}: {len(vals)} columns, previous lines have {ncol}")
        rows.append(vals)
        lines.append(i)
    if len(rows) < MIN_PROFILE_SAMPLES:
        raise _fail(path, f"too short: {len(rows)} data lines, need at least {MIN_PROFILE_SAMPLES}")
    data = np.asarray(rows, dtype=float)
    _check_numbers(path, data, lines)
    x = data[:, 0]
    dx = _uniform_dx(path, x, lines)
    right = data[:, 2] if ncol == 3 else None
    meta = {"source": str(path), "format": "columns", "units": "m",
            "tracks": 2 if ncol == 3 else 1}
    return RoadProfile.from_arrays(data[:, 1], right, dx=dx, start_m=float(x[0]), meta=meta)


def _is_float(t: str) -> bool:
    try:
        float(t)
    except ValueError:
        return False
    return True


def _fields8(rest: str, n: int) -> list[str]:
    """Values of a keyword line: 8-character columns, else blank-separated."""
    cols = [rest[i:i + 8].strip() for i in range(0, len(rest), 8)]
    cols = [c for c in cols if c]
    if len(cols) == n:
        return cols
    return rest.split()


def _read_erd(path: Path, text: str, channels: tuple[int, ...] | int | None) -> RoadProfile:
    lines = text.splitlines()
    if len(lines) < 3:
        raise _fail(path, "ERD file too short: needs the ERDFILEV2.00 line, the format line and END")
    try:
        fields = [f.strip() for f in lines[1].split(",")]
        fields = [f for f in fields if f]
        nums = [float(f) for f in fields]
    except ValueError:
        raise _fail(path, f"ERD line 2 is not a comma-separated list of numbers: {lines[1].strip()!r}") from None
    if len(nums) < 6:
        raise _fail(path, f"ERD line 2 has {len(nums)} fields; need at least 6 "
                          f"(channels, points, ..., dx)")
    nchan, npts, dx_raw = int(nums[0]), int(nums[1]), nums[5]
    if nchan < 1 or nums[0] != nchan:
        raise _fail(path, f"ERD: number of channels (line 2, field 1) is {nums[0]:g}")
    if channels is None:
        if nchan > 2:
            raise _fail(path, f"ERD holds {nchan} channels; say which are the tracks "
                              f"(channels=(left, right), 0-based)")
        channels = tuple(range(nchan))
    channels = tuple(int(c) for c in np.atleast_1d(channels))
    if not 1 <= len(channels) <= 2 or any(c < 0 or c >= nchan for c in channels):
        raise _fail(path, f"channels={channels!r} must be 1 or 2 indices in 0..{nchan - 1}")
    if npts < MIN_PROFILE_SAMPLES:
        raise _fail(path, f"too short: ERD header declares {npts} points, need at least "
                          f"{MIN_PROFILE_SAMPLES}")
    if not np.isfinite(dx_raw) or dx_raw <= 0:
        raise _fail(path, f"ERD: sample interval (line 2, field 6) is {dx_raw!r}; must be positive")
    header: dict[str, str] = {}
    end = None
    for i in range(2, len(lines)):
        s = lines[i]
        if s.strip().upper() == "END":
            end = i
            break
        key, rest = s[:8].strip().upper(), s[8:]
        if key:
            header[key] = rest.rstrip()
    if end is None:
        raise _fail(path, "ERD header has no END line")
    names = _fields8(header.get("SHORTNAM", ""), nchan) if "SHORTNAM" in header else []
    units = _fields8(header.get("UNITSNAM", ""), nchan) if "UNITSNAM" in header else ["m"] * nchan
    if len(units) != nchan:
        raise _fail(path, f"ERD UNITSNAM lists {len(units)} units for {nchan} channels")
    yscale = []
    for u in units:
        if u.lower() not in _LEN_UNITS:
            raise _fail(path, f"ERD: unsupported elevation unit {u!r} (supported: "
                              f"{', '.join(_LEN_UNITS)})")
        yscale.append(_LEN_UNITS[u.lower()])
    xu = header.get("XUNITS", "m").strip() or "m"
    if xu.lower() not in _LEN_UNITS:
        raise _fail(path, f"ERD: unsupported XUNITS {xu!r} (supported: {', '.join(_LEN_UNITS)})")
    xs = _LEN_UNITS[xu.lower()]
    try:
        x0 = float(header.get("XSTART", "0").split()[0]) if header.get("XSTART", "").strip() else 0.0
    except ValueError:
        raise _fail(path, f"ERD: XSTART {header['XSTART'].strip()!r} is not a number") from None
    body = lines[end + 1:]
    toks: list[str] = []
    tok_line: list[int] = []
    for j, s in enumerate(body, start=end + 2):
        t = s.split()
        toks.extend(t)
        tok_line.extend([j] * len(t))
    if not toks:
        if path.with_suffix(".bin").exists() or Path(str(path) + ".bin").exists():
            raise _fail(path, "binary ERD data (.bin file) is not supported; export as text")
        raise _fail(path, "ERD file has no data after END")
    vals = np.empty(len(toks))
    for k, t in enumerate(toks):
        try:
            vals[k] = float(t)
        except ValueError:
            raise _fail(path, f"line {tok_line[k]}: non-numeric value {t!r}") from None
    if vals.size != nchan * npts:
        raise _fail(path, f"ERD data holds {vals.size} numbers; header declares {npts} points x "
                          f"{nchan} channels = {nchan * npts}")
    data = vals.reshape(npts, nchan)
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise _fail(path, f"ERD point {r + 1}, channel {c + 1} is {float(data[r, c])!r} (NaN/Inf not allowed)")
    data = (data * np.asarray(yscale))[:, list(channels)]
    meta = {"source": str(path), "format": "ERD", "tracks": len(channels),
            "erd_channels_used": channels,
            "erd_fields": nums, "erd_header": header, "erd_units": units, "erd_xunits": xu,
            "channel_names": names, "title": header.get("TITLE", "").strip()}
    right = data[:, 1] if len(channels) == 2 else None
    return RoadProfile.from_arrays(data[:, 0], right, dx=dx_raw * xs, start_m=x0 * xs, meta=meta)


def read_profile(path: str | os.PathLike[str], *,
                 format: Literal["auto", "txt", "erd"] = "auto",
                 channels: tuple[int, int] | int | None = None) -> RoadProfile:
    """Read a measured road profile (column text or ERD v2 text).

    Parameters
    ----------
    path : str or path-like
        The file.
    format : {"auto", "txt", "erd"}
        ``"auto"`` (default) reads ERD when the first line is ``ERDFILEV2.00``,
        column text otherwise.
    channels : int or (int, int), optional
        ERD only: 0-based channel(s) holding the left (and right) track.
        Default: channel 0 (and 1) for a 1- or 2-channel file; required for
        files with more channels.

    Returns
    -------
    RoadProfile
        Elevations in m as stored (absolute height and grade kept; call
        :meth:`RoadProfile.detrended` before driving a rig with it).  A
        single-track file gives the same array on both sides, ``meta["tracks"] == 1``.

    Raises
    ------
    ProfileFormatError
        One line naming the file and the problem: not a regular file (a device, a FIFO),
        unreadable, non-numeric,
        wrong column count, NaN/Inf, non-increasing or non-uniform distance,
        fewer than 3 samples, unsupported ERD variant.
    """
    p = Path(path)
    from ._checks import refuse_special_file
    from .._guard import check_memory

    refuse_special_file(p, ProfileFormatError)       # /dev/urandom has no end: never read
    try:
        size = p.stat().st_size
        check_memory(PROFILE_READ_BYTES_PER_BYTE * size, f"{p}: reading a {size / 1e6:.3g} MB profile",
                     "cut the profile into shorter files")
        raw = read_bounded(p, size)
    except OSError as exc:
        raise _fail(p, f"cannot read file ({exc.strerror or exc})") from None
    if raw is None:
        raise _fail(p, "the file grew while it was read")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    if "\x00" in text:
        raise _fail(p, "binary content; expected a text profile (columns or ERD)")
    first = text.lstrip("\ufeff").split("\n", 1)[0].strip()
    if format == "auto":
        format = "erd" if first.upper().startswith("ERDFILEV") else "txt"
    if format == "erd":
        if first.upper() != _ERD_MAGIC:
            raise _fail(p, f"not an ERD v2 file: first line is {first[:40]!r}, expected {_ERD_MAGIC!r}")
        return _read_erd(p, text.lstrip("\ufeff"), channels)
    if format == "txt":
        return _read_columns(p, text)
    raise ValueError(f"format={format!r} must be 'auto', 'txt' or 'erd'")


def _write_text(path: Path, text: str, force: bool) -> Path:
    with atomic_output(path, force=force) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
    return path


def write_profile(profile: RoadProfile, path: str | os.PathLike[str], *,
                  format: Literal["auto", "txt", "erd"] = "auto", force: bool = False,
                  title: str | None = None) -> Path:
    """Write a profile as column text or ERD v2 text, atomically.

    Parameters
    ----------
    profile : RoadProfile
    path : str or path-like
        Target file; ``.erd`` selects ERD when ``format="auto"``.
    format : {"auto", "txt", "erd"}
    force : bool
        Replace an existing file (default False: refuse with
        :class:`~rpc.io.errors.OutputExistsError`, the file left untouched).
    title : str, optional
        ERD ``TITLE`` line (default: the profile's ``meta["name"]`` or "road profile").

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is False (a ``FileExistsError``).

    Notes
    -----
    Text: ``distance elevation`` for a single-track profile, ``distance left
    right`` otherwise, in m with 9 significant digits.  ERD: line 2 is
    ``NCHAN, NPTS, -1, 1, 5, DX, -1,`` (fields 3, 4, 5, 7 copied from the layout
    of text ERD files distributed with the LTPP database; this reader ignores
    them), ``SHORTNAM``/``UNITSNAM`` in 8-character columns, ``XUNITS m``,
    ``XSTART`` (toolkit extension), ``END``, then one row per point.
    """
    p = Path(path)
    if format == "auto":
        format = "erd" if p.suffix.lower() == ".erd" else "txt"
    if format not in ("txt", "erd"):
        raise ValueError(f"format={format!r} must be 'auto', 'txt' or 'erd'")
    refuse_existing(p, force)      # before any work; atomic_output checks again at the end
    single = profile.n_tracks == 1
    cols = [profile.left] if single else [profile.left, profile.right]
    if format == "txt":
        head = ("# distance_m elevation_m\n" if single else
                "# distance_m left_m right_m\n")
        body = "\n".join(" ".join(f"{v:.9g}" for v in row)
                         for row in zip(profile.distance, *cols))
        return _write_text(p, head + body + "\n", force)
    # ERD
    nch = len(cols)
    ttl = title if title is not None else str(profile.meta.get("name", "road profile"))
    names = ["Left", "Right"][:nch] if not single else ["Profile"]
    lines = [
        _ERD_MAGIC,
        f"{nch:6d},{profile.n_samples:7d},     -1,      1,      5,{profile.dx:13.7g},     -1,",
        f"TITLE   {ttl}",
        "SHORTNAM" + "".join(f"{n:<8s}" for n in names),
        "UNITSNAM" + "".join(f"{'m':<8s}" for _ in names),
        "XUNITS  m",
        f"XSTART  {profile.start_m:.9g}",
        "END",
    ]
    body = "\n".join(" ".join(f"{v:.9g}" for v in row) for row in zip(*cols))
    return _write_text(p, "\n".join(lines) + "\n" + body + "\n", force)
