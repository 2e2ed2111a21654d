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

:func:`read_drive_check` reads it back from any of the three.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from plant.signals import TimeHistory

__all__ = ["drive_check_record", "write_drive_file", "read_drive_check"]

_P = "RPCTK_DRIVE_CHECK_"


def drive_check_record(drive: TimeHistory, half_stroke: float, limits: Mapping[str, float] | None = None,
                       **extra: Any) -> dict[str, Any]:
    """The metadata written with a drive: its check (peaks, limits, at rest) and ``extra``."""
    from .iteration import check_drive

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
    from .io import write_timehistory_any
    from .io.csv import write_csv
    from .io.formats import format_of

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
    from .io import read_timehistory_any
    from .io.csv import read_csv_comments
    from .io.formats import format_of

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
