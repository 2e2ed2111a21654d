"""Parameter studies of the inner loop against the outer loop (``rpc study``, issue 7).

A study file (TOML, :func:`load_study`) lists a grid: inner controllers and their gains, vehicle
variants (body mass, damping), roads (IRI, seed, length), speeds and model mismatch (valve spool
dynamics, parameter errors in the NLC's model).  Every grid point is an independent task
(:func:`run_point`): make the road target with that vehicle, play the road's wheel inputs on the
rig to measure the inner loop's tracking error (Euclidean load-plate error per actuator, as
:meth:`innerloop.RigResult.tracking_error` and the paper's Table 1), identify the rig
and iterate it (:func:`rpc.campaigns.pipeline.run_point`, the pipeline ``rpc compare`` runs too: multisine
BLA, its nonlinear distortion level, then the drive iteration) and take the outer loop's figures
from the same place (:func:`rpc.campaigns.pipeline.outer_loop_figures`: iterations to 5 % and 2 %,
contraction, error floor, the returned drive's error).

:func:`run_study` runs the points on a Dask cluster (``dask.distributed``; a local cluster on
this machine's cores by default, or an existing scheduler) and streams each finished point into
one results table (``DIR/results.h5``, rewritten atomically after every point), keyed by a hash
of the point's parameters; a restarted study skips the points already in the table.
:mod:`rpc.campaigns.study._report` draws the figures and writes ``report.md``.  See docs/study.md.
"""

from __future__ import annotations

import hashlib
import itertools
import contextlib
import json
import math
import os
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from plant.channels import CORNERS
from plant.imperfections import DEFAULT_RIG, RIG_NAMES
from plant.units import IN_PER_MILE_PER_M_PER_KM

from ...iteration import IterationError, IterationSettings

from ..._json import jsonable
from ._findings import drive_limit_name, feasibility
from plant.errors import ToolkitError, one_line

__all__ = ["StudyError", "StudySpec", "StudyResult", "load_study", "parse_study", "run_point",
           "run_study", "read_results", "point_key", "RESULTS_FILE", "RESULTS_KIND"]

RESULTS_FILE = "results.h5"
RESULTS_KIND = "study_results"
RESULTS_VERSION = 1
MAX_POINTS = 2000

Progress = Callable[[str], None]


class StudyError(ToolkitError, ValueError):
    """A study file or option is malformed or holds an impossible value."""


# -- the study file ---------------------------------------------------------------------------
_STUDY_KEYS = {"name", "rig", "method", "gain", "max_iter", "floor_tol_pct", "band_hz", "speeds",
               "road_length", "ident_realisations", "ident_period_s", "ident_seed"}
_CONTROLLER_KEYS = {"pid": {"type", "kp_scale", "kdp_scale"}, "nlc": {"type", "poles", "pole_scale"}}
_VEHICLE_KEYS = {"mass", "damping", "damper_nonlinearity", "spring_nonlinearity"}
_ROAD_KEYS = {"iri", "seed", "length", "profile", "start"}
_MISMATCH_KEYS = {"spool_dynamics", "nlc_model"}
_AXES = ("controller", "vehicle", "road", "mismatch", "imperfections")
_TOP_KEYS = {"study", "block", *_AXES}
_BLOCK_KEYS = {"name", "speeds", *_AXES}

DEFAULTS: dict[str, Any] = {"rig": DEFAULT_RIG, "method": "classic", "gain": 0.5, "max_iter": 8, "floor_tol_pct": 0.5,
                            "band_hz": [0.5, 50.0], "speeds": ["55mph"], "road_length": "200m",
                            "ident_realisations": 4, "ident_period_s": 4.0, "ident_seed": 0}


@dataclass(frozen=True)
class StudySpec:
    """A parsed study: its settings and the grid points (JSON-ready dicts, in grid order)."""

    name: str
    settings: dict[str, Any]
    points: list[dict[str, Any]]
    source: str = ""

    @property
    def keys(self) -> list[str]:
        return [p["key"] for p in self.points]


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _where(src: str, table: str) -> str:
    return f"{src}: [{table}]" if src else f"[{table}]"


def _check_keys(src: str, table: str, got: dict, allowed: set[str]) -> None:
    if not isinstance(got, dict):
        raise StudyError(f"{_where(src, table)} must be a table")
    unknown = sorted(set(got) - allowed)
    if unknown:
        raise StudyError(f"{_where(src, table)} unknown key(s) {unknown}; known: {sorted(allowed)}")


def _num_list(src: str, table: str, key: str, v: Any, *, check: Callable[[float], bool], what: str
              ) -> list[float]:
    vals = v if isinstance(v, list) else [v]
    if not vals or not all(_is_num(x) and check(float(x)) for x in vals):
        raise StudyError(f"{_where(src, table)} {key} = {v!r}: {what}")
    if len(set(map(float, vals))) != len(vals):
        raise StudyError(f"{_where(src, table)} {key} = {v!r}: values repeat")
    return [float(x) for x in vals]


