"""Read and write a time history in any supported format, chosen by file extension.

============================  ==========  =====================================
extension                     format      module
============================  ==========  =====================================
``.h5``, ``.hdf5``            HDF5 v1     :mod:`rpc.io.hdf5`
``.rsp .drv .tim .rpc``       RPC III     :mod:`rpc.io.rpc3`
``.csv``                      CSV         :mod:`rpc.io.csv`
============================  ==========  =====================================

Extensions are matched case-insensitively; anything else is refused with
:class:`UnsupportedFormatError`.  To read an RPC III file with another
extension call :func:`rpc.io.rpc3.read_rpc3` directly.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Literal

from plant.signals import TimeHistory
from .csv import csv_extent, read_csv, write_csv
from .errors import PathLike, UnsupportedFormatError
from .hdf5 import hdf5_extent, read_timehistory, write_signals
from .rpc3 import read_rpc3, rpc3_extent, write_rpc3

__all__ = ["FORMAT_BY_EXTENSION", "format_of", "read_timehistory_any", "write_timehistory_any",
           "record_extent"]

Format = Literal["hdf5", "rpc3", "csv"]

FORMAT_BY_EXTENSION: dict[str, Format] = {
    ".h5": "hdf5", ".hdf5": "hdf5",
    ".rsp": "rpc3", ".drv": "rpc3", ".tim": "rpc3", ".rpc": "rpc3",
    ".csv": "csv",
}
"""File extension (lower case) to format name."""


def format_of(path: PathLike) -> Format:
    """Format name (``"hdf5"``, ``"rpc3"``, ``"csv"``) for ``path``'s extension.

    Raises
    ------
    UnsupportedFormatError
        Unknown or missing extension.
    """
    suffix = Path(path).suffix.lower()
    try:
        return FORMAT_BY_EXTENSION[suffix]
    except KeyError:
        known = " ".join(sorted(FORMAT_BY_EXTENSION))
        raise UnsupportedFormatError(
            path, f"unknown file extension {suffix or '(none)'!r}; known: {known}") from None


def record_extent(path: PathLike, *, group: str | None = None) -> tuple[int, int, float] | None:
    """(channels, samples, sample rate in Hz) of the time history :func:`read_timehistory_any`
    would read, from the file's header alone (RPC III: ``CHANNELS``, ``FRAMES`` x
    ``PTS_PER_FRAME``, ``DELTA_T``; HDF5: the dataset's shape and ``fs``; CSV: the line count, an
    upper bound, and the first two time stamps), without reading its data: a command checks a
    record's length against its memory before loading it.  None when the file does not say (the
    reader then refuses it in its own words); an unknown extension raises as :func:`format_of`."""
    fmt = format_of(path)
    if fmt == "hdf5":
        return hdf5_extent(path, group)
    return rpc3_extent(path) if fmt == "rpc3" else csv_extent(path)


def read_timehistory_any(path: PathLike, *, group: str | None = None,
                         default_unit: str | None = None) -> TimeHistory:
    """Read a time history from an HDF5, RPC III or CSV file.

    Parameters
    ----------
    path : str or os.PathLike
        Input file; the extension selects the format.
    group : str, optional, keyword-only
        HDF5 only: signal group (default: the only one, else ``responses``).
    default_unit : str, optional, keyword-only
        RPC III and CSV only: unit for channels that have none (otherwise refused).

    Returns
    -------
    TimeHistory
        data (n_channels, n_samples), fs in Hz.
    """
    fmt = format_of(path)
    if fmt == "hdf5":
        if default_unit is not None:
            raise ValueError("default_unit applies to RPC III and CSV files only; "
                             "HDF5 files always carry units")
        return read_timehistory(path, group)
    if group is not None:
        raise ValueError(f"group= applies to HDF5 files only, not {os.fspath(path)!r}")
    if fmt == "rpc3":
        return read_rpc3(path, default_unit=default_unit)
    return read_csv(path, default_unit=default_unit)


def write_timehistory_any(path: PathLike, th: TimeHistory, *, force: bool = False,
                          group: str | None = None, **options: Any) -> Path:
    """Write a time history as HDF5, RPC III or CSV, chosen by extension.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; the extension selects the format.
    th : TimeHistory
        Signal, data (n_channels, n_samples).
    force : bool, keyword-only
        Replace an existing file.
    group : str, optional, keyword-only
        HDF5 only: name of the signal group (default ``"signals"``).
    **options
        RPC III only: ``data_type``, ``byte_order``, ``pts_per_frame``,
        ``pts_per_group``, ``time_type`` of :func:`rpc.io.rpc3.write_rpc3`.
        Options are refused for the other formats.

    Returns
    -------
    pathlib.Path
    """
    fmt = format_of(path)
    if group is not None and fmt != "hdf5":
        raise ValueError(f"group= applies to HDF5 files only, not {os.fspath(path)!r}")
    if fmt == "rpc3":
        return write_rpc3(path, th, force=force, **options)
    if options:
        raise TypeError(f"options {sorted(options)} apply to RPC III files only, not {fmt}")
    if fmt == "hdf5":
        return write_signals(path, {group or "signals": th}, force=force)
    return write_csv(path, th, force=force)
