"""Reference trajectories for the load-plate controllers, with the derivatives the NLC needs.

The NLC (Eq 19) needs x_d, x_d', x_d'' and x_d'''.  A drive file is known before it is played, so
the derivatives are computed offline: the drive samples are interpolated by a quintic spline
(C4-continuous, so the third derivative is continuous) and the spline and its derivatives are
sampled at the control rate.  The result has shape (4, 4, n): actuator, derivative order, sample.
"""

from __future__ import annotations

import numpy as np

from plant.drive import drive_peaks, quintic_taylor, sample_quintic
from plant.signals import SignalError

__all__ = ["reference_from_drive", "tanh_step", "step_reference", "reference_time_major", "control_samples", "check_drive_array", "sample_quintic", "quintic_taylor",
           "drive_peaks"]


def reference_time_major(drive: np.ndarray, fs: float, fs_ctrl: float) -> np.ndarray:
    """As :func:`reference_from_drive` but time-major, shape (n_ctrl, 4, 4), as the kernel reads it.

    The quintic interpolating spline is converted to its Taylor coefficients on each knot
    interval (six scipy evaluations at the knots) and evaluated at the control instants by a
    compiled Horner loop: a few ms per minute of drive.
    """
    drive = check_drive_array(drive)
    n = drive.shape[1]
    return sample_quintic(drive, fs, fs_ctrl, control_samples(n, fs, fs_ctrl))


def check_drive_array(drive: np.ndarray) -> np.ndarray:
    """``drive`` as a float array (4, n >= 6) of finite samples; SignalError otherwise."""
    drive = np.asarray(drive, float)
    if drive.ndim != 2 or drive.shape[0] != 4:
        raise SignalError(f"drive must have shape (4, n_samples), got {drive.shape}")
    n = drive.shape[1]
    if n < 6:
        raise SignalError(f"drive has {n} samples; at least 6 are needed for the quintic spline")
    if not np.all(np.isfinite(drive)):
        raise SignalError("drive holds NaN or Inf samples")
    return drive


def control_samples(n: int, fs: float, fs_ctrl: float) -> int:
    """Control samples t_k = k / fs_ctrl within the span [0, (n - 1) / fs] of ``n`` drive samples."""
    return int(np.floor((n - 1) / fs * fs_ctrl + 1e-9)) + 1


def reference_from_drive(drive: np.ndarray, fs: float, fs_ctrl: float) -> np.ndarray:
    """Load-plate references and derivatives at the control rate from drive samples.

    Parameters
    ----------
    drive : ndarray (4, n)
        Load-plate position commands x_d (m) at ``fs``.
    fs, fs_ctrl : float
        Drive sample rate and control rate (Hz).

    Returns
    -------
    ndarray (4, 4, n_ctrl)
        x_d, x_d', x_d'', x_d''' (m, m/s, m/s^2, m/s^3) at t_k = k / fs_ctrl for every t_k within
        the drive's span [0, (n - 1)/fs].
    """
    return reference_time_major(drive, fs, fs_ctrl).transpose(1, 2, 0)


def tanh_step(t: np.ndarray, amplitude: float, t0: float, T: float) -> np.ndarray:
    """Smooth step of Eq 28 and its first three derivatives, shape (4, len(t)).

    Read as ``x_d = X_d/2 * (1 + tanh((t - t0)/T))``: a step of height ``X_d`` (m) centred at
    ``t0`` (s) that starts and ends at rest; the literal ``X_d tanh(.)`` would go from -X_d to +X_d
    (a step of 2 X_d).  Peak velocity X_d/(2T), reached at t0.  See docs/model.md.
    """
    u = (np.asarray(t, float) - t0) / T
    tau = np.tanh(u)
    s = 1.0 - tau * tau
    half = 0.5 * amplitude
    return np.array([half * (1.0 + tau),
                     half / T * s,
                     half / T ** 2 * (-2.0 * s * tau),
                     amplitude / T ** 3 * s * (2.0 * tau * tau - s)])


def step_reference(n_ctrl: int, fs_ctrl: float, corner: int | None, amplitude: float = 0.08,
                   t0: float = 0.25, T: float = 0.05) -> np.ndarray:
    """(4, 4, n_ctrl) reference with the tanh step on actuator ``corner`` (0..3) and zero elsewhere.

    ``corner=None`` steps all four.  Defaults: the paper's 80 mm, T = 0.05 s step (Fig 5-6).
    """
    ref = np.zeros((4, 4, n_ctrl))
    step = tanh_step(np.arange(n_ctrl) / fs_ctrl, amplitude, t0, T)
    for j in range(4):
        if corner is None or j == corner:
            ref[j] = step
    return ref
