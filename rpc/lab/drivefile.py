"""The drive file as a product: the final drive written as a time history (RPC III ``.drv`` /
``.rsp``, HDF5 or CSV by suffix) with its limits and at-rest check in the file's metadata.

One writer for ``rpc iterate --drive FILE`` and the external loop's ``drive_final.drv``.  The
check (:func:`rpc.iteration.check_drive`: peaks against the limits, the first and last sample
at rest) is stored as

- HDF5: the signal group's ``meta_json`` key ``drive_check`` (a JSON object);
- RPC III: header keys ``RPCTK_DRIVE_CHECK_*`` (``LIMITS_OK``, ``AT_REST``, ``PEAK_POS_M``,
  ``PEAK_VEL_MPS``, ``PEAK_ACC_MPS2``, ``END_POS_M``, ``END_VEL_MPS``, ``END_ACC_MPS2``, ``TAPER_S``,
  ``ERROR_WINDOW_S``; per-corner values comma-separated, FL, FR, RR, RL);
- CSV: a comment line ``# drive_check: {JSON}``.

:func:`read_drive_check` reads it back from any of the three.  For a lab's controller the
external loop also writes beside each drive a sidecar ``drive_NNN.safety.json``
(:func:`safety_record`: the abort levels and the predicted response peaks) and the same figures
in the drive's RPC III header (:func:`safety_header`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from plant.signals import TimeHistory

__all__ = ["drive_check_record", "write_drive_file", "read_drive_check", "safety_record",
           "safety_header", "write_safety_sidecar"]

_P = "RPCTK_DRIVE_CHECK_"


def drive_check_record(drive: TimeHistory, half_stroke: float, limits: Mapping[str, float] | None = None,
                       **extra: Any) -> dict[str, Any]:
    """The metadata written with a drive: its check (peaks, limits, at rest) and ``extra``."""
    from ..iteration import check_drive

    chk = check_drive(drive.data, drive.fs, half_stroke, limits)
    rest = chk["at_rest"]
    peaks_ok = not [m for m in chk["over"] if not m.startswith("not at rest")]
    return {"limits_ok": bool(peaks_ok), "at_rest": bool(rest["ok"]), "ok": bool(chk["ok"]),
            "over": chk["over"], "peak_position_m": chk["peak_position_m"],
            "peak_velocity_mps": chk["peak_velocity_mps"],
            "peak_acceleration_mps2": chk["peak_acceleration_mps2"], "limits": chk["limits"],
            "end_position_m": rest["position_m"], "end_velocity_mps": rest["velocity_mps"],
            "end_acceleration_mps2": rest["acceleration_mps2"], "at_rest_limits": rest["limits"],
            **extra}


def _csv4(v) -> str:
    return ",".join(f"{float(x):.6g}" for x in v)


def write_drive_file(path, drive: TimeHistory, check: Mapping[str, Any], *, force: bool = False) -> Path:
    """Write ``drive`` to ``path`` (format by suffix) with ``check`` (:func:`drive_check_record`)
    in its metadata."""
    from ..io import write_timehistory_any
    from ..io.csv import write_csv
    from ..io.formats import format_of

    fmt = format_of(path)
    if fmt == "rpc3":
        header = {f"{_P}LIMITS_OK": str(bool(check["limits_ok"])).upper(),
                  f"{_P}AT_REST": str(bool(check["at_rest"])).upper(),
                  f"{_P}PEAK_POS_M": _csv4(check["peak_position_m"]),
                  f"{_P}PEAK_VEL_MPS": _csv4(check["peak_velocity_mps"]),
                  f"{_P}PEAK_ACC_MPS2": _csv4(check["peak_acceleration_mps2"]),
                  f"{_P}END_POS_M": _csv4(check["end_position_m"]),
                  f"{_P}END_VEL_MPS": _csv4(check["end_velocity_mps"]),
                  f"{_P}END_ACC_MPS2": _csv4(check["end_acceleration_mps2"])}
        if check.get("taper_s") is not None:
            header[f"{_P}TAPER_S"] = f"{float(check['taper_s']):g}"
        if check.get("error_window_s") is not None:
            header[f"{_P}ERROR_WINDOW_S"] = _csv4(check["error_window_s"])
        return Path(write_timehistory_any(path, drive, force=force, extra_header=header))
    if fmt == "csv":
        return Path(write_csv(path, drive, force=force,
                              comments=["drive_check: " + json.dumps(dict(check), separators=(",", ":"))]))
    return Path(write_timehistory_any(path, drive.with_meta(drive_check=dict(check)), force=force))


def read_drive_check(path) -> dict[str, Any]:
    """The drive check stored by :func:`write_drive_file` (RPC III: the header keys as a dict of
    floats/bools/lists; {} when the file has none)."""
    from ..io import read_timehistory_any
    from ..io.csv import read_csv_comments
    from ..io.formats import format_of

    fmt = format_of(path)
    if fmt == "csv":
        for line in read_csv_comments(path):
            if line.startswith("drive_check:"):
                return json.loads(line.split(":", 1)[1])
        return {}
    th = read_timehistory_any(path)
    if fmt != "rpc3":
        return dict(th.meta.get("drive_check", {}))
    hdr = th.meta.get("rpc3_header", {})
    keys = {"LIMITS_OK": "limits_ok", "AT_REST": "at_rest", "PEAK_POS_M": "peak_position_m",
            "PEAK_VEL_MPS": "peak_velocity_mps", "PEAK_ACC_MPS2": "peak_acceleration_mps2",
            "END_POS_M": "end_position_m", "END_VEL_MPS": "end_velocity_mps",
            "END_ACC_MPS2": "end_acceleration_mps2", "TAPER_S": "taper_s",
            "ERROR_WINDOW_S": "error_window_s"}
    out: dict[str, Any] = {}
    for k, name in keys.items():
        v = hdr.get(_P + k)
        if v is None:
            continue
        if v in ("TRUE", "FALSE"):
            out[name] = v == "TRUE"
        elif name == "taper_s":
            out[name] = float(v)
        else:
            out[name] = [float(x) for x in v.split(",")]
    return out


def safety_record(preplay: Mapping[str, Any] | None, levels: Any, *, iteration: int,
                  drive_file: str, units: Mapping[str, str]) -> dict[str, Any]:
    """What a lab's controller needs to watch a drive: the abort levels
    (:class:`innerloop.AbortLevels`, SI units: ``units`` channel -> unit) and the predicted
    response peaks and rms beside the target's (:func:`rpc.iteration._preplay.predict`)."""
    return {"format": "rpc-toolkit drive safety", "version": 1, "drive_file": drive_file,
            "iteration": int(iteration), "units": dict(units),
            "abort_levels": None if levels is None else levels.to_dict(),
            "preplay": None if preplay is None else dict(preplay)}


