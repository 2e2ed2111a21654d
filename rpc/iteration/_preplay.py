"""Checks before and while a drive plays (issue 15): the predicted response beside the target,
a pre-play refusal, and the abort levels the rig watches.

Before a drive is played its response is predicted on the record's lines: by the law's own model
when it has one (the improved law's physical model of the specimen or its grey-box,
:meth:`rpc.iteration.ImprovedLaw.predict`, from the best drive played: ``basis`` "played + law
model step"; the same prediction is handed to the law's update with the played drive), else by
the FRF: ``Y_pred = H U`` for the first drive (:func:`rpc.iteration._lines.apply_lines`, ``U`` the
spectrum of the tapered drive played), later ``Y_pred = Y_best + H (U - U_best)`` from the best
drive played and its measured response.  Back to time, band-limited like the target, its peak and
rms per channel on the test part stand beside the band-limited target's (and ``H U`` alone's
peak, ``frf_peak``, the FRF's own figure).  A drive whose predicted peak on some channel exceeds
``preplay_factor`` x the target's peak, or that channel's abort level, is refused before it is
played (the message names channel, predicted value and limit).

While a drive plays the rig checks :class:`innerloop.AbortLevels` at every control sample
(:meth:`innerloop.Rig.simulate`): by default ``abort_factor`` x the target's peak on each
response channel the iteration uses (the target at 1024 Hz, whole band), explicit levels on any
rig channel (``abort_levels``), and ``servo_error_m`` on ``|x_d - x_p|`` of every actuator.  A
response that comes back from a rig that does not check (a custom ``simulate``, a lab's file) is
checked afterwards (:meth:`innerloop.AbortLevels.first_exceedance`).

Not part of what a resumed run must match: levels may be changed for ``--resume`` (e.g. to
replay a drive after an abort).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from innerloop.abort import AbortLevels

from ._lines import apply_lines
from ._settings import ABORT_FACTOR, PREPLAY_FACTOR, SERVO_ERROR_M, PlaySafety

__all__ = ["PlaySafety", "PREPLAY_FACTOR", "ABORT_FACTOR", "SERVO_ERROR_M", "abort_levels_for",
           "predict", "preplay_line", "played_peaks", "check_recorded", "aborted_run", "predict_drive", "band_peaks"]

def abort_levels_for(run: Any) -> AbortLevels:
    """The abort levels of a run (:class:`rpc.iteration._step.RunSetup`): the factor's level on
    each response channel (x max |target|), replaced by the explicit ones, and the servo error."""
    s = run.cfg.safety
    levels: dict[str, float] = {}
    if s.abort_factor is not None:
        peaks = np.max(np.abs(run.target.data), axis=1)
        levels = {c: float(s.abort_factor * p) for c, p in zip(run.chans, peaks) if p > 0}
    levels.update(s.abort_levels)
    return AbortLevels(levels, s.servo_error_m, ramp_s=s.ramp_s)


def predict(run: Any, H: np.ndarray, U_played: np.ndarray, k: int,
            base: tuple[Any, Any] | None = None,
            Y_model: np.ndarray | None = None) -> tuple[dict[str, Any], str]:
    """The predicted response of a drive (spectrum ``U_played`` of the tapered drive, (4, f)) with
    the model ``H`` (o, 4, f) on the record's lines, beside the target, and the refusal message
    (empty when the drive may be played).

    ``base`` = (drive, response) of a drive already played (the iteration's best, time
    histories at the run's rate and length): the prediction is then that response plus the
    model's answer to the change, ``Y_pred = Y_base + H (U - U_base)`` (the model is only asked
    for the step, not for the whole response); without it ``Y_pred = H U``.

    Returns ``{"basis", "predicted_peak", "predicted_rms", "frf_peak", "target_peak",
    "target_rms"}`` (channel -> value in the channel's unit, band-limited, on the test part;
    ``frf_peak`` the peak of ``H U`` alone; ``basis`` "frf" or "played + frf step") and the
    message.  ``Y_model`` (o, f): the law's own prediction of the response (a law with a model of
    its own, :meth:`rpc.iteration.ImprovedLaw.predict`, from the best drive played), used instead
    (``basis`` "played + law model step")."""
    Yf = apply_lines(H, U_played)
    Yp = Yf
    if Y_model is not None:
        Yp = np.array(Y_model, copy=True)
        Yp[:, ~run.inb] = 0
    elif base is not None:
        Ub = np.fft.rfft(base[0].data[:, :run.n], axis=1)
        Yb = np.fft.rfft(base[1].select(run.chans).data[:, :run.n], axis=1)
        Yb[:, ~run.inb] = 0
        Yp = Yb + apply_lines(H, U_played - Ub)
    y = np.fft.irfft(Yp, n=run.n, axis=1)[:, run.test]
    yf = np.fft.irfft(Yf, n=run.n, axis=1)[:, run.test] if (base is not None or Y_model is not None) else y
    yt = run.yt_band
    pk, rms = np.max(np.abs(y), axis=1), np.sqrt(np.mean(y ** 2, axis=1))
    tpk, trms = np.max(np.abs(yt), axis=1), np.sqrt(np.mean(yt ** 2, axis=1))
    chans, units = run.chans, run.target.units
    basis = ("played + law model step" if Y_model is not None else "frf" if base is None
             else "played + frf step")
    rec = {"basis": basis,
           "predicted_peak": dict(zip(chans, pk.tolist())), "predicted_rms": dict(zip(chans, rms.tolist())),
           "frf_peak": dict(zip(chans, np.max(np.abs(yf), axis=1).tolist())),
           "target_peak": dict(zip(chans, tpk.tolist())), "target_rms": dict(zip(chans, trms.tolist()))}
    s = run.cfg.safety
    levels = run.abort
    over = []
    for c, u, p, t in zip(chans, units, pk, tpk):
        if s.preplay_factor is not None and p > s.preplay_factor * t:
            over.append(f"{c} predicted peak {p:.4g} {u} > {s.preplay_factor:g} x target peak "
                        f"{t:.4g} {u} = {s.preplay_factor * t:.4g} {u}")
        elif levels is not None and c in levels.responses and p > levels.responses[c]:
            over.append(f"{c} predicted peak {p:.4g} {u} > abort level {levels.responses[c]:.4g} {u}")
    msg = f"iteration {k}: drive not played, predicted response over the limit: " + "; ".join(over) \
        if over else ""
    return rec, msg


def played_peaks(rec: Mapping[str, Any] | None, y_test: np.ndarray, chans) -> dict[str, Any] | None:
    """``rec`` (:func:`predict`) with the played band-limited response's peak and rms added."""
    if rec is None:
        return None
    return {**rec, "played_peak": dict(zip(chans, np.max(np.abs(y_test), axis=1).tolist())),
            "played_rms": dict(zip(chans, np.sqrt(np.mean(y_test ** 2, axis=1)).tolist()))}


