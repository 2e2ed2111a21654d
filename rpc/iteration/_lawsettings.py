"""The numbers of the two iteration laws and their models, in one object, each with its reason.

Every value the laws and their models use lives here, as a field of the frozen
:class:`LawSettings`, with the reason it has this value and, where one was made, the measurement
behind it (the commit that measured it, on which rig and target).  The laws and the models take
one ``LawSettings`` (default :data:`DEFAULT`); nothing else defines one of these numbers.

Two conventions hold for every model:

* **Pooling.**  An *estimate* made from one record (a factor per line fitted to the played pairs)
  pools a fixed number of lines each side of each line (``pool_half_width`` lines: one record
  gives one sample per line, so the estimate's variance is set by how many lines it pools, not by
  the frequency).  A *smoother* of something that varies with frequency (the FRF's scatter, the
  model's miss) averages over a window relative to the line's frequency (``*_rel_width`` x f:
  the widths of the rig's resonances scale with their frequency).
* **Shrinkage.**  A factor fitted per line is drawn towards its prior (1, or 0 for the grey-box's
  even term) by a prior energy of ``shrink`` x the band's mean pooled energy of its regressor
  (:func:`rpc.iteration.models.shrunk_ratio` and the grey-box's 2x2 fit): where the drive or the
  response holds no energy the prior wins, elsewhere the data.  The shrink values differ per model
  because what they guard differs (see each field).

Examples
--------
>>> from rpc.iteration import LawSettings
>>> s = LawSettings()
>>> s.improved_step_max, s.backoff
(1.0, 0.5)
>>> LawSettings.reason("drift_margin").startswith("An error up to")
True
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

__all__ = ["LawSettings", "DEFAULT", "DIVISION_FLOOR"]

#: A denominator is never below this: a guard against 0/0 only (every ratio it guards has a
#: numerator that is zero whenever the denominator is, so any positive number far below the data's
#: scale gives the same results).
DIVISION_FLOOR = 1e-300


def _why(value: Any, reason: str) -> Any:
    return field(default=value, metadata={"reason": reason})


@dataclass(frozen=True)
class LawSettings:
    """The laws' and the models' numbers (see the module's doc); each field's reason is
    ``LawSettings.reason(name)`` and is printed by :meth:`describe`.

    Attributes
    ----------
    classic_tikhonov, improved_tikhonov : float
        lambda / sigma_max of each line's regularised inverse.
    improved_step_max, step_growth, backoff, drift_margin, limit_retreats :
        the improved law's step control and acceptance.
    pool_half_width, greybox_shrink, greybox_sweeps, greybox_newton_sweeps, miss_rel_width :
        the grey-box model.
    specimen_rate ... servo_fit_nfev :
        the physical model of the specimen and of the lab's inner loop.
    smooth_rel_width, smooth_rel_std :
        the improved law's smoothing of the identified FRF.
    saturation_fraction, limit_slack :
        how a played drive's valve current and force are read against their limits.
    """

    # -- the inverse ---------------------------------------------------------------------------
    classic_tikhonov: float = _why(
        1e-3, "lambda / sigma_max per line of the classic law's inverse: barely regularised, the "
              "classic law's gain < 1 does the damping (chosen, not tuned)")
    improved_tikhonov: float = _why(
        1e-2, "lambda / sigma_max per line of the improved law's inverse: it takes full steps, so its "
              "weak singular directions are damped ten times harder than classic's (chosen, not tuned)")
    # -- the improved law's step control and acceptance -------------------------------------------
    improved_step_max: float = _why(
        1.0, "the first step and the cap: a Newton step on a model of the rig is a full step "
             "(the classic law's gain is not used)")
    step_growth: float = _why(
        1.5, "the step grows x this after an accepted drive (not the first): from a halved step back "
             "to a full one in two accepted drives (chosen, not tuned)")
    backoff: float = _why(
        0.5, "the step is halved when the error grew past the drift margin, and before a drive over "
             "a limit is checked again (the classic line search's halving)")
    drift_margin: float = _why(
        0.10, "An error up to (1 + this) x the least so far is the rig's drift, not divergence: the "
              "drive is the next step's base (the oil warms between drives; at 25 % the physical "
              "model's deteriorating steps crept 1.77 -> 2.97 %, strict back-off ran 0.66 -> 4.35 %: "
              "PID + dp, 35 mph, realistic rig, commits 0399403 and e097aaa)")
    limit_retreats: int = _why(
        4, "a step over a limit is halved at most this often before the drive is refused (the "
           "measured profile at 55 mph, ideal rig, PID + dp: the second drive's full step was 0.07 % "
           "over the rear plates' deliverable velocity; 1/16 of a step is within any model's miss; "
           "commit d76339c)")
    # -- the grey-box model -------------------------------------------------------------------------
    pool_half_width: int = _why(
        8, "lines pooled each side into one estimate of a factor per line (0.39 Hz each side at "
           "22.6 s): 17 lines make the 2x2 fit of c and g estimable from u0's pair alone; the "
           "physical model's output factor and plate response pool the same way")
    greybox_shrink: float = _why(
        1e-2, "prior energy (c = 1, g = 0) of the grey-box's fit, x the band's mean pooled energy: "
              "the grey-box is fitted on the FRF's own prediction, where a 1 % prior only matters "
              "on lines without energy")
    greybox_sweeps: int = _why(
        3, "fixed-point sweeps of the grey-box's implicit velocity term |v_ref + integral dy| (the "
           "even term is a small part of dy; chosen, not tuned)")
    greybox_newton_sweeps: int = _why(
        8, "sweeps of du += H+ (e - dy(du)) on the grey-box: cheap (FFTs only), so more than the "
           "physical model's (chosen, not tuned)")
    miss_rel_width: float = _why(
        0.05, "half width, x the line's frequency, of the window pooling the model's miss for the "
              "next step's line gain (a smoother: the rig's resonances are a few % wide)")
    # -- the physical model of the specimen ------------------------------------------------------
    specimen_rate: float = _why(
        2048.0, "Hz, the model bus's integration rate (2 x the iteration's): its responses differ "
                "from a 5 kHz run's by 0.003 % in band")
    fit_first_nfev: int = _why(
        15, "least-squares iterations of the first fit, from the nominal (datasheet) bus (chosen for "
           "cost: each is a model-bus run per fitted scale)")
    fit_nfev: int = _why(
        3, "least-squares iterations of each later fit, from the last one (a warm start)")
    fit_pairs: int = _why(
        3, "the latest played pairs a later fit uses (the first uses u0's): bounds the fit's cost "
           "while the newest drives carry the operating point")
    fit_diff_step: float = _why(
        1e-3, "relative step of the fit's finite-difference Jacobian (the model bus is integrated "
              "at a fixed step: smaller steps see its round-off)")
    fit_x_scale: float = _why(
        0.1, "the typical move of a fitted log-scale (10 %): the trust region's variable scale in "
             "scipy's least_squares (chosen, not tuned)")
    log_bound: float = _why(
        1.0, "each fitted scale within exp(-1) .. exp(1) of the datasheet's value (a datasheet "
             "off by a factor e is no datasheet)")
    plate_shrink: float = _why(
        1e-6, "drive -> plate prior (1) energy, x the band's mean pooled drive energy: a guard for "
              "lines the drives did not excite; a prior of 1e-2 left 3.4 % after the first step "
              "instead of 0.9 % (the plate's lag and the DAQ's phase are not 1; commit f0d72d8)")
    output_shrink: float = _why(
        1e-6, "output factor prior (1) energy, x the band's mean pooled energy: the same guard; a "
              "prior that counts where the spectra are weak moves the factor off the DAQ chain's "
              "phase")
    specimen_sweeps: int = _why(
        5, "model runs of the Newton step on the physical model: each is a run of the model bus "
           "(~0.3 s for 23 s), so fewer than the grey-box's; the sweep of least residual is kept "
           "(chosen for cost, not tuned)")
    specimen_fallback: float = _why(
        0.5, "a Newton step on the physical model that leaves more than this of the error: the "
             "model does not explain the rig, the grey-box's step is used")
    specimen_trust: float = _why(
        3.0, "an error below this x the fit's residual: the physical model's steps chase what it "
             "cannot resolve (the measured profile at 20-35 mph: 2.6 % after its first step, "
             "3.3-3.9 % after the next ones; commit e097aaa); the grey-box steps")
    max_specimen_samples: int = _why(
        2 ** 17, "records longer than this (128 s at 1024 Hz) use the grey-box alone: each model "
                 "evaluation is a whole-record bus run")
    servo_fit_nfev: int = _why(
        6, "least-squares iterations of the servo model's one fit (three scales) to u0's plates")
    # -- the improved law's smoothed FRF --------------------------------------------------------------
    smooth_rel_width: float = _why(
        0.03, "half width, x the line's frequency, of the window the FRF is drawn towards where its "
              "estimate scatters (the rig's FRF has no resonance within a few % of a frequency)")
    smooth_rel_std: float = _why(
        0.1, "relative standard deviation of the FRF estimate at which it goes half way to its local "
             "mean (the measured profile at 35 mph scattered by 30-50 % line to line at the band's top)")
    # -- reading a played drive against its limits ---------------------------------------------------
    saturation_fraction: float = _why(
        0.999, "a valve current at or above this x the rated current is reported as saturated (the "
               "controller's clip gives exactly the rated value; 0.1 % below it is round-off)")
    limit_slack: float = _why(
        1e-9, "relative slack of a measured maximum against its limit (a value at the limit is "
              "within it, not over it by round-off)")

    @classmethod
    def reason(cls, name: str) -> str:
        """The reason of the field ``name`` (why it has its default value)."""
        for f in fields(cls):
            if f.name == name:
                return str(f.metadata["reason"])
        raise KeyError(name)

    def describe(self) -> list[str]:
        """One line per field: ``name = value: reason``."""
        return [f"{f.name} = {getattr(self, f.name)!r}: {f.metadata['reason']}" for f in fields(self)]


#: The settings every law uses unless given others.
DEFAULT = LawSettings()
