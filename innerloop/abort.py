"""Abort levels: what a rig controller watches at every control sample while a drive plays.

A real rig stops when a response or a servo error leaves its band, and it stops gracefully: the
command is ramped down to rest from the moment the level is left (position, velocity and
acceleration of the command go to zero, :func:`plant.drive.ramp_to_rest`) and the rig is held
at rest; the rig's response during the ramp-down is recorded.  :class:`AbortLevels` holds the
levels; :meth:`innerloop.Rig.simulate` (``abort=``) checks them inside the compiled kernel
(:func:`innerloop._kernel.abort_exceeded`) and raises :class:`RigAbortError` with the whole
record, ramp-down included.  :meth:`AbortLevels.first_exceedance` checks a recorded response
afterwards (a rig that did not check, a lab's response file).

Levels are in the channel's SI unit (:data:`plant.channels.RIG_CHANNELS`, RIG_UNITS): m/s^2 for
accelerations, Pa for chamber pressures, m for positions, N for forces; the servo error
``|x_d - x_p|`` in m per actuator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from plant.channels import CORNERS, RIG_CHANNELS, RIG_UNITS
from plant.parameters import ParameterError

from ._errors import RigAbortError

__all__ = ["AbortLevels", "RigAbortError", "ABORT_RAMP_S", "ABORT_HOLD_S", "MAX_ABORT_RAMP_S", "format_level",
           "rig_channel", "parse_abort_level"]

ABORT_RAMP_S = 0.2    # s: ramp-down from the command at the abort to rest (a "fraction of a second")
ABORT_HOLD_S = 0.5    # s: held at rest after the ramp and recorded (the bus settles on the plates)
#: s: the longest ramp-down (and hold) accepted.  A rig ramps down in a second or two; a longer ramp
#: only coasts on the velocity at the abort (its quintic's excursion grows with the ramp's length)
#: and costs memory (the ramp is simulated at the 5 kHz control rate).
MAX_ABORT_RAMP_S = 5.0

_SCALE = {"m/s^2": (1.0, "m/s^2"), "m": (1e3, "mm"), "Pa": (1e-6, "MPa"), "N": (1e-3, "kN"),
          "A": (1e3, "mA"), "m/s": (1.0, "m/s"), "rad/s^2": (1.0, "rad/s^2")}


def format_level(value: float, unit: str) -> str:
    """``value`` (SI ``unit``) as text in the unit a test engineer reads (mm, MPa, kN, mA)."""
    k, shown = _SCALE.get(unit, (1.0, unit))
    return f"{value * k:.4g} {shown}"


def rig_channel(name: str) -> str:
    """The rig channel a user names: exact, any case (``SPINDLE_fl_ACC``), or corner first
    (``fl_spindle_acc`` for ``spindle_FL_acc``).  Raises ParameterError for an unknown name."""
    key = str(name).strip()
    lower = {c.lower(): c for c in RIG_CHANNELS}
    parts = key.lower().split("_")
    if parts and parts[0].upper() in CORNERS and len(parts) >= 2:
        alias = "_".join([parts[1], parts[0]] + parts[2:])
        if alias in lower and key.lower() not in lower:
            return lower[alias]
    if key.lower() in lower:
        return lower[key.lower()]
    raise ParameterError(f"abort level on unknown channel {name!r} (the rig's channels: "
                         f"spindle_FL_acc, body_FL_acc, chamber_FL_pb, plate_FL_pos, tire_FL_force, ...; "
                         f"corner first also reads: fl_spindle_acc)")


def parse_abort_level(text: str) -> tuple[str, float]:
    """``"CHANNEL=LEVEL"`` (e.g. ``"fl_spindle_acc=40m/s^2"``, ``"chamber_RR_pt=20MPa"``) ->
    (rig channel name, level in its SI unit)."""
    from plant.units import parse_level

    name, sep, value = str(text).partition("=")
    if not sep or not name.strip() or not value.strip():
        raise ParameterError(f"abort level {text!r}: expected CHANNEL=LEVEL, e.g. spindle_FL_acc=40m/s^2")
    ch = rig_channel(name)
    return ch, parse_level(value.strip(), RIG_UNITS[RIG_CHANNELS.index(ch)], f"abort level on {ch}")


@dataclass(frozen=True)
class AbortLevels:
    """Per-channel abort levels and a servo-error level per actuator.

    responses : mapping channel name (:data:`plant.channels.RIG_CHANNELS`) -> level (SI unit of
        the channel, > 0): the run aborts when ``|value| > level``.
    servo_error : level on ``|x_d - x_p|`` (m, > 0), one for all actuators or four (FL, FR, RR,
        RL); None: not checked.
    ramp_s : ramp-down time (s, > 0 and <= :data:`MAX_ABORT_RAMP_S`) from the command at the
        abort to rest; the rig shortens it when the full ramp would take a command beyond the
        stroke (:meth:`innerloop.Rig._ramp_reference`).
    hold_s : time at rest recorded after the ramp (s, >= 0 and <= :data:`MAX_ABORT_RAMP_S`).

    Raises :class:`plant.parameters.ParameterError` naming the bad value.
    """

    responses: Mapping[str, float] = field(default_factory=dict)
    servo_error: float | Sequence[float] | None = None
    ramp_s: float = ABORT_RAMP_S
    hold_s: float = ABORT_HOLD_S

    def __post_init__(self) -> None:
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        levels = {}
        for name, level in dict(self.responses or {}).items():
            if name not in RIG_CHANNELS:
                raise ParameterError(f"abort level on unknown channel {name!r} (the rig's channels: "
                                     f"spindle_FL_acc, body_FL_acc, chamber_FL_pb, ... see plant.channels)")
            level = float(level)
            if not (level > 0 and math.isfinite(level)):
                raise ParameterError(f"abort level {level:g} on {name} must be positive and finite")
            levels[name] = level
        put("responses", levels)
        if self.servo_error is not None:
            se = np.broadcast_to(np.asarray(self.servo_error, float), (4,)).copy() \
                if np.ndim(self.servo_error) == 0 or len(self.servo_error) == 4 else None
            if se is None:
                raise ParameterError("servo_error needs one level or four (FL, FR, RR, RL)")
            if not np.all((se > 0) & np.isfinite(se)):
                raise ParameterError(f"servo-error abort level {se.tolist()} m must be positive and finite")
            put("servo_error", tuple(se.tolist()))
        for name, low in (("ramp_s", 0.0), ("hold_s", None)):
            v = float(getattr(self, name))
            if not math.isfinite(v) or (v <= 0 if low is not None else v < 0) or v > MAX_ABORT_RAMP_S:
                raise ParameterError(f"abort {name} = {v:g} s must be {'> 0' if low is not None else '>= 0'} "
                                     f"and <= {MAX_ABORT_RAMP_S:g} s")
            put(name, v)

    def __bool__(self) -> bool:
        return bool(self.responses) or self.servo_error is not None

    def entries(self) -> list[tuple[str, int, int, float, str]]:
        """One entry per level: (label, channel index, reference index or -1, level, unit)."""
        out = [(n, RIG_CHANNELS.index(n), -1, v, RIG_UNITS[RIG_CHANNELS.index(n)])
               for n, v in self.responses.items()]
        if self.servo_error is not None:
            out += [(f"servo_error_{c}", RIG_CHANNELS.index(f"plate_{c}_pos"), j, self.servo_error[j], "m")
                    for j, c in enumerate(CORNERS)]
        return out

    def packed(self) -> np.ndarray:
        """The kernel's form (n_levels, 3): channel index, reference index (-1: the channel's own
        value), level (:func:`innerloop._kernel.abort_exceeded`)."""
        return np.array([[c, r, v] for _, c, r, v, _ in self.entries()], float).reshape(-1, 3)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``responses`` (name -> level, SI), ``servo_error_m`` (4 or None), ramp, hold."""
        return {"responses": dict(self.responses), "servo_error_m": None if self.servo_error is None
                else list(self.servo_error), "ramp_s": self.ramp_s, "hold_s": self.hold_s}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "AbortLevels":
        """Inverse of :meth:`to_dict`."""
        return cls(responses=d.get("responses") or {}, servo_error=d.get("servo_error_m"),
                   ramp_s=d.get("ramp_s", ABORT_RAMP_S), hold_s=d.get("hold_s", ABORT_HOLD_S))

    def message(self, label: str, value: float, level: float, unit: str, t: float, suffix: str = "") -> str:
        """The one line an abort is reported with: channel, value, level and time."""
        if label.startswith("servo_error_"):
            what = f"servo error |x_d - x_p| of actuator {label.rsplit('_', 1)[1]}"
        else:
            what = label
        return (f"abort at t = {t:.4f} s: {what} = {format_level(abs(value), unit)} beyond the abort "
                f"level {format_level(level, unit)}{suffix}")

    def first_exceedance(self, th: Any, reference: Any = None) -> dict[str, Any] | None:
        """The first sample of a recorded time history ``th`` (any rate) that leaves a level, or
        None.  Only the channels ``th`` holds are checked; the servo error needs ``reference``
        (the four drives, same rate and length) and the ``plate_*_pos`` channels.  Returns
        ``{"channel", "value", "level", "unit", "time_s", "sample", "message"}``."""
        best = None
        for label, ci, r, level, unit in self.entries():
            name = RIG_CHANNELS[ci]
            if name not in th.names or (r >= 0 and reference is None):
                continue
            v = np.asarray(th[name], float)
            if r >= 0:
                ref = np.asarray(reference.data[r], float)
                m = min(ref.size, v.size)
                v = ref[:m] - v[:m]
            over = np.flatnonzero(np.abs(v) > level)
            if over.size and (best is None or over[0] < best[0]):
                best = (int(over[0]), label, float(v[over[0]]), level, unit)
        if best is None:
            return None
        k, label, value, level, unit = best
        t = k / th.fs
        return {"channel": label, "value": value, "level": level, "unit": unit, "time_s": t,
                "sample": k, "message": self.message(label, value, level, unit, t)}
