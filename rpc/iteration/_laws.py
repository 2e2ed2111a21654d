"""The two iteration laws, each an object that makes the first drive and every next one.

A law keeps its own state (the inverse it applies, the per-line gain, the step, the best drive
...), gives it as a dict for the run file (:meth:`state`) and is rebuilt from one
(:meth:`from_state`).  The loop in :func:`rpc.iteration.iterate` plays the drive, checks the
limits, measures and asks the law for the next drive with :meth:`update`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from plant.errors import ToolkitError

from ._lines import LineMatrix, RecordFRF, apply_lines, as_line_matrix, interp_lines, smooth_frf, \
    tikhonov_inverse
from ._opmodel import GreyBox, fit_grey_box, line_gain_from_miss, miss_line_gain, newton_step, \
    pair_features, response_change
from ._settings import FS, IterationError
from ._specimen import FIT_FIRST_NFEV, FIT_NFEV, FIT_PAIRS, SPECIMEN_FALLBACK, SPECIMEN_TRUST, \
    SpecimenModel, SpecimenRef

__all__ = ["ClassicLaw", "ImprovedLaw", "LawStep", "LAWS", "CLASSIC_TIKHONOV", "IMPROVED_TIKHONOV",
           "IMPROVED_STEP_GROWTH", "IMPROVED_STEP_MAX", "IMPROVED_BACKOFF", "IMPROVED_DRIFT_MARGIN"]

CLASSIC_TIKHONOV = 1e-3           # lambda / sigma_max per line (classic)
IMPROVED_TIKHONOV = 1e-2          # lambda / sigma_max per line (improved)
IMPROVED_STEP_MAX = 1.0           # the improved law's first step, and its cap
IMPROVED_STEP_GROWTH = 1.5        # step x this after an accepted iteration (not the first)
IMPROVED_BACKOFF = 0.5            # step x this when the error grew
IMPROVED_DRIFT_MARGIN = 0.10      # an error up to (1 + this) x the least so far is the rig's drift,
#                                   not divergence: the drive is accepted as the next step's base


@dataclass(frozen=True)
class LawStep:
    """What a law made of a played drive: the next drive spectrum, whether the played one is
    accepted, the step for the next drive (``None``: the law has no step control), a note for
    the progress line and, when the law has a model of the rig, the response it predicted for the
    drive just played (spectrum (n_out, n_freq); ``None`` otherwise) and the line gain of the next
    step, weighted by the error it corrects (``None``: the law's gain does not change)."""

    U_next: np.ndarray
    accepted: bool = True
    step_next: float | None = None
    note: str = ""
    Y_pred: np.ndarray | None = None      # the model's prediction of the played drive's response
    line_gain_next: float | None = None   # sum_f beta(f) |e_best(f)|^2 / sum_f |e_best(f)|^2
    model: str | None = None              # the model the next step was made on (improved law)


class _Law:
    """What both laws share: the identified FRF on the record's grid (``H0``), the model in use
    (``H``) and its inverse ``H+`` (Tikhonov, ``tikhonov`` x sigma_max), the per-line gain
    ``beta_line`` and the step."""

    name: ClassVar[str]
    tikhonov: ClassVar[float]

    def __init__(self, *, H0: np.ndarray, H: np.ndarray, Hinv: np.ndarray, beta_line: np.ndarray,
                 step: float) -> None:
        self.H0, self.H, self.Hinv, self.beta_line = H0, H, Hinv, beta_line
        self.step = step

    @staticmethod
    def line_gain(model: RecordFRF) -> np.ndarray:
        raise NotImplementedError

    @classmethod
    def start(cls, model: RecordFRF, *, gain: float, weights: np.ndarray, band_lines: np.ndarray):
        """The law for a fresh run on the identified FRF ``model``."""
        beta_line = cls.line_gain(model)
        H0 = LineMatrix.from_full(model.H0)          # the band's lines only
        Hinv = tikhonov_inverse(H0, cls.tikhonov, weights)
        # H is H0 until a law replaces it (never changed in place): no copy of the record-grid FRF
        return cls(H0=H0, H=H0, Hinv=Hinv, beta_line=beta_line, step=float(gain),
                   **cls._extra_start(weights=weights, band_lines=band_lines),
                   **cls._start_kwargs(model))

    @classmethod
    def _extra_start(cls, **_: Any) -> dict[str, Any]:
        return {}

    @classmethod
    def _start_kwargs(cls, model: RecordFRF) -> dict[str, Any]:
        return {}

    def first_drive(self, Yt: np.ndarray) -> np.ndarray:
        """``u0 = H+ yt`` (spectra, band-limited target)."""
        return apply_lines(self.Hinv, Yt)


class ClassicLaw(_Law):
    """``u0 = H+ yt``, ``u_{k+1} = u_k + gain * beta_line * H+ (yt - y_k)``.

    ``H+`` the Tikhonov-regularised inverse of the identified FRF (``CLASSIC_TIKHONOV``),
    ``beta_line`` 1 on the in-band lines the FRF covers and 0 elsewhere, ``gain`` fixed."""

    name: ClassVar[str] = "classic"
    tikhonov: ClassVar[float] = CLASSIC_TIKHONOV

    @staticmethod
    def line_gain(model: RecordFRF) -> np.ndarray:
        """1 on the lines the FRF covers in the band, 0 elsewhere."""
        return np.where(model.inb, 1.0, 0.0)

    def update(self, k: int, U: np.ndarray, Y: np.ndarray, E: np.ndarray, err: float) -> LawStep:
        """The next drive after iteration ``k`` played ``U`` and measured ``Y`` (error ``E``,
        mean rms error ``err`` %)."""
        return LawStep(U + self.step * self.beta_line * apply_lines(self.Hinv, E))

    # -- the run file ----------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """Arrays and scalars for the run file (names of the ``iteration_run`` state).  The
        classic law has no best drive: ``best_err`` inf and ``best_iter`` 0 are written as
        before the split, so run files keep their content."""
        return {"U_best": None, "E_best": None, "U_prev": None, "Y_prev": None,
                "H": self.H, "H0": self.H0, "Hinv": self.Hinv, "beta_line": self.beta_line,
                "DU": None, "DY": None, "step": float(self.step), "best_err": math.inf, "best_iter": 0}

    @classmethod
    def from_state(cls, st: dict[str, Any], *, weights: np.ndarray, band_lines: np.ndarray):
        """The law as saved in a run file (:meth:`state`)."""
        return cls(H0=as_line_matrix(st["H0"]), H=as_line_matrix(st["H"]),
                   Hinv=as_line_matrix(st["Hinv"]), beta_line=st["beta_line"], step=float(st["step"]))


class ImprovedLaw(_Law):
    """Newton steps on a model of the rig fitted from every (drive, response) pair played, with
    back-off.

    * the physical model (:meth:`use_specimen`, :mod:`rpc.iteration._specimen`), when the rig
      measures its plates: the bus model class fitted to the pairs, run on the measured plates,
      and the lab's model of its inner loop; it makes the step while the error is over
      ``SPECIMEN_TRUST`` x its fit's residual and its Newton step removes at least half of the
      error, until a drive made on it is rejected;
    * otherwise the grey-box, as follows.

    * the model (:mod:`rpc.iteration._opmodel`): ``y = c (H0 u) + g B|∫y|`` per response channel
      and line, ``c`` and ``g`` fitted from all pairs played (from u0's on; rejected ones too),
      i.e. the identified FRF moved to the test's operating point plus an even term of each
      channel's velocity, which carries the rebound/bump switching of asymmetric dampers;
      ``H0`` the identified FRF drawn towards its neighbours' mean where its estimate scatters
      (:meth:`smoothed`);
    * next drive ``u_{k+1} = u_best + step * beta_line * du``, ``du`` the Newton step on the
      model from the best pair played so far (the drive change whose predicted response change
      is its error ``e_best``); ``beta_line`` per line, <= 1: for the first step the
      identification's ``beta_ident = gamma2_min / (1 + D/|G|^2)`` (lowest multiple coherence of
      the responses, the BLA's distortion of one realisation over its power), then the larger of
      it and ``1 / (1 + sigma^2)``, ``sigma^2`` how far the model missed the response change of
      the step just played (:func:`~rpc.iteration._opmodel.miss_line_gain`);
    * ``step`` starts at ``IMPROVED_STEP_MAX`` (a full step; ``gain`` is the classic law's);
      when the mean rms error grows over ``1 + IMPROVED_DRIFT_MARGIN`` x the least so far the
      iteration is rejected and the step halved (back-off); after an accepted iteration it
      grows x1.5 up to ``IMPROVED_STEP_MAX``; a drive over a limit has its step halved before
      it is played (:meth:`retreat`);
    * the model's prediction of each drive's response (from the pair the step started from;
      ``H0 u0`` for the first drive) goes with the step (:attr:`LawStep.Y_pred`), so the record
      says how much of the error the model predicted.
    """

    name: ClassVar[str] = "improved"
    tikhonov: ClassVar[float] = IMPROVED_TIKHONOV

    def __init__(self, *, weights: np.ndarray, band_lines: np.ndarray, n_record: int,
                 U_best=None, E_best=None, H_op=None, grey_g=None, U_pairs=None, Y_pairs=None,
                 best_err: float = math.inf, best_iter: int = 0, beta_ident=None,
                 plate_pairs=None, specimen_theta=None, specimen_used: bool = False,
                 servo_phi=None, servo_used: bool = True, specimen_retired: bool = False,
                 min_err: float | None = None, step_dir=None, **kw: Any) -> None:
        super().__init__(**kw)
        self.weights, self.band_lines = weights, band_lines
        #: the identification's line gain (the first step's; the floor of every later one)
        self.beta_ident = np.array(self.beta_line if beta_ident is None else beta_ident, float)
        self.grid = GreyBox(n_record, FS, band_lines)
        self.U_best, self.E_best, self.H_op, self.g = U_best, E_best, H_op, grey_g
        # the pairs played, on the band's lines only ((p, n, m) arrays; a run file keeps them as
        # LineMatrix, an earlier one on every line)
        self.U_pairs, self.Y_pairs = self._pairs(U_pairs), self._pairs(Y_pairs)
        # their even features B|v(Y)|, made once per pair (not kept in the run file: remade here)
        self.F_pairs = None if self.Y_pairs is None else pair_features(self.Y_pairs, self.grid)
        self.best_err, self.best_iter = best_err, best_iter
        #: the last step's direction (line gain included) on the band's lines: the next drive is
        #: U_best + step x it (zero beyond the band)
        self._step_dir = self._pairs(step_dir)
        #: the least mean error of an accepted drive (the reference of the back-off)
        self.min_err = best_err if min_err is None else float(min_err)
        # the physical model of the specimen (:meth:`use_specimen`; None: the grey-box alone),
        # the plates measured with each pair (p, 4, n) and the pair its last step started from
        self.specimen: SpecimenModel | None = None
        self.plate_pairs = None if plate_pairs is None else np.array(plate_pairs, float)
        self._theta = None if specimen_theta is None else np.array(specimen_theta, float)
        self._phi = None if servo_phi is None else np.array(servo_phi, float)
        self._servo_used = bool(servo_used)      # False: the servo model lost to linear plates
        self._specimen_used = bool(specimen_used)
        #: a drive made on the physical model was rejected: the grey-box makes the later steps
        self._specimen_retired = bool(specimen_retired)
        self._ref: SpecimenRef | None = None
        self._fit_res = math.inf                 # the last fit's residual, % of the responses
        self._predicted = None                   # (drive spectrum, the model's response): the last
        self.model_note = ""

    def _pairs(self, P: "np.ndarray | LineMatrix | None") -> np.ndarray | None:
        """Played spectra (p, n, ...) on the band's lines: as kept, or cut from a run file's
        (:class:`LineMatrix` on other lines, or every line of the record, an earlier file)."""
        if P is None:
            return None
        if isinstance(P, LineMatrix):
            return np.array(P.on(self.grid.band_slice))
        P = np.asarray(P)
        return self.grid.cut(P) if P.shape[-1] == self.grid.band_lines.size else P

    def _pairs_matrix(self, P: np.ndarray | None) -> LineMatrix | None:
        """The pairs for the run file: where they sit on the record's grid."""
        return None if P is None else LineMatrix(P, self.grid.band_slice.start, self.grid.band_lines.size)

    @staticmethod
    def line_gain(model: RecordFRF) -> np.ndarray:
        """``gamma2_min / (1 + D/|G|^2)`` on the lines the FRF covers (each factor when the FRF
        carries it), 0 elsewhere."""
        beta_line = np.where(model.inb, 1.0, 0.0)
        frf, rows = model.frf, list(model.rows)
        if frf.distortion_var is not None:
            n_real = int(frf.n_realisations or 1)
            dist = model.interp(n_real * frf.distortion_var[rows]).sum(axis=(0, 1))
            g2 = (np.abs(model.H0) ** 2).sum(axis=(0, 1))
            beta_line = beta_line / (1.0 + dist / np.maximum(g2, 1e-300))
        if frf.multiple_coherence is not None:
            mc = model.interp(np.clip(frf.multiple_coherence[rows], 0, 1)).min(axis=0)
            beta_line = beta_line * mc
        return beta_line

    @classmethod
    def start(cls, model: RecordFRF, *, gain: float, weights: np.ndarray, band_lines: np.ndarray):
        """The law for a fresh run: the step is ``IMPROVED_STEP_MAX`` whatever ``gain`` (the
        classic law's step)."""
        law = super().start(cls.smoothed(model), gain=gain, weights=weights, band_lines=band_lines)
        law.step = IMPROVED_STEP_MAX
        return law

    @staticmethod
    def smoothed(model: RecordFRF) -> RecordFRF:
        """``model`` with its FRF drawn towards its local mean where the estimate scatters
        (:func:`~rpc.iteration._lines.smooth_frf`, on the FRF's own lines, then onto the
        record's); as it is when the FRF carries no noise or distortion variance."""
        frf, rows = model.frf, list(model.rows)
        if frf.noise_var is None and frf.distortion_var is None:
            return model
        var = sum(np.asarray(v)[rows] for v in (frf.noise_var, frf.distortion_var) if v is not None)
        H = smooth_frf(np.asarray(frf.freq), np.asarray(frf.H)[rows], var)
        return replace(model, H0=interp_lines(np.asarray(frf.freq), H, model.f, model.inb))

    @classmethod
    def _extra_start(cls, *, weights: np.ndarray, band_lines: np.ndarray) -> dict[str, Any]:
        return {"weights": weights, "band_lines": band_lines}

    @classmethod
    def _start_kwargs(cls, model: RecordFRF) -> dict[str, Any]:
        return {"n_record": int(round(FS / model.f[1]))}      # f[1] = fs / n

    def predict(self, U: np.ndarray) -> np.ndarray | None:
        """The model's response to the drive spectrum ``U`` (n_in, n_freq), as it stands, from
        the best pair played (:func:`~rpc.iteration._opmodel.response_change`); None before any
        pair (the identified FRF alone then predicts it, ``H0 U``)."""
        if self.U_best is None:
            return None
        # the pre-play check and the update ask for the same drive: one model run, not two
        # (the physical model's is a run of the model rig and bus, ~0.3 s for 23 s)
        if self._predicted is not None and np.array_equal(self._predicted[0], U):
            return self._predicted[1]
        if self._ref is not None:             # the step was made on the physical model
            Y = self._ref.Y + self.specimen.change(self._ref, U - self._ref.U)
        else:
            Y_ref = self._best_response()
            Y = Y_ref + response_change(self.H, self.g, U - self.U_best, Y_ref, self.grid)
        self._predicted = (U, Y)
        return Y

    def _best_response(self) -> np.ndarray:
        """The best pair's response on every line of the record (o, n_freq)."""
        return self.grid.full(self.Y_pairs[self.best_iter - 1])

    # -- the physical model ------------------------------------------------------------------------
    @property
    def wants_plates(self) -> bool:
        """Whether :meth:`update` uses the measured plate positions (the physical model is on)."""
        return self.specimen is not None

    def use_specimen(self, nominal, channels, servo=None) -> None:
        """Make the next steps on the physical model of the specimen
        (:class:`~rpc.iteration._specimen.SpecimenModel`) starting from the bus ``nominal``, as
        long as every pair comes with its measured plates; ``servo`` the lab's model of its
        inner loop (:class:`~rpc.iteration._specimen.ServoModel`; None: the plates follow the
        drives linearly).  A law from a run file gets back the model its last step was made on
        (its fitted scales and pairs)."""
        self.specimen = SpecimenModel(nominal, channels, self.grid, theta=self._theta,
                                      servo=servo if self._servo_used else None, phi=self._phi)
        if self._specimen_used and self.plate_pairs is not None and self.U_best is not None:
            self._specimen_start(self._plate_inputs(), fit_servo=False)

    def _plate_inputs(self) -> list:
        """Every pair's measured plates sampled for the model bus (the spline once per step)."""
        return [self.specimen.inputs(x) for x in self.plate_pairs]

    def _fit_specimen(self, inputs: list) -> None:
        """Fit the physical model's bus to the pairs: the first fit from the nominal bus on every
        pair, later ones from the last fit on the latest ``FIT_PAIRS``; keeps the residual."""
        sp = self.specimen
        first = self._theta is None
        sel = slice(None) if first else slice(-FIT_PAIRS, None)
        runs = sp.runs
        res = sp.fit(inputs[sel], [self.grid.full(Y) for Y in self.Y_pairs[sel]],
                     FIT_FIRST_NFEV if first else FIT_NFEV)
        self._theta, self._fit_res = sp.theta, res
        self.model_note = f"; specimen fit {res:.2f} % in {sp.runs - runs} runs"

    def _specimen_start(self, inputs: list, fit_servo: bool) -> SpecimenRef:
        """The fitted model's output factor and plate response on every pair (the servo model
        fitted first, once, when ``fit_servo``); returns the best pair as the step's start."""
        sp, grid = self.specimen, self.grid
        Ys = [grid.full(Y) for Y in self.Y_pairs]
        Bs = [sp.spectra(x) for x in inputs]
        sp.c = sp.output_factor(Bs, Ys)
        Us = [grid.full(U) for U in self.U_pairs]
        Xs = [grid.band(x) for x in self.plate_pairs]
        b = self.best_iter - 1
        Xm = None
        if sp.servo is not None and fit_servo and sp.phi is None:   # once, to the first pairs' plates
            served, linear = sp.fit_servo(Us, Xs)
            self._phi, self._servo_used = sp.phi, sp.servo is not None
            self.model_note += (f", plates {served:.2f} % off with the servo model, {linear:.2f} % "
                                f"linear in the drives: {'servo' if sp.servo else 'linear'}")
        if sp.servo is not None:
            Xm = [sp.servo_plates(U) for U in Us]
            sp.fit_plates(Xm, Xs)
        else:
            sp.fit_plates(Us, Xs)
        self._ref = SpecimenRef(Us[b], self.plate_pairs[b], Bs[b], Ys[b], None if Xm is None else Xm[b])
        return self._ref

    def _specimen_step(self) -> np.ndarray | None:
        """The Newton step on the physical model from the best pair, or None when the model
        cannot make one (the error is below ``SPECIMEN_TRUST`` x the fit's residual, what the
        model cannot resolve: then nothing but the fit is made; or its step leaves over
        ``SPECIMEN_FALLBACK`` of the error: the grey-box's step is used).  The first step's line
        gain is the larger of the identification's and what the model's own miss on u0's pair
        says (``1 / (1 + sigma^2)``, the miss's power over the error's, as
        :func:`miss_line_gain`)."""
        try:
            inputs = self._plate_inputs()
            self._fit_specimen(inputs)
            if self.best_err < SPECIMEN_TRUST * self._fit_res:
                # near the model's own miss its steps chase what it cannot resolve (the measured
                # profile at 20-35 mph: 2.6 % after its first step, 3.3-3.9 % after the next)
                self.model_note += (f"; the error is within {SPECIMEN_TRUST:g} x the fit's "
                                    "residual: grey-box step")
                return None
            ref = self._specimen_start(inputs, fit_servo=True)
        except ToolkitError as exc:            # the model bus or rig cannot run on these pairs
            self._ref = None
            self.model_note += f"; physical model failed ({exc}): grey-box step"
            return None
        dU, r = self.specimen.newton_step(ref, self.E_best, self.Hinv, apply_lines)
        self.model_note += f", its step leaves {100 * r:.3g} % of the error"
        if r > SPECIMEN_FALLBACK:
            self._ref = None
            self.model_note += " (grey-box step)"
            return None
        if self.U_pairs.shape[0] == 1:
            self.beta_line = np.maximum(self.beta_ident, line_gain_from_miss(
                ref.Y - self.specimen.c * ref.B, self.E_best, self.grid))
        return dU

    def _add_plates(self, plates: np.ndarray | None) -> None:
        """Keep the measured plates of the pair being added; the physical model needs those of
        every pair, so a pair without them ends their keeping (the grey-box goes on alone)."""
        if self.specimen is None:
            return
        n_pairs = 0 if self.U_pairs is None else self.U_pairs.shape[0]
        kept = 0 if self.plate_pairs is None else self.plate_pairs.shape[0]
        if plates is None or kept != n_pairs:
            self.plate_pairs = None
            self.specimen = None
            return
        P = np.asarray(plates, float)[None]
        self.plate_pairs = P if self.plate_pairs is None else np.concatenate([self.plate_pairs, P])

    def update(self, k: int, U: np.ndarray, Y: np.ndarray, E: np.ndarray, err: float,
               plates: np.ndarray | None = None) -> LawStep:
        """The next drive after iteration ``k`` played ``U`` (spectrum as played) and measured
        ``Y`` (band-limited), error ``E`` and mean rms error ``err`` %; ``plates`` (4, n) the
        plate positions measured, which the physical model needs (:attr:`wants_plates`)."""
        Y_pred = self.predict(U)              # with the model the drive was made with
        self._predicted = None                 # the model changes below
        if Y_pred is None:
            Y_pred = apply_lines(self.H, U)
        else:
            # the next step's line gain from how far the model missed this one
            self.beta_line = np.maximum(self.beta_ident,
                                        miss_line_gain(Y, Y_pred, self._best_response(), self.grid))
        self._add_plates(plates)
        Ub, Yb = self.grid.cut(U)[None], self.grid.cut(Y)[None]
        Fb = pair_features(Yb, self.grid)
        self.U_pairs = Ub if self.U_pairs is None else np.concatenate([self.U_pairs, Ub])
        self.Y_pairs = Yb if self.Y_pairs is None else np.concatenate([self.Y_pairs, Yb])
        self.F_pairs = Fb if self.F_pairs is None else np.concatenate([self.F_pairs, Fb])
        accepted, note = True, ""
        if err <= self.min_err * (1 + IMPROVED_DRIFT_MARGIN):
            # the base of the next step; within the margin over the least error it is the rig's
            # drift (the oil warming between drives: a drive played again is worse), and the
            # step is taken from where the rig is now, not from a drive it no longer reproduces
            if self.U_best is not None:
                self.step = min(IMPROVED_STEP_MAX, self.step * IMPROVED_STEP_GROWTH)
            self.U_best, self.E_best = U, E
            self.best_err, self.best_iter = err, k
            self.min_err = min(self.min_err, err)
        else:
            # diverging: back off to the best drive with half the step
            accepted = False
            self.step = IMPROVED_BACKOFF * self.step
            note = f" (error grew: back to iteration {self.best_iter}, step {self.step:.3g})"
            if self._specimen_used:
                # the physical model's step made the error grow past the drift margin: it is
                # not trusted again in this run; the grey-box goes on
                self._specimen_retired = True
                note += "; the grey-box makes the steps from here"
        # the model from every pair, the rejected ones too
        c, self.g = fit_grey_box(self.H0, self.U_pairs, self.Y_pairs, self.grid, self.F_pairs)
        self.H_op = self.H0.scale_rows(c)
        self.H = self.H_op
        self.Hinv = None                       # the earlier inverse freed before the new one is made
        self.Hinv = tikhonov_inverse(self.H, self.tikhonov, self.weights)
        self._ref, self.model_note, dU = None, "", None
        self._specimen_used = False
        if self.specimen is not None and not self._specimen_retired:   # with every pair's plates
            dU = self._specimen_step()
            self._specimen_used = dU is not None
        if dU is None:
            dU = newton_step(self.H, self.Hinv, self.g, self.E_best, self._best_response(), self.grid)
        self._step_dir = self.grid.cut(self.beta_line * dU)
        U_next = self.U_best + self.step * self.grid.full(self._step_dir)
        return LawStep(U_next, accepted=accepted, step_next=float(self.step), note=note + self.model_note,
                       Y_pred=Y_pred, line_gain_next=self._weighted_gain(),
                       model="specimen" if self._specimen_used else "grey-box")

    def retreat(self) -> np.ndarray | None:
        """The next drive with the step halved, from the same base (a drive over a limit is not
        played: :func:`rpc.iteration._step.check_retreating`); None before the first step."""
        if self._step_dir is None or self.U_best is None:
            return None
        self.step = IMPROVED_BACKOFF * self.step
        return self.U_best + self.step * self.grid.full(self._step_dir)

    def _weighted_gain(self) -> float:
        """The next step's line gain weighted by the error it corrects:
        ``sum_f beta(f) sum_o |e_best|^2 / sum_f sum_o |e_best|^2`` (1 for a full step on every
        line that holds error)."""
        p = np.sum(np.abs(self.E_best) ** 2, axis=0)
        return float(np.sum(self.beta_line * p) / max(float(np.sum(p)), 1e-300))

    def state(self) -> dict[str, Any]:
        return {"U_best": self.U_best, "E_best": self.E_best, "U_prev": None, "Y_prev": None,
                "H": self.H, "H0": self.H0, "Hinv": self.Hinv, "beta_line": self.beta_line,
                "DU": None, "DY": None, "H_op": self.H_op, "grey_g": self.g, "beta_ident": self.beta_ident,
                "U_pairs": self._pairs_matrix(self.U_pairs), "Y_pairs": self._pairs_matrix(self.Y_pairs),
                "plate_pairs": self.plate_pairs, "specimen_theta": self._theta, "servo_phi": self._phi,
                "specimen_used": bool(self._specimen_used), "specimen_retired": bool(self._specimen_retired),
                "min_err": self.min_err, "step_dir": self._pairs_matrix(self._step_dir),
                "servo_used": bool(self._servo_used),
                "step": float(self.step), "best_err": self.best_err,
                "best_iter": int(self.best_iter), "n_record": int(self.grid.n)}

    @classmethod
    def from_state(cls, st: dict[str, Any], *, weights: np.ndarray, band_lines: np.ndarray):
        best_iter = int(st["best_iter"])
        if st.get("n_record") is None or (best_iter > 0 and st.get("U_pairs") is None):
            raise IterationError("the run file was made by the earlier improved law (no played pairs "
                                 "in its state); start a new run (another -o, or --force)")
        best_err = math.inf if st.get("best_err") is None else float(st["best_err"])
        return cls(H0=as_line_matrix(st["H0"]), H=as_line_matrix(st["H"]),
                   Hinv=as_line_matrix(st["Hinv"]), beta_line=st["beta_line"],
                   step=float(st["step"]), weights=weights, band_lines=band_lines,
                   n_record=int(st["n_record"]), U_best=st.get("U_best"), E_best=st.get("E_best"),
                   H_op=as_line_matrix(st.get("H_op")), grey_g=st.get("grey_g"), U_pairs=st.get("U_pairs"),
                   Y_pairs=st.get("Y_pairs"), best_err=best_err, best_iter=best_iter,
                   beta_ident=st.get("beta_ident"), plate_pairs=st.get("plate_pairs"),
                   specimen_theta=st.get("specimen_theta"), servo_phi=st.get("servo_phi"),
                   specimen_used=bool(st.get("specimen_used") or False),
                   specimen_retired=bool(st.get("specimen_retired") or False),
                   min_err=None if st.get("min_err") is None else float(st["min_err"]),
                   servo_used=bool(True if st.get("servo_used") is None else st["servo_used"]),
                   step_dir=st.get("step_dir"))


LAWS: dict[str, type[_Law]] = {"classic": ClassicLaw, "improved": ImprovedLaw}
