"""What an iteration run returns: one record per drive played and the result."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Mapping

from plant.signals import TimeHistory

__all__ = ["IterationRecord", "IterationResult"]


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
    :class:`rpc.iteration.ImprovedLaw`.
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

    _KEYS = ("iteration", "error_pct", "psd_error_pct", "peak_error_pct", "damage_ratio",
             "max_error_pct", "mean_error_pct", "step", "accepted", "limits", "max_current_a",
             "current_saturated")

    def to_dict(self) -> dict[str, Any]:
        """The JSON/run-file form (these keys in this order, ``trac`` after ``peak_error_pct``
        when set; ``step_next`` only when set)."""
        out = {k: getattr(self, k) for k in self._KEYS}
        if self.trac is not None:
            out = {**{k: out[k] for k in self._KEYS[:4]}, "trac": self.trac,
                   **{k: out[k] for k in self._KEYS[4:]}}
        if self.step_next is not None:
            out["step_next"] = self.step_next
        if self.max_force_n is not None:
            out["max_force_n"] = self.max_force_n
        if self.preplay is not None:
            out["preplay"] = self.preplay
        if self.predicted_error_pct is not None:
            out["predicted_error_pct"] = self.predicted_error_pct
        if self.line_gain_next is not None:
            out["line_gain_next"] = self.line_gain_next
        if self.model_next is not None:
            out["model_next"] = self.model_next
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "IterationRecord":
        """Inverse of :meth:`to_dict` (a run file's history entry; one without ``trac``, written
        before it, gives ``trac=None``)."""
        return cls(**{k: d[k] for k in cls._KEYS}, step_next=d.get("step_next"), trac=d.get("trac"),
                   max_force_n=d.get("max_force_n"), preplay=d.get("preplay"),
                   predicted_error_pct=d.get("predicted_error_pct"), line_gain_next=d.get("line_gain_next"),
                   model_next=d.get("model_next"))


@dataclass(frozen=True)
class IterationResult:
    """Outcome of :func:`rpc.iteration.iterate`.

    ``records`` has one :class:`IterationRecord` per drive played; ``history`` is the same as
    dicts (:meth:`IterationRecord.to_dict`), the form the JSON summary and the run file use.
    """

    converged: bool
    iterations: int
    method: str
    controller: str
    records: tuple[IterationRecord, ...]
    drive: TimeHistory | None
    responses: TimeHistory | None
    limits_ok: bool
    message: str
    channels: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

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

    @cached_property
    def history(self) -> list[dict[str, Any]]:
        """One dict per drive played (see :class:`IterationRecord`)."""
        return [r.to_dict() for r in self.records]

    def summary(self) -> dict[str, Any]:
        """JSON summary (names scripts rely on: converged, iterations, method, controller,
        history[].error_pct, limits_ok)."""
        return {"converged": self.converged, "iterations": self.iterations, "method": self.method,
                "controller": self.controller, "limits_ok": self.limits_ok, "message": self.message,
                "channels": list(self.channels), "history": self.history,
                **{k: v for k, v in self.meta.items() if k in ("gain", "tol_pct", "band_hz",
                                                                "max_iter", "limits", "run_time_s",
                                                                "taper_s", "error_window_s",
                                                                "aborted")}}
