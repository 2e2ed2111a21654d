"""The target: checked and brought to the iteration's rate."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from plant.signals import TimeHistory, resample_history

from ._settings import FS, IterationError, response_channels

__all__ = ["prepare_target", "MIN_FS", "MIN_DURATION", "G_MPS2", "same_unit", "unit_problems"]

MIN_FS = 256.0                    # a target below this is refused (band up to 50 Hz needs margin)
MIN_DURATION = 2.0                # s
G_MPS2 = 9.80665                  # standard gravity: 1 g in m/s^2 (named in the refusal of a unit 'g')

_SI_ACC = ("m/s^2", "m/s2", "m/s**2")


def _norm_unit(unit: str) -> str:
    u = str(unit).replace(" ", "")
    return "m/s^2" if u in _SI_ACC else u


def same_unit(a: str, b: str) -> bool:
    """Whether two unit labels name the same unit (``m/s^2``, ``m/s2`` and ``m/s**2`` are one;
    otherwise the labels as written, spaces ignored)."""
    return _norm_unit(a) == _norm_unit(b)


def _is_acceleration(name: str) -> bool:
    return (name.endswith("_acc") and name.startswith(("spindle_", "body_"))
            and not name.startswith(("body_pitch", "body_roll")))


def unit_problems(names: Sequence[str], units: Sequence[str]) -> list[tuple[str, str]]:
    """The acceleration channels (``spindle_*_acc``, ``body_*_acc``) not in m/s^2, as (name,
    unit): the one rule for targets and recorded responses (a unit ``g`` is not converted: the
    file is refused, naming the channels)."""
    return [(n, u) for n, u in zip(names, units) if _is_acceleration(n) and _norm_unit(u) != "m/s^2"]


def prepare_target(target: TimeHistory, channels: Sequence[str] | None = None,
                   band: tuple[float, float] | None = None) -> TimeHistory:
    """Check a target and bring it to :data:`FS`: finite, fs >= 256 Hz (resampled otherwise),
    >= 2 s, known channels, spindle channels in m/s^2, every channel with a signal (its rms
    about its mean above its transducer's resolution, not a constant) and, given the control
    ``band``, with energy in it (:func:`rpc.targets.signal_problems`).  Raises
    :class:`IterationError` naming the channels."""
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
    bad_units = unit_problems(sel.names, sel.units)
    if bad_units:
        raise IterationError(f"channel {bad_units[0][0]} is in {bad_units[0][1]!r}; expected m/s^2")
    from ..targets import BAND_MIN_FRACTION, signal_problems

    no_signal, no_band = signal_problems(sel, band)
    if no_signal:
        raise IterationError("target has no usable signal in " + "; ".join(no_signal)
                             + ": nothing to iterate towards (a dead channel, a constant or a "
                               "wrong unit scale?)")
    if no_band:
        raise IterationError(f"target has no energy in the band {band[0]:g}-{band[1]:g} Hz: "
                             + "; ".join(no_band) + f" (at least {100 * BAND_MIN_FRACTION:g} % and "
                             "a transducer's resolution are needed): choose a band where the "
                             "target has energy (--band)")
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
