"""The iteration loop: play a drive, check it, measure, record, ask the law for the next one."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from innerloop import RigLimitError
from plant.channels import drive_channels
from plant.signals import TimeHistory, resample_history

from ._laws import LAWS
from ._lines import record_frf
from ._metrics import check_drive, metrics
from ._records import IterationRecord, IterationResult
from ._rig import Simulate, rig_simulator
from ._fingerprint import check_resume, frf_sha256, input_fingerprint, nothing_to_resume
from ._settings import FS, IterationError, IterationSettings, check_band_lines
from ._state import load_state, save_state
from ._target import prepare_target

if TYPE_CHECKING:
    from ..targets import Target

__all__ = ["iterate"]

Progress = Callable[[str], None]


def iterate(target: TimeHistory, settings: IterationSettings | None = None, *, controller: Any = "nlc",
            frf: Any = None, method: str | None = None, gain: float | None = None,
            tol_pct: float | None = None, max_iter: int | None = None,
            band: tuple[float, float] | None = None, channels: Sequence[str] | None = None,
            weights: Sequence[float] | Mapping[str, float] | None = None,
            state_path: str | Path | None = None, resume: bool = False,
            progress: Progress | None = None, simulate: Simulate | None = None,
            identify_target: "str | Path | Target | None" = None, half_stroke: float | None = None,
            rated_current: float | None = None,
            limits: Mapping[str, float] | None = None) -> IterationResult:
    """Iterate the four drives until the chosen responses match ``target`` (see the package doc).

    Parameters
    ----------
    target : TimeHistory
        Target responses (any fs >= 256 Hz: resampled to 1024 Hz), at least 2 s.
    settings : IterationSettings, optional
        Method, gain, tolerance, max_iter, band, channels, weights and limits, checked.  Instead
        of it, give those as keywords (defaults: classic, gain 0.5, tol 2 %, 10 iterations,
        0.5-50 Hz, the spindle accelerations, unit weights, :data:`LIMITS`); not both.
    controller : "nlc", "pid" or an :class:`innerloop.Rig`
        Inner loop of the rig (ignored for the physics when ``simulate`` is given).  A ``Rig`` is
        played as built (its gains, bus, actuator, NLC model); the run records its controller's
        name ("nlc"/"pid").
    frf : identification.FrequencyResponse, optional
        Drives -> responses FRF (a file: :func:`rpc.io.read_frf`).  None: identify the rig first
        (``identify_target``, a target file or :class:`~rpc.targets.Target`, shapes the excitation
        with its ``wheel_inputs``).
    method : "classic" or "improved"
    gain : float in (0, 2)
        Classic: ``u_{k+1} = u_k + gain * beta_line * H+ e_k`` with ``beta_line = 1`` in band.
        Improved: the starting step; it grows x1.5 after every accepted iteration but the first,
        up to ``IMPROVED_STEP_MAX`` = 1.0 (not the gain: a gain above 1 is cut to 1.0 at the
        first growth), halves on back-off, and is multiplied per line by the
        distortion/coherence weight ``beta_line`` <= 1.
    tol_pct : float
        Converged when every channel's rms error (% of target rms, in band) is <= this.
    max_iter : int
        Drives played at most (u0 is iteration 1).
    channels : response channels (default the four spindle accelerations); more than four is a
        least-squares problem (weighted pseudo-inverse).
    weights : per-channel weights of the least-squares inverse (sequence or name -> weight).
    state_path : HDF5 run file written atomically after every iteration; ``resume=True`` continues
        from it (identical results to an uninterrupted run).
    simulate : callable drive TimeHistory (4, n) -> responses TimeHistory (names include
        ``channels``); default the rig.  ``meta['max_current_a']`` is checked if present.
    half_stroke, rated_current : the actuator's half stroke (m) and rated valve current (A) for
        the limits: the rig's by default; required with a custom ``simulate`` unless
        ``controller`` is a ``Rig``.
    limits : overrides of :data:`LIMITS` (keys stroke_fraction, velocity_mps,
        acceleration_mps2, current_fraction).
    """
    say = progress or (lambda m: None)
    t_start = time.perf_counter()
    cfg = IterationSettings.from_options(settings, method=method, gain=gain, tol_pct=tol_pct,
                                         max_iter=max_iter, band=band, channels=channels,
                                         weights=weights, limits=limits)
    rig_obj = None
    if not isinstance(controller, str):
        from innerloop import Rig

        if not isinstance(controller, Rig):
            raise IterationError(f"controller must be 'nlc', 'pid' or a Rig, got {type(controller).__name__}")
        rig_obj, controller = controller, controller.controller.name
    controller = str(controller).strip().lower()
    if simulate is None and rig_obj is None and controller not in ("nlc", "pid"):
        raise IterationError(f"unknown controller {controller!r}; choose nlc or pid")
    yt_th = prepare_target(target, cfg.channels)
    chans = yt_th.names
    w = cfg.weight_array()
    band = cfg.band
    lims = cfg.limits

    rig = rig_obj
    if simulate is None:
        simulate, rig = rig_simulator(rig_obj if rig_obj is not None else controller, chans)
    if rig is not None:
        half_stroke = rig.actuator.half_stroke if half_stroke is None else half_stroke
        rated_current = rig.actuator.rated_current if rated_current is None else rated_current
    elif half_stroke is None or rated_current is None:
        raise IterationError("with a custom simulate and no Rig, give half_stroke (m) and "
                             "rated_current (A): the limits depend on them")

    fs, n = FS, yt_th.n_samples
    f = np.fft.rfftfreq(n, 1 / fs)
    inb = (f >= band[0]) & (f <= band[1])
    check_band_lines(band, f)
    Yt = np.fft.rfft(yt_th.data, axis=1)
    Yt[:, ~inb] = 0
    yt_band = np.fft.irfft(Yt, n=n, axis=1)
    tcache: dict[str, Any] = {}

    settings_rec = {"method": cfg.method, "controller": controller, "gain": cfg.gain,
                    "tol_pct": cfg.tol_pct, "band_hz": list(band), "channels": list(chans),
                    "weights": list(cfg.weights), "n_samples": int(n), "fs": fs, "limits": lims,
                    "half_stroke_m": float(half_stroke), "rated_current_a": float(rated_current)}
    settings_rec["inputs"] = input_fingerprint(yt_th, frf, rig, controller, half_stroke, rated_current)
    Law = LAWS[cfg.method]

    records: list[IterationRecord] = []
    drive_th = resp_th = None
    converged, limits_ok, message = False, True, ""
    if resume:
        if state_path is None or not Path(state_path).exists():
            raise IterationError(f"nothing to resume: {state_path} does not exist")
        st, saved, hist, drive_th, resp_th = load_state(state_path)
        for key in ("method", "controller", "gain", "tol_pct", "band_hz", "channels", "n_samples"):
            if saved.get(key) != settings_rec[key]:
                raise IterationError(f"cannot resume: the state file has {key}={saved.get(key)!r}, "
                                     f"this run {settings_rec[key]!r}")
        check_resume(saved, settings_rec, state_path)
        records = [IterationRecord.from_dict(h) for h in hist]
        law = Law.from_state(st, weights=w, band_lines=inb)
        U, k_done = st["U"], int(st["k"])
        converged, limits_ok = bool(st.get("converged")), bool(st.get("limits_ok", True))
        message = str(st.get("message") or "")
        say(f"resuming after iteration {k_done} from {state_path}")
        if nothing_to_resume(st, k_done, cfg.max_iter):
            message = nothing_to_resume(st, k_done, cfg.max_iter)
            say(message)
            return _result(cfg, controller, records, drive_th, resp_th, converged, limits_ok, message,
                           chans, t_start)
    else:
        if frf is None:
            from ..identify import identify_rig

            say(f"identifying the rig ({controller}) ...")
            frf = identify_rig(rig if rig is not None else controller, target=identify_target,
                               excitation="multisine", band=band, responses=chans, seed=0,
                               progress=say).frf
            settings_rec["inputs"]["frf_sha256"] = frf_sha256(frf)
        law = Law.start(record_frf(frf, chans, f, inb, band, say), gain=cfg.gain, weights=w,
                        band_lines=inb)
        U, k_done = law.first_drive(Yt), 0

    def save(done: bool) -> None:
        state = {"U": U, **law.state(), "k": k_done, "done": done, "message": message if done else "",
                 "limits_ok": limits_ok if done else True, "converged": converged if done else False}
        save_state(state_path, state, settings_rec, [r.to_dict() for r in records], yt_th,
                   drive_th, resp_th)

    while k_done < cfg.max_iter:
        k = k_done + 1
        u = np.fft.irfft(U, n=n, axis=1)
        chk = check_drive(u, fs, half_stroke, lims)
        if not chk["ok"]:
            limits_ok = False
            message = (f"iteration {k}: drive not played, over the limit: " + "; ".join(chk["over"]))
            say(message)
            break
        d_th = TimeHistory(u, fs, drive_channels(), ("m",) * 4)
        try:
            out = simulate(d_th)
        except RigLimitError as exc:          # stop, say where and when
            limits_ok = False
            message = f"iteration {k}: the rig left its envelope: {exc}"
            say(message)
            break
        if out.fs != fs:
            out = resample_history(out, fs)
        y = out.select(chans).data
        if y.shape[1] < n:
            y = np.hstack([y, np.repeat(y[:, -1:], n - y.shape[1], axis=1)])
        y = y[:, :n]
        imax = out.meta.get("max_current_a")
        Y = np.fft.rfft(y, axis=1)
        Y[:, ~inb] = 0
        E = Yt - Y
        y_band = np.fft.irfft(Y, n=n, axis=1)
        m = metrics(y_band, yt_band, chans, fs, band, tcache)
        saturated = bool(imax is not None and max(imax) >= 0.999 * rated_current)
        cur_ok = imax is None or max(imax) <= lims["current_fraction"] * rated_current * (1 + 1e-9)
        step = float(law.step)
        nxt = law.update(k, U, Y, E, m["mean_error_pct"])
        records.append(IterationRecord(
            iteration=k, **m, step=step, accepted=nxt.accepted,
            limits={kk: chk[kk] for kk in ("peak_position_m", "peak_velocity_mps", "peak_acceleration_mps2")},
            max_current_a=None if imax is None else [float(v) for v in imax],
            current_saturated=saturated, step_next=nxt.step_next))
        if nxt.accepted:                  # the result is the best drive played, never a rejected one
            drive_th, resp_th = d_th, TimeHistory(y, fs, chans, yt_th.units)
        U, k_done = nxt.U_next, k
        line = " ".join(f"{c}={v:.2f}%" for c, v in m["error_pct"].items())
        if imax is not None:
            line += f" max|i| {max(imax) * 1e3:.2f} mA" + (" (saturated)" if saturated else "")
        say(f"iteration {k}: {line}{nxt.note}")
        if not cur_ok:
            limits_ok = False
            message = (f"iteration {k}: valve current {max(imax) * 1e3:.2f} mA reached the rated "
                       f"{rated_current * 1e3:g} mA (saturated); stopped")
            say(message)
            break
        if m["max_error_pct"] <= cfg.tol_pct:
            converged = True
            message = f"converged in {k} iterations: max rms error {m['max_error_pct']:.2f} % <= {cfg.tol_pct:g} %"
            break
        if state_path is not None:
            save(done=False)
    if not message:
        last = records[-1].max_error_pct if records else float("nan")
        message = f"not converged after {k_done} iterations: max rms error {last:.2f} % > {cfg.tol_pct:g} %"
    if records and not converged and not records[-1].accepted:
        message += f" (result: the best drive, iteration {law.best_iter})"
    if state_path is not None:
        save(done=True)
    return _result(cfg, controller, records, drive_th, resp_th, converged, limits_ok, message, chans,
                   t_start)


def _result(cfg: IterationSettings, controller: str, records: list[IterationRecord], drive_th, resp_th,
            converged: bool, limits_ok: bool, message: str, chans, t_start: float) -> IterationResult:
    meta = {"gain": cfg.gain, "tol_pct": cfg.tol_pct, "band_hz": list(cfg.band),
            "max_iter": int(cfg.max_iter), "limits": cfg.limits,
            "run_time_s": time.perf_counter() - t_start}
    return IterationResult(converged=bool(converged), iterations=len(records), method=cfg.method,
                           controller=controller, records=tuple(records), drive=drive_th,
                           responses=resp_th, limits_ok=bool(limits_ok), message=message,
                           channels=tuple(chans), meta=meta)
