"""Drives at rest: the record padded with a lead-in and a lead-out, the C2 taper of every drive
and of the target, the test part the error is measured on, and the at-rest check.

A line-by-line inverse over the record is circular: without this, the drive wraps around and
starts (and ends) away from rest.  With ``taper_s = T > 0`` the record the iteration works on is
the target's span with ``T`` seconds added before and after it.  The target is extended into
the pads by holding its first and last sample and multiplied by the window; every drive is
multiplied by the same window before it is played or written.  The window is the quintic
"smoothstep" ``s(t) = 10 t^3 - 15 t^4 + 6 t^5`` over each pad (0 at the record's ends, 1 over
the target's span): its value, first and second derivative vanish at both ends, so a drive
``W v`` starts and ends with zero position, velocity and acceleration whatever ``v`` is.  The
metrics are computed on the target's span only (the *test part*, ``error_window_s``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["smoothstep", "taper_window", "pad_target", "at_rest", "AT_REST", "record_length",
           "FFT_MAX_WORK", "LONG_RECORD", "largest_prime_factor", "BandRecord", "band_record",
           "limit_to_lines"]

#: A record of n samples whose largest prime factor p has n p above this gets zeros after its
#: lead-out up to the next 2-3-5-smooth length (:func:`record_length`): numpy's FFT (pocketfft)
#: transforms such a length with a pass costing about n p operations, e.g. 4.8 s per transform
#: of the four channels of a 60-minute target (n = 3 688 119 = 3^3 23 5939) against 0.7 s at the
#: next smooth length; below it the transform takes well under a second (the default road's
#: record, 23 122 = 2 11 1051, takes milliseconds and is left as it is).
FFT_MAX_WORK = 1e9

#: A record longer than this (samples; 128 s at 1024 Hz) always gets zeros after its lead-out up
#: to the next 2-3-5-smooth length: the improved law transforms the whole record some 60 times a
#: drive, and a long record's length rarely factors well.  A 10-minute road (618 684 =
#: 2^2 3 11 43 109) took 242 ms a transform of its four channels, 56 ms at 622 080; a 9-minute
#: one (560 377 = 499 x 1123) 472 ms against 32 ms at 562 500 (one step of the improved law on
#: it: 32 s).
LONG_RECORD = 2 ** 17

# |x|, |x'| and |x''| (first and second differences times fs, fs^2) allowed at the first and
# last sample of a drive: 10 um, 1 mm/s, 0.5 m/s^2.  The default road's untapered drive starts
# at -4.5 mm, 0.47 m/s, 21 m/s^2; one step of a 16-bit RPC III file of 5 mm full scale is
# 0.15 um, i.e. 0.16 m/s^2 in a second difference at 1024 Hz, so a drive read back from such a
# file still passes.
AT_REST = {"position_m": 1e-5, "velocity_mps": 1e-3, "acceleration_mps2": 0.5}


def smoothstep(t: np.ndarray) -> np.ndarray:
    """The quintic ramp 0 -> 1 on [0, 1] with zero first and second derivative at both ends."""
    t = np.clip(np.asarray(t, float), 0.0, 1.0)
    return t ** 3 * (10.0 + t * (-15.0 + 6.0 * t))


def taper_window(n: int, pad: int, n_record: int | None = None) -> np.ndarray:
    """Window of ``n`` samples: smoothstep ramps over the first and last ``pad`` samples, 1
    between; zeros after it up to ``n_record`` samples (:func:`record_length`) when given."""
    w = np.ones(n)
    if pad > 0:
        ramp = smoothstep(np.arange(pad) / pad)
        w[:pad] = ramp
        w[n - pad:] = ramp[::-1]
    if n_record is not None and n_record > n:
        w = np.concatenate([w, np.zeros(n_record - n)])
    return w


def pad_target(y: np.ndarray, pad: int, window: np.ndarray) -> np.ndarray:
    """The target (o, n) held at its edge values over ``pad`` samples each side (and over any
    rest after the lead-out, where ``window`` is zero), times ``window``."""
    if pad == 0:
        return y
    tail = window.size - y.shape[1] - pad
    return np.pad(y, ((0, 0), (pad, tail)), mode="edge") * window[None, :]


def largest_prime_factor(n: int) -> int:
    """The largest prime factor of ``n`` >= 1 (1 for n = 1)."""
    n, best, p = int(n), 1, 2
    while p * p <= n:
        while n % p == 0:
            best, n = p, n // p
        p += 1
    return max(best, n) if n > 1 else best


def record_length(n_span: int, pad: int) -> int:
    """Samples of the record the iteration works on for a span (lead-in, target, lead-out) of
    ``n_span``: the span itself, or with the taper on (``pad`` > 0) and either ``n_span`` above
    :data:`LONG_RECORD` or ``n_span`` times its largest prime factor above :data:`FFT_MAX_WORK`,
    the next 2-3-5-smooth length (the drive then rests at zero over the added samples, the target
    is zero there: the window is zero)."""
    if pad == 0 or (n_span <= LONG_RECORD and n_span * largest_prime_factor(n_span) <= FFT_MAX_WORK):
        return int(n_span)
    from scipy.fft import next_fast_len

    return int(next_fast_len(int(n_span), real=True))


class BandRecord(NamedTuple):
    """A target on the record the iteration works on, band-limited (:func:`band_record`)."""

    n: int                      #: samples of the record
    window: np.ndarray | None   #: (n,) the taper window, None without a taper
    f: np.ndarray               #: (n // 2 + 1,) Hz, the record's FFT lines
    inb: np.ndarray             #: (n // 2 + 1,) bool, the lines in the band
    Y: np.ndarray               #: (o, n // 2 + 1) the padded, tapered target's spectrum, zero off the band
    y: np.ndarray               #: (o, n) its band-limited time history over the whole record


def limit_to_lines(y: np.ndarray, inb: np.ndarray, n: int) -> np.ndarray:
    """``y`` (o, m <= n) with its spectrum over ``n`` samples zeroed outside the lines ``inb``
    (brick wall, as the metrics limit every response): (o, n)."""
    Y = np.fft.rfft(y, n=n, axis=1)
    Y[:, ~inb] = 0
    return np.fft.irfft(Y, n=n, axis=1)


def band_record(y: np.ndarray, fs: float, band: tuple[float, float], pad: int,
                n: int | None = None) -> BandRecord:
    """The target ``y`` (o, n_target) as the iteration measures against it: held over ``pad``
    samples each side and tapered (:func:`pad_target`), on a record of ``n`` samples (default
    :func:`record_length` of the span; zeros after it), brick-wall limited to ``band`` (Hz) at
    ``fs`` Hz.  Its span is ``y[:, pad:pad + n_target]`` of the result."""
    n_span = y.shape[1] + 2 * pad
    n = record_length(n_span, pad) if n is None else int(n)
    window = taper_window(n_span, pad, n) if pad else None
    f = np.fft.rfftfreq(n, 1 / fs)
    inb = (f >= band[0]) & (f <= band[1])
    Y = np.fft.rfft(pad_target(y, pad, window), n=n, axis=1)
    Y[:, ~inb] = 0
    return BandRecord(n, window, f, inb, Y, np.fft.irfft(Y, n=n, axis=1))


def at_rest(drive: np.ndarray, fs: float, limits: dict[str, float] | None = None) -> dict[str, Any]:
    """|x|, |x'| and |x''| at the first and last sample of each drive (4, n) against ``AT_REST``.

    Returns ``{"position_m": [...], "velocity_mps": [...], "acceleration_mps2": [...]}`` (per
    corner, the larger of the two ends), ``ok`` and ``over`` (messages)."""
    from plant.channels import CORNERS

    lim = dict(AT_REST, **(limits or {}))
    x = np.asarray(drive, float)
    n = x.shape[1]
    pos = np.maximum(np.abs(x[:, 0]), np.abs(x[:, -1]))
    vel = (np.maximum(np.abs(x[:, 1] - x[:, 0]), np.abs(x[:, -1] - x[:, -2])) * fs if n > 1
           else np.zeros(x.shape[0]))
    acc = (np.maximum(np.abs(x[:, 2] - 2 * x[:, 1] + x[:, 0]), np.abs(x[:, -1] - 2 * x[:, -2] + x[:, -3]))
           * fs * fs if n > 2 else np.zeros(x.shape[0]))
    over = []
    for key, val in (("position_m", pos), ("velocity_mps", vel), ("acceleration_mps2", acc)):
        for c, v in zip(CORNERS, val):
            if v > lim[key]:
                over.append(f"not at rest: {key.split('_')[0]} {c} at an end {v:.4g} > {lim[key]:.4g} "
                            f"{key.split('_')[1]}")
    return {"position_m": pos.tolist(), "velocity_mps": vel.tolist(), "acceleration_mps2": acc.tolist(),
            "limits": lim, "ok": not over, "over": over}
