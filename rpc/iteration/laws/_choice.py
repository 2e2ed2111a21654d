"""Which model makes the improved law's step: an ordered list of named guards, each with its reason.

Two lists.  :data:`RUN_GUARDS` decide once, when a run starts, whether the physical model of the
specimen serves it at all (:func:`physical_model_for`).  :data:`STEP_GUARDS` decide, at every
step, whether the physical model makes this one: they are checked in order on a
:class:`PhysicalTrial`, which does the work a guard needs (the fit, the step's start, the Newton
step) only when that guard is reached; the first guard that does not hold hands the step to the
grey-box, and its name and reason go into the step's report.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from plant.channels import BUS_CHANNELS
from plant.errors import ToolkitError
from plant.parameters import BusParameters

from .._lawsettings import LawSettings
from ..models.physical import load_specimen

__all__ = ["Guard", "RUN_GUARDS", "STEP_GUARDS", "physical_model_for", "PhysicalTrial", "choose"]


@dataclass(frozen=True)
class Guard:
    """A condition a model must meet: ``name``, ``reason`` (why it is there) and ``holds``."""

    name: str
    reason: str
    holds: Callable[[Any], bool]


@dataclass(frozen=True)
class RunFacts:
    """What the run guards look at: the settings, the response channels, the record's samples
    (lead-in and lead-out included) and the nominal bus (None: none given)."""

    cfg: Any
    channels: tuple[str, ...]
    n_samples: int
    nominal: BusParameters | None
    law: LawSettings


RUN_GUARDS: tuple[Guard, ...] = (
    Guard("improved law", "the classic law has no model of the rig", lambda r: r.cfg.method == "improved"),
    Guard("specimen given", "--specimen none asks for the grey-box alone", lambda r: r.nominal is not None),
    Guard("bus channels", "the model bus gives the bus's channels only (plant.channels.BUS_CHANNELS)",
          lambda r: all(c in BUS_CHANNELS for c in r.channels)),
    Guard("record length", "each model evaluation is a whole-record bus run: records over "
                           "max_specimen_samples (128 s) use the grey-box",
          lambda r: r.n_samples <= r.law.max_specimen_samples),
)


def physical_model_for(settings: Any, channels, n_samples: int,
                       law: LawSettings) -> BusParameters | None:
    """The nominal bus of a run's physical model (:func:`~rpc.iteration.models.physical.load_specimen`
    of ``settings.specimen``), or None when a run guard does not hold."""
    nominal = load_specimen(settings.specimen) if settings.method == "improved" else None
    facts = RunFacts(settings, tuple(channels), int(n_samples), nominal, law)
    return nominal if all(g.holds(facts) for g in RUN_GUARDS) else None


class PhysicalTrial:
    """The physical model tried for one step of the law (:class:`~rpc.iteration.laws.ImprovedLaw`):
    each property does its work once, when a guard first asks for it.  A model bus or rig that
    cannot run (a :class:`~plant.errors.ToolkitError`) fails the guard that asked.

    Attributes
    ----------
    failure : str or None
        The error of a model run that failed.
    residual_pct : float
        The fit's residual (% of the responses), after :meth:`fits`.
    dU, leaves : ndarray, float
        The Newton step and the fraction of the error it leaves, after :meth:`steps`.
    """

    def __init__(self, law: Any) -> None:
        self.law = law
        self.failure: str | None = None
        self.residual_pct = float("inf")
        self.dU: np.ndarray | None = None
        self.leaves = 1.0
        self._inputs: list | None = None

    def _run(self, work: Callable[[], Any]) -> bool:
        try:
            work()
        except ToolkitError as exc:            # the model bus or rig cannot run on these pairs
            self.failure = str(exc)
            return False
        return True

    def fits(self) -> bool:
        """Fit the bus to the pairs (its residual kept)."""
        def work() -> None:
            self._inputs = self.law.physical.inputs(self.law.st.plate_pairs)
            self.residual_pct = self.law.fit_physical(self._inputs)
        return self._run(work)

    def starts(self) -> bool:
        """The step's start on the best pair (output factor, servo model, plate response)."""
        return self._run(lambda: self.law.start_physical(self._inputs, fit_servo=True))

    def steps(self) -> bool:
        """The Newton step on the model (never fails: a run that fails ends its sweeps)."""
        self.dU, self.leaves = self.law.physical.step(self.law.st.E_best, self.law.greybox.Hinv,
                                                      self.law.apply)
        return True


STEP_GUARDS: tuple[Guard, ...] = (
    Guard("plates", "the model bus runs on the measured plates: every pair must come with them",
          lambda t: t.law.physical is not None),
    Guard("not retired", "a drive made on the physical model made the error grow past the drift "
                         "margin: it is not trusted again in this run",
          lambda t: not t.law.st.specimen_retired),
    Guard("fits", "the model bus runs on every pair (a bus that cannot run: no model)",
          lambda t: t.fits()),
    Guard("trust", "the error is over specimen_trust x the fit's residual: nearer its own miss the "
                   "model's steps chase what it cannot resolve",
          lambda t: t.law.st.best_err >= t.law.cfg.specimen_trust * t.residual_pct),
    Guard("starts", "the model bus and the servo model run on the best pair",
          lambda t: t.starts()),
    Guard("step", "its Newton step leaves at most specimen_fallback of the error (else the model "
                  "does not explain the rig)",
          lambda t: t.steps() and t.leaves <= t.law.cfg.specimen_fallback),
)


def choose(trial: PhysicalTrial) -> Guard | None:
    """The first of :data:`STEP_GUARDS` that does not hold for ``trial`` (None: the physical
    model makes the step, ``trial.dU``)."""
    for guard in STEP_GUARDS:
        if not guard.holds(trial):
            return guard
    return None