def preplay_line(k: int, rec: Mapping[str, Any] | None) -> str:
    """The progress line before drive ``k`` plays: predicted / target peak per channel."""
    if not rec:
        return ""
    parts = " ".join(f"{c}={rec['predicted_peak'][c]:.3g}/{rec['target_peak'][c]:.3g}"
                     for c in rec["predicted_peak"])
    return f"iteration {k}: predicted/target peak {parts}"


def check_recorded(run: Any, out: Any) -> None:
    """Check a response recorded by a rig that did not watch the levels (a custom ``simulate``,
    a lab's response file) against ``run.abort``; raise :class:`innerloop.RigAbortError` (its
    ``partial`` the response) at the first sample that leaves one."""
    from innerloop import RigAbortError

    ex = run.abort.first_exceedance(out) if run.abort else None
    if ex is not None:
        raise RigAbortError(ex["message"] + " (in the recorded response)", out, channel=ex["channel"],
                            value=ex["value"], level=ex["level"], time=ex["time_s"], unit=ex["unit"])


def aborted_run(run: Any, k: int, drive: Any, exc: Any) -> tuple[dict[str, Any], dict[str, Any], str]:
    """What an abort of drive ``k`` leaves: the record (channel, value, level, unit, time_s,
    iteration, and for the simulated rig the plates' final position and velocity), the signals
    kept in the run file (``drive_aborted``: the command played, the ramp-down included;
    ``response_aborted``: the chosen channels and the plate positions, at the run's rate) and the
    message."""
    from innerloop import PlayedDrive, RigResult
    from plant.channels import PLATE_CHANNELS, RIG_CHANNELS
    from plant.signals import resample_history

    rec = {**exc.record(), "iteration": int(k)}
    part = exc.partial
    kept = list(run.chans) + [c for c in PLATE_CHANNELS if c not in run.chans]
    if isinstance(part, RigResult):
        o = part.outputs
        rec["final_plate_pos_m"] = [float(o[c][-1]) for c in PLATE_CHANNELS]
        rec["final_plate_vel_m_s"] = [float(o[c.replace("_pos", "_vel")][-1]) for c in PLATE_CHANNELS]
        rec["recorded_s"] = o.duration
        signals = {"drive_aborted": resample_history(part.reference, run.fs),
                   "response_aborted": part.responses(kept, run.fs)}
    elif isinstance(part, PlayedDrive):      # the rig played in segments (rig_simulator)
        last = dict(zip(RIG_CHANNELS, part.last_outputs))
        rec["final_plate_pos_m"] = [float(last[c]) for c in PLATE_CHANNELS]
        rec["final_plate_vel_m_s"] = [float(last[c.replace("_pos", "_vel")]) for c in PLATE_CHANNELS]
        rec["recorded_s"] = part.recorded_s
        signals = {"drive_aborted": part.reference, "response_aborted": part.responses.select(kept)}
    else:
        signals = {"drive_aborted": drive, "response_aborted": part.select(run.chans)}
    done = f"iterations 1-{k - 1} kept" if k > 1 else "no iteration completed"
    return rec, signals, f"iteration {k}: {exc}; the run stops ({done})"


