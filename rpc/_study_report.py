"""Figures and ``report.md`` of ``rpc study`` (plotting only; the numbers come from
:mod:`rpc.study`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .study import StudyResult

__all__ = ["write_report", "plot_iterations_vs_tracking", "plot_floor_vs_distortion"]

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


def write_report(res: StudyResult, out_dir: str | Path, *, command: str = "rpc study") -> Path:
    """``DIR/report.md`` and ``DIR/study.png``: the figure and the table of the grid."""
    out = Path(out_dir)
    rows = res.rows
    fig = figure(rows, out / "study.png", f"study {res.spec.name}: {len(rows)} point(s)")
    s = res.spec.settings
    lines = [f"# Study `{res.spec.name}`", "",
             f"Made by `{command}` from `{res.spec.source}`: {len(res.spec.points)} grid point(s), "
             f"{len(res.executed)} run now, {len(res.skipped)} taken from the table, "
             f"{len(res.lost)} lost; {res.wall_time_s:.1f} s wall. Table: `{Path(res.results_file).name}`.", "",
             f"Settings: the **{s.get('rig', 'ideal')}** rig, {s['method']} law, β {s['gain']:g}, at most {s['max_iter']} iterations (down to "
             f"{s['floor_tol_pct']:g} % to see the floor), band {s['band_hz'][0]:g}-{s['band_hz'][1]:g} Hz; "
             f"identification: multisine BLA, {s['ident_realisations']} realisations of "
             f"{s['ident_period_s']:g} s, seed {s['ident_seed']}.", "",
             f"![study]({fig.name})", "",
             "Left and middle: iterations (drives played; u0 is 1) to 5 % and 2 % worst-channel rms error "
             "against the inner loop's tracking error on the road (the road's wheel inputs played as the "
             "drive; Euclidean load-plate error of the worst actuator). Right: the error floor (lowest "
             "worst-channel error reached) against the BLA's nonlinear distortion (worst spindle channel). "
             "Colour: controller; marker: model mismatch.", "",
             "| point | status | tracking FL/FR/RR/RL (mm) | distortion (dB) | to 5 % | to 2 % | "
             "contraction | floor (%) | final (%) | time (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        te = r.get("tracking_error_mm")
        tes = "/".join(f"{te[c]:.3g}" for c in te) if te else "–"
        lines.append(f"| {r['label']} | {r['status']} | {tes} | {_fmt(r.get('distortion_db_max'), '.1f')} | "
                     f"{_fmt(r.get('iterations_to_5pct'), 'd')} | {_fmt(r.get('iterations_to_2pct'), 'd')} | "
                     f"{_fmt(r.get('contraction'), '.3f')} | {_fmt(r.get('floor_pct'), '.2f')} | "
                     f"{_fmt(r.get('final_error_pct'), '.2f')} | {_fmt(r.get('run_time_s'), '.1f')} |")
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
