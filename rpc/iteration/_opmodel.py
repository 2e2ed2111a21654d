"""The improved law's model of the rig, fitted from the (drive, response) pairs the iteration plays.

A grey-box model: the identified FRF ``H0`` with one complex factor per response channel and
line, plus an even term of each channel's own velocity,

    y_o = c_o (H0 u)_o + g_o B|v_o|,        v_o = ∫ y_o dt (in band),

per line of the record's spectrum, ``B`` the band limit (brick-wall on the record's FFT, as the
iteration does).  For a spindle acceleration ``v_o`` is the wheel's vertical velocity, at the
wheel-hop frequencies the velocity across the corner's damper; an asymmetric damper,
``F = c̄ v + Δc |v|``, adds exactly such an even term, and its Jacobian ``c̄ + Δc sign(v)``
switches with the sign of the motion (rebound vs bump), which no per-line FRF represents.  The
model is fitted from the drives and responses the rig produced, never from the plant's
parameters.

Shapes: spectra ``(n_channels, n_freq)``, FRFs ``(n_outputs, n_inputs, n_freq)``, a stack of
pairs ``(n_pairs, n_channels, n_freq)``, time signals ``(n_channels, n_samples)``; ``n`` the
record's samples, ``fs`` its rate in Hz (spectra of ``numpy.fft.rfft`` of the whole record).

* :func:`fit_grey_box`: ``c`` and ``g`` by least squares over all pairs played, each line
  pooled with its ``POOL_HALF_WIDTH`` neighbours each side (one record gives one pair per line;
  pooling makes the two factors estimable from u0's pair alone), shrunk towards ``c = 1``,
  ``g = 0`` where the pooled energy is small against the band's mean (``MODEL_SHRINK``);
* :func:`response_change`: the model's response change for a drive change from a played
  pair (implicit in ``v``: ``MODEL_SWEEPS`` fixed-point sweeps);
* :func:`newton_step`: the drive change whose predicted response change is the error
  (``NEWTON_SWEEPS`` sweeps of ``du += H+ (e - dy_model(du))``);
* :func:`miss_line_gain`: the per-line gain of the next step from how far the model missed the
  response change of the step just played (``1 / (1 + sigma^2)``, ``sigma^2`` the miss's power
  over the predicted change's, pooled over ``MISS_REL_WIDTH`` of each line's frequency).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

from ._lines import LineMatrix, apply_lines, local_mean

__all__ = ["POOL_HALF_WIDTH", "MODEL_SHRINK", "MODEL_SWEEPS", "NEWTON_SWEEPS", "GreyBox",
           "pool_lines", "velocity", "even_feature", "pair_features", "fit_grey_box", "response_change",
           "newton_step", "MISS_REL_WIDTH", "miss_line_gain", "line_gain_from_miss"]

POOL_HALF_WIDTH = 8     # lines each side pooled into one estimate (0.39 Hz each side at 22.6 s)
MODEL_SHRINK = 0.01     # regularisation energy, x the band's mean pooled energy
MODEL_SWEEPS = 3        # fixed-point sweeps of the model's implicit velocity term
NEWTON_SWEEPS = 8       # sweeps of the Newton step on the model
MISS_REL_WIDTH = 0.05   # half width of the window pooling the model's miss, x the line's frequency


def pool_lines(x: np.ndarray, half_width: int = POOL_HALF_WIDTH) -> np.ndarray:
    """Sum of ``x`` over the ``2 half_width + 1`` lines centred on each line (last axis; lines
    beyond the record's ends count as zero).  Real or complex."""
    if half_width <= 0:
        return np.array(x, copy=True)
    w = 2 * half_width + 1
    if np.iscomplexobj(x):
        return (uniform_filter1d(np.ascontiguousarray(x.real), w, axis=-1, mode="constant")
                + 1j * uniform_filter1d(np.ascontiguousarray(x.imag), w, axis=-1, mode="constant")) * w
    return uniform_filter1d(np.ascontiguousarray(x), w, axis=-1, mode="constant") * w


class GreyBox:
    """The record's grid and band for the model: ``n`` samples at ``fs`` Hz, ``band_lines``
    (n_freq,) the in-band lines."""

    def __init__(self, n: int, fs: float, band_lines: np.ndarray) -> None:
        self.n, self.fs, self.band_lines = int(n), float(fs), np.asarray(band_lines, bool)
        f = np.fft.rfftfreq(self.n, 1.0 / self.fs)
        if f.size != self.band_lines.size:
            raise ValueError(f"{self.band_lines.size} band lines for a record of {n} samples")
        self.lines = self.band_lines & (f > 0)              # the lines integrated (no mean)
        self.iw = np.where(self.lines, 2j * np.pi * f, 1.0)  # rad/s; 1 elsewhere (unused)
        live = np.flatnonzero(self.band_lines)
        #: the band's lines, first to last: where the played pairs are kept
        self.band_slice = slice(int(live[0]), int(live[-1]) + 1) if live.size else slice(0, 0)

    def cut(self, X: np.ndarray) -> np.ndarray:
        """``X`` (..., n_freq) on the band's lines (``band_slice``), a copy."""
        return np.array(X[..., self.band_slice])

    def full(self, Xb: np.ndarray) -> np.ndarray:
        """A spectrum on the band's lines (..., m) on every line of the record (zero elsewhere)."""
        out = np.zeros(Xb.shape[:-1] + (self.band_lines.size,), dtype=Xb.dtype)
        out[..., self.band_slice] = Xb
        return out

    def band(self, x: np.ndarray) -> np.ndarray:
        """Spectrum of the time signals ``x`` (o, n), band-limited."""
        X = np.fft.rfft(x, axis=-1)
        X[..., ~self.band_lines] = 0
        return X


def velocity(Y: np.ndarray, grid: GreyBox) -> np.ndarray:
    """``v = ∫ y dt`` in time (o, n) from the response spectrum ``Y`` (o, n_freq) (m/s^2 ->
    m/s), in band (the integral's mean and the out-of-band lines are zero)."""
    V = np.where(grid.lines, Y / grid.iw, 0.0)
    return np.fft.irfft(V, n=grid.n, axis=-1)


def even_feature(Y: np.ndarray, grid: GreyBox) -> np.ndarray:
    """``B|v|`` (o, n_freq), the band-limited spectrum of the velocity's magnitude."""
    return grid.band(np.abs(velocity(Y, grid)))


def pair_features(Y_pairs: np.ndarray, grid: GreyBox) -> np.ndarray:
    """``B|v(Y)|`` (p, o, m) of each played response ``Y_pairs`` (p, o, m), both on the band's
    lines ``grid.band_slice`` (:func:`even_feature`: two whole-record FFTs per pair)."""
    sl = grid.band_slice
    return np.array([even_feature(grid.full(Y), grid)[:, sl] for Y in Y_pairs])


def fit_grey_box(H0: "np.ndarray | LineMatrix", U_pairs: np.ndarray, Y_pairs: np.ndarray,
                 grid: GreyBox, F_pairs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``c`` (o, n_freq) and ``g`` (o, n_freq) with ``Y ~ c (H0 U) + g B|v(Y)|`` over every pair
    (``U_pairs`` (p, i, m) drives played, ``Y_pairs`` (p, o, m) their band-limited responses,
    both on the band's lines ``grid.band_slice`` only: a pair is a tenth of its record's
    spectrum so): per channel and line a 2x2 least-squares problem pooled over neighbouring
    lines, regularised towards ``c = 1``, ``g = 0``; ``c = 1``, ``g = 0`` out of band.
    ``F_pairs``: the pairs' :func:`pair_features` when the caller keeps them (they do not change
    as pairs are added); made here otherwise."""
    sl = grid.band_slice
    H0b = H0.on(sl) if isinstance(H0, LineMatrix) else np.asarray(H0)[..., sl]
    P = np.einsum("oif,pif->pof", H0b, U_pairs)
    F = pair_features(Y_pairs, grid) if F_pairs is None else F_pairs
    # the pooled sums on the band's lines alone: every term is zero beyond them, as the pooling
    # (zero beyond the ends) takes it
    a11 = pool_lines(np.sum(np.abs(P) ** 2, axis=0))
    a22 = pool_lines(np.sum(np.abs(F) ** 2, axis=0))
    a12 = pool_lines(np.sum(P.conj() * F, axis=0))
    b1 = pool_lines(np.sum(P.conj() * Y_pairs, axis=0))
    b2 = pool_lines(np.sum(F.conj() * Y_pairs, axis=0))
    bl = grid.band_lines[sl]
    n_o = Y_pairs.shape[1]
    c = np.ones((n_o, grid.band_lines.size), complex)
    g = np.zeros((n_o, grid.band_lines.size), complex)
    # the shrinkage energies (per channel); a channel without energy keeps c = 1, g = 0
    m1 = MODEL_SHRINK * np.mean(a11[:, bl], axis=1, keepdims=True)
    m2 = MODEL_SHRINK * np.mean(a22[:, bl], axis=1, keepdims=True)
    m1 = np.where(m1 > 0, m1, 1.0)
    m2 = np.where(m2 > 0, m2, 1.0)
    A11, A22 = a11[:, bl] + m1, a22[:, bl] + m2
    a12, b1, b2 = a12[:, bl], b1[:, bl] + m1, b2[:, bl]        # prior c = 1 (the m1 term), g = 0
    det = A11 * A22 - np.abs(a12) ** 2                         # >= m1 m2 > 0 (Cauchy-Schwarz)
    idx = np.flatnonzero(grid.band_lines)
    c[:, idx] = (A22 * b1 - a12 * b2) / det
    g[:, idx] = (A11 * b2 - a12.conj() * b1) / det
    return c, g


def response_change(H: np.ndarray, g: np.ndarray, dU: np.ndarray, Y_ref: np.ndarray,
                    grid: GreyBox) -> np.ndarray:
    """The model's response change (o, n_freq) for the drive change ``dU`` (i, n_freq) from the
    played pair whose response is ``Y_ref``: ``dy = H du + g B(|v_ref + ∫dy| - |v_ref|)``."""
    return _ReferencePair(Y_ref, grid).response_change(H, g, dU)


def newton_step(H: np.ndarray, Hinv: np.ndarray, g: np.ndarray, E: np.ndarray, Y_ref: np.ndarray,
                grid: GreyBox) -> np.ndarray:
    """The drive change (i, n_freq) whose model response change (:func:`response_change`) is
    the error ``E`` (o, n_freq) of the pair with response ``Y_ref``: ``du = H+ e``, then
    ``du += H+ (e - dy(du))``, ``NEWTON_SWEEPS`` times (``Hinv`` (i, o, n_freq) the regularised
    inverse of ``H``)."""
    ref = _ReferencePair(Y_ref, grid)          # its velocity once, not once per sweep
    dU = apply_lines(Hinv, E)
    for _ in range(NEWTON_SWEEPS):
        dU = dU + apply_lines(Hinv, E - ref.response_change(H, g, dU))
    return dU


class _ReferencePair:
    """The played pair a change is taken from: its velocity ``v_ref`` and ``|v_ref|`` in time
    (o, n), made once for every change asked of it (a whole record's inverse FFT each)."""

    def __init__(self, Y_ref: np.ndarray, grid: GreyBox) -> None:
        self.grid = grid
        self.v = velocity(Y_ref, grid)
        self.abs_v = np.abs(self.v)

    def response_change(self, H: np.ndarray, g: np.ndarray, dU: np.ndarray) -> np.ndarray:
        """See :func:`response_change` (``MODEL_SWEEPS`` fixed-point sweeps of the implicit
        velocity term)."""
        grid = self.grid
        lin = apply_lines(H, dU)
        dY = lin
        for _ in range(MODEL_SWEEPS):
            dY = lin + g * grid.band(np.abs(self.v + velocity(dY, grid)) - self.abs_v)
        return dY


def miss_line_gain(Y: np.ndarray, Y_pred: np.ndarray, Y_ref: np.ndarray, grid: GreyBox,
                   rel_width: float = MISS_REL_WIDTH) -> np.ndarray:
    """The gain per line (n_freq,) of a step on a model that misses by what it missed on the
    step just played: ``1 / (1 + sigma^2)``.

    ``Y`` (o, n_freq) the measured response of the drive just played, ``Y_pred`` the model's
    prediction of it, ``Y_ref`` the response of the pair the step was taken from.  ``sigma^2`` is
    the power of the miss ``Y - Y_pred`` over that of the predicted change ``Y_pred - Y_ref``,
    summed over the channels and pooled over the lines within ``+-rel_width x f``
    (:func:`~rpc.iteration._lines.local_mean`).  A step ``beta du`` whose real change misses the
    predicted one by a relative error of variance ``sigma^2`` (uncorrelated with it) leaves the
    least error at ``beta = 1/(1 + sigma^2)``.  The miss includes the rig's noise and its drift
    between drives, so the gain falls as the error nears the rig's floor.  Zero outside the band's
    lines."""
    return line_gain_from_miss(Y - Y_pred, Y_pred - Y_ref, grid, rel_width)


def line_gain_from_miss(miss: np.ndarray, change: np.ndarray, grid: GreyBox,
                        rel_width: float = MISS_REL_WIDTH) -> np.ndarray:
    """``1 / (1 + sigma^2)`` per line (n_freq,), ``sigma^2`` the power of ``miss`` (o, n_freq)
    over that of ``change`` (o, n_freq), each summed over the channels and pooled over the lines
    within ``+-rel_width x f`` (:func:`miss_line_gain`); zero outside the band's lines."""
    sl = grid.band_slice
    f = np.arange(grid.band_lines.size)[sl] * (grid.fs / grid.n)
    m2 = np.sum(np.abs(miss[..., sl]) ** 2, axis=0)
    c2 = np.sum(np.abs(change[..., sl]) ** 2, axis=0)
    sigma2 = local_mean(f, m2, rel_width) / np.maximum(local_mean(f, c2, rel_width), 1e-300)
    beta = np.zeros(grid.band_lines.size)
    beta[sl] = 1.0 / (1.0 + sigma2)
    return np.where(grid.band_lines, beta, 0.0)
