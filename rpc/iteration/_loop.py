"""The iteration loop: play a drive, check it, measure, record, ask the law for the next one."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

from innerloop import RigAbortError, RigLimitError
from plant.signals import TimeHistory

from ._lines import record_frf
from ._specimen import ServoModel, specimen_for
from ._preplay import aborted_run, check_recorded, preplay_line
from ._records import IterationRecord, IterationResult
from ._rig import Simulate, rig_simulator
from ._fingerprint import check_resume, frf_sha256, input_fingerprint, nothing_to_resume
from ._settings import FS, IterationError, IterationSettings, PlaySafety, check_band_lines
from ._state import load_state, save_state
from ._step import check_retreating, drive_history, keeps_result, measure_step, result_iteration, \
    setup_run
from ._target import prepare_target

if TYPE_CHECKING:
    from ..targets import Target

__all__ = ["iterate", "converged_message", "not_converged_message"]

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
            limits: Mapping[str, float] | None = None,
            taper_s: float | None = None, safety: "PlaySafety | None" = None) -> IterationResult:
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
        Improved: not used (recorded with the settings); the law's step starts at
        ``IMPROVED_STEP_MAX`` = 1.0, a full step on its model, halves on back-off and is
        multiplied per line by ``beta_line`` <= 1 (the identification's distortion/coherence
        weight, or more where the step just played shows the model predicting the rig).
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
        ``channels``); default the rig.  ``meta['max_current_a']`` is checked if present.  A
        callable with ``checks_abort = True`` takes ``abort=`` and has the rig check the abort
        levels as the default does (a wrapper of :func:`rig_simulator`'s callable).
    half_stroke, rated_current : the actuator's half stroke (m) and rated valve current (A) for
        the limits: the rig's by default; required with a custom ``simulate`` unless
        ``controller`` is a ``Rig``.
    limits : overrides of :data:`LIMITS` (keys stroke_fraction, velocity_margin,
        force_fraction, current_fraction, command_limits, velocity_mps, acceleration_mps2; the
        last two switch the command rules on unless command_limits is given).
    taper_s : lead-in/lead-out taper in s (default 1.0, 0 = off): every drive played starts and
        ends at rest, the metrics are on the target's span (see :class:`IterationSettings`).
        The result's drive and responses cover the whole record played;
        :meth:`IterationResult.test_part` cuts them to the target's span.
    safety : :class:`rpc.iteration.PlaySafety`: the pre-play refusal and the abort levels
        (default: refuse above 1.5 x the target's predicted peak, abort at 2 x its peak and at
        30 mm servo error).  A drive that aborts stops the run (``meta['aborted']``, the run file
        keeps the earlier iterations and the aborted record; ``resume`` plays it again).
    """
    say = progress or (lambda m: None)
    t_start = time.perf_counter()
    cfg = IterationSettings.from_options(settings, method=method, gain=gain, tol_pct=tol_pct,
                                         max_iter=max_iter, band=band, channels=channels,
                                         weights=weights, limits=limits, taper_s=taper_s,
                                         safety=safety)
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

    rig = rig_obj
    # the rig checks the abort levels itself, sample by sample: the default simulate, or a wrapper
    # of it that says it forwards ``abort=`` to the rig (``simulate.checks_abort = True``)
    own_rig = simulate is None or bool(getattr(simulate, "checks_abort", False))
    # the improved law's physical model of the specimen: on bus channels and records <= 128 s,
    # when the rig measures its plates (ours does; a custom simulate that gives none: grey-box)
    nominal = specimen_for(cfg, chans, yt_th.n_samples + 2 * int(round(cfg.taper_s * FS)))
    if simulate is None:
        simulate, rig = rig_simulator(rig_obj if rig_obj is not None else controller, chans,
                                      plates=nominal is not None)
    if rig is not None:
        half_stroke = rig.actuator.half_stroke if half_stroke is None else half_stroke
        rated_current = rig.actuator.rated_current if rated_current is None else rated_current
    elif half_stroke is None or rated_current is None:
        raise IterationError("with a custom simulate and no Rig, give half_stroke (m) and "
                             "rated_current (A): the limits depend on them")

    run = setup_run(yt_th, cfg, controller, half_stroke, rated_current, rig)
    f, inb = run.f, run.inb
    settings_rec = run.settings_record()
    Law = run.law_class
    check_band_lines(cfg.band, f)
    settings_rec["inputs"] = input_fingerprint(yt_th, frf, rig, controller, half_stroke, rated_current)
    settings_rec["specimen"] = None if nominal is None else nominal.source_hash
    # the lab's model of its inner loop, for the toolkit's rigs (a custom simulate: none)
    servo = ServoModel.of_rig(rig) if nominal is not None and rig is not None and own_rig else None

    records: list[IterationRecord] = []
    drive_th = resp_th = None
    converged, limits_ok, message = False, True, ""
    aborted: dict[str, Any] | None = None          # the abort of the last drive played, if any
    aborted_signals: dict[str, TimeHistory] = {}
    if resume:
        if state_path is None or not Path(state_path).exists():
            raise IterationError(f"nothing to resume: {state_path} does not exist")
        st, saved, hist, drive_th, resp_th = load_state(state_path)
        check_resume(saved, settings_rec, state_path)
        records = [IterationRecord.from_dict(h) for h in hist]
        law = Law.from_state(st, weights=w, band_lines=inb)
        if nominal is not None:
            law.use_specimen(nominal, chans, servo)
        U, k_done = st["U"], int(st["k"])
        converged, limits_ok = bool(st.get("converged")), bool(st.get("limits_ok", True))
        message = str(st.get("message") or "")
        if st.get("aborted"):               # replay the drive that aborted (levels may differ now)
            limits_ok, message = True, ""
        say(f"resuming after iteration {k_done} from {state_path}")
        if nothing_to_resume(st, k_done, cfg.max_iter):
            message = nothing_to_resume(st, k_done, cfg.max_iter)
            say(message)
            return _result(cfg, controller, records, drive_th, resp_th, converged, limits_ok, message,
                           chans, t_start, run)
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
        if nominal is not None:
            law.use_specimen(nominal, chans, servo)
        U, k_done = law.first_drive(run.Yt), 0

    def save(done: bool) -> None:
        state = {"U": U, **law.state(), "k": k_done, "done": done, "message": message if done else "",
                 "limits_ok": limits_ok if done else True, "converged": converged if done else False,
                 "aborted": aborted if done else None}
        save_state(state_path, state, settings_rec, [r.to_dict() for r in records], yt_th,
                   drive_th, resp_th, extra_signals=aborted_signals)

    while k_done < cfg.max_iter:
        k = k_done + 1
        U, u, chk, over = check_retreating(run, U, k, law, None if drive_th is None else (drive_th, resp_th),
                                           say)
        if over:
            limits_ok = False
            message = over
            say(message)
            break
        say(preplay_line(k, chk.get("preplay")))
        d_th = drive_history(run, u)
        try:
            out = simulate(d_th, abort=run.abort) if own_rig and run.abort else simulate(d_th)
            if not own_rig and run.abort:   # a rig that does not check: its response, afterwards
                check_recorded(run, out)
        except RigAbortError as exc:          # stopped gracefully: the rig ramped down to rest
            limits_ok = False
            aborted, aborted_signals, message = aborted_run(run, k, d_th, exc)
            say(message)
            break
        except RigLimitError as exc:          # stop, say where and when
            limits_ok = False
            message = f"iteration {k}: the rig left its envelope: {exc}"
            say(message)
            break
        step = measure_step(run, law, k, U, chk, out)
        records.append(step.record)
        if keeps_result(records, cfg.method):     # the best drive played, never a rejected one
            drive_th, resp_th = d_th, step.response
        U, k_done = step.U_next, k
        say(step.line)
        if step.current_message:
            limits_ok = False
            message = step.current_message
            say(message)
            break
        if step.converged:
            converged = True
            message = converged_message(k, step.record, cfg)
            break
        if state_path is not None:
            save(done=False)
    if not message:
        message = not_converged_message(k_done, records, cfg)
    best = result_iteration(records, cfg.method) if records else None
    if records and not converged and best != records[-1].iteration:
        message += f" (result: the best drive, iteration {best})"
    if state_path is not None:
        save(done=True)
    return _result(cfg, controller, records, drive_th, resp_th, converged, limits_ok, message, chans,
                   t_start, run, aborted)


