"""Drive iteration (time waveform replication, MTS "RPC") on the simulated four-post rig.

One call, :func:`iterate`, finds the four load-plate drives that make the rig reproduce a target's
responses (default: the four spindle vertical accelerations), frequency by frequency over the whole
record, with either

- ``method="classic"`` (:class:`ClassicLaw`): ``u0 = H+ yt``,
  ``u_{k+1} = u_k + gain * beta_line * H+ (yt - y_k)``, ``beta_line = 1`` in band, with a
  Tikhonov-regularised inverse per line and a fixed gain; or
- ``method="improved"`` (:class:`ImprovedLaw`): Newton steps on a grey-box model of the rig
  fitted from every (drive, response) pair played (the identified FRF with a factor per channel
  and line, plus an even term of each channel's velocity: ``_opmodel``), a per-line gain from
  the FRF's nonlinear distortion and coherence, a stronger Tikhonov term, back-off (halve the
  step, restart from the best drive) when the error grows, and the model's prediction of every
  drive's error beside the measured one.

The settings are checked once, by :class:`IterationSettings`; each drive played gives an
:class:`IterationRecord`.  Every drive is checked against the limits before it is played
(:data:`LIMITS`); a drive over a limit is never played nor written, the run stops with
``limits_ok=False``.  State is saved after each iteration (atomic HDF5 ``iteration_run``), and
``resume=True`` continues from it with results identical to an uninterrupted run.  Before a
drive plays its response is predicted from the FRF and may refuse it; while it plays the rig
watches abort levels (:class:`PlaySafety`, ``_preplay``).  See docs/iteration.md.

Modules: ``_settings`` (settings, limits, error), ``_target``, ``_metrics`` (limits check,
metrics), ``_lines`` (FRF on the record grid, inverse), ``_laws``, ``_opmodel`` (the improved law's model), ``_records``, ``_state`` (run
file), ``_rig`` (the rig as a simulate callable), ``_loop`` (:func:`iterate`).
"""

from ._laws import (CLASSIC_TIKHONOV, IMPROVED_BACKOFF, IMPROVED_STEP_GROWTH, IMPROVED_STEP_MAX,
                    IMPROVED_TIKHONOV, LAWS, ClassicLaw, ImprovedLaw, LawStep)
from ._loop import iterate
from ._metrics import DAMAGE_EXPONENTS, check_drive, metrics
from ._records import IterationRecord, IterationResult
from ._rig import rig_simulator
from ._settings import (ABORT_FACTOR, FS, LIMITS, PREPLAY_FACTOR, SERVO_ERROR_M, IterationError,
                        IterationSettings, PlaySafety)
from ._target import MIN_DURATION, MIN_FS, prepare_target

__all__ = ["IterationResult", "IterationError", "iterate", "check_drive", "metrics",
           "prepare_target", "LIMITS", "FS", "DAMAGE_EXPONENTS", "rig_simulator",
           "IterationSettings", "IterationRecord", "ClassicLaw", "ImprovedLaw", "LawStep", "LAWS",
           "CLASSIC_TIKHONOV", "IMPROVED_TIKHONOV", "IMPROVED_STEP_GROWTH", "IMPROVED_STEP_MAX",
           "IMPROVED_BACKOFF", "MIN_FS", "MIN_DURATION", "PlaySafety",
           "PREPLAY_FACTOR", "ABORT_FACTOR", "SERVO_ERROR_M"]
