"""The grey-box model of the rig, fitted from the (drive, response) pairs the iteration plays.

The identified FRF ``H0`` with one complex factor per response channel and line, plus an even
term of each channel's own velocity,

    y_o = c_o (H0 u)_o + g_o B|v_o|,        v_o = ∫ y_o dt (in band),

per line of the record's spectrum, ``B`` the band limit (brick-wall on the record's FFT, as the
iteration does).  For a spindle acceleration ``v_o`` is the wheel's vertical velocity, at the
wheel-hop frequencies the velocity across the corner's damper; an asymmetric damper,
``F = c̄ v + Δc |v|``, adds exactly such an even term, and its Jacobian ``c̄ + Δc sign(v)``
switches with the sign of the motion (rebound vs bump), which no per-line FRF represents.  The
model is fitted from the drives and responses the rig produced, never from the plant's
parameters.

Shapes: spectra ``(n_channels, n_freq)``, FRFs ``(n_outputs, n_inputs, n_freq)``, a stack of
pairs ``(n_pairs, n_channels, m)`` on the band's lines, time signals ``(n_channels, n_samples)``
(:mod:`rpc.iteration.models._grid`).  Its numbers are :class:`rpc.iteration.LawSettings`'s
``pool_half_width``, ``greybox_shrink``, ``greybox_sweeps`` and ``greybox_newton_sweeps``.

* :func:`fit_grey_box`: ``c`` and ``g`` by least squares over all pairs played, each line
  pooled with its neighbours (one record gives one pair per line; pooling makes the two factors
  estimable from u0's pair alone), shrunk towards ``c = 1``, ``g = 0`` where the pooled energy is
  small against the band's mean;
* :func:`response_change`: the model's response change for a drive change from a played pair
  (implicit in ``v``: fixed-point sweeps);
* :func:`newton_step`: the drive change whose predicted response change is the error
  (sweeps of ``du += H+ (e - dy_model(du))``);
* :class:`GreyBoxModel`: the three as the model interface the improved law uses (fit, predict,
  step).
"""

from __future__ import annotations

import numpy as np

from .._lawsettings import DEFAULT, LawSettings
from .._lines import LineMatrix, apply_lines, tikhonov_inverse
from ._grid import RecordGrid, pool_lines, prior_energy

__all__ = ["GreyBoxModel", "velocity", "even_feature", "pair_features", "fit_grey_box",
           "response_change", "newton_step"]


def velocity(Y: np.ndarray, grid: RecordGrid) -> np.ndarray:
    """``v = ∫ y dt`` in time (o, n) from the response spectrum ``Y`` (o, n_freq) (m/s^2 ->
    m/s), in band (the integral's mean and the out-of-band lines are zero)."""
    V = np.where(grid.lines, Y / grid.iw, 0.0)
    return np.fft.irfft(V, n=grid.n, axis=-1)


def even_feature(Y: np.ndarray, grid: RecordGrid) -> np.ndarray:
    """``B|v|`` (o, n_freq), the band-limited spectrum of the velocity's magnitude."""
    return grid.band(np.abs(velocity(Y, grid)))


def pair_features(Y_pairs: np.ndarray, grid: RecordGrid) -> np.ndarray:
    """``B|v(Y)|`` (p, o, m) of each played response ``Y_pairs`` (p, o, m), both on the band's
    lines ``grid.band_slice`` (:func:`even_feature`: two whole-record FFTs per pair)."""
    sl = grid.band_slice
    return np.array([even_feature(grid.full(Y), grid)[:, sl] for Y in Y_pairs])


def fit_grey_box(H0: "np.ndarray | LineMatrix", U_pairs: np.ndarray, Y_pairs: np.ndarray,
                 grid: RecordGrid, F_pairs: np.ndarray | None = None,
                 cfg: LawSettings = DEFAULT) -> tuple[np.ndarray, np.ndarray]:
    """``c`` (o, n_freq) and ``g`` (o, n_freq) with ``Y ~ c (H0 U) + g B|v(Y)|`` over every pair
    (``U_pairs`` (p, i, m) drives played, ``Y_pairs`` (p, o, m) their band-limited responses,
    both on the band's lines ``grid.band_slice`` only: a pair is a tenth of its record's
    spectrum so): per channel and line a 2x2 least-squares problem pooled over
    ``cfg.pool_half_width`` lines each side, drawn towards ``c = 1``, ``g = 0`` by
    ``cfg.greybox_shrink`` (:func:`~rpc.iteration.models._grid.prior_energy`); ``c = 1``,
    ``g = 0`` out of band.  ``F_pairs``: the pairs' :func:`pair_features` when the caller keeps
    them (they do not change as pairs are added); made here otherwise."""
    sl, hw = grid.band_slice, cfg.pool_half_width
    H0b = H0.on(sl) if isinstance(H0, LineMatrix) else np.asarray(H0)[..., sl]
    P = np.einsum("oif,pif->pof", H0b, U_pairs)
    F = pair_features(Y_pairs, grid) if F_pairs is None else F_pairs
    # the pooled sums on the band's lines alone: every term is zero beyond them, as the pooling
    # (zero beyond the ends) takes it
    a11 = pool_lines(np.sum(np.abs(P) ** 2, axis=0), hw)
    a22 = pool_lines(np.sum(np.abs(F) ** 2, axis=0), hw)
    a12 = pool_lines(np.sum(P.conj() * F, axis=0), hw)
    b1 = pool_lines(np.sum(P.conj() * Y_pairs, axis=0), hw)
    b2 = pool_lines(np.sum(F.conj() * Y_pairs, axis=0), hw)
    bl = grid.band_lines[sl]
    n_o = Y_pairs.shape[1]
    c = np.ones((n_o, grid.band_lines.size), complex)
    g = np.zeros((n_o, grid.band_lines.size), complex)
    m1 = prior_energy(a11[:, bl], cfg.greybox_shrink)
    m2 = prior_energy(a22[:, bl], cfg.greybox_shrink)
    A11, A22 = a11[:, bl] + m1, a22[:, bl] + m2
    a12, b1, b2 = a12[:, bl], b1[:, bl] + m1, b2[:, bl]        # prior c = 1 (the m1 term), g = 0
    det = A11 * A22 - np.abs(a12) ** 2                         # >= m1 m2 > 0 (Cauchy-Schwarz)
    idx = np.flatnonzero(grid.band_lines)
    c[:, idx] = (A22 * b1 - a12 * b2) / det
    g[:, idx] = (A11 * b2 - a12.conj() * b1) / det
    return c, g


