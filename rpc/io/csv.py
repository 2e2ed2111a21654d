"""CSV time histories: a small, documented text format.

Layout (see ``docs/file-formats.md``, "CSV")::

    # rpc-toolkit csv v1                 <- optional comment lines, start with '#'
    time,spindle_FL_acc,spindle_FR_acc   <- line 1: column names; first column is time
    [s],[m/s^2],[m/s^2]                  <- line 2: units, each in square brackets
    0.0,0.12,-0.03
    0.001,0.15,-0.01
    ...

* Comma separated, UTF-8; names containing commas or quotes are quoted
  (RFC 4180, Python's :mod:`csv`).
* The first column is time in seconds (any name, unit ``[s]``).  It must be
  uniformly sampled: ``fs`` is inferred from it and the file is refused when a
  time stamp deviates from the uniform grid by more than 1 % of a sample
  interval (:data:`TIME_TOLERANCE`), or one step differs from the median step
  by more than 2 % (two stamps, each within 1 %).  That catches missing,
  repeated or shifted samples but accepts times printed with a few decimals.
  ``t0`` is the first time.  ``fs`` is the rate with the fewest decimals (in
  Hz) whose grid reproduces the times to their printed precision, else
  ``(n - 1) / (t_last - t_first)``.
* Every channel needs a unit (``[]`` is refused unless ``default_unit`` is given).
* Values are decimal numbers; empty cells, NaN and Inf are refused.
* Spreadsheet formula injection: a channel name that starts with ``=``, ``+``, ``-``, ``@``, a tab
  or a carriage return (:data:`FORMULA_START`) would run as a formula when the file is opened in
  a spreadsheet, so the writer prefixes it with a single quote (OWASP's convention: the
  spreadsheet shows the name as text), and a name that starts with a single quote gets one more.
  The reader removes that one leading quote from the names of a file whose first line is
  ``# rpc-toolkit csv v1`` (one this toolkit wrote), so write -> read gives back the names
  exactly; a file without that line keeps its names as they are (``'=x`` stays ``'=x``).
"""

from __future__ import annotations

import csv as _csv
import io
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from plant.signals import TimeHistory
from ._atomic import atomic_output
from ._checks import check_signal, make_timehistory
from .errors import CSVError, PathLike

__all__ = ["TIME_TOLERANCE", "FORMULA_START", "read_csv", "write_csv"]

TIME_TOLERANCE = 0.01
"""Largest deviation of a time stamp from the uniform grid, as a fraction of 1/fs."""

_MAGIC = "# rpc-toolkit csv v1"

FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
"""First characters that make a spreadsheet read a cell as a formula (OWASP, CSV injection)."""
_QUOTE = "'"


def _escape_name(name: str) -> str:
    """A channel name as written to CSV: a single quote before one that a spreadsheet would run as
    a formula (:data:`FORMULA_START`) or that starts with a quote itself (so the reader's
    :func:`_unescape_name` is exact)."""
    return _QUOTE + name if name.startswith(FORMULA_START + (_QUOTE,)) else name


def _unescape_name(name: str) -> str:
    """The inverse of :func:`_escape_name` (files with the toolkit's first line only)."""
    return name[1:] if name.startswith(_QUOTE) else name


def _decimal_places(text: str) -> int:
    """Decimal places a number was printed with (``"1.25e-3"`` -> 5, ``"12"`` -> 0)."""
    t = text.strip().lower().lstrip("+-")
    mantissa, _, exponent = t.partition("e")
    frac = mantissa.partition(".")[2]
    try:
        exp = int(exponent) if exponent else 0
    except ValueError:
        exp = 0
    return max(0, len(frac) - exp)


def _grid_deviation(t: np.ndarray, fs: float) -> float:
    return float(np.max(np.abs(t - (t[0] + np.arange(t.size) / fs))))


