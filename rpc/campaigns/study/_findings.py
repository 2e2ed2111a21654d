"""Findings of a study, computed from its rows (issue 16): each a statement, whether it holds and
the numbers behind it.  No statement is fixed text: every number and every list in it comes from
the rows given.  :func:`findings` is what ``rpc study --json`` prints under ``findings`` and what
the report puts at its top (:mod:`rpc.campaigns.study._report`).

The drives to 2 % of a point that ran but did not reach 2 % within ``max_iter`` count as
``max_iter + 1`` (censored) in the rank correlations; points stopped at a limit or unstable are
left out of them and counted as "not iterable".
"""

from __future__ import annotations

import json
import math
from typing import Any, Sequence

import numpy as np

__all__ = ["findings", "feasibility", "drive_limit_name", "drives", "iterable", "specimen", "inner_variant", "severity", "imperfection",
           "is_default_inner", "PREDICTORS", "AGREE_TOL"]

#: measures of FRF quality and of the rig along the iteration that may predict the drives; the
#: first four are the identified FRF's, the next three from the played pairs
PREDICTORS = {"coherence_min": "lowest multiple coherence", "distortion_db_max": "BLA distortion (dB)",
              "condition_median": "condition number (median)", "coupling_median": "off-diagonal coupling (median)",
              "model_error": "model error along the iteration", "drift": "FRF drift first/second half",
              "rho_weighted": "predicted contraction (ILC)", "tracking_error_max_mm": "road tracking error (mm)",
              "first_error_pct": "first drive's error (%)"}
FRF_MEASURES = ("coherence_min", "distortion_db_max", "condition_median", "coupling_median")
AGREE_TOL = 0.2        # predicted and measured contraction "agree" within 20 % of the measured one


#: words of a drive-limit message (rpc.iteration's check_drive) -> the limit's name
_DRIVE_LIMITS = (("predicted response", "pre-play: predicted response"), ("abort at", "abort level"),
                 ("plate velocity", "valve flow (plate velocity)"), ("position", "stroke"),
                 ("command velocity", "command velocity"), ("command acceleration", "command acceleration"),
                 ("current", "valve current"), ("force", "actuator force"))


def drive_limit_name(message: str) -> str | None:
    """Which physical limit a stopped iteration's message names (first one), or None."""
    low = (message or "").lower()
    hits = [(low.find(w), name) for w, name in _DRIVE_LIMITS if w in low]
    return min(hits)[1] if hits else ("drive limit" if low else None)



def feasibility(row: dict[str, Any]) -> str:
    """One word for a row: ``converged`` (2 % reached), ``slow`` (ran, 2 % not reached within
    max_iter), ``limit: <name>`` (the iteration stopped before a drive over a physical limit),
    ``unstable: <stage>`` (the rig left its envelope: on the road, in the identification or the
    iteration)."""
    if row["status"] == "ok":
        return "converged" if row.get("iterations_to_2pct") is not None else "slow"
    if row["status"] == "stopped":
        return f"limit: {drive_limit_name(row.get('message', '')) or row.get('limit') or 'drive limit'}"
    stage = row.get("failed_stage") or "rig"
    return f"unstable: {stage}"

# -- how a row sits on the axes ------------------------------------------------------------------
def iterable(r: dict[str, Any]) -> bool:
    """The point ran its iteration (status ok: no limit stopped it, the rig stayed in its envelope)."""
    return r.get("status") == "ok"


def drives(r: dict[str, Any]) -> int | None:
    """Drives to 2 % (u0 is 1); ``max_iter + 1`` when it ran but did not get there; None when
    the point was not iterable."""
    if not iterable(r):
        return None
    n = r.get("iterations_to_2pct")
    return int(n) if n is not None else int(r["point"]["settings"]["max_iter"]) + 1


