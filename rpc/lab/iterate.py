"""The drive iteration on an external rig, one call per drive played (``rpc iterate --external
DIR``): :func:`iterate_external` writes ``DIR/drive_NNN.drv`` and waits for
``DIR/response_NNN.{rsp,h5,csv}``; the next call reads that response and makes the next drive,
with the same law objects and the same step (:func:`rpc.iteration._step.measure_step`) as the
simulated loop.  The state (the law's state, the history, the next drive, the pending drive
number and every file played and received with its SHA-256) lives in the run file.

Every refusal raises :class:`~rpc.lab.responses.ExternalError` (one line in the ``rpc`` group)
before anything is written, so the run file stays as it was.  See docs/lab.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from plant.channels import PLATE_CHANNELS
from plant.parameters import default_actuator, file_hash
from plant.signals import TimeHistory

from .responses import (FINAL_DRIVE, _RESPONSE_RE, ExternalError, ExternalExistsError, Progress, _alternatives,
                        _utc, drive_name, find_response, read_response, response_stem, safety_name)

__all__ = ["ExternalStep", "iterate_external"]


# -- iteration ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExternalStep:
    """One call of :func:`iterate_external`.

    ``status``: ``"waiting"`` (play ``drive_file``, record ``record``), ``"converged"``,
    ``"not_converged"`` (max_iter), ``"stopped"`` (a drive over the limit) or ``"aborted"``
    (the recorded response left an abort level: not used, the run file unchanged); ``result`` the
    run so far (an :class:`rpc.iteration.IterationResult`); ``files`` every drive played and
    response received, with SHA-256."""

    status: str
    message: str
    result: Any
    drive_file: Path | None = None
    record: str | None = None
    files: list[dict[str, Any]] = field(default_factory=list)
    final_drive: Path | None = None

    def summary(self) -> dict[str, Any]:
        out = self.result.summary()
        out["message"] = self.message
        out["external"] = {"status": self.status, "drive_to_play": None if self.drive_file is None
                           else str(self.drive_file), "response_expected": self.record,
                           "final_drive": None if self.final_drive is None else str(self.final_drive),
                           "files": self.files}
        return out


def _scan_responses(directory: Path) -> dict[int, list[Path]]:
    out: dict[int, list[Path]] = {}
    if directory.is_dir():
        for p in directory.iterdir():
            m = _RESPONSE_RE.match(p.name)
            if m and p.is_file():
                out.setdefault(int(m.group(1)), []).append(p)
    return out


def iterate_external(target: TimeHistory, settings: Any = None, *, directory: str | Path,
                     state_path: str | Path, frf: Any = None, progress: Progress | None = None,
                     half_stroke: float | None = None, restart: bool = False) -> ExternalStep:
    """One call of the iteration on an external rig (see the module doc and docs/lab.md).

    Fresh (no ``state_path``): needs ``frf``; writes ``DIR/drive_001.drv`` and the run file.
    Later calls: read ``DIR/response_NNN.*`` for the pending drive NNN, compute the metrics and
    the next drive (the same laws and step as :func:`rpc.iteration.iterate`), write
    ``drive_{NNN+1}.drv`` and the run file; or stop (converged: ``drive_final.drv``; max_iter;
    a drive over the limit, not written).  ``restart``: start afresh even if ``state_path``
    exists (the folder must still hold no drive or response files).  A refusal writes nothing."""
    from ..io import read_run, write_timehistory_any
    from ..iteration import IterationRecord, IterationSettings, prepare_target
    from ..iteration._lines import record_frf
    from ..iteration._fingerprint import check_resume_settings
    from ..iteration._loop import _result, converged_message, not_converged_message
    from ..iteration._preplay import check_recorded, preplay_line
    from innerloop import RigAbortError
    from ..iteration._state import load_state, save_state
    from ..iteration._specimen import specimen_for
    from ..iteration._step import check_next, check_retreating, drive_history, keeps_result, \
        measure_step, result_iteration, setup_run

    say = progress or (lambda m: None)
    import time
    t_start = time.perf_counter()
    cfg = settings if settings is not None else IterationSettings()
    directory, state_path = Path(directory), Path(state_path)
    act = default_actuator()
    hs = act.half_stroke if half_stroke is None else float(half_stroke)
    yt = prepare_target(target, cfg.channels)
    run = setup_run(yt, cfg, "external", hs, act.rated_current)
    settings_rec = run.settings_record()
    # the improved law's physical model, when the lab's response files hold the plate positions
    nominal = specimen_for(cfg, run.chans, run.n)
    settings_rec["specimen"] = None if nominal is None else nominal.source_hash
    Law, w = run.law_class, cfg.weight_array()
    record_of = lambda k: _alternatives(directory, response_stem(k))  # noqa: E731

    fresh = restart or not state_path.exists()
    if fresh:
        if frf is None:
            raise ExternalError("a fresh external run needs the FRF (--frf FILE): identify the lab's "
                                "rig first with 'rpc identify --external DIR'")
        stale = sorted([p.name for p in directory.glob("drive_*.drv")]
                       + [p.name for ps in _scan_responses(directory).values() for p in ps]) \
            if directory.is_dir() else []
        if stale:
            raise ExternalExistsError(f"{directory} already holds {', '.join(stale[:3])}"
                                      f"{' ...' if len(stale) > 3 else ''}: use an empty folder for a new run")
        law = Law.start(record_frf(frf, run.chans, run.f, run.inb, cfg.band, say), gain=cfg.gain,
                        weights=w, band_lines=run.inb)
        if nominal is not None:
            law.use_specimen(nominal, run.chans)
        U, k_done, records, files = law.first_drive(run.Yt), 0, [], []
        drive_th = resp_th = None
        converged, limits_ok, message = False, True, ""
        ext: dict[str, Any] = {"directory": str(directory), "pending": None, "files": files}
        directory.mkdir(parents=True, exist_ok=True)
        done = False
    else:
        try:
            run_file = read_run(state_path)
        except (ValueError, OSError) as exc:
            raise ExternalError(f"{state_path}: cannot read the run file ({exc})") from None
        ext = run_file.meta.get("external")
        if not isinstance(ext, dict):
            raise ExternalError(f"{state_path} is not an external run (no 'external' record); "
                                "give another run file")
        # the folder may have moved with the run file (it is recorded anew); the pending drive's
        # SHA-256 below makes sure it is the same campaign
        ext["directory"] = str(directory)
        st, saved, hist, drive_th, resp_th = load_state(state_path)
        check_resume_settings(saved, settings_rec, state_path)
        saved_t = run_file.signals.get("target")
        if saved_t is None or saved_t.data.shape != yt.data.shape or not np.array_equal(saved_t.data, yt.data):
            raise ExternalError(f"the target differs from the one {state_path} was started with")
        records = [IterationRecord.from_dict(h) for h in hist]
        files = list(ext.get("files", []))
        law = Law.from_state(st, weights=w, band_lines=run.inb)
        if nominal is not None:
            law.use_specimen(nominal, run.chans)
        U, k_done = st["U"], int(st["k"])
        converged, limits_ok = bool(st.get("converged")), bool(st.get("limits_ok", True))
        message = str(st.get("message") or "")
        done = bool(st.get("done"))

    def state_dict(done_: bool) -> dict[str, Any]:
        return {"U": U, **law.state(), "k": k_done, "done": done_, "message": message if done_ else "",
                "limits_ok": limits_ok if done_ else True, "converged": converged if done_ else False}

    def finish(status: str, drive_file=None, record=None, final=None) -> ExternalStep:
        res = _result(cfg, "external", records, drive_th, resp_th, converged, limits_ok, message,
                      run.chans, t_start, run)
        return ExternalStep(status, message, res, drive_file, record, files, final)

    def write_drive(k: int, u: np.ndarray, chk: dict[str, Any]) -> Path:
        from .drivefile import safety_header, safety_record, write_safety_sidecar

        side = directory / safety_name(k)
        rec = safety_record(chk.get("preplay"), run.abort, iteration=k, drive_file=drive_name(k),
                            units=dict(zip(run.chans, run.target.units)))
        p = Path(write_timehistory_any(directory / drive_name(k), drive_history(run, u), force=True,
                                       extra_header=safety_header(rec, side.name)))
        write_safety_sidecar(side, rec, force=True)
        files.append({"iteration": k, "role": "drive", "file": p.name, "sha256": file_hash(p),
                      "written_utc": _utc()})
        files.append({"iteration": k, "role": "safety", "file": side.name, "sha256": file_hash(side),
                      "written_utc": _utc()})
        return p

    def save(done_: bool, pending: int | None) -> None:
        ext["pending"], ext["files"] = pending, files
        save_state(state_path, state_dict(done_), settings_rec, [r.to_dict() for r in records], yt,
                   drive_th, resp_th, extra_meta={"external": ext})

    def next_drive(k: int) -> ExternalStep:
        """Check drive ``k`` (spectrum U), write it and wait; or stop at a limit / max_iter."""
        nonlocal limits_ok, message, U
        if k > cfg.max_iter:
            message = not_converged_message(k_done, records, cfg)
            best = result_iteration(records, cfg.method) if records else None
            if records and best != records[-1].iteration:
                message += f" (result: the best drive, iteration {best})"
            save(True, None)
            return finish("not_converged")
        U, u, chk, over = check_retreating(run, U, k, law, base(), say)
        if over:
            limits_ok, message = False, over + " (not written)"
            say(message)
            save(True, None)
            return finish("stopped")
        say(preplay_line(k, chk.get("preplay")))
        p = write_drive(k, u, chk)
        message = f"waiting: play {p} on the rig and record {record_of(k)}, then run this command again"
        save(False, k)
        return finish("waiting", p, record_of(k))

    def base():
        return None if drive_th is None else (drive_th, resp_th)

    if fresh:
        return next_drive(1)

    pending = ext.get("pending")
    if done or pending is None:
        if converged or not limits_ok or k_done >= cfg.max_iter:
            final = directory / FINAL_DRIVE if converged and (directory / FINAL_DRIVE).exists() else None
            return finish("converged" if converged else ("stopped" if not limits_ok else "not_converged"),
                          final=final)
        message = ""
        return next_drive(k_done + 1)          # --max-iter raised after a run that ran out

    k = int(pending)
    drive_path = directory / drive_name(k)
    rec = {f["iteration"]: f for f in files if f["role"] == "drive"}
    if not drive_path.exists() or file_hash(drive_path) != rec[k]["sha256"]:
        raise ExternalError(f"{drive_path} is missing or changed since it was written (SHA-256 "
                            f"{rec[k]['sha256'][:12]}...): restore it")
    got = {f["iteration"]: f for f in files if f["role"] == "response"}
    for j, paths in sorted(_scan_responses(directory).items()):
        if j > k:
            raise ExternalError(f"{paths[0]} answers drive {j}, which has not been written: waiting for "
                                f"{response_stem(k)} (drive {k}); remove it")
        if j < k and j in got:
            for p in paths:
                if p.name == got[j]["file"] and file_hash(p) != got[j]["sha256"]:
                    raise ExternalError(f"{p} was already used for iteration {j} and has changed since; "
                                        "restore it (the next response is " f"{response_stem(k)})")
    resp_path = find_response(directory, response_stem(k))
    if resp_path is None:
        message = f"waiting: play {drive_path} on the rig and record {record_of(k)}, then run this command again"
        return finish("waiting", drive_path, record_of(k))
    sha = file_hash(resp_path)
    for f in got.values():
        if f["sha256"] == sha:
            raise ExternalError(f"{resp_path} is the same file as {f['file']} (SHA-256 {sha[:12]}...), "
                                f"already used for iteration {f['iteration']}: a response arrived twice")
    resp = read_response(resp_path, channels=run.chans, fs=run.fs, n_samples=run.n,
                         optional=PLATE_CHANNELS if nominal is not None else ())
    try:
        check_recorded(run, resp)         # the lab's rig should have stopped: the run file stays as it was
    except RigAbortError as exc:
        message = (f"iteration {k}: {resp_path.name}: {exc}; not used (the run file is unchanged: "
                   f"replay {drive_path.name}, or raise the level and run again)")
        return finish("aborted", drive_path, record_of(k))

    u, chk, over = check_next(run, U, k, law, base())
    if over:                            # cannot happen: drive k was checked before it was written
        raise ExternalError(over)
    step = measure_step(run, law, k, U, chk, resp)
    records.append(step.record)
    if keeps_result(records, cfg.method):       # the best drive played, never a rejected one
        drive_th, resp_th = drive_history(run, u), step.response
    U, k_done = step.U_next, k
    files.append({"iteration": k, "role": "response", "file": resp_path.name, "sha256": sha,
                  "received_utc": _utc()})
    say(step.line)
    if step.converged:
        converged = True
        message = converged_message(k, step.record, cfg)
        from .drivefile import drive_check_record, write_drive_file

        final = write_drive_file(directory / FINAL_DRIVE, drive_th,
                                 drive_check_record(drive_th, hs, cfg.limits, iteration=k,
                                                    taper_s=cfg.taper_s,
                                                    error_window_s=run.error_window_s), force=True)
        files.append({"iteration": k, "role": "final_drive", "file": final.name,
                      "sha256": file_hash(final), "written_utc": _utc()})
        save(True, None)
        return finish("converged", final=final)
    return next_drive(k + 1)
