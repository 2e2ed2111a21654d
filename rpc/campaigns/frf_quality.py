"""How well an FRF can drive the outer loop, and what the played drives say about it (issue 16).

Three groups of numbers, each a pure function of arrays:

- :func:`frf_quality`: the identified FRF's quality over the band: the lowest multiple coherence,
  the condition number of ``H`` per line (median and max; a large one means some drive
  direction barely moves the responses, and its inverse amplifies noise there) and the
  off-diagonal coupling per line (``||H - diag H||_F / ||diag H||_F``, median).
- :func:`pair_frf`: the rig's FRF *along the iteration*: from the drives played and the
  responses measured (:class:`PlayedPairs`), ``H = Hhat + D`` with the correction ``D`` fitted
  by least squares on the differences of consecutive pairs, ``dY - Hhat dU = D dU``, pooled over
  blocks of adjacent lines.  The differences give the linearisation around the trajectory the
  iteration follows (the Jacobian the ILC contraction is about), not the multisine's BLA.
- :func:`contraction_prediction`: iterative-learning-control theory per line: a classic step
  ``e_{k+1} = (I - beta H Hhat^+) e_k``; its spectral radius per line and the one-step error
  ratio it predicts for the error removed over the run (worst channel), next to the rig's
  identified-vs-played model error and the drift of the played FRF between the first and the
  second half of the run.

Shapes follow docs/conventions.md: signals ``(n_channels, n_samples)``, FRFs
``(n_outputs, n_inputs, n_freq)``, ``fs`` and ``freq`` in Hz.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from plant.errors import InputError

__all__ = ["PlayedPairs", "frf_quality", "pair_frf", "contraction_prediction", "predict_from_frf",
           "LINES_PER_BLOCK"]

#: Adjacent record lines pooled into one least-squares block of :func:`pair_frf` (about 1 Hz on a
#: 12 s record): enough equations for the 4 unknowns of an output row from even two drive
#: differences, narrow enough to follow the bus's wheel-hop resonance (8-15 Hz, several Hz wide).
LINES_PER_BLOCK = 12


@dataclass
class PlayedPairs:
    """The drives played and the responses measured, one pair per iteration, in play order.

    ``drives[k]`` (4, n) m and ``responses[k]`` (n_resp, n) at ``fs`` Hz, the whole record as
    played (lead-in and lead-out included)."""

    fs: float = 0.0
    drives: list[np.ndarray] = field(default_factory=list)
    responses: list[np.ndarray] = field(default_factory=list)

    def add(self, drive: np.ndarray, response: np.ndarray, fs: float) -> None:
        self.fs = float(fs)
        self.drives.append(np.array(drive, float))
        self.responses.append(np.array(response, float))

    def __len__(self) -> int:
        return len(self.drives)


def _band_mask(freq: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    return (freq >= band[0]) & (freq <= band[1])


def frf_quality(frf: Any, band: tuple[float, float], channels: Sequence[str] | None = None) -> dict[str, Any]:
    """Quality of ``frf`` (an :class:`identification.FrequencyResponse`) over ``band`` (Hz).

    Returns ``coherence_min`` (lowest multiple coherence of the chosen outputs over the band,
    None when the estimate has none), ``condition_median`` / ``condition_max`` (2-norm condition
    number of the (o, i) matrix per line) and ``coupling_median`` / ``coupling_max``
    (``||H - diag H||_F / ||diag H||_F`` per line; square FRFs only, else None)."""
    outs = tuple(frf.output_names)
    rows = [outs.index(c) for c in channels] if channels else list(range(len(outs)))
    m = _band_mask(np.asarray(frf.freq), band)
    H = np.asarray(frf.H)[rows][:, :, m]
    A = np.moveaxis(H, -1, 0)                                 # (f, o, i)
    s = np.linalg.svd(A, compute_uv=False)
    cond = s[:, 0] / np.maximum(s[:, -1], 1e-300)
    out: dict[str, Any] = {"condition_median": float(np.median(cond)), "condition_max": float(np.max(cond))}
    if H.shape[0] == H.shape[1]:
        diag = np.einsum("iif->if", H)
        off = np.sqrt(np.maximum((np.abs(H) ** 2).sum(axis=(0, 1)) - (np.abs(diag) ** 2).sum(axis=0), 0.0))
        cpl = off / np.maximum(np.sqrt((np.abs(diag) ** 2).sum(axis=0)), 1e-300)
        out.update(coupling_median=float(np.median(cpl)), coupling_max=float(np.max(cpl)))
    else:
        out.update(coupling_median=None, coupling_max=None)
    mc = frf.multiple_coherence
    out["coherence_min"] = None if mc is None else float(np.min(np.asarray(mc)[rows][:, m]))
    return out


def _spectra(pairs: PlayedPairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Line frequencies (Hz) and the rfft of every drive (K, i, f) and response (K, o, f)."""
    n = pairs.drives[0].shape[-1]
    f = np.fft.rfftfreq(n, 1.0 / pairs.fs)
    U = np.stack([np.fft.rfft(d, axis=-1) for d in pairs.drives])
    Y = np.stack([np.fft.rfft(r, axis=-1) for r in pairs.responses])
    return f, U, Y


