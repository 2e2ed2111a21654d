"""The iteration's validated settings (:class:`IterationSettings`), its limits and its error."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from innerloop.abort import ABORT_RAMP_S, AbortLevels
from plant.channels import SPINDLE_CHANNELS
from plant.parameters import ParameterError, default_rig_settings

from ._accept import AcceptCriteria, parse_accept
from ._errors import IterationError

__all__ = ["IterationError", "IterationSettings", "check_band_lines", "MIN_BAND_LINES", "MAX_TAPER_S", "MAX_TOL_PCT", "FS", "LIMITS", "COMMAND_KEYS", "full_limits", "METHODS", "response_channels",
           "PlaySafety", "PREPLAY_FACTOR", "ABORT_FACTOR", "SERVO_ERROR_M", "DEFAULT_TOL_PCT"]

FS = 1024.0                       # Hz: the rate the iteration works at
METHODS = ("classic", "improved")
_L = default_rig_settings().drive_limits       # data/rig.toml [drive_limits], reasons there
LIMITS = {
    "stroke_fraction": _L.stroke_fraction,          # peak |x_d| / half stroke
    "velocity_margin": _L.velocity_margin,          # peak |dx_d/dt| / the valve's deliverable velocity
    "force_fraction": _L.force_fraction,            # max |A_b p_b - A_t p_t| / rated force, after the run
    "command_limits": float(_L.command_limits),     # 1: the two command rules below apply (option)
    "velocity_mps": _L.command_velocity,            # peak |dx_d/dt| of the command (command_limits)
    "acceleration_mps2": _L.command_acceleration,   # peak |d2x_d/dt2| of the command (command_limits)
    "current_fraction": _L.current_fraction,        # max |valve current| / rated, after the run
}
COMMAND_KEYS = ("velocity_mps", "acceleration_mps2")


def full_limits(limits: Mapping[str, float] | None) -> dict[str, float]:
    """:data:`LIMITS` with the overrides ``limits``: giving ``velocity_mps`` or
    ``acceleration_mps2`` without ``command_limits`` switches the command rules on (so the keys
    keep their old meaning); ``command_limits`` is stored as 1.0 (on) or 0.0 (off)."""
    over = dict(limits or {})
    if "command_limits" not in over and any(k in over for k in COMMAND_KEYS):
        over["command_limits"] = 1.0
    out = {k: float(v) for k, v in dict(LIMITS, **over).items()}
    out["command_limits"] = 1.0 if out["command_limits"] else 0.0
    return out


PREPLAY_FACTOR = 1.5    # refuse a drive whose predicted peak exceeds 1.5 x the target's peak
ABORT_FACTOR = 2.0      # default abort level: 2 x the target's peak per response channel
# m: default servo-error abort level, |x_d - x_p| per actuator: a quarter of the 125 mm half stroke.
# 10 mm stopped PID + dp's first drive on rough generated roads (IRI 300 in/mile) and on the
# measured profile, where its lagging loop is 10-30 mm behind a normal drive (docs/iteration.md)
SERVO_ERROR_M = 0.030


@dataclass(frozen=True)
class PlaySafety:
    """The pre-play refusal and the abort levels of a run, checked once.

    preplay_factor : refuse a drive whose predicted band-limited peak on a channel exceeds this
        times the band-limited target's peak there (> 1, or None: off); the abort level of a
        channel refuses a drive whose predicted peak exceeds it, too.
    abort_factor : default abort level of each response channel the iteration uses: this times
        the target's peak (> 1, or None: none by default).
    abort_levels : explicit levels, rig channel name -> level in its SI unit (m/s^2, Pa, m, N);
        they replace the factor's level for their channels.
    servo_error_m : abort level on ``|x_d - x_p|`` (m) of every actuator, or None: not checked.
    ramp_s : ramp-down time (s) after an abort.
    """

    preplay_factor: float | None = PREPLAY_FACTOR
    abort_factor: float | None = ABORT_FACTOR
    abort_levels: Mapping[str, float] = field(default_factory=dict)
    servo_error_m: float | None = SERVO_ERROR_M
    ramp_s: float = ABORT_RAMP_S

    def __post_init__(self) -> None:
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        for name in ("preplay_factor", "abort_factor"):
            v = getattr(self, name)
            if v is not None:
                v = float(v)
                if not (v > 1.0 and math.isfinite(v)):
                    raise IterationError(f"{name} {v:g} must be > 1 (or None: off)")
            put(name, v)
        try:
            lv = AbortLevels(dict(self.abort_levels or {}), self.servo_error_m, ramp_s=self.ramp_s)
        except ParameterError as exc:
            raise IterationError(str(exc)) from None
        put("abort_levels", dict(lv.responses))
        put("servo_error_m", None if lv.servo_error is None else float(self.servo_error_m))
        put("ramp_s", lv.ramp_s)

    def to_dict(self) -> dict[str, Any]:
        return {"preplay_factor": self.preplay_factor, "abort_factor": self.abort_factor,
                "abort_levels": dict(self.abort_levels), "servo_error_m": self.servo_error_m,
                "ramp_s": self.ramp_s}


MAX_TAPER_S = 10.0          # s: the longest lead-in/lead-out taper
#: %: the loosest convergence tolerance.  A lab calls a drive converged when its responses are a
#: few % rms off the target (2-10 % on a road simulator); a drive 20 % off still reproduces the
#: target's shape and level, one further off is no replication of it, so "converged" is not said
#: above this (the iteration's --tol, compare's --floor-tol, a study's floor_tol_pct).
MAX_TOL_PCT = 20.0
DEFAULT_TOL_PCT = 2.0       # %: the rms tolerance when none is given (--tol 2%)
MIN_BAND_LINES = 3          # a control band with fewer lines of the record cannot be iterated


def check_band_lines(band: tuple[float, float], f: np.ndarray) -> None:
    """Refuse a band holding fewer than :data:`MIN_BAND_LINES` lines of the record's grid ``f``."""
    n_in = int(np.count_nonzero((f >= band[0]) & (f <= band[1])))
    if n_in < MIN_BAND_LINES:
        df = float(f[1] - f[0]) if f.size > 1 else float("nan")
        raise IterationError(f"band {band[0]:g}-{band[1]:g} Hz holds {n_in} line(s) of the target's "
                             f"spectrum (line spacing {df:.3g} Hz); at least {MIN_BAND_LINES} are "
                             f"needed: widen the band or use a longer target")


