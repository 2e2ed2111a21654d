"""Drive iteration (time waveform replication, MTS "RPC") on a four-post rig, simulated or a lab's.

One call, :func:`iterate`, finds the four load-plate drives that make the rig reproduce a target's
responses (default: the four spindle vertical accelerations), frequency by frequency over the whole
record, with one of two laws (:mod:`rpc.iteration.laws`):

- ``method="classic"`` (:class:`ClassicLaw`): ``u0 = H+ yt``,
  ``u_{k+1} = u_k + gain * beta_line * H+ (yt - y_k)``, ``beta_line = 1`` in band, with a
  Tikhonov-regularised inverse per line and a fixed gain;
- ``method="improved"`` (:class:`ImprovedLaw`): Newton steps on a model of the rig fitted from
  every (drive, response) pair played (:mod:`rpc.iteration.models`): the physical model of the
  specimen and of the lab's inner loop, run on the plates the rig measured, when its named guards
  hold (:data:`~rpc.iteration.laws.STEP_GUARDS`), else the grey-box (the identified FRF with a
  factor per channel and line and an even term of each channel's velocity); one step control
  (full steps, growth, back-off, limit retreat, a gain per line from the model's miss) and one
  acceptance rule (the rig's drift allowed); the model's prediction of every drive's error beside
  the measured one.

The law's numbers are one :class:`LawSettings`, each with its reason.  The settings of a run are
checked once, by :class:`IterationSettings`; each drive played gives an
:class:`IterationRecord`, the run an :class:`IterationResult` with its :class:`IterationStatus`.
One engine (:class:`~rpc.iteration._engine.IterationEngine`) runs both the simulated loop
(:func:`iterate`) and the lab's loop through files (:func:`rpc.lab.iterate_external`).  Every
drive is checked against the limits before it is played (:data:`LIMITS`); a drive over a limit is
never played nor written.  State is saved after each iteration (atomic HDF5 ``iteration_run``),
and ``resume=True`` continues from it.  Before a drive plays its response is predicted (the law's
model, else the FRF) and may refuse it; while it plays the rig watches abort levels
(:class:`PlaySafety`, ``_preplay``).  See docs/iteration.md.

Modules: ``_settings`` (settings, limits, error), ``_lawsettings`` (the laws' numbers),
``_target``, ``_metrics`` (limits check, metrics), ``_lines`` (FRF on the record grid, inverse),
``laws/``, ``models/``, ``_step`` (one step's pieces), ``_engine``, ``_loop`` (:func:`iterate`),
``_records``, ``_state`` (run file), ``_fingerprint``, ``_rig`` (the rig as a simulate callable),
``_preplay``, ``_progress``, ``_taper``, ``_accept`` (acceptance criteria: ``--accept``).
"""

from ._accept import AcceptCriteria, acceptance_summary, parse_accept
from ._engine import IterationEngine
from ._lawsettings import LawSettings
from ._loop import iterate
from ._metrics import DAMAGE_EXPONENTS, check_drive, metrics
from ._records import IterationRecord, IterationResult, IterationStatus
from ._rig import rig_simulator
from ._settings import (ABORT_FACTOR, FS, LIMITS, PREPLAY_FACTOR, SERVO_ERROR_M, IterationError,
                        IterationSettings, PlaySafety)
from ._target import MIN_DURATION, MIN_FS, prepare_target
from .laws import LAWS, ClassicLaw, ImprovedLaw, LawStep

__all__ = ["IterationResult", "IterationStatus", "IterationError", "iterate", "check_drive", "metrics",
           "prepare_target", "LIMITS", "FS", "DAMAGE_EXPONENTS", "rig_simulator",
           "IterationSettings", "IterationRecord", "ClassicLaw", "ImprovedLaw", "LawStep", "LAWS",
           "LawSettings", "IterationEngine", "MIN_FS", "MIN_DURATION", "PlaySafety",
           "PREPLAY_FACTOR", "ABORT_FACTOR", "SERVO_ERROR_M", "AcceptCriteria", "parse_accept",
           "acceptance_summary"]