def _blocks(f: np.ndarray, band: tuple[float, float], width: int) -> list[np.ndarray]:
    idx = np.flatnonzero(_band_mask(f, band))
    return [idx[j:j + width] for j in range(0, idx.size - width + 1, width)]


def _block_lstsq(dU: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Least-squares ``D`` (o, i) with ``R = D dU`` over all pairs and lines of a block:
    ``dU`` (K, i, L), ``R`` (K, o, L)."""
    n_i, n_o = dU.shape[1], R.shape[1]
    A = np.moveaxis(dU, 1, -1).reshape(-1, n_i)               # (K*L, i)
    B = np.moveaxis(R, 1, -1).reshape(-1, n_o)                # (K*L, o)
    X, *_ = np.linalg.lstsq(A, B, rcond=1e-6)                 # A X = B: X = D^T
    return X.T


def pair_frf(pairs: PlayedPairs, Hhat: np.ndarray, band: tuple[float, float], *, diffs: slice = slice(None),
             lines_per_block: int = LINES_PER_BLOCK) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The rig's FRF along the iteration, from the played pairs: ``H = Hhat + D_b`` per line,
    with ``D_b`` (o, i) per block of adjacent in-band lines the least-squares correction that
    explains what ``Hhat`` does not, ``dY - Hhat dU = D_b dU``, over the block's lines and the
    differences of consecutive pairs selected by ``diffs`` (a slice of the K - 1 differences).
    ``Hhat`` (o, i, f) is the identified FRF on the record's grid: its line-to-line detail (the
    resonances) is kept and only a correction smooth over a block is estimated.

    Returns the block centre frequencies (n_b,) Hz, ``D`` (o, i, n_b) and the blocks' line
    indices on the record grid.  Needs at least two pairs (raises :class:`plant.errors.InputError`,
    a ``ValueError``, otherwise)."""
    if len(pairs) < 2:
        raise InputError(f"an FRF from played pairs needs at least two drives played, got {len(pairs)}")
    f, U, Y = _spectra(pairs)
    dU, dY = np.diff(U, axis=0)[diffs], np.diff(Y, axis=0)[diffs]
    if dU.shape[0] == 0:
        raise InputError(f"no drive differences selected by {diffs} of {len(pairs) - 1}")
    blocks = _blocks(f, band, lines_per_block)
    D = np.zeros((dY.shape[1], dU.shape[1], len(blocks)), complex)
    for b, ix in enumerate(blocks):
        R = dY[:, :, ix] - np.einsum("oif,kif->kof", Hhat[:, :, ix], dU[:, :, ix])
        D[:, :, b] = _block_lstsq(dU[:, :, ix], R)
    return np.array([f[ix].mean() for ix in blocks]), D, blocks


def contraction_prediction(pairs: PlayedPairs, Hinv: np.ndarray, Hhat: np.ndarray, gain: float,
                           band: tuple[float, float], *,
                           lines_per_block: int = LINES_PER_BLOCK) -> dict[str, Any]:
    """ILC prediction of the contraction from the played pairs.

    Parameters
    ----------
    pairs : the drives and responses of the run (at least two).
    Hinv : (i, o, f) the law's inverse of the identified FRF on the record grid (zero out of band).
    Hhat : (o, i, f) the identified FRF on the record grid.
    gain : the law's step beta.

    Returns
    -------
    dict with

    - ``rho_weighted``: the spectral radius of ``I - beta H Hhat^+`` per line, ``H`` the played FRF
      (:func:`pair_frf`), mean weighted by the error power the run removed at the line
      (``|y_last - y_first|^2`` summed over the channels): the ILC prediction of the contraction
      per drive; ``rho_max`` its largest value over the lines;
    - ``predicted_contraction``: the one-step ratio of the worst channel's band rms error that
      ``I - beta H Hhat^+`` gives for the error the run removed;
    - ``model_error``: ``||dY - Hhat dU|| / ||dY||`` over every difference of consecutive pairs
      and every in-band line: the share of the response changes the identified FRF does not
      predict (0 for a perfect model);
    - ``drift``: the played FRF's change between the first and the second half of the differences,
      ``||D_late - D_early||_F / ||Hhat||_F`` per block, weighted like ``rho_weighted`` (None with
      fewer than two differences; it includes the estimates' own noise).

    Lines of the band that no whole block covers are left out.
    """
    f, U, Y = _spectra(pairs)
    fc, D, blocks = pair_frf(pairs, Hhat, band, lines_per_block=lines_per_block)
    E1 = Y[-1] - Y[0]                                         # (o, f): the error removed over the run
    n_o = Hhat.shape[0]
    eye = np.eye(n_o)
    rho, w, e1_sq, e2_sq, wb, hn = [], [], np.zeros(n_o), np.zeros(n_o), [], []
    for b, ix in enumerate(blocks):
        H = Hhat[:, :, ix] + D[:, :, b][:, :, None]
        M = eye[None] - gain * np.einsum("oif,ijf->foj", H, Hinv[:, :, ix])     # (L, o, o)
        rho.append(np.max(np.abs(np.linalg.eigvals(M)), axis=-1))
        e = E1[:, ix].T                                                          # (L, o)
        e2 = np.einsum("foj,fj->fo", M, e)
        e1_sq += (np.abs(e) ** 2).sum(axis=0)
        e2_sq += (np.abs(e2) ** 2).sum(axis=0)
        w.append((np.abs(e) ** 2).sum(axis=1))
        wb.append(w[-1].sum())
        hn.append(np.sqrt(np.mean((np.abs(Hhat[:, :, ix]) ** 2).sum(axis=(0, 1)))))
    rho_l, w_l, wb_a, hn_a = np.concatenate(rho), np.concatenate(w), np.array(wb), np.array(hn)
    worst = int(np.argmax(e1_sq))
    ix_all = np.concatenate(blocks)
    dU, dY = np.diff(U, axis=0)[:, :, ix_all], np.diff(Y, axis=0)[:, :, ix_all]
    res = dY - np.einsum("oif,kif->kof", Hhat[:, :, ix_all], dU)
    out: dict[str, Any] = {
        "rho_weighted": float(np.sum(w_l * rho_l) / max(np.sum(w_l), 1e-300)),
        "rho_max": float(np.max(rho_l)),
        "predicted_contraction": float(np.sqrt(e2_sq[worst] / max(e1_sq[worst], 1e-300))),
        "model_error": float(np.linalg.norm(res) / max(np.linalg.norm(dY), 1e-300)),
        "drift": None,
        "pairs": len(pairs),
    }
    k = len(pairs) - 1
    if k >= 2:
        h = (k + 1) // 2
        _, Da, _ = pair_frf(pairs, Hhat, band, diffs=slice(0, h), lines_per_block=lines_per_block)
        _, Db, _ = pair_frf(pairs, Hhat, band, diffs=slice(h, None), lines_per_block=lines_per_block)
        rel = np.sqrt((np.abs(Db - Da) ** 2).sum(axis=(0, 1))) / np.maximum(hn_a, 1e-300)
        out["drift"] = float(np.sum(wb_a * rel) / max(np.sum(wb_a), 1e-300))
    return out


def predict_from_frf(pairs: PlayedPairs, frf: Any, channels: Sequence[str], gain: float,
                     band: tuple[float, float]) -> dict[str, Any]:
    """:func:`contraction_prediction` with the classic law's inverse of ``frf`` (the identified
    FRF put on the played record's grid and inverted as :class:`rpc.iteration.ClassicLaw` does:
    Tikhonov :class:`~rpc.iteration.LawSettings` ``classic_tikhonov``, unit channel weights)."""
    from ..iteration import LawSettings
    from ..iteration._lines import record_frf, tikhonov_inverse

    n = pairs.drives[0].shape[-1]
    f = np.fft.rfftfreq(n, 1.0 / pairs.fs)
    inb = _band_mask(f, band)
    model = record_frf(frf, tuple(channels), f, inb, band, lambda m: None)
    Hinv = tikhonov_inverse(model.H0, LawSettings.shipped().classic_tikhonov, np.ones(len(channels)))
    return contraction_prediction(pairs, Hinv, model.H0, gain, band)
