"""The classic RPC law: a fixed fraction of the inverse FRF's correction at every drive."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .._lawsettings import DEFAULT, LawSettings
from .._lines import LineMatrix, RecordFRF, apply_lines, tikhonov_inverse
from ._base import Law, LawStep, Played
from ._state import ClassicState

__all__ = ["ClassicLaw"]


class ClassicLaw(Law):
    """``u0 = H+ yt``, ``u_{k+1} = u_k + gain * beta_line * H+ (yt - y_k)``.

    ``H+`` the Tikhonov-regularised inverse of the identified FRF (``cfg.classic_tikhonov`` x
    sigma_max per line), ``beta_line`` 1 on the in-band lines the FRF covers and 0 elsewhere,
    ``gain`` fixed.  Every drive is accepted.

    Examples
    --------
    >>> from rpc.iteration import iterate
    >>> result = iterate(target, method="classic", gain=0.5)   # doctest: +SKIP
    """

    name: ClassVar[str] = "classic"
    State = ClassicState

    @property
    def H(self) -> LineMatrix:
        """The model in use: the identified FRF."""
        return self.st.H0

    @classmethod
    def start(cls, model: RecordFRF, *, gain: float, weights: np.ndarray, band_lines: np.ndarray,
              cfg: LawSettings = DEFAULT) -> "ClassicLaw":
        H0 = LineMatrix.from_full(model.H0)          # the band's lines only
        st = ClassicState(H0=H0, Hinv=tikhonov_inverse(H0, cfg.classic_tikhonov, weights),
                          beta_line=np.where(model.inb, 1.0, 0.0), step=float(gain))
        return cls(st, weights=weights, band_lines=band_lines, cfg=cfg)

    def update(self, played: Played) -> LawStep:
        """The next drive: the played one plus ``gain`` x the inverse's correction of its error."""
        st = self.st
        return LawStep(played.U + st.step * st.beta_line * apply_lines(st.Hinv, played.E))
