"""Files the toolkit reads: regular files only, and never more of one than a bound.

A path that is, once its links are resolved, a character or block device (``/dev/zero``,
``/dev/urandom``), a FIFO or a socket has no end, or no size to check: read whole it fills the
memory (a ``.csv`` link to ``/dev/zero`` took 8.5 GB in 15 s).  Every reader of the toolkit (CSV,
road profiles, HDF5, RPC III, the TOML of parameters, specimens, law settings and studies) asks
:func:`special_file_problem` before it opens a file and refuses such a path in one line naming
it; a text file is read with :func:`read_bounded`, at most its bound and one byte more, so a file
that grows while it is read cannot exceed the bound either.

:data:`MAX_TOML_BYTES` bounds every TOML file (the largest shipped is 6 kB; a study of the most
points allowed is well under 1 MB).
"""

from __future__ import annotations

import os
import stat

__all__ = ["MAX_TOML_BYTES", "special_file_problem", "read_bounded"]

#: The largest TOML file read (parameters, specimen, law settings, study specs), bytes.
MAX_TOML_BYTES = 4_000_000

_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"))


def special_file_problem(path: str | os.PathLike) -> str | None:
    """Why ``path`` (links resolved) cannot be read as a file: ``"is a character device, not a
    regular file"`` and the like; None for a regular file, and for a path that does not exist or
    is a folder (the reader reports those in its own words)."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return None
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    real = os.path.realpath(path)
    via = f" ({real})" if real != os.path.abspath(path) else ""
    return f"is {kind}{via}, not a regular file"


def read_bounded(path: str | os.PathLike, limit: int) -> bytes | None:
    """The bytes of ``path``, or None when it holds more than ``limit`` bytes (at most
    ``limit + 1`` bytes are read).  Raises OSError as ``open`` does."""
    with open(path, "rb") as fh:
        raw = fh.read(int(limit) + 1)
    return None if len(raw) > limit else raw
