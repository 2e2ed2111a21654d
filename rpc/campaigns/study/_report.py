"""Figures and ``report.md`` of ``rpc study`` (plotting only; the numbers come from
:mod:`rpc.campaigns.study`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ._findings import feasibility
from ._run import StudyResult

__all__ = ["write_study_report", "plot_iterations_vs_tracking", "plot_floor_vs_distortion", "plot_drives_heatmap",
           "plot_drives_vs_predictor", "plot_contraction", "plot_feasibility", "map_figures"]

_COLOURS = {"nlc": "tab:blue", "pid": "tab:orange"}
_MARKERS = {(False, False): "o", (True, False): "s", (False, True): "^", (True, True): "D"}


def _fmt(v: Any, spec: str = ".2f") -> str:
    return "–" if v is None else format(v, spec)


def _marker(row: dict[str, Any]) -> str:
    m = row["point"]["mismatch"]
    return _MARKERS[(bool(m["spool_dynamics"]), bool(m["nlc_model"]))]


def plot_iterations_vs_tracking(rows: list[dict[str, Any]], ax=None, *, tol: str = "2"):
    """Iterations to ``tol`` % (y) against the inner loop's road tracking error (x, worst actuator,
    mm, log scale); one marker per grid point coloured by controller; points that never reached
    the tolerance sit on a dashed line above the others.  Returns the axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots()
    ok = [r for r in rows if r.get("tracking_error_max_mm") is not None]
    reached = [r[f"iterations_to_{tol}pct"] for r in ok if r.get(f"iterations_to_{tol}pct") is not None]
    top = (max(reached) if reached else 1) + 1
    seen = set()
    for r in ok:
        n = r.get(f"iterations_to_{tol}pct")
        c = r["controller"]
        lab = c.upper() if c not in seen else None
        seen.add(c)
        ax.semilogx(r["tracking_error_max_mm"], n if n is not None else top, _marker(r),
                    color=_COLOURS.get(c, "k"), ms=7, mfc="none" if n is None else _COLOURS.get(c, "k"),
                    label=lab, alpha=0.85)
    if any(r.get(f"iterations_to_{tol}pct") is None for r in ok):
        ax.axhline(top, color="k", ls="--", lw=0.7)
        ax.text(ax.get_xlim()[0], top, " not reached", va="bottom", fontsize=7)
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylim(0, top + 0.8)
    ax.set_xlabel("inner-loop road tracking error, worst actuator (mm)")
    ax.set_ylabel(f"iterations to {tol} % rms error")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def plot_floor_vs_distortion(rows: list[dict[str, Any]], ax=None):
    """Error floor (%, log) against the BLA's nonlinear distortion (dB, worst channel); one marker
    per grid point coloured by controller.  Returns the axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots()
    seen = set()
    for r in rows:
        if r.get("floor_pct") is None or r.get("distortion_db_max") is None:
            continue
        c = r["controller"]
        ax.semilogy(r["distortion_db_max"], r["floor_pct"], _marker(r), color=_COLOURS.get(c, "k"), ms=7,
                    label=c.upper() if c not in seen else None, alpha=0.85)
        seen.add(c)
    ax.set_xlabel("BLA nonlinear distortion, worst channel (dB re BLA)")
    ax.set_ylabel("error floor, worst channel (% rms)")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def _legend(fig, axes) -> None:
    from matplotlib.lines import Line2D

    h = [Line2D([], [], ls="", marker="o", color=c, label=k.upper()) for k, c in _COLOURS.items()]
    h += [Line2D([], [], ls="", marker=m, color="grey", mfc="none", label=t)
          for m, t in (("o", "no mismatch"), ("s", "valve dynamics"), ("^", "NLC model errors"),
                       ("D", "both"))]
    axes[-1].legend(handles=h, fontsize=7, loc="best")


def figure(rows: list[dict[str, Any]], path: Path, title: str) -> Path:
    """The study figure: iterations to 5 % and 2 % vs tracking error, floor vs distortion."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    plot_iterations_vs_tracking(rows, axes[0], tol="5")
    plot_iterations_vs_tracking(rows, axes[1], tol="2")
    plot_floor_vs_distortion(rows, axes[2])
    _legend(fig, axes)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_study_report(res: StudyResult, out_dir: str | Path, *, command: str = "rpc study") -> Path:
    """``DIR/report.md`` and ``DIR/study.png``: the figure and the table of the grid."""
    out = Path(out_dir)
    rows = res.rows
    fig = figure(rows, out / "study.png", f"study {res.spec.name}: {len(rows)} point(s)")
    from ._findings import findings as compute_findings

    found = compute_findings(rows)
    maps = map_figures(rows, out, "study")
    s = res.spec.settings
    lines = [f"# Study `{res.spec.name}`", "",
             f"Made by `{command}` from `{res.spec.source}`: {len(res.spec.points)} grid point(s), "
             f"{len(res.executed)} run now, {len(res.skipped)} taken from the table, "
             f"{len(res.lost)} lost; {res.wall_time_s:.1f} s wall. Table: `{Path(res.results_file).name}`.", "",
             f"Settings: the **{s.get('rig', 'ideal')}** rig, {s['method']} law, β {s['gain']:g}, at most {s['max_iter']} iterations (down to "
             f"{s['floor_tol_pct']:g} % to see the floor), band {s['band_hz'][0]:g}-{s['band_hz'][1]:g} Hz; "
             f"identification: multisine BLA, {s['ident_realisations']} realisations of "
             f"{s['ident_period_s']:g} s, seed {s['ident_seed']}.", ""]
    if found:
        lines += ["## Findings (computed from the rows below)", ""]
        lines += [f"* **{'holds' if f['holds'] else 'does not hold'}**: {f['statement']}" for f in found]
        lines += [""]
    captions = {"severity": "Drives to 2 % over road severity x speed, each inner loop at the rig's tuning, "
                            "every imperfection nominal.",
                "nonlinearity": "Drives to 2 % over the specimen's nonlinearity x the inner loop's tuning.",
                "feasibility": "What each point of that grid could do: converged to 2 %, slow (not within "
                               "max_iter), stopped at a drive limit (which), unstable (where).",
                "imperfections": "Drives to 2 % with one imperfection (or all) away from nominal, per "
                                 "specimen and road.",
                "predictor": "Drives to 2 % against the best-ranking FRF-quality measure (and the best "
                             "measure overall).",
                "contraction": "Measured contraction per drive against ILC theory's prediction from the "
                               "played pairs."}
    for kind, path in maps.items():
        lines += [f"![{kind}]({path.name})", "", captions.get(kind, ""), ""]
    lines += [f"![study]({fig.name})", "",
             "Left and middle: iterations (drives played; u0 is 1) to 5 % and 2 % worst-channel rms error "
             "against the inner loop's tracking error on the road (the road's wheel inputs played as the "
             "drive; Euclidean load-plate error of the worst actuator). Right: the error floor (lowest "
             "worst-channel error reached) against the BLA's nonlinear distortion (worst spindle channel). "
             "Colour: controller; marker: model mismatch.", "",
             "| point | status | tracking FL/FR/RR/RL (mm) | distortion (dB) | to 5 % | to 2 % | "
             "contraction | floor (%) | final (%) | time (s) | coherence min | cond. | coupling | "
             "predicted ρ | model error | drift | drive vs road (%) | feasibility |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        te = r.get("tracking_error_mm")
        tes = "/".join(f"{te[c]:.3g}" for c in te) if te else "–"
        lines.append(f"| {r['label']} | {r['status']} | {tes} | {_fmt(r.get('distortion_db_max'), '.1f')} | "
                     f"{_fmt(r.get('iterations_to_5pct'), 'd')} | {_fmt(r.get('iterations_to_2pct'), 'd')} | "
                     f"{_fmt(r.get('contraction'), '.3f')} | {_fmt(r.get('floor_pct'), '.2f')} | "
                     f"{_fmt(r.get('final_error_pct'), '.2f')} | {_fmt(r.get('run_time_s'), '.1f')} | "
                     f"{_fmt(r.get('coherence_min'), '.3f')} | {_fmt(r.get('condition_median'), '.2f')} | "
                     f"{_fmt(r.get('coupling_median'), '.2f')} | {_fmt(r.get('rho_weighted'), '.3f')} | "
                     f"{_fmt(r.get('model_error'), '.2f')} | {_fmt(r.get('drift'), '.2f')} | "
                     f"{_fmt(r.get('drive_vs_road_inner_pct'), '.1f')} | {feasibility(r) if 'point' in r else '–'} |")
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["", "Points that failed or stopped:", ""]
        lines += [f"* {r['label']}: {r['message']}" for r in failed]
    if res.lost:
        lines += ["", f"{len(res.lost)} point(s) were lost (their task failed on every retry); run the study "
                  "again to finish them."]
    p = out / "report.md"
    tmp = out / ".report.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(p)
    return p


# -- the map (issue 16): heat maps, predictor, contraction, feasibility ----------------------------
_FEAS_COLOURS = {"converged": "#4daf4a", "slow": "#ffd92f", "limit": "#ff7f00", "unstable": "#e41a1c"}


def _order(values):
    """Axis labels in the order of their sort keys: ``values`` is a list of (key, label)."""
    seen = {}
    for k, lab in sorted(values, key=lambda kv: kv[0]):
        seen.setdefault(lab, k)
    return list(seen)


def _grid(rows, x, y):
    """{(x label, y label): row} and the ordered labels; ``x``/``y`` map a row to (key, label)."""
    cells = {(x(r)[1], y(r)[1]): r for r in rows}
    return cells, _order([x(r) for r in rows]), _order([y(r) for r in rows])


def plot_drives_heatmap(rows, x, y, ax=None, *, title: str = "", max_iter: int | None = None):
    """Drives to 2 % (colour and number) over two axes (``x``, ``y``: row -> (sort key, label)).
    Points that ran but did not reach 2 % show ``>N``; points not iterable a grey ``x`` with what
    stopped them (``L`` a drive limit, ``U`` unstable).  Returns the axes."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap

    from ._findings import drives

    if ax is None:
        _, ax = plt.subplots()
    cells, xs, ys = _grid(rows, x, y)
    top = max_iter or max((r["point"]["settings"]["max_iter"] for r in rows), default=8)
    Z = np.full((len(ys), len(xs)), np.nan)
    for (xl, yl), r in cells.items():
        d = drives(r)
        Z[ys.index(yl), xs.index(xl)] = np.nan if d is None else d
    cmap = ListedColormap(plt.get_cmap("viridis_r")(np.linspace(0, 1, top + 1))).with_extremes(bad="0.85")
    ax.imshow(np.ma.masked_invalid(Z), cmap=cmap, norm=BoundaryNorm(np.arange(0.5, top + 2.5), cmap.N),
              aspect="auto", origin="lower")
    for (xl, yl), r in cells.items():
        d = drives(r)
        if d is None:
            txt = "L" if r["status"] == "stopped" else "U"
        else:
            txt = f">{top}" if d > top else str(d)
        ax.text(xs.index(xl), ys.index(yl), txt, ha="center", va="center", fontsize=8,
                color="k" if d is None or d > top / 2 else "w")
    ax.set_xticks(range(len(xs)), xs, rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(ys)), ys, fontsize=7)
    ax.set_title(title, fontsize=9)
    return ax


def plot_drives_vs_predictor(rows, key: str, ax=None, *, label: str = ""):
    """Drives to 2 % against one predictor (``key`` a row column), coloured by controller, with a
    small vertical jitter (integers overlap).  Returns the axes."""
    import matplotlib.pyplot as plt

    from ._findings import drives

    if ax is None:
        _, ax = plt.subplots()
    rng = np.random.default_rng(0)
    for c, col in _COLOURS.items():
        pts = [(r[key], drives(r)) for r in rows if r["controller"] == c and drives(r) is not None
               and r.get(key) is not None]
        if pts:
            xv, yv = np.array(pts, float).T
            ax.plot(xv, yv + rng.uniform(-0.15, 0.15, yv.size), "o", ms=4, alpha=0.6, color=col, label=c.upper())
    ax.set_xlabel(label or key)
    ax.set_ylabel("drives to 2 % (max_iter + 1: not reached)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def plot_contraction(rows, ax=None):
    """Measured contraction (geometric mean per drive) against ILC theory's prediction from the
    played pairs, with the 1:1 line and the +-20 % band.  Returns the axes."""
    import matplotlib.pyplot as plt

    from ._findings import AGREE_TOL

    if ax is None:
        _, ax = plt.subplots()
    allv = []
    for c, col in _COLOURS.items():
        pts = [(r["rho_weighted"], r["contraction"]) for r in rows if r["controller"] == c
               and r.get("rho_weighted") is not None and r.get("contraction") is not None and r["status"] == "ok"]
        if pts:
            xv, yv = np.array(pts, float).T
            allv += list(xv) + list(yv)
            ax.plot(xv, yv, "o", ms=4, alpha=0.6, color=col, label=c.upper())
    if allv:
        lo, hi = 0.9 * min(allv), 1.1 * max(allv)
        t = np.linspace(lo, hi, 2)
        ax.plot(t, t, "k-", lw=0.8, label="1:1")
        ax.fill_between(t, t * (1 - AGREE_TOL), t * (1 + AGREE_TOL), color="k", alpha=0.08,
                        label=f"±{AGREE_TOL:.0%}")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
    ax.set_xlabel("predicted: error-weighted ρ(I − β H Ĥ⁺), H played")
    ax.set_ylabel("measured contraction per drive")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def plot_feasibility(rows, x, y, ax=None, *, title: str = ""):
    """What each point could do, over two axes: converged to 2 %, slow (ran, not to 2 % within
    max_iter), stopped at a drive limit, unstable.  Returns the axes."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    if ax is None:
        _, ax = plt.subplots()
    cells, xs, ys = _grid(rows, x, y)
    for (xl, yl), r in cells.items():
        feas = feasibility(r)
        cat = feas.split(":")[0]
        ax.add_patch(plt.Rectangle((xs.index(xl) - 0.5, ys.index(yl) - 0.5), 1, 1,
                                   color=_FEAS_COLOURS.get(cat, "0.6")))
        if ":" in feas:                                # which limit, or how the rig left its envelope
            what = feas.split(": ", 1)[1] if r["status"] == "stopped" else (r.get("limit") or feas.split(": ", 1)[1])
            ax.text(xs.index(xl), ys.index(yl), what.replace(" (plate velocity)", "")[:20], ha="center",
                    va="center", fontsize=6)
    ax.set_xlim(-0.5, len(xs) - 0.5)
    ax.set_ylim(-0.5, len(ys) - 0.5)
    ax.set_xticks(range(len(xs)), xs, rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(ys)), ys, fontsize=7)
    ax.set_title(title, fontsize=9)
    ax.legend(handles=[Patch(color=c, label=k) for k, c in _FEAS_COLOURS.items()], fontsize=6,
              loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return ax


def _ax_severity(r):
    from plant.units import IN_PER_MILE_PER_M_PER_KM

    from ._findings import severity

    rd = r["point"]["road"]
    return (1 if rd.get("profile") else 0, rd["iri_m_per_km"] * IN_PER_MILE_PER_M_PER_KM), severity(r)


def _ax_speed(r):
    return (r["point"]["speed_mps"],), r["point"]["speed_label"]


def _ax_specimen(r):
    from ._findings import specimen, specimen_label

    sp = specimen(r)
    return (sp[0], sp[1]), specimen_label(sp)


def _ax_inner(r):
    from ._findings import inner_variant

    c = r["point"]["controller"]
    k = (c.get("kdp_scale", 1.0), c.get("kp_scale", 1.0)) if c["type"] == "pid" else (abs(c["poles"][0]),)
    return k, inner_variant(r)


def _ax_imperfection(r):
    from ._findings import imperfection

    lv = r["point"].get("imperfections") or {}
    return (len(lv), sorted(lv.items())), imperfection(r)


def _ax_case(r):
    """Specimen and road of a point, for the imperfection maps."""
    from ._findings import severity, specimen

    d, s = specimen(r)
    return (d, s, r["point"]["road"]["iri_m_per_km"]), f"{'linear' if d == 0 and s == 0 else 'shipped' if d == s == 1 else f'{d:g}/{s:g}'}, {severity(r)}"


def map_figures(rows, out: Path, stem: str) -> dict[str, Path]:
    """The map's figures that the rows allow (each needs two or more values on its axes); returns
    {kind: path}.  ``severity``: drives to 2 % over road severity x speed (rows: specimen;
    columns: inner loop); ``nonlinearity``: over specimen nonlinearity x inner-loop tuning per inner
    loop; ``predictor``: drives against the best FRF measure and the best measure overall;
    ``contraction``: predicted vs measured; ``feasibility``: what stopped the points, over the
    nonlinearity/tuning grid and over the imperfection levels."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ._findings import PREDICTORS, findings as compute, is_default_inner, specimen

    made: dict[str, Path] = {}
    nominal = [r for r in rows if not (r["point"].get("imperfections") or {}) and not r["point"]["mismatch"]["nlc_model"]
               and not r["point"]["mismatch"]["spool_dynamics"]]
    ctrls = [c for c in ("pid", "nlc") if any(r["controller"] == c for r in rows)]
    # severity x speed, the rig's own tuning
    base = [r for r in nominal if is_default_inner(r)]
    specs = sorted({specimen(r) for r in base}, key=lambda s: -s[0])
    panels = [(sp, c, [r for r in base if specimen(r) == sp and r["controller"] == c]) for sp in specs for c in ctrls]
    panels = [p for p in panels if len({_ax_severity(r)[1] for r in p[2]}) > 1 and len({_ax_speed(r)[1] for r in p[2]}) > 1]
    if panels:
        n_sp = len({p[0] for p in panels})
        fig, axes = plt.subplots(n_sp, len(ctrls), figsize=(5 * len(ctrls), 3.2 * n_sp), squeeze=False)
        for ax in axes.flat:
            ax.set_visible(False)
        sp_row = {sp: i for i, sp in enumerate(sorted({p[0] for p in panels}, key=lambda s: -s[0]))}
        from ._findings import specimen_label
        for sp, c, rs in panels:
            ax = axes[sp_row[sp], ctrls.index(c)]
            ax.set_visible(True)
            plot_drives_heatmap(rs, _ax_severity, _ax_speed, ax, title=f"{c.upper()}, {specimen_label(sp)}")
        fig.suptitle("drives to 2 % over road severity x speed (L: stopped at a limit, U: unstable)", fontsize=10)
        fig.tight_layout()
        made["severity"] = out / f"{stem}_severity.png"
        fig.savefig(made["severity"], dpi=90)
        plt.close(fig)
    # specimen nonlinearity x inner-loop tuning, at the (road, speed) most of those points share
    from collections import Counter

    tuned = [r for r in nominal]
    if tuned:
        rs_key = Counter((r["point"]["road"]["iri_m_per_km"], r["point"]["speed_mps"]) for r in tuned
                         if not is_default_inner(r)).most_common(1)
        if rs_key:
            (iri, v), _ = rs_key[0]
            sel = [r for r in tuned if r["point"]["road"]["iri_m_per_km"] == iri and r["point"]["speed_mps"] == v
                   and not r["point"]["road"].get("profile")]
            ok = [c for c in ctrls if len({_ax_specimen(r)[1] for r in sel if r["controller"] == c}) > 1
                  and len({_ax_inner(r)[1] for r in sel if r["controller"] == c}) > 1]
            if ok:
                fig, axes = plt.subplots(1, len(ok), figsize=(6 * len(ok), 3.6), squeeze=False)
                for ax, c in zip(axes[0], ok):
                    plot_drives_heatmap([r for r in sel if r["controller"] == c], _ax_specimen, _ax_inner, ax,
                                        title=f"{c.upper()}: drives to 2 %, specimen x inner-loop tuning")
                fig.tight_layout()
                made["nonlinearity"] = out / f"{stem}_nonlinearity.png"
                fig.savefig(made["nonlinearity"], dpi=90)
                plt.close(fig)
                fig, axes = plt.subplots(1, len(ok), figsize=(6.5 * len(ok), 3.6), squeeze=False)
                for ax, c in zip(axes[0], ok):
                    plot_feasibility([r for r in sel if r["controller"] == c], _ax_specimen, _ax_inner, ax,
                                     title=f"{c.upper()}: feasibility, specimen x inner-loop tuning")
                imp_rows = [r for r in rows if is_default_inner(r) and r["point"]["speed_mps"] == v
                            and not r["point"]["road"].get("profile")]
                fig.tight_layout()
                made["feasibility"] = out / f"{stem}_feasibility.png"
                fig.savefig(made["feasibility"], dpi=90)
                plt.close(fig)
                if len({_ax_imperfection(r)[1] for r in imp_rows}) > 2:
                    fig, axes = plt.subplots(1, len(ctrls), figsize=(5.5 * len(ctrls), 4.2), squeeze=False)
                    for ax, c in zip(axes[0], ctrls):
                        sub = [r for r in imp_rows if r["controller"] == c]
                        varied = {_ax_case(r)[1] for r in sub if r["point"].get("imperfections")}
                        sub = [r for r in sub if _ax_case(r)[1] in varied]
                        plot_drives_heatmap(sub, _ax_case, _ax_imperfection, ax,
                                            title=f"{c.upper()}: drives to 2 % over the imperfection levels")
                    fig.tight_layout()
                    made["imperfections"] = out / f"{stem}_imperfections.png"
                    fig.savefig(made["imperfections"], dpi=90)
                    plt.close(fig)
    # predictor and contraction
    fs = compute(rows)
    best = next((f["evidence"] for f in fs if "best_frf_measure" in f.get("evidence", {})), None)
    if best:
        keys = [best["best_frf_measure"]] + ([best["best_measure"]] if best["best_measure"] != best["best_frf_measure"] else [])
        fig, axes = plt.subplots(1, len(keys), figsize=(5.5 * len(keys), 3.8), squeeze=False)
        for ax, k in zip(axes[0], keys):
            c = best["spearman"][k]["spearman"]
            plot_drives_vs_predictor(rows, k, ax, label=f"{PREDICTORS[k]} (Spearman {c:+.2f})")
        fig.tight_layout()
        made["predictor"] = out / f"{stem}_predictor.png"
        fig.savefig(made["predictor"], dpi=90)
        plt.close(fig)
    if any(r.get("rho_weighted") is not None for r in rows):
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        plot_contraction(rows, ax)
        fig.tight_layout()
        made["contraction"] = out / f"{stem}_contraction.png"
        fig.savefig(made["contraction"], dpi=90)
        plt.close(fig)
    return made
