"""The :class:`RoadProfile` container: two wheel tracks on a uniform distance grid."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

import numpy as np
from scipy.signal import butter, sosfiltfilt, welch

from ._iri import IRIResult, iri as _iri
from ._errors import RoadError

__all__ = ["RoadError", "RoadProfile", "Track"]

Track = Literal["left", "right"]




def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class RoadProfile:
    """Longitudinal elevation of the left and right wheel tracks.

    Parameters
    ----------
    dx : float
        Sample interval in m (> 0).
    distance : ndarray, shape (n_samples,)
        Distance of each sample along the road in m, uniform with step ``dx``
        (it may start anywhere, e.g. a survey station).
    left, right : ndarray, shape (n_samples,)
        Elevation of the left and right wheel track in m.  A single-track
        measurement carries the same array in both (``meta["tracks"] == 1``).
    meta : mapping, optional
        Provenance: generator parameters and seed, source file, units, filters.

    Notes
    -----
    Arrays are copied and made read-only.  Methods return new profiles.
    """

    dx: float
    distance: np.ndarray
    left: np.ndarray
    right: np.ndarray
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        dx = float(self.dx)
        if not np.isfinite(dx) or dx <= 0:
            raise RoadError(f"dx={self.dx!r} m must be positive and finite")
        x = np.asarray(self.distance, dtype=float)
        yl = np.asarray(self.left, dtype=float)
        yr = np.asarray(self.right, dtype=float)
        for name, a in (("distance", x), ("left", yl), ("right", yr)):
            if a.ndim != 1:
                raise RoadError(f"{name} must be 1-D (n_samples,), got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                k = int(np.argmax(~np.isfinite(a)))
                raise RoadError(f"{name} has a non-finite value at sample {k} ({float(a[k])!r})")
        if not (x.size == yl.size == yr.size):
            raise RoadError(f"distance, left and right lengths differ: {x.size}, {yl.size}, {yr.size}")
        if x.size < 2:
            raise RoadError(f"a road profile needs at least 2 samples, got {x.size}")
        step = np.diff(x)
        if np.max(np.abs(step - dx)) > 1e-6 * dx + 1e-9 * np.max(np.abs(x)):
            k = int(np.argmax(np.abs(step - dx)))
            raise RoadError(f"distance is not uniform with dx={dx:g} m: step {k} is {step[k]:g} m")
        object.__setattr__(self, "dx", dx)
        object.__setattr__(self, "distance", _readonly(x))
        object.__setattr__(self, "left", _readonly(yl))
        object.__setattr__(self, "right", _readonly(yr))
        object.__setattr__(self, "meta", dict(self.meta))

    # -- construction -----------------------------------------------------
    @classmethod
    def from_arrays(cls, left: np.ndarray, right: np.ndarray | None = None, *, dx: float,
                    start_m: float = 0.0, meta: Mapping[str, Any] | None = None) -> "RoadProfile":
        """Profile from elevation arrays (m) on a uniform grid starting at ``start_m``.

        ``right=None`` makes a single-track profile (both tracks the same).
        """
        yl = np.asarray(left, dtype=float)
        single = right is None
        yr = yl if single else np.asarray(right, dtype=float)
        md = dict(meta or {})
        md.setdefault("tracks", 1 if single else 2)
        x = float(start_m) + float(dx) * np.arange(yl.size)
        return cls(float(dx), x, yl, yr, md)

    # -- shape -------------------------------------------------------------
    @property
    def n_samples(self) -> int:
        return int(self.distance.size)

    @property
    def start_m(self) -> float:
        """Distance of the first sample, m."""
        return float(self.distance[0])

    @property
    def length_m(self) -> float:
        """Length from first to last sample, m (``(n_samples - 1) * dx``)."""
        return (self.n_samples - 1) * self.dx

    @property
    def n_tracks(self) -> int:
        """1 for a single measured track copied to both sides, else 2."""
        return int(self.meta.get("tracks", 2))

    def track(self, name: Track) -> np.ndarray:
        """Elevation of ``"left"`` or ``"right"``, m, shape (n_samples,)."""
        if name == "left":
            return self.left
        if name == "right":
            return self.right
        raise RoadError(f"track={name!r} must be 'left' or 'right'")

    # -- roughness -----------------------------------------------------------
    def iri(self, track: Track = "left", *, segment_length_m: float | None = None) -> IRIResult:
        """IRI (ASTM E1926) of one track; see :func:`plant.road.iri`."""
        return _iri(self.track(track), self.dx, start_m=self.start_m,
                    segment_length_m=segment_length_m)

    def iri_tracks(self) -> dict[str, float]:
        """Whole-length IRI in m/km: ``{"left", "right", "mean"}`` (mean = MRI)."""
        il = self.iri("left").iri_m_per_km
        ir = il if self.n_tracks == 1 else self.iri("right").iri_m_per_km
        return {"left": il, "right": ir, "mean": 0.5 * (il + ir)}

    def psd(self, track: Track = "left", *, segment_m: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
        """One-sided displacement PSD of a track (Welch, Hann, 50 % overlap).

        Parameters
        ----------
        track : {"left", "right"}
        segment_m : float
            Welch segment length in m (resolution ``1 / segment_m`` cycles/m).

        Returns
        -------
        n : ndarray, shape (n_freq,)
            Spatial frequency, cycles/m.
        gd : ndarray, shape (n_freq,)
            PSD in m^3 (m^2 per cycle/m), the ISO 8608 ``Gd(n)`` convention.
        """
        nper = int(round(segment_m / self.dx))
        if nper < 8 or nper > self.n_samples:
            raise RoadError(f"segment_m={segment_m!r} m gives {nper} samples per segment; "
                            f"need 8 .. {self.n_samples}")
        return welch(self.track(track), fs=1.0 / self.dx, nperseg=nper)

    # -- transformations -------------------------------------------------------
    def scaled(self, factor: float) -> "RoadProfile":
        """Both tracks multiplied by ``factor`` (IRI scales by the same factor)."""
        f = float(factor)
        if not np.isfinite(f):
            raise RoadError(f"factor={factor!r} must be finite")
        md = dict(self.meta)
        md["scale_factor"] = float(md.get("scale_factor", 1.0)) * f
        return RoadProfile(self.dx, self.distance, self.left * f, self.right * f, md)

    def segment(self, start_m: float, end_m: float) -> "RoadProfile":
        """The samples with ``start_m <= distance <= end_m`` (distances kept)."""
        sel = (self.distance >= start_m - 1e-9) & (self.distance <= end_m + 1e-9)
        if sel.sum() < 2:
            raise RoadError(f"segment [{start_m}, {end_m}] m holds fewer than 2 samples of the "
                            f"profile [{self.start_m}, {self.distance[-1]}] m")
        return RoadProfile(self.dx, self.distance[sel], self.left[sel], self.right[sel], self.meta)

    def detrended(self, *, highpass_wavelength_m: float | None = 100.0,
                  order: int = 2) -> "RoadProfile":
        """Profile with absolute height, grade and long waves removed.

        Each track loses its least-squares straight line (absolute height and
        mean grade), then, unless ``highpass_wavelength_m`` is None, goes
        through a Butterworth high-pass of ``order`` run forward and backward
        (``scipy.signal.sosfiltfilt``, zero phase, effective order ``2*order``,
        gain 0.5 = -6 dB at the cut-off wavenumber ``1/highpass_wavelength_m``).

        Parameters
        ----------
        highpass_wavelength_m : float or None
            Cut-off wavelength in m (default 100 m); None for line removal only.
        order : int
            Butterworth order of each pass (default 2).
        """
        x = self.distance - self.distance.mean()
        out = []
        for y in (self.left, self.right):
            p = np.polyfit(x, y, 1)
            out.append(y - np.polyval(p, x))
        md = dict(self.meta)
        md["detrend"] = "least-squares line removed"
        if highpass_wavelength_m is not None:
            lam = float(highpass_wavelength_m)
            if not np.isfinite(lam) or lam <= 2 * self.dx:
                raise RoadError(f"highpass_wavelength_m={highpass_wavelength_m!r} must exceed "
                                f"two samples ({2 * self.dx:g} m)")
            sos = butter(int(order), 1.0 / lam, btype="highpass", fs=1.0 / self.dx, output="sos")
            out = [sosfiltfilt(sos, y) for y in out]
            md["detrend"] += (f"; zero-phase Butterworth high-pass, order {int(order)} x 2 passes, "
                              f"cut-off wavelength {lam:g} m")
        return RoadProfile(self.dx, self.distance, out[0], out[1], md)

    def __repr__(self) -> str:
        return (f"RoadProfile(n_samples={self.n_samples}, dx={self.dx:g} m, "
                f"start={self.start_m:g} m, length={self.length_m:g} m, tracks={self.n_tracks})")
