"""The files exchanged with a lab: their names, the errors of the external workflow, and a
recorded response file read and checked against the drive it answers (docs/lab.md)."""

from __future__ import annotations

import re
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from plant.signals import TimeHistory, resample_history
from plant.errors import ToolkitError

__all__ = ["ExternalError", "ExternalExistsError", "RESPONSE_SUFFIXES", "EXCITATION_DRIVE",
           "EXCITATION_RECORD", "EXCITATION_RESPONSE", "FINAL_DRIVE", "find_response", "read_response",
           "drive_name", "response_stem", "safety_name"]

RESPONSE_SUFFIXES = (".rsp", ".h5", ".csv")
EXCITATION_DRIVE = "excitation.drv"
EXCITATION_RECORD = "excitation.json"    # the identification drive's SHA-256, written with it
EXCITATION_RESPONSE = "excitation_response"
FINAL_DRIVE = "drive_final.drv"
_RESPONSE_RE = re.compile(r"^response_(\d{3,})\.(rsp|h5|csv)$", re.IGNORECASE)

Progress = Callable[[str], None]


class ExternalError(ToolkitError, ValueError):
    """A response file or a folder the external workflow refuses (one line)."""


class ExternalExistsError(ToolkitError, FileExistsError):
    """The folder already holds the files a fresh external run would write."""


def _utc() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def drive_name(k: int) -> str:
    return f"drive_{k:03d}.drv"


def response_stem(k: int) -> str:
    return f"response_{k:03d}"


def safety_name(k: int) -> str:
    """The sidecar beside drive ``k``: its abort levels and predicted peaks (JSON)."""
    return f"drive_{k:03d}.safety.json"


def _alternatives(directory: Path, stem: str) -> str:
    return f"{directory / stem}.rsp (or .h5/.csv)"


def _grouped(pairs: Sequence[tuple[str, str]], form: str = "{cs} in {x!r}") -> str:
    """``[(channel, x), ...]`` as ``a, b in 'x'; c in 'y'`` (channels with the same x together)."""
    by: dict[str, list[str]] = {}
    for c, x in pairs:
        by.setdefault(x, []).append(c)
    return "; ".join(form.format(cs=", ".join(cs), x=x) for x, cs in by.items())


# -- response files ----------------------------------------------------------------------------
def find_response(directory: str | Path, stem: str) -> Path | None:
    """``DIR/stem.rsp``, ``.h5`` or ``.csv``, whichever exists (None if none); several is refused."""
    directory = Path(directory)
    found = [directory / (stem + s) for s in RESPONSE_SUFFIXES if (directory / (stem + s)).is_file()]
    if len(found) > 1:
        raise ExternalError(f"{directory}: several responses for one drive ({', '.join(p.name for p in found)}); "
                            "keep the one the rig recorded")
    return found[0] if found else None


def read_response(path: str | Path, *, channels: Sequence[str], fs: float, n_samples: int,
                  optional: Sequence[str] = (), units: Sequence[str] | None = None) -> TimeHistory:
    """A recorded response, checked against the drive it answers: the ``channels`` present, in
    the right units (acceleration channels in m/s^2, a unit ``g`` refused by name, not converted;
    with ``units``, each channel in the unit given, e.g. the target's), none of them without
    signal (:func:`rpc.targets.signal_problems`: a dead DAQ channel), the same length in time; another rate (>= 256 Hz, as
    for targets) is resampled to ``fs`` with the toolkit's anti-alias FIR.  Returns the chosen
    channels, and those of ``optional`` the file holds, at ``fs``, ``n_samples`` long."""
    from ..io import read_timehistory_any
    from ..iteration import MIN_FS
    from ..iteration._target import G_MPS2, same_unit, unit_problems

    path = Path(path)
    th = read_timehistory_any(path)           # a malformed file: FileFormatError naming it
    missing = [c for c in channels if c not in th.names]
    if missing:
        raise ExternalError(f"{path}: no channel(s) {', '.join(missing)} (it has {', '.join(th.names)})")
    th = th.select(tuple(channels) + tuple(c for c in optional if c in th.names and c not in channels))
    sel = th.select(tuple(channels))
    bad = unit_problems(sel.names, sel.units)
    if bad:
        g = (f" (not converted: record in m/s^2, or multiply by {G_MPS2:g} and relabel the channels)"
             if any(u.strip().lower() == "g" for _, u in bad) else "")
        raise ExternalError(f"{path}: {_grouped(bad)}; expected m/s^2{g}")
    if units is not None:
        other = [f"{c} is in {u!r}, the target's in {w!r}" for c, u, w in zip(sel.names, sel.units, units)
                 if not same_unit(u, w)]
        if other:
            raise ExternalError(f"{path}: {'; '.join(other)}")
    from ..targets import signal_problems     # the one no-signal rule (targets and responses)

    flat, _ = signal_problems(sel)
    if flat:
        raise ExternalError(f"{path}: no signal in {'; '.join(flat)}: a dead DAQ channel? record the "
                            "response again")
    want_s = n_samples / fs
    if th.fs != fs:
        n_at = want_s * th.fs
        if th.fs < MIN_FS or abs(th.n_samples - n_at) > 0.5:
            raise ExternalError(f"{path}: sampled at {th.fs:g} Hz, {th.n_samples} samples "
                                f"({th.n_samples / th.fs:.3f} s); the drive is {n_samples} samples at "
                                f"{fs:g} Hz ({want_s:.3f} s)")
        th = resample_history(th, fs)
        if abs(th.n_samples - n_samples) > 1:
            raise ExternalError(f"{path}: {th.n_samples} samples after resampling to {fs:g} Hz, "
                                f"the drive has {n_samples}")
        data = th.data[:, :n_samples]
        if data.shape[1] < n_samples:
            data = np.hstack([data, data[:, -1:]])
        th = TimeHistory(data, fs, th.names, th.units, meta=th.meta)
    elif th.n_samples != n_samples:
        raise ExternalError(f"{path}: {th.n_samples} samples, the drive has {n_samples} "
                            f"({want_s:.3f} s at {fs:g} Hz)")
    return th
