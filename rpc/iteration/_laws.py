"""The two iteration laws, each an object that makes the first drive and every next one.

A law keeps its own state (the inverse it applies, the per-line gain, the step, the best drive
...), gives it as a dict for the run file (:meth:`state`) and is rebuilt from one
(:meth:`from_state`).  The loop in :func:`rpc.iteration.iterate` plays the drive, checks the
limits, measures and asks the law for the next drive with :meth:`update`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ._lines import RecordFRF, apply_lines, tikhonov_inverse

__all__ = ["ClassicLaw", "ImprovedLaw", "LawStep", "LAWS", "CLASSIC_TIKHONOV", "IMPROVED_TIKHONOV",
           "IMPROVED_STEP_GROWTH", "IMPROVED_STEP_MAX", "IMPROVED_BACKOFF", "PRIOR_WEIGHT"]

CLASSIC_TIKHONOV = 1e-3           # lambda / sigma_max per line (classic)
IMPROVED_TIKHONOV = 1e-2          # lambda / sigma_max per line (improved)
IMPROVED_STEP_GROWTH = 1.5        # step x this after an accepted iteration (not the first) ...
IMPROVED_STEP_MAX = 1.0           # ... capped at this (whatever the starting gain)
IMPROVED_BACKOFF = 0.5            # step x this when the error grew
PRIOR_WEIGHT = 0.1                # weight of the identified H0 against the (du, dy) data


@dataclass(frozen=True)
class LawStep:
    """What a law made of a played drive: the next drive spectrum, whether the played one is
    accepted, the step for the next drive (``None``: the law has no step control) and a note for
    the progress line."""

    U_next: np.ndarray
    accepted: bool = True
    step_next: float | None = None
    note: str = ""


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
        Hinv = tikhonov_inverse(model.H0, cls.tikhonov, weights)
        # H is H0 until a law replaces it (never changed in place): no copy of the record-grid FRF
        return cls(H0=model.H0, H=model.H0, Hinv=Hinv, beta_line=beta_line, step=float(gain),
                   **cls._extra_start(weights=weights, band_lines=band_lines))

    @classmethod
    def _extra_start(cls, **_: Any) -> dict[str, Any]:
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
        return cls(H0=st["H0"], H=st["H"], Hinv=st["Hinv"], beta_line=st["beta_line"],
                   step=float(st["step"]))


class ImprovedLaw(_Law):
    """Per-line gain, FRF update, step control and back-off.

    * next drive ``u_{k+1} = u_best + step * beta_line * H+ e_best``, from the best drive played
      so far and its error;
    * ``beta_line = gamma2_min / (1 + D/|G|^2)`` per line (lowest multiple coherence of the
      responses, the BLA's distortion of one realisation over its power), <= 1;
    * ``step`` starts at the gain; after an accepted iteration other than the first it becomes
      ``min(IMPROVED_STEP_MAX, 1.5 * step)`` (so a starting gain above 1.0 is cut to 1.0 at the
      first growth); when the mean rms error grows over the best so far the iteration is
      rejected and the step halved (back-off);
    * after every accepted iteration but the first, ``H`` is re-estimated from all (du, dy) pairs
      (regularised towards H0) and ``H+`` recomputed (``IMPROVED_TIKHONOV``).
    """

    name: ClassVar[str] = "improved"
    tikhonov: ClassVar[float] = IMPROVED_TIKHONOV

    def __init__(self, *, weights: np.ndarray, band_lines: np.ndarray, U_best=None, E_best=None,
                 U_prev=None, Y_prev=None, DU=None, DY=None, best_err: float = math.inf,
                 best_iter: int = 0, **kw: Any) -> None:
        super().__init__(**kw)
        self.weights, self.band_lines = weights, band_lines
        self.U_best, self.E_best, self.U_prev, self.Y_prev = U_best, E_best, U_prev, Y_prev
        self.DU, self.DY = DU, DY
        self.best_err, self.best_iter = best_err, best_iter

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
    def _extra_start(cls, *, weights: np.ndarray, band_lines: np.ndarray) -> dict[str, Any]:
        return {"weights": weights, "band_lines": band_lines}

    def update(self, k: int, U: np.ndarray, Y: np.ndarray, E: np.ndarray, err: float) -> LawStep:
        accepted, note = True, ""
        if err <= self.best_err:
            # accepted: update the model from this pair, grow the step
            if self.U_prev is not None:
                self.H = self._update_frf(U - self.U_prev, Y - self.Y_prev)
                self.Hinv = tikhonov_inverse(self.H, self.tikhonov, self.weights)
                self.step = min(IMPROVED_STEP_MAX, self.step * IMPROVED_STEP_GROWTH)
            self.U_prev, self.Y_prev = U, Y
            self.U_best, self.E_best = U, E
            self.best_err, self.best_iter = err, k
        else:
            # diverging: back off to the best drive with half the step
            accepted = False
            self.step = IMPROVED_BACKOFF * self.step
            note = f" (error grew: back to iteration {self.best_iter}, step {self.step:.3g})"
        U_next = self.U_best + self.step * self.beta_line * apply_lines(self.Hinv, self.E_best)
        return LawStep(U_next, accepted=accepted, step_next=float(self.step), note=note)

    def _update_frf(self, dU: np.ndarray, dY: np.ndarray) -> np.ndarray:
        """Re-estimate H per line from all (du, dy) pairs so far, regularised towards the
        identified H0 (no pooling of neighbouring lines):

            H = (sum dy du^H + mu H0) (sum du du^H + mu I)^-1,   mu = PRIOR_WEIGHT trace(sum du du^H) / n_in.

        Lines out of band are zero."""
        DU = dU[None] if self.DU is None else np.concatenate([self.DU, dU[None]])
        DY = dY[None] if self.DY is None else np.concatenate([self.DY, dY[None]])
        self.DU, self.DY = DU, DY
        H0 = self.H0
        n_in = H0.shape[1]
        Syu = np.einsum("pof,pif->foi", DY, DU.conj())     # (f, o, i)
        Suu = np.einsum("pjf,pif->fji", DU, DU.conj())     # (f, i, i)
        # einsum's output follows its inputs' memory layout, and the sums below round
        # differently on another layout (a resumed run would then differ from an uninterrupted
        # one in the last digits): C order, as the former pooling (convolve1d) returned them
        Syu, Suu = np.ascontiguousarray(Syu), np.ascontiguousarray(Suu)
        mu = PRIOR_WEIGHT * np.real(np.trace(Suu, axis1=1, axis2=2)) / n_in
        mu = np.maximum(mu, 1e-300)
        H0f = np.moveaxis(H0, -1, 0)
        A = Suu + mu[:, None, None] * np.eye(n_in)
        B = Syu + mu[:, None, None] * H0f
        Hf = np.linalg.solve(np.swapaxes(A, 1, 2), np.swapaxes(B, 1, 2))     # solve H A = B
        Hf = np.swapaxes(Hf, 1, 2)
        H = np.moveaxis(Hf, 0, -1)
        H[:, :, ~self.band_lines] = 0
        return H

    def state(self) -> dict[str, Any]:
        return {"U_best": self.U_best, "E_best": self.E_best, "U_prev": self.U_prev, "Y_prev": self.Y_prev,
                "H": self.H, "H0": self.H0, "Hinv": self.Hinv, "beta_line": self.beta_line,
                "DU": self.DU, "DY": self.DY, "step": float(self.step), "best_err": self.best_err,
                "best_iter": int(self.best_iter)}

    @classmethod
    def from_state(cls, st: dict[str, Any], *, weights: np.ndarray, band_lines: np.ndarray):
        best_err = math.inf if st.get("best_err") is None else float(st["best_err"])
        return cls(H0=st["H0"], H=st["H"], Hinv=st["Hinv"], beta_line=st["beta_line"],
                   step=float(st["step"]), weights=weights, band_lines=band_lines,
                   U_best=st.get("U_best"), E_best=st.get("E_best"), U_prev=st.get("U_prev"),
                   Y_prev=st.get("Y_prev"), DU=st.get("DU"), DY=st.get("DY"),
                   best_err=best_err, best_iter=int(st["best_iter"]))


LAWS: dict[str, type[_Law]] = {"classic": ClassicLaw, "improved": ImprovedLaw}
