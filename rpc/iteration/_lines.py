"""Per-line linear algebra: the FRF on the record's frequency grid and its regularised inverse."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from identification import FrequencyResponse

from ._settings import MIN_BAND_LINES, IterationError, check_band_lines

__all__ = ["RecordFRF", "record_frf", "check_frf", "check_band_lines", "MIN_BAND_LINES", "tikhonov_inverse", "apply_lines", "interp_lines"]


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


def tikhonov_inverse(H: np.ndarray, rel: float, w: np.ndarray) -> np.ndarray:
    """Weighted, Tikhonov-regularised pseudo-inverse per line: (W H)+_lambda W, H (o, i, f).

    Lines where H is zero (outside the band) have a zero inverse; only the others are
    decomposed (the SVD of a line does not depend on the other lines, so this is the whole
    grid's result at a tenth of the temporary memory on a long record's grid)."""
    live = np.flatnonzero(np.any(H != 0, axis=(0, 1)))
    out = np.zeros((H.shape[1], H.shape[0], H.shape[2]), dtype=np.result_type(H, w, 1j))
    if live.size == 0:
        return out
    A = np.moveaxis(H[:, :, live] * w[:, None, None], -1, 0)           # (f, o, i)
    U, s, Vh = np.linalg.svd(A, full_matrices=False)
    lam = rel * s[:, :1]
    sinv = np.where(s > 0, s / (s ** 2 + lam ** 2 + 1e-300), 0.0)
    inv = np.einsum("fji,fj,fkj->fik", Vh.conj(), sinv, U.conj())   # V diag U^H: (f, i, o)
    out[:, :, live] = np.moveaxis(inv * w[None, None, :], 0, -1)      # (i, o, f)
    return out


def apply_lines(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``M X`` per line: M (a, b, f), X (b, f) -> (a, f)."""
    return np.einsum("ijk,jk->ik", M, X)


def check_frf(frf: FrequencyResponse, channels: Sequence[str], band: tuple[float, float]) -> None:
    """Refuse an FRF that cannot drive this iteration: not the rig's four drives as inputs, a
    response channel missing, NaN/inf or all-zero rows, or a frequency range short of ``band``."""
    from plant.channels import drive_channels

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
               band: tuple[float, float], say: Callable[[str], None]) -> RecordFRF:
    """Check ``frf`` against the responses and the four drives and put it on the grid ``f``
    (``inb`` the record's band)."""
    if not isinstance(frf, FrequencyResponse):
        raise IterationError(f"frf must be an identification.FrequencyResponse (read a file with "
                             f"rpc.io.read_frf), got {type(frf).__name__}")
    check_frf(frf, channels, band)
    outputs = tuple(frf.output_names)
    rows = tuple(outputs.index(c) for c in channels)
    fq = np.asarray(frf.freq)
    check_band_lines(band, f)
    inb_frf = inb & (f >= fq[0]) & (f <= fq[-1])
    H0 = interp_lines(fq, np.asarray(frf.H)[list(rows)], f, inb_frf)
    return RecordFRF(frf=frf, rows=rows, f=f, inb=inb_frf, H0=H0)
