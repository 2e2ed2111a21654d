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
import itertools
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from plant.signals import TimeHistory
from ._atomic import atomic_output
from ._checks import check_input_file, check_read_memory, check_signal, make_timehistory, refuse_special_file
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


def _written_here(p: Path) -> bool:
    """Whether the file's first line is the toolkit's (:data:`_MAGIC`): one this toolkit wrote."""
    with open(p, encoding="utf-8-sig", errors="replace", newline=None) as fh:
        return fh.readline(len(_MAGIC) + 2).strip() == _MAGIC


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


def _infer_fs(path: PathLike, t: np.ndarray, places: int, lines: Any) -> float:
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
    resolution = max(0.5 * 10.0 ** (-places), 4 * np.finfo(float).eps * float(np.max(np.abs(t))))
    for decimals in range(0, 10):
        candidate = round(fs_est, decimals)
        if candidate > 0 and _grid_deviation(t, candidate) <= resolution:
            return float(candidate)
    return float(fs_est)


_CHUNK_BYTES = 1 << 22          # the file is scanned, and its rows parsed, this much at a time
_BOM = b"\xef\xbb\xbf"


def _scan(path: PathLike, p: Path) -> tuple[int, bool]:
    """One bounded pass over the bytes: refuse what is not UTF-8 (the byte named, counted after a
    BOM, as a whole-file decode counts it) and count the lines as universal newlines see them
    (``\n``, ``\r\n``, a lone ``\r``).  Returns (lines, whether any text is not blank)."""
    import codecs

    dec = codecs.getincrementaldecoder("utf-8")()
    lines, text, offset, last = 0, False, 0, b""
    with open(p, "rb") as fh:
        chunk = fh.read(_CHUNK_BYTES)
        if chunk.startswith(_BOM):
            chunk = chunk[len(_BOM):]
        while chunk:
            base = offset - len(dec.getstate()[0])
            try:
                part = dec.decode(chunk)
            except UnicodeDecodeError as exc:
                raise CSVError(path, f"not UTF-8 text ({exc.reason} at byte {base + exc.start})") from None
            text = text or bool(part.strip())
            pair = last + chunk[:1]
            lines += chunk.count(b"\n") + chunk.count(b"\r") - chunk.count(b"\r\n") - (pair == b"\r\n")
            last, offset = chunk[-1:], offset + len(chunk)
            chunk = fh.read(_CHUNK_BYTES)
        try:
            dec.decode(b"", final=True)
        except UnicodeDecodeError as exc:
            base = offset - len(dec.getstate()[0])
            raise CSVError(path, f"not UTF-8 text ({exc.reason} at byte {base + exc.start})") from None
    if last and last not in (b"\n", b"\r"):
        lines += 1                      # a last line without its newline
    return lines, text


def _skipped(row: list[str]) -> bool:
    """A blank row, a row of empty cells or a comment row (first cell starting with ``#``)."""
    return not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#")


def _header(path: PathLike, records: Any, default_unit: str | None
            ) -> tuple[list[str], list[str], list[str], list[str], int, int]:
    """The column names and units from the first two rows that are not skipped: (names of the
    columns, channel names, channel units, channels given ``default_unit``, row number of the
    units, number of columns)."""
    head: list[tuple[int, list[str]]] = []
    for lineno, row in records:
        if _skipped(row):
            continue
        head.append((lineno, [c.strip() for c in row]))
        if len(head) == 2:
            break
    if len(head) < 2:
        raise CSVError(path, "expected a line of column names and a line of [units]")
    (_, names_row), (units_line, units_row) = head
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
    names = names_row[1:]
    ch_units = units[1:]
    defaulted = []
    for i, u in enumerate(ch_units):
        if not u:
            if default_unit is None:
                raise CSVError(path, f"channel {names[i]!r} has no unit ([]); the toolkit requires "
                               f"units (pass default_unit= / --default-unit)", f"line {units_line}")
            ch_units[i] = default_unit
            defaulted.append(names[i])
    return names_row, names, ch_units, defaulted, units_line, n_col


