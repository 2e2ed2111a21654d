"""The iteration engine: start or resume a run, check and play one drive, save, finish.

Both loops drive one :class:`IterationEngine`, so a change to the law or to a step is made once:

- the simulated loop (:func:`rpc.iteration.iterate`) plays each drive on the rig in-process;
- the external loop (:func:`rpc.lab.iterate_external`) writes each drive to a file, returns, and
  on its next call reads the lab's response file.

A run: :meth:`IterationEngine.prepare` fixes the problem (the target, the record, the limits,
the settings a resumed run must match, whether the physical model serves it); :meth:`start` (an
FRF) or :meth:`resume` (a run file) makes the law; then, drive by drive, :meth:`plan` checks the
next drive (limits, pre-play prediction, the law's limit retreat), the caller plays it and
:meth:`measure` records what it gave (or :meth:`aborted` / :meth:`stopped`); :meth:`save` writes
the run file and :meth:`finish` / :meth:`result` give the outcome.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from plant.channels import drive_channels
from plant.signals import TimeHistory

from ._accept import accept_message, acceptance_summary
from ._lawsettings import DEFAULT, LawSettings
from ._lines import record_frf
from ._preplay import aborted_run, preplay_line
from ._records import IterationRecord, IterationResult, IterationStatus
from ._settings import IterationError, IterationSettings, check_band_lines
from ._state import load_state, played_name, save_state
from ._step import RunSetup, StepOutcome, check_retreating, drive_history, keeps_result, \
    measure_step, result_iteration, setup_run
from ._target import prepare_target
from .laws import physical_model_for

__all__ = ["IterationEngine", "PlannedDrive", "converged_message", "not_converged_message"]

Progress = Callable[[str], None]


@dataclass(frozen=True)
class PlannedDrive:
    """The next drive, checked: iteration ``k``, the law's spectrum ``U``, the drive in time
    ``u`` (4, n) m, its check ``chk`` and ``refusal`` (empty when it may be played)."""

    k: int
    U: np.ndarray
    u: np.ndarray
    chk: dict[str, Any]
    refusal: str

    def history(self, run: RunSetup) -> TimeHistory:
        return drive_history(run, self.u)


def converged_message(k: int, record: IterationRecord, cfg: IterationSettings) -> str:
    if record.acceptance:
        return f"converged in {k} iterations: {accept_message(record.acceptance)}"
    return (f"converged in {k} iterations: max rms error {record.max_error_pct:.2f} % <= "
            f"{cfg.tol_pct:g} %")


def not_converged_message(k_done: int, records, cfg: IterationSettings) -> str:
    if records and records[-1].acceptance:
        return f"not converged after {k_done} iterations: {accept_message(records[-1].acceptance, True)}"
    last = records[-1].max_error_pct if records else float("nan")
    return f"not converged after {k_done} iterations: max rms error {last:.2f} % > {cfg.tol_pct:g} %"


class IterationEngine:
    """One run of the iteration (see the module's doc).

    Attributes
    ----------
    run : RunSetup
        The run's fixed problem.
    settings_record : dict
        What a resumed run must match (the run file's ``settings``).
    nominal : BusParameters or None
        The physical model's nominal bus (None: the grey-box alone).
    law : Law
        The law (after :meth:`start` or :meth:`resume`).
    records : list of IterationRecord
        One per drive played.
    U : ndarray
        The next drive's spectrum; ``k_done`` the drives played.
    status : IterationStatus or None
        None while the run goes on.
    message : str
    abort, abort_signals : dict
        The record and the signals of an aborted drive.
    """

    def __init__(self, run: RunSetup, settings_record: dict[str, Any], nominal: Any,
                 progress: Progress | None = None, servo: Any = None) -> None:
        self.run, self.settings_record, self.nominal, self.servo = run, settings_record, nominal, servo
        self.rig: Any = None            # the simulated rig, when the run has one
        self.vehicle: dict[str, str] | None = None   # its vehicle's record (plant.vehicles)
        self.say: Progress = progress or (lambda m: None)
        self.t_start = time.perf_counter()
        self.law: Any = None
        self.records: list[IterationRecord] = []
        self.U: np.ndarray | None = None
        self.k_done = 0
        self.drive_th: TimeHistory | None = None
        self.resp_th: TimeHistory | None = None
        self.status: IterationStatus | None = None
        self.message = ""
        self.abort: dict[str, Any] | None = None
        self.abort_signals: dict[str, TimeHistory] = {}
        # the record of each drive played (rpc.iteration._state.PLAYED_DTYPE): the arrays not yet
        # in the run file (normally the last drive's), and the file holding the others
        self._played: dict[str, np.ndarray] = {}
        self._carry: tuple[Path | None, list[str]] = (None, [])

    # -- the run's problem ---------------------------------------------------------------------
    @classmethod
    def prepare(cls, target: TimeHistory, cfg: IterationSettings, controller: str, half_stroke: float,
                rated_current: float, rig: Any = None, progress: Progress | None = None,
                law_cfg: LawSettings = DEFAULT) -> "IterationEngine":
        """The engine for ``target`` (prepared here: :func:`prepare_target`) under ``cfg``; the
        limits are ``rig``'s (:func:`rpc.iteration._step.setup_run`)."""
        yt = prepare_target(target, cfg.channels, cfg.band)
        run = setup_run(yt, cfg, controller, half_stroke, rated_current, rig)
        run.law_cfg = law_cfg
        check_band_lines(cfg.band, run.f)
        rec = run.settings_record()
        # the physical model of the specimen serves the run when every run guard holds; its cost
        # is a run over the record the law works on, lead-in, lead-out and rest included
        nominal = physical_model_for(cfg, run.chans, run.n, law_cfg)
        rec["specimen"] = None if nominal is None else nominal.source_hash
        return cls(run, rec, nominal, progress)

    @property
    def cfg(self) -> IterationSettings:
        return self.run.cfg

    def _law_class(self):
        return self.run.law_class

    def _attach_models(self) -> None:
        if self.nominal is not None:
            self.law.use_specimen(self.nominal, self.run.chans, self.servo)

    # -- start and resume ---------------------------------------------------------------------
    def start(self, frf: Any) -> None:
        """A fresh run on the identified ``frf`` (:class:`identification.FrequencyResponse`)."""
        run, cfg = self.run, self.cfg
        model = record_frf(frf, run.chans, run.f, run.inb, cfg.band, self.say, units=run.target.units)
        self.law = self._law_class().start(model, gain=cfg.gain, weights=cfg.weight_array(),
                                           band_lines=run.inb, cfg=run.law_cfg)
        self._attach_models()
        self.U, self.k_done = self.law.first_drive(run.Yt), 0

    def resume(self, state_path: str | Path, check: Callable[[dict, dict, Any], None]) -> dict[str, Any]:
        """Continue the run saved in ``state_path`` (``check(saved_settings, settings_record,
        path)`` refuses other settings or inputs); returns the saved state (its run entries)."""
        st, saved, hist, self.drive_th, self.resp_th = load_state(state_path)
        check(saved, self.settings_record, state_path)
        self._carry = (Path(state_path), list(st.get("played_arrays") or ()))
        if st.get("content_sha256") is None:
            self.say(f"warning: {state_path} has no SHA-256 of its content (a run file of an earlier "
                     f"version): it is resumed unchecked")
        self._restore_rig(st.get("rig_state"), state_path)
        self.records = [IterationRecord.from_dict(h) for h in hist]
        run = self.run
        self.law = self._law_class().from_record(st, weights=self.cfg.weight_array(), band_lines=run.inb,
                                                 cfg=run.law_cfg)
        self._attach_models()
        self.U, self.k_done = st["U"], int(st["k"])
        self.message = str(st.get("message") or "")
        if st.get("converged"):
            self.status = IterationStatus.CONVERGED
        elif not bool(st.get("limits_ok", True)):
            self.status = IterationStatus.ABORTED if st.get("aborted") else IterationStatus.STOPPED
        return st

    def _restore_rig(self, rig_state: Any, state_path: str | Path) -> None:
        """The simulated rig continues where the saved run left it (the realistic rig's oil
        temperature and noise run counter), so that the resumed run is the uninterrupted one."""
        rig = self.rig
        if rig is None or not hasattr(rig, "restore_carried_state"):
            return
        if rig_state is None:
            if rig.carried_state():
                self.say(f"warning: {state_path} does not hold the rig's state (a run file of an earlier "
                         f"version): the {rig.rig_name} rig restarts with cold oil and its first noise "
                         f"run, so the resumed drives differ from an uninterrupted run")
            return
        try:
            rig.restore_carried_state(rig_state)
        except ValueError as exc:
            raise IterationError(f"cannot resume from {state_path}: its rig state: {exc}") from None

    def replay_abort(self) -> None:
        """A resumed run whose last drive aborted plays it again (the levels may differ now)."""
        self.status, self.message = None, ""

    # -- one drive ------------------------------------------------------------------------------
    def base(self) -> tuple[TimeHistory, TimeHistory] | None:
        """The run's result so far (drive, responses), the pre-play prediction's base."""
        return None if self.drive_th is None else (self.drive_th, self.resp_th)

    def plan(self, k: int) -> PlannedDrive:
        """Drive ``k`` checked (:func:`rpc.iteration._step.check_retreating`); when it is
        refused (``refusal``) the caller stops the run (:meth:`stopped`)."""
        U, u, chk, over = check_retreating(self.run, self.U, k, self.law, self.base(), self.say)
        self.U = U
        if not over:
            self.say(preplay_line(k, chk.get("preplay")))
        return PlannedDrive(k, U, u, chk, over)

    def measure(self, planned: PlannedDrive, out: TimeHistory, drive: TimeHistory | None = None) -> StepOutcome:
        """What the played drive ``planned`` gave (``out`` its measured responses): its record,
        the result kept when it is the best, the law's next drive, and the run's status when it
        must stop (converged, or a current or force over its limit).  ``drive``: the drive as
        played, if already made."""
        step = measure_step(self.run, self.law, planned.k, planned.U, planned.chk, out)
        self.records.append(step.record)
        drive = drive if drive is not None else planned.history(self.run)
        self._played[played_name("response", planned.k)] = step.response.data
        self._played[played_name("drive", planned.k)] = drive.data
        if keeps_result(self.records, self.cfg.method):     # the best drive played, never a rejected one
            self.drive_th, self.resp_th = drive, step.response
        self.U, self.k_done = step.U_next, planned.k
        self.say(step.line)
        if step.current_message:
            self.stopped(step.current_message)
        elif step.converged:
            self.status = IterationStatus.CONVERGED
            self.message = converged_message(planned.k, step.record, self.cfg)
        return step

    def stopped(self, message: str) -> None:
        """The run stops at a limit (``message`` says which)."""
        self.status, self.message = IterationStatus.STOPPED, message
        self.say(message)

    def aborted(self, k: int, drive: TimeHistory, exc: Any) -> None:
        """Drive ``k`` left an abort level while it played (``exc``: :class:`innerloop.RigAbortError`)."""
        self.abort, self.abort_signals, self.message = aborted_run(self.run, k, drive, exc)
        self.status = IterationStatus.ABORTED
        self.say(self.message)

    # -- save and finish ----------------------------------------------------------------------------
    def state(self, done: bool) -> dict[str, Any]:
        """The run file's state: the run's entries and the law's."""
        st = self.status
        rig = self.rig
        rig_state = rig.carried_state() if rig is not None and hasattr(rig, "carried_state") else None
        return {"U": self.U, **self.law.record(), "k": self.k_done, "done": done, "rig_state": rig_state,
                "message": self.message if done else "",
                "limits_ok": st not in (IterationStatus.STOPPED, IterationStatus.ABORTED) if done else True,
                "converged": st == IterationStatus.CONVERGED if done else False,
                "aborted": self.abort if done else None}

    def save(self, path: str | Path | None, done: bool, extra_meta: dict[str, Any] | None = None) -> None:
        """Write the run file ``path`` (nothing when None); with it the record of each drive
        played (its responses and drive, :data:`rpc.iteration._state.PLAYED_DTYPE`), the new ones
        from memory, the others carried from the run file they were saved in."""
        if path is None:
            self._played.clear()          # nowhere to keep them: not held
            return
        run = self.run
        meta = {**({"vehicle": self.vehicle} if self.vehicle else {}), **self.acceptance_meta()}
        rig_name = getattr(self.rig, "rig_name", None)
        if rig_name:
            meta["rig"] = rig_name
        src, carried = self._carry
        carried = [n for n in carried if n not in self._played]
        layout = {"fs": run.fs, "response_channels": list(run.chans), "response_units": list(run.target.units),
                  "drive_channels": list(drive_channels()), "drive_units": ["m"] * 4,
                  "iterations": sorted({int(n.rsplit("_", 1)[1]) for n in [*carried, *self._played]})}
        save_state(path, self.state(done), self.settings_record, [r.to_dict() for r in self.records],
                   run.target, self.drive_th, self.resp_th, extra_meta={**meta, **(extra_meta or {})},
                   extra_signals=self.abort_signals, played=self._played,
                   carry=(src, carried) if carried else None, played_layout=layout)
        self._carry = (Path(path), sorted([*carried, *self._played]))
        self._played = {}

    def finish(self) -> None:
        """After the last drive: a run that neither converged nor stopped ran out of drives; its
        message says which drive is the result when it is not the last."""
        if self.status is None:
            self.status = IterationStatus.NOT_CONVERGED
        if not self.message:
            self.message = not_converged_message(self.k_done, self.records, self.cfg)
        if self.status == IterationStatus.CONVERGED or not self.records:
            return
        best = result_iteration(self.records, self.cfg.method)
        if best != self.records[-1].iteration:
            self.message += f" (result: the best drive, iteration {best})"

    def acceptance_meta(self) -> dict[str, Any]:
        """With acceptance criteria: ``accept`` (their settings), ``last_to_hold`` and
        ``held_from`` over the drives played (:func:`acceptance_summary`); else empty."""
        acc = self.cfg.accept
        return {} if acc is None else {"accept": acc.to_dict(), **acceptance_summary(self.records)}

    def result(self, controller: str, status: "IterationStatus | str | None" = None) -> IterationResult:
        """The run's outcome so far (``status``: instead of the engine's, e.g. WAITING)."""
        cfg, run = self.cfg, self.run
        meta = {"gain": cfg.gain, "tol_pct": cfg.tol_pct, "band_hz": list(cfg.band),
                "max_iter": int(cfg.max_iter), "limits": cfg.limits,
                "run_time_s": time.perf_counter() - self.t_start, "taper_s": cfg.taper_s,
                "error_window_s": run.error_window_s, "pad_samples": int(run.pad),
                "test_samples": int(run.target.n_samples),
                "half_stroke_m": run.half_stroke}      # the stroke the drives were checked against
        if self.vehicle:
            meta["vehicle"] = self.vehicle
        meta.update(self.acceptance_meta())
        status = IterationStatus(status) if status else (self.status or IterationStatus.NOT_CONVERGED)
        return IterationResult(status=status, iterations=len(self.records), method=cfg.method,
                               controller=controller, records=tuple(self.records), drive=self.drive_th,
                               responses=self.resp_th, message=self.message, channels=run.chans,
                               meta=meta, abort=self.abort)
