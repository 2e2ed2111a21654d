"""The numbers of the two iteration laws and their models, in one object, each with its reason.

Every value the laws and their models use is a field of the frozen :class:`LawSettings`; the
shipped values, each with the reason it has this value and, where one was made, the measurement
behind it (the commit that measured it, on which rig and target), are the data file
``data/law.toml`` (:func:`load_law_settings`).  The laws and the models take one
``LawSettings`` (default :data:`DEFAULT`); nothing else defines one of these numbers.

Two conventions hold for every model:

* **Pooling.**  An *estimate* made from one record (a factor per line fitted to the played pairs)
  pools a fixed number of lines each side of each line (``pool_half_width``: one record gives one
  sample per line, so the estimate's variance is set by how many lines it pools, not by the
  frequency).  A *smoother* of something that varies with frequency (the FRF's scatter, the
  model's miss) averages over a window relative to the line's frequency (``*_rel_width`` x f:
  the widths of the rig's resonances scale with their frequency).
* **Shrinkage.**  A factor fitted per line is drawn towards its prior (1, or 0 for the grey-box's
  even term) by a prior energy of ``shrink`` x the band's mean pooled energy of its regressor
  (:func:`rpc.iteration.models.prior_energy`): where the drive or the response holds no energy
  the prior wins, elsewhere the data.  The shrink values differ per model because what they
  guard differs (see their reasons).

Examples
--------
>>> from rpc.iteration import LawSettings
>>> s = LawSettings.shipped()
>>> s.improved_step_max, s.backoff
(1.0, 0.5)
>>> s.reason("drift_margin").startswith("An error up to")
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from plant.parameters import ParameterError, data_dir, read_toml

__all__ = ["LawSettings", "DEFAULT", "DIVISION_FLOOR", "load_law_settings"]

#: A denominator is never below this: a guard against 0/0 only (every ratio it guards has a
#: numerator that is zero whenever the denominator is, so any positive number far below the data's
#: scale gives the same results).
DIVISION_FLOOR = 1e-300

LAW_FILE = "law.toml"


@dataclass(frozen=True)
class LawSettings:
    """The laws' and the models' numbers (see the module's doc); the reason of each is
    :meth:`reason` (from ``data/law.toml``).

    Attributes
    ----------
    classic_tikhonov, improved_tikhonov : float
        lambda / sigma_max of each law's regularised inverse per line.
    improved_step_max, step_growth, backoff, drift_margin : float
        The improved law's step control and acceptance; ``limit_retreats`` (int) the halvings of
        a step over a limit.
    pool_half_width, greybox_sweeps, greybox_newton_sweeps : int
        The grey-box's pooling and sweeps; ``greybox_shrink``, ``miss_rel_width`` (float).
    specimen_rate, fit_diff_step, fit_x_scale, log_bound, plate_shrink, output_shrink,
    specimen_fallback, specimen_trust : float
        The physical model; ``fit_first_nfev``, ``fit_nfev``, ``fit_pairs``, ``specimen_sweeps``,
        ``max_specimen_samples``, ``servo_fit_nfev`` (int).
    smooth_rel_width, smooth_rel_std : float
        The improved law's smoothing of the identified FRF.
    saturation_fraction, limit_slack : float
        How a played drive's valve current and force are read against their limits.
    reasons : mapping
        Field name -> its reason (not compared).
    """

    classic_tikhonov: float
    improved_tikhonov: float
    improved_step_max: float
    step_growth: float
    backoff: float
    drift_margin: float
    limit_retreats: int
    pool_half_width: int
    greybox_shrink: float
    greybox_sweeps: int
    greybox_newton_sweeps: int
    miss_rel_width: float
    specimen_rate: float
    fit_first_nfev: int
    fit_nfev: int
    fit_pairs: int
    fit_diff_step: float
    fit_x_scale: float
    log_bound: float
    plate_shrink: float
    output_shrink: float
    specimen_sweeps: int
    specimen_fallback: float
    specimen_trust: float
    max_specimen_samples: int
    servo_fit_nfev: int
    smooth_rel_width: float
    smooth_rel_std: float
    saturation_fraction: float
    limit_slack: float
    reasons: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "reasons":
                continue
            v = getattr(self, f.name)
            kind = int if f.type == "int" else float
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 \
                    or (kind is int and v != int(v)):
                raise ParameterError(f"law setting {f.name}={v!r} must be a finite, non-negative "
                                     f"{'whole number' if kind is int else 'number'}")
            object.__setattr__(self, f.name, kind(v))

    @classmethod
    def shipped(cls) -> "LawSettings":
        """The shipped settings (``data/law.toml``)."""
        return DEFAULT

    def reason(self, name: str) -> str:
        """Why the field ``name`` has its shipped value."""
        if name not in self.reasons:
            raise KeyError(name)
        return self.reasons[name]

    def with_values(self, **values: Any) -> "LawSettings":
        """These settings with some values changed (a study of the law; the reasons stay the
        shipped values' reasons)."""
        return replace(self, **values)

    def describe(self) -> list[str]:
        """One line per field: ``name = value: reason``."""
        return [f"{f.name} = {getattr(self, f.name)!r}: {self.reasons.get(f.name, '')}"
                for f in fields(self) if f.name != "reasons"]


def load_law_settings(path: str | Path | None = None) -> LawSettings:
    """The settings in ``path`` (default ``data/law.toml``): one table per field with ``value``
    and ``reason``; a missing or unknown field, or a table without its reason, is refused."""
    path = Path(path) if path is not None else data_dir() / LAW_FILE
    raw = read_toml(path, ParameterError, "no such law settings file")   # a device, > 4 MB: refused
    names = [f.name for f in fields(LawSettings) if f.name != "reasons"]
    unknown, missing = sorted(set(raw) - set(names)), [n for n in names if n not in raw]
    if unknown or missing:
        raise ParameterError(f"{path}: " + "; ".join(
            ([f"unknown setting(s) {', '.join(unknown)}"] if unknown else [])
            + ([f"missing setting(s) {', '.join(missing)}"] if missing else [])))
    bad = [n for n in names if not isinstance(raw[n], dict) or set(raw[n]) != {"value", "reason"}
           or not str(raw[n]["reason"]).strip()]
    if bad:
        raise ParameterError(f"{path}: each setting needs exactly a value and a reason: {', '.join(bad)}")
    return LawSettings(**{n: raw[n]["value"] for n in names},
                       reasons={n: str(raw[n]["reason"]) for n in names})


#: The settings every law uses unless given others (``data/law.toml``).
DEFAULT = load_law_settings()