def response_change(H: np.ndarray, g: np.ndarray, dU: np.ndarray, Y_ref: np.ndarray,
                    grid: RecordGrid, cfg: LawSettings = DEFAULT) -> np.ndarray:
    """The model's response change (o, n_freq) for the drive change ``dU`` (i, n_freq) from the
    played pair whose response is ``Y_ref``: ``dy = H du + g B(|v_ref + ∫dy| - |v_ref|)``."""
    return _ReferencePair(Y_ref, grid).response_change(H, g, dU, cfg.greybox_sweeps)


def newton_step(H: np.ndarray, Hinv: np.ndarray, g: np.ndarray, E: np.ndarray, Y_ref: np.ndarray,
                grid: RecordGrid, cfg: LawSettings = DEFAULT) -> np.ndarray:
    """The drive change (i, n_freq) whose model response change (:func:`response_change`) is
    the error ``E`` (o, n_freq) of the pair with response ``Y_ref``: ``du = H+ e``, then
    ``du += H+ (e - dy(du))``, ``cfg.greybox_newton_sweeps`` times (``Hinv`` (i, o, n_freq) the
    regularised inverse of ``H``)."""
    ref = _ReferencePair(Y_ref, grid)          # its velocity once, not once per sweep
    dU = apply_lines(Hinv, E)
    for _ in range(cfg.greybox_newton_sweeps):
        dU = dU + apply_lines(Hinv, E - ref.response_change(H, g, dU, cfg.greybox_sweeps))
    return dU


class _ReferencePair:
    """The played pair a change is taken from: its velocity ``v_ref`` and ``|v_ref|`` in time
    (o, n), made once for every change asked of it (a whole record's inverse FFT each)."""

    def __init__(self, Y_ref: np.ndarray, grid: RecordGrid) -> None:
        self.grid = grid
        self.v = velocity(Y_ref, grid)
        self.abs_v = np.abs(self.v)

    def response_change(self, H: np.ndarray, g: np.ndarray, dU: np.ndarray, sweeps: int) -> np.ndarray:
        """See :func:`response_change` (``sweeps`` fixed-point sweeps of the implicit velocity
        term)."""
        grid = self.grid
        lin = apply_lines(H, dU)
        dY = lin
        for _ in range(sweeps):
            dY = lin + g * grid.band(np.abs(self.v + velocity(dY, grid)) - self.abs_v)
        return dY


class GreyBoxModel:
    """The grey-box as the improved law's model interface: :meth:`fit` to the played pairs,
    :meth:`predict` a drive's response, :meth:`step` the Newton step.

    Parameters
    ----------
    H0 : LineMatrix (o, i, n_freq)
        The identified FRF on the record's grid (smoothed: :func:`rpc.iteration.laws.smoothed`).
    weights : ndarray (o,)
        The channels' least-squares weights of the inverse.
    grid : RecordGrid
    cfg : LawSettings

    Attributes
    ----------
    H, Hinv : LineMatrix
        The model in use, ``diag(c) H0`` once fitted (``H0`` before), and its Tikhonov inverse
        (``cfg.improved_tikhonov``).
    g : ndarray (o, n_freq) or None
        The even term's factor (None before the first fit).
    """

    name = "grey-box"

    def __init__(self, H0, weights: np.ndarray, grid: RecordGrid, cfg: LawSettings = DEFAULT, *,
                 H=None, Hinv=None, g=None) -> None:
        self.H0, self.weights, self.grid, self.cfg = H0, weights, grid, cfg
        self.H = H0 if H is None else H
        self.Hinv = tikhonov_inverse(self.H, cfg.improved_tikhonov, weights) if Hinv is None else Hinv
        self.g = g

    def fit(self, U_pairs: np.ndarray, Y_pairs: np.ndarray, F_pairs: np.ndarray) -> None:
        """``c`` and ``g`` from every pair (:func:`fit_grey_box`), then ``H`` and its inverse."""
        c, self.g = fit_grey_box(self.H0, U_pairs, Y_pairs, self.grid, F_pairs, self.cfg)
        self.H = self.H0.scale_rows(c)
        self.Hinv = None                       # the earlier inverse freed before the new one is made
        self.Hinv = tikhonov_inverse(self.H, self.cfg.improved_tikhonov, self.weights)

    def predict(self, U: np.ndarray, U_ref: np.ndarray, Y_ref: np.ndarray) -> np.ndarray:
        """The response (o, n_freq) to the drive spectrum ``U`` from the played pair
        (``U_ref``, ``Y_ref``)."""
        return Y_ref + response_change(self.H, self.g, U - U_ref, Y_ref, self.grid, self.cfg)

    def step(self, E: np.ndarray, Y_ref: np.ndarray) -> np.ndarray:
        """The drive change that removes the error ``E`` of the pair with response ``Y_ref``."""
        return newton_step(self.H, self.Hinv, self.g, E, Y_ref, self.grid, self.cfg)
