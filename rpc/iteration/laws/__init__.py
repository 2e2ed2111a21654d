"""The two iteration laws, each an object that makes the first drive and every next one.

- :class:`ClassicLaw` (:mod:`.classic`): a fixed fraction of the inverse FRF's correction;
- :class:`ImprovedLaw` (:mod:`.improved`): Newton steps on a model of the rig
  (:mod:`rpc.iteration.models`) chosen by named guards (:mod:`._choice`), with one step control
  and one acceptance rule (:mod:`._control`).

A law keeps everything it remembers in one state dataclass (:mod:`._state`), the run file's
state; the engine (:mod:`rpc.iteration._engine`) plays the drives and asks the law for the next.
"""

from ._base import Law, LawStep, Played
from ._choice import RUN_GUARDS, STEP_GUARDS, Guard, physical_model_for
from ._control import Acceptance, StepControl, identification_line_gain, line_gain_from_miss, \
    miss_line_gain
from ._state import ClassicState, ImprovedState, LawState
from .classic import ClassicLaw
from .improved import ImprovedLaw, smoothed

LAWS: dict[str, type[Law]] = {"classic": ClassicLaw, "improved": ImprovedLaw}

__all__ = ["Law", "LawStep", "Played", "ClassicLaw", "ImprovedLaw", "LAWS", "LawState", "ClassicState",
           "ImprovedState", "StepControl", "Acceptance", "Guard", "RUN_GUARDS", "STEP_GUARDS",
           "physical_model_for", "identification_line_gain", "line_gain_from_miss", "miss_line_gain",
           "smoothed"]
