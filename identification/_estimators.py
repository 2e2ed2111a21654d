"""Welch cross-spectral matrices and the nonparametric H1, H2 and Hv estimators.

Convention (stated once, used everywhere in this module): for segment spectra
``X`` (n_in,) and ``Y`` (n_out,) of one frequency line,

* ``Gxx = E[X X^H]``   shape (n_in, n_in),   ``Gxx[i, j] = E[X_i conj(X_j)]``
* ``Gyx = E[Y X^H]``   shape (n_out, n_in),  ``Gyx[o, i] = E[Y_o conj(X_i)]``
* ``Gyy = E[Y Y^H]``   shape (n_out, n_out)

so that ``Y = H X`` gives ``Gyx = H Gxx``.  ``scipy.signal.csd(a, b)`` returns
``E[conj(A) B]``; hence ``Gyx[o, i]`` equals ``csd(x[i], y[o])`` (not
``csd(y[o], x[i])``, which is its conjugate).  The test suite checks this.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.signal
from numpy.typing import ArrayLike

from plant.signals import TimeHistory

from ._errors import IdentificationError
from ._frf import FrequencyResponse

__all__ = ["CrossSpectra", "cross_spectra", "estimate_frf", "default_nperseg"]

Estimator = Literal["H1", "H2", "Hv"]
Detrend = Literal["constant", "linear", "none"]

#: Minimum number of Welch segments the default segment length aims at.
MIN_AVERAGES = 32

#: Samples (channels x segment length x segments) transformed at once in cross_spectra.
_CHUNK_SAMPLES = 2 ** 22

#: Relative singular-value cut-off of the pseudo-inverses (lines with no input energy).
_RCOND = 1e-12


def default_nperseg(n_samples: int, *, overlap: float = 0.5, min_averages: int = MIN_AVERAGES) -> int:
    """Default Welch segment length: the largest power of two giving ``min_averages`` segments.

    Parameters
    ----------
    n_samples : int
        Record length in samples.
    overlap : float, default 0.5
        Fractional overlap of successive segments.
    min_averages : int, default 32
        Number of segments wanted.

    Returns
    -------
    int
        Segment length in samples (at least 8, at most ``n_samples``).
    """
    L = 1 << max(3, int(np.floor(np.log2(max(n_samples, 8)))))
    while L > 8:
        step = L - int(round(L * overlap))
        if (n_samples - L) // step + 1 >= min_averages:
            break
        L //= 2
    return min(L, n_samples)


@dataclass(frozen=True)
class CrossSpectra:
    """Welch-averaged one-sided cross-spectral density matrices.

    Attributes
    ----------
    freq : ndarray, shape (n_freq,)
        Frequencies in Hz, ``0 .. fs/2`` in steps of ``fs / nperseg``.
    Gxx : ndarray of complex, shape (n_in, n_in, n_freq)
        Input auto/cross spectra ``E[X X^H]``, in in_unit_i * in_unit_j / Hz.
    Gyx : ndarray of complex, shape (n_out, n_in, n_freq)
        Output-input cross spectra ``E[Y X^H]``.
    Gyy : ndarray of complex, shape (n_out, n_out, n_freq)
        Output auto/cross spectra ``E[Y Y^H]``.
    fs : float
        Sample rate in Hz.
    nperseg : int
        Segment length in samples.
    noverlap : int
        Overlap of successive segments in samples.
    n_averages : int
        Number of segments averaged.
    window : str or tuple
        Window passed to ``scipy.signal.get_window`` (periodic form).
    """

    freq: np.ndarray
    Gxx: np.ndarray
    Gyx: np.ndarray
    Gyy: np.ndarray
    fs: float
    nperseg: int
    noverlap: int
    n_averages: int
    window: str | tuple

    @property
    def n_inputs(self) -> int:
        return self.Gxx.shape[0]

    @property
    def n_outputs(self) -> int:
        return self.Gyy.shape[0]

    # frequency-first views for batched linear algebra
    def _f(self, a: np.ndarray) -> np.ndarray:
        return np.moveaxis(a, -1, 0)

    def h1(self) -> np.ndarray:
        """H1 = Gyx Gxx^-1 (pseudo-inverse), shape (n_out, n_in, n_freq).

        Unbiased by output noise; biased low (towards zero) by noise on the inputs.
        """
        gxx_inv = np.linalg.pinv(self._f(self.Gxx), rcond=_RCOND, hermitian=True)
        return np.moveaxis(self._f(self.Gyx) @ gxx_inv, 0, -1)

    def h2(self) -> np.ndarray:
        """H2 = Gyy Gxy^+ with Gxy = Gyx^H, shape (n_out, n_in, n_freq).

        ``Gxy`` is (n_in, n_out); for ``n_out >= n_in`` and full row rank its
        Moore-Penrose pseudo-inverse ``Gxy^+ = Gxy^H (Gxy Gxy^H)^-1`` is a right
        inverse, and ``Y = H X`` gives ``Gyy Gxy^+ = H Gxy Gxy^+ = H``.  Unbiased by
        input noise; biased high by output noise (SISO: ``H2 = H / gamma^2``).

        Raises
        ------
        IdentificationError
            If ``n_out < n_in`` (H2 is then not determined).
        """
        if self.n_outputs < self.n_inputs:
            raise IdentificationError(
                f"H2 needs at least as many outputs as inputs; got n_out={self.n_outputs}, "
                f"n_in={self.n_inputs}")
        gxy = np.conj(np.swapaxes(self._f(self.Gyx), -1, -2))  # (nf, n_in, n_out)
        return np.moveaxis(self._f(self.Gyy) @ np.linalg.pinv(gxy, rcond=_RCOND), 0, -1)

    def hv(self) -> np.ndarray:
        """Hv, the total-least-squares estimate per output, shape (n_out, n_in, n_freq).

        For output ``o`` the augmented matrix ``Gzz = E[z z^H]`` of
        ``z = [X; Y_o]`` ((n_in+1) x (n_in+1), Hermitian) is decomposed; the
        eigenvector ``v`` of its smallest eigenvalue spans the direction the model
        ``[h, -1] z = 0`` should annihilate, so ``[h, -1]`` is proportional to
        ``v^H`` and ``h = -conj(v[:n_in]) / conj(v[n_in])``.  It minimises the sum of
        the input and output noise powers (equal noise on all channels); it lies
        between H1 and H2.
        """
        gxx = self._f(self.Gxx)
        gyx = self._f(self.Gyx)
        gyy = self._f(self.Gyy)
        nf, n_in = gxx.shape[0], self.n_inputs
        out = np.empty((nf, self.n_outputs, n_in), dtype=complex)
        gzz = np.empty((nf, n_in + 1, n_in + 1), dtype=complex)
        gzz[:, :n_in, :n_in] = gxx
        for o in range(self.n_outputs):
            gzz[:, n_in, :n_in] = gyx[:, o, :]
            gzz[:, :n_in, n_in] = np.conj(gyx[:, o, :])
            gzz[:, n_in, n_in] = gyy[:, o, o].real
            _, vecs = np.linalg.eigh(gzz)
            v = vecs[:, :, 0]  # eigenvalues ascending
            with np.errstate(divide="ignore", invalid="ignore"):
                out[:, o, :] = -np.conj(v[:, :n_in]) / np.conj(v[:, n_in:])
        out[~np.isfinite(out)] = 0.0
        return np.moveaxis(out, 0, -1)

    def coherence(self) -> np.ndarray:
        """Ordinary coherence ``|Gyx|^2 / (Gxx_ii Gyy_oo)``, shape (n_out, n_in, n_freq), 0..1."""
        gxx = np.real(np.einsum("iik->ik", self.Gxx))
        gyy = np.real(np.einsum("ook->ok", self.Gyy))
        den = gyy[:, None, :] * gxx[None, :, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(den > 0, np.abs(self.Gyx) ** 2 / den, 0.0)
        return np.clip(c, 0.0, 1.0)

    def multiple_coherence(self) -> np.ndarray:
        """Multiple coherence ``Gyx Gxx^-1 Gxy / Gyy`` per output, shape (n_out, n_freq), 0..1.

        The fraction of each output's power linearly explained by all inputs together.
        """
        h1 = self._f(self.h1())  # (nf, n_out, n_in)
        gyx = self._f(self.Gyx)
        explained = np.real(np.einsum("koi,koi->ko", h1, np.conj(gyx)))  # diag(H1 Gxy)
        gyy = np.real(np.einsum("ook->ko", self.Gyy))
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(gyy > 0, explained / gyy, 0.0)
        return np.clip(c, 0.0, 1.0).T


def _as_array(sig: TimeHistory | ArrayLike, what: str) -> tuple[np.ndarray, float | None]:
    if isinstance(sig, TimeHistory):
        return sig.data, sig.fs
    arr = np.asarray(sig, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise IdentificationError(f"{what} must be (n_channels, n_samples), got shape {arr.shape}")
    return arr, None


def cross_spectra(x: TimeHistory | ArrayLike, y: TimeHistory | ArrayLike, *,
                  fs: float | None = None, nperseg: int | None = None, overlap: float = 0.5,
                  window: str | tuple = "hann", detrend: Detrend = "constant") -> CrossSpectra:
    """Welch estimate of the input/output cross-spectral matrices.

    Segments of ``nperseg`` samples, overlapping by ``overlap``, are detrended,
    multiplied by the window and Fourier transformed; the products are averaged
    and scaled to a one-sided density (unit**2/Hz, doubled except at DC and Nyquist),
    as ``scipy.signal.csd(..., scaling="density")`` does.

    Parameters
    ----------
    x : TimeHistory or array_like, shape (n_in, n_samples)
        Inputs (drives).
    y : TimeHistory or array_like, shape (n_out, n_samples)
        Outputs (responses), same length and sample rate.
    fs : float, optional
        Sample rate in Hz; required for plain arrays, checked against TimeHistory.
    nperseg : int, optional
        Segment length in samples (frequency resolution ``fs / nperseg``).
        Default: :func:`default_nperseg`, the largest power of two that still gives
        32 segments.
    overlap : float, default 0.5
        Fractional overlap, ``0 <= overlap < 1``.
    window : str or tuple, default "hann"
        Any ``scipy.signal.get_window`` spec, used in its periodic (DFT-even) form.
    detrend : {"constant", "linear", "none"}, default "constant"
        Per-segment detrending.

    Returns
    -------
    CrossSpectra
    """
    xd, fs_x = _as_array(x, "x")
    yd, fs_y = _as_array(y, "y")
    rates = {r for r in (fs, fs_x, fs_y) if r is not None}
    if not rates:
        raise IdentificationError("fs is required when x and y are plain arrays")
    if len(rates) > 1:
        raise IdentificationError(f"inconsistent sample rates {sorted(rates)} Hz")
    fs_val = float(rates.pop())
    if not np.isfinite(fs_val) or fs_val <= 0:
        raise IdentificationError(f"fs={fs_val!r} must be positive")
    n = xd.shape[1]
    if yd.shape[1] != n:
        raise IdentificationError(f"x has {n} samples but y has {yd.shape[1]}")
    if not (np.all(np.isfinite(xd)) and np.all(np.isfinite(yd))):
        raise IdentificationError("x and y must be finite (found NaN or Inf)")
    if not 0.0 <= overlap < 1.0:
        raise IdentificationError(f"overlap={overlap!r} must satisfy 0 <= overlap < 1")
    L = default_nperseg(n, overlap=overlap) if nperseg is None else int(nperseg)
    if nperseg is not None and (L != nperseg or L < 2 or L > n):
        raise IdentificationError(f"nperseg={nperseg!r} must be an integer in 2..n_samples={n}")
    noverlap = min(int(round(L * overlap)), L - 1)
    step = L - noverlap
    K = (n - L) // step + 1
    if detrend not in ("constant", "linear", "none"):
        raise IdentificationError(f"detrend={detrend!r} must be 'constant', 'linear' or 'none'")

    win = scipy.signal.get_window(window, L, fftbins=True)
    z = np.vstack([xd, yd])
    n_ch = z.shape[0]
    G = np.zeros((L // 2 + 1, n_ch, n_ch), dtype=complex)
    # accumulate over blocks of segments to bound memory on long records
    chunk = max(1, _CHUNK_SAMPLES // (n_ch * L))
    for k0 in range(0, K, chunk):
        starts = step * np.arange(k0, min(K, k0 + chunk))
        seg = z[:, starts[:, None] + np.arange(L)[None, :]]  # (n_ch, k, L)
        if detrend != "none":
            seg = scipy.signal.detrend(seg, axis=-1, type=detrend)
        Z = np.fft.rfft(seg * win, axis=-1)  # (n_ch, k, nf)
        Zf = np.ascontiguousarray(np.transpose(Z, (2, 0, 1)))  # (nf, n_ch, k)
        G += Zf @ np.conj(np.swapaxes(Zf, 1, 2))  # sum over segments of Z_a conj(Z_b)
    # G[a, b] = E[Z_a conj(Z_b)], one-sided density scaling
    G = np.moveaxis(G, 0, -1) / (fs_val * np.sum(win ** 2) * K)
    G[..., 1:] *= 2.0
    if L % 2 == 0:
        G[..., -1] /= 2.0
    n_in = xd.shape[0]
    return CrossSpectra(freq=np.fft.rfftfreq(L, 1.0 / fs_val), Gxx=G[:n_in, :n_in],
                        Gyx=G[n_in:, :n_in], Gyy=G[n_in:, n_in:], fs=fs_val, nperseg=L,
                        noverlap=noverlap, n_averages=K, window=window)


def estimate_frf(x: TimeHistory, y: TimeHistory, *, estimator: Estimator = "H1",
                 nperseg: int | None = None, overlap: float = 0.5, window: str | tuple = "hann",
                 detrend: Detrend = "constant") -> FrequencyResponse:
    """Nonparametric MIMO frequency response from random excitation (Welch averaging).

    Parameters
    ----------
    x : TimeHistory, shape (n_in, n_samples)
        Inputs (e.g. the four load-plate position commands), uncorrelated with each
        other for a well-conditioned ``Gxx``.
    y : TimeHistory, shape (n_out, n_samples)
        Responses, same sample rate and length.
    estimator : {"H1", "H2", "Hv"}, default "H1"
        See :meth:`CrossSpectra.h1`, :meth:`CrossSpectra.h2`, :meth:`CrossSpectra.hv`.
    nperseg, overlap, window, detrend
        Welch parameters, see :func:`cross_spectra` (defaults: 32 or more Hann
        segments of a power-of-two length, 50 % overlap, mean removed).

    Returns
    -------
    FrequencyResponse
        ``H`` (n_out, n_in, n_freq) on ``0 .. fs/2``, with ordinary and multiple
        coherence; ``meta`` records ``nperseg``, ``noverlap``, ``n_averages``,
        ``window``, ``df_Hz``.
    """
    if not isinstance(x, TimeHistory) or not isinstance(y, TimeHistory):
        raise IdentificationError(
            "estimate_frf needs TimeHistory inputs (names and units); use cross_spectra for plain arrays")
    cs = cross_spectra(x, y, nperseg=nperseg, overlap=overlap, window=window, detrend=detrend)
    methods = {"H1": cs.h1, "H2": cs.h2, "Hv": cs.hv}
    if estimator not in methods:
        raise IdentificationError(f"estimator={estimator!r} must be one of {sorted(methods)}")
    H = methods[estimator]()
    return FrequencyResponse(
        freq=cs.freq, H=H, input_names=x.names, input_units=x.units,
        output_names=y.names, output_units=y.units, coherence=cs.coherence(),
        multiple_coherence=cs.multiple_coherence(), estimator=estimator,
        meta={"nperseg": cs.nperseg, "noverlap": cs.noverlap, "n_averages": cs.n_averages,
              "window": cs.window, "df_Hz": cs.fs / cs.nperseg, "fs": cs.fs})
