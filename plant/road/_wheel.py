"""Road profile to the four tire-contact inputs of a two-axle vehicle at constant speed.

Geometry and timing (see ``docs/roads.md``):

* each track is first detrended (default: least-squares line, then a
  zero-phase 100 m high-pass);

* time 0 is the instant the front axle is at the first profile sample; the
  front wheels see ``x_f(t) = v t``, the rear wheels ``x_r(t) = v t - L_wb``
  (the same track point, ``L_wb / v`` later);
* before the profile start and after its end the road is flat at zero
  (lead-in / lead-out), so the rear channels are exact delayed copies of the
  front ones and the record lasts until the rear axle leaves the profile:
  ``T = (profile length + L_wb) / v`` (rounded up to a whole sample);
* tire enveloping: a moving average over the contact-patch length ``a``
  (default 0.25 m), computed exactly from the antiderivative of the cubic
  spline of the profile: ``p_a(x) = (P(x + a/2) - P(x - a/2)) / a``;
* taper: the smoothed profile is multiplied by ``w(x)`` that rises from 0 to 1
  over the first ``v * taper_s`` metres and falls back over the last
  ``v * taper_s`` metres (septic smoothstep ``35u^4 - 84u^5 + 70u^6 - 20u^7``:
  zero value, slope, curvature and third derivative at both ends), so every
  record starts and ends at rest with zero elevation, velocity, acceleration.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.interpolate import CubicSpline

from ..signals import TimeHistory

from ._profile import RoadError, RoadProfile

__all__ = ["WHEEL_CHANNELS", "wheel_inputs", "wheel_input_velocities"]

#: Corner order of the project (FL, FR, RR, RL) with the track each wheel runs on.
WHEEL_CHANNELS: tuple[tuple[str, str, str], ...] = (
    ("FL", "left", "front"), ("FR", "right", "front"),
    ("RR", "right", "rear"), ("RL", "left", "rear"),
)
_SUFFIX = {0: ("", "m"), 1: ("_vel", "m/s"), 2: ("_acc", "m/s^2")}


def _smoothstep7(u: np.ndarray, d: int) -> np.ndarray:
    """Septic smoothstep and its first two derivatives (w.r.t. u), 0 below u=0, 1 above u=1."""
    u = np.clip(u, 0.0, 1.0)
    if d == 0:
        return u ** 4 * (35 - 84 * u + 70 * u ** 2 - 20 * u ** 3)
    if d == 1:
        return 140 * u ** 3 * (1 - u) ** 3
    return 420 * u ** 2 * (1 - u) ** 2 * (1 - 2 * u)


def _taper(x: np.ndarray, length: float, lt: float) -> list[np.ndarray]:
    """w, w', w'' (per metre) of the two-sided taper on [0, length]."""
    ua, ub = x / lt, (length - x) / lt
    s0a, s1a, s2a = (_smoothstep7(ua, d) for d in range(3))
    s0b, s1b, s2b = (_smoothstep7(ub, d) for d in range(3))
    w0 = s0a * s0b
    w1 = (s1a * s0b - s0a * s1b) / lt
    w2 = (s2a * s0b - 2 * s1a * s1b + s0a * s2b) / lt ** 2
    return [w0, w1, w2]


class _TrackSignal:
    """Contact-smoothed, tapered elevation of one track as a function of distance."""

    def __init__(self, x: np.ndarray, y: np.ndarray, contact: float, lt: float) -> None:
        self.length = float(x[-1] - x[0])
        self.x0 = float(x[0])
        self.spline = CubicSpline(x - x[0], y, bc_type="not-a-knot", extrapolate=True)
        self.anti = self.spline.antiderivative()
        self.a = contact
        self.lt = lt

    def smoothed(self, s: np.ndarray, d: int) -> np.ndarray:
        h = 0.5 * self.a
        if self.a <= 0:
            return self.spline(s, d)
        if d == 0:
            return (self.anti(s + h) - self.anti(s - h)) / self.a
        return (self.spline(s + h, d - 1) - self.spline(s - h, d - 1)) / self.a

    def __call__(self, s: np.ndarray, d: int) -> np.ndarray:
        """d-th derivative w.r.t. distance (m^(1-d)) at distances s from the profile start."""
        out = np.zeros_like(s)
        inside = (s > 0) & (s < self.length)
        si = s[inside]
        w = _taper(si, self.length, self.lt)
        p = [self.smoothed(si, k) for k in range(d + 1)]
        if d == 0:
            val = w[0] * p[0]
        elif d == 1:
            val = w[1] * p[0] + w[0] * p[1]
        else:
            val = w[2] * p[0] + 2 * w[1] * p[1] + w[0] * p[2]
        out[inside] = val
        return out