def _infer_fs(path: PathLike, t: np.ndarray, time_text: list[str], lines: list[int]) -> float:
    """Sample rate in Hz from a uniformly sampled time column (see module docstring)."""
    n = t.size
    if n < 2:
        raise CSVError(path, "one sample only: the sample rate cannot be inferred from the time column")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise CSVError(path, f"time column is not increasing ({float(t[k - 1])!r} then "
                       f"{float(t[k])!r})", f"line {lines[k]}")
    typical = float(np.median(steps))
    off = np.abs(steps - typical) > 2 * TIME_TOLERANCE * typical
    if off.any():
        k = int(np.argmax(off)) + 1
        raise CSVError(path, f"time column is not uniformly sampled: step {float(steps[k - 1]):.6g} s "
                       f"to t={float(t[k])!r} s is {steps[k - 1] / typical:.3g} x the typical step "
                       f"{typical:.6g} s (missing or repeated samples?)", f"line {lines[k]}")
    dt = (t[-1] - t[0]) / (n - 1)
    residual = np.abs(t - (t[0] + np.arange(n) * dt))
    k = int(np.argmax(residual))
    if residual[k] > TIME_TOLERANCE * dt:
        raise CSVError(path, f"time column is not uniformly sampled: t={float(t[k])!r} s deviates "
                       f"{residual[k] / dt:.3g} sample intervals from the grid t0 + k*{dt:.6g} s "
                       f"(tolerance {TIME_TOLERANCE})", f"line {lines[k]}")
    # Take the simplest rate (fewest decimals in Hz) whose grid reproduces the times as
    # printed: within half a unit of their last printed decimal, or 4 ulps.
    fs_est = 1.0 / dt
    places = max(_decimal_places(s) for s in time_text)
    resolution = max(0.5 * 10.0 ** (-places), 4 * np.finfo(float).eps * float(np.max(np.abs(t))))
    for decimals in range(0, 10):
        candidate = round(fs_est, decimals)
        if candidate > 0 and _grid_deviation(t, candidate) <= resolution:
            return float(candidate)
    return float(fs_est)