class _Body:
    """The data rows, parsed into preallocated arrays: ``t`` (n,), ``data`` (n_channels, n), the
    row number of each sample and the most decimal places a time was printed with.  Rows are
    parsed a chunk at a time: a chunk of plain rows (no quote, ``n_col - 1`` commas each, every
    cell a number) in one ``float`` map; any other chunk row by row, as :mod:`csv` reads it, which
    gives the same numbers (``float`` of the same cell text) and names the first bad cell."""

    def __init__(self, path: PathLike, names_row: list[str], capacity: int) -> None:
        self.path, self.names_row, self.n_col = path, names_row, len(names_row)
        self.n, self.places = 0, 0
        self.values, self.lines = np.empty((self.n_col, 0)), np.empty(0, dtype=np.int64)
        self._alloc(max(capacity, 1))

    def _alloc(self, capacity: int) -> None:
        values, lines = np.empty((self.n_col, capacity)), np.empty(capacity, dtype=np.int64)
        if self.n:
            values[:, :self.n], lines[:self.n] = self.values[:, :self.n], self.lines[:self.n]
        self.values, self.lines = values, lines

    def _room(self, m: int) -> None:
        if self.n + m > self.values.shape[1]:
            self._alloc(max(self.n + m, int(1.5 * self.values.shape[1])))

    def plain(self, first: int, batch: list[str]) -> bool:
        """Parse ``batch`` (lines, row numbers from ``first``) if it is plain; False if not."""
        k = self.n_col - 1
        if any(line.count(",") != k for line in batch):
            return False
        cells = ",".join(line.rstrip("\n") for line in batch).split(",")
        try:
            vals = np.fromiter(map(float, cells), dtype=float, count=len(cells))
        except ValueError:
            return False
        m = len(batch)
        self._room(m)
        self.values[:, self.n:self.n + m] = vals.reshape(m, self.n_col).T
        self.lines[self.n:self.n + m] = np.arange(first, first + m)
        self.places = max(self.places, max(map(_decimal_places, cells[::self.n_col])))
        self.n += m
        return True

    def row(self, lineno: int, row: list[str]) -> None:
        """Parse one row as the reader reads it (skipped rows skipped)."""
        if _skipped(row):
            return
        row = [c.strip() for c in row]
        if len(row) != self.n_col:
            raise CSVError(self.path, f"{len(row)} values, expected {self.n_col}", f"line {lineno}")
        self._room(1)
        for c, cell in enumerate(row):
            try:
                self.values[c, self.n] = float(cell)
            except ValueError:
                what = "empty value" if not cell else f"{cell!r} is not a number"
                raise CSVError(self.path, f"column {self.names_row[c]!r}: {what}", f"line {lineno}") from None
        self.lines[self.n] = lineno
        self.places = max(self.places, _decimal_places(row[0]))
        self.n += 1


def _rows(path: PathLike, lines: Any, first: int) -> Any:
    """(row number, cells) of :mod:`csv` over ``lines``, numbered from ``first``; a line csv
    cannot read (a NUL byte) is refused naming it."""
    reader = _csv.reader(lines)
    lineno = first - 1
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except _csv.Error as exc:
            raise CSVError(path, f"unreadable row ({exc})", f"line {lineno + 1}") from None
        lineno += 1
        yield lineno, row


def _layout(path: PathLike, p: Path, fh: Any, default_unit: str | None) -> tuple[Any, ...]:
    """The header and what follows it: (header of :func:`_header`, the row iterator after the units
    line, the upper bound of the data rows)."""
    n_lines, text = _scan(path, p)
    if not text:
        raise CSVError(path, "empty file")
    head_lines: list[str] = []

    def tracked() -> Any:
        for line in fh:
            head_lines.append(line)
            yield line
    records = _rows(path, tracked(), 1)
    header = _header(path, records, default_unit)
    return header, max(n_lines - len(head_lines), 0)


