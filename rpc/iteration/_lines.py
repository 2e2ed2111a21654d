"""Per-line linear algebra: the FRF on the record's frequency grid and its regularised inverse."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from identification import FrequencyResponse

from ._lawsettings import DIVISION_FLOOR
from ._settings import MIN_BAND_LINES, IterationError, check_band_lines

__all__ = ["RecordFRF", "record_frf", "check_frf", "check_band_lines", "MIN_BAND_LINES", "tikhonov_inverse",
           "apply_lines", "interp_lines", "local_mean", "smooth_frf", "LineMatrix", "as_line_matrix"]


def interp_lines(freq: np.ndarray, values: np.ndarray, f: np.ndarray, inb: np.ndarray) -> np.ndarray:
    """Linear interpolation along the last axis onto ``f[inb]`` (zero elsewhere)."""
    shape = values.shape[:-1]
    flat = values.reshape(-1, values.shape[-1])
    out = np.zeros((flat.shape[0], f.size), dtype=values.dtype)
    for j, row in enumerate(flat):
        if np.iscomplexobj(row):
            out[j, inb] = np.interp(f[inb], freq, row.real) + 1j * np.interp(f[inb], freq, row.imag)
        else:
            out[j, inb] = np.interp(f[inb], freq, row)
    return out.reshape(shape + (f.size,))


def local_mean(freq: np.ndarray, values: np.ndarray, rel_width: float) -> np.ndarray:
    """Mean of ``values`` (..., n_freq) over the lines within ``+-rel_width x f`` of each line
    ``f`` of the grid ``freq`` (Hz, increasing; the window narrows towards 0 Hz and is clipped at
    the grid's ends; a line alone in its window keeps its value)."""
    freq = np.asarray(freq, float)
    lo = np.searchsorted(freq, freq * (1.0 - rel_width), side="left")
    hi = np.searchsorted(freq, freq * (1.0 + rel_width), side="right")
    csum = np.concatenate([np.zeros(values.shape[:-1] + (1,), values.dtype),
                           np.cumsum(values, axis=-1)], axis=-1)
    return (csum[..., hi] - csum[..., lo]) / (hi - lo)


def smooth_frf(freq: np.ndarray, H: np.ndarray, variance: np.ndarray | None, rel_width: float,
               rel_std: float) -> np.ndarray:
    """The FRF ``H`` (o, i, n_freq) drawn towards its local mean (:func:`local_mean`, a window of
    ``+-rel_width x f``) where its estimate scatters.

    ``variance`` (o, i, n_freq) is the variance of the estimate (the BLA's noise plus
    distortion variance, (unit of H)^2).  Per output row and line, with ``r`` the row's variance
    over its power ``sum_i |H|^2`` divided by ``rel_std^2``, the result is ``H + r/(1+r) (mean -
    H)``: an estimate that scatters by ``rel_std`` (relative) goes half way to the local mean,
    one that scatters little keeps its own value, and an FRF without a variance (``None``) is
    returned as it is.  A road's shaped excitation has little power at the band's top, where the
    specimen's distortion then dominates the response and the raw estimate scatters line to line
    by 30-50 % (the measured profile at 35 mph); the rig's FRF there is smooth (no resonance within
    a few % of the frequency), so the mean of the neighbours is the better estimate."""
    if variance is None:
        return H
    power = np.sum(np.abs(H) ** 2, axis=1, keepdims=True)
    rel_var = np.sum(variance, axis=1, keepdims=True) / np.maximum(power, DIVISION_FLOOR)
    r = rel_var / rel_std ** 2
    return H + (r / (1.0 + r)) * (local_mean(freq, H, rel_width) - H)


@dataclass(frozen=True)
class LineMatrix:
    """Per-line matrices ``(a, b)`` that are zero outside the lines ``k0 .. k0 + m - 1`` of a
    grid of ``n_freq`` lines: only those are stored, ``data`` (a, b, m).

    The iteration's FRFs and their inverses are zero outside its band, 0.5-50 Hz of a 0-512 Hz
    grid, a tenth of the lines: a 10-minute record's (4, 4) FRF is 8 MB so, not 79 MB, and the
    improved law holds three of them.  :func:`apply_lines` and :func:`tikhonov_inverse` take one
    as they take the full array."""

    data: np.ndarray
    k0: int
    n_freq: int

    @classmethod
    def from_full(cls, M: np.ndarray) -> "LineMatrix":
        """The lines of ``M`` (a, b, n_freq) from its first to its last non-zero one."""
        live = np.flatnonzero(np.any(M != 0, axis=tuple(range(M.ndim - 1))))
        k0, k1 = (int(live[0]), int(live[-1]) + 1) if live.size else (0, 0)
        return cls(np.ascontiguousarray(M[..., k0:k1]), k0, int(M.shape[-1]))

    @property
    def lines(self) -> slice:
        """The stored lines of the grid."""
        return slice(self.k0, self.k0 + self.data.shape[-1])

    @property
    def shape(self) -> tuple[int, ...]:
        return self.data.shape[:-1] + (self.n_freq,)

    def full(self) -> np.ndarray:
        """The matrices on every line of the grid (zero outside the stored ones)."""
        out = np.zeros(self.shape, dtype=self.data.dtype)
        out[..., self.lines] = self.data
        return out

    def apply(self, X: np.ndarray) -> np.ndarray:
        """``M X`` per line, X (b, n_freq) -> (a, n_freq)."""
        out = np.zeros((self.data.shape[0], self.n_freq), dtype=np.result_type(self.data, X))
        out[:, self.lines] = np.einsum("ijk,jk->ik", self.data, X[:, self.lines])
        return out

    def on(self, lines: slice) -> np.ndarray:
        """The matrices on the grid's ``lines`` (a slice with step 1; zero where none is stored)."""
        start, stop = lines.start or 0, lines.stop
        if self.k0 == start and self.data.shape[-1] == stop - start:
            return self.data
        out = np.zeros(self.data.shape[:-1] + (stop - start,), dtype=self.data.dtype)
        lo, hi = max(start, self.k0), min(stop, self.k0 + self.data.shape[-1])
        if hi > lo:
            out[..., lo - start:hi - start] = self.data[..., lo - self.k0:hi - self.k0]
        return out

    def scale_rows(self, c: np.ndarray) -> "LineMatrix":
        """``diag(c) M`` per line, ``c`` (a, n_freq)."""
        return LineMatrix(self.data * c[:, None, self.lines], self.k0, self.n_freq)


def as_line_matrix(M: "np.ndarray | LineMatrix | None") -> "LineMatrix | None":
    """``M`` as a :class:`LineMatrix` (a full array is cut to its non-zero lines; a run file of
    an earlier version holds full arrays)."""
    if M is None or isinstance(M, LineMatrix):
        return M
    return LineMatrix.from_full(np.asarray(M))


def tikhonov_inverse(H: "np.ndarray | LineMatrix", rel: float, w: np.ndarray) -> "np.ndarray | LineMatrix":
    """Weighted, Tikhonov-regularised pseudo-inverse per line: (W H)+_lambda W, H (o, i, f).

    Lines where H is zero (outside the band) have a zero inverse; only the others are
    decomposed (the SVD of a line does not depend on the other lines, so this is the whole
    grid's result at a tenth of the temporary memory on a long record's grid).  A
    :class:`LineMatrix` gives one on the same lines."""
    if isinstance(H, LineMatrix):
        return LineMatrix(tikhonov_inverse(H.data, rel, w), H.k0, H.n_freq)
    live = np.flatnonzero(np.any(H != 0, axis=(0, 1)))
    out = np.zeros((H.shape[1], H.shape[0], H.shape[2]), dtype=np.result_type(H, w, 1j))
    if live.size == 0:
        return out
    A = np.moveaxis(H[:, :, live] * w[:, None, None], -1, 0)           # (f, o, i)
    U, s, Vh = np.linalg.svd(A, full_matrices=False)
    lam = rel * s[:, :1]
    sinv = np.where(s > 0, s / (s ** 2 + lam ** 2 + DIVISION_FLOOR), 0.0)
    inv = np.einsum("fji,fj,fkj->fik", Vh.conj(), sinv, U.conj())   # V diag U^H: (f, i, o)
    out[:, :, live] = np.moveaxis(inv * w[None, None, :], 0, -1)      # (i, o, f)
    return out


def apply_lines(M: "np.ndarray | LineMatrix", X: np.ndarray) -> np.ndarray:
    """``M X`` per line: M (a, b, f) or a :class:`LineMatrix`, X (b, f) -> (a, f)."""
    if isinstance(M, LineMatrix):
        return M.apply(X)
    return np.einsum("ijk,jk->ik", M, X)


def check_frf(frf: FrequencyResponse, channels: Sequence[str], band: tuple[float, float],
              units: Sequence[str] | None = None) -> None:
    """Refuse an FRF that cannot drive this iteration: not the rig's four drives as inputs, a
    response channel missing or (``units``: the target's, per channel) in another unit, NaN/inf
    or all-zero rows, or a frequency range short of ``band``."""
    from plant.channels import drive_channels

    from ._target import same_unit

    if not isinstance(frf, FrequencyResponse):
        raise IterationError(f"frf must be an identification.FrequencyResponse (read a file with "
                             f"rpc.io.read_frf), got {type(frf).__name__}")
    drives = tuple(drive_channels())
    if tuple(frf.input_names) != drives:
        raise IterationError(f"the FRF's inputs are {', '.join(frf.input_names)}; the rig's drives are "
                             f"{', '.join(drives)} (an FRF from 'rpc identify' is needed)")
    outputs = tuple(frf.output_names)
    missing = [c for c in channels if c not in outputs]
    if missing:
        raise IterationError(f"the FRF has no response channel(s) {', '.join(missing)}")
    if units is not None:
        f_units = tuple(frf.output_units)
        other = [f"{c} is in {f_units[outputs.index(c)]!r}, the target's in {u!r}"
                 for c, u in zip(channels, units) if not same_unit(f_units[outputs.index(c)], u)]
        if other:
            raise IterationError(f"the FRF's responses are not in the target's units: {'; '.join(other)} "
                                 "(identify with responses in the target's units)")
    H = np.asarray(frf.H)[[outputs.index(c) for c in channels]]
    if not np.all(np.isfinite(H)):
        raise IterationError("the FRF has NaN or infinite values")
    for c, row in zip(channels, H):
        if not np.any(np.abs(row) > 0):
            raise IterationError(f"the FRF is zero from every drive to {c}")
    fq = np.asarray(frf.freq)
    slack = float(np.max(np.diff(fq))) if fq.size > 1 else 0.0     # one line of the FRF's grid
    if fq.size < 2 or fq[0] > band[0] + slack + 1e-9 or fq[-1] < band[1] - slack - 1e-9:
        raise IterationError(f"the FRF covers {fq[0]:g}-{fq[-1]:g} Hz, not the band "
                             f"{band[0]:g}-{band[1]:g} Hz: narrow the band (--band) or identify "
                             f"over it")


@dataclass(frozen=True)
class RecordFRF:
    """An FRF's rows for the chosen responses, interpolated onto the record's grid.

    ``f`` the record's lines, ``inb`` the in-band lines the FRF covers, ``H0`` (o, i, f) zero
    elsewhere; ``frf`` and ``rows`` to interpolate its quality arrays the same way."""

    frf: FrequencyResponse
    rows: tuple[int, ...]
    f: np.ndarray
    inb: np.ndarray
    H0: np.ndarray

    def interp(self, values: np.ndarray) -> np.ndarray:
        """``values`` (..., n_freq of the FRF) on the record's in-band lines (zero elsewhere)."""
        return interp_lines(self.frf.freq, values, self.f, self.inb)


def record_frf(frf: FrequencyResponse, channels: Sequence[str], f: np.ndarray, inb: np.ndarray,
               band: tuple[float, float], say: Callable[[str], None],
               units: Sequence[str] | None = None) -> RecordFRF:
    """Check ``frf`` against the responses (``units``: theirs, per channel) and the four drives
    and put it on the grid ``f`` (``inb`` the record's band)."""
    if not isinstance(frf, FrequencyResponse):
        raise IterationError(f"frf must be an identification.FrequencyResponse (read a file with "
                             f"rpc.io.read_frf), got {type(frf).__name__}")
    check_frf(frf, channels, band, units)
    outputs = tuple(frf.output_names)
    rows = tuple(outputs.index(c) for c in channels)
    fq = np.asarray(frf.freq)
    check_band_lines(band, f)
    inb_frf = inb & (f >= fq[0]) & (f <= fq[-1])
    H0 = interp_lines(fq, np.asarray(frf.H)[list(rows)], f, inb_frf)
    return RecordFRF(frf=frf, rows=rows, f=f, inb=inb_frf, H0=H0)
