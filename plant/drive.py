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

__all__ = ["quintic_taylor", "sample_quintic", "sample_taylor", "sample_quintic_window", "drive_peaks", "ramp_to_rest",
           "SPLINE_CONTEXT"]

#: Input samples of context each side of a window's local quintic spline
#: (:func:`sample_quintic_window`): the interpolating spline's dependence on a sample decays by
#: ~0.43 per knot, 0.43**128 ~ 1e-47.
SPLINE_CONTEXT = 128


@njit(cache=True)
def _eval_taylor(breaks, coef, fs_ctrl, n_ctrl, out, k0=0):
    """Evaluate piecewise quintics and three derivatives at t_k = (k0 + k)/fs_ctrl.

    ``coef[i, c, m]`` = f_c^(m)(breaks[i]) / m! on interval i; writes ``out[k, c, order]``.
    """
    n_int = coef.shape[0]
    i = 0
    for k in range(n_ctrl):
        t = (k0 + k) / fs_ctrl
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


#: Degree of the drive's spline, and the points :func:`_bspline_taylor` evaluates side by side.
_K = 5
_LANES = 4


@njit(cache=True)
def _find_intervals(t, k, x):
    """scipy's ``_find_interval`` (extrapolating) for each point of ``x`` in turn, each search
    starting from the previous point's interval: ``t[i] <= x < t[i + 1]`` (-1 for NaN)."""
    nb = t.shape[0] - k - 1
    out = np.empty(x.shape[0], np.int64)
    interval = k
    for ip in range(x.shape[0]):
        xv = x[ip]
        if xv != xv:
            interval = -1
            out[ip] = -1
            continue
        ell = interval if (k < interval and interval < nb) else k
        while xv < t[ell] and ell != k:
            ell -= 1
        ell += 1
        while xv >= t[ell] and ell != nb:
            ell += 1
        interval = ell - 1
        out[ip] = interval
    return out


@njit(cache=True)
def _bspline_taylor(t, c, x, out):
    """Values and derivatives 0 .. 5 of the quintic B-spline (knots ``t``, coefficients ``c``
    (n, n_ch), extrapolating) at the points ``x``, each divided by the order's factorial:
    ``out[i, ch, m] = f_ch^(m)(x[i]) / m!`` (n_x, n_ch, 6).

    The operations of ``scipy.interpolate.BSpline.__call__(x, nu=m)`` (``_find_interval``, the
    recursions of ``_deBoor_D`` and the sum over the six non-zero B-splines, in their order), so
    the same numbers bit for bit (tests/test_drive_spline.py): the de Boor iterations that every
    order shares are made once, and ``_LANES`` points side by side, whose independent chains of
    divisions then overlap (2.5x faster than six calls of scipy's).  NaN at a NaN point."""
    iv = _find_intervals(t, _K, x)
    n_x, n_ch = x.shape[0], c.shape[1]
    hs = np.empty((_K + 1, _K + 1, _LANES))   # B-splines of degree j: hs[j, :j + 1, lane]
    h = np.empty((_K + 1, _LANES))
    xv = np.empty(_LANES)
    ell = np.empty(_LANES, np.int64)
    for p0 in range(0, n_x, _LANES):
        nl = min(_LANES, n_x - p0)
        for lane in range(_LANES):
            q = p0 + lane if lane < nl else p0
            xv[lane] = x[q]
            ell[lane] = iv[q] if iv[q] >= 0 else _K
        for lane in range(_LANES):             # the standard iterations, shared by every order
            hs[0, 0, lane] = 1.0
        for j in range(1, _K + 1):
            for lane in range(_LANES):
                saved = 0.0
                for n in range(1, j + 1):
                    xb = t[ell[lane] + n]
                    xa = t[ell[lane] + n - j]
                    w = hs[j - 1, n - 1, lane] / (xb - xa)
                    if xb == xa:
                        hs[j, n - 1, lane] = saved
                        saved = 0.0
                    else:
                        hs[j, n - 1, lane] = saved + w * (xb - xv[lane])
                        saved = w * (xv[lane] - xa)
                hs[j, j, lane] = saved
        fact = 1.0
        for m in range(_K + 1):
            if m > 1:
                fact *= m
            for lane in range(_LANES):             # order m: K - m standard, m derivative ones
                for a in range(_K - m + 1):
                    h[a, lane] = hs[_K - m, a, lane]
            for j in range(_K - m + 1, _K + 1):
                for lane in range(_LANES):
                    saved = 0.0
                    for n in range(1, j + 1):
                        xb = t[ell[lane] + n]
                        xa = t[ell[lane] + n - j]
                        w = j * h[n - 1, lane] / (xb - xa)
                        if xb == xa:
                            h[n - 1, lane] = saved
                            saved = 0.0
                        else:
                            h[n - 1, lane] = saved - w
                            saved = w
                    h[j, lane] = saved
            for lane in range(nl):
                e = ell[lane]
                for jp in range(n_ch):
                    if iv[p0 + lane] < 0:
                        out[p0 + lane, jp, m] = np.nan
                        continue
                    acc = 0.0
                    for a in range(_K + 1):
                        acc += c[e + a - _K, jp] * h[a, lane]
                    out[p0 + lane, jp, m] = acc / fact


