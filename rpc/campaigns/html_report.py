"""A run's report in the browser (``rpc report``): one self-contained HTML file that works offline.

The numbers come from run files (HDF5 ``iteration_run``, :func:`rpc.io.read_run`); the page
draws them with a small script of its own on canvases (no network, no library, no CDN: the
script, the style and the data are inline).  One section per run file:

- the verdict at the top (converged or not, on which drive, the worst channel, each channel's
  error on the result's drive and where it is largest, in time and in frequency);
- the error of every drive for every criterion (rms, PSD, peak, pseudo-damage ratio, TRAC;
  and the acceptance per criterion and the last to hold when the records carry them);
- per channel the target against the response of each drive in time (zoomable), in the
  control band as the error is measured, and their PSDs (log-log, Welch as the metrics);
- the pseudo-damage ratio per channel and drive (bars) and the rainflow range exceedance of
  the target and of the result;
- the drive at rest at both ends (:func:`rpc.iteration._taper.at_rest` for every drive the
  file keeps; the first and last second of the final drive);
- the prediction beside the measurement (the law's predicted rms error against the measured
  one; the pre-play predicted, played and target peak and rms).

A folder (``rpc compare -o DIR``) gives one section per run file in it, and its
``results.json`` as a table at the top.  The time traces are embedded as 16-bit integers with
one scale per trace (base64), at the record's rate when they fit the report's budget
(:data:`MAX_TRACE_VALUES`), else as a min/max envelope; see docs/report.md.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from plant.errors import InputError

from .. import __version__
from .._json import jsonable, round_sig

__all__ = ["ReportError", "write_html_report", "html_report", "run_section", "report_inputs",
           "MAX_TRACE_VALUES", "MAX_VALUES_PER_TRACE"]

#: Time-trace values (16-bit) embedded in one report at most, all traces together: 1.2 M values
#: are 2.4 MB, 3.2 MB in base64.  A 20 s run (22 528 samples a trace with its 1 s lead-in and
#: lead-out) with 6 drives and 4 channels has 32 traces (target, 6 responses and the final drive's
#: four corners), 0.72 M values: all at the record's rate.  Beyond the budget each trace is a
#: min/max envelope (two values per bucket of samples).
MAX_TRACE_VALUES = 1_200_000
#: and per trace at most (a 10-minute record becomes an envelope of 32 768 buckets, 18 ms each)
MAX_VALUES_PER_TRACE = 2 ** 16
#: a trace is never cut to fewer values than this, whatever the number of traces
MIN_VALUES_PER_TRACE = 4096
#: the seconds of the final drive shown at each end (the at-rest zoom)
END_ZOOM_S = 1.0
#: the window (s) of the moving rms that says where in time a channel's error is largest
WORST_WINDOW_S = 1.0
#: rainflow exceedance curves keep at most this many points
EXCEEDANCE_POINTS = 160


class ReportError(InputError):
    """A report's input is not a run file or a folder of run files, or its output exists."""


# --- numbers for the page ------------------------------------------------------------------------
def _num(v: Any, sig: int = 5) -> Any:
    """A JSON number rounded to ``sig`` significant digits (None for NaN, inf or None)."""
    return round_sig(v, sig)


def _nums(a: Any, sig: int = 5) -> list:
    return [round_sig(v, sig) for v in np.asarray(a, float).ravel()]


def _jsonable(obj: Any) -> Any:
    """Plain JSON values (:func:`rpc._json.jsonable`), floats to 5 significant digits."""
    return jsonable(obj, sig=5)


