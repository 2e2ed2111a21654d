"""Inner loops of the four-poster and the closed-loop rig simulator.

- :class:`NLC` (Near input-output linearising control, Eq 15-19) and :class:`PID` (PID + Delta-p,
  Eq 21): one controller per actuator, digital at the control rate with zero-order hold.
- :class:`Rig`: the compiled closed-loop simulation of the four actuators carrying the bus.
- :class:`AbortLevels` (:mod:`innerloop.abort`): levels the rig checks at every control sample;
  a run that leaves one is ramped down to rest and raises :class:`RigAbortError`.
"""

from .controllers import NLC, PID, Controller, OpenLoop, controller_from_name, nlc_gains_from_poles
from .references import reference_from_drive, step_reference, tanh_step
from .rig import DEFAULT_RIG, RIG_NAMES, Rig, RigLimitError, RigResult, make_rig, realistic_rig, rig_controller
from .abort import AbortLevels, RigAbortError

__all__ = ["NLC", "PID", "OpenLoop", "Controller", "controller_from_name", "nlc_gains_from_poles",
           "Rig", "RigResult", "RigLimitError", "realistic_rig", "make_rig", "rig_controller", "RIG_NAMES",
           "DEFAULT_RIG", "reference_from_drive", "step_reference", "tanh_step", "AbortLevels", "RigAbortError"]
