"""The drive iteration on an external rig, one call per drive played (``rpc iterate --external
DIR``): :func:`iterate_external` writes ``DIR/drive_NNN.drv`` and waits for
``DIR/response_NNN.{rsp,h5,csv}``; the next call reads that response and makes the next drive,
with the same engine as the simulated loop (:class:`rpc.iteration.IterationEngine`).  The state (the law's state, the history, the next drive, the pending drive
number and every file played and received with its SHA-256) lives in the run file.

Every refusal raises :class:`~rpc.lab.responses.ExternalError` (one line in the ``rpc`` group)
before anything is written, so the run file stays as it was.  A call's files and its run file
are one transaction: a failure while they are written (a full disk, Ctrl-C) removes the drive
and sidecar the call wrote, so the folder stays as the saved run file describes it.  See
docs/lab.md.
"""

from __future__ import annotations

import os
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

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

    ``status`` (:class:`rpc.iteration.IterationStatus`, the simulated loop's): ``WAITING`` (play
    ``drive_file``, record ``record``), ``CONVERGED``, ``NOT_CONVERGED`` (max_iter), ``STOPPED``
    (a drive over the limit) or ``ABORTED`` (the recorded response left an abort level: not used,
    the run file unchanged); ``result`` the run so far (an :class:`rpc.iteration.IterationResult`); ``files`` every drive played and
    response received, with SHA-256."""

    status: Any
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


#: A response to drive k must differ from the response to an earlier drive j by at least this
#: share of the drives' difference (relative rms, largest over the channels).  On the simulated
#: rig any two drives' responses differ by 0.5-1.8 x the drives' difference (measured on the
#: 100 m road, 5 s at 20 m/s: ideal rig, PID classic, 5 drives, and NLC improved, 2 drives;
#: realistic rig, PID classic, 7 drives: 1.2-1.7 x), while the same drive recorded again
#: differs by its noise alone (realistic rig, PID: 0.55 % against the 7.0 % of drives 1 and 2,
#: 0.08 x).
MIN_RESPONSE_CHANGE = 0.1


def _rel_rms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """rms(a - b) / rms(b) per channel (0 where both are zero)."""
    num = np.sqrt(np.mean((a - b) ** 2, axis=-1))
    den = np.sqrt(np.mean(b ** 2, axis=-1))
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.where(num > 0, np.inf, 0.0))


def _scan_responses(directory: Path) -> dict[int, list[Path]]:
    out: dict[int, list[Path]] = {}
    if directory.is_dir():
        for p in directory.iterdir():
            m = _RESPONSE_RE.match(p.name)
            if m and p.is_file():
                out.setdefault(int(m.group(1)), []).append(p)
    return out


def _refuse_run_file_in_place_of_a_response(state_path: Path, directory: Path) -> None:
    """The run file may not be (or link to) a name of the folder's responses
    (``DIR/response_NNN.h5``): it would replace the lab's recording, or be read as one."""
    real_dir = os.path.realpath(directory)
    for p in {state_path, Path(os.path.realpath(state_path))}:
        if _RESPONSE_RE.match(p.name) and os.path.realpath(p.parent) == real_dir:
            raise ExternalError(f"{state_path}: the run file is named as a response of {directory} "
                                f"({p.name}); give the run file another name (e.g. run.h5)")


def iterate_external(target: TimeHistory, settings: Any = None, *, directory: str | Path,
                     state_path: str | Path, frf: Any = None, progress: Progress | None = None,
                     half_stroke: float | None = None, restart: bool = False) -> ExternalStep:
    """One call of the iteration on an external rig (see the module doc and docs/lab.md).

    Fresh (no ``state_path``): needs ``frf``; writes ``DIR/drive_001.drv`` and the run file.
    Later calls: read ``DIR/response_NNN.*`` for the pending drive NNN, compute the metrics and
    the next drive (the same engine as :func:`rpc.iteration.iterate`,
    :class:`rpc.iteration.IterationEngine`), write ``drive_{NNN+1}.drv`` and the run file; or
    stop (converged: ``drive_final.drv``; max_iter; a drive over the limit, not written).
    ``restart``: start afresh even if ``state_path`` exists (the folder must still hold no drive
    or response files).  A refusal writes nothing."""
    from ..iteration import IterationEngine, IterationSettings
    from ..iteration._fingerprint import check_resume_settings

    cfg = settings if settings is not None else IterationSettings()
    directory, state_path = Path(directory), Path(state_path)
    _refuse_run_file_in_place_of_a_response(state_path, directory)
    act = default_actuator()
    hs = act.half_stroke if half_stroke is None else float(half_stroke)
    # the improved law's physical model, when the lab's response files hold the plate positions
    # (the lab's inner loop is not known here: its plates are taken linear in the drives)
    engine = IterationEngine.prepare(target, cfg, "external", hs, act.rated_current, progress=progress)
    ext = _ExternalRun(engine, directory, state_path, hs)
    if restart or not state_path.exists():
        return ext.start(frf)
    st = ext.resume(check_resume_settings)
    if st.get("done") or ext.ext.get("pending") is None:
        return ext.after_done()
    return ext.receive(int(ext.ext["pending"]))


