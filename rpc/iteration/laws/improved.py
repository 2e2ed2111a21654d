"""The improved law: Newton steps on a model of the rig fitted from every pair played, with back-off.

Each update is the law's steps, in order (:meth:`ImprovedLaw.update`):

1. **learn from the miss**: how far the model's prediction of the drive just played (made before
   it played) missed the measured response sets the next step's gain per line
   (:meth:`StepControl.learn_from_miss`);
2. **keep the pair**: the drive, its response, its even feature and its plates join the pairs;
3. **accept or back off**: the one :class:`Acceptance` rule; an accepted drive is the next
   step's base and the step grows, a rejected one halves the step (and retires the physical model
   when it made that drive);
4. **fit the grey-box** to every pair (:class:`~rpc.iteration.models.GreyBoxModel`);
5. **choose the model**: the physical model of the specimen makes the step when every one of
   :data:`~rpc.iteration.laws._choice.STEP_GUARDS` holds, else the grey-box;
6. **step**: the chosen model's Newton step from the base, times the step and the gain per line
   (:meth:`StepControl.next_drive`).

Its numbers are :class:`~rpc.iteration.LawSettings`'s; its memory is one
:class:`~rpc.iteration.laws._state.ImprovedState`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, ClassVar

import numpy as np

from .._lawsettings import DEFAULT, LawSettings
from .._lines import LineMatrix, RecordFRF, apply_lines, interp_lines, smooth_frf
from .._settings import FS, IterationError
from ..models import GreyBoxModel, PhysicalModel, RecordGrid, SpecimenModel, pair_features
from ._base import Law, LawStep, Played
from ._choice import PhysicalTrial, choose
from ._control import Acceptance, StepControl, identification_line_gain
from ._state import ImprovedState

__all__ = ["ImprovedLaw", "smoothed"]


def smoothed(model: RecordFRF, cfg: LawSettings = DEFAULT) -> RecordFRF:
    """``model`` with its FRF drawn towards its local mean where the estimate scatters
    (:func:`~rpc.iteration._lines.smooth_frf` with ``cfg.smooth_rel_width`` and
    ``cfg.smooth_rel_std``, on the FRF's own lines, then onto the record's); as it is when the FRF
    carries no noise or distortion variance."""
    frf, rows = model.frf, list(model.rows)
    if frf.noise_var is None and frf.distortion_var is None:
        return model
    var = sum(np.asarray(v)[rows] for v in (frf.noise_var, frf.distortion_var) if v is not None)
    H = smooth_frf(np.asarray(frf.freq), np.asarray(frf.H)[rows], var, cfg.smooth_rel_width,
                   cfg.smooth_rel_std)
    return replace(model, H0=interp_lines(np.asarray(frf.freq), H, model.f, model.inb))


class ImprovedLaw(Law):
    """Newton steps on a model of the rig fitted from every (drive, response) pair played, with
    back-off (the steps of :meth:`update` are in the module's doc).

    The models: the grey-box ``y = c (H0 u) + g B|∫y|`` per response channel and line
    (:mod:`rpc.iteration.models.greybox`; ``H0`` the identified FRF, :func:`smoothed`), and,
    when the rig measures its plates, the physical model of the specimen and of the lab's inner
    loop (:mod:`rpc.iteration.models.physical`, :meth:`use_specimen`).  The first step's gain
    per line is the identification's (:func:`~rpc.iteration.laws._control.identification_line_gain`);
    the step starts at ``cfg.improved_step_max`` whatever the classic law's ``gain``.  The model's
    prediction of each drive's response goes with the step (:attr:`LawStep.Y_pred`), so the
    record says how much of the error the model predicted.

    Attributes
    ----------
    st : ImprovedState
        Everything the law remembers (the run file's state).
    grid : RecordGrid
        The record's grid and band.
    greybox : GreyBoxModel
    physical : PhysicalModel or None
        The physical model while every pair comes with its plates (None: the grey-box alone).

    Examples
    --------
    >>> from rpc.iteration import iterate
    >>> result = iterate(target, method="improved")                 # doctest: +SKIP
    >>> [r.model_next for r in result.records]                     # doctest: +SKIP
    ['specimen', 'grey-box']
    """

    name: ClassVar[str] = "improved"
    State = ImprovedState

    def __init__(self, st: ImprovedState, *, weights: np.ndarray, band_lines: np.ndarray,
                 cfg: LawSettings = DEFAULT) -> None:
        if st.n_record is None or (st.best_iter > 0 and st.U_pairs is None):
            raise IterationError("the run file was made by the earlier improved law (no played pairs "
                                 "in its state); start a new run (another -o, or --force)")
        super().__init__(st, weights=weights, band_lines=band_lines, cfg=cfg)
        self.grid = RecordGrid(st.n_record, FS, band_lines)
        st.U_pairs, st.Y_pairs, st.step_dir = (self._on_band(P) for P in (st.U_pairs, st.Y_pairs, st.step_dir))
        # the pairs' even features B|v(Y)|, made once per pair (not kept in the run file)
        self.F_pairs = None if st.Y_pairs is None else pair_features(st.Y_pairs.data, self.grid)
        self.greybox = GreyBoxModel(st.H0, weights, self.grid, cfg, H=st.H, Hinv=st.Hinv, g=st.grey_g)
        self.control = StepControl(st, self.grid, cfg)
        self.acceptance = Acceptance(cfg)
        self.physical: PhysicalModel | None = None

    @classmethod
    def start(cls, model: RecordFRF, *, gain: float, weights: np.ndarray, band_lines: np.ndarray,
              cfg: LawSettings = DEFAULT) -> "ImprovedLaw":
        """The law for a fresh run on the identified FRF ``model`` (``gain``: the classic law's,
        not used)."""
        model = smoothed(model, cfg)
        H0 = LineMatrix.from_full(model.H0)          # the band's lines only
        st = ImprovedState(n_record=int(round(FS / model.f[1])), H0=H0, H=H0, Hinv=None,
                           beta_line=identification_line_gain(model), step=cfg.improved_step_max)
        law = cls(st, weights=weights, band_lines=band_lines, cfg=cfg)
        st.Hinv = law.greybox.Hinv
        return law

    def _on_band(self, P: "np.ndarray | LineMatrix | None") -> LineMatrix | None:
        """Played spectra (p, n, ...) as kept (the band's lines), cut from a run file's
        (another band's lines, or every line of the record: an earlier file)."""
        if P is None:
            return None
        g = self.grid
        if isinstance(P, LineMatrix):
            data = np.array(P.on(g.band_slice))
        else:
            P = np.asarray(P)
            data = g.cut(P) if P.shape[-1] == g.band_lines.size else P
        return LineMatrix(data, g.band_slice.start, g.band_lines.size)

    @property
    def H(self) -> LineMatrix:
        """The grey-box's model of the rig (the identified FRF before the first fit)."""
        return self.greybox.H

    def record(self) -> dict[str, Any]:
        st = self.st
        st.H, st.Hinv, st.grey_g = self.greybox.H, self.greybox.Hinv, self.greybox.g
        return st.to_record()

    # -- the physical model ------------------------------------------------------------------------
    @property
    def wants_plates(self) -> bool:
        """Whether :meth:`update` uses the measured plate positions (the physical model is on)."""
        return self.physical is not None

    def use_specimen(self, nominal, channels, servo=None) -> None:
        """Make the next steps on the physical model of the specimen starting from the bus
        ``nominal``, as long as every pair comes with its measured plates; ``servo`` the lab's
        model of its inner loop (:class:`~rpc.iteration.models.ServoModel`; None: the plates
        follow the drives linearly).  A law from a run file gets back the model its last step
        was made on (its fitted scales and pairs)."""
        st = self.st
        self.physical = PhysicalModel(SpecimenModel(
            nominal, channels, self.grid, theta=st.specimen_theta,
            servo=servo if st.servo_used else None, phi=st.servo_phi, cfg=self.cfg))
        if st.specimen_used and st.plate_pairs is not None and st.U_best is not None:
            self.start_physical(self.physical.inputs(st.plate_pairs), fit_servo=False)

    def fit_physical(self, inputs: list) -> float:
        """Fit the physical model's bus to the pairs (the first fit from the nominal bus);
        returns its residual (%)."""
        first = self.st.specimen_theta is None
        res = self.physical.fit(inputs, [self.grid.full(Y) for Y in self.st.Y_pairs.data], first)
        self.st.specimen_theta = self.physical.specimen.theta
        return res

    def start_physical(self, inputs: list, fit_servo: bool) -> None:
        """The physical model's step start on the best pair (:meth:`PhysicalModel.start`)."""
        st, g = self.st, self.grid
        sp = self.physical.specimen
        self.physical.start(inputs, [g.full(U) for U in st.U_pairs.data],
                            [g.full(Y) for Y in st.Y_pairs.data], [g.band(x) for x in st.plate_pairs],
                            st.plate_pairs, st.best_iter - 1, fit_servo)
        if self.physical.servo_choice is not None:
            st.servo_phi, st.servo_used = sp.phi, sp.servo is not None

    def _keep_plates(self, plates: np.ndarray | None) -> None:
        """Keep the measured plates of the pair being added; the physical model needs those of
        every pair, so a pair without them ends their keeping (the grey-box goes on alone)."""
        st = self.st
        if self.physical is None:
            return
        kept = 0 if st.plate_pairs is None else st.plate_pairs.shape[0]
        if plates is None or kept != st.n_pairs:
            st.plate_pairs, self.physical = None, None
            return
        P = np.asarray(plates, float)[None]
        st.plate_pairs = P if st.plate_pairs is None else np.concatenate([st.plate_pairs, P])

    # -- the law -------------------------------------------------------------------------------------
    def predict(self, U: np.ndarray) -> np.ndarray | None:
        """The model's response to the drive spectrum ``U`` (n_in, n_freq) from the best pair
        played, with the model the next step was made on; None before any pair (the identified
        FRF alone then predicts it, ``H0 U``)."""
        st = self.st
        if st.U_best is None:
            return None
        if self.physical is not None and self.physical.ref is not None:
            return self.physical.predict(U)
        return self.greybox.predict(U, st.U_best, self._best_response())

    def _best_response(self) -> np.ndarray:
        """The best pair's response on every line of the record (o, n_freq)."""
        return self.grid.full(self.st.Y_pairs.data[self.st.best_iter - 1])

    def update(self, played: Played) -> LawStep:
        """The next drive after ``played`` (the law's steps: see the module's doc)."""
        st = self.st
        Y_pred = self._learn_from_miss(played)
        self._keep_pair(played)
        made_on_physical = st.specimen_used
        accepted = self._accept_or_back_off(played)
        self.greybox.fit(st.U_pairs.data, st.Y_pairs.data, self.F_pairs)
        report: dict[str, Any] = {"accepted": accepted, "step": st.step, "best_iter": st.best_iter,
                                  "retired": not accepted and made_on_physical,
                                  "trust": self.cfg.specimen_trust}
        dU = self._physical_step(report)
        if dU is None:
            dU = self.greybox.step(st.E_best, self._best_response())
        return LawStep(self.control.next_drive(dU), accepted=accepted, step_next=float(st.step),
                       Y_pred=Y_pred, line_gain_next=self.control.weighted_gain(),
                       model="specimen" if st.specimen_used else "grey-box", report=report)

    def _learn_from_miss(self, played: Played) -> np.ndarray:
        """The prediction of the played drive's response (the model's, made before it played, or
        ``H U`` for u0) and, when the model made one, the next step's gain from its miss."""
        if played.Y_pred is None:
            return apply_lines(self.greybox.H, played.U)
        self.control.learn_from_miss(played.Y, played.Y_pred, self._best_response())
        return played.Y_pred

    def _keep_pair(self, played: Played) -> None:
        st, g = self.st, self.grid
        self._keep_plates(played.plates)
        Ub, Yb = g.cut(played.U)[None], g.cut(played.Y)[None]
        Fb = pair_features(Yb, g)
        k0, n = g.band_slice.start, g.band_lines.size
        st.U_pairs = LineMatrix(Ub if st.U_pairs is None else np.concatenate([st.U_pairs.data, Ub]), k0, n)
        st.Y_pairs = LineMatrix(Yb if st.Y_pairs is None else np.concatenate([st.Y_pairs.data, Yb]), k0, n)
        self.F_pairs = Fb if self.F_pairs is None else np.concatenate([self.F_pairs, Fb])

    def _accept_or_back_off(self, played: Played) -> bool:
        """The acceptance rule: an accepted drive is the next step's base (the step grows after
        the first); a rejected one halves the step and retires the physical model if it made the
        drive."""
        st = self.st
        if self.acceptance.accepts(played.err, st.min_err):
            self.control.accepted(had_base=st.U_best is not None)
            st.U_best, st.E_best = played.U, played.E
            st.best_err, st.best_iter = played.err, played.k
            st.min_err = min(st.min_err, played.err)
            return True
        self.control.rejected()
        if st.specimen_used:
            st.specimen_retired = True
        return False

    def _physical_step(self, report: dict[str, Any]) -> np.ndarray | None:
        """The physical model's step when every step guard holds (None: the grey-box steps); what
        was tried goes into ``report``."""
        st = self.st
        st.specimen_used = False
        if self.physical is None:
            return None
        self.physical.ref = None
        trial = PhysicalTrial(self)
        refused = choose(trial)
        report.update(physical=self.physical, trial=trial, refused=refused)
        if refused is not None:
            self.physical.ref = None
            return None
        if st.n_pairs == 1:
            self.control.learn_from_fit(self.physical.miss_of_ref(), st.E_best)
        st.specimen_used = True
        return trial.dU

    def retreat(self) -> np.ndarray | None:
        """The next drive with the step halved, from the same base (a drive over a limit is not
        played); None before the first step."""
        return self.control.retreat()