def specimen(r: dict[str, Any]) -> tuple[float, float]:
    """(damper nonlinearity, spring nonlinearity) of the point's bus (1, 1 = the shipped one)."""
    v = r["point"]["vehicle"]
    return float(v.get("damper_nonlinearity", 1.0)), float(v.get("spring_nonlinearity", 1.0))


def specimen_label(sp: tuple[float, float]) -> str:
    d, s = sp
    return f"dampers {d:g}, springs {'linear' if s == 0 else ('tables' if s == 1 else f'{s:g}')}"


def _default_poles(rig: str) -> list[float]:
    from innerloop import rig_controller

    return [float(p) for p in rig_controller("nlc", rig).poles]


def is_default_inner(r: dict[str, Any]) -> bool:
    """The inner loop at the rig's own tuning (PID K_P x1, K_dp x1; NLC the rig's poles)."""
    c = r["point"]["controller"]
    if c["type"] == "pid":
        return c["kp_scale"] == 1.0 and c["kdp_scale"] == 1.0
    return np.allclose(c["poles"], _default_poles(r["point"]["settings"].get("rig", "ideal")))


def inner_variant(r: dict[str, Any]) -> str:
    """A short name of the inner-loop tuning (``"Kp x2"``, ``"Kdp x0"``, ``"poles x0.75"``)."""
    c = r["point"]["controller"]
    if c["type"] == "pid":
        parts = [f"Kp x{c['kp_scale']:g}"] + ([f"Kdp x{c['kdp_scale']:g}"] if c["kdp_scale"] != 1 else [])
        return " ".join(parts)
    base = _default_poles(r["point"]["settings"].get("rig", "ideal"))
    k = np.asarray(c["poles"]) / np.asarray(base)
    return f"poles x{k[0]:.3g}" if np.allclose(k, k[0]) else "poles " + "/".join(f"{p:g}" for p in c["poles"])


def severity(r: dict[str, Any]) -> str:
    """The road: ``"IRI 170"`` (in/mi) or ``"measured (IRI 176)"``."""
    from plant.units import IN_PER_MILE_PER_M_PER_KM

    rd = r["point"]["road"]
    iri = rd["iri_m_per_km"] * IN_PER_MILE_PER_M_PER_KM
    return f"measured (IRI {iri:.0f})" if rd.get("profile") else f"IRI {iri:.0f}"


def imperfection(r: dict[str, Any]) -> str:
    """The imperfection levels away from nominal (``"nominal"`` when none)."""
    lv = r["point"].get("imperfections") or {}
    if not lv:
        return "nominal"
    if len(lv) >= 4 and len(set(lv.values())) == 1:      # (a PID point has no NLC-model level)
        return f"all {next(iter(lv.values()))}"
    return ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in lv.items())


def _pair_tag(r: dict[str, Any]) -> str:
    """Everything of a point but its controller (and the NLC-only model levels)."""
    p = {k: v for k, v in r["point"].items() if k not in ("controller", "blocks")}
    lv = {k: v for k, v in (p.get("imperfections") or {}).items() if k != "nlc_model"}
    p["imperfections"] = lv
    m = dict(p["mismatch"])
    m["nlc_model"] = {}
    p["mismatch"] = m
    return json.dumps(p, sort_keys=True)


def pairs(rows: Sequence[dict[str, Any]]) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(PID row, NLC row) at the same point, both inner loops at the rig's own tuning; an NLC
    point with model-error levels is paired with the PID point without them."""
    pid = {_pair_tag(r): r for r in rows if r["controller"] == "pid" and is_default_inner(r)}
    out = []
    for r in rows:
        if r["controller"] == "nlc" and is_default_inner(r) and not (r["point"].get("imperfections") or {}).get(
                "nlc_model") and not r["point"]["mismatch"]["nlc_model"]:
            t = _pair_tag(r)
            if t in pid:
                out.append((pid[t], r))
    return out


# -- statistics -------------------------------------------------------------------------------------
def _spearman(x: Sequence[float], y: Sequence[float]) -> float | None:
    from scipy.stats import spearmanr

    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 4 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    v = float(spearmanr(x, y).statistic)
    return None if not math.isfinite(v) else v


def _fmt_list(items: list[str], n: int = 6) -> str:
    return "; ".join(items[:n]) + (f"; and {len(items) - n} more" if len(items) > n else "")


# -- the findings -------------------------------------------------------------------------------------
def findings(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every finding the rows allow (a finding whose data are absent is left out)."""
    rows = list(rows)
    out: list[dict[str, Any]] = []
    for f in (_best_predictor, _nlc_vs_pid, _not_iterable, _contraction_agreement, _hypothesis,
              _imperfection_effects):
        got = f(rows)
        if got:
            out += got if isinstance(got, list) else [got]
    return out