def _trace(x: np.ndarray, fs: float, cap: int, t0: float = 0.0) -> dict[str, Any]:
    """One time trace for the page: ``x`` (n,) at ``fs`` Hz from ``t0`` s, as 16-bit integers
    times ``s`` (base64 ``b``, little-endian), every sample (``dt`` = 1/fs) when n <= ``cap``,
    else the min and max of each bucket of samples in turn (``env``; ``dt`` half a bucket)."""
    x = np.asarray(x, float)
    n = x.size
    if n <= cap:
        vals, dt, env = x, 1.0 / fs, False
    else:
        b = int(math.ceil(n / (cap // 2)))
        m = int(math.ceil(n / b))
        xp = np.pad(x, (0, m * b - n), mode="edge").reshape(m, b)
        vals = np.empty(2 * m)
        vals[0::2], vals[1::2] = xp.min(axis=1), xp.max(axis=1)
        dt, env = b / fs / 2.0, True
    peak = float(np.max(np.abs(vals))) if vals.size else 0.0
    scale = peak / 32767.0 if peak > 0 else 1.0
    q = np.round(vals / scale).astype("<i2")
    return {"t0": _num(t0, 9), "dt": _num(dt, 12), "env": env, "s": float(f"{scale:.7g}"),
            "b": base64.b64encode(q.tobytes()).decode("ascii")}


def _exceedance(x: np.ndarray) -> dict[str, list]:
    """Rainflow range exceedance of ``x``: cycles (cumulative count) with a range at least
    ``range`` (:func:`rpc.fatigue.rainflow_cycles`), at most :data:`EXCEEDANCE_POINTS` points."""
    from ..fatigue import rainflow_cycles

    cyc = rainflow_cycles(x)
    if cyc.shape[0] == 0:
        return {"count": [], "range": []}
    order = np.argsort(-cyc[:, 0])
    rng, cum = cyc[order, 0], np.cumsum(cyc[order, 1])
    if rng.size > EXCEEDANCE_POINTS:
        idx = np.unique(np.round(np.geomspace(1, rng.size, EXCEEDANCE_POINTS)).astype(int) - 1)
        rng, cum = rng[idx], cum[idx]
    return {"count": _nums(cum, 4), "range": _nums(rng, 4)}


def _worst_time(e: np.ndarray, fs: float, t0: float) -> tuple[float, float]:
    """The centre (s, from ``t0``) of the :data:`WORST_WINDOW_S` window where the error ``e`` (n,)
    has its largest moving rms, and that rms."""
    w = max(1, min(e.size, int(round(WORST_WINDOW_S * fs))))
    c = np.concatenate([[0.0], np.cumsum(e * e)])
    ms = (c[w:] - c[:-w]) / w
    j = int(np.argmax(ms))
    return t0 + (j + w / 2) / fs, float(np.sqrt(ms[j]))


class _Played:
    """The record of each drive played of a run file (``response_NNN``, ``drive_NNN``), read one
    array at a time when asked (a 10-minute run keeps 20 MB a drive: never all in memory)."""

    def __init__(self, path: str | os.PathLike, names: Sequence[str]) -> None:
        from ..iteration._state import is_played

        self.path = path
        self.resp: dict[int, str] = {}
        self.drive: dict[int, str] = {}
        for name in names:
            if is_played(name):
                kind, k = name.rsplit("_", 1)
                (self.resp if kind == "response" else self.drive)[int(k)] = name

    def read(self, name: str) -> np.ndarray:
        import h5py

        with h5py.File(self.path, "r") as f:     # validated by read_run just before
            return np.asarray(f["arrays"][name][()], float)


def _result_iteration(history: list, method: str) -> int | None:
    from ..iteration._records import IterationRecord
    from ..iteration._step import result_iteration

    try:
        recs = [IterationRecord.from_dict(h) for h in history]
    except (KeyError, TypeError):
        return history[-1].get("iteration") if history else None
    return result_iteration(recs, method) if recs else None


def run_section(path: str | os.PathLike, budget: int = MAX_TRACE_VALUES,
                n_traces_total: int | None = None) -> dict[str, Any]:
    """The data of one run file's section of the report (JSON-able; see the module doc).

    ``budget`` time-trace values shared by ``n_traces_total`` traces (this file's when None)."""
    from ..io import read_run
    from ..iteration._metrics import _welch
    from ..iteration._taper import at_rest, band_record, limit_to_lines

    # no array of the state is needed; the record of each drive is read one array at a time
    run = read_run(path, skip_arrays=lambda name: True)
    meta, sigs = run.meta, run.signals
    settings = dict(meta.get("settings") or {})
    history = list(meta.get("history") or [])
    if "target" not in sigs:
        raise ReportError(f"{path}: a run file without its target")
    target = sigs["target"]
    chans = list(settings.get("channels") or target.names)
    chans = [c for c in chans if c in target.names] or list(target.names)
    target = target.select(chans)
    units = list(target.units)
    fs = float(settings.get("fs") or target.fs)
    if abs(target.fs - fs) > 1e-9 * fs:
        from plant.signals import resample_history

        target = resample_history(target, fs)
    n_test = target.n_samples
    taper_s = float(settings.get("taper_s") or 0.0)
    pad = int(round(taper_s * fs))
    n_span = n_test + 2 * pad
    played = _Played(path, run.skipped)
    final_resp = sigs.get("response_final")
    final_drive = sigs.get("drive_final")
    n = int(settings.get("n_samples") or (final_resp.n_samples if final_resp is not None else n_span))
    n = max(n, n_span)
    band = tuple(settings.get("band_hz") or (0.5, 50.0))
    # the target as the run measured against it (rpc.iteration._taper.band_record)
    _, _, _, inb, _, yt_band = band_record(target.data, fs, band, pad, n)
    method = str(settings.get("method") or "")
    best = _result_iteration(history, method)
    resp: dict[int, Any] = dict(played.resp)
    if not resp and final_resp is not None and best is not None:
        # a run file of before the record of each drive: the result's responses only
        resp = {int(best): final_resp.select(chans).data}
    iters = sorted(resp)
    # the target, each drive's responses, the result's error (embedded when the traces are
    # envelopes: a difference of envelopes is no error), the final drive
    n_traces = len(chans) * (2 + len(iters)) + (4 if final_drive is not None else 0)
    total = n_traces if n_traces_total is None else n_traces_total
    cap = int(min(MAX_VALUES_PER_TRACE, max(MIN_VALUES_PER_TRACE, budget // max(1, total))))
    test = slice(pad, pad + n_test)

    def fit(y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, float)
        if y.shape[1] < n:
            y = np.hstack([y, np.repeat(y[:, -1:], n - y.shape[1], axis=1)])
        return y[:, :n]

    fw, pt = _welch(yt_band[:, test], fs)
    fm = (fw >= band[0]) & (fw <= band[1])
    psd = {"f": _nums(fw[fm], 5), "target": [_nums(p[fm], 4) for p in pt], "drives": {}}
    time = {"fs": fs, "window_s": [pad / fs, (pad + n_test) / fs], "span_s": n_span / fs,
            "envelope": n_span > cap,
            "target": [_trace(yt_band[j, :n_span], fs, cap) for j in range(len(chans))], "drives": {}}
    # the result's drive (or the last kept) is shown first: where each channel's error is largest
    shown = best if best in resp else (iters[-1] if iters else None)
    kept = None
    for k in iters:                       # one drive's record in memory at a time
        y = limit_to_lines(fit(played.read(resp[k]) if isinstance(resp[k], str) else resp[k]), inb, n)
        psd["drives"][str(k)] = [_nums(p[fm], 4) for p in _welch(y[:, test], fs)[1]]
        time["drives"][str(k)] = [_trace(y[j, :n_span], fs, cap) for j in range(len(chans))]
        if k == shown:
            kept = y
    where = {}
    if kept is not None and time["envelope"]:
        time["error"] = [_trace(kept[j, :n_span] - yt_band[j, :n_span], fs, cap) for j in range(len(chans))]
    if kept is not None:
        e = kept[:, test] - yt_band[:, test]
        _, pe = _welch(kept[:, test], fs)
        for j, c in enumerate(chans):
            t_w, rms_w = _worst_time(e[j], fs, pad / fs)
            dpsd = np.abs(pe[j][fm] - pt[j][fm])
            where[c] = {"t_s": _num(t_w), "rms": _num(rms_w), "f_hz": _num(fw[fm][int(np.argmax(dpsd))])
                        if dpsd.size else None}
    rainflow = {}
    if kept is not None:
        rainflow = {c: {"target": _exceedance(yt_band[j, test]), "result": _exceedance(kept[j, test])}
                    for j, c in enumerate(chans)}
    rest: dict[str, Any] = {"per_drive": {}}
    for k, name in sorted(played.drive.items()):
        r = at_rest(played.read(name), fs)
        rest["per_drive"][str(k)] = {"ok": r["ok"], "position_m": _nums(r["position_m"]),
                                     "velocity_mps": _nums(r["velocity_mps"]),
                                     "acceleration_mps2": _nums(r["acceleration_mps2"])}
    if final_drive is not None:
        from plant.channels import CORNERS

        d = final_drive.data
        r = at_rest(d, final_drive.fs)
        dfs = final_drive.fs
        m = max(2, min(d.shape[1], int(round(END_ZOOM_S * dfs))))
        end = min(d.shape[1], n_span)
        rest["final"] = {"ok": r["ok"], "over": r["over"], "limits": _jsonable(r["limits"]),
                         "position_m": _nums(r["position_m"]), "velocity_mps": _nums(r["velocity_mps"]),
                         "acceleration_mps2": _nums(r["acceleration_mps2"]), "corners": list(CORNERS),
                         "names": list(final_drive.names), "fs": dfs,
                         "whole": [_trace(row[:end], dfs, cap) for row in d],
                         "first": [_trace(row[:m], dfs, m + 1) for row in d],
                         "last": [_trace(row[end - m:end], dfs, m + 1, t0=(end - m) / dfs) for row in d]}
    records = []
    for h in history:
        rec = {k: _jsonable(h.get(k)) for k in ("iteration", "error_pct", "psd_error_pct", "peak_error_pct",
                                                 "damage_ratio", "trac", "max_error_pct", "mean_error_pct",
                                                 "accepted", "predicted_error_pct", "preplay", "acceptance",
                                                 "model_next", "step")}
        records.append(rec)
    tsig = sigs["target"]
    vehicle = meta.get("vehicle") or {}
    trec = (tsig.meta or {}).get("target") or {}      # rpc.targets.target_record
    sha = str((settings.get("inputs") or {}).get("target_sha256") or "")
    if trec.get("source"):
        target_name = Path(trec["source"]).name
    else:
        target_name = f"SHA-256 {sha[:12]}..." if sha else None
    about = [str(trec["kind"])] if trec.get("kind") else []
    if isinstance(trec.get("speed_kmh"), (int, float)):
        about.append(f"{trec['speed_kmh']:.0f} km/h")
    if about:
        target_name = f"{target_name} ({', '.join(about)})"
    head = {"file": Path(path).name, "path": str(path), "rig": meta.get("rig"),
            "controller": settings.get("controller"), "method": method,
            "vehicle": vehicle.get("name") if isinstance(vehicle, dict) else str(vehicle),
            "vehicle_title": vehicle.get("title") if isinstance(vehicle, dict) else None,
            "target": target_name or None, "target_s": n_test / fs,
            "converged": bool(meta.get("converged")), "done": bool(meta.get("done")),
            "message": meta.get("message") or "", "limits_ok": meta.get("limits_ok", True),
            "aborted": _jsonable(meta.get("aborted")), "tol_pct": settings.get("tol_pct"),
            "band_hz": list(band), "taper_s": taper_s, "max_iter": None,
            "drives_played": len(history), "result": best, "shown": shown,
            "last_to_hold": _jsonable(meta.get("last_to_hold")), "held_from": _jsonable(meta.get("held_from")),
            "records_kept": bool(played.resp)}
    return _jsonable({"head": head, "channels": chans, "units": units, "iterations": iters,
                      "records": records, "time": time, "psd": psd, "where": where,
                      "rainflow": rainflow, "rest": rest, "cap": cap})


# --- the inputs and the page ----------------------------------------------------------------------
def report_inputs(path: str | os.PathLike) -> tuple[list[Path], Path | None]:
    """The run files a report is made of and the ``results.json`` beside them: ``path`` a run
    file, or a folder (every run file in it, by name; its ``results.json`` if present)."""
    from ..io import check

    p = Path(path)
    if not p.exists():
        raise ReportError(f"{p}: no such file or folder")
    if p.is_dir():
        runs = []
        for q in sorted(p.glob("*.h5")):
            try:
                if check(q) == "iteration_run":
                    runs.append(q)
            except (ValueError, OSError):
                continue
        if not runs:
            raise ReportError(f"{p}: no run file (HDF5 iteration_run) in the folder")
        res = p / "results.json"
        return runs, res if res.is_file() else None
    try:
        kind = check(p)
    except (ValueError, OSError) as exc:
        raise ReportError(f"{p}: not a run file ({exc})") from None
    if kind != "iteration_run":
        raise ReportError(f"{p}: a {kind} file, not a run file (rpc iterate -o RUN.h5)")
    return [p], None


def _count_traces(paths: Sequence[Path]) -> int:
    """The time traces the report of ``paths`` embeds (for the budget), from the files' layout."""
    import h5py

    from ..iteration._state import is_played

    total = 0
    for p in paths:
        with h5py.File(p, "r") as f:
            names = list(f["arrays"].keys())
            n_resp = sum(1 for k in names if is_played(k) and k.startswith("response_"))
            sig = f["signals"]
            n_ch = sig["target"]["data"].shape[0] if "target" in sig else 4
            if n_resp == 0 and "response_final" in sig:
                n_resp = 1
            total += n_ch * (2 + n_resp) + (4 if "drive_final" in sig else 0)
    return total


def _results_table(path: Path) -> list[dict[str, Any]]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ReportError(f"{path}: cannot read ({exc})") from None
    rows = []
    for r in data.get("results", []) if isinstance(data, dict) else []:
        if isinstance(r, dict):
            rows.append({k: _jsonable(r.get(k)) for k in ("controller", "speed", "method", "iterations_played",
                                                           "iterations_to_5pct", "iterations_to_2pct",
                                                           "final_error_pct", "contraction", "run_file")})
    return rows


def html_report(paths: Sequence[str | os.PathLike], results: str | os.PathLike | None = None,
                title: str | None = None) -> str:
    """The report page (HTML text) of the run files ``paths`` (and a compare's ``results.json``)."""
    from ._html_assets import CSS, SCRIPT

    paths = [Path(p) for p in paths]
    total = _count_traces(paths)
    sections = [run_section(p, MAX_TRACE_VALUES, total) for p in paths]
    data = {"version": __version__, "runs": sections,
            "results": _results_table(Path(results)) if results is not None else None}
    text = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    title = title or ("rpc report: " + (paths[0].name if len(paths) == 1 else paths[0].parent.name or "runs"))
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{html.escape(title)}</title><style>{CSS}</style></head>\n<body>"
            f"<header><h1>{html.escape(title)}</h1><div id=\"status\">loading</div></header>"
            f"<main id=\"main\"></main>"
            f"<noscript>This report draws its plots with JavaScript; enable it to see them.</noscript>\n"
            f"<script type=\"application/json\" id=\"rpc-data\">{text}</script>\n"
            f"<script>{SCRIPT}</script></body></html>\n")


def write_html_report(source: str | os.PathLike | Sequence[str | os.PathLike], output: str | os.PathLike, *,
                      force: bool = False, title: str | None = None) -> Path:
    """Write the report in the browser of a run file, or of every run file in a folder (and
    its ``results.json``), as one self-contained HTML file (see the module doc, docs/report.md).

    Parameters
    ----------
    source : path or sequence of paths
        A run file (``rpc iterate -o RUN.h5``), a folder of them (``rpc compare -o DIR``:
        :func:`report_inputs`), or a list of run files.
    output : path
        The HTML file, written atomically.
    force : bool, keyword-only
        Replace an existing ``output``.
    title : str, optional, keyword-only
        The page's title (default from the source's name).

    Returns
    -------
    pathlib.Path
        ``output``.

    Raises
    ------
    ReportError
        A source that is no run file, a folder without one, an output that is a run file.
    rpc.io.OutputExistsError
        ``output`` exists and ``force`` is False.

    Examples
    --------
    >>> from rpc import write_html_report
    >>> write_html_report("run.h5", "run.html")                  # doctest: +SKIP
    PosixPath('run.html')
    """
    from ..io._atomic import atomic_output

    if isinstance(source, (str, os.PathLike)):
        paths, results = report_inputs(source)
    else:
        paths, results = [Path(p) for p in source], None
        for p in paths:
            report_inputs(p)
    out = Path(output)
    if any(out.resolve() == p.resolve() for p in paths):
        raise ReportError(f"{out}: the output is one of the run files")
    page = html_report(paths, results, title)
    with atomic_output(out, force=force) as tmp:
        Path(tmp).write_text(page, encoding="utf-8")
    return out