def point_key(point: dict[str, Any]) -> str:
    """Stable key of a grid point: SHA-256 (16 hex digits) of its parameters and of the settings
    that change its result (canonical JSON, sorted keys)."""
    body = {k: v for k, v in point.items() if k not in ("key", "label", "blocks")}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def load_study(path: str | os.PathLike) -> StudySpec:
    """Read and check a study file (TOML); raises :class:`StudyError` with one line."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise StudyError(f"{path}: no such study file") from None
    except IsADirectoryError:
        raise StudyError(f"{path}: is a directory, not a study file") from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise StudyError(f"{path}: not a text file") from None
    return parse_study(raw, source=str(path), default_name=p.stem)


def parse_study(raw: dict[str, Any], *, source: str = "", default_name: str = "study") -> StudySpec:
    """Check a study given as a dict (the TOML's content) and expand its grid; see docs/study.md."""
    from plant.units import parse_length

    src = source
    unknown = sorted(set(raw) - _TOP_KEYS)
    if unknown:
        raise StudyError(f"{src or 'study'}: unknown section(s) {unknown}; known: {sorted(_TOP_KEYS)}")
    st = raw.get("study", {})
    _check_keys(src, "study", st, _STUDY_KEYS)
    s = dict(DEFAULTS, **st)
    name = str(s.get("name", default_name)).strip() or default_name
    # the file's types here; the values through the iteration's own checks (IterationSettings),
    # one key at a time so that the message names the key; then the study's own bounds
    if s["rig"] not in RIG_NAMES:
        raise StudyError(f"{_where(src, 'study')} rig = {s['rig']!r}: choose {' or '.join(map(repr, RIG_NAMES))}")
    if not isinstance(s["method"], str):
        raise StudyError(f"{_where(src, 'study')} method = {s['method']!r}: choose 'classic' or 'improved'")
    if not _is_num(s["gain"]):
        raise StudyError(f"{_where(src, 'study')} gain = {s['gain']!r}: must be a number in (0, 2)")
    if not (isinstance(s["max_iter"], int) and not isinstance(s["max_iter"], bool)):
        raise StudyError(f"{_where(src, 'study')} max_iter = {s['max_iter']!r}: must be an integer in [1, 50]")
    if not _is_num(s["floor_tol_pct"]):
        raise StudyError(f"{_where(src, 'study')} floor_tol_pct = {s['floor_tol_pct']!r}: must be in (0, 100) %")
    b = s["band_hz"]
    if not (isinstance(b, list) and len(b) == 2 and all(_is_num(x) for x in b)):
        raise StudyError(f"{_where(src, 'study')} band_hz = {b!r}: need [low, high] Hz with 0 < low < high < 512")
    for key, arg, value in (("method", "method", s["method"]), ("gain", "gain", s["gain"]),
                             ("max_iter", "max_iter", s["max_iter"]),
                             ("floor_tol_pct", "tol_pct", s["floor_tol_pct"]),
                             ("band_hz", "band", tuple(b))):
        try:
            IterationSettings(**{arg: value})
        except IterationError as exc:
            raise StudyError(f"{_where(src, 'study')} {key} = {value!r}: {exc}") from None
    if s["max_iter"] > 50:
        raise StudyError(f"{_where(src, 'study')} max_iter = {s['max_iter']!r}: must be an integer in [1, 50]")
    if s["floor_tol_pct"] >= 100:
        raise StudyError(f"{_where(src, 'study')} floor_tol_pct = {s['floor_tol_pct']!r}: must be in (0, 100) %")
    r = s["ident_realisations"]
    if not (isinstance(r, int) and not isinstance(r, bool) and 2 <= r <= 32):
        raise StudyError(f"{_where(src, 'study')} ident_realisations = {r!r}: must be an integer in [2, 32] "
                         "(the BLA's distortion needs at least two)")
    per = s["ident_period_s"]
    if not (_is_num(per) and 1.0 / b[0] <= per <= 64):
        raise StudyError(f"{_where(src, 'study')} ident_period_s = {per!r}: must be in [1/low band edge = "
                         f"{1.0 / b[0]:g}, 64] s")
    if not (isinstance(s["ident_seed"], int) and not isinstance(s["ident_seed"], bool) and s["ident_seed"] >= 0):
        raise StudyError(f"{_where(src, 'study')} ident_seed = {s['ident_seed']!r}: must be an integer >= 0")
    speeds = _parse_speeds(src, "study", s["speeds"])
    try:
        default_length = parse_length(str(s["road_length"]))
    except ValueError as exc:
        raise StudyError(f"{_where(src, 'study')} road_length = {s['road_length']!r}: {exc}") from None
    settings = {"rig": s["rig"], "method": s["method"], "gain": float(s["gain"]), "max_iter": int(s["max_iter"]),
                "floor_tol_pct": float(s["floor_tol_pct"]), "band_hz": [float(b[0]), float(b[1])],
                "ident_realisations": int(r), "ident_period_s": float(per), "ident_seed": int(s["ident_seed"])}

    def tables(key: str, within: dict[str, Any] | None = None, where: str = "") -> list[dict[str, Any]]:
        v = (within if within is not None else raw).get(key)
        if v is None:
            return []
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise StudyError(f"{src or 'study'}: {where}{key} must be an array of tables ([[{key}]])")
        return v

    blocks = tables("block")
    if not blocks:
        points = _block_points(src, "", lambda k: tables(k), speeds, settings, s, default_length)
    else:
        points, seen = [], {}
        for i, blk in enumerate(blocks):
            _check_keys(src, f"block {i + 1}", blk, _BLOCK_KEYS)
            bname = str(blk.get("name", f"block {i + 1}"))

            def get(k: str, blk=blk, bname=bname) -> list[dict[str, Any]]:
                return tables(k, blk, f"[[block]] {bname!r}: ") if k in blk else tables(k)

            bspeeds = _parse_speeds(src, f"block {bname}", blk["speeds"]) if "speeds" in blk else speeds
            for pt in _block_points(src, f"block {bname!r}: ", get, bspeeds, settings, s, default_length):
                if pt["key"] in seen:          # the same point in two blocks: run once, listed in both
                    seen[pt["key"]]["blocks"].append(bname)
                    continue
                pt["blocks"] = [bname]
                seen[pt["key"]] = pt
                points.append(pt)
    if not points:
        raise StudyError(f"{src or 'study'}: the grid is empty")
    if len(points) > MAX_POINTS:
        raise StudyError(f"{src or 'study'}: {len(points)} grid points; at most {MAX_POINTS}")
    return StudySpec(name=name, settings=settings, points=points, source=src)


def _parse_speeds(src: str, table: str, raw_speeds: Any) -> list[tuple[str, float]]:
    from plant.units import parse_speed

    speeds_in = raw_speeds if isinstance(raw_speeds, list) else [raw_speeds]
    speeds: list[tuple[str, float]] = []
    for sp in speeds_in:
        try:
            speeds.append((str(sp).replace(" ", ""), parse_speed(str(sp))))
        except ValueError as exc:
            raise StudyError(f"{_where(src, table)} speeds: {sp!r}: {exc}") from None
    if not speeds or len({v for _, v in speeds}) != len(speeds):
        raise StudyError(f"{_where(src, table)} speeds = {speeds_in!r}: need at least one, no repeats")
    return speeds


def _profile_path(name: str) -> Path:
    """A road profile named in a study: a bare file name is one of the toolkit's own
    (``data/roads/``, installed with the package); anything else is a path."""
    from plant.parameters import data_dir

    if os.sep not in name and "/" not in name:
        return data_dir() / "roads" / name
    return Path(name).expanduser().resolve()


def _block_points(src: str, where: str, tables: Callable[[str], list[dict[str, Any]]],
                  speeds: list[tuple[str, float]], settings: dict[str, Any], s: dict[str, Any],
                  default_length: float) -> list[dict[str, Any]]:
    """The product grid of one block (or of the whole file without blocks), checked."""
    from plant.parameters import ACTUATOR_MODEL_FACTORS, ParameterError, default_actuator, default_bus, \
        scaled_actuator, scaled_bus
    from plant.units import check_road_iri, parse_iri, parse_length

    from ..._guard import check_sim_seconds
    from ._levels import IMPERFECTIONS, LEVELS

    # controllers and their gain points
    ctrl_points: list[dict[str, Any]] = []
    ctrls = tables("controller")
    if not ctrls:
        raise StudyError(f"{src or 'study'}: {where}no [[controller]] given")
    for c in ctrls:
        kind = c.get("type")
        if kind not in _CONTROLLER_KEYS:
            raise StudyError(f"{_where(src, 'controller')} type = {kind!r}: choose 'nlc' or 'pid'")
        _check_keys(src, f"controller {kind}", c, _CONTROLLER_KEYS[kind])
        if kind == "pid":
            kps = _num_list(src, "controller pid", "kp_scale", c.get("kp_scale", [1.0]),
                            check=lambda x: 0 < x <= 20, what="factors in (0, 20]")
            kdps = _num_list(src, "controller pid", "kdp_scale", c.get("kdp_scale", [1.0]),
                             check=lambda x: 0 <= x <= 20, what="factors in [0, 20]")
            ctrl_points += [{"type": "pid", "kp_scale": a, "kdp_scale": d} for a in kps for d in kdps]
        else:
            if "poles" in c:
                poles = _num_list(src, "controller nlc", "poles", c["poles"],
                                  check=lambda x: -5000 <= x < 0, what="poles in [-5000, 0) rad/s")
                ctrl_points += [{"type": "nlc", "poles": [p] * 4} for p in poles]
            elif "pole_scale" in c:     # factors on the rig's own tuning (front/rear ratio kept)
                from innerloop import rig_controller

                base = list(rig_controller("nlc", s["rig"]).poles)
                scales = _num_list(src, "controller nlc", "pole_scale", c["pole_scale"],
                                   check=lambda x: 0 < x <= 5, what="factors in (0, 5]")
                ctrl_points += [{"type": "nlc", "poles": [p * k for p in base]} for k in scales]
            else:       # the rig's own tuning: the paper's poles, or those designed for the realistic rig
                from innerloop import rig_controller

                ctrl_points.append({"type": "nlc", "poles": list(rig_controller("nlc", s["rig"]).poles)})
            if "poles" in c and "pole_scale" in c:
                raise StudyError(f"{_where(src, 'controller nlc')} give poles or pole_scale, not both")
    # vehicles
    vehicles = []
    for v in tables("vehicle") or [{}]:
        _check_keys(src, "vehicle", v, _VEHICLE_KEYS)
        veh = {"mass": v.get("mass", 1.0), "damping": v.get("damping", 1.0)}
        extra = {k: v[k] for k in ("damper_nonlinearity", "spring_nonlinearity") if k in v and v[k] != 1.0}
        try:
            scaled_bus(default_bus(), mass=veh["mass"], damping=veh["damping"], **extra)
        except ParameterError as exc:
            raise StudyError(f"{_where(src, 'vehicle')} {exc}") from None
        vehicles.append({k: float(x) for k, x in {**veh, **extra}.items()})
    # roads
    roads = []
    for rd in tables("road") or [{}]:
        _check_keys(src, "road", rd, _ROAD_KEYS)
        if "profile" in rd and ("iri" in rd or "seed" in rd):
            raise StudyError(f"{_where(src, 'road')} a measured profile has its own roughness: give profile or "
                             "iri/seed, not both")
        try:
            length = parse_length(str(rd["length"])) if "length" in rd else default_length
            if length < 50.0:
                raise StudyError(f"{_where(src, 'road')} length {length:g} m: at least 50 m")
            if "profile" in rd:
                roads.append(_profile_road(src, rd, length))
                continue
            iri = parse_iri(str(rd.get("iri", "170in/mi")))
        except ValueError as exc:
            if isinstance(exc, StudyError):
                raise
            raise StudyError(f"{_where(src, 'road')} {exc}") from None
        seed = rd.get("seed")
        if seed is not None and not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
            raise StudyError(f"{_where(src, 'road')} seed = {seed!r}: must be an integer >= 0")
        roads.append({"iri_m_per_km": float(iri), "seed": seed, "length_m": float(length)})
    for rd in roads:
        for lab, v in speeds:
            if rd["length_m"] / v < 2.5:
                raise StudyError(f"{src or 'study'}: a {rd['length_m']:g} m road at {lab} lasts "
                                 f"{rd['length_m'] / v:.2f} s; the iteration needs at least 2.5 s")
            try:          # refused here, before any worker starts (not lost point by point)
                check_road_iri(rd["iri_m_per_km"], "road iri")
                check_sim_seconds(rd["length_m"] / v, f"a {rd['length_m']:g} m road at {lab}",
                                  "shorten road_length", factor=3.0)
            except ValueError as exc:
                raise StudyError(f"{src or 'study'}: {exc}") from None
    # imperfection levels of the realistic rig
    imperf = []
    for im in tables("imperfections") or [{}]:
        _check_keys(src, "imperfections", im, set(IMPERFECTIONS))
        for k, lv in im.items():
            if lv not in LEVELS:
                raise StudyError(f"{_where(src, 'imperfections')} {k} = {lv!r}: choose {', '.join(LEVELS)}")
        lv = {k: im[k] for k in IMPERFECTIONS if im.get(k, "nominal") != "nominal"}
        if lv and settings["rig"] != "realistic":
            raise StudyError(f"{_where(src, 'imperfections')} levels need rig = \"realistic\" in [study]")
        imperf.append(lv)
    # model mismatch
    mismatches = []
    for mm in tables("mismatch") or [{}]:
        _check_keys(src, "mismatch", mm, _MISMATCH_KEYS)
        spool = mm.get("spool_dynamics", False)
        if not isinstance(spool, bool):
            raise StudyError(f"{_where(src, 'mismatch')} spool_dynamics = {spool!r}: must be true or false")
        model = mm.get("nlc_model", {})
        if not isinstance(model, dict):
            raise StudyError(f"{_where(src, 'mismatch')} nlc_model must be a table of factors, e.g. "
                             "{ bulk_modulus = 0.8 }")
        bad = sorted(set(model) - set(ACTUATOR_MODEL_FACTORS))
        if bad:
            raise StudyError(f"{_where(src, 'mismatch')} nlc_model unknown key(s) {bad}; known: "
                             f"{sorted(ACTUATOR_MODEL_FACTORS)}")
        try:
            scaled_actuator(default_actuator(), **model)
        except ParameterError as exc:
            raise StudyError(f"{_where(src, 'mismatch')} nlc_model: {exc}") from None
        mismatches.append({"spool_dynamics": spool, "nlc_model": {k: float(x) for k, x in sorted(model.items())}})

    points: list[dict[str, Any]] = []
    pid_seen: dict[str, bool] = {}
    for cp, veh, rd, (lab, v), mm, lv in itertools.product(ctrl_points, vehicles, roads, speeds, mismatches,
                                                           imperf):
        if cp["type"] == "pid" and mm["nlc_model"]:
            continue      # NLC model errors do not apply to PID points
        if cp["type"] == "pid":
            # nor do the NLC model's levels: the PID point without them, once
            stripped = "nlc_model" in lv
            lv = {k: x for k, x in lv.items() if k != "nlc_model"}
            tag = json.dumps([cp, veh, rd, v, mm, lv], sort_keys=True)
            if tag in pid_seen and (stripped or pid_seen[tag]):
                continue
            pid_seen[tag] = pid_seen.get(tag, False) or stripped
        pt = {"controller": dict(cp), "vehicle": dict(veh), "road": dict(rd), "speed_mps": float(v),
              "speed_label": lab, "mismatch": {"spool_dynamics": mm["spool_dynamics"],
                                               "nlc_model": dict(mm["nlc_model"])},
              "settings": dict(settings)}
        if lv:            # only when set: the keys of points without levels stay those of before
            pt["imperfections"] = dict(lv)
        pt["key"] = point_key(pt)
        pt["label"] = point_label(pt)
        points.append(pt)
    keys = [p["key"] for p in points]
    if len(set(keys)) != len(keys):
        dup = next(p["label"] for p in points if keys.count(p["key"]) > 1)
        raise StudyError(f"{src or 'study'}: {where}grid point {dup!r} appears more than once")
    return points


def _profile_road(src: str, rd: dict[str, Any], length: float) -> dict[str, Any]:
    """A ``[[road]]`` with ``profile``: the measured profile's segment from ``start`` (m from the
    profile's first sample) of ``length``, its IRI (mean of the tracks) and the file's SHA-256."""
    from plant.parameters import file_hash
    from plant.units import parse_length

    from ...io.profile import read_profile

    name = rd["profile"]
    if not isinstance(name, str) or not name.strip():
        raise StudyError(f"{_where(src, 'road')} profile = {name!r}: a profile file name or path")
    path = _profile_path(name.strip())
    if not path.is_file():
        raise StudyError(f"{_where(src, 'road')} profile = {name!r}: no such profile file ({path})")
    start = parse_length(str(rd.get("start", "0m")))
    try:
        prof = read_profile(path)
        seg = prof.segment(prof.start_m + start, prof.start_m + start + length)
    except ValueError as exc:
        raise StudyError(f"{_where(src, 'road')} profile {name!r}: {one_line(exc)}") from None
    if seg.length_m < 0.98 * length:
        raise StudyError(f"{_where(src, 'road')} profile {name!r}: {prof.length_m:g} m long, no {length:g} m "
                         f"from {start:g} m")
    iri = seg.iri_tracks()
    return {"profile": name.strip(), "profile_sha256": file_hash(path), "start_m": float(start),
            "length_m": float(length), "iri_m_per_km": float(np.mean(list(iri.values()))), "seed": None}


def point_label(p: dict[str, Any]) -> str:
    """Short human label of a grid point (``"pid Kp x0.5, 55mph"``)."""
    c = p["controller"]
    if c["type"] == "pid":
        parts = [f"PID Kp x{c['kp_scale']:g}" + (f" Kdp x{c['kdp_scale']:g}" if c["kdp_scale"] != 1 else "")]
    else:
        poles = c["poles"]
        parts = ["NLC " + (f"{poles[0]:g}" if len(set(poles)) == 1 else "/".join(f"{x:g}" for x in poles))]
    v = p["vehicle"]
    if v["mass"] != 1:
        parts.append(f"mass x{v['mass']:g}")
    if v["damping"] != 1:
        parts.append(f"damping x{v['damping']:g}")
    if v.get("damper_nonlinearity", 1.0) != 1:
        parts.append(f"dampers NL {v['damper_nonlinearity']:g}")
    if v.get("spring_nonlinearity", 1.0) != 1:
        parts.append(f"springs NL {v['spring_nonlinearity']:g}")
    r = p["road"]
    if r.get("profile"):
        parts.append(f"profile {Path(r['profile']).stem} {r['start_m']:g}-{r['start_m'] + r['length_m']:g}m "
                     f"(IRI {r['iri_m_per_km'] * IN_PER_MILE_PER_M_PER_KM:.0f}in/mi)")
    else:
        parts.append(f"IRI {r['iri_m_per_km'] * IN_PER_MILE_PER_M_PER_KM:.0f}in/mi" + (f" seed {r['seed']}" if r["seed"] is not None else ""))
    parts.append(p["speed_label"])
    m = p["mismatch"]
    if m["spool_dynamics"]:
        parts.append("valve dynamics")
    if m["nlc_model"]:
        parts.append("model " + " ".join(f"{k} x{x:g}" for k, x in m["nlc_model"].items()))
    for k, lv in p.get("imperfections", {}).items():
        parts.append(f"{k.replace('_', ' ')} {lv}")
    return ", ".join(parts)


# -- one grid point -------------------------------------------------------------------------
def build_rig(point: dict[str, Any]):
    """The :class:`innerloop.Rig` of a grid point: the study's rig (``settings["rig"]``; points
    written before it existed ran the ideal rig), controller and gains, vehicle variant, valve
    dynamics, NLC model errors.

    On the realistic rig the PID's K_dp is read as the rig reads it ([pid] kdp_unit), its spool is
    always on (``spool_dynamics`` changes nothing), and the NLC believes the [nlc_model] actuator
    unless the point's ``nlc_model`` factors say otherwise (relative to the plant's actuator)."""
    from innerloop import NLC, PID, Rig, realistic_rig
    from plant.imperfections import default_imperfections
    from plant.parameters import default_actuator, default_bus, default_rig_settings, scaled_actuator, \
        scaled_bus

    from ._levels import apply_levels

    rig = point["settings"].get("rig", "ideal")
    imp = default_imperfections() if rig == "realistic" else None
    if imp is not None and point.get("imperfections"):
        imp = apply_levels(imp, point["imperfections"])
    c = point["controller"]
    if c["type"] == "pid":
        s = default_rig_settings()
        kdp_read = imp.pid_kdp_factor if imp is not None else 1.0
        ctrl = PID(kp=tuple(x * c["kp_scale"] for x in s.pid_kp),
                   kdp=tuple(x * c["kdp_scale"] * kdp_read for x in s.pid_kdp), ki=s.pid_ki, kd=s.pid_kd)
    else:
        ctrl = NLC(tuple(c["poles"]))
    bus = scaled_bus(default_bus(), **point["vehicle"])
    act = default_actuator()
    if point["mismatch"]["spool_dynamics"] and imp is None:
        act = act.replace(spool_dynamics=True)
    model = None
    if c["type"] == "nlc" and point["mismatch"]["nlc_model"]:
        # the NLC's model errors are relative to the plant's own actuator (spool not modelled)
        model = scaled_actuator(act, **point["mismatch"]["nlc_model"])
    if imp is not None:
        kwargs = {"nlc_model": model} if model is not None else {}
        return realistic_rig(ctrl, imperfections=imp, bus=bus, actuator=act, **kwargs)
    return Rig(ctrl, bus=bus, actuator=act, nlc_model=model)


def run_point(point: dict[str, Any]) -> dict[str, Any]:
    """Run one grid point: target, road tracking, identification, iteration; one result row.

    Deterministic (seeded road, seeded multisine): the same point gives the same numbers in any
    process.  A point whose rig leaves its envelope or whose identification fails is a finished
    point with ``status = "failed"`` and the reason in ``message`` (it is not retried).
    """
    from innerloop import RigLimitError
    from plant.equilibrium import EquilibriumError
    from plant.on_road import RoadSimulationError

    from ..pipeline import PointError, run_point as run_pipeline
    from ...targets import make_road_target

    t0 = time.perf_counter()
    st = point["settings"]
    row: dict[str, Any] = {"key": point["key"], "label": point["label"], "point": {
        k: v for k, v in point.items() if k not in ("key", "label")}, "status": "ok", "message": "",
        "controller": point["controller"]["type"], "worker_pid": os.getpid()}
    row.update({"tracking_error_mm": None, "tracking_error_max_mm": None, "distortion_db": None,
                "distortion_db_max": None, "iterations_to_5pct": None, "iterations_to_2pct": None,
                "contraction": None, "floor_pct": None, "floor_iteration": None, "stalled": None,
                "worst_error_pct": [], "final_error_pct": None, "limits_ok": None,
                "max_current_ma": None, "first_error_pct": None, "limit": None, "failed_stage": None,
                **{k: None for k in QUALITY_COLUMNS}, "drive_vs_road_pct": None,
                "drive_vs_road_inner_pct": None})
    stage = "rig"
    try:
        rig = build_rig(point)
        stage = "road target"
        rd = point["road"]      # the target is the road response of the rig's own vehicle variant
        if rd.get("profile"):
            target = make_road_target(speed_mps=point["speed_mps"], profile=_read_profile_road(rd),
                                      bus=rig.bus)
        else:
            target = make_road_target(speed_mps=point["speed_mps"], iri_m_per_km=rd["iri_m_per_km"],
                                      seed=rd["seed"], length_m=rd["length_m"], bus=rig.bus)
        stage = "road tracking"
        road_run = rig.simulate(target.wheel_inputs)
        te = road_run.tracking_error() * 1e3
        row["tracking_error_mm"] = {c: float(x) for c, x in zip(CORNERS, te)}
        row["tracking_error_max_mm"] = float(te.max())
        stage = "identification and iteration"
        settings = IterationSettings(method=st["method"], gain=st["gain"], tol_pct=st["floor_tol_pct"],
                                     max_iter=st["max_iter"], band=tuple(st["band_hz"]))
        pt = run_pipeline(target, rig, settings, methods=(settings.method,),
                          identification={"duration": st["ident_period_s"],
                                          "n_realisations": st["ident_realisations"],
                                          "seed": st["ident_seed"]}, keep_pairs=True)
        dist = pt.identification.distortion_db()
        row["distortion_db"] = dist
        vals = [v for v in dist.values() if v is not None]
        row["distortion_db_max"] = max(vals) if vals else None
        run = pt.runs[0]
        res, m = run.result, run.figures
        for k in ("iterations_to_5pct", "iterations_to_2pct", "contraction", "floor_pct", "floor_iteration",
                  "stalled", "worst_error_pct", "contraction_per_iteration", "iterations_played",
                  "final_error_pct", "max_current_ma"):
            row[k] = m.get(k)
        row["limits_ok"] = res.limits_ok
        row["message"] = res.message
        worst = row.get("worst_error_pct") or []
        row["first_error_pct"] = worst[0] if worst else None
        row.update(_quality_columns(pt, run, settings))
        if not res.limits_ok:
            row["status"] = "stopped"
            row["limit"] = drive_limit_name(res.message)
    except PointError as exc:
        row["status"] = "failed"
        row["message"] = str(exc)
        row["failed_stage"] = exc.stage
        row["limit"] = _rig_limit_name(exc.cause)
    except (RigLimitError, EquilibriumError, RoadSimulationError) as exc:
        row["status"] = "failed"
        row["message"] = f"{stage}: {one_line(exc)}"
        row["failed_stage"] = stage
        row["limit"] = _rig_limit_name(exc)
    row["feasibility"] = feasibility(row)
    row["run_time_s"] = time.perf_counter() - t0
    return jsonable(row)



#: FRF-quality and contraction columns of a row (rpc.campaigns.frf_quality), None where they could not be had
QUALITY_COLUMNS = ("coherence_min", "condition_median", "condition_max", "coupling_median", "coupling_max",
                   "rho_weighted", "rho_max", "predicted_contraction", "model_error", "drift")


def _read_profile_road(rd: dict[str, Any]):
    """The measured profile segment of a ``[[road]]`` with ``profile`` (the file checked against
    the SHA-256 the study recorded: a worker with another file refuses the point)."""
    from plant.parameters import file_hash

    from ...io.profile import read_profile

    path = _profile_path(rd["profile"])
    if file_hash(path) != rd["profile_sha256"]:
        raise StudyError(f"{path}: not the profile the study was made with (SHA-256 differs)")
    prof = read_profile(path)
    return prof.segment(prof.start_m + rd["start_m"], prof.start_m + rd["start_m"] + rd["length_m"])


def _quality_columns(pt: Any, run: Any, settings: IterationSettings) -> dict[str, Any]:
    """FRF quality of the identified FRF, the played FRF's contraction prediction, model error and
    drift (:mod:`rpc.campaigns.frf_quality`), the drive's distance from the road (worst corner, % of the
    road's band rms; whole record and 1 s in from the ends)."""
    from ..frf_quality import frf_quality, predict_from_frf
    from ...iteration._settings import response_channels

    chans = response_channels(settings.channels)
    band = tuple(settings.band)
    out: dict[str, Any] = dict(frf_quality(pt.identification.frf, band, chans))
    if run.pairs is not None and len(run.pairs) >= 2:
        try:
            pr = predict_from_frf(run.pairs, pt.identification.frf, chans, settings.gain, band)
        except ToolkitError as exc:      # the point's counts stand; the prediction is missing
            out["prediction_note"] = one_line(exc)
        else:
            out.update({k: pr[k] for k in ("rho_weighted", "rho_max", "predicted_contraction", "model_error",
                                           "drift")})
    for key, dvr in (("drive_vs_road_pct", run.drive_vs_road), ("drive_vs_road_inner_pct", run.drive_vs_road_inner)):
        out[key] = None if dvr is None else float(max(dvr["rms_diff_pct"].values()))
    return out


def _rig_limit_name(exc: BaseException | None) -> str | None:
    """The envelope a failed run left (innerloop.RigLimitError's kind: cavitation, pressure, ...)."""
    from innerloop import RigLimitError

    while exc is not None and not isinstance(exc, RigLimitError):
        exc = getattr(exc, "cause", None) or exc.__cause__
    if exc is None:
        return None
    return exc.kind or "rig envelope"


# -- the results table ----------------------------------------------------------------------
_COLUMNS = ("tracking_error_max_mm", "distortion_db_max", "iterations_to_5pct", "iterations_to_2pct",
            "contraction", "floor_pct", "final_error_pct", "run_time_s", "first_error_pct", *QUALITY_COLUMNS,
            "drive_vs_road_pct", "drive_vs_road_inner_pct")


def read_results(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Rows of a results table, by key (empty if the file does not exist).  A file that is not a
    study results table raises :class:`StudyError`."""
    from ...io import read_run

    p = Path(path)
    if not p.exists():
        return {}
    try:
        run = read_run(p)
    except (ValueError, OSError) as exc:
        raise StudyError(f"{p}: cannot read the results table: {one_line(exc)}") from None
    if run.meta.get("kind") != RESULTS_KIND:
        raise StudyError(f"{p}: not a study results table (kind {run.meta.get('kind')!r})")
    return {r["key"]: r for r in run.meta.get("rows", [])}


def write_results(path: str | os.PathLike, rows: dict[str, dict[str, Any]], spec: StudySpec) -> Path:
    """The whole table, written atomically (HDF5 schema v1 ``iteration_run`` content: the rows as
    JSON in the metadata, the main figures as numeric columns in grid order of the rows)."""
    from ...io import write_run

    ordered = list(rows.values())
    arrays = {c: np.array([np.nan if r.get(c) is None else float(r[c]) for r in ordered], float)
              for c in _COLUMNS}
    arrays["tracking_error_mm"] = np.array(
        [[np.nan if not r.get("tracking_error_mm") else r["tracking_error_mm"][c] for c in CORNERS]
         for r in ordered], float).reshape(len(ordered), 4)
    meta = {"kind": RESULTS_KIND, "version": RESULTS_VERSION, "study": spec.name, "source": spec.source,
            "columns": list(_COLUMNS), "row_order": [r["key"] for r in ordered], "rows": ordered}
    return write_run(path, arrays=arrays, meta=meta, force=True)


# -- the study --------------------------------------------------------------------------------
@dataclass(frozen=True)
class StudyResult:
    """The rows of the study's grid points (grid order), and what this run did."""

    spec: StudySpec
    rows: list[dict[str, Any]]
    executed: list[str]
    skipped: list[str]
    lost: list[str]
    results_file: str
    wall_time_s: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.lost and len(self.rows) == len(self.spec.points)

    def to_json(self, report: str | None = None) -> dict[str, Any]:
        return jsonable({"study": self.spec.name, "source": self.spec.source, "settings": self.spec.settings,
                        "points": len(self.spec.points), "executed": len(self.executed),
                        "skipped": len(self.skipped), "lost": self.lost, "complete": self.complete,
                        "results_file": self.results_file, "report": report,
                        "wall_time_s": self.wall_time_s, "findings": self.findings(), "rows": self.rows,
                        **self.meta})

    def findings(self) -> list[dict[str, Any]]:
        """The findings the rows allow (:func:`rpc.campaigns.study._findings.findings`)."""
        from ._findings import findings

        return findings(self.rows)


def warm_kernels() -> None:
    """Load (or compile once) every kernel a point uses, in this process, before workers start
    (they then load the on-disk cache instead of compiling it concurrently)."""
    from innerloop import NLC, PID, Rig, make_rig
    from plant.channels import drive_channels
    from plant.on_road import simulate_road
    from plant.parameters import default_actuator

    from plant.signals import TimeHistory

    z = TimeHistory(np.zeros((4, 64)), 1024.0, drive_channels(), ("m",) * 4)
    Rig(NLC.paper_road()).simulate(z)
    Rig(PID.paper_road()).simulate(z)
    Rig(NLC.paper_road(), nlc_model=default_actuator()).simulate(z)
    for name in ("nlc", "pid"):
        make_rig(name, "realistic").simulate(z)
    simulate_road(TimeHistory(np.zeros((4, 256)), 2048.0, tuple(f"road_{c}" for c in CORNERS), ("m",) * 4))


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while child processes start (main thread only; otherwise a no-op)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def run_study(spec: StudySpec, out_dir: str | os.PathLike, *, scheduler: str | None = None,
              client: Any = None, n_workers: int | None = None, retries: int = 2, force: bool = False,
              progress: Progress | None = None, on_row: Callable[[dict[str, Any]], None] | None = None
              ) -> StudyResult:
    """Run every grid point of ``spec`` not yet in ``DIR/results.h5``, on Dask.

    Parameters
    ----------
    out_dir : folder of the results table (created).
    scheduler : address of an existing Dask scheduler (``tcp://host:port``); default a
        ``LocalCluster`` of ``n_workers`` (default ``os.cpu_count()``) single-threaded worker
        processes, closed at the end.
    client : an existing ``distributed.Client`` (overrides ``scheduler``; left open).
    retries : reruns of a task whose worker died or that raised unexpectedly.
    force : start a new table (the existing rows are discarded); otherwise finished points (their
        key is in the table) are skipped and the table keeps every row it had.
    on_row : called in this process with each new row, after it is written.

    A point whose task is lost (its retries used up) is not written; it is listed in ``lost`` and
    runs again on the next call.
    """
    say = progress or (lambda m: None)
    t0 = time.perf_counter()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise StudyError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    table = out / RESULTS_FILE
    rows = {} if force else read_results(table)
    todo = [p for p in spec.points if p["key"] not in rows]
    skipped = [p["key"] for p in spec.points if p["key"] in rows]
    if skipped:
        say(f"{len(skipped)} of {len(spec.points)} point(s) already in {table}; skipping them")
    executed: list[str] = []
    lost: list[str] = []
    meta: dict[str, Any] = {}
    if force and table.exists():
        write_results(table, rows, spec)
    if todo:
        own_cluster = None
        if client is None:
            from distributed import Client, LocalCluster

            if scheduler is None:
                say("loading the rig kernels ...")
                warm_kernels()
                import logging

                n = int(n_workers or os.cpu_count() or 1)
                n = max(1, min(n, len(todo)))
                say(f"starting a local Dask cluster of {n} worker process(es) ...")
                # the worker processes leave Ctrl-C to this one (which stops the cluster): they
                # start with SIGINT ignored, so an interrupt prints no traceback per worker
                with _sigint_ignored():
                    own_cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                               dashboard_address=None, silence_logs=logging.CRITICAL)
                client = Client(own_cluster)
            else:
                say(f"connecting to the Dask scheduler at {scheduler} ...")
                try:
                    client = Client(scheduler, timeout="10s")
                except (OSError, TimeoutError) as exc:
                    raise StudyError(f"cannot connect to the Dask scheduler {scheduler}: {exc}") from None
            owns_client = True
        else:
            owns_client = False
        meta["workers"] = len(client.scheduler_info().get("workers", {}))
        meta["scheduler"] = scheduler or ("local cluster" if own_cluster is not None else "given client")
        try:
            meta["toolkit_version"] = check_worker_versions(client)
            executed, lost = _run_on(client, todo, rows, table, spec, retries, say, on_row)
        finally:
            if owns_client:
                client.close()
            if own_cluster is not None:
                own_cluster.close()
    ordered = [rows[p["key"]] for p in spec.points if p["key"] in rows]
    return StudyResult(spec=spec, rows=ordered, executed=executed, skipped=skipped, lost=lost,
                       results_file=str(table), wall_time_s=time.perf_counter() - t0, meta=meta)


def _toolkit_version() -> str:
    from rpc import __version__

    return __version__


def check_worker_versions(client: Any) -> str:
    """Refuse a cluster whose workers run another version of the toolkit than this process (or
    cannot import it): their points would not be this version's numbers.  Returns the version."""
    from rpc import __version__

    try:
        got = client.run(_toolkit_version)
    except Exception as exc:  # noqa: BLE001 - a worker without the toolkit fails to unpickle the call
        raise StudyError(f"the Dask workers cannot run the toolkit ({type(exc).__name__}: {one_line(exc)}); "
                         f"install rpc-toolkit {__version__} on every worker (docs/inner_outer.md)") from None
    bad = {w: v for w, v in got.items() if v != __version__}
    if bad:
        raise StudyError(f"{len(bad)} Dask worker(s) run rpc-toolkit {sorted(set(bad.values()))}, this process "
                         f"{__version__}: install the same version on every worker (docs/inner_outer.md)")
    return __version__


def _run_on(client, todo, rows, table, spec, retries, say, on_row) -> tuple[list[str], list[str]]:
    import uuid

    from distributed import as_completed

    run_id = uuid.uuid4().hex[:8]     # task keys unique per run (a cancelled run may linger)
    futures = {client.submit(run_point, p, key=f"rpc-study-{p['key']}-{run_id}", pure=False,
                             retries=int(retries)): p for p in todo}
    say(f"{len(todo)} point(s) submitted ...")
    executed: list[str] = []
    lost: list[str] = []
    done = 0
    try:
        for fut in as_completed(list(futures)):
            p = futures[fut]
            if fut.status != "finished":
                lost.append(p["key"])
                try:
                    err = fut.exception()
                except Exception as exc:  # noqa: BLE001 - cancelled or unreachable
                    err = exc
                say(f"point {p['label']} lost ({type(err).__name__}: {err}); it will run again next time")
                continue
            row = fut.result()
            if row["key"] in rows:      # a duplicate completion: never two rows for one point
                continue
            rows[row["key"]] = row
            write_results(table, rows, spec)
            executed.append(row["key"])
            done += 1
            it = row.get("iterations_to_2pct")
            say(f"[{done}/{len(todo)}] {row['label']}: {row['status']}, tracking "
                f"{_fmt(row.get('tracking_error_max_mm'), '.3g')} mm, to 2 % "
                f"{'-' if it is None else it}, floor {_fmt(row.get('floor_pct'), '.2f')} % "
                f"({row['run_time_s']:.1f} s)")
            if on_row is not None:
                on_row(row)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    return executed, lost


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)
