"""A drive played on the rig, keeping only what the outer loop needs, at memory bounded by a
segment of the run: the chosen response channels at the drive's rate and the peaks of the valve
currents and actuator forces (with their times).

The run is :meth:`innerloop.Rig.stream`; each segment's chosen channels go through the
toolkit's resampling block by block (:class:`plant.signals.StreamResampler`, the same numbers as
:func:`plant.signals.resample_history` of the whole record), so a drive up to one segment long
gives exactly what ``rig.simulate(drive).responses(...)`` gives, and a longer one the same to
rounding (tests/test_rig_stream.py), while the 39 channels at the 5 kHz control rate are never
held for the whole record.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from plant.channels import CORNERS, PLATE_CHANNELS, RIG_CHANNELS, RIG_UNITS, drive_channels
from plant.signals import StreamResampler, TimeHistory, fit_length

__all__ = ["PlayedDrive", "play_drive"]


@dataclass(frozen=True)
class PlayedDrive:
    """What :func:`play_drive` kept of a run.

    Attributes
    ----------
    responses : TimeHistory
        The chosen channels at the drive's rate, as long as the drive (anti-aliased).
    max_current_a, max_force_n : ndarray (4,)
        Per corner (FL, FR, RR, RL): max |valve current| (A) and max |A_b p_b - A_t p_t| (N) at
        the control rate.
    max_current_time_s, max_force_time_s : ndarray (4,)
        When each maximum was first reached (s from the drive's first sample).
    liftoff_time : ndarray (4,)
        Time (s) each tyre spent off its plate.
    reference : TimeHistory or None
        With abort levels: the command played (x_d, m) at the drive's rate, the ramp-down of an
        aborted run included.
    last_outputs : ndarray (39,) or None
        Every channel of ``plant.channels.RIG_CHANNELS`` at the last control sample played.
    recorded_s : float
        Control samples played / the control rate (s).
    """

    responses: TimeHistory
    max_current_a: np.ndarray
    max_current_time_s: np.ndarray
    max_force_n: np.ndarray
    max_force_time_s: np.ndarray
    liftoff_time: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    reference: TimeHistory | None = None
    last_outputs: np.ndarray | None = None
    recorded_s: float = 0.0


class _Peak:
    """Running max of |x| per row and the sample where it was first reached."""

    def __init__(self, n_rows: int) -> None:
        self.value = np.full(n_rows, -np.inf)
        self.index = np.zeros(n_rows, dtype=np.int64)

    def feed(self, k0: int, block: np.ndarray) -> None:
        if block.shape[1] == 0:
            return
        a = np.abs(block)
        i = np.argmax(a, axis=1)
        v = a[np.arange(a.shape[0]), i]
        new = v > self.value                # strictly: a tie keeps the earlier sample
        self.value[new] = v[new]
        self.index[new] = k0 + i[new]


def play_drive(rig: Any, drive: TimeHistory, channels: Sequence[str], *,
               segment: int | None = None, abort: Any = None) -> PlayedDrive:
    """Play ``drive`` (4 channels, m) on ``rig`` (an :class:`innerloop.Rig`) segment by segment
    and keep ``channels`` at the drive's rate plus the current and force peaks
    (:class:`PlayedDrive`).  ``segment``: control samples per segment (default
    :data:`innerloop._stream.SEGMENT_SAMPLES`).  Raises :class:`innerloop.RigLimitError` when the
    run leaves the envelope.

    ``abort`` (:class:`innerloop.AbortLevels`): the rig checks the levels at every control sample
    (:meth:`innerloop.Rig.stream`); the plate positions and the command are then kept as well
    (at the drive's rate), and an abort raises :class:`innerloop.RigAbortError` whose
    ``partial`` is the :class:`PlayedDrive` of what was played: the responses up to the abort
    and through the ramp-down (not cut to the drive's length), ``reference`` and
    ``last_outputs``."""
    from .rig import actuator_force
    from ._errors import RigAbortError

    keep = list(channels)
    if abort:
        keep += [c for c in PLATE_CHANNELS if c not in keep]
    idx = [RIG_CHANNELS.index(c) for c in keep]
    i_idx = [RIG_CHANNELS.index(f"valve_{c}_current") for c in CORNERS]
    pb_idx = [RIG_CHANNELS.index(f"chamber_{c}_pb") for c in CORNERS]
    pt_idx = [RIG_CHANNELS.index(f"chamber_{c}_pt") for c in CORNERS]
    kw = {} if segment is None else {"segment": int(segment)}
    stream = rig.stream(drive, abort=abort, **kw)
    resampler = StreamResampler(rig.fs, drive.fs, len(idx))
    command = StreamResampler(rig.fs, drive.fs, 4) if abort else None
    current, force = _Peak(4), _Peak(4)
    last, played = None, 0
    try:
        for seg in stream:
            o = seg.outputs
            resampler.feed(o[idx])
            if command is not None:
                command.feed(seg.reference)
            current.feed(seg.k0, o[i_idx])
            force.feed(seg.k0, actuator_force(rig.actuator, o[pb_idx], o[pt_idx]))
            if seg.n:
                last, played = o[:, -1].copy(), seg.k0 + seg.n
    except RigAbortError as exc:
        exc.partial = _played(rig, drive, stream, keep, resampler.finish(), current, force, last,
                              played, command.finish())
        raise
    data = fit_length(resampler.finish(), drive.n_samples)
    ref = None if command is None else fit_length(command.finish(), drive.n_samples)
    return _played(rig, drive, stream, keep, data, current, force, last, played, ref)


def _played(rig: Any, drive: TimeHistory, stream: Any, keep: list[str], data: np.ndarray,
            current: _Peak, force: _Peak, last: np.ndarray | None, played: int,
            ref: np.ndarray | None) -> PlayedDrive:
    meta = dict(stream.meta)
    meta["resampled_from_hz"] = rig.fs
    responses = TimeHistory(data, drive.fs, tuple(keep), tuple(RIG_UNITS[RIG_CHANNELS.index(c)] for c in keep),
                            meta=meta)
    reference = None if ref is None else TimeHistory(ref, drive.fs, drive_channels(), ("m",) * 4)
    return PlayedDrive(responses=responses, max_current_a=current.value,
                       max_current_time_s=current.index / rig.fs, max_force_n=force.value,
                       max_force_time_s=force.index / rig.fs, liftoff_time=stream.liftoff_time,
                       meta=meta, reference=reference, last_outputs=last, recorded_s=played / rig.fs)
