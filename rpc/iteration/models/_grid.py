"""The record's grid for the models, and the two conventions every model's fit follows.

Shapes: spectra ``(n_channels, n_freq)`` of :func:`numpy.fft.rfft` of the whole record at
``fs``; a stack of played pairs ``(n_pairs, n_channels, m)`` on the band's ``m`` lines; time
signals ``(n_channels, n)``.  The conventions (pooling counted in lines for an estimate, shrinkage
as a prior energy relative to the band's mean) are stated in :mod:`rpc.iteration._lawsettings`.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import uniform_filter1d

__all__ = ["RecordGrid", "pool_lines", "prior_energy", "shrunk_ratio"]


class RecordGrid:
    """The record's grid and band: ``n`` samples at ``fs`` Hz, ``band_lines`` (n_freq,) the
    in-band lines.

    Attributes
    ----------
    n, fs, band_lines :
        as given.
    lines : ndarray of bool
        the in-band lines but 0 Hz (the lines a velocity is integrated on).
    iw : ndarray
        ``2 pi i f`` on ``lines`` (rad/s), 1 elsewhere.
    band_slice : slice
        the band's lines, first to last: where the played pairs are kept.

    Examples
    --------
    >>> import numpy as np
    >>> f = np.fft.rfftfreq(1024, 1 / 1024.0)
    >>> g = RecordGrid(1024, 1024.0, (f >= 1) & (f <= 50))
    >>> g.band_slice
    slice(1, 51, None)
    """

    def __init__(self, n: int, fs: float, band_lines: np.ndarray) -> None:
        self.n, self.fs, self.band_lines = int(n), float(fs), np.asarray(band_lines, bool)
        f = np.fft.rfftfreq(self.n, 1.0 / self.fs)
        if f.size != self.band_lines.size:
            raise ValueError(f"{self.band_lines.size} band lines for a record of {n} samples")
        self.lines = self.band_lines & (f > 0)              # the lines integrated (no mean)
        self.iw = np.where(self.lines, 2j * np.pi * f, 1.0)  # rad/s; 1 elsewhere (unused)
        live = np.flatnonzero(self.band_lines)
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

    def band_freq(self) -> np.ndarray:
        """The frequencies (Hz) of the band's lines (``band_slice``)."""
        return np.arange(self.band_lines.size)[self.band_slice] * (self.fs / self.n)


def pool_lines(x: np.ndarray, half_width: int) -> np.ndarray:
    """Sum of ``x`` over the ``2 half_width + 1`` lines centred on each line (last axis; lines
    beyond the record's ends count as zero).  Real or complex."""
    if half_width <= 0:
        return np.array(x, copy=True)
    w = 2 * half_width + 1
    if np.iscomplexobj(x):
        return (uniform_filter1d(np.ascontiguousarray(x.real), w, axis=-1, mode="constant")
                + 1j * uniform_filter1d(np.ascontiguousarray(x.imag), w, axis=-1, mode="constant")) * w
    return uniform_filter1d(np.ascontiguousarray(x), w, axis=-1, mode="constant") * w


def prior_energy(pooled_energy_in_band: np.ndarray, shrink: float) -> np.ndarray:
    """The prior's energy per channel (o, 1): ``shrink`` x the band's mean pooled energy of the
    regressor (``pooled_energy_in_band`` (o, m), the band's lines); 1 for a channel without
    energy (its factor then stays at the prior)."""
    m = shrink * np.mean(pooled_energy_in_band, axis=1, keepdims=True)
    return np.where(m > 0, m, 1.0)


def shrunk_ratio(Xs, Ys, band_lines: np.ndarray, half_width: int, shrink: float) -> np.ndarray:
    """Per channel and line the least-squares factor of ``Y ~ r X`` over the pairs (``Xs``,
    ``Ys``: lists of (o, n_freq)), each line pooled with its ``half_width`` neighbours each side
    (:func:`pool_lines`), drawn towards 1 by :func:`prior_energy` (o, n_freq; out of band as
    computed, the callers set it)."""
    num = sum(pool_lines(np.conj(X) * Y, half_width) for X, Y in zip(Xs, Ys))
    den = sum(pool_lines(np.abs(X) ** 2, half_width) for X in Xs).real
    m = prior_energy(den[:, band_lines], shrink)
    return (num + m) / (den + m)