def csv_extent(path: PathLike) -> tuple[int, int, float] | None:
    """(channels, samples at most, sample rate in Hz) of a CSV time history from its header, its
    first two data rows and its line count, without parsing the data: None when they do not say
    (then :func:`read_csv` refuses the file in its own words)."""
    p = Path(path)
    try:
        refuse_special_file(path, CSVError)
        with open(p, encoding="utf-8-sig", newline=None) as fh:
            (names_row, names, *_), n_rows = _layout(path, p, fh, "1")
            times = []
            for _, row in _rows(path, fh, 1):
                if not _skipped(row):
                    times.append(float(row[0]))
                    if len(times) == 2:
                        break
    except (ValueError, OSError, IndexError):
        return None
    if len(times) < 2 or not times[1] > times[0]:
        return None
    return len(names), n_rows, 1.0 / (times[1] - times[0])


def read_csv(path: PathLike, *, default_unit: str | None = None) -> TimeHistory:
    """Read a CSV time history (format in the module docstring).

    The file is read in a bounded way: one pass checks that it is UTF-8 text and counts its
    lines, which bounds the samples; a record too large for the memory is refused then, before
    its data is parsed (:func:`rpc.io._checks.check_read_memory`); the rows are parsed a chunk at
    a time into arrays of that size (about the file's size in memory, not a list per cell).  A
    device, a FIFO or a socket (a link to ``/dev/zero``) is refused before it is read.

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
        empty cells, non-uniform or non-increasing time; not a regular file.
    SignalDataError
        Zero length, NaN/Inf values, duplicate names.
    plant.errors.InputError
        A record too large for the memory (from the line count, before the data is parsed).
    """
    p = check_input_file(path, CSVError)
    with open(p, encoding="utf-8-sig", newline=None) as fh:
        (names_row, names, ch_units, defaulted, units_line, n_col), n_rows = _layout(path, p, fh,
                                                                                    default_unit)
        if _written_here(p):            # its names are escaped (module doc)
            names = [_unescape_name(n) for n in names]
            defaulted = [_unescape_name(n) for n in defaulted]
        check_read_memory(path, n_rows * n_col, f"{n_col - 1} channels x up to {n_rows} samples")
        body = _Body(path, names_row, n_rows)
        first = units_line + 1
        while True:
            batch = fh.readlines(_CHUNK_BYTES)
            if not batch:
                break
            if '"' in "".join(batch):     # quoted cells (rows may span lines): csv from here on
                for lineno, row in _rows(path, itertools.chain(batch, fh), first):
                    body.row(lineno, row)
                break
            if not body.plain(first, batch):
                for lineno, row in _rows(path, batch, first):
                    body.row(lineno, row)
            first += len(batch)
    if not body.n:
        raise CSVError(path, "no data rows (zero-length signal)")
    n = body.n
    values = body.values if n == body.values.shape[1] else body.values[:, :n]
    t = values[0]
    lines = body.lines[:n]
    if not np.all(np.isfinite(t)):
        k = int(np.argmax(~np.isfinite(t)))
        raise CSVError(path, f"time {float(t[k])!r} is not finite", f"line {lines[k]}")
    fs = _infer_fs(path, t, body.places, lines)
    meta: dict[str, Any] = {"source_format": "csv"}
    if defaulted:
        meta["csv_units_defaulted"] = defaulted
    return make_timehistory(path, np.ascontiguousarray(values[1:]), fs, names, ch_units, float(t[0]), meta)


def write_csv(path: PathLike, th: TimeHistory, *, force: bool = False,
              comments: Sequence[str] = ()) -> Path:
    """Write a time history as CSV (format in the module docstring).

    Values and times are written with Python's shortest round-trip
    representation, so :func:`read_csv` gives back the same float64 samples,
    ``fs`` and ``t0``.  ``meta`` is not stored.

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
