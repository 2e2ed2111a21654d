"""Best Linear Approximation from periodic random-phase multisine data (robust method).

Pintelon & Schoukens (2012), *System Identification: A Frequency Domain
Approach*, 2nd ed. (the "robust method" for FRF measurement in the presence of
nonlinear distortions); Dobrowiecki & Schoukens (2007) for the MIMO
orthogonal-multisine version.  See ``docs/identification.md``.  Per excited line ``k``:

1. Per realisation ``m`` average the ``P`` measured periods of each experiment:
   ``U_m`` (n_in x n_exp), ``Y_m`` (n_out x n_exp), columns = experiments.
2. ``G_m = Y_m U_m^{-1}``.
3. Noise of ``G_m`` from the period-to-period variation, linearised:
   ``D_p = [(Y_mp - Y_m) - G_m (U_mp - U_m)] U_m^{-1}``,
   ``var_n(G_m) = sum_p |D_p|^2 / (P (P - 1))`` (the variance of a mean of P).
4. ``G_BLA = mean_m G_m``;
   total variance of ``G_BLA`` from the spread over realisations,
   ``var_tot = sum_m |G_m - G_BLA|^2 / (M (M - 1))``;
   noise variance of ``G_BLA``, ``var_n = sum_m var_n(G_m) / M^2``;
   stochastic nonlinear-distortion variance of ``G_BLA``,
   ``var_NL = max(var_tot - var_n, 0)``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from plant.signals import TimeHistory

from ._errors import IdentificationError
from ._excitation import MultisineDesign
from ._frf import FrequencyResponse

__all__ = ["estimate_bla"]


def _join(sig: TimeHistory | Sequence[TimeHistory], what: str, design: MultisineDesign
          ) -> TimeHistory:
    if isinstance(sig, TimeHistory):
        th = sig
    else:
        parts = list(sig)
        if len(parts) != design.n_blocks:
            raise IdentificationError(
                f"{what}: {len(parts)} records given; the design has {design.n_blocks} "
                f"({design.n_realisations} realisations x {design.n_experiments} experiments)")
        first = parts[0]
        for p in parts:
            if p.names != first.names or p.fs != first.fs:
                raise IdentificationError(f"{what}: records differ in channel names or fs")
        th = TimeHistory(np.hstack([p.data for p in parts]), first.fs, first.names, first.units)
    if abs(th.fs - design.fs) > 1e-9 * design.fs:
        raise IdentificationError(f"{what}: fs={th.fs} Hz differs from the design's {design.fs} Hz")
    th.check_finite(what)
    return th


def estimate_bla(inputs: TimeHistory | Sequence[TimeHistory],
                 outputs: TimeHistory | Sequence[TimeHistory],
                 design: MultisineDesign) -> FrequencyResponse:
    """MIMO Best Linear Approximation with noise and nonlinear-distortion variances.

    Parameters
    ----------
    inputs : TimeHistory, shape (n_in, n_samples), or sequence of n_blocks TimeHistory
        Applied (or measured) drives laid out as ``design`` describes: one record
        of ``design.n_samples`` samples, or one record per experiment block in the
        design's order (realisation outer, experiment inner).
    outputs : TimeHistory, shape (n_out, n_samples), or sequence of TimeHistory
        Responses recorded with ``inputs``, same layout.
    design : MultisineDesign
        From :func:`~identification.multisine`.

    Returns
    -------
    FrequencyResponse
        ``estimator="BLA"`` on the excited lines ``design.freq``:
        ``H`` = ``G_BLA`` (n_out, n_in, n_lines); ``noise_var`` and
        ``distortion_var`` are variances of the estimate ``G_BLA``
        ((output_unit/input_unit)**2, ``None`` if ``n_periods < 2``, resp.
        ``n_realisations < 2``); ``coherence`` and ``multiple_coherence`` are those
        of the period-averaged spectra over the ``M * n_exp`` experiment records
        (``None`` unless ``M * n_exp > n_in``; biased up by about ``n_in / (M n_exp)``
        where the true coherence is low).  ``meta["total_var"]`` holds the
        unclipped total variance.
    """
    if not isinstance(design, MultisineDesign):
        raise IdentificationError(f"design must be a MultisineDesign, got {type(design).__name__}")
    x = _join(inputs, "inputs", design)
    y = _join(outputs, "outputs", design)
    if x.n_channels != design.n_inputs:
        raise IdentificationError(
            f"inputs have {x.n_channels} channels, the design drives {design.n_inputs}")
    M, E, P, N = design.n_realisations, design.n_experiments, design.n_periods, design.n_period
    k = design.lines
    # (M, E, P, n_ch, n_lines) line spectra as amplitudes (2/N scaling)
    U = np.fft.rfft(design.split(x.data), axis=-1)[..., k] * (2.0 / N)
    Y = np.fft.rfft(design.split(y.data), axis=-1)[..., k] * (2.0 / N)
    # per line matrices, columns = experiments: (M, P, L, n_ch, E)
    U = np.transpose(U, (0, 2, 4, 3, 1))
    Y = np.transpose(Y, (0, 2, 4, 3, 1))
    Um, Ym = U.mean(axis=1), Y.mean(axis=1)  # (M, L, n_ch, E)
    cond = np.linalg.cond(Um)
    if np.any(~np.isfinite(cond)) or np.any(cond > 1e10):
        bad = np.unravel_index(np.argmax(np.where(np.isfinite(cond), cond, np.inf)), cond.shape)
        raise IdentificationError(
            f"input spectrum matrix is singular at {design.freq[bad[1]]:g} Hz in realisation {bad[0]} "
            f"(condition {cond[bad]:.3g}): are the inputs the multisine of this design?")
    Uinv = np.linalg.inv(Um)  # (M, L, E, n_in)
    Gm = Ym @ Uinv  # (M, L, n_out, n_in)

    noise_var = None
    if P >= 2:
        dU = U - Um[:, None]
        dY = Y - Ym[:, None]
        D = (dY - Gm[:, None] @ dU) @ Uinv[:, None]  # (M, P, L, n_out, n_in)
        var_m = np.sum(np.abs(D) ** 2, axis=1) / (P * (P - 1))  # (M, L, n_out, n_in)
        noise_var = np.moveaxis(var_m.sum(axis=0) / M ** 2, 0, -1)

    G = Gm.mean(axis=0)  # (L, n_out, n_in)
    total_var = None
    distortion_var = None
    if M >= 2:
        total_var = np.moveaxis(np.sum(np.abs(Gm - G) ** 2, axis=0) / (M * (M - 1)), 0, -1)
        if noise_var is not None:
            distortion_var = np.maximum(total_var - noise_var, 0.0)

    coherence = multiple = None
    n_in = design.n_inputs
    if M * E > n_in:
        gxx = np.einsum("mlie,mlje->lij", Um, np.conj(Um))
        gyx = np.einsum("mloe,mlie->loi", Ym, np.conj(Um))
        gyy = np.real(np.einsum("mloe,mloe->lo", Ym, np.conj(Ym)))
        h1 = gyx @ np.linalg.pinv(gxx, hermitian=True)
        explained = np.real(np.einsum("loi,loi->lo", h1, np.conj(gyx)))
        dx = np.real(np.einsum("lii->li", gxx))
        with np.errstate(divide="ignore", invalid="ignore"):
            multiple = np.clip(np.where(gyy > 0, explained / gyy, 0.0), 0, 1).T
            den = gyy[:, :, None] * dx[:, None, :]
            coherence = np.clip(np.where(den > 0, np.abs(gyx) ** 2 / den, 0.0), 0, 1)
        coherence = np.moveaxis(coherence, 0, -1)

    meta = {"n_periods": P, "n_transient": design.n_transient, "n_experiments": E,
            "scheme": design.scheme, "n_period": N, "fs": design.fs,
            "df_Hz": design.fs / N, "total_var": total_var}
    return FrequencyResponse(
        freq=design.freq, H=np.moveaxis(G, 0, -1), input_names=x.names, input_units=x.units,
        output_names=y.names, output_units=y.units, coherence=coherence,
        multiple_coherence=multiple, noise_var=noise_var, distortion_var=distortion_var,
        estimator="BLA", n_realisations=M, meta=meta)