def predict_drive(frf: Any, drive: Any) -> dict[str, Any]:
    """The response of the FRF's outputs to a drive file (``rpc play --frf``): ``H U`` on the
    drive's own record (lines inside the FRF's frequency range; the record is taken as periodic,
    which a drive at rest at both ends is), back to time.  Returns ``{"band_hz",
    "predicted_peak", "predicted_rms"}`` (output channel -> value in its unit)."""
    from ._lines import check_frf, interp_lines

    f_lo, f_hi = float(frf.freq[0]), float(frf.freq[-1])
    check_frf(frf, tuple(frf.output_names), (f_lo, f_hi))
    n = drive.n_samples
    f = np.fft.rfftfreq(n, 1 / drive.fs)
    inb = (f >= f_lo) & (f <= f_hi)
    H = interp_lines(np.asarray(frf.freq), np.asarray(frf.H), f, inb)
    y = np.fft.irfft(apply_lines(H, np.fft.rfft(drive.data, axis=1)), n=n, axis=1)
    names = tuple(frf.output_names)
    return {"band_hz": [f_lo, f_hi], "predicted_peak": dict(zip(names, np.max(np.abs(y), axis=1).tolist())),
            "predicted_rms": dict(zip(names, np.sqrt(np.mean(y ** 2, axis=1)).tolist()))}


def band_peaks(th: Any, names, band: tuple[float, float]) -> dict[str, Any]:
    """Peak and rms of channels ``names`` of ``th`` band-limited to ``band`` (Hz, brick-wall on
    the record's FFT, as the prediction is)."""
    x = th.select(tuple(names)).data
    f = np.fft.rfftfreq(x.shape[1], 1 / th.fs)
    X = np.fft.rfft(x, axis=1)
    X[:, (f < band[0]) | (f > band[1])] = 0
    y = np.fft.irfft(X, n=x.shape[1], axis=1)
    return {"played_peak": dict(zip(names, np.max(np.abs(y), axis=1).tolist())),
            "played_rms": dict(zip(names, np.sqrt(np.mean(y ** 2, axis=1)).tolist()))}