def safety_header(record: Mapping[str, Any], sidecar: str) -> dict[str, str]:
    """RPC III header entries of :func:`safety_record`: ``RPCTK_SAFETY`` (the sidecar's name),
    ``RPCTK_ABORT_<CHANNEL>`` (level, SI unit; RPC III keys are upper case), ``RPCTK_ABORT_SERVO_M`` (FL, FR, RR, RL) and
    ``RPCTK_PREDPK_<CHANNEL>`` (predicted peak)."""
    hdr = {"RPCTK_SAFETY": sidecar[:96]}
    lv = record.get("abort_levels") or {}
    for ch, v in (lv.get("responses") or {}).items():
        hdr[f"RPCTK_ABORT_{ch}".upper()[:32]] = f"{float(v):.6g}"
    if lv.get("servo_error_m") is not None:
        hdr["RPCTK_ABORT_SERVO_M"] = _csv4(lv["servo_error_m"])
    for ch, v in ((record.get("preplay") or {}).get("predicted_peak") or {}).items():
        hdr[f"RPCTK_PREDPK_{ch}".upper()[:32]] = f"{float(v):.6g}"
    return hdr


def write_safety_sidecar(path, record: Mapping[str, Any], *, force: bool = False) -> Path:
    """Write :func:`safety_record` as JSON to ``path`` (atomically)."""
    from ..io._atomic import atomic_output

    with atomic_output(path, force=force) as tmp:
        tmp.write_text(json.dumps(dict(record), indent=2))
    return Path(path)
