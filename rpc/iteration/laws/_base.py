"""What both laws share: the played drive they learn from, the step they return, their start."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .._lawsettings import DEFAULT, LawSettings
from .._lines import RecordFRF, apply_lines

__all__ = ["Played", "LawStep", "Law"]


@dataclass(frozen=True)
class Played:
    """One drive as played and measured, what a law's update learns from.

    Attributes
    ----------
    k : int
        Its iteration (u0 is 1).
    U : ndarray (4, n_freq)
        The spectrum of the drive played (tapered).
    Y, E : ndarray (o, n_freq)
        The measured response, band-limited, and the error ``Yt - Y``.
    err : float
        The mean rms error over the channels (%, test part, band).
    plates : ndarray (4, n) or None
        The plate positions measured (the physical model's input).
    Y_pred : ndarray (o, n_freq) or None
        The law's prediction of ``Y`` made before the drive was played (:meth:`Law.predict`;
        None when it had none).
    """

    k: int
    U: np.ndarray
    Y: np.ndarray
    E: np.ndarray
    err: float
    plates: np.ndarray | None = None
    Y_pred: np.ndarray | None = None


@dataclass(frozen=True)
class LawStep:
    """What a law made of a played drive.

    Attributes
    ----------
    U_next : ndarray (4, n_freq)
        The next drive's spectrum.
    accepted : bool
        Whether the played drive became the base of the next step.
    step_next : float or None
        The next step's size (None: the law has no step control).
    Y_pred : ndarray (o, n_freq) or None
        The law's prediction of the played drive's response (None: it had no model).
    line_gain_next : float or None
        The next step's line gain weighted by the error it corrects (None: it does not change).
    model : str or None
        The model the next step was made on ("specimen" or "grey-box"; None: no model).
    report : dict
        What the step did, for the progress line (:func:`rpc.iteration._progress.law_note`).
    """

    U_next: np.ndarray
    accepted: bool = True
    step_next: float | None = None
    Y_pred: np.ndarray | None = None
    line_gain_next: float | None = None
    model: str | None = None
    report: dict[str, Any] = field(default_factory=dict)


class Law:
    """A law: made by :meth:`start` (a fresh run) or :meth:`from_record` (a run file), it gives
    the first drive, predicts a drive's response, and makes the next drive from a played one.

    Subclasses set ``name`` and ``State`` (a :class:`~rpc.iteration.laws._state.LawState`) and
    keep everything they remember in ``self.st``; the run file's state is ``self.st.to_record()``.
    """

    name: ClassVar[str]
    wants_plates: bool = False

    def __init__(self, st: Any, *, weights: np.ndarray, band_lines: np.ndarray,
                 cfg: LawSettings = DEFAULT) -> None:
        self.st, self.weights, self.band_lines, self.cfg = st, weights, band_lines, cfg

    @classmethod
    def start(cls, model: RecordFRF, *, gain: float, weights: np.ndarray, band_lines: np.ndarray,
              cfg: LawSettings = DEFAULT) -> "Law":
        raise NotImplementedError

    @classmethod
    def from_record(cls, record: dict[str, Any], *, weights: np.ndarray, band_lines: np.ndarray,
                    cfg: LawSettings = DEFAULT) -> "Law":
        """The law as saved in a run file (``record``: the state's fields by name)."""
        return cls(cls.State.from_record(record), weights=weights, band_lines=band_lines, cfg=cfg)

    def record(self) -> dict[str, Any]:
        """The state for the run file."""
        return self.st.to_record()

    @property
    def step(self) -> float:
        return float(self.st.step)

    def first_drive(self, Yt: np.ndarray) -> np.ndarray:
        """``u0 = H+ yt`` (spectra, band-limited target)."""
        return apply_lines(self.st.Hinv, Yt)

    def predict(self, U: np.ndarray) -> np.ndarray | None:
        """The law's own prediction of the response to the drive spectrum ``U`` (None: none)."""
        return None

    def retreat(self) -> np.ndarray | None:
        """The next drive with a shorter step from the same base (None: the law cannot)."""
        return None

    @staticmethod
    def apply(M: Any, X: np.ndarray) -> np.ndarray:
        return apply_lines(M, X)