class _ExternalRun:
    """One call of :func:`iterate_external`: the engine, the folder and the record of files."""

    def __init__(self, engine: Any, directory: Path, state_path: Path, half_stroke: float) -> None:
        self.engine, self.directory, self.state_path, self.hs = engine, directory, state_path, half_stroke
        self.ext: dict[str, Any] = {"directory": str(directory), "pending": None, "files": []}

    @property
    def files(self) -> list[dict[str, Any]]:
        return self.ext["files"]

    def record_of(self, k: int) -> str:
        return _alternatives(self.directory, response_stem(k))

    # -- start and resume --------------------------------------------------------------------
    def start(self, frf: Any) -> ExternalStep:
        if frf is None:
            raise ExternalError("a fresh external run needs the FRF (--frf FILE): identify the lab's "
                                "rig first with 'rpc identify --external DIR'")
        d = self.directory
        # every file a run writes (drives, the final drive, their safety sidecars) or reads
        stale = sorted([p.name for p in d.glob("drive_*.drv")]
                       + [p.name for p in d.glob("drive_*.safety.json")]
                       + [p.name for ps in _scan_responses(d).values() for p in ps]) if d.is_dir() else []
        if stale:
            raise ExternalExistsError(f"{d} already holds {', '.join(stale[:3])}"
                                      f"{' ...' if len(stale) > 3 else ''}: use an empty folder for a new run")
        self.engine.start(frf)
        d.mkdir(parents=True, exist_ok=True)
        return self.next_drive(1)

    def resume(self, check: Any) -> dict[str, Any]:
        from ..io import read_run
        from ..iteration._state import is_played

        try:
            run_file = read_run(self.state_path, skip_arrays=is_played)   # the state, not each drive's record
        except (ValueError, OSError) as exc:
            raise ExternalError(f"{self.state_path}: cannot read the run file ({exc})") from None
        ext = run_file.meta.get("external")
        if not isinstance(ext, dict):
            raise ExternalError(f"{self.state_path} is not an external run (no 'external' record); "
                                "give another run file")
        # the folder may have moved with the run file (it is recorded anew); the pending drive's
        # SHA-256 makes sure it is the same campaign
        ext["directory"] = str(self.directory)
        ext["files"] = list(ext.get("files", []))
        self.ext = ext
        st = self.engine.resume(self.state_path, check)
        yt = self.engine.run.target
        saved_t = run_file.signals.get("target")
        if saved_t is None or saved_t.data.shape != yt.data.shape or not np.array_equal(saved_t.data, yt.data):
            raise ExternalError(f"the target differs from the one {self.state_path} was started with")
        return st

    # -- the calls' outcomes -------------------------------------------------------------------
    def finish(self, status: str, drive_file=None, record=None, final=None) -> ExternalStep:
        e = self.engine
        return ExternalStep(status, e.message, e.result("external", status), drive_file, record,
                            self.files, final)

    def save(self, done: bool, pending: int | None) -> None:
        self.ext["pending"] = pending
        self.engine.save(self.state_path, done, extra_meta={"external": self.ext})

    def after_done(self) -> ExternalStep:
        """A call after the run stopped (or ran out of drives: ``--max-iter`` may have been raised)."""
        e = self.engine
        if e.status is not None or e.k_done >= e.cfg.max_iter:
            final = self.check_final() if e.status == "converged" else None
            return self.finish(str(e.status or "not_converged"), final=final)
        e.message = ""
        return self.next_drive(e.k_done + 1)

    def check_final(self) -> Path | None:
        """``DIR/drive_final.drv`` of a converged run, refused when it is missing or differs from
        the SHA-256 recorded when it was written (the run file holds the converged drive)."""
        final = self.directory / FINAL_DRIVE
        rec = [f for f in self.files if f["role"] == "final_drive"]
        if not rec:
            return final if final.exists() else None
        want = rec[-1]["sha256"]
        copy = (f"restore it from a copy (the converged drive is also in the run file: rpc convert "
                f"--group drive_final {self.state_path} OTHER.drv)")
        if not final.is_file():
            raise ExternalError(f"the run converged, but {final} is missing (SHA-256 {want[:12]}... when "
                                f"written): {copy}")
        got = file_hash(final)
        if got != want:
            raise ExternalError(f"the run converged, but {final} has changed since it was written "
                                f"(SHA-256 {got[:12]}..., {want[:12]}... when written): it is not the "
                                f"converged drive; {copy}")
        return final

    def next_drive(self, k: int) -> ExternalStep:
        """Check drive ``k``, write it and wait; or stop at a limit / max_iter."""
        e = self.engine
        if k > e.cfg.max_iter:
            e.finish()
            self.save(True, None)
            return self.finish("not_converged")
        planned = e.plan(k)
        if planned.refusal:
            e.stopped(planned.refusal + " (not written)")
            self.save(True, None)
            return self.finish("stopped")
        written: list[Path] = []
        with _undo_on_failure(written):
            p = self.write_drive(k, planned.u, planned.chk, written)
            e.message = f"waiting: play {p} on the rig and record {self.record_of(k)}, then run this command again"
            self.save(False, k)
        return self.finish("waiting", p, self.record_of(k))

    def write_drive(self, k: int, u: np.ndarray, chk: dict[str, Any], written: list[Path]) -> Path:
        from .drivefile import safety_header, safety_record, write_safety_sidecar
        from ..io import write_timehistory_any
        from ..iteration._step import drive_history

        run, d = self.engine.run, self.directory
        side = d / safety_name(k)
        rec = safety_record(chk.get("preplay"), run.abort, iteration=k, drive_file=drive_name(k),
                            units=dict(zip(run.chans, run.target.units)))
        p = Path(write_timehistory_any(d / drive_name(k), drive_history(run, u), force=True,
                                       extra_header=safety_header(rec, side.name)))
        written.append(p)
        written.append(write_safety_sidecar(side, rec, force=True))
        self.files.append({"iteration": k, "role": "drive", "file": p.name, "sha256": file_hash(p),
                           "written_utc": _utc()})
        self.files.append({"iteration": k, "role": "safety", "file": side.name, "sha256": file_hash(side),
                           "written_utc": _utc()})
        return p

    def receive(self, k: int) -> ExternalStep:
        """The pending drive ``k``'s response: checked, measured, and the next drive (or waiting)."""
        from innerloop import RigAbortError

        from ..iteration._preplay import check_recorded

        e, d = self.engine, self.directory
        drive_path = d / drive_name(k)
        self._check_files(k, drive_path)
        resp_path = find_response(d, response_stem(k))
        if resp_path is None:
            e.message = f"waiting: play {drive_path} on the rig and record {self.record_of(k)}, then run this command again"
            return self.finish("waiting", drive_path, self.record_of(k))
        sha = file_hash(resp_path)
        for f in self.files:
            if f["role"] == "response" and f["sha256"] == sha:
                raise ExternalError(f"{resp_path} is the same file as {f['file']} (SHA-256 {sha[:12]}...), "
                                    f"already used for iteration {f['iteration']}: a response arrived twice")
        run = e.run
        resp = read_response(resp_path, channels=run.chans, fs=run.fs, n_samples=run.n,
                             optional=PLATE_CHANNELS if e.nominal is not None else (),
                             units=run.target.units)
        self._check_new_recording(k, drive_path, resp_path, resp)
        try:
            check_recorded(run, resp)     # the lab's rig should have stopped: the run file stays as it was
        except RigAbortError as exc:
            e.message = (f"iteration {k}: {resp_path.name}: {exc}; not used (the run file is unchanged: "
                         f"replay {drive_path.name}, or raise the level and run again)")
            return self.finish("aborted", drive_path, self.record_of(k))
        planned = e.plan(k)
        if planned.refusal:             # cannot happen: drive k was checked before it was written
            raise ExternalError(planned.refusal)
        e.measure(planned, resp)
        self.files.append({"iteration": k, "role": "response", "file": resp_path.name, "sha256": sha,
                           "received_utc": _utc()})
        if e.status == "converged":
            return self.converged(k)
        return self.next_drive(k + 1)

    def _check_files(self, k: int, drive_path: Path) -> None:
        """Refuse a pending drive that changed, a response to a later drive, or a used one that
        changed."""
        rec = {f["iteration"]: f for f in self.files if f["role"] == "drive"}
        if not drive_path.exists() or file_hash(drive_path) != rec[k]["sha256"]:
            raise ExternalError(f"{drive_path} is missing or changed since it was written (SHA-256 "
                                f"{rec[k]['sha256'][:12]}...): restore it")
        got = {f["iteration"]: f for f in self.files if f["role"] == "response"}
        for j, paths in sorted(_scan_responses(self.directory).items()):
            if j > k:
                raise ExternalError(f"{paths[0]} answers drive {j}, which has not been written: waiting for "
                                    f"{response_stem(k)} (drive {k}); remove it")
            if j < k and j in got:
                for p in paths:
                    if p.name == got[j]["file"] and file_hash(p) != got[j]["sha256"]:
                        raise ExternalError(f"{p} was already used for iteration {j} and has changed since; "
                                            "restore it (the next response is " f"{response_stem(k)})")

    def _check_new_recording(self, k: int, drive_path: Path, resp_path: Path, resp: TimeHistory) -> None:
        """Refuse a response (nearly) the same as an earlier one while the drives differ: a new
        recording of an earlier drive saved under this drive's name.  The response's change
        (relative rms of the difference, the largest over its channels) must be at least
        :data:`MIN_RESPONSE_CHANGE` of the drives' change."""
        from ..io import read_timehistory_any

        run = self.engine.run
        chans = tuple(run.chans)
        y = resp.select(chans).data
        u = None
        for f in self.files:
            j = f["iteration"]
            p, dp = self.directory / f["file"], self.directory / drive_name(j)
            if f["role"] != "response" or j >= k or not p.is_file() or not dp.is_file():
                continue
            if u is None:
                u = read_timehistory_any(drive_path).data
            uj = read_timehistory_any(dp).data
            if uj.shape != u.shape:
                continue
            du = float(np.max(_rel_rms(u, uj)))
            if not du > 0:
                continue                      # the same drive: the same response is expected
            yj = read_response(p, channels=chans, fs=run.fs, n_samples=run.n).data
            dy = float(np.max(_rel_rms(y, yj)))
            if dy < MIN_RESPONSE_CHANGE * du:
                raise ExternalError(
                    f"{resp_path} is nearly the same as {p.name} (responses differ by {100 * dy:.3g} % rms, "
                    f"drives {drive_path.name} and {dp.name} by {100 * du:.3g} %): a new recording of "
                    f"drive {j}? play {drive_path.name} and record {resp_path.stem} again")

    def converged(self, k: int) -> ExternalStep:
        from .drivefile import drive_check_record, write_drive_file

        e = self.engine
        written: list[Path] = []
        with _undo_on_failure(written):
            final = write_drive_file(self.directory / FINAL_DRIVE, e.drive_th,
                                     drive_check_record(e.drive_th, self.hs, e.cfg.limits, iteration=k,
                                                        taper_s=e.cfg.taper_s,
                                                        error_window_s=e.run.error_window_s), force=True)
            written.append(final)
            self.files.append({"iteration": k, "role": "final_drive", "file": final.name,
                               "sha256": file_hash(final), "written_utc": _utc()})
            self.save(True, None)
        return self.finish("converged", final=final)


@contextmanager
def _undo_on_failure(written: list[Path]) -> Iterator[None]:
    """One call's files are a transaction with the run file: when anything fails before the run
    file is saved (a full disk, Ctrl-C), the files this call wrote (``written``: the drive, its
    safety sidecar, the final drive) are removed, so that the folder and the run file agree and
    the next call, once the cause is fixed, starts from the saved state as if this call had not
    run (the command line's message says nothing was left behind)."""
    try:
        yield
    except BaseException:
        for p in written:
            with suppress(FileNotFoundError):
                p.unlink()
        raise
