"""What a run file was made from, and the check that a resume continues the same run.

Every run file records, in its settings, an ``inputs`` object: the SHA-256 of the target the
iteration works on (its samples at 1024 Hz, names and rate), of the FRF it started from (its
lines, H and channel names), and of the rig (controller, its gains, the bus and actuator
parameter files by their SHA-256, half stroke and rated current).  ``--resume`` refuses, with one
line, a target, FRF, rig or setting that differs from the recorded one; and a run that has
nothing left to do is returned as it is, the file untouched.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ._settings import IterationError

__all__ = ["input_fingerprint", "frf_sha256", "check_resume", "check_resume_settings",
           "nothing_to_resume", "RESUME_KEYS"]

# the settings a resumed run must share with the saved one (max_iter may grow)
RESUME_KEYS = ("method", "controller", "gain", "tol_pct", "band_hz", "channels", "weights",
               "taper_s", "n_samples", "fs", "limits", "half_stroke_m", "rated_current_a", "specimen",
               "accept")
# run files written before the taper had none, before the physical model none; a run without
# acceptance criteria (or before them) records no "accept"
_RESUME_DEFAULTS = {"taper_s": 0.0, "specimen": None, "accept": None}


def _sha(*parts: Any) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            a = np.ascontiguousarray(p)
            h.update(str(a.dtype).encode() + str(a.shape).encode())
            h.update(a.tobytes())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
        h.update(b"\0")
    return h.hexdigest()


def _canon(obj: Any, depth: int = 0) -> Any:
    """A deterministic, JSON-able view of numbers, text and arrays in ``obj`` (others dropped)."""
    if isinstance(obj, (bool, int, float, str)) or obj is None:
        return obj
    if isinstance(obj, np.ndarray):
        return np.asarray(obj, float).round(12).tolist() if obj.dtype.kind in "biuf" else None
    if isinstance(obj, (list, tuple)):
        return [_canon(v, depth + 1) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): _canon(v, depth + 1) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if depth < 2 and hasattr(obj, "__dict__"):
        return {k: _canon(v, depth + 1) for k, v in sorted(vars(obj).items())
                if not k.startswith("_")}
    return None


def frf_sha256(frf: Any) -> str | None:
    """SHA-256 of an FRF's lines, values and channel names (None for no FRF)."""
    if frf is None or not all(hasattr(frf, a) for a in ("freq", "H", "input_names", "output_names")):
        return None               # not an FRF: refused later, by name (record_frf)
    return _sha(np.asarray(frf.freq, float), np.asarray(frf.H, complex), list(frf.input_names),
                list(frf.output_names))


def _rig_sha256(rig: Any, controller: str, half_stroke: float, rated_current: float) -> str:
    parts: dict[str, Any] = {"controller": controller, "half_stroke_m": float(half_stroke),
                             "rated_current_a": float(rated_current)}
    if rig is not None:
        for name in ("bus", "actuator", "nlc_model"):
            p = getattr(rig, name, None)
            if p is not None:
                parts[name] = {"name": getattr(p, "name", ""),
                               "sha256": getattr(p, "source_hash", "")}
        parts["gains"] = _canon(getattr(rig, "controller", None))
        parts["substeps"] = getattr(rig, "substeps", None)
        imp = getattr(rig, "imperfections", None)
        if imp is not None:          # the realistic rig (the ideal rig's fingerprint is unchanged)
            parts["imperfections"] = {"sha256": imp.source_hash, "summary": _canon(imp.summary()),
                                      "seed": getattr(rig, "seed", None)}
    return _sha(parts)


def input_fingerprint(target: Any, frf: Any, rig: Any, controller: str, half_stroke: float,
                      rated_current: float) -> dict[str, Any]:
    """The ``inputs`` record of a run file (see the module doc)."""
    return {"target_sha256": _sha(np.asarray(target.data, float), list(target.names), float(target.fs)),
            "frf_sha256": frf_sha256(frf),
            "rig_sha256": _rig_sha256(rig, controller, half_stroke, rated_current)}


def check_resume_settings(saved: Mapping[str, Any], current: Mapping[str, Any],
                          path: str | Path | None) -> None:
    """Refuse to continue the run file ``path`` whose settings (:data:`RESUME_KEYS`) differ from
    this run's; the one check the simulated and the external loop share."""
    for key in RESUME_KEYS:
        a, b = saved.get(key, _RESUME_DEFAULTS.get(key)), current.get(key)
        if key in ("weights", "limits", "band_hz", "accept") and a is not None and b is not None:
            same = json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
        else:
            same = a == b
        if not same:
            hint = " (give the same --taper)" if key in ("taper_s", "n_samples") else ""
            if key == "accept":       # the criteria as --accept reads them
                a, b = (None if v is None else v.get("spec") for v in (a, b))
                hint = " (give the same --accept)"
            raise IterationError(f"cannot resume {path}: it was made with {key}={a!r}, this run has "
                                 f"{b!r}{hint}; use the same options, or start a new run (another -o, "
                                 f"or --force)")


def check_resume(saved: Mapping[str, Any], current: Mapping[str, Any], path: str | Path | None) -> None:
    """Refuse to resume ``path`` with settings or inputs (target, FRF, rig) other than those it
    was made from."""
    check_resume_settings(saved, current, path)
    where = f"cannot resume {path}"
    rec, cur = saved.get("inputs"), current.get("inputs") or {}
    if not isinstance(rec, Mapping):
        raise IterationError(f"{where}: the file records no fingerprint of its target, FRF and rig "
                             f"(written by an older rpc); start a new run (--force)")
    labels = {"target_sha256": "target", "frf_sha256": "FRF", "rig_sha256": "rig"}
    for key, label in labels.items():
        if key == "frf_sha256" and cur.get(key) is None:
            continue                        # no FRF given: the saved run's own is used
        if rec.get(key) != cur.get(key):
            raise IterationError(f"{where}: it was made from another {label} (SHA-256 "
                                 f"{str(rec.get(key))[:12]}..., this one {str(cur.get(key))[:12]}...); "
                                 f"give the same {label}, or start a new run (another -o, or --force)")


def nothing_to_resume(st: Mapping[str, Any], k_done: int, max_iter: int) -> str | None:
    """Why a saved run has nothing left to do (converged, stopped at a limit, or ``max_iter``
    drives already played), or None."""
    if not st.get("done") or st.get("aborted"):    # an aborted drive is played again
        return None
    if st.get("converged"):
        return f"nothing left to do: the run converged after iteration {k_done}; the file is unchanged"
    if not st.get("limits_ok", True):
        return f"nothing left to do: the run stopped at a limit after iteration {k_done}; the file is unchanged"
    if k_done >= max_iter:
        return (f"nothing left to do: {k_done} iteration(s) played, --max-iter {max_iter}; raise "
                f"--max-iter to continue (the file is unchanged)")
    return None