def converged_message(k: int, record: IterationRecord, cfg: IterationSettings) -> str:
    return (f"converged in {k} iterations: max rms error {record.max_error_pct:.2f} % <= "
            f"{cfg.tol_pct:g} %")


def not_converged_message(k_done: int, records: Sequence[IterationRecord], cfg: IterationSettings) -> str:
    last = records[-1].max_error_pct if records else float("nan")
    return f"not converged after {k_done} iterations: max rms error {last:.2f} % > {cfg.tol_pct:g} %"


def _result(cfg: IterationSettings, controller: str, records: list[IterationRecord], drive_th, resp_th,
            converged: bool, limits_ok: bool, message: str, chans, t_start: float,
            run=None, aborted: dict[str, Any] | None = None) -> IterationResult:
    meta = {"gain": cfg.gain, "tol_pct": cfg.tol_pct, "band_hz": list(cfg.band),
            "max_iter": int(cfg.max_iter), "limits": cfg.limits,
            "run_time_s": time.perf_counter() - t_start, "taper_s": cfg.taper_s}
    if aborted is not None:
        meta["aborted"] = aborted
    if run is not None:
        meta["error_window_s"] = run.error_window_s
        meta["pad_samples"] = int(run.pad)
        meta["test_samples"] = int(run.target.n_samples)
        meta["half_stroke_m"] = run.half_stroke     # the stroke the drives were checked against
    return IterationResult(converged=bool(converged), iterations=len(records), method=cfg.method,
                           controller=controller, records=tuple(records), drive=drive_th,
                           responses=resp_th, limits_ok=bool(limits_ok), message=message,
                           channels=tuple(chans), meta=meta)
