"""The rig as a ``simulate(drive) -> responses`` callable."""

from __future__ import annotations

from typing import Any, Callable, Sequence

from plant.signals import TimeHistory

__all__ = ["rig_simulator", "Simulate"]

Simulate = Callable[[TimeHistory], TimeHistory]


def rig_simulator(controller: Any, channels: Sequence[str], plates: bool = False) -> tuple[Simulate, Any]:
    """A ``simulate(drive) -> responses`` callable for the rig (responses at the drive's rate,
    ``meta['max_current_a']`` the per-corner max |valve current| at 5 kHz, ``max_force_n`` the
    per-corner max |A_b p_b - A_t p_t|, and the times of both maxima, ``max_current_time_s``,
    ``max_force_time_s``, from the drive's first sample) and the rig.

    ``controller``: ``"nlc"``/``"pid"`` (the shipped rig, paper gains) or an
    :class:`innerloop.Rig` (used as built).  ``simulate(drive, abort=levels)`` has the rig check
    :class:`innerloop.AbortLevels` at every control sample (:class:`innerloop.RigAbortError`,
    its ``partial`` an :class:`innerloop.PlayedDrive`).  ``plates``: the four load-plate
    positions are measured too (:data:`plant.channels.PLATE_CHANNELS`, for the improved law's
    physical model)."""
    from innerloop import Rig, controller_from_name, play_drive
    from plant.channels import PLATE_CHANNELS

    if plates:
        channels = tuple(channels) + tuple(c for c in PLATE_CHANNELS if c not in channels)

    rig = controller if isinstance(controller, Rig) else Rig(controller_from_name(controller))

    def simulate(drive: TimeHistory, abort: Any = None) -> TimeHistory:
        # segment by segment: only the chosen channels at the drive's rate and the peaks are
        # kept, so a long drive costs memory at 1024 Hz x the channels, not 5 kHz x 39
        p = play_drive(rig, drive, channels, abort=abort)
        r = p.responses.select(channels)
        return r.with_meta(
            max_current_a=[float(v) for v in p.max_current_a],
            max_current_time_s=[float(v) for v in p.max_current_time_s],
            max_force_n=[float(v) for v in p.max_force_n],
            max_force_time_s=[float(v) for v in p.max_force_time_s])

    return simulate, rig
