"""Exceptions raised by the file-format layer.

Every message is ONE line that starts with the file it is about, then (when
known) the object inside the file, then what is wrong::

    road.h5: /responses: fs=-1.0 must be > 0 Hz
    drive.drv: truncated data: 20480 bytes expected after the header, 1000 found

The hierarchy subclasses built-ins so callers that do not know this module can
still catch ``ValueError`` (bad content) or ``FileExistsError`` (refused
overwrite)::

    ValueError
    └── FileFormatError              bad or unsupported file content
        ├── UnsupportedFormatError   extension not recognised
        ├── SchemaError              HDF5 file breaks schema v1
        ├── RPC3Error                RPC III file malformed
        ├── CSVError                 CSV file malformed
        ├── ProfileFormatError       road profile file malformed (rpc.io.profile;
        │                            also a plant.road.RoadError)
        └── SignalDataError          signal values unusable (empty, NaN/Inf, ...)
    FileExistsError
    └── OutputExistsError            writer refused to overwrite (force=False)
"""

from __future__ import annotations

import os
from typing import Union
from plant.errors import ToolkitError, one_line

__all__ = [
    "FileFormatError",
    "UnsupportedFormatError",
    "SchemaError",
    "RPC3Error",
    "CSVError",
    "SignalDataError",
    "OutputExistsError",
]

PathLike = Union[str, "os.PathLike[str]"]


_one_line = one_line     # every whitespace run, newlines included, becomes one space


class FileFormatError(ToolkitError, ValueError):
    """A file's content is malformed, inconsistent or unsupported.

    Parameters
    ----------
    path : str or os.PathLike
        The file concerned.
    problem : str
        What is wrong, e.g. ``"fs=-1.0 must be > 0 Hz"``.
    obj : str, optional
        The object inside the file (HDF5 path, header key, CSV line), if any.

    Attributes
    ----------
    path : str
        The file, as given.
    problem : str
        The problem without the file prefix (one line).
    obj : str or None
        The object inside the file.
    """

    def __init__(self, path: PathLike, problem: str, obj: str | None = None) -> None:
        self.path = os.fspath(path)
        self.problem = _one_line(problem)
        self.obj = None if obj is None else _one_line(obj)
        where = f"{self.obj}: " if self.obj else ""
        super().__init__(f"{self.path}: {where}{self.problem}")


class UnsupportedFormatError(FileFormatError):
    """The file extension does not map to a known format."""


class SchemaError(FileFormatError):
    """An HDF5 file does not follow the rpc-toolkit schema (see docs/file-formats.md)."""


class RPC3Error(FileFormatError):
    """An MTS RPC III file is malformed or uses a feature this reader does not support."""


class CSVError(FileFormatError):
    """A CSV time-history file is malformed."""


class SignalDataError(FileFormatError):
    """Signal values cannot be read or written: zero length, NaN/Inf, unequal lengths,
    missing units, duplicate names."""


class OutputExistsError(ToolkitError, FileExistsError):
    """A writer refused to replace an existing file because ``force`` was False."""

    def __init__(self, path: PathLike) -> None:
        self.path = os.fspath(path)
        super().__init__(f"{self.path}: file exists; refusing to overwrite (use force=True / --force)")

    def __str__(self) -> str:  # FileExistsError's default str() shows errno fields
        return self.args[0]