@njit(cache=True)
def _collocation_bands(t, x, ab):
    """The quintic interpolation's collocation matrix in LAPACK's band storage, as scipy's
    ``_dierckx._coloc`` fills it for ``make_interp_spline`` (kl = ku = 5, no derivative
    conditions): row ``j`` of the full matrix holds the six non-zero B-splines at ``x[j]``
    (``_deBoor_D`` of order 0, the same operations), stored at
    ``ab[2 kl + ku ... ]`` = ``ab[kl + ku + j - col, col]``; ``ab`` (3 kl + 1, n) zeros on entry."""
    iv = _find_intervals(t, _K, x)
    h = np.empty(_K + 1)
    for j in range(x.shape[0]):
        ell = iv[j]
        xv = x[j]
        h[0] = 1.0
        for d in range(1, _K + 1):
            saved = 0.0
            for n in range(1, d + 1):
                xb = t[ell + n]
                xa = t[ell + n - d]
                if xb == xa:
                    h[n - 1] = saved
                    saved = 0.0
                    continue
                w = h[n - 1] / (xb - xa)
                h[n - 1] = saved + w * (xb - xv)
                saved = w * (xv - xa)
            h[d] = saved
        for a in range(_K + 1):
            col = ell - _K + a
            ab[2 * _K + j - col, col] = h[a]


def _quintic_interpolant(data: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Knots ``t`` and coefficients ``c`` (n, n_ch) of ``scipy.interpolate.make_interp_spline(
    np.arange(n) / fs, data, k=5, axis=1)``: its steps for this case (not-a-knot knots, the
    banded collocation system, LAPACK's ``gbsv``), the collocation matrix compiled
    (:func:`_collocation_bands`) and the checks the drive has passed already left out; the same
    numbers bit for bit (tests/test_drive_spline.py), in half the time."""
    from scipy.linalg import LinAlgError, get_lapack_funcs

    n = data.shape[1]
    if n < _K + 1:          # too short for the spline: scipy's own error
        from scipy.interpolate import make_interp_spline

        spline = make_interp_spline(np.arange(n) / fs, data, k=_K, axis=1)
        return spline.t, np.ascontiguousarray(spline.c.reshape(spline.c.shape[0], -1))
    x = np.arange(n) / fs
    t = np.r_[(x[0],) * (_K + 1), x[(_K + 1) // 2:-((_K + 1) // 2)], (x[-1],) * (_K + 1)]
    ab = np.zeros((3 * _K + 1, n), order="F")
    _collocation_bands(t, x, ab)
    rhs = np.array(data.T, dtype=float)                  # (n, n_ch), a copy for gbsv
    if not np.isfinite(rhs).all():
        raise ValueError("Array must not contain infs or nans.")     # scipy's check and words
    gbsv, = get_lapack_funcs(("gbsv",), (ab, rhs))
    _, _, c, info = gbsv(_K, _K, ab, rhs, overwrite_ab=True, overwrite_b=True)
    if info > 0:
        raise LinAlgError("Colocation matrix is singular.")
    if info < 0:
        raise ValueError(f"illegal value in {-info}-th argument of internal gbsv")
    return t, np.ascontiguousarray(c.reshape(n, -1))


def quintic_taylor(data: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Quintic interpolating spline of ``data`` (n_ch, n) sampled at ``fs``, as Taylor pieces.

    Returns ``(breaks, coef)``: knot positions (s) and ``coef[i, c, m] = f_c^(m)(breaks[i])/m!``
    The spline is ``scipy.interpolate.make_interp_spline(t, data, k=5, axis=1)``'s
    (:func:`_quintic_interpolant`), its derivatives at the knots ``spline(breaks[:-1], nu=m) / m!``
    (:func:`_bspline_taylor`, in one pass instead of six): scipy's numbers, bit for bit.
    """
    t, c = _quintic_interpolant(data, fs)
    breaks = np.unique(t[5:-5])                          # interior knots incl. the end points
    left = breaks[:-1]
    coef = np.empty((left.size, data.shape[0], 6))
    _bspline_taylor(t, c, np.ascontiguousarray(left), coef)
    return breaks, coef


def sample_quintic(data: np.ndarray, fs: float, rate: float, n_out: int) -> np.ndarray:
    """Values and first three derivatives of the quintic spline of ``data`` at t = k/rate.

    Returns (n_out, n_ch, 4), time-major.
    """
    breaks, coef = quintic_taylor(data, fs)
    out = np.empty((n_out, data.shape[0], 4))
    _eval_taylor(breaks, coef, float(rate), n_out, out)
    return out


def sample_taylor(breaks: np.ndarray, coef: np.ndarray, rate: float, k0: int, n_out: int) -> np.ndarray:
    """Taylor pieces (:func:`quintic_taylor`) and three derivatives at t = k/rate for k in
    [k0, k0 + n_out): (n_out, n_ch, 4), time-major; the same numbers as rows k0... of
    :func:`sample_quintic` on the same pieces."""
    out = np.empty((n_out, coef.shape[1], 4))
    _eval_taylor(breaks, coef, float(rate), n_out, out, k0)
    return out


def sample_quintic_window(data: np.ndarray, fs: float, rate: float, m0: int, n_out: int,
                          context: int = SPLINE_CONTEXT) -> np.ndarray:
    """:func:`sample_quintic` at t = k/rate for k in [m0, m0 + n_out) only, at memory bounded by
    the window: the spline is built over the input samples the window spans plus ``context``
    samples each side (equal to the whole record's spline up to rounding; when the window's
    inputs reach both ends of the record it *is* the whole record's spline, and the result is
    :func:`sample_quintic`'s bit for bit).  Returns (n_out, n_ch, 4), time-major."""
    n_in = data.shape[1]
    i_lo = max(0, int(np.floor(m0 / rate * fs)) - context)
    i_hi = min(n_in, int(np.ceil((m0 + n_out - 1) / rate * fs)) + 1 + context)
    breaks, coef = quintic_taylor(np.ascontiguousarray(data[:, i_lo:i_hi]), fs)
    shift = i_lo / fs - m0 / rate          # local spline time 0 is input sample i_lo
    out = np.empty((n_out, data.shape[0], 4))
    _eval_taylor(breaks + shift if shift != 0.0 else breaks, coef, float(rate), n_out, out)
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
