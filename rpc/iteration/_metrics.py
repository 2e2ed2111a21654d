"""Drive limits (checked before a drive is played) and the per-channel metrics of a response."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from plant.channels import CORNERS

from ..fatigue import damage_key, pseudo_damage

from ._lawsettings import DIVISION_FLOOR


__all__ = ["check_drive", "metrics", "trac", "rms_error_pct", "DAMAGE_EXPONENTS", "damage_exponents"]

DAMAGE_EXPONENTS = (3, 5, 8)


def check_drive(drive: np.ndarray, fs: float, half_stroke: float,
                limits: Mapping[str, float] | None = None, *, require_rest: bool = True,
                deliverable_velocity: Sequence[float] | None = None,
                plate_transfer: Any = None) -> dict[str, Any]:
    """The checks of a drive (4, n) before it is played, against ``limits`` (default
    :data:`LIMITS`, :func:`full_limits`):

    * peak |x_d| <= ``stroke_fraction`` x ``half_stroke``;
    * the plate's peak velocity (first difference x fs of the plate motion the drive asks for)
      <= ``velocity_margin`` x ``deliverable_velocity`` (m/s per corner: what the valve delivers
      at full current at the static load, :func:`innerloop.rig.deliverable_velocity`; default
      the shipped rig's).  The plate motion is the drive itself, or the drive through
      ``plate_transfer(f) -> (4, nf)`` x_p/x_d (:meth:`innerloop.Rig.plate_transfer`, PID + dp)
      when it is given and not None;
    * with ``command_limits`` on (an option, off by default): the command's peak velocity and
      acceleration against ``velocity_mps`` and ``acceleration_mps2``;
    * whether it starts and ends at rest (``at_rest``: |x|, |x'|, |x''| at the first and last
      sample against :data:`AT_REST`).

    ``ok`` is False when a check fails (the rest check only with ``require_rest``, the default);
    ``over`` names each failure: quantity, corner, value and limit."""
    from innerloop.rig import default_deliverable_velocity
    from plant.drive import drive_peaks

    from ._settings import full_limits
    from ._taper import at_rest

    L = full_limits(limits)
    pos, vel, acc = drive_peaks(drive, fs)
    vmax = np.asarray(default_deliverable_velocity() if deliverable_velocity is None
                      else deliverable_velocity, float) * np.ones(4)
    vlim = L["velocity_margin"] * vmax
    H = None if plate_transfer is None else plate_transfer(np.fft.rfftfreq(drive.shape[1], 1 / fs))
    if H is None:
        vplate = vel
    else:
        xp = np.fft.irfft(np.fft.rfft(drive, axis=1) * H, n=drive.shape[1], axis=1)
        vplate = drive_peaks(xp, fs)[1]
    command = bool(L["command_limits"])
    lim = {"position_m": L["stroke_fraction"] * half_stroke,
           "plate_velocity_mps": vlim.tolist(), "deliverable_velocity_mps": vmax.tolist(),
           "velocity_margin": L["velocity_margin"], "command_limits": command,
           "velocity_mps": L["velocity_mps"], "acceleration_mps2": L["acceleration_mps2"]}
    over = []
    for c, v in zip(CORNERS, pos):
        if v > lim["position_m"]:
            over.append(f"position {c} {v:.4g} > {lim['position_m']:.4g} m")
    for c, v, vl, vm in zip(CORNERS, vplate, vlim, vmax):
        if v > vl:
            over.append(f"plate velocity {c} {v:.4g} > {vl:.4g} m/s ({L['velocity_margin']:g} x "
                        f"{vm:.4g} m/s the valve can deliver at the static load)")
    if command:
        for key, val in (("velocity_mps", vel), ("acceleration_mps2", acc)):
            for c, v in zip(CORNERS, val):
                if v > lim[key]:
                    over.append(f"command {key.split('_')[0]} {c} {v:.4g} > {lim[key]:.4g} "
                                f"{key.split('_')[1]} (command_limits on)")
    rest = at_rest(drive, fs)
    if require_rest:
        over += rest["over"]
    return {"peak_position_m": pos.tolist(), "peak_velocity_mps": vel.tolist(),
            "peak_acceleration_mps2": acc.tolist(), "peak_plate_velocity_mps": np.asarray(vplate).tolist(),
            "limits": lim, "at_rest": rest,
            "ok": not over, "over": over}


def trac(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Time response assurance criterion per channel (row) of target ``x`` and response ``y``:
    ``|x.y|^2 / ((x.x)(y.y))`` in [0, 1]; 1 for identical or scaled signals, 0 for orthogonal
    ones (0 when either is zero)."""
    x, y = np.atleast_2d(np.asarray(x, float)), np.atleast_2d(np.asarray(y, float))
    num = np.sum(x * y, axis=-1) ** 2
    den = np.sum(x * x, axis=-1) * np.sum(y * y, axis=-1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)


def rms_error_pct(e: np.ndarray, target_rms: np.ndarray) -> np.ndarray:
    """Per-channel rms of the error ``e`` (o, n) as % of the target's rms (o,)."""
    return 100 * np.sqrt(np.mean(e ** 2, axis=1)) / np.maximum(target_rms, DIVISION_FLOOR)




def damage_exponents(extra: Sequence[float] = ()) -> tuple[float, ...]:
    """:data:`DAMAGE_EXPONENTS` and the exponents of ``extra`` not among them (an acceptance's
    damage windows, :meth:`rpc.iteration.AcceptCriteria.damage_exponents`), in that order."""
    return tuple(DAMAGE_EXPONENTS) + tuple(dict.fromkeys(float(m) for m in extra
                                                         if float(m) not in DAMAGE_EXPONENTS))


def _welch(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.signal import welch

    nper = min(x.shape[-1], int(4 * fs))
    return welch(x, fs=fs, nperseg=nper, axis=-1)


def metrics(y_band: np.ndarray, yt_band: np.ndarray, names: Sequence[str], fs: float,
            band: tuple[float, float], target_cache: dict[str, Any] | None = None,
            exponents: Sequence[float] = DAMAGE_EXPONENTS) -> dict[str, Any]:
    """Per-channel metrics of band-limited responses ``y_band`` (o, n) against the band-limited
    target ``yt_band`` (o, n), at ``fs`` Hz.

    rms error % of target rms (Eq 34 style), PSD error % (Euclidean norm over the band of the
    Welch PSD difference, relative to the target PSD's norm), peak error % (peak |y| minus peak
    |yt|, relative), pseudo-damage ratio achieved/target (rainflow, D = sum n S^m, m = 3, 5, 8
    and any other of ``exponents``: :func:`damage_exponents`; keys :func:`damage_key`),
    TRAC (:func:`trac`, 1 = the same waveform up to a scale).
    """
    tc = target_cache if target_cache is not None else {}
    exponents = tuple(exponents)
    if "rms" not in tc:
        tc["rms"] = np.sqrt(np.mean(yt_band ** 2, axis=1))
        f, p = _welch(yt_band, fs)
        tc["fmask"] = (f >= band[0]) & (f <= band[1])
        tc["psd"] = p[:, tc["fmask"]]
        tc["peak"] = np.max(np.abs(yt_band), axis=1)
    if tc.get("damage_m") != exponents:          # the target's pseudo-damage for these exponents
        tc["damage"] = np.array([pseudo_damage(row, exponents) for row in yt_band])
        tc["damage_m"] = exponents
    e = y_band - yt_band
    rms = rms_error_pct(e, tc["rms"])
    _, p = _welch(y_band, fs)
    p = p[:, tc["fmask"]]
    psd = 100 * np.linalg.norm(p - tc["psd"], axis=1) / np.maximum(np.linalg.norm(tc["psd"], axis=1), DIVISION_FLOOR)
    peak = 100 * (np.max(np.abs(y_band), axis=1) - tc["peak"]) / np.maximum(tc["peak"], DIVISION_FLOOR)
    dmg = np.array([pseudo_damage(row, exponents) for row in y_band]) / np.maximum(tc["damage"], DIVISION_FLOOR)
    tr = trac(yt_band, y_band)
    return {"error_pct": {n: float(v) for n, v in zip(names, rms)},
            "psd_error_pct": {n: float(v) for n, v in zip(names, psd)},
            "peak_error_pct": {n: float(v) for n, v in zip(names, peak)},
            "damage_ratio": {n: {damage_key(m): float(d[j]) for j, m in enumerate(exponents)}
                             for n, d in zip(names, dmg)},
            "trac": {n: float(v) for n, v in zip(names, tr)},
            "max_error_pct": float(np.max(rms)), "mean_error_pct": float(np.mean(rms))}
