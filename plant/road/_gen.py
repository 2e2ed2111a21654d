"""Random two-track road profiles after ISO 8608 and scaling to a requested IRI.

Displacement PSD (ISO 8608): ``Gd(n) = Gd(n0) (n / n0)^-w``, n0 = 0.1 cycles/m.
The profile is a sum of harmonics on the FFT grid of the record (deterministic
amplitudes ``sqrt(2 Gd(n_k) dn)``, uniform random phases), evaluated with one
inverse real FFT, inside a stated band (default 0.01-10 cycles/m).

Left/right correlation: the magnitude-squared coherence between the tracks
follows the exponential model ``coh(n) = exp(-rho n B)`` (B = track width).
The right track reuses the left amplitudes; its phase at each line is the
left phase plus ``theta_k ~ U(-Theta_k, Theta_k)`` with
``sin(Theta_k) / Theta_k = sqrt(coh(n_k))``, so ``|E exp(i theta)|^2 = coh``
and both tracks keep the exact ISO amplitude spectrum.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Literal, Mapping

import numpy as np

from ._profile import RoadError, RoadProfile
from ..units import IN_PER_MILE_PER_M_PER_KM

__all__ = [
    "ISO8608_N0",
    "ISO8608_CLASSES",
    "iso8608_psd",
    "iso8608_class",
    "track_coherence",
    "generate_profile",
    "scale_to_iri",
    "paper_road",
    "PAPER_ROAD_SEED",
]

#: ISO 8608 reference spatial frequency, cycles/m.
ISO8608_N0: float = 0.1

#: ISO 8608 road classes: geometric-mean Gd(n0) in m^3 (class limits are
#: a factor 2 either side: A < 32e-6, B 32e-6..128e-6, ..., H > 131072e-6).
ISO8608_CLASSES: Mapping[str, float] = MappingProxyType(
    {c: 16e-6 * 4.0 ** i for i, c in enumerate("ABCDEFGH")})

#: Seed of the default (paper) road.
PAPER_ROAD_SEED: int = 8608

_DEFAULT_RHO = 2.0


def _gd_n0(roughness: str | float) -> float:
    if isinstance(roughness, str):
        key = roughness.strip().upper()
        if key not in ISO8608_CLASSES:
            raise RoadError(f"roughness={roughness!r} is not an ISO 8608 class "
                            f"({', '.join(ISO8608_CLASSES)}) nor a Gd(n0) value in m^3")
        return ISO8608_CLASSES[key]
    g = float(roughness)
    if not np.isfinite(g) or g <= 0:
        raise RoadError(f"roughness={roughness!r}: Gd(n0) must be a positive value in m^3")
    return g


def iso8608_psd(n: np.ndarray | float, *, gd_n0: float, waviness: float = 2.0,
                n0: float = ISO8608_N0) -> np.ndarray:
    """ISO 8608 displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-w``.

    Parameters
    ----------
    n : float or ndarray, shape (n_freq,)
        Spatial frequency, cycles/m (> 0).
    gd_n0 : float
        Level at ``n0``, m^3.
    waviness : float
        Exponent w (ISO 8608 default 2).
    n0 : float
        Reference spatial frequency, cycles/m (0.1).

    Returns
    -------
    ndarray, shape (n_freq,)
        One-sided PSD, m^3 (m^2 per cycle/m).
    """
    n = np.asarray(n, dtype=float)
    return gd_n0 * (n / n0) ** (-waviness)


def iso8608_class(gd_n0: float) -> str:
    """ISO 8608 class letter (A-H) whose band holds ``gd_n0`` (m^3)."""
    g = float(gd_n0)
    if not np.isfinite(g) or g <= 0:
        raise RoadError(f"gd_n0={gd_n0!r} must be a positive value in m^3")
    i = int(np.floor(np.log(g / 16e-6) / np.log(4.0) + 0.5))
    return "ABCDEFGH"[min(max(i, 0), 7)]


def track_coherence(n: np.ndarray | float, *, track_width_m: float = 2.0,
                    rho: float = _DEFAULT_RHO) -> np.ndarray:
    """Model magnitude-squared coherence between left and right tracks.

    ``coh(n) = exp(-rho * n * B)`` (exponential model).  This is the quantity
    ``scipy.signal.coherence`` estimates.

    Parameters
    ----------
    n : float or ndarray, shape (n_freq,)
        Spatial frequency, cycles/m (>= 0).
    track_width_m : float
        Track width B, m (default 2.0 m, a 12 m bus).
    rho : float
        Decay constant, dimensionless (default 2.0, assumed: coherence 0.82
        at a 20 m wavelength, 0.37 at 4 m, 0.14 at a wavelength equal to B).

    Returns
    -------
    ndarray, shape (n_freq,)
        Coherence in [0, 1].
    """
    n = np.asarray(n, dtype=float)
    return np.exp(-rho * np.abs(n) * track_width_m)


def _phase_spread(coh: np.ndarray) -> np.ndarray:
    """Theta in [0, pi] with sin(Theta)/Theta = sqrt(coh)."""
    theta = np.linspace(0.0, np.pi, 20001)
    g = np.sinc(theta / np.pi)              # decreasing 1 -> 0
    return np.interp(np.sqrt(np.clip(coh, 0.0, 1.0)), g[::-1], theta[::-1])


def generate_profile(*, length_m: float = 500.0, roughness: str | float = "B",
                     waviness: float = 2.0, dx: float = 0.025,
                     band: tuple[float, float] = (0.01, 10.0), track_width_m: float = 2.0,
                     coherence_rho: float = _DEFAULT_RHO, seed: int | None = None) -> RoadProfile:
    """Random two-track road profile with an ISO 8608 spectrum.

    Parameters
    ----------
    length_m : float
        Profile length in m (default 500 m).
    roughness : str or float
        ISO 8608 class ``"A"``..``"H"`` (geometric-mean level) or Gd(n0) in m^3.
    waviness : float
        PSD exponent w (default 2).
    dx : float
        Sample interval in m (default 0.025 m: Nyquist 20 cycles/m).
    band : (float, float)
        Spatial band ``(n_min, n_max)`` in cycles/m holding the harmonics
        (default 0.01-10 cycles/m, i.e. wavelengths 100 m down to 0.1 m);
        ``n_max`` must lie below the Nyquist wavenumber ``1 / (2 dx)``.
    track_width_m : float
        Distance between left and right wheel tracks, m (default 2.0 m).
    coherence_rho : float
        Decay constant of :func:`track_coherence` (default 2.0).
    seed : int or None
        Seed of ``numpy.random.default_rng``.  None draws one from the OS; it
        is recorded in ``meta["seed"]`` so every profile can be regenerated.

    Returns
    -------
    RoadProfile
        Distance 0..length_m, left and right elevations in m, and ``meta``
        holding every generator parameter.
    """
    length_m = float(length_m)
    dx = float(dx)
    if not np.isfinite(dx) or dx <= 0:
        raise RoadError(f"dx={dx!r} m must be positive")
    if not np.isfinite(length_m) or length_m < 10 * dx:
        raise RoadError(f"length_m={length_m!r} m must be at least 10 samples ({10 * dx:g} m)")
    n_lo, n_hi = (float(b) for b in band)
    nyq = 0.5 / dx
    if not (0 < n_lo < n_hi < nyq):
        raise RoadError(f"band={band!r} cycles/m must satisfy 0 < n_min < n_max < "
                        f"Nyquist {nyq:g} cycles/m (dx = {dx:g} m)")
    if not np.isfinite(waviness) or waviness <= 0:
        raise RoadError(f"waviness={waviness!r} must be positive")
    if not np.isfinite(track_width_m) or track_width_m <= 0:
        raise RoadError(f"track_width_m={track_width_m!r} m must be positive")
    if not np.isfinite(coherence_rho) or coherence_rho < 0:
        raise RoadError(f"coherence_rho={coherence_rho!r} must be >= 0")
    gd0 = _gd_n0(roughness)
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1)[0])
    rng = np.random.default_rng(seed)

    n_pts = int(round(length_m / dx)) + 1
    m = n_pts                                   # FFT length; period m*dx
    dn = 1.0 / (m * dx)
    k = np.arange(m // 2 + 1)
    nk = k * dn
    inband = (nk >= n_lo) & (nk <= n_hi)
    if inband.sum() < 2:
        raise RoadError(f"band={band!r} holds fewer than 2 harmonics for length_m={length_m:g} m "
                        f"(line spacing {dn:g} cycles/m)")
    amp = np.zeros(k.size)
    amp[inband] = np.sqrt(2.0 * iso8608_psd(nk[inband], gd_n0=gd0, waviness=waviness) * dn)
    n_lines = int(inband.sum())
    phi = rng.uniform(0.0, 2.0 * np.pi, n_lines)
    u = rng.uniform(-1.0, 1.0, n_lines)
    coh = track_coherence(nk[inband], track_width_m=track_width_m, rho=coherence_rho)
    theta = u * _phase_spread(coh)
    spec_l = np.zeros(k.size, dtype=complex)
    spec_r = np.zeros(k.size, dtype=complex)
    spec_l[inband] = 0.5 * m * amp[inband] * np.exp(1j * phi)
    spec_r[inband] = 0.5 * m * amp[inband] * np.exp(1j * (phi + theta))
    left = np.fft.irfft(spec_l, m)[:n_pts]
    right = np.fft.irfft(spec_r, m)[:n_pts]
    meta = {
        "source": "generated",
        "method": "ISO 8608 sum of harmonics (deterministic amplitudes, random phases, inverse FFT)",
        "gd_n0_m3": gd0,
        "iso8608_class": iso8608_class(gd0),
        "roughness": roughness if isinstance(roughness, str) else float(roughness),
        "n0_cycles_per_m": ISO8608_N0,
        "waviness": float(waviness),
        "band_cycles_per_m": (n_lo, n_hi),
        "line_spacing_cycles_per_m": dn,
        "n_harmonics": n_lines,
        "track_width_m": float(track_width_m),
        "coherence_model": "coh(n) = exp(-rho*n*B) (magnitude-squared)",
        "coherence_rho": float(coherence_rho),
        "seed": int(seed),
        "tracks": 2,
    }
    return RoadProfile.from_arrays(left, right, dx=dx, start_m=0.0, meta=meta)


def scale_to_iri(profile: RoadProfile, target_m_per_km: float, *,
                 convention: Literal["mean", "left", "right", "max"] = "mean") -> RoadProfile:
    """Profile scaled (both tracks, one factor) so its IRI hits a target.

    IRI is homogeneous of degree one in elevation (the golden car is linear
    and its initial state is linear in the profile), so one linear scaling is
    exact.

    Parameters
    ----------
    profile : RoadProfile
    target_m_per_km : float
        Target IRI in m/km (use :func:`parse_iri` for "170in/mi").
    convention : {"mean", "left", "right", "max"}
        Which IRI hits the target: the mean of the two tracks (default; the
        Mean Roughness Index, MRI), one track, or the rougher track.

    Returns
    -------
    RoadProfile
        Scaled profile; ``meta`` holds the factor, the convention, the target
        and the achieved per-track IRI (m/km and in/mile).
    """
    t = float(target_m_per_km)
    if not np.isfinite(t) or t <= 0:
        raise RoadError(f"target_m_per_km={target_m_per_km!r} must be positive")
    tr = profile.iri_tracks()
    if convention == "max":
        now = max(tr["left"], tr["right"])
    elif convention in ("mean", "left", "right"):
        now = tr[convention]
    else:
        raise RoadError(f"convention={convention!r} must be 'mean', 'left', 'right' or 'max'")
    if now <= 0:
        raise RoadError("profile has zero IRI; it cannot be scaled to a target")
    f = t / now
    out = profile.scaled(f)
    md = dict(out.meta)
    ach = {k: v * f for k, v in tr.items()}
    md.update({
        "iri_target_m_per_km": t,
        "iri_scaling_convention": convention,
        "iri_m_per_km": ach,
        "iri_in_per_mile": {k: v * IN_PER_MILE_PER_M_PER_KM for k, v in ach.items()},
    })
    if "gd_n0_m3" in md:
        md["gd_n0_m3_scaled"] = md["gd_n0_m3"] * f * f
        md["iso8608_class_scaled"] = iso8608_class(md["gd_n0_m3_scaled"])
    return RoadProfile(out.dx, out.distance, out.left, out.right, md)


def paper_road(*, seed: int = PAPER_ROAD_SEED, length_m: float = 500.0,
               iri_m_per_km: float = 170.0 / IN_PER_MILE_PER_M_PER_KM,
               dx: float = 0.025) -> RoadProfile:
    """The paper's test road: 500 m, IRI 170 in/mile (2.683 m/km), seeded.

    An ISO 8608 profile (w = 2, band 0.01-10 cycles/m, bus track 2.0 m,
    exponential coherence rho = 2) scaled by one factor so that the mean of
    the left and right IRI equals the target (``meta`` reports both tracks).
    """
    base = generate_profile(length_m=length_m, roughness="B", waviness=2.0, dx=dx, seed=seed)
    out = scale_to_iri(base, iri_m_per_km, convention="mean")
    md = dict(out.meta)
    iri_in = float(iri_m_per_km) * IN_PER_MILE_PER_M_PER_KM
    if abs(iri_in - 170.0) < 0.05:
        md["name"] = "paper road (IRI 170 in/mile, 'mediocre')"
    else:
        md["name"] = f"ISO 8608 road scaled to IRI {iri_in:.4g} in/mile ({float(iri_m_per_km):.4g} m/km)"
    return RoadProfile(out.dx, out.distance, out.left, out.right, md)