def read_csv(path: PathLike, *, default_unit: str | None = None) -> TimeHistory:
    """Read a CSV time history (format in the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        Input file.
    default_unit : str, optional, keyword-only
        Unit for channels whose unit cell is ``[]``; without it they are refused.

    Returns
    -------
    TimeHistory
        ``data`` (n_channels, n_samples) float64, ``fs`` in Hz inferred from
        the time column, ``t0`` its first value in s; ``meta["source_format"]="csv"``.

    Raises
    ------
    CSVError
        Missing header lines, bad unit cells, ragged rows, non-numeric or
        empty cells, non-uniform or non-increasing time.
    SignalDataError
        Zero length, NaN/Inf values, duplicate names.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{os.fspath(path)}: no such file")
    if p.is_dir():
        raise IsADirectoryError(f"{os.fspath(path)}: is a directory, not a file")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CSVError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    if not text.strip():
        raise CSVError(path, "empty file")
    rows: list[tuple[int, list[str]]] = []
    ours = False                  # written by this toolkit: its names are escaped (module doc)
    for lineno, row in enumerate(_csv.reader(io.StringIO(text)), start=1):
        if lineno == 1 and row and row[0].strip() == _MAGIC:
            ours = True
        if not row or all(not c.strip() for c in row):
            continue
        if row[0].lstrip().startswith("#"):
            continue
        rows.append((lineno, [c.strip() for c in row]))
    if len(rows) < 2:
        raise CSVError(path, "expected a line of column names and a line of [units]")
    (_, names_row), (units_line, units_row) = rows[0], rows[1]
    n_col = len(names_row)
    if n_col < 2:
        raise CSVError(path, f"{n_col} column: need a time column and at least one channel", "line 1")
    if len(units_row) != n_col:
        raise CSVError(path, f"{len(units_row)} units for {n_col} columns", f"line {units_line}")
    units = []
    for name, cell in zip(names_row, units_row):
        if not (cell.startswith("[") and cell.endswith("]")):
            raise CSVError(path, f"unit of column {name!r} must be in square brackets, got {cell!r}",
                           f"line {units_line}")
        units.append(cell[1:-1].strip())
    if units[0] != "s":
        raise CSVError(path, f"first column {names_row[0]!r} must be time in [s], got [{units[0]}]",
                       f"line {units_line}")
    names = [_unescape_name(n) for n in names_row[1:]] if ours else names_row[1:]
    ch_units = units[1:]
    defaulted = []
    for i, u in enumerate(ch_units):
        if not u:
            if default_unit is None:
                raise CSVError(path, f"channel {names[i]!r} has no unit ([]); the toolkit requires "
                               f"units (pass default_unit= / --default-unit)", f"line {units_line}")
            ch_units[i] = default_unit
            defaulted.append(names[i])
    body = rows[2:]
    if not body:
        raise CSVError(path, "no data rows (zero-length signal)")
    values = np.empty((len(body), n_col))
    lines = []
    for r, (lineno, row) in enumerate(body):
        if len(row) != n_col:
            raise CSVError(path, f"{len(row)} values, expected {n_col}", f"line {lineno}")
        for c, cell in enumerate(row):
            try:
                values[r, c] = float(cell)
            except ValueError:
                what = "empty value" if not cell else f"{cell!r} is not a number"
                raise CSVError(path, f"column {names_row[c]!r}: {what}", f"line {lineno}") from None
        lines.append(lineno)
    t = values[:, 0]
    if not np.all(np.isfinite(t)):
        k = int(np.argmax(~np.isfinite(t)))
        raise CSVError(path, f"time {float(t[k])!r} is not finite", f"line {lines[k]}")
    fs = _infer_fs(path, t, [row[0] for _, row in body], lines)
    meta: dict[str, Any] = {"source_format": "csv"}
    if defaulted:
        meta["csv_units_defaulted"] = defaulted
    return make_timehistory(path, values[:, 1:].T.copy(), fs, names, ch_units, float(t[0]), meta)


def write_csv(path: PathLike, th: TimeHistory, *, force: bool = False,
              comments: Sequence[str] = ()) -> Path:
    """Write a time history as CSV (format in the module docstring).

    Values and times are written with Python's shortest round-trip
    representation, so :func:`read_csv` gives back the same float64 samples,
    ``fs`` and ``t0``.  ``meta`` is not stored.  A channel name a spreadsheet would run as a
    formula (``=HYPERLINK(...)``, ``+``, ``-``, ``@``, tab) is written with a single quote before
    it, which :func:`read_csv` removes again (module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    th : TimeHistory
        Signal, data shape (n_channels, n_samples); a channel must not be
        called like the time column header ``time``.
    force : bool, keyword-only
        Replace an existing file.
    comments : sequence of str, keyword-only
        Lines written as ``# line`` after the first comment line (one line each, no newline);
        :func:`read_csv` skips them, :func:`read_csv_comments` returns them.

    Returns
    -------
    pathlib.Path
    """
    check_signal(th, path)
    for c in comments:
        if "\n" in c or "\r" in c:
            raise CSVError(path, "a comment line cannot hold a newline")
    if "time" in th.names:
        raise CSVError(path, "a channel is called 'time', the name of the time column")
    for label, items in (("channel name", th.names), ("unit", th.units)):
        for s in items:
            if "\n" in s or "\r" in s or (label == "unit" and ("[" in s or "]" in s)):
                raise CSVError(path, f"{label} {s!r} cannot be written to CSV")
    out = io.StringIO()
    w = _csv.writer(out, lineterminator="\n")
    out.write(_MAGIC + "\n")
    out.write("".join(f"# {c}\n" for c in comments))
    w.writerow(["time", *map(_escape_name, th.names)])      # no formula for a spreadsheet
    w.writerow(["[s]", *(f"[{u}]" for u in th.units)])
    t = th.time.tolist()
    cols = th.data.T.tolist()
    out.write("".join(",".join(map(repr, [ti, *row])) + "\n" for ti, row in zip(t, cols)))
    with atomic_output(path, force=force) as tmp:
        tmp.write_text(out.getvalue(), encoding="utf-8")
    return Path(path)


def read_csv_comments(path: PathLike) -> list[str]:
    """The comment lines before the column names, without their ``#`` and one space (the
    first, ``rpc-toolkit csv v1``, included)."""
    out = []
    with open(path, encoding="utf-8-sig") as fh:
        for line in fh:
            if not line.lstrip().startswith("#"):
                break
            text = line.lstrip()[1:].rstrip("\r\n")
            out.append(text[1:] if text.startswith(" ") else text)
    return out
