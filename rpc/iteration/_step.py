"""One iteration step, the pieces of the engine (:mod:`rpc.iteration._engine`) that the
simulated and the external loop both drive: the problem fixed for a run (:class:`RunSetup`), the
limits and pre-play check of a drive before it is played (:func:`check_next`, with the law's
limit retreat: :func:`check_retreating`) and, given the drive played and its measured response,
the metrics, the record and the law's next drive (:func:`measure_step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plant.channels import CORNERS, drive_channels
from plant.signals import TimeHistory, resample_history

from ._lawsettings import DEFAULT, LawSettings
from ._metrics import DAMAGE_EXPONENTS, check_drive, damage_exponents, metrics, rms_error_pct
from ._preplay import abort_levels_for, played_peaks, predict
from ._progress import law_note
from ._records import IterationRecord
from ._settings import FS, IterationSettings
from ._taper import band_record
from .laws import LAWS, Played
from .models import plate_records

__all__ = ["RunSetup", "StepOutcome", "setup_run", "check_next", "check_retreating", "measure_step",
           "drive_history", "played_drive", "keeps_result", "result_iteration"]


@dataclass
class RunSetup:
    """What is fixed for a run: settings, the prepared target and its spectra, the limits."""

    cfg: IterationSettings
    controller: str
    target: TimeHistory                 # prepared (FS, chosen channels), the test part's target
    half_stroke: float
    rated_current: float
    fs: float
    n: int
    f: np.ndarray
    inb: np.ndarray
    Yt: np.ndarray
    yt_band: np.ndarray                 # band-limited target on the test part
    deliverable_velocity: np.ndarray | None = None   # m/s per corner, the valve at the static load
    rated_force: float | None = None    # N: p_s x A (the actuator file)
    plate_transfer: Any = None          # f -> (4, nf) x_p/x_d of the inner loop, or None (plate = drive)
    pad: int = 0                        # lead-in = lead-out samples (taper_s * fs)
    window: np.ndarray | None = None    # the taper of every drive and of the target (None: off)
    abort: Any = None                   # innerloop.AbortLevels the rig watches (rpc.iteration._preplay)
    tcache: dict[str, Any] = field(default_factory=dict)
    law_cfg: LawSettings = DEFAULT      # the laws' numbers (rpc.iteration.LawSettings)

    @property
    def test(self) -> slice:
        """The test part of the record (the target's span): the samples the metrics use."""
        return slice(self.pad, self.pad + self.target.n_samples)

    @property
    def error_window_s(self) -> list[float]:
        """The test part in s from the first sample of the drive played."""
        return [self.pad / self.fs, (self.pad + self.target.n_samples) / self.fs]

    @property
    def chans(self) -> tuple[str, ...]:
        return tuple(self.target.names)

    @property
    def law_class(self):
        return LAWS[self.cfg.method]

    def settings_record(self) -> dict[str, Any]:
        """The run file's ``settings`` (what a resumed run must match)."""
        cfg = self.cfg
        return {"method": cfg.method, "controller": self.controller, "gain": cfg.gain,
                "tol_pct": cfg.tol_pct, "band_hz": list(cfg.band), "channels": list(self.chans),
                "weights": list(cfg.weights), "n_samples": int(self.n), "fs": self.fs,
                "limits": cfg.limits, "half_stroke_m": float(self.half_stroke),
                "rated_current_a": float(self.rated_current), "taper_s": cfg.taper_s,
                "error_window_s": self.error_window_s, "safety": cfg.safety.to_dict(),
                "abort_levels": None if self.abort is None else self.abort.to_dict(),
                **({"accept": cfg.accept.to_dict()} if cfg.accept else {})}


@dataclass(frozen=True)
class StepOutcome:
    """What one played drive gave: its record, the law's next drive, the response kept when the
    drive is accepted, the progress line and, when the run must stop, why."""

    record: IterationRecord
    U_next: np.ndarray
    accepted: bool
    response: TimeHistory
    line: str
    current_message: str = ""
    converged: bool = False


def setup_run(target: TimeHistory, cfg: IterationSettings, controller: str, half_stroke: float,
              rated_current: float, rig: Any = None) -> RunSetup:
    """The run's fixed problem for a prepared target (see :func:`prepare_target`); the physical
    limits (deliverable velocity per corner, rated force) are ``rig``'s (an
    :class:`innerloop.Rig`), or the shipped rig's when it is None."""
    from innerloop.rig import default_deliverable_velocity, rated_force

    if rig is None:
        from plant.parameters import default_actuator

        vmax, fmax, transfer = default_deliverable_velocity(), rated_force(default_actuator()), None
    else:
        vmax, fmax, transfer = rig.deliverable_velocity(), rated_force(rig.actuator), rig.plate_transfer
    fs = FS
    pad = int(round(cfg.taper_s * fs))
    # a fast FFT length (rest added after the lead-out) if need be: record_length
    n, window, f, inb, Yt, yt_rec = band_record(target.data, fs, cfg.band, pad)
    yt_band = yt_rec[:, pad:pad + target.n_samples]
    run = RunSetup(cfg=cfg, controller=controller, target=target, half_stroke=float(half_stroke),
                   rated_current=float(rated_current), fs=fs, n=n, f=f, inb=inb, Yt=Yt,
                   yt_band=yt_band, deliverable_velocity=np.asarray(vmax, float),
                   rated_force=float(fmax), plate_transfer=transfer, pad=pad, window=window)
    run.abort = abort_levels_for(run)
    return run


def played_drive(run: RunSetup, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The drive played for the law's spectrum ``U``: in time, tapered (``run.window``), and its
    spectrum (``U`` itself when the taper is off)."""
    u = np.fft.irfft(U, n=run.n, axis=1)
    if run.window is None:
        return u, U
    u = u * run.window[None, :]
    return u, np.fft.rfft(u, axis=1)


def drive_history(run: RunSetup, u: np.ndarray) -> TimeHistory:
    """The four drives (m) as a time history at the run's rate."""
    return TimeHistory(u, run.fs, drive_channels(), ("m",) * 4)


def check_next(run: RunSetup, U: np.ndarray, k: int, law=None,
               base: tuple[TimeHistory, TimeHistory] | None = None) -> tuple[np.ndarray, dict[str, Any], str]:
    """Drive ``k`` (the law's spectrum ``U``, tapered: :func:`played_drive`) in time and its limits
    and at-rest check; the message is empty when the drive may be played, else it names the limit
    (the drive is then neither played nor written).  With the taper off (``taper_s = 0``) the
    at-rest check is reported in ``chk['at_rest']`` but does not stop the run.  With ``law``,
    the response predicted by its model (``law.predict`` when the law has one of its own, kept as
    ``chk['law_prediction']`` for the law's update; else ``law.H``) beside the target's
    (``chk['preplay']``, :func:`rpc.iteration._preplay.predict`; ``base`` the best drive played
    and its response, when there is one), which may refuse the drive too."""
    u, Up = played_drive(run, U)
    chk = check_drive(u, run.fs, run.half_stroke, run.cfg.limits, require_rest=run.window is not None,
                      deliverable_velocity=run.deliverable_velocity, plate_transfer=run.plate_transfer)
    msg = "" if chk["ok"] else f"iteration {k}: drive not played, over the limit: " + "; ".join(chk["over"])
    if law is not None:
        own = law.predict(Up)               # the law's own model, if it has one
        chk["law_prediction"] = own
        chk["preplay"], refused = predict(run, law.H, Up, k, base, own)
        msg = msg or refused
    return u, chk, msg


def check_retreating(run: RunSetup, U: np.ndarray, k: int, law, base, say) -> tuple[np.ndarray, np.ndarray, dict[str, Any], str]:
    """:func:`check_next`, and while the drive is over a limit and the law can shorten its step
    (the improved law's ``retreat``: the step halved from the same base), at most
    ``run.law_cfg.limit_retreats`` times, the shorter drive checked again; ``say`` gets a line for each.
    Returns the law's spectrum of the drive to play (or to refuse), the drive, its check and
    the refusal message (empty when it may be played).  A target that needs a drive at a
    limit lets the iteration stop short of it rather than at its first step (the measured
    profile at 55 mph, ideal rig, PID + dp: the second drive was 0.07 % over the rear plates'
    deliverable velocity)."""
    u, chk, over = check_next(run, U, k, law, base)
    for _ in range(run.law_cfg.limit_retreats):
        U_short = law.retreat() if over else None
        if U_short is None:
            break
        say(f"{over}; the step halved to {law.step:.3g}, checked again")
        U = U_short
        u, chk, over = check_next(run, U, k, law, base)
    return U, u, chk, over


def measure_step(run: RunSetup, law, k: int, U: np.ndarray, chk: dict[str, Any],
                 out: TimeHistory) -> StepOutcome:
    """Iteration ``k`` played drive ``U`` (the law's spectrum; the drive played is its taper,
    :func:`played_drive`; checked: ``chk``) and measured ``out`` (any rate; the run's channels,
    at least; ``meta['max_current_a']`` is used when present): metrics on the test part, the
    record, and the law's next drive."""
    fs, n, chans, inb = run.fs, run.n, run.chans, run.inb
    _, U = played_drive(run, U)
    lims, rated_current = run.cfg.limits, run.rated_current
    if out.fs != fs:
        out = resample_history(out, fs)
    y = out.select(chans).data
    if y.shape[1] < n:
        y = np.hstack([y, np.repeat(y[:, -1:], n - y.shape[1], axis=1)])
    y = y[:, :n]
    imax = out.meta.get("max_current_a")
    Y = np.fft.rfft(y, axis=1)
    Y[:, ~inb] = 0
    E = run.Yt - Y          # over the whole record: the target's tapered pads count like its span
    y_band = np.fft.irfft(Y, n=n, axis=1)
    acc = run.cfg.accept
    m = metrics(y_band[:, run.test], run.yt_band, chans, fs, run.cfg.band, run.tcache,
                damage_exponents(acc.damage_exponents()) if acc else DAMAGE_EXPONENTS)
    peaks = played_peaks(chk.get("preplay"), y_band[:, run.test], chans)
    del y_band                  # a long record's copy, not kept while the law makes its step
    lc = run.law_cfg
    saturated = bool(imax is not None and max(imax) >= lc.saturation_fraction * rated_current)
    cur_ok = imax is None or max(imax) <= lims["current_fraction"] * rated_current * (1 + lc.limit_slack)
    fmax = out.meta.get("max_force_n")
    f_lim = lims["force_fraction"] * run.rated_force if run.rated_force else None
    force_ok = fmax is None or f_lim is None or max(fmax) <= f_lim * (1 + lc.limit_slack)
    step = float(law.step)
    plates = plate_records(out, n) if law.wants_plates else None     # the physical model's input
    nxt = law.update(Played(k, U, Y, E, m["mean_error_pct"], plates, chk.get("law_prediction")))
    record = IterationRecord(
        iteration=k, **m, step=step, accepted=nxt.accepted,
        limits={kk: chk[kk] for kk in ("peak_position_m", "peak_velocity_mps", "peak_acceleration_mps2",
                                        "peak_plate_velocity_mps")},
        max_current_a=None if imax is None else [float(v) for v in imax],
        current_saturated=saturated, step_next=nxt.step_next,
        max_force_n=None if fmax is None else [float(v) for v in fmax],
        preplay=peaks,
        predicted_error_pct=_predicted(run, nxt.Y_pred), line_gain_next=nxt.line_gain_next,
        model_next=nxt.model, acceptance=acc.evaluate(m, chans) if acc else None)
    line = " ".join(f"{c}={v:.2f}%" for c, v in m["error_pct"].items())
    if imax is not None:
        line += f" max|i| {max(imax) * 1e3:.2f} mA" + (" (saturated)" if saturated else "")
    if record.predicted_error_pct:
        line += f" (model predicted max {max(record.predicted_error_pct.values()):.2f}%"
        line += ")" if nxt.line_gain_next is None else f"; next line gain {nxt.line_gain_next:.2f})"
    line = f"iteration {k}: {line}{law_note(nxt.report)}"
    if record.acceptance:
        line += "; accept: " + ", ".join(f"{n} {'ok' if a['holds'] else 'NO'}" for n, a in record.acceptance.items())
    msgs = []
    if not cur_ok:
        j = int(np.argmax(imax))
        msgs.append(f"iteration {k}: valve current {imax[j] * 1e3:.2f} mA at {CORNERS[j]}"
                    f"{_at(out, 'max_current_time_s', j)} reached the rated {rated_current * 1e3:g} mA "
                    f"(saturated); stopped")
    if not force_ok:
        j = int(np.argmax(fmax))
        msgs.append(f"iteration {k}: actuator force {fmax[j] / 1e3:.1f} kN at {CORNERS[j]}"
                    f"{_at(out, 'max_force_time_s', j)} beyond the rated "
                    f"{lims['force_fraction']:g} x {run.rated_force / 1e3:.1f} kN; stopped")
    cur_msg = "; ".join(msgs)
    return StepOutcome(record=record, U_next=nxt.U_next, accepted=nxt.accepted,
                       response=TimeHistory(y, fs, chans, run.target.units), line=line,
                       current_message=cur_msg,
                       converged=bool(cur_ok and force_ok and (
                           all(a["holds"] for a in record.acceptance.values()) if acc
                           else m["max_error_pct"] <= run.cfg.tol_pct)))


def _predicted(run: RunSetup, Y_pred: np.ndarray | None) -> dict[str, float] | None:
    """The rms error % (test part, band) of the response the law's model predicted, per
    channel, measured like ``error_pct``; None when the law made no prediction."""
    if Y_pred is None:
        return None
    Y = np.array(Y_pred, copy=True)
    Y[:, ~run.inb] = 0
    y = np.fft.irfft(Y, n=run.n, axis=1)[:, run.test]
    pct = rms_error_pct(y - run.yt_band, run.tcache["rms"])
    return {c: float(v) for c, v in zip(run.chans, pct)}


def _at(out: TimeHistory, key: str, j: int) -> str:
    """`` at t = ... s`` from ``out.meta[key][j]`` when the simulator gave it, else empty."""
    t = out.meta.get(key)
    return "" if t is None else f" at t = {float(t[j]):.4f} s"


def result_iteration(records, method: str) -> int | None:
    """The iteration whose drive is the run's result, None if none: classic, the last drive
    accepted (every one is); improved, the accepted drive of least mean error, the later of
    equals (the law may accept a drive a little worse than its best, the rig's drift, as the
    base of its next step; the result stays the best)."""
    it, least = None, math.inf
    for r in records:
        if r.accepted and (method != "improved" or r.mean_error_pct <= least):
            it, least = r.iteration, min(least, r.mean_error_pct)
    return it


def keeps_result(records, method: str) -> bool:
    """Whether the drive of the last of ``records`` becomes the run's result
    (:func:`result_iteration`; classic: every drive played)."""
    return method != "improved" or result_iteration(records, method) == records[-1].iteration
