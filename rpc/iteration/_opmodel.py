"""The improved law's model of the rig, fitted from the (drive, response) pairs the iteration plays.

Everything is per line of the record's spectrum (``rfft`` of the whole record, see
docs/iteration.md); spectra are ``(n_channels, n_freq)``, FRFs ``(n_outputs, n_inputs, n_freq)``,
a stack of pairs ``(n_pairs, n_channels, n_freq)``.

Two corrections of the identified FRF ``H0``, both complex factors estimated by least squares
over a window of ``2 POOL_HALF_WIDTH + 1`` neighbouring lines (one record gives one pair per
line; pooling the neighbours is what makes a factor estimable from a single drive):

* the **operating point** (from the first drive's absolute pair ``(u0, y0)``): one factor per
  response channel and line, ``H_op = diag(c) H0`` with ``c_o = sum y_o conj(p_o) / sum |p_o|^2``,
  ``p = H0 u0`` the identified model's prediction.  ``u0`` is played at the test's own amplitude
  and spectrum, so ``c`` moves the identification's FRF to the test's operating point;
* the **incremental gain** (from the consecutive differences ``(du, dy)`` of every pair played
  after it, accepted or not): one factor per line common to all channels,
  ``H = s H_op`` with ``s = sum dy . conj(H_op du) / sum |H_op du|^2`` (a secant update of the
  model's gain along the directions the iteration moved in; the rig's response to a change of
  the drive is not its response to the drive: the specimen's asymmetric dampers make the
  secant gain of the record differ from the gain of a step).

Each factor is shrunk towards 1 where its pooled energy is small against the band's mean
(``+ MODEL_SHRINK x mean energy`` in numerator and denominator), so lines without drive energy
keep the identified FRF.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

__all__ = ["POOL_HALF_WIDTH", "MODEL_SHRINK", "pool_lines", "operating_point_factor",
           "incremental_factor", "predicted_response"]

POOL_HALF_WIDTH = 8     # lines each side pooled into one factor (0.39 Hz each side at 22.6 s)
MODEL_SHRINK = 0.01     # regularisation energy, x the band's mean pooled energy


def pool_lines(x: np.ndarray, half_width: int = POOL_HALF_WIDTH) -> np.ndarray:
    """Sum of ``x`` over the ``2 half_width + 1`` lines centred on each line (last axis; lines
    beyond the record's ends count as zero).  Real or complex."""
    if half_width <= 0:
        return np.array(x, copy=True)
    n = 2 * half_width + 1
    if np.iscomplexobj(x):
        return (uniform_filter1d(np.ascontiguousarray(x.real), n, axis=-1, mode="constant")
                + 1j * uniform_filter1d(np.ascontiguousarray(x.imag), n, axis=-1, mode="constant")) * n
    return uniform_filter1d(np.ascontiguousarray(x), n, axis=-1, mode="constant") * n


def _factor(num: np.ndarray, den: np.ndarray, band_lines: np.ndarray) -> np.ndarray:
    """``(num + m) / (den + m)`` with ``m = MODEL_SHRINK`` x the band's mean ``den`` (per row),
    1 outside the band."""
    m = MODEL_SHRINK * np.mean(den[..., band_lines], axis=-1, keepdims=True) + 1e-300
    c = (num + m) / (den + m)
    c[..., ~band_lines] = 1.0
    return c


def operating_point_factor(H0: np.ndarray, U: np.ndarray, Y: np.ndarray,
                           band_lines: np.ndarray) -> np.ndarray:
    """Per-channel factor ``c (n_out, n_freq)`` with ``Y ~ c * (H0 U)`` pooled over neighbouring
    lines; ``U`` (n_in, n_freq) the drive played, ``Y`` (n_out, n_freq) its response."""
    P = np.einsum("oif,if->of", H0, U)
    return _factor(pool_lines(Y * P.conj()), pool_lines(np.abs(P) ** 2), band_lines)


def incremental_factor(H: np.ndarray, dU: np.ndarray, dY: np.ndarray,
                       band_lines: np.ndarray) -> np.ndarray:
    """Factor ``s (n_freq,)`` common to the channels with ``dY ~ s * (H dU)`` over all the
    difference pairs ``dU (n_pairs, n_in, n_freq)``, ``dY (n_pairs, n_out, n_freq)``, pooled over
    neighbouring lines."""
    P = np.einsum("oif,pif->pof", H, dU)
    num = pool_lines(np.sum(dY * P.conj(), axis=(0, 1)))
    den = pool_lines(np.sum(np.abs(P) ** 2, axis=(0, 1)))
    return _factor(num, den, band_lines)


def predicted_response(H: np.ndarray, U: np.ndarray, U_ref: np.ndarray | None = None,
                       Y_ref: np.ndarray | None = None) -> np.ndarray:
    """The model's response to the drive ``U``: ``Y_ref + H (U - U_ref)`` from a played pair, or
    ``H U`` without one (spectra)."""
    if U_ref is None:
        return np.einsum("oif,if->of", H, U)
    return Y_ref + np.einsum("oif,if->of", H, U - U_ref)
