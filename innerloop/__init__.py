"""Inner loops of the four-poster and the closed-loop rig simulator.

- :class:`NLC` (Near input-output linearising control, Eq 15-19) and :class:`PID` (PID + Delta-p,
  Eq 21): one controller per actuator, digital at the control rate with zero-order hold.
- :class:`Rig`: the compiled closed-loop simulation of the four actuators carrying the bus
  (:meth:`Rig.simulate` in one piece, :meth:`Rig.stream` segment by segment).
- :func:`play_drive`: a drive played segment by segment, keeping only the chosen responses at the
  drive's rate and the current and force peaks (long drives at bounded memory).
"""

from .controllers import NLC, PID, Controller, OpenLoop, controller_from_name, nlc_gains_from_poles
from .references import reference_from_drive, step_reference, tanh_step
from ._play import PlayedDrive, play_drive
from .rig import Rig, RigLimitError, RigResult, make_rig, realistic_rig

__all__ = ["NLC", "PID", "OpenLoop", "Controller", "controller_from_name", "nlc_gains_from_poles",
           "Rig", "RigResult", "RigLimitError", "realistic_rig", "make_rig", "reference_from_drive",
           "step_reference", "tanh_step", "play_drive", "PlayedDrive"]
