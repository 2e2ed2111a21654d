"""International Roughness Index (IRI) per ASTM E1926 (Sayers' golden quarter car).

The golden car (per unit sprung mass: k1 = 653 s^-2 tire, k2 = 63.3 s^-2
suspension, c = 6 s^-1 damping, mu = 0.15 unsprung/sprung mass ratio) runs at
80 km/h over the profile.  The state-space model is driven by the profile
*slope*; its states are then slopes too, and the IRI is the mean absolute
suspension-stroke slope ``|Z1 - Z3|`` (m/m), reported in m/km (x 1000).

Discretisation: the slope is constant between two profile points (the
profile is linear between samples), so the exact state transition over one
interval ``dt = dx / V`` is ``Z_{i+1} = ST Z_i + PR s_i`` with
``ST = expm(A dt)`` and ``PR = A^-1 (ST - I) B``.

Conventions used here (see ``docs/roads.md``):

* pre-filter: a moving average over ``k = round(0.25 m / dx)`` samples when
  ``k > 1`` (so a no-op at dx = 0.25 m); the smoothed profile has
  ``n - k + 1`` points at the window centres;
* initial state: ``Z1 = Z3 = (y(11 m) - y(0)) / 11 m``, ``Z2 = Z4 = 0``;
* segments: the car runs once over the whole profile; a segment's IRI is the
  mean of ``|Z1 - Z3|`` over the intervals whose mid-points lie in
  ``[start, end)``.  Segments start at the first sample, do not overlap, and
  a trailing partial segment is dropped.  This reproduces the reference
  values of Sroubek & Sorel's code (re-initialising every segment does not).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np
from scipy.linalg import expm
from scipy.signal import lfilter

from ..units import IN_PER_MILE_PER_M_PER_KM
from ._errors import RoadError

__all__ = [
    "GOLDEN_CAR",
    "IRI_SPEED_MPS",
    "IRIResult",
    "iri",
    "golden_car_gain",
]

#: Golden quarter-car parameters (ASTM E1926), per unit sprung mass.
GOLDEN_CAR: Mapping[str, float] = MappingProxyType(
    {"k1": 653.0, "k2": 63.3, "c": 6.0, "mu": 0.15})
#: Simulated speed of the IRI reference car: 80 km/h in m/s.
IRI_SPEED_MPS: float = 80.0 / 3.6
_SMOOTHING_BASE_M = 0.25
_INIT_BASE_M = 11.0
#: the shortest segment ``iri(segment_length_m=...)`` accepts, in profile samples (a shorter one,
#: down to zero samples, has no interval mid-point to average, or too few to mean anything)
MIN_SEGMENT_SAMPLES = 4


def _golden_car_matrices() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k1, k2, c, mu = (GOLDEN_CAR[k] for k in ("k1", "k2", "c", "mu"))
    a = np.array([[0.0, 1.0, 0.0, 0.0],
                  [-k2, -c, k2, c],
                  [0.0, 0.0, 0.0, 1.0],
                  [k2 / mu, c / mu, -(k1 + k2) / mu, -c / mu]])
    b = np.array([0.0, 0.0, 0.0, k1 / mu])
    cout = np.array([1.0, 0.0, -1.0, 0.0])
    return a, b, cout


def golden_car_gain(wavenumber: np.ndarray | float) -> np.ndarray:
    """Complex gain of the golden car from profile slope to stroke slope ``Z1 - Z3``.

    For a sinusoidal profile ``y = a sin(2 pi n x)`` the steady-state IRI is
    ``(2 / pi) * (2 pi n a) * |golden_car_gain(n)|`` (m/m; x 1000 for m/km),
    with ``2 / pi`` the mean of ``|sin|``.

    Parameters
    ----------
    wavenumber : float or ndarray, shape (n_freq,)
        Spatial frequency n in cycles/m (the car runs at 80 km/h, so the
        temporal frequency is ``n * 22.22`` Hz).

    Returns
    -------
    ndarray, shape (n_freq,), complex
        ``C (j w I - A)^-1 B`` at ``w = 2 pi n V``; dimensionless.
    """
    n = np.atleast_1d(np.asarray(wavenumber, dtype=float))
    a, b, cout = _golden_car_matrices()
    w = 2.0 * np.pi * n * IRI_SPEED_MPS
    out = np.empty(n.shape, dtype=complex)
    eye = np.eye(4)
    for i, wi in enumerate(w):
        out[i] = cout @ np.linalg.solve(1j * wi * eye - a, b)
    return out


@dataclass(frozen=True)
class IRIResult:
    """IRI of one wheel track, over the whole length and per segment.

    Attributes
    ----------
    iri_m_per_km : float
        IRI over the whole profile (first to last sample), m/km.
    start_m, end_m : float
        Distance of the first and last profile sample, m.
    segment_length_m : float or None
        Nominal segment length, m (None when no segmentation was asked).
    segment_start_m, segment_end_m : ndarray, shape (n_segments,)
        Segment limits, m.  Segments start at the first sample, do not overlap,
        and only complete segments are listed.
    segment_iri_m_per_km : ndarray, shape (n_segments,)
        IRI of each segment, m/km.
    meta : mapping
        Method details (dx, pre-filter length, initial slope, convention).
    """

    iri_m_per_km: float
    start_m: float
    end_m: float
    segment_length_m: float | None
    segment_start_m: np.ndarray
    segment_end_m: np.ndarray
    segment_iri_m_per_km: np.ndarray
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def iri_in_per_mile(self) -> float:
        """Whole-length IRI in in/mile (1 m/km = 63.36 in/mile)."""
        return self.iri_m_per_km * IN_PER_MILE_PER_M_PER_KM

    @property
    def segment_iri_in_per_mile(self) -> np.ndarray:
        """Segment IRI in in/mile, shape (n_segments,)."""
        return self.segment_iri_m_per_km * IN_PER_MILE_PER_M_PER_KM

    @property
    def n_segments(self) -> int:
        return int(self.segment_iri_m_per_km.size)

    def segments(self) -> list[dict[str, float]]:
        """Segments as a list of plain dicts (``start_m``, ``end_m``, ``iri_m_per_km``, ``iri_in_per_mile``)."""
        return [{"start_m": float(a), "end_m": float(b), "iri_m_per_km": float(v),
                 "iri_in_per_mile": float(v * IN_PER_MILE_PER_M_PER_KM)}
                for a, b, v in zip(self.segment_start_m, self.segment_end_m,
                                   self.segment_iri_m_per_km)]


def _stroke_slope(slope: np.ndarray, z0: np.ndarray, dt: float) -> np.ndarray:
    """``|Z1 - Z3|`` after each interval, shape (n_intervals,).

    The recursion ``Z_{i+1} = ST Z_i + PR s_i`` is run in modal coordinates
    (ST is diagonalisable: two distinct complex pole pairs), one first-order
    ``lfilter`` per mode, which is exact and fast.
    """
    a, b, cout = _golden_car_matrices()
    st = expm(a * dt)
    pr = np.linalg.solve(a, (st - np.eye(4)) @ b)
    lam, vec = np.linalg.eig(st)
    g = np.linalg.solve(vec, pr.astype(complex))
    w0 = np.linalg.solve(vec, z0.astype(complex))
    cv = cout @ vec
    y = np.zeros(slope.size, dtype=complex)
    s = slope.astype(complex)
    for j in range(4):
        wj, _ = lfilter([g[j]], [1.0, -lam[j]], s, zi=[lam[j] * w0[j]])
        y += cv[j] * wj
    return np.abs(y.real)


def _stroke_slope_loop(slope: np.ndarray, z0: np.ndarray, dt: float) -> np.ndarray:
    """Reference implementation of :func:`_stroke_slope`: the plain ASTM loop."""
    a, b, cout = _golden_car_matrices()
    st = expm(a * dt)
    pr = np.linalg.solve(a, (st - np.eye(4)) @ b)
    z = z0.astype(float).copy()
    out = np.empty(slope.size)
    for i, s in enumerate(slope):
        z = st @ z + pr * s
        out[i] = abs(z[0] - z[2])
    return out


def iri(elevation: np.ndarray, dx: float, *, start_m: float = 0.0,
        segment_length_m: float | None = None, prefilter: bool = True) -> IRIResult:
    """International Roughness Index of one wheel track (ASTM E1926).

    Parameters
    ----------
    elevation : ndarray, shape (n_samples,)
        Profile elevation in m, uniformly spaced by ``dx``.
    dx : float
        Sample interval in m (> 0).  ASTM E1926 asks for dx <= 0.25 m; larger
        intervals are computed but lose accuracy.
    start_m : float, optional
        Distance of the first sample in m (labels segment limits only).
    segment_length_m : float or None, optional
        Segment length in m; must be a whole number of samples (within 1e-6), at least
        :data:`MIN_SEGMENT_SAMPLES` (4) of them.
        None (default): whole length only.
    prefilter : bool, optional
        Apply the 250 mm moving average (default True, as the standard asks).
        It only acts when ``round(0.25 / dx) > 1``.

    Returns
    -------
    IRIResult
        Whole-length and per-segment IRI in m/km.

    Raises
    ------
    ValueError
        Non-finite elevations, non-positive dx, a profile shorter than the
        11 m initialisation base, or a segment length that is not a whole
        number of samples or is shorter than :data:`MIN_SEGMENT_SAMPLES`.
    """
    y = np.asarray(elevation, dtype=float)
    if y.ndim != 1:
        raise RoadError(f"elevation must be 1-D (n_samples,), got shape {y.shape}")
    dx = float(dx)
    if not np.isfinite(dx) or dx <= 0:
        raise RoadError(f"dx={dx!r} m must be positive and finite")
    if not np.all(np.isfinite(y)):
        k = int(np.argmax(~np.isfinite(y)))
        raise RoadError(f"elevation has a non-finite value at sample {k} ({float(y[k])!r})")
    k_ma = max(1, int(round(_SMOOTHING_BASE_M / dx))) if prefilter else 1
    if k_ma > 1:
        c = np.concatenate(([0.0], np.cumsum(y)))
        y = (c[k_ma:] - c[:-k_ma]) / k_ma
    x_off = 0.5 * (k_ma - 1) * dx            # smoothed sample i sits at x_i + x_off
    n11 = int(round(_INIT_BASE_M / dx))
    if y.size <= n11:
        raise RoadError(f"profile of {np.asarray(elevation).size} samples x {dx} m is too short "
                         f"for IRI: it needs more than the {_INIT_BASE_M:g} m initialisation base")
    z0 = np.zeros(4)
    z0[0] = z0[2] = (y[n11] - y[0]) / (n11 * dx)
    slope = np.diff(y) / dx
    rs = _stroke_slope(slope, z0, dx / IRI_SPEED_MPS)
    n = np.asarray(elevation).size
    end_m = start_m + (n - 1) * dx
    whole = float(rs.mean() * 1000.0)

    seg_a: list[float] = []
    seg_b: list[float] = []
    seg_v: list[float] = []
    if segment_length_m is not None:
        seg = float(segment_length_m)
        if not np.isfinite(seg) or seg <= 0:
            raise RoadError(f"segment_length_m={segment_length_m!r} must be positive")
        m = seg / dx
        if m < MIN_SEGMENT_SAMPLES - 1e-6:
            raise RoadError(f"segment_length_m={seg:g} m is shorter than {MIN_SEGMENT_SAMPLES} "
                            f"profile samples (dx = {dx:g} m): give at least "
                            f"{MIN_SEGMENT_SAMPLES * dx:g} m")
        if abs(m - round(m)) > 1e-6 * max(1.0, m):
            raise RoadError(f"segment_length_m={seg:g} m is not a whole number of samples "
                             f"(dx = {dx:g} m)")
        m = int(round(m))
        # interval i (between smoothed samples i and i+1) has its mid-point at
        # sample-index position i + 0.5 + (k_ma - 1) / 2 of the raw profile.
        mid = np.arange(rs.size) + 0.5 + 0.5 * (k_ma - 1)
        n_seg = (n - 1) // m
        for s in range(n_seg):
            sel = (mid >= s * m) & (mid < (s + 1) * m)
            if not sel.any():
                continue
            seg_a.append(start_m + s * m * dx)
            seg_b.append(start_m + (s + 1) * m * dx)
            seg_v.append(float(rs[sel].mean() * 1000.0))
    meta = {
        "standard": "ASTM E1926 (golden quarter car, 80 km/h)",
        "dx_m": dx,
        "prefilter_samples": k_ma,
        "prefilter_length_m": k_ma * dx if k_ma > 1 else 0.0,
        "initial_slope": float(z0[0]),
        "initial_slope_base_m": n11 * dx,
        "segment_convention": "single run over the whole profile; per-segment mean of |Z1-Z3| "
                              "over intervals whose mid-point lies in [start, end)",
        "smoothed_offset_m": x_off,
    }
    return IRIResult(whole, float(start_m), float(end_m),
                     None if segment_length_m is None else float(segment_length_m),
                     np.asarray(seg_a), np.asarray(seg_b), np.asarray(seg_v), meta)
