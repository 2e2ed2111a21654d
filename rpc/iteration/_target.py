"""The target: checked and brought to the iteration's rate."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from plant.signals import TimeHistory, resample_history

from ._settings import FS, IterationError, response_channels

__all__ = ["prepare_target", "MIN_FS", "MIN_DURATION"]

MIN_FS = 256.0                    # a target below this is refused (band up to 50 Hz needs margin)
MIN_DURATION = 2.0                # s


def prepare_target(target: TimeHistory, channels: Sequence[str] | None = None) -> TimeHistory:
    """Check a target and bring it to :data:`FS`: finite, fs >= 256 Hz (resampled otherwise),
    >= 2 s, known channels, spindle channels in m/s^2.  Raises :class:`IterationError`."""
    if not isinstance(target, TimeHistory):
        raise IterationError(f"target must be a TimeHistory, got {type(target).__name__}")
    chans = response_channels(channels)
    missing = [c for c in chans if c not in target.names]
    if missing:
        raise IterationError(f"unknown channel(s) {', '.join(missing)}; the target has "
                             f"{', '.join(target.names)}")
    sel = target.select(chans)
    if not np.all(np.isfinite(sel.data)):
        bad = [n for n, row in zip(sel.names, sel.data) if not np.all(np.isfinite(row))]
        raise IterationError(f"target has NaN or infinite samples in {', '.join(bad)}")
    for name, unit in zip(sel.names, sel.units):
        if name.endswith("_acc") and name.startswith(("spindle_", "body_")) and not name.startswith(
                ("body_pitch", "body_roll")):
            if unit.replace(" ", "") not in ("m/s^2", "m/s2", "m/s**2"):
                raise IterationError(f"channel {name} is in {unit!r}; expected m/s^2")
    if sel.fs < MIN_FS:
        raise IterationError(f"target sample rate {sel.fs:g} Hz is below {MIN_FS:g} Hz")
    if sel.duration < MIN_DURATION:
        raise IterationError(f"target is {sel.duration:.2f} s long; at least {MIN_DURATION:g} s needed")
    from .._guard import check_target_seconds

    check_target_seconds(sel.duration)
    if sel.fs != FS:
        try:
            sel = resample_history(sel, FS)
        except ValueError as exc:
            raise IterationError(str(exc)) from None
    return sel