def response_channels(channels: Sequence[str] | None) -> tuple[str, ...]:
    """The response channels (default the four spindle accelerations): non-empty, unique."""
    chans = tuple(SPINDLE_CHANNELS if channels is None else channels)
    if not chans:
        raise IterationError("no response channels given")
    if len(set(chans)) != len(chans):
        raise IterationError("response channels must be unique")
    return chans


@dataclass(frozen=True)
class IterationSettings:
    """What the iteration does, checked once (the only place these values are checked).

    method : "classic" or "improved" (case and spaces ignored)
    gain : in (0, 2).  Classic: ``u_{k+1} = u_k + gain * beta_line * H+ e_k`` with
        ``beta_line = 1`` on every in-band line the FRF covers.  Improved: not used (full steps
        on its model, see :class:`rpc.iteration.ImprovedLaw`).
    tol_pct : > 0 and <= :data:`MAX_TOL_PCT` (20 %); converged when every channel's in-band rms
        error (% of target rms) is <= this.  Default 2 %, or the rms limit of ``accept``; stored
        as the float
    max_iter : >= 1 drives played at most (u0 is iteration 1)
    band : (low, high) Hz, 0 < low < high < FS/2
    channels : response channels (default the four spindle accelerations), unique
    weights : per-channel least-squares weights (sequence, or name -> weight with 1 for the
        others), positive and finite; stored as one float per channel
    limits : overrides of :data:`LIMITS`; stored as the complete dict of floats
        (:func:`full_limits`: ``velocity_mps``/``acceleration_mps2`` given alone switch the
        command rules on)
    taper_s : >= 0 and <= :data:`MAX_TAPER_S` s (default 1.0; 0 = off): the lead-in and lead-out
        added to the record, over which every drive and the target are tapered to rest (C2
        smoothstep); the metrics are computed on the target's span (see
        :mod:`rpc.iteration._taper`).  Off, the drive is the periodic inverse over the record and
        does not start at rest.
    safety : :class:`PlaySafety` (default: refuse a drive predicted above 1.5 x the target's
        peak, abort at 2 x the target's peak per response channel and at 30 mm servo error);
        not part of what a resumed run must match.
    accept : the acceptance criteria (:mod:`rpc.iteration._accept`): the text of ``--accept``
        (``"rms<=2%,damage=0.8-1.25,peak<=10%"``, :func:`parse_accept`) or an
        :class:`AcceptCriteria`; converged then means every criterion holds (the rms criterion is
        ``tol_pct`` when the text gives none; the text's rms limit and another ``tol_pct``:
        refused), and each record carries ``acceptance``.  None (the default): converged when
        the rms error is within ``tol_pct``, the records without ``acceptance``.  Stored as the
        :class:`AcceptCriteria` with the run's rms limit.
    specimen : the improved law's physical model of the specimen
        (:mod:`rpc.iteration._specimen`): ``"default"`` (the nominal bus
        ``data/bus_12m_nominal.toml``), a bus TOML file the fit starts from, or None/``"none"``
        (the grey-box alone).  Used by the improved law when the rig measures its plate
        positions, every response channel is a bus output and the record is at most 128 s;
        stored as the string given (None for "none"), the file checked here.

    Raises :class:`IterationError` naming the bad value.
    """

    method: str = "classic"
    gain: float = 0.5
    tol_pct: float | None = None
    max_iter: int = 10
    band: tuple[float, float] = (0.5, 50.0)
    channels: tuple[str, ...] | None = None
    weights: Sequence[float] | Mapping[str, float] | None = None
    limits: Mapping[str, float] | None = None
    taper_s: float = 1.0
    safety: PlaySafety | None = None
    specimen: str | None = "default"
    accept: "AcceptCriteria | str | None" = None

    def __post_init__(self) -> None:
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        bad_keys = set(self.limits or {}) - set(LIMITS)
        if bad_keys:
            raise IterationError(f"unknown limit(s) {', '.join(sorted(bad_keys))}; known: {', '.join(LIMITS)}")
        put("limits", full_limits(self.limits))
        method = str(self.method).strip().lower()
        if method not in METHODS:
            raise IterationError(f"unknown method {method!r}; choose classic or improved")
        put("method", method)
        if not (0 < self.gain < 2):
            raise IterationError(f"gain {self.gain:g} must be in (0, 2)")
        put("gain", float(self.gain))
        chans = response_channels(self.channels)
        put("channels", chans)
        if self.accept is not None:
            acc = parse_accept(self.accept) if isinstance(self.accept, str) else self.accept
            if not isinstance(acc, AcceptCriteria):
                raise IterationError(f"accept must be the text of --accept or AcceptCriteria, got "
                                     f"{type(self.accept).__name__}")
            acc, tol = acc.resolved(self.tol_pct, chans, DEFAULT_TOL_PCT)
            rms = acc["rms"]
            for lim in [rms.limit, *rms.channels.values()]:
                if lim > MAX_TOL_PCT:
                    raise IterationError(f"--accept {rms.text()!r}: the rms limit {lim:g} % is above "
                                         f"{MAX_TOL_PCT:g} % (a drive that far off is no replication)")
            put("accept", acc)
            put("tol_pct", tol)
        elif self.tol_pct is None:
            put("tol_pct", DEFAULT_TOL_PCT)
        if not (0 < self.tol_pct < 100) or not math.isfinite(self.tol_pct):
            raise IterationError(f"tolerance {self.tol_pct:g} % must be finite, > 0 and < 100 %")
        if self.tol_pct > MAX_TOL_PCT:
            raise IterationError(f"tolerance {self.tol_pct:g} % is above {MAX_TOL_PCT:g} %: a drive "
                                 f"whose responses are that far off the target is no replication of "
                                 f"it, so it cannot be called converged (labs converge at 2-10 %)")
        put("tol_pct", float(self.tol_pct))
        if self.max_iter < 1:
            raise IterationError("max_iter must be >= 1")
        put("max_iter", int(self.max_iter))
        band = (float(self.band[0]), float(self.band[1]))
        if not 0 < band[0] < band[1] < FS / 2:
            raise IterationError(f"band {band[0]:g}-{band[1]:g} Hz must satisfy 0 < low < high < {FS / 2:g}")
        put("band", band)
        n_out = len(chans)
        weights = self.weights
        if weights is None:
            w = np.ones(n_out)
        elif isinstance(weights, Mapping):
            w = np.array([float(weights.get(c, 1.0)) for c in chans])
        else:
            w = np.asarray(weights, float)
            if w.shape != (n_out,):
                raise IterationError(f"{w.size} weights for {n_out} channels")
        if np.any(~np.isfinite(w)) or np.any(w <= 0):
            raise IterationError("weights must be positive and finite")
        put("weights", tuple(w.tolist()))
        try:
            taper = float(self.taper_s)
        except (TypeError, ValueError):
            raise IterationError(f"taper {self.taper_s!r} must be a number of seconds") from None
        if not (0 <= taper <= MAX_TAPER_S):
            raise IterationError(f"taper {taper:g} s must be >= 0 and <= {MAX_TAPER_S:g} s (0 = off)")
        put("taper_s", taper)
        spec = None if self.specimen is None else str(self.specimen).strip()
        if spec is not None and spec.lower() in ("none", "default"):
            spec = None if spec.lower() == "none" else "default"
        if spec not in (None, "default"):
            from plant.parameters import load_bus   # the settings check the file, not the model

            try:
                load_bus(spec)
            except (ParameterError, OSError) as exc:
                raise IterationError(f"specimen model {spec}: {exc}") from None
        put("specimen", spec)
        if self.safety is None:
            put("safety", PlaySafety())
        elif not isinstance(self.safety, PlaySafety):
            raise IterationError(f"safety must be a PlaySafety, got {type(self.safety).__name__}")

    @classmethod
    def from_options(cls, settings: "IterationSettings | None" = None, **options: Any) -> "IterationSettings":
        """``settings`` as given, or built from the keyword options that are not None (the
        dataclass defaults for the others); giving both is refused."""
        given = {k: v for k, v in options.items() if v is not None}
        if settings is None:
            return cls(**given)
        if not isinstance(settings, cls):
            raise IterationError(f"settings must be IterationSettings, got {type(settings).__name__}")
        if given:
            raise IterationError(f"give settings or the options {', '.join(sorted(given))}, not both")
        return settings

    def weight_array(self) -> np.ndarray:
        """The weights as a float array, one per channel."""
        return np.array(self.weights, float)