def wheel_inputs(profile: RoadProfile, speed_mps: float, wheelbase_m: float, *, fs: float,
                 contact_length_m: float = 0.25, taper_s: float = 0.5,
                 detrend: Literal["highpass", "line", "none"] = "highpass",
                 highpass_wavelength_m: float = 100.0,
                 derivative: Literal[0, 1, 2] = 0) -> TimeHistory:
    """Vertical road inputs under the four tires of a two-axle vehicle.

    Parameters
    ----------
    profile : RoadProfile
        Left and right wheel-track elevations, m.
    speed_mps : float
        Constant forward speed v, m/s (use :func:`parse_speed` for "55mph").
    wheelbase_m : float
        Front-to-rear axle distance, m (> 0).  The rear inputs lag the front
        ones by exactly ``wheelbase_m / speed_mps`` s.
    fs : float
        Sample rate, Hz (any positive value, e.g. 512, 1024 or 5000).
    contact_length_m : float, optional
        Tire contact-patch length for the enveloping moving average, m
        (default 0.25 m; 0 disables it).
    taper_s : float, optional
        Duration of the fade-in and of the fade-out, s (default 0.5 s; the
        taper is ``v * taper_s`` metres of road at each end).
    detrend : {"highpass", "line", "none"}, optional
        Treatment of each track before anything else, so a surveyed profile's
        absolute height, grade and hills do not reach the rig:
        ``"highpass"`` (default) removes the least-squares line, then applies
        the zero-phase Butterworth high-pass of :meth:`RoadProfile.detrended`
        at ``highpass_wavelength_m``; ``"line"`` removes the line only;
        ``"none"`` uses the elevations as they are.
    highpass_wavelength_m : float, optional
        Cut-off wavelength of the high-pass, m (default 100 m: gain 0.5 at
        100 m, > 0.99 at 30 m, i.e. at 0.5 Hz for speeds above 15 m/s).
    derivative : {0, 1, 2}, optional
        0: elevation (channels ``road_FL, road_FR, road_RR, road_RL``, m);
        1: vertical velocity (``road_FL_vel`` ..., m/s); 2: acceleration
        (``road_FL_acc`` ..., m/s^2).  All analytic derivatives of the same
        smoothed, tapered signal.

    Returns
    -------
    TimeHistory
        Shape (4, n_samples), corner order FL, FR, RR, RL, t0 = 0, covering
        ``(profile length + wheelbase) / v`` s; ``meta`` holds speed, wheelbase,
        lag, contact length, taper and the profile's metadata.

    Raises
    ------
    ValueError
        Non-positive speed, wheelbase or fs, negative contact length, or a
        taper that does not fit twice into the profile.
    """
    v = float(speed_mps)
    wb = float(wheelbase_m)
    fs = float(fs)
    a = float(contact_length_m)
    ts = float(taper_s)
    if not np.isfinite(v) or v <= 0:
        raise RoadError(f"speed_mps={speed_mps!r} must be positive (m/s)")
    if not np.isfinite(wb) or wb <= 0:
        raise RoadError(f"wheelbase_m={wheelbase_m!r} must be positive (m)")
    if not np.isfinite(fs) or fs <= 0:
        raise RoadError(f"fs={fs!r} must be a positive sample rate (Hz)")
    if not np.isfinite(a) or a < 0:
        raise RoadError(f"contact_length_m={contact_length_m!r} must be >= 0 (m)")
    if derivative not in (0, 1, 2):
        raise RoadError(f"derivative={derivative!r} must be 0, 1 or 2")
    length = profile.length_m
    lt = v * ts
    if not np.isfinite(ts) or ts <= 0 or 2 * lt >= length:
        raise RoadError(f"taper_s={taper_s!r} s at {v:g} m/s needs 2 x {lt:g} m of road; "
                        f"the profile is {length:g} m long")
    if detrend == "highpass":
        prof = profile.detrended(highpass_wavelength_m=highpass_wavelength_m)
    elif detrend == "line":
        prof = profile.detrended(highpass_wavelength_m=None)
    elif detrend == "none":
        prof = profile
    else:
        raise RoadError(f"detrend={detrend!r} must be 'highpass', 'line' or 'none'")
    x = prof.distance
    tracks = {name: _TrackSignal(x, np.asarray(prof.track(name), dtype=float), a, lt)
              for name in ("left", "right")}
    duration = (length + wb) / v
    # last sample at or just after the rear axle leaves the profile: exactly zero
    n = int(np.ceil(duration * fs - 1e-9)) + 1
    data = np.empty((4, n))
    chunk = 1 << 16      # evaluated in chunks (elementwise, so the same samples): bounded temporaries
    for i0 in range(0, n, chunk):
        t = np.arange(i0, min(n, i0 + chunk)) / fs
        for i, (_, track, axle) in enumerate(WHEEL_CHANNELS):
            s = v * t - (wb if axle == "rear" else 0.0)
            data[i, i0:i0 + t.size] = tracks[track](s, derivative) * v ** derivative
    suffix, unit = _SUFFIX[derivative]
    names = tuple(f"road_{c}{suffix}" for c, _, _ in WHEEL_CHANNELS)
    meta = {
        "kind": "road input at tire contact",
        "quantity": ("elevation", "velocity", "acceleration")[derivative],
        "speed_mps": v,
        "wheelbase_m": wb,
        "rear_lag_s": wb / v,
        "contact_length_m": a,
        "taper_s": ts,
        "taper": "septic smoothstep over v*taper_s at each end of the profile",
        "detrend": detrend if detrend == "none" else prof.meta.get("detrend", detrend),
        "time_origin": "front axle at the first profile sample; rear on flat zero lead-in",
        "corner_tracks": {c: tr for c, tr, _ in WHEEL_CHANNELS},
        "profile_meta": dict(profile.meta),
        "profile_start_m": profile.start_m,
        "profile_length_m": length,
    }
    return TimeHistory(data, fs, names, (unit,) * 4, 0.0, meta)


def wheel_input_velocities(profile: RoadProfile, speed_mps: float, wheelbase_m: float, *,
                           fs: float, contact_length_m: float = 0.25, taper_s: float = 0.5,
                           detrend: Literal["highpass", "line", "none"] = "highpass",
                           highpass_wavelength_m: float = 100.0) -> TimeHistory:
    """Vertical velocities (m/s) of the four tire inputs: :func:`wheel_inputs` with ``derivative=1``."""
    return wheel_inputs(profile, speed_mps, wheelbase_m, fs=fs, contact_length_m=contact_length_m,
                        taper_s=taper_s, detrend=detrend,
                        highpass_wavelength_m=highpass_wavelength_m, derivative=1)