def _best_predictor(rows):
    ok = [r for r in rows if iterable(r)]
    corr = {}
    for k in PREDICTORS:
        pts = [(r[k], drives(r)) for r in ok if r.get(k) is not None]
        c = _spearman([a for a, _ in pts], [b for _, b in pts]) if pts else None
        if c is not None:
            corr[k] = {"spearman": c, "n": len(pts)}
    frf = {k: v for k, v in corr.items() if k in FRF_MEASURES}
    if not frf:
        return None
    best = max(frf, key=lambda k: abs(frf[k]["spearman"]))
    overall = max(corr, key=lambda k: abs(corr[k]["spearman"]))
    rest = sorted((k for k in frf if k != best), key=lambda k: -abs(frf[k]["spearman"]))
    c = frf[best]["spearman"]
    s = (f"Of the identified FRF's quality measures, the {PREDICTORS[best]} ranks the drives to 2 % best: "
         f"Spearman {c:+.2f} over {frf[best]['n']} iterable points ("
         + ", ".join(f"{PREDICTORS[k]} {frf[k]['spearman']:+.2f}" for k in rest) + ")")
    if overall != best:
        s += (f"; of all measures the {PREDICTORS[overall]} ranks them best "
              f"({corr[overall]['spearman']:+.2f})")
    return {"statement": s + ".", "holds": abs(c) >= 0.5, "evidence": {"spearman": corr, "best_frf_measure": best,
                                                                      "best_measure": overall,
                                                                      "threshold_abs": 0.5}}


def _nlc_vs_pid(rows):
    prs = [(p, n) for p, n in pairs(rows) if drives(p) is not None and drives(n) is not None]
    if not prs:
        return None
    diff = [drives(p) - drives(n) for p, n in prs]
    better = [(p, n, d) for (p, n), d in zip(prs, diff) if d > 0]
    worse = [(p, n, d) for (p, n), d in zip(prs, diff) if d < 0]
    where = [f"{severity(n)}, {n['point']['speed_label']}, {specimen_label(specimen(n))}, {imperfection(n)}: "
             f"{drives(p)} vs {drives(n)}" for p, n, d in sorted(better, key=lambda t: -t[2])]
    s = (f"The NLC needs fewer drives to 2 % than PID + dp at {len(better)} of {len(prs)} paired points "
         + (f"(by {np.mean([d for *_, d in better]):.1f} drives on average, at most {max(d for *_, d in better)}): "
            + _fmt_list(where) if better else "")
         + f"; the same at {diff.count(0)}; more at {len(worse)}"
         + (f" (by {np.mean([-d for *_, d in worse]):.1f} on average)" if worse else "") + ".")
    axes = {"specimen": lambda r: specimen_label(specimen(r)), "road": severity,
            "speed": lambda r: r["point"]["speed_label"], "imperfections": imperfection}
    by_axis = {}
    for name, key in axes.items():
        groups: dict[str, list[int]] = {}
        for (p, n), d in zip(prs, diff):
            groups.setdefault(key(n), []).append(d)
        if len(groups) > 1:
            by_axis[name] = {k: float(np.mean(v)) for k, v in groups.items()}
    if by_axis:
        s = s[:-1] + ". Mean saving by axis (all paired points at that value): " + "; ".join(
            f"{name}: " + ", ".join(f"{k} {v:+.1f}" for k, v in sorted(g.items(), key=lambda kv: -kv[1]))
            for name, g in by_axis.items()) + "."
    return {"statement": s, "holds": len(better) > 0,
            "evidence": {"by_axis": by_axis, "paired": len(prs), "nlc_fewer": len(better), "same": diff.count(0), "nlc_more": len(worse),
                         "mean_advantage_drives": float(np.mean(diff)),
                         "points": [{"point": n["label"].split(", ", 1)[1], "pid": drives(p), "nlc": drives(n)}
                                    for p, n in prs]}}


