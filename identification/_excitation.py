"""Excitation signals for identification: band-limited random noise and random-phase multisines.

Both generators return an :class:`Excitation`: the drive as a
:class:`~rpc.signals.TimeHistory` (channel names and units from the caller) and a
frozen description of how it was made (:class:`NoiseDesign` or
:class:`MultisineDesign`).  The multisine description is what
:func:`~identification.estimate_bla` needs to cut the response back into
realisations, experiments and periods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Sequence

import numpy as np
from numpy.typing import ArrayLike

from plant.signals import TimeHistory

from ._errors import IdentificationError

__all__ = ["Excitation", "NoiseDesign", "MultisineDesign", "random_noise", "multisine"]

Spectrum = Literal["white", "pink"]
Scheme = Literal["auto", "hadamard", "dft", "independent"]
LineSelection = Literal["all", "odd", "random_odd"]


# ---------------------------------------------------------------------------
# descriptions
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class NoiseDesign:
    """How a band-limited random-noise excitation was made.

    Attributes
    ----------
    fs : float
        Sample rate in Hz.
    n_samples : int
        Record length in samples.
    band : tuple of float
        ``(f_lo, f_hi)`` in Hz; the spectrum is zero outside.
    spectrum : str
        ``"white"``, ``"pink"`` or ``"shaped"``.
    rms : ndarray, shape (n_in,)
        Requested rms of each channel over the steady part (between the fades),
        in the channel's unit.
    fade : float
        Length of each half-cosine fade-in and fade-out in s.
    freq : ndarray, shape (n_freq,)
        Frequency grid of the nominal PSD in Hz (the record's FFT grid).
    psd : ndarray, shape (n_in, n_freq)
        Nominal one-sided PSD of each channel's steady part in unit**2/Hz
        (integrates to ``rms**2``).
    seed : object
        The ``seed`` passed to the generator (``None`` if not reproducible).
    """

    fs: float
    n_samples: int
    band: tuple[float, float]
    spectrum: str
    rms: np.ndarray
    fade: float
    freq: np.ndarray
    psd: np.ndarray
    seed: Any = None


@dataclass(frozen=True)
class MultisineDesign:
    """Layout and content of a random-phase multisine campaign.

    The signal consists of ``n_realisations * n_experiments`` blocks, realisation
    outer, experiment inner.  Each block holds ``n_transient`` transient periods
    (discarded by the estimator; the first one carries the fade-in), then
    ``n_periods`` measured periods of ``n_period`` samples, then a fade-out tail of
    ``n_tail`` samples (discarded).

    Attributes
    ----------
    fs : float
        Sample rate in Hz.
    n_period : int
        Period length N in samples; the line spacing is ``fs / N`` Hz.
    lines : ndarray of int, shape (n_lines,)
        Excited DFT bins ``k`` of one period (frequency ``k * fs / N``).
    n_inputs : int
        Number of drive channels.
    n_realisations : int
        Number of independent random-phase realisations M.
    n_experiments : int
        Experiments per realisation (``n_inputs`` for every scheme).
    n_periods : int
        Measured periods P per experiment.
    n_transient : int
        Leading periods discarded as transient per experiment.
    n_tail : int
        Fade-out samples after the last measured period of each experiment.
    scheme : str
        ``"hadamard"``, ``"dft"`` or ``"independent"`` (see :func:`multisine`).
    T : ndarray of complex, shape (n_inputs, n_experiments)
        Orthogonal matrix of the scheme (``T^H T = n_inputs I``); for
        ``"independent"`` a matrix of ones (unused).
    spectra : ndarray of complex, shape (n_realisations, n_inputs, n_experiments, n_lines)
        Designed complex amplitude of each line: input ``i`` of experiment ``e`` is
        ``sum_l |U| cos(2 pi lines[l] n / N + angle(U))``, in the channel's unit.
    rms : ndarray, shape (n_inputs,)
        Rms of each input over one period, in the channel's unit.
    fade : float
        Fade-in / fade-out duration in s.
    seed : object
        The ``seed`` passed to the generator.
    """

    fs: float
    n_period: int
    lines: np.ndarray
    n_inputs: int
    n_realisations: int
    n_experiments: int
    n_periods: int
    n_transient: int
    n_tail: int
    scheme: str
    T: np.ndarray
    spectra: np.ndarray
    rms: np.ndarray
    fade: float
    seed: Any = None

    @property
    def freq(self) -> np.ndarray:
        """Excited line frequencies in Hz, shape (n_lines,)."""
        return self.lines * (self.fs / self.n_period)

    @property
    def n_lines(self) -> int:
        return int(self.lines.size)

    @property
    def block_length(self) -> int:
        """Samples per experiment block (transient + measured periods + tail)."""
        return (self.n_transient + self.n_periods) * self.n_period + self.n_tail

    @property
    def n_blocks(self) -> int:
        """Number of experiment blocks, ``n_realisations * n_experiments``."""
        return self.n_realisations * self.n_experiments

    @property
    def n_samples(self) -> int:
        """Total signal length in samples."""
        return self.n_blocks * self.block_length

    def split(self, data: ArrayLike) -> np.ndarray:
        """Measured periods of a signal laid out by this design.

        Parameters
        ----------
        data : array_like, shape (n_channels, n_samples)
            The excitation or a response recorded with it (same length and layout).

        Returns
        -------
        ndarray, shape (n_realisations, n_experiments, n_periods, n_channels, n_period)
        """
        x = np.asarray(data, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.n_samples:
            raise IdentificationError(
                f"signal of shape {x.shape} does not fit the multisine design: expected "
                f"(n_channels, {self.n_samples}) = {self.n_blocks} blocks of {self.block_length} samples")
        blocks = x.reshape(x.shape[0], self.n_realisations, self.n_experiments, self.block_length)
        start = self.n_transient * self.n_period
        meas = blocks[..., start:start + self.n_periods * self.n_period]
        meas = meas.reshape(x.shape[0], self.n_realisations, self.n_experiments,
                            self.n_periods, self.n_period)
        return np.moveaxis(meas, 0, 3)


@dataclass(frozen=True)
class Excitation:
    """An excitation signal and its description.

    Attributes
    ----------
    signal : TimeHistory
        The drive, shape (n_in, n_samples), names and units as requested.
    design : NoiseDesign or MultisineDesign
        How it was made.
    """

    signal: TimeHistory
    design: NoiseDesign | MultisineDesign


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def _check_common(fs: float, names: Sequence[str], units: Sequence[str], band: tuple[float, float],
                  rms: float | ArrayLike, fade: float) -> tuple[float, int, float, float, np.ndarray, float]:
    fs = float(fs)
    if not np.isfinite(fs) or fs <= 0:
        raise IdentificationError(f"fs={fs!r} must be a positive sample rate in Hz")
    if isinstance(names, str) or isinstance(units, str):
        raise IdentificationError("names and units must be sequences of str, one per channel")
    n_in = len(names)
    if n_in < 1:
        raise IdentificationError("at least one channel name is needed")
    if len(units) != n_in:
        raise IdentificationError(f"{len(units)} units for {n_in} channel names")
    try:
        f_lo, f_hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise IdentificationError(f"band={band!r} must be a pair (f_lo, f_hi) in Hz") from None
    if not 0.0 <= f_lo < f_hi <= fs / 2:
        raise IdentificationError(f"band={band!r} must satisfy 0 <= f_lo < f_hi <= fs/2 = {fs / 2:g} Hz")
    rms_arr = np.array(rms, dtype=float)  # a copy: it is frozen into the design
    if rms_arr.ndim == 0:
        rms_arr = np.full(n_in, float(rms_arr))
    if rms_arr.shape != (n_in,):
        raise IdentificationError(f"rms has shape {rms_arr.shape}; give a scalar or one value per channel ({n_in})")
    if np.any(~np.isfinite(rms_arr)) or np.any(rms_arr <= 0):
        raise IdentificationError(f"rms={rms_arr} must be positive and finite")
    fade = float(fade)
    if not np.isfinite(fade) or fade < 0:
        raise IdentificationError(f"fade={fade!r} must be >= 0 s")
    return fs, n_in, f_lo, f_hi, rms_arr, fade


def _shape(spectrum: Spectrum | ArrayLike, freq: np.ndarray, n_in: int, f_lo: float, f_hi: float
           ) -> tuple[np.ndarray, str]:
    """Amplitude shape (n_in, n_freq) on ``freq``, zero outside [f_lo, f_hi]."""
    inband = (freq >= f_lo) & (freq <= f_hi)
    if isinstance(spectrum, str):
        if spectrum == "white":
            amp = np.ones_like(freq)
        elif spectrum == "pink":
            with np.errstate(divide="ignore"):
                amp = np.where(freq > 0, 1.0 / np.sqrt(np.where(freq > 0, freq, 1.0)), 0.0)
        else:
            raise IdentificationError(
                f"spectrum={spectrum!r} must be 'white', 'pink' or an array (n_points, 2 or 1+n_in) "
                "of frequency in Hz and amplitude")
        amp = np.broadcast_to(amp, (n_in, freq.size)).copy()
        kind = spectrum
    else:
        tab = np.asarray(spectrum, dtype=float)
        if tab.ndim != 2 or tab.shape[1] not in (2, 1 + n_in) or tab.shape[0] < 2:
            raise IdentificationError(
                f"spectrum table has shape {tab.shape}; expected (n_points >= 2, 2) or (n_points, {1 + n_in}): "
                "column 0 frequency in Hz, then one amplitude column (all channels) or one per channel")
        f_tab = tab[:, 0]
        if np.any(np.diff(f_tab) <= 0):
            raise IdentificationError("spectrum table frequencies must be strictly increasing")
        if np.any(tab[:, 1:] < 0) or not np.all(np.isfinite(tab)):
            raise IdentificationError("spectrum table amplitudes must be finite and >= 0")
        cols = tab[:, 1:]
        if cols.shape[1] == 1:
            cols = np.repeat(cols, n_in, axis=1)
        amp = np.stack([np.interp(freq, f_tab, cols[:, i], left=0.0, right=0.0) for i in range(n_in)])
        kind = "shaped"
    amp = amp * inband
    empty = ~np.any(amp > 0, axis=1)
    if np.any(empty):
        raise IdentificationError(
            f"the spectrum has no energy on the frequency grid inside band ({f_lo:g}, {f_hi:g}) Hz "
            f"for channel(s) {np.flatnonzero(empty).tolist()}")
    return amp, kind


def _frozen(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


def _half_cosine(n: int) -> np.ndarray:
    """Rising half-cosine ramp of n samples, 0 at the first sample, approaching 1."""
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(n) / n)) if n > 0 else np.ones(0)


# ---------------------------------------------------------------------------
# random noise
# ---------------------------------------------------------------------------
def random_noise(n_samples: int, fs: float, names: Sequence[str], units: Sequence[str], *,
                 band: tuple[float, float], rms: float | ArrayLike,
                 spectrum: Spectrum | ArrayLike = "white", fade: float = 0.0,
                 seed: int | np.random.SeedSequence | None = None) -> Excitation:
    """Band-limited Gaussian random noise on several mutually uncorrelated channels.

    Each channel is white Gaussian noise from its own generator (spawned from
    ``numpy.random.default_rng(seed)``, so channels are independent and the whole
    set is reproducible from one seed), shaped in the frequency domain over the
    whole record by the amplitude spectrum, zero outside ``band``, tapered by
    half-cosine fades and scaled so that the steady part (between the fades) has the
    requested rms.

    Parameters
    ----------
    n_samples : int
        Record length in samples.
    fs : float
        Sample rate in Hz.
    names, units : sequence of str, length n_in
        Channel names and units (e.g. ``"xd_FL"``, ``"m"``).
    band : (float, float)
        ``(f_lo, f_hi)`` in Hz, ``0 <= f_lo < f_hi <= fs/2``.
    rms : float or array_like, shape (n_in,)
        Rms of each channel's steady part, in the channel's unit.
    spectrum : {"white", "pink"} or array_like, shape (n_points, 2) or (n_points, 1 + n_in)
        Amplitude (square root of PSD) shape: flat, ``1/sqrt(f)``, or a table with
        frequency in Hz in column 0 and amplitude in the other columns (one for all
        channels or one per channel), linearly interpolated, zero outside the table.
        Only the shape matters; the level comes from ``rms``.
    fade : float, default 0.0
        Half-cosine fade-in and fade-out length in s (use about 0.5-1 s for a rig
        drive so it starts and ends at rest).
    seed : int, SeedSequence or None
        Seed for ``numpy.random.default_rng``.

    Returns
    -------
    Excitation
        ``signal`` of shape (n_in, n_samples) and a :class:`NoiseDesign`.
    """
    fs, n_in, f_lo, f_hi, rms_arr, fade = _check_common(fs, names, units, band, rms, fade)
    n = int(n_samples)
    if n != n_samples or n < 8:
        raise IdentificationError(f"n_samples={n_samples!r} must be an integer >= 8")
    n_fade = int(round(fade * fs))
    if 2 * n_fade >= n:
        raise IdentificationError(f"fade={fade} s twice is longer than the record ({n / fs:g} s)")
    freq = np.fft.rfftfreq(n, 1.0 / fs)
    amp, kind = _shape(spectrum, freq, n_in, f_lo, f_hi)

    children = np.random.default_rng(seed).spawn(n_in)
    data = np.empty((n_in, n))
    for i, rng in enumerate(children):
        white = np.fft.rfft(rng.standard_normal(n))
        data[i] = np.fft.irfft(white * amp[i], n=n)
    steady = slice(n_fade, n - n_fade)
    data *= (rms_arr / np.sqrt(np.mean(data[:, steady] ** 2, axis=1)))[:, None]
    if n_fade:
        ramp = _half_cosine(n_fade)
        data[:, :n_fade] *= ramp
        data[:, n - n_fade:] *= ramp[::-1]

    # nominal one-sided PSD: amplitude shape squared, scaled to integrate to rms**2
    df = fs / n
    psd = amp ** 2
    psd = psd * (rms_arr ** 2 / (psd.sum(axis=1) * df))[:, None]
    _frozen(rms_arr, freq, psd)
    design = NoiseDesign(fs=fs, n_samples=n, band=(f_lo, f_hi), spectrum=kind, rms=rms_arr,
                         fade=fade, freq=freq, psd=psd, seed=seed)
    sig = TimeHistory(data, fs, tuple(names), tuple(units),
                      meta={"excitation": "random_noise", "band_Hz": (f_lo, f_hi), "spectrum": kind})
    return Excitation(signal=sig, design=design)


# ---------------------------------------------------------------------------
# multisines
# ---------------------------------------------------------------------------
def _hadamard(n: int) -> np.ndarray:
    h = np.ones((1, 1))
    while h.shape[0] < n:
        h = np.block([[h, h], [h, -h]])
    return h


def _scheme_matrix(scheme: Scheme, n_in: int) -> tuple[str, np.ndarray]:
    is_pow2 = n_in & (n_in - 1) == 0
    if scheme == "auto":
        scheme = "hadamard" if is_pow2 else "dft"
    if scheme == "hadamard":
        if not is_pow2:
            raise IdentificationError(
                f"scheme='hadamard' needs a power-of-two number of inputs, got {n_in}; use 'dft'")
        return scheme, _hadamard(n_in).astype(complex)
    if scheme == "dft":
        i, e = np.meshgrid(np.arange(n_in), np.arange(n_in), indexing="ij")
        return scheme, np.exp(-2j * np.pi * i * e / n_in)
    if scheme == "independent":
        return scheme, np.ones((n_in, n_in), dtype=complex)
    raise IdentificationError(f"scheme={scheme!r} must be 'auto', 'hadamard', 'dft' or 'independent'")


def _select_lines(lines: LineSelection, n_period: int, fs: float, f_lo: float, f_hi: float,
                  rng: np.random.Generator) -> np.ndarray:
    k = np.arange(1, (n_period - 1) // 2 + 1)  # no DC, no Nyquist
    f = k * fs / n_period
    k = k[(f >= f_lo) & (f <= f_hi)]
    if lines == "all":
        pass
    elif lines == "odd":
        k = k[k % 2 == 1]
    elif lines == "random_odd":
        k = k[k % 2 == 1]
        groups = [k[j:j + 3] for j in range(0, k.size, 3)]
        keep = [np.delete(g, rng.integers(g.size)) if g.size == 3 else g for g in groups]
        k = np.concatenate(keep) if keep else k
    else:
        raise IdentificationError(f"lines={lines!r} must be 'all', 'odd' or 'random_odd'")
    if k.size == 0:
        raise IdentificationError(
            f"no frequency line of the grid fs/N = {fs / n_period:g} Hz falls in band ({f_lo:g}, {f_hi:g}) Hz")
    return k


def multisine(n_period: int, fs: float, names: Sequence[str], units: Sequence[str], *,
              band: tuple[float, float], rms: float | ArrayLike,
              spectrum: Spectrum | ArrayLike = "white", n_realisations: int = 4,
              n_periods: int = 2, n_transient: int = 1, scheme: Scheme = "auto",
              lines: LineSelection = "all", fade: float = 0.0,
              seed: int | np.random.SeedSequence | None = None) -> Excitation:
    """Random-phase multisines for the MIMO Best Linear Approximation.

    Every excited line is a bin of the DFT of one period of ``n_period`` samples
    (leakage-free once the response is periodic).  A realisation draws an
    independent uniform random phase for every input and line.  For ``n_in`` inputs
    each realisation is measured in ``n_in`` experiments with the orthogonal
    multisine scheme (Pintelon & Schoukens 2012; Dobrowiecki, Schoukens
    & Pintelon 2006): the line spectrum of input ``i`` in experiment ``e`` is

    ``U[i, e](k) = A_i(k) exp(j phi_i(k)) T[i, e]``

    with ``T`` a Hadamard matrix (``scheme="hadamard"``, real +-1, for ``n_in`` a
    power of two) or the DFT matrix ``T[i, e] = exp(-2 pi j i e / n_in)``
    (``scheme="dft"``); ``T^H T = n_in I``, so the input matrix ``U(k)`` of every
    line is invertible with the best possible condition and ``G = Y U^{-1}`` is
    solved line by line.  ``scheme="independent"`` instead draws fresh random phases
    for every input and experiment (invertible almost surely, not orthogonal).
    ``"auto"`` picks Hadamard when possible, else DFT.

    Parameters
    ----------
    n_period : int
        Period length N in samples; line spacing ``fs / N`` Hz.
    fs : float
        Sample rate in Hz.
    names, units : sequence of str, length n_in
        Drive channel names and units.
    band : (float, float)
        ``(f_lo, f_hi)`` in Hz; lines ``k fs/N`` inside (inclusive) are excited,
        never DC or Nyquist.
    rms : float or array_like, shape (n_in,)
        Rms of each input over a period (identical in every experiment and
        realisation), in the channel's unit.
    spectrum : {"white", "pink"} or array_like
        Amplitude shape ``A_i(k)``: flat, ``1/sqrt(f)`` or a table as in
        :func:`random_noise`.
    n_realisations : int, default 4
        Independent phase realisations M (>= 2 to separate nonlinear distortion).
    n_periods : int, default 2
        Measured periods P per experiment (>= 2 to estimate the noise).
    n_transient : int, default 1
        Leading periods per experiment discarded as transient.  One period must be
        longer than the settling time of the system (about ``5/(zeta omega_n)`` of
        its slowest mode); add periods for lightly damped rigs.
    scheme : {"auto", "hadamard", "dft", "independent"}, default "auto"
    lines : {"all", "odd", "random_odd"}, default "all"
        Excite every bin in band, only odd bins, or odd bins with one of each group
        of three left out at random (detection lines for even / odd nonlinearity).
    fade : float, default 0.0
        Half-cosine fade-in over the start of the first transient period and a
        fade-out tail of this length (s) after the last period, so that blocks
        join at rest.  Must fit into the transient periods.
    seed : int, SeedSequence or None
        Seed for ``numpy.random.default_rng``.

    Returns
    -------
    Excitation
        ``signal`` of shape (n_in, n_realisations * n_in * block_length) laid out as
        described by the :class:`MultisineDesign` in ``design``.
    """
    fs, n_in, f_lo, f_hi, rms_arr, fade = _check_common(fs, names, units, band, rms, fade)
    N = int(n_period)
    if N != n_period or N < 4:
        raise IdentificationError(f"n_period={n_period!r} must be an integer >= 4")
    for name, val, lo in (("n_realisations", n_realisations, 1), ("n_periods", n_periods, 1),
                          ("n_transient", n_transient, 0)):
        if int(val) != val or val < lo:
            raise IdentificationError(f"{name}={val!r} must be an integer >= {lo}")
    M, P, Ptr = int(n_realisations), int(n_periods), int(n_transient)
    n_fade = int(round(fade * fs))
    if n_fade > Ptr * N:
        raise IdentificationError(
            f"fade={fade} s does not fit into the {Ptr} transient period(s) of {N / fs:g} s")
    scheme_name, T = _scheme_matrix(scheme, n_in)
    rng = np.random.default_rng(seed)
    k = _select_lines(lines, N, fs, f_lo, f_hi, rng)
    amp, _ = _shape(spectrum, np.arange(N // 2 + 1) * fs / N, n_in, f_lo, f_hi)
    amp = amp[:, k]  # (n_in, n_lines)
    if np.any(~np.any(amp > 0, axis=1)):
        raise IdentificationError("the spectrum is zero on every selected line for some channel")
    # rms**2 of sum A cos(...) is sum A**2 / 2
    amp = amp * (rms_arr / np.sqrt(0.5 * np.sum(amp ** 2, axis=1)))[:, None]

    E = n_in
    if scheme_name == "independent":
        phi = rng.uniform(0.0, 2 * np.pi, size=(M, n_in, E, k.size))
        spectra = amp[None, :, None, :] * np.exp(1j * phi)
    else:
        phi = rng.uniform(0.0, 2 * np.pi, size=(M, n_in, k.size))
        spectra = (amp[None] * np.exp(1j * phi))[:, :, None, :] * T[None, :, :, None]

    _frozen(k, T, spectra, rms_arr)
    design = MultisineDesign(fs=fs, n_period=N, lines=k, n_inputs=n_in, n_realisations=M,
                             n_experiments=E, n_periods=P, n_transient=Ptr, n_tail=n_fade,
                             scheme=scheme_name, T=T, spectra=spectra, rms=rms_arr, fade=fade,
                             seed=seed)
    # one period of every (realisation, input, experiment)
    full = np.zeros((M, n_in, E, N // 2 + 1), dtype=complex)
    full[..., k] = spectra * (N / 2.0)
    period = np.fft.irfft(full, n=N, axis=-1)  # (M, n_in, E, N)
    reps = Ptr + P + (1 if n_fade else 0)
    block = np.tile(period, reps)[..., :design.block_length]  # (M, n_in, E, L)
    if n_fade:
        ramp = _half_cosine(n_fade)
        block[..., :n_fade] *= ramp
        block[..., design.block_length - n_fade:] *= ramp[::-1]
    data = np.moveaxis(block, 1, 0).reshape(n_in, design.n_samples)
    sig = TimeHistory(data, fs, tuple(names), tuple(units),
                      meta={"excitation": "multisine", "scheme": scheme_name,
                            "n_realisations": M, "n_periods": P, "n_transient": Ptr})
    return Excitation(signal=sig, design=design)
