"""The drive as the rig plays it: drive samples interpolated by a quintic spline.

A drive file is known before it is played, so the load-plate command between its samples and the
derivatives the NLC needs (x_d', x_d'', x_d''') are computed offline: the samples are interpolated
by a quintic spline (C4-continuous, so the third derivative is continuous), converted to Taylor
pieces and sampled at the control rate by a compiled Horner loop.  The on-the-road simulation uses
the same interpolation for the wheel inputs.  :func:`drive_peaks` is the one place the drive
checks of identification and iteration take their peak figures from.  :func:`ramp_to_rest` is
the command a rig plays after an abort: one quintic piece, sampled by the same Horner loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.interpolate import make_interp_spline

__all__ = ["quintic_taylor", "sample_quintic", "drive_peaks", "ramp_to_rest"]


@njit(cache=True)
def _eval_taylor(breaks, coef, fs_ctrl, n_ctrl, out):
    """Evaluate piecewise quintics and three derivatives at t_k = k/fs_ctrl.

    ``coef[i, c, m]`` = f_c^(m)(breaks[i]) / m! on interval i; writes ``out[k, c, order]``.
    """
    n_int = coef.shape[0]
    i = 0
    for k in range(n_ctrl):
        t = k / fs_ctrl
        while i < n_int - 1 and t >= breaks[i + 1]:
            i += 1
        dx = t - breaks[i]
        for c in range(coef.shape[1]):
            a0, a1, a2, a3, a4, a5 = (coef[i, c, 0], coef[i, c, 1], coef[i, c, 2], coef[i, c, 3],
                                      coef[i, c, 4], coef[i, c, 5])
            out[k, c, 0] = a0 + dx * (a1 + dx * (a2 + dx * (a3 + dx * (a4 + dx * a5))))
            out[k, c, 1] = a1 + dx * (2 * a2 + dx * (3 * a3 + dx * (4 * a4 + dx * 5 * a5)))
            out[k, c, 2] = 2 * a2 + dx * (6 * a3 + dx * (12 * a4 + dx * 20 * a5))
            out[k, c, 3] = 6 * a3 + dx * (24 * a4 + dx * 60 * a5)


def quintic_taylor(data: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Quintic interpolating spline of ``data`` (n_ch, n) sampled at ``fs``, as Taylor pieces.

    Returns ``(breaks, coef)``: knot positions (s) and ``coef[i, c, m] = f_c^(m)(breaks[i])/m!``.
    """
    n = data.shape[1]
    spline = make_interp_spline(np.arange(n) / fs, data, k=5, axis=1)
    breaks = np.unique(spline.t[5:-5])                   # interior knots incl. the end points
    left = breaks[:-1]
    coef = np.empty((left.size, data.shape[0], 6))
    for m in range(6):
        coef[:, :, m] = (spline(left, nu=m) / math.factorial(m)).T
    return breaks, coef


def sample_quintic(data: np.ndarray, fs: float, rate: float, n_out: int) -> np.ndarray:
    """Values and first three derivatives of the quintic spline of ``data`` at t = k/rate.

    Returns (n_out, n_ch, 4), time-major.
    """
    breaks, coef = quintic_taylor(data, fs)
    out = np.empty((n_out, data.shape[0], 4))
    _eval_taylor(breaks, coef, float(rate), n_out, out)
    return out


def drive_peaks(drive: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Peak |x|, |x'| and |x''| of each drive channel (m, m/s, m/s^2), shape (n_ch,) each.

    Velocity and acceleration are the first and second differences times ``fs`` and ``fs^2``
    (the quintic spline the rig plays is within a few % of them below 50 Hz).  The one place the
    drive checks of identification and iteration take their figures from.
    """
    x = np.asarray(drive, float)
    pos = np.max(np.abs(x), axis=1)
    vel = np.max(np.abs(np.diff(x, axis=1)), axis=1) * fs
    acc = (np.max(np.abs(np.diff(x, 2, axis=1)), axis=1) * fs * fs if x.shape[1] > 2
           else np.zeros(x.shape[0]))
    return pos, vel, acc


def ramp_to_rest(start: np.ndarray, duration: float, rate: float, n_out: int) -> np.ndarray:
    """The command from a moving state to rest: position, velocity and acceleration go to zero.

    Per channel the quintic ``p`` with ``p(0), p'(0), p''(0)`` = ``start`` and ``p = p' = p'' = 0``
    at ``t = duration`` (in ``tau = t / duration``: ``p = c0 + c1 tau + ... + c5 tau^5`` with
    ``c0 = x0``, ``c1 = v0 T``, ``c2 = a0 T^2 / 2``, ``c3 = -(10 c0 + 6 c1 + 3 c2)``,
    ``c4 = 15 c0 + 8 c1 + 3 c2``, ``c5 = -(6 c0 + 3 c1 + c2)``); zero after it.  For a state at
    rest but displaced (``v0 = a0 = 0``) it is ``x0 (1 - s(tau))``, ``s`` the smoothstep of the
    iteration's taper (``rpc.iteration._taper``).

    Parameters
    ----------
    start : ndarray (n_ch, 3)
        Position (m), velocity (m/s) and acceleration (m/s^2) of each channel at t = 0.
    duration : float
        Ramp time T (s), > 0.
    rate : float
        Sampling rate of the result (Hz, the control rate).
    n_out : int
        Samples at t = k / rate, k = 0 .. n_out - 1 (samples past T are at rest).

    Returns
    -------
    ndarray (n_out, n_ch, 4)
        Time-major, as :func:`sample_quintic`: value and first three derivatives.
    """
    x = np.asarray(start, float)
    T = float(duration)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"start must have shape (n_ch, 3), got {x.shape}")
    if not (T > 0 and math.isfinite(T)):
        raise ValueError(f"ramp duration {T!r} s must be positive and finite")
    c0, c1, c2 = x[:, 0], x[:, 1] * T, x[:, 2] * T * T / 2.0
    c = np.stack([c0, c1, c2, -(10 * c0 + 6 * c1 + 3 * c2), 15 * c0 + 8 * c1 + 3 * c2,
                  -(6 * c0 + 3 * c1 + c2)], axis=1)                      # (n_ch, 6) in tau
    coef = np.zeros((2, x.shape[0], 6))
    coef[0] = c / T ** np.arange(6)[None, :]                            # in t: Taylor at 0
    breaks = np.array([0.0, T, max(T, n_out / rate) + T])               # the second piece: rest
    out = np.empty((n_out, x.shape[0], 4))
    _eval_taylor(breaks, coef, float(rate), n_out, out)
    return out
