"""The options of the checks before and while a drive plays, shared by ``rpc iterate`` and
``rpc play`` (docs/iteration.md, "Pre-play checks and abort levels")."""

from __future__ import annotations

from typing import Any, Callable

import click

from innerloop.abort import MAX_ABORT_RAMP_S

__all__ = ["safety_options", "safety_from_options"]


def safety_options(f: Callable) -> Callable:
    """Add ``--abort-level``, ``--abort-factor``, ``--abort-servo-error``, ``--preplay-factor``
    and ``--abort-ramp`` to a command."""
    opts = [
        click.option("--abort-level", "abort_level", multiple=True, metavar="CHANNEL=LEVEL",
                     help="Abort level on a rig channel while a drive plays, e.g. "
                          "spindle_FL_acc=40m/s^2 (or fl_spindle_acc=4g), chamber_RR_pt=20MPa; "
                          "repeat for more.  Replaces the factor's level on that channel."),
        click.option("--abort-factor", default="2", show_default=True,
                     help="Default abort level of each response channel: this times the target's "
                          "peak, > 1; 'off' (the only way) sets none."),
        click.option("--abort-servo-error", default=None, show_default="30mm",
                     help="Abort level on the servo error |x_d - x_p| of every actuator, a length "
                          "> 0; 'off' (the only way) sets none."),
        click.option("--preplay-factor", default="1.5", show_default=True,
                     help="Refuse a drive before it plays when its predicted peak (FRF x drive) "
                          "on a channel exceeds this times the target's peak, or the channel's "
                          "abort level; > 1; 'off' (the only way) switches the refusal on the "
                          "factor off."),
        click.option("--abort-ramp", default="0.2s", show_default=True,
                     help=f"Ramp-down from the command at an abort to rest (position, velocity "
                          f"and acceleration to zero), > 0 and at most {MAX_ABORT_RAMP_S:g} s; "
                          f"shortened when the full ramp would leave the stroke."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _factor(text: str, option: str) -> float | None:
    """A factor option: 'off' (the check switched off) or a number, checked by
    :class:`rpc.iteration.PlaySafety` (> 1).  A number never switches a check off: ``0`` is
    refused like ``0.0``."""
    from ..iteration import IterationError, PlaySafety

    t = str(text).strip().lower()
    if t == "off":              # the one way to switch a factor's check off
        return None
    try:
        v = float(t)
    except ValueError:
        raise IterationError(f"{option} {text!r}: a number > 1 or 'off'") from None
    try:        # the one rule of a factor (PlaySafety's), named by the option
        PlaySafety(**{option.lstrip("-").replace("-", "_"): v})
    except IterationError:
        raise IterationError(f"{option} {text!r}: must be a number > 1; 'off' switches the "
                             f"check off") from None
    return v


def safety_from_options(abort_level, abort_factor, abort_servo_error, preplay_factor, abort_ramp) -> Any:
    """The :class:`rpc.iteration.PlaySafety` of the options (a bad value: one line, exit 1)."""
    from innerloop.abort import parse_abort_level
    from plant.units import parse_level

    from ..iteration import SERVO_ERROR_M, IterationError, PlaySafety

    levels = dict(parse_abort_level(a) for a in abort_level)
    if abort_servo_error is None:
        servo = SERVO_ERROR_M
    elif str(abort_servo_error).strip().lower() == "off":   # the one way, as for the factors
        servo = None
    else:
        try:
            servo = parse_level(abort_servo_error, "m", "--abort-servo-error")
        except ValueError as exc:
            raise IterationError(f"{exc}; 'off' (the only way) switches the check off") from None
    ramp = str(abort_ramp).strip().lower()
    ramp = ramp[:-1].strip() if ramp.endswith("s") else ramp
    try:
        ramp_s = float(ramp)
    except ValueError:
        raise IterationError(f"--abort-ramp {abort_ramp!r}: expected seconds, e.g. 0.2s") from None
    return PlaySafety(preplay_factor=_factor(preplay_factor, "--preplay-factor"),
                      abort_factor=_factor(abort_factor, "--abort-factor"), abort_levels=levels,
                      servo_error_m=servo, ramp_s=ramp_s)
