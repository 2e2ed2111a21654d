"""The improved law's step control and its acceptance rule.

:class:`StepControl` is everything about how far the next step goes: its size (a full step
first, growth after an accepted drive, back-off after a rejected one, a halving before a drive
over a limit is checked again) and its gain per line (the identification's, raised where the
model predicted the step just played).  :class:`Acceptance` is the one rule that says whether a
played drive becomes the base of the next step.  Both read their numbers from
:class:`~rpc.iteration.LawSettings` and change only the law's
:class:`~rpc.iteration.laws._state.ImprovedState`.
"""

from __future__ import annotations

import numpy as np

from .._lawsettings import DIVISION_FLOOR, LawSettings
from .._lines import RecordFRF, local_mean
from ..models import RecordGrid

__all__ = ["StepControl", "Acceptance", "identification_line_gain", "line_gain_from_miss",
           "miss_line_gain"]


def identification_line_gain(model: RecordFRF) -> np.ndarray:
    """The first step's gain per line: ``gamma2_min / (1 + D/|G|^2)`` on the lines the FRF
    covers (each factor when the FRF carries it: the lowest multiple coherence of the responses,
    the BLA's distortion of one realisation over its power), 0 elsewhere."""
    beta_line = np.where(model.inb, 1.0, 0.0)
    frf, rows = model.frf, list(model.rows)
    if frf.distortion_var is not None:
        n_real = int(frf.n_realisations or 1)
        dist = model.interp(n_real * frf.distortion_var[rows]).sum(axis=(0, 1))
        g2 = (np.abs(model.H0) ** 2).sum(axis=(0, 1))
        beta_line = beta_line / (1.0 + dist / np.maximum(g2, DIVISION_FLOOR))
    if frf.multiple_coherence is not None:
        mc = model.interp(np.clip(frf.multiple_coherence[rows], 0, 1)).min(axis=0)
        beta_line = beta_line * mc
    return beta_line


def line_gain_from_miss(miss: np.ndarray, change: np.ndarray, grid: RecordGrid,
                        rel_width: float) -> np.ndarray:
    """``1 / (1 + sigma^2)`` per line (n_freq,), ``sigma^2`` the power of ``miss`` (o, n_freq)
    over that of ``change`` (o, n_freq), each summed over the channels and averaged over the
    lines within ``+-rel_width x f`` (:func:`~rpc.iteration._lines.local_mean`); zero outside
    the band's lines.  A step ``beta du`` whose real change misses the predicted one by a
    relative error of variance ``sigma^2`` (uncorrelated with it) leaves the least error at
    ``beta = 1/(1 + sigma^2)``."""
    sl = grid.band_slice
    f = grid.band_freq()
    m2 = np.sum(np.abs(miss[..., sl]) ** 2, axis=0)
    c2 = np.sum(np.abs(change[..., sl]) ** 2, axis=0)
    sigma2 = local_mean(f, m2, rel_width) / np.maximum(local_mean(f, c2, rel_width), DIVISION_FLOOR)
    beta = np.zeros(grid.band_lines.size)
    beta[sl] = 1.0 / (1.0 + sigma2)
    return np.where(grid.band_lines, beta, 0.0)


def miss_line_gain(Y: np.ndarray, Y_pred: np.ndarray, Y_ref: np.ndarray, grid: RecordGrid,
                   rel_width: float) -> np.ndarray:
    """The gain per line of a step on a model that misses by what it missed on the step just
    played (:func:`line_gain_from_miss` of the miss ``Y - Y_pred`` over the predicted change
    ``Y_pred - Y_ref``; ``Y`` the measured response, ``Y_pred`` the model's prediction of it,
    ``Y_ref`` the response of the pair the step was taken from).  The miss includes the rig's
    noise and its drift between drives, so the gain falls as the error nears the rig's floor."""
    return line_gain_from_miss(Y - Y_pred, Y_pred - Y_ref, grid, rel_width)


class Acceptance:
    """Whether a played drive becomes the base of the next step: its mean rms error is at most
    ``1 + drift_margin`` times the least accepted so far (within the margin it is the rig's drift,
    the oil warming between drives, not divergence: the step is taken from where the rig is now,
    not from a drive it no longer reproduces)."""

    def __init__(self, cfg: LawSettings) -> None:
        self.margin = cfg.drift_margin

    def accepts(self, err: float, least: float) -> bool:
        return err <= least * (1 + self.margin)


class StepControl:
    """How far the next step goes (see the module's doc), on the law's state ``st``.

    Parameters
    ----------
    st : ImprovedState
        Its ``step``, ``beta_line``, ``beta_ident``, ``U_best``, ``E_best`` and ``step_dir``.
    grid : RecordGrid
    cfg : LawSettings
    """

    def __init__(self, st, grid: RecordGrid, cfg: LawSettings) -> None:
        self.st, self.grid, self.cfg = st, grid, cfg

    # -- the step's size -----------------------------------------------------------------------
    def accepted(self, had_base: bool) -> None:
        """After an accepted drive: the step grows (not after u0, which had no base)."""
        if had_base:
            self.st.step = min(self.cfg.improved_step_max, self.st.step * self.cfg.step_growth)

    def rejected(self) -> None:
        """After a rejected drive: the step is halved (back-off to the base)."""
        self.st.step = self.cfg.backoff * self.st.step

    def retreat(self) -> np.ndarray | None:
        """The next drive with the step halved, from the same base (a drive over a limit is not
        played); None before the first step."""
        st = self.st
        if st.step_dir is None or st.U_best is None:
            return None
        st.step = self.cfg.backoff * st.step
        return st.U_best + st.step * self.grid.full(st.step_dir.data)

    # -- the step's gain per line -----------------------------------------------------------------
    def learn_from_miss(self, Y: np.ndarray, Y_pred: np.ndarray, Y_ref: np.ndarray) -> None:
        """The next step's gain: the larger of the identification's and what the model's miss of
        the step just played says (:func:`miss_line_gain`)."""
        self.st.beta_line = np.maximum(self.st.beta_ident, miss_line_gain(
            Y, Y_pred, Y_ref, self.grid, self.cfg.miss_rel_width))

    def learn_from_fit(self, miss: np.ndarray, E: np.ndarray) -> None:
        """The first step's gain when the physical model makes it: the larger of the
        identification's and what the model's own miss of u0's pair says (``miss`` over the
        error ``E`` it corrects, :func:`line_gain_from_miss`)."""
        self.st.beta_line = np.maximum(self.st.beta_ident, line_gain_from_miss(
            miss, E, self.grid, self.cfg.miss_rel_width))

    def next_drive(self, dU: np.ndarray) -> np.ndarray:
        """``U_best + step x beta_line x dU`` (the direction kept on the band's lines)."""
        st = self.st
        from .._lines import LineMatrix

        g = self.grid
        st.step_dir = LineMatrix(g.cut(st.beta_line * dU), g.band_slice.start, g.band_lines.size)
        return st.U_best + st.step * g.full(st.step_dir.data)

    def weighted_gain(self) -> float:
        """The next step's line gain weighted by the error it corrects:
        ``sum_f beta(f) sum_o |e_best|^2 / sum_f sum_o |e_best|^2`` (1 for a full step on every
        line that holds error)."""
        p = np.sum(np.abs(self.st.E_best) ** 2, axis=0)
        return float(np.sum(self.st.beta_line * p) / max(float(np.sum(p)), DIVISION_FLOOR))
