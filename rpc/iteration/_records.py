"""What an iteration run returns: one record per drive played, the run's status and the result."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Mapping

from plant.signals import TimeHistory

__all__ = ["IterationRecord", "IterationResult", "IterationStatus"]


class IterationStatus(StrEnum):
    """How a run (or one call of the external loop) ended; one set for the simulated and the
    external rig.  A member is its string (``IterationStatus.CONVERGED == "converged"``).

    Attributes
    ----------
    CONVERGED : every channel's rms error is within the tolerance.
    NOT_CONVERGED : ``max_iter`` drives played without converging.
    STOPPED : a drive over a limit (not played, not written), the rig out of its envelope, or a
        valve current or actuator force over its limit after a drive.
    ABORTED : a drive left an abort level while it played (the rig ramped down to rest; the
        record of the abort is :attr:`IterationResult.abort`).
    WAITING : the external loop waits for the lab to play a drive and record its response.

    Examples
    --------
    >>> from rpc import IterationStatus
    >>> IterationStatus("stopped") is IterationStatus.STOPPED, IterationStatus.CONVERGED == "converged"
    (True, True)
    """

    CONVERGED = "converged"
    NOT_CONVERGED = "not_converged"
    STOPPED = "stopped"
    ABORTED = "aborted"
    WAITING = "waiting"


@dataclass(frozen=True)
class IterationRecord:
    """One drive played (iteration 1 is ``u0``).

    ``error_pct`` (channel -> rms error % of target rms, in band), ``psd_error_pct``,
    ``peak_error_pct``, ``trac`` (channel -> time response assurance criterion, 1 = the target's
    waveform up to a scale; None in run files written before it), ``damage_ratio`` (channel -> {"m3", "m5", "m8"}: achieved/target),
    ``max_error_pct``/``mean_error_pct`` over the channels, ``step`` the step the drive was made
    with, ``accepted`` (improved: False when the error grew), ``limits`` (peak position, velocity
    and acceleration per corner), ``max_current_a`` (per corner, None when the simulation does
    not report it), ``current_saturated``, ``max_force_n`` (per corner max |A_b p_b - A_t p_t|,
    None when not reported), ``preplay`` (the drive's predicted response beside the target's and
    the played one: ``predicted_peak``, ``predicted_rms``, ``target_peak``, ``target_rms``,
    ``played_peak``, ``played_rms``, each channel -> value, band-limited on the test part; None
    in run files written before it) and, improved only, ``step_next``, ``predicted_error_pct``
    (channel -> the rms error % the law's model predicted for this drive, on the same test part
    and band as ``error_pct``) and ``line_gain_next`` (the next step's line gain weighted by the
    error it corrects, 1 = a full step on every line; None in run files written before it) and
    ``model_next`` (the model the next step was made on: ``"specimen"``, the physical model of
    the specimen, or ``"grey-box"``; None in run files written before it); see
    :class:`rpc.iteration.ImprovedLaw`.  ``acceptance`` (a run with acceptance criteria,
    ``--accept``; else None): criterion name (``rms``, ``peak``, ``damage``, ``damage(m=3)``) ->
    ``holds`` (bool), ``worst`` (the worst channel's value: rms or |peak| error %, or the damage
    ratio), ``channel``, ``limit`` (that channel's: % or ``[low, high]``), ``unit`` (``%`` or
    ``ratio``) and, damage, ``m`` (:meth:`rpc.iteration.AcceptCriteria.evaluate`).
    """

    iteration: int
    error_pct: Mapping[str, float]
    psd_error_pct: Mapping[str, float]
    peak_error_pct: Mapping[str, float]
    damage_ratio: Mapping[str, Mapping[str, float]]
    max_error_pct: float
    mean_error_pct: float
    step: float
    accepted: bool
    limits: Mapping[str, list[float]]
    max_current_a: list[float] | None
    current_saturated: bool
    step_next: float | None = None
    trac: Mapping[str, float] | None = None
    max_force_n: list[float] | None = None
    preplay: Mapping[str, Mapping[str, float]] | None = None
    predicted_error_pct: Mapping[str, float] | None = None
    line_gain_next: float | None = None
    model_next: str | None = None
    acceptance: Mapping[str, Mapping[str, Any]] | None = None

    _KEYS = ("iteration", "error_pct", "psd_error_pct", "peak_error_pct", "damage_ratio",
             "max_error_pct", "mean_error_pct", "step", "accepted", "limits", "max_current_a",
             "current_saturated")
    #: written only when set, in this order (after the keys above)
    _OPTIONAL = ("step_next", "max_force_n", "preplay", "predicted_error_pct", "line_gain_next",
                 "model_next", "acceptance")

    def to_dict(self) -> dict[str, Any]:
        """The JSON/run-file form (these keys in this order, ``trac`` after ``peak_error_pct``
        when set; ``step_next`` only when set)."""
        out = {k: getattr(self, k) for k in self._KEYS}
        if self.trac is not None:
            out = {**{k: out[k] for k in self._KEYS[:4]}, "trac": self.trac,
                   **{k: out[k] for k in self._KEYS[4:]}}
        for k in self._OPTIONAL:
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "IterationRecord":
        """Inverse of :meth:`to_dict` (a run file's history entry; one without ``trac``, written
        before it, gives ``trac=None``)."""
        return cls(**{k: d[k] for k in cls._KEYS}, trac=d.get("trac"),
                   **{k: d.get(k) for k in cls._OPTIONAL})


@dataclass(frozen=True)
class IterationResult:
    """Outcome of :func:`rpc.iteration.iterate` (and of a call of the external loop).

    Attributes
    ----------
    status : IterationStatus
        How the run ended; :attr:`converged` and :attr:`limits_ok` are read from it.
    iterations : int
        Drives played (u0 is the first).
    method, controller : str
        The law ("classic" or "improved") and the inner loop ("nlc", "pid" or "external").
    records : tuple of IterationRecord
        One per drive played; :attr:`history` is the same as dicts (the JSON and run-file form).
    drive, responses : TimeHistory or None
        The result: the drive of :func:`rpc.iteration._step.result_iteration` (the last drive
        accepted; the improved law's of least error) as played, the whole record (lead-in and
        lead-out included: :meth:`test_part` cuts them), and its measured responses.
    message : str
        One line saying how the run ended.
    channels : tuple of str
        The response channels iterated.
    meta : dict
        The settings the run used (gain, tol_pct, band_hz, max_iter, limits, taper_s), its time
        (run_time_s) and the record's layout (error_window_s, pad_samples, test_samples,
        half_stroke_m); with acceptance criteria ``accept``, ``last_to_hold`` and ``held_from``
        (:func:`rpc.iteration.acceptance_summary`).
    abort : dict or None
        Where a drive left an abort level (channel, value, level, unit, time_s, iteration), when
        the status is ABORTED.

    Examples
    --------
    >>> from rpc import iterate, read_target
    >>> res = iterate(read_target("road_response.h5").responses, controller="nlc",
    ...               method="improved")                                   # doctest: +SKIP
    >>> res.status, res.iterations, res.records[-1].max_error_pct          # doctest: +SKIP
    (<IterationStatus.CONVERGED: 'converged'>, 2, 1.21)
    """

    status: IterationStatus
    iterations: int
    method: str
    controller: str
    records: tuple[IterationRecord, ...]
    drive: TimeHistory | None
    responses: TimeHistory | None
    message: str
    channels: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)
    abort: dict[str, Any] | None = None

    @property
    def converged(self) -> bool:
        """Whether the run converged (:attr:`status`)."""
        return self.status == IterationStatus.CONVERGED

    @property
    def limits_ok(self) -> bool:
        """False when the run stopped at a limit or aborted (:attr:`status`)."""
        return self.status not in (IterationStatus.STOPPED, IterationStatus.ABORTED)

    def test_part(self, th: TimeHistory | None) -> TimeHistory | None:
        """``th`` (the drive or the responses, the whole record played) cut to the test part,
        the target's span (``meta['error_window_s']``)."""
        if th is None:
            return None
        cut = self.test_slice(th.n_samples)
        if cut.start == 0 and cut.stop == th.n_samples:
            return th
        return TimeHistory(th.data[:, cut], th.fs, th.names, th.units,
                           t0=th.t0 + cut.start / th.fs, meta=th.meta)

    def test_slice(self, n_samples: int) -> slice:
        """The test part's samples in a record of ``n_samples`` played: after the lead-in
        (``meta['pad_samples']``), the target's ``meta['test_samples']`` (a record padded to a
        fast FFT length has rest after its lead-out); without them, the record less its two pads."""
        pad = int(self.meta.get("pad_samples", 0))
        n_test = self.meta.get("test_samples")
        return slice(pad, pad + int(n_test) if n_test is not None else n_samples - pad)

    @property
    def history(self) -> list[dict[str, Any]]:
        """One dict per drive played (:meth:`IterationRecord.to_dict` of :attr:`records`)."""
        return [r.to_dict() for r in self.records]

    def summary(self) -> dict[str, Any]:
        """JSON summary (names scripts rely on: converged, iterations, method, controller,
        history[].error_pct, limits_ok; ``status`` the :class:`IterationStatus`; ``aborted``
        when a drive aborted; with acceptance criteria ``accept`` (their settings),
        ``last_to_hold`` and ``held_from``: :func:`rpc.iteration.acceptance_summary`)."""
        out = {"converged": self.converged, "iterations": self.iterations, "method": self.method,
               "controller": self.controller, "limits_ok": self.limits_ok, "message": self.message,
               "channels": list(self.channels), "history": self.history,
               **{k: v for k, v in self.meta.items() if k in ("gain", "tol_pct", "band_hz",
                                                               "max_iter", "limits", "run_time_s",
                                                               "taper_s", "error_window_s",
                                                               "vehicle", "accept",
                                                               "last_to_hold", "held_from")}}
        if self.abort is not None:
            out["aborted"] = self.abort
        out["status"] = str(self.status)
        return out
