"""The progress text of a law's step, made from what the step reports (the laws build no text)."""

from __future__ import annotations

from typing import Any, Mapping

__all__ = ["law_note"]


def law_note(report: Mapping[str, Any]) -> str:
    """The tail of an iteration's progress line for the law's step ``report``
    (:attr:`rpc.iteration.laws.LawStep.report`; empty for the classic law)."""
    if not report:
        return ""
    note = ""
    if not report["accepted"]:
        note = f" (error grew: back to iteration {report['best_iter']}, step {report['step']:.3g})"
        if report.get("retired"):
            note += "; the grey-box makes the steps from here"
    trial, refused = report.get("trial"), report.get("refused")
    if trial is None or (refused is not None and refused.name in ("plates", "not retired")):
        return note
    if trial.failure is not None:
        return note + f"; physical model failed ({trial.failure}): grey-box step"
    note += f"; specimen fit {trial.residual_pct:.2f} %"
    if refused is not None and refused.name == "trust":
        return note + (f"; the error is within {report['trust']:g} x the fit's residual: "
                       "grey-box step")
    choice = report["physical"].servo_choice
    if choice is not None:
        kept = "servo" if report["physical"].specimen.servo is not None else "linear"
        note += (f", plates {choice[0]:.2f} % off with the servo model, {choice[1]:.2f} % linear in "
                 f"the drives: {kept}")
    note += f", its step leaves {100 * trial.leaves:.3g} % of the error"
    return note + (" (grey-box step)" if refused is not None else "")