def _not_iterable(rows):
    prs = pairs(rows)
    if not rows:
        return None
    neither = [(p, n) for p, n in prs if not iterable(p) and not iterable(n)]
    only = {c: [r for r in rows if r["controller"] == c and not iterable(r)] for c in ("pid", "nlc")}
    cats: dict[str, dict[str, int]] = {}
    for r in rows:
        cats.setdefault(r["controller"], {}).setdefault(feasibility(r), 0)
        cats[r["controller"]][feasibility(r)] += 1
    s = (f"Neither inner loop can be iterated at {len(neither)} of {len(prs)} paired points"
         + (": " + _fmt_list([f"{p['label'].split(', ', 1)[1]} (PID {feasibility(p)}, "
                              f"NLC {feasibility(n)})" for p, n in neither]) if neither else "")
         + f". Over all {len(rows)} points, not iterable: PID + dp {len(only['pid'])}, NLC {len(only['nlc'])}"
         + "; by what stopped them: " + "; ".join(
             f"{c.upper()} " + ", ".join(f"{k} {v}" for k, v in sorted(d.items())) for c, d in sorted(cats.items()))
         + ".")
    return {"statement": s, "holds": len(neither) > 0,
            "evidence": {"neither": [p["label"].split(", ", 1)[1] for p, _ in neither], "feasibility": cats}}


def _contraction_agreement(rows):
    pts = [r for r in rows if iterable(r) and r.get("rho_weighted") is not None and r.get("contraction")]
    if len(pts) < 4:
        return None
    pred = np.array([r["rho_weighted"] for r in pts])
    meas = np.array([r["contraction"] for r in pts])
    first = np.array([r["contraction_per_iteration"][0] if r.get("contraction_per_iteration") else np.nan
                      for r in pts])
    rel = np.abs(pred - meas) / meas
    rel1 = np.abs(pred - first) / first
    frac, frac1 = float(np.mean(rel <= AGREE_TOL)), float(np.nanmean(rel1 <= AGREE_TOL))
    c = _spearman(pred, meas)
    s = (f"ILC theory's predicted contraction (spectral radius of I - beta H Hhat+ per line, H from the played "
         f"pairs, error-weighted) is {np.median(pred):.2f} (median; {pred.min():.2f}-{pred.max():.2f}) against a "
         f"measured {np.median(meas):.2f} ({meas.min():.2f}-{meas.max():.2f}) over {len(pts)} points: within "
         f"{AGREE_TOL:.0%} at {frac:.0%} of them (median measured/predicted {np.median(meas / pred):.2f}, "
         f"Spearman {'n/a' if c is None else f'{c:+.2f}'}); against the first step's measured ratio "
         f"(median {np.nanmedian(first):.2f}) within {AGREE_TOL:.0%} at {frac1:.0%}.")
    return {"statement": s, "holds": frac >= 0.5,
            "evidence": {"n": len(pts), "within_tol_fraction": frac, "within_tol_fraction_first_step": frac1,
                         "median_predicted": float(np.median(pred)), "median_measured": float(np.median(meas)),
                         "median_ratio": float(np.median(meas / pred)), "spearman": c, "tol": AGREE_TOL}}


