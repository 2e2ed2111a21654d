"""Checks on signal content shared by every reader and writer.

The rules (documented in ``docs/file-formats.md``, "Signal rules"):

* at least one channel and at least one sample (zero length is refused);
* every sample finite (NaN and Inf are refused, the message names the channel,
  the sample index and its time);
* all channels of one record have the same length;
* every channel has a non-empty name (unique) and a non-empty unit.  Units are
  free text and not checked against a vocabulary; a dimensionless channel says
  so explicitly (``"1"`` or ``"-"``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from plant.signals import SignalError, TimeHistory
from .errors import PathLike, SignalDataError

__all__ = ["check_signal", "stack_channels", "make_timehistory", "refuse_special_file", "check_input_file",
           "check_read_memory", "READ_BYTES_PER_VALUE"]

#: Bytes a reader holds per value of a record while it reads it: the float64 record, the file's
#: own values (int16 or float32 for RPC III, the parsed numbers for CSV) and the checks'
#: temporaries (finite masks, the time column's grid), with margin.
READ_BYTES_PER_VALUE = 32


def refuse_special_file(path: PathLike, error: Any) -> None:
    """Raise ``error(path, problem)`` when ``path`` (links resolved) is a device, a FIFO or a
    socket (:func:`plant.files.special_file_problem`): read whole, those never end."""
    from plant.files import special_file_problem

    problem = special_file_problem(path)
    if problem:
        raise error(path, problem)


def check_input_file(path: PathLike, error: Any) -> Path:
    """The one check every reader makes first: ``path`` exists (else :class:`FileNotFoundError`),
    is not a folder (:class:`IsADirectoryError`) nor a device, FIFO or socket
    (:func:`refuse_special_file`, with ``error``).  Returns it as a :class:`~pathlib.Path`."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{os.fspath(path)}: no such file")
    if p.is_dir():
        raise IsADirectoryError(f"{os.fspath(path)}: is a directory, not a file")
    refuse_special_file(path, error)
    return p


def check_read_memory(path: PathLike, n_values: float, description: str) -> None:
    """Refuse, before its data is read, a file whose ``n_values`` values (``description``, e.g.
    ``"4 channels x 36864000 samples"``) would not fit in memory: :data:`READ_BYTES_PER_VALUE`
    per value against :func:`rpc._guard.check_memory`, one line naming the file and its size."""
    from .._guard import check_memory

    check_memory(READ_BYTES_PER_VALUE * float(n_values), f"{os.fspath(path)}: reading {description}",
                 "cut the record into shorter files")


def signal_problems(data: np.ndarray, names: Sequence[str], units: Sequence[str],
                    fs: float | None = None, t0: float = 0.0) -> list[str]:
    """Problems of one signal record as one-line strings (empty list when fine).

    Parameters
    ----------
    data : ndarray, shape (n_channels, n_samples)
        Samples.
    names, units : sequence of str, length n_channels
        Channel names and units.
    fs : float, optional
        Sample rate in Hz, used only to give the time of a bad sample.
    t0 : float
        Time of the first sample in s.
    """
    problems: list[str] = []
    data = np.asarray(data)
    if data.ndim != 2:
        return [f"data must be 2-D (n_channels, n_samples), got shape {data.shape}"]
    n_ch, n_s = data.shape
    if n_ch == 0:
        problems.append("no channels")
    if n_s == 0:
        problems.append("zero-length signal (0 samples)")
    if len(names) != n_ch:
        problems.append(f"{len(names)} channel names for {n_ch} channels")
    if len(units) != n_ch:
        problems.append(f"{len(units)} channel units for {n_ch} channels")
    for i, name in enumerate(names):
        if not str(name).strip():
            problems.append(f"channel {i + 1} has an empty name")
    seen: set[str] = set()
    for name in names:
        if name in seen:
            problems.append(f"duplicate channel name {name!r}")
        seen.add(name)
    for i, unit in enumerate(units):
        if not str(unit).strip():
            label = names[i] if i < len(names) else f"channel {i + 1}"
            problems.append(f"channel {label!r} has no unit (units are required; "
                            f"use '1' for dimensionless)")
    if n_s and n_ch and np.issubdtype(data.dtype, np.number):
        bad = ~np.isfinite(data)
        if bad.any():
            ch, k = (int(v) for v in np.argwhere(bad)[0])
            label = names[ch] if ch < len(names) else f"channel {ch + 1}"
            when = f" (t = {t0 + k / fs:.6g} s)" if fs else ""
            problems.append(f"channel {label!r} has a non-finite value ({float(data[ch, k])!r}) "
                            f"at sample {k}{when}; {int(bad.sum())} non-finite samples in all")
    return problems


def check_signal(th: TimeHistory, path: PathLike, what: str | None = None) -> None:
    """Raise :class:`SignalDataError` if ``th`` breaks the signal rules.

    Parameters
    ----------
    th : TimeHistory
        Signal to check, data shape (n_channels, n_samples).
    path : str or os.PathLike
        File being read or written (named in the message).
    what : str, optional
        Object inside the file (e.g. ``"/responses"``), named in the message.
    """
    problems = signal_problems(th.data, th.names, th.units, th.fs, th.t0)
    if problems:
        raise SignalDataError(path, problems[0], what)


def stack_channels(path: PathLike, channels: Sequence[np.ndarray], names: Sequence[str],
                   what: str | None = None) -> np.ndarray:
    """Stack per-channel 1-D arrays into ``(n_channels, n_samples)``, refusing unequal lengths.

    Parameters
    ----------
    path : str or os.PathLike
        File the channels come from (named in the message).
    channels : sequence of ndarray, each shape (n_samples_i,)
        One array per channel.
    names : sequence of str
        Channel names, for the message.
    what : str, optional
        Object inside the file.

    Returns
    -------
    ndarray, shape (n_channels, n_samples), float64
    """
    lengths = [np.asarray(c).shape[-1] if np.ndim(c) else 1 for c in channels]
    if len(set(lengths)) > 1:
        detail = ", ".join(f"{n!r}: {k}" for n, k in zip(names, lengths))
        raise SignalDataError(path, f"channels have unequal lengths ({detail})", what)
    if not channels:
        raise SignalDataError(path, "no channels", what)
    return np.vstack([np.asarray(c, dtype=float).reshape(1, -1) for c in channels])


def make_timehistory(path: PathLike, data: np.ndarray, fs: float, names: Sequence[str],
                     units: Sequence[str], t0: float = 0.0,
                     meta: Mapping[str, Any] | None = None, what: str | None = None) -> TimeHistory:
    """Build a :class:`TimeHistory` from file content, refusing anything the rules forbid.

    Errors from :class:`TimeHistory` itself (duplicate names, bad ``fs``) are
    re-raised as :class:`SignalDataError` naming the file.
    """
    problems = signal_problems(np.asarray(data), list(names), list(units), fs, t0)
    if problems:
        raise SignalDataError(path, problems[0], what)
    try:
        return TimeHistory(data, fs, tuple(names), tuple(units), t0, dict(meta or {}))
    except SignalError as exc:
        raise SignalDataError(path, str(exc), what) from None
