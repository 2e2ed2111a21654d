"""Levels of the realistic rig's imperfections a study crosses (``[[imperfections]]``, issue 16).

Each imperfection of ``data/realistic.toml`` at three levels: ``zero`` (switched off), ``nominal``
(the file as shipped) and ``high`` (a worse rig of the same class).  A level is a set of
:meth:`plant.imperfections.RigImperfections.replace` changes; :func:`apply_levels` applies a
point's levels to the file's imperfections.  The ``high`` values are assumptions stated here:

- ``sensor_noise``: every noise level (LVDT, pressure, accelerometer) x 5 (``noise_scale``);
  quantisation stays.  zero: ``noise_scale = 0``.
- ``delay``: 3 control samples (0.6 ms at 5 kHz: a slower controller or a fieldbus in the loop).
  zero: no delay.
- ``valve`` (valve dynamics the NLC does not model): the spool at 70 Hz, below the 80-140 Hz
  datasheet class (a worn or larger valve).  zero: the static valve of the paper's Eq 10.
- ``nlc_model``: the nameplate errors of ``[nlc_model]`` x 2.5 (bulk modulus +25 %, friction
  -75 %, ...).  zero: the NLC knows the plant's actuator (at the reference temperature).
- ``oil``: warm-up 10 x faster (0.2 K/s: the 30 -> 50 degC rise within the ~100 s a point plays;
  a cold start without the warm-up run).  zero: the oil stays at its reference temperature.
"""

from __future__ import annotations

from typing import Any, Mapping

from plant.imperfections import RigImperfections

__all__ = ["IMPERFECTIONS", "LEVELS", "level_changes", "apply_levels", "HIGH"]

IMPERFECTIONS = ("sensor_noise", "delay", "valve", "nlc_model", "oil")
LEVELS = ("zero", "nominal", "high")

#: the ``high`` level's numbers (see the module doc)
HIGH = {"noise_scale": 5.0, "delay_samples": 3, "spool_natural_frequency": 70.0, "nlc_model_error_factor": 2.5,
        "warmup_rate": 0.2}


def level_changes(name: str, level: str, imp: RigImperfections) -> dict[str, Any]:
    """The :meth:`RigImperfections.replace` changes of imperfection ``name`` at ``level``."""
    if level == "nominal":
        return {}
    zero = level == "zero"
    if name == "sensor_noise":
        return {"noise_scale": 0.0 if zero else HIGH["noise_scale"] * imp.noise_scale}
    if name == "delay":
        return {"delay": False} if zero else {"delay": True, "delay_samples": HIGH["delay_samples"]}
    if name == "valve":
        return {"spool": False} if zero else {"spool": True,
                                              "spool_natural_frequency": HIGH["spool_natural_frequency"]}
    if name == "nlc_model":
        if zero:
            return {"nlc_model": False}
        k = HIGH["nlc_model_error_factor"]
        return {"nlc_model": True, "nlc_model_errors": tuple((n, e * k) for n, e in imp.nlc_model_errors)}
    if name == "oil":
        return {"oil": False} if zero else {"oil": True, "warmup_rate": HIGH["warmup_rate"]}
    raise KeyError(name)


def apply_levels(imp: RigImperfections, levels: Mapping[str, str]) -> RigImperfections:
    """``imp`` with every imperfection of ``levels`` (name -> level) set."""
    changes: dict[str, Any] = {}
    for name, level in levels.items():
        changes.update(level_changes(name, level, imp))
    return imp.replace(**changes) if changes else imp