def _hypothesis(rows):
    prs = [(p, n) for p, n in pairs(rows) if drives(p) is not None and drives(n) is not None]
    by: dict[tuple[float, float], list[tuple[int, float, float]]] = {}
    for p, n in prs:
        by.setdefault(specimen(n), []).append((drives(p) - drives(n), p["first_error_pct"], n["first_error_pct"]))
    lin, shipped = by.get((0.0, 0.0)), by.get((1.0, 1.0))
    if not lin or not shipped:
        return None
    adv = {sp: float(np.mean([a for a, *_ in v])) for sp, v in by.items()}
    e1 = {sp: (float(np.median([b for _, b, _ in v])), float(np.median([c for *_, c in v]))) for sp, v in by.items()}
    holds = adv[(0.0, 0.0)] > adv[(1.0, 1.0)] and adv[(0.0, 0.0)] > 0
    s = (f"Hypothesis (the inner loop matters where the specimen is more linear than the inner loop): on the "
         f"linear specimen the NLC saves {adv[(0.0, 0.0)]:.2f} drives to 2 % on average over PID + dp "
         f"({len(lin)} pairs; first drive {e1[(0.0, 0.0)][1]:.1f} % vs {e1[(0.0, 0.0)][0]:.1f} % off, medians), on the "
         f"shipped specimen {adv[(1.0, 1.0)]:.2f} ({len(shipped)} pairs; first drive {e1[(1.0, 1.0)][1]:.1f} % vs "
         f"{e1[(1.0, 1.0)][0]:.1f} %)"
         + "".join(f"; {specimen_label(sp)}: {a:.2f} ({len(by[sp])})" for sp, a in sorted(adv.items())
                   if sp not in ((0.0, 0.0), (1.0, 1.0)))
         + (". It holds." if holds else ". It does not hold here."))
    return {"statement": s, "holds": bool(holds),
            "evidence": {"mean_advantage_by_specimen": {specimen_label(k): v for k, v in adv.items()},
                         "first_error_median_pid_nlc": {specimen_label(k): v for k, v in e1.items()},
                         "pairs_by_specimen": {specimen_label(k): len(v) for k, v in by.items()}}}


def _imperfection_effects(rows):
    """Which imperfection at its high level costs drives (against the same point at nominal)."""
    base = {}
    for r in rows:
        if not (r["point"].get("imperfections") or {}):
            base[_imp_tag(r)] = r
    eff: dict[str, list[int]] = {}
    lost: dict[str, int] = {}
    for r in rows:
        lv = r["point"].get("imperfections") or {}
        if len(lv) != 1:
            continue
        b = base.get(_imp_tag(r))
        if b is None or drives(b) is None:
            continue
        name = f"{r['controller'].upper()} {imperfection(r)}"
        if drives(r) is None:
            lost[name] = lost.get(name, 0) + 1
            continue
        eff.setdefault(name, []).append(drives(r) - drives(b))
    if not eff and not lost:
        return None
    items = sorted(eff.items(), key=lambda kv: -np.mean(kv[1]))
    costly = [f"{k} {np.mean(v):+.2f}" for k, v in items if np.mean(v) != 0]
    s = ("Against the same point with every imperfection nominal, one imperfection changed changes the drives to "
         "2 % by (mean over the points): " + (", ".join(costly) if costly else "nothing, at every level")
         + ("; it makes the point not iterable: " + ", ".join(f"{k} at {v} point(s)" for k, v in lost.items())
            if lost else "")
         + ".")
    return {"statement": s, "holds": bool(costly or lost),
            "evidence": {"mean_change": {k: float(np.mean(v)) for k, v in eff.items()},
                         "points": {k: len(v) for k, v in eff.items()}, "not_iterable": lost}}


def _imp_tag(r: dict[str, Any]) -> str:
    p = {k: v for k, v in r["point"].items() if k not in ("imperfections", "blocks")}
    return json.dumps(p, sort_keys=True)
