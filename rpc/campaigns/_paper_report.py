"""Figures and ``report.md`` of ``rpc paper`` (plotting and formatting only; every number comes
from :mod:`rpc.campaigns.paper`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from plant.channels import CORNERS

from .paper import PSD_FMAX_HZ, PSD_SEGMENT_S, RGA_THRESHOLD, PaperResult, improvement_pct, sprung_psd

__all__ = ["write_paper_report"]

_COLOURS = {"nlc": "tab:blue", "pid": "tab:red", "road": "k"}
_LABELS = {"nlc": "NLC", "pid": "PID + Δp", "road": "road"}


def _f(v: Any, spec: str = ".3f") -> str:
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


# -- figures ---------------------------------------------------------------------------------------
def _fig_tuning(res: PaperResult, out: Path) -> list[str]:
    plt = _plt()
    names = []
    runs = res.tuning["_runs"]
    for axle in ("rear", "front"):
        fig, axes = plt.subplots(3, 2, figsize=(10, 7.5), sharex=True)
        for col, model in enumerate(("quarter", "full")):
            for ctl in ("nlc", "pid"):
                run = runs.get(f"{model}_{axle}_{ctl}")
                if run is None:
                    continue
                t = run["t"]
                if ctl == "nlc":
                    axes[0, col].plot(t, run["xd"] * 1e3, "k--", lw=1, label="reference")
                axes[0, col].plot(t, run["x"] * 1e3, color=_COLOURS[ctl], label=_LABELS[ctl])
                axes[1, col].plot(t, (run["xd"] - run["x"]) * 1e3, color=_COLOURS[ctl], label=_LABELS[ctl])
                axes[2, col].plot(t, run["i"] * 1e3, color=_COLOURS[ctl], label=_LABELS[ctl])
            for lim in (-1, 1):
                axes[2, col].axhline(lim * res.tuning["rated_current_ma"], color="0.6", ls=":", lw=1)
            axes[0, col].set_title(f"{axle} actuator, {model} bus")
            axes[2, col].set_xlabel("time (s)")
        axes[0, 0].set_ylabel("plate position (mm)")
        axes[1, 0].set_ylabel("error x_d − x_p (mm)")
        axes[2, 0].set_ylabel("valve current (mA)")
        axes[1, 0].set_yscale("symlog", linthresh=0.01)
        axes[1, 1].set_yscale("symlog", linthresh=0.01)
        axes[0, 0].legend(fontsize=8)
        fig.suptitle("Fig 5: tanh step (80 mm, T = 0.05 s) with the paper's tuning gains")
        fig.tight_layout()
        name = f"fig5_step_{axle}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
    return names


def _fig_interaction(res: PaperResult, out: Path) -> list[str]:
    plt = _plt()
    tr = res.interaction["_traces"]
    j = CORNERS.index("RL")
    fig, axes = plt.subplots(4, 2, figsize=(10, 8), sharex=True)
    for col, ctl in enumerate(("nlc", "pid")):
        r = tr[ctl]
        for i, c in enumerate(CORNERS):
            axes[i, col].plot(r.time, r.positions[j, i] * 1e3, color=_COLOURS[ctl])
            axes[i, col].set_ylabel(f"{c} plate (mm)")
        axes[0, col].set_title(f"{_LABELS[ctl]}: step on RL")
        axes[3, col].set_xlabel("time (s)")
    fig.suptitle("Fig 6: load-plate positions, 80 mm step on the rear-left reference (road-test gains)")
    fig.tight_layout()
    fig.savefig(out / "fig6_interaction.png", dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for col, ctl in enumerate(("nlc", "pid")):
        r = tr[ctl]
        for i, c in enumerate(CORNERS):
            axes[0, col].plot(r.time, r.rga[:, i, i] - 1.0, label=f"λ{i + 1}{i + 1} ({c})")
        axes[0, col].set_ylabel("diagonal RGA − 1")
        axes[0, col].set_title(_LABELS[ctl])
        axes[1, col].semilogy(r.time, np.abs(r.rga_number), color=_COLOURS[ctl])
        axes[1, col].axhline(RGA_THRESHOLD, color="0.5", ls=":", lw=1)
        axes[1, col].set_ylabel("RGA number")
        axes[1, col].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Fig 7: diagonal elements of the time-domain RGA and the RGA number")
    fig.tight_layout()
    fig.savefig(out / "fig7_rga.png", dpi=110)
    plt.close(fig)
    return ["fig6_interaction.png", "fig7_rga.png"]


def _fig_road(res: PaperResult, out: Path) -> list[str]:
    plt = _plt()
    lab = list(res.road["_traces"])[-1]
    tr = res.road["_traces"][lab]
    nlc, pid = tr["nlc"], tr["pid"]
    fs = nlc.outputs.fs
    t = np.arange(nlc.outputs.n_samples) / fs
    mid = t[-1] / 2
    sel = (t >= mid) & (t < mid + 2.0)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    axes[0].plot(t[sel], nlc.reference.data[3][sel] * 1e3, "k--", lw=0.9, label="road reference", zorder=3)
    for k, r in (("nlc", nlc), ("pid", pid)):
        x = r.outputs["plate_RL_pos"]
        axes[0].plot(t[sel], x[sel] * 1e3, color=_COLOURS[k], lw=1, label=_LABELS[k])
        axes[1].plot(t[sel], (r.reference.data[3] - x)[sel] * 1e3, color=_COLOURS[k], lw=1, label=_LABELS[k])
    axes[0].set_ylabel("RL plate position (mm)")
    axes[1].set_ylabel("error (mm)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Fig 8: rear-left load plate on the IRI 170 road at {lab}")
    fig.tight_layout()
    fig.savefig(out / "fig8_road_trace.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 5))
    road = tr["road"]
    for k, acc in (("road", road["body_bounce_acc"]), ("nlc", nlc.outputs["body_bounce_acc"]),
                   ("pid", pid.outputs["body_bounce_acc"])):
        f, p = sprung_psd(acc, fs)
        ax.loglog(f[1:], p[1:], color=_COLOURS[k], lw=1.2 if k != "road" else 2.0,
                  ls="-" if k != "nlc" else "--", label=_LABELS[k] + ("" if k == "road" else " (rig)"))
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("sprung-mass acceleration PSD (g²/Hz)")
    ax.set_title(f"Fig 9: sprung-mass acceleration PSD, IRI 170 road at {lab}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig9_psd.png", dpi=110)
    plt.close(fig)
    return ["fig8_road_trace.png", "fig9_psd.png"]


# -- tables ----------------------------------------------------------------------------------------
def _table1(res: PaperResult) -> list[str]:
    paper = res.paper["tracking_error_mm"]
    L = ["| speed | controller | FL | FR | RR | RL | paper FL | FR | RR | RL |", "|---|---|---|---|---|---|---|---|---|---|"]
    for lab, v in res.road["tracking_error_mm"].items():
        pp = paper.get(lab, {})
        for k in ("pid", "nlc"):
            ref = pp.get(k)
            L.append(f"| {lab} | {_LABELS[k]} | " + " | ".join(_f(x, ".4f") for x in v[k]) + " | "
                     + (" | ".join(_f(x, ".3f") for x in ref) if ref else "– | – | – | –") + " |")
        imp = [improvement_pct(p, n) for p, n in zip(v["pid"], v["nlc"])]
        pimp = [improvement_pct(p, n) for p, n in zip(pp["pid"], pp["nlc"])] if pp else [None] * 4
        L.append(f"| {lab} | NLC improvement | " + " | ".join(f"{x:.1f} %" for x in imp) + " | "
                 + " | ".join(_f(x, ".1f") + " %" for x in pimp) + " |")
    return L


def _table2(res: PaperResult) -> list[str]:
    paper = res.paper["rms_accel_g"]
    L = ["| speed | response (g) | PID + Δp | NLC | road | paper PID + Δp | NLC | road |", "|---|---|---|---|---|---|---|---|"]
    for lab, v in res.road["rms_accel_g"].items():
        pp = paper.get(lab)
        for q, name in (("sprung", "sprung mass"), ("front_unsprung", "front unsprung mass"),
                        ("rear_unsprung", "rear unsprung mass")):
            ours = " | ".join(_f(v[k][q], ".4f") for k in ("pid", "nlc", "road"))
            theirs = " | ".join(_f(pp[k][q], ".4f") for k in ("pid", "nlc", "road")) if pp else "– | – | –"
            L.append(f"| {lab} | {name} | {ours} | {theirs} |")
    L.append("")
    L.append("Rig vs road, |rig − road| / road (ours): " + "; ".join(
        f"{lab} " + ", ".join(f"{_LABELS[k]} {q.replace('_', ' ')} {100 * abs(v[k][q] - v['road'][q]) / v['road'][q]:.1f} %"
                              for k in ("pid", "nlc") for q in ("sprung", "front_unsprung", "rear_unsprung"))
        for lab, v in res.road["rms_accel_g"].items()) + ".")
    return L


def _table3(res: PaperResult) -> list[str]:
    paper = res.paper["psd_error"]
    L = ["| speed | PID + Δp | NLC | NLC improvement | paper PID + Δp | NLC | improvement |", "|---|---|---|---|---|---|---|"]
    for lab, v in res.road["psd_error"].items():
        pp = paper.get(lab)
        L.append(f"| {lab} | {_f(v['pid'], '.4f')} | {_f(v['nlc'], '.4f')} | {improvement_pct(v['pid'], v['nlc']):.1f} % | "
                 + (f"{pp['pid']:.4f} | {pp['nlc']:.4f} | {improvement_pct(pp['pid'], pp['nlc']):.1f} % |" if pp else "– | – | – |"))
    return L


def _tuning_lines(res: PaperResult) -> list[str]:
    tu = res.tuning
    g = tu["gains"]
    L = [f"Gains (paper, Fig 5 and the text after it): NLC triple poles {g['nlc_poles_rad_s'][0]:g} rad/s front, "
         f"{g['nlc_poles_rad_s'][3]:g} rad/s rear; PID K_P {g['pid_kp_ma_per_cm'][0]:g} mA/cm front, "
         f"{g['pid_kp_ma_per_cm'][3]:g} mA/cm rear, K_Δp {g['pid_kdp_ma_per_mpa'][0]:g} mA/MPa, K_I = K_D = 0.",
         "",
         "| actuator | bus | controller | peak error (mm) | final error (mm) | peak current (mA) | reaches ±9 mA | stable |",
         "|---|---|---|---|---|---|---|---|"]
    for axle in ("rear", "front"):
        for model in ("quarter", "full"):
            for ctl in ("nlc", "pid"):
                f = tu["figures"][f"{model}_{axle}_{ctl}"]
                if f.get("stopped"):
                    L.append(f"| {axle} | {model} | {_LABELS[ctl]} | stopped: {f['stopped']} | | | | no |")
                    continue
                L.append(f"| {axle} | {model} | {_LABELS[ctl]} | {f['peak_error_mm']:.4g} | {f['final_error_mm']:.3g} | "
                         f"{f['peak_current_ma']:.2f} | {'yes' if f['saturated'] else 'no'} | {'yes' if f['stable'] else 'no'} |")
    L += ["", "Gain limits, same 80 mm step (bisection on a log scale, "
          f"{tu['step']['duration_s']:g} s runs; PID with K_Δp = {g['pid_limit_kdp_ma_per_mpa']:g} mA/MPa):", "",
          "| actuator | bus | largest stable PID K_P (mA/cm) | fastest NLC pole without saturating (rad/s) | what limits the NLC |",
          "|---|---|---|---|---|"]
    for axle in ("rear", "front"):
        for model in ("quarter", "full"):
            li = tu["limits"][f"{model}_{axle}"]
            L.append(f"| {axle} | {model} | {li['pid_max_stable_kp_ma_per_cm']:.1f}"
                     f"{'' if li['pid_limit_bracketed'] else ' (search edge)'} | "
                     f"{li['nlc_fastest_unsaturated_pole_rad_s']:.0f}{'' if li['nlc_limit_bracketed'] else ' (search edge)'} | "
                     f"{li['nlc_limit_reason']} |")
    return L


def _interaction_lines(res: PaperResult) -> list[str]:
    ctl = res.interaction["controllers"]
    L = ["| controller | stepped | most disturbed plate | its peak / stepped plate's peak | side to side | "
         "within 80 um of rest after (s) |", "|---|---|---|---|---|---|"]
    for k, c in ctl.items():
        for j, s in c["per_step"].items():
            st = f"not within the {c['duration_s']:g} s record" if not np.isfinite(s["settle_s"]) else f"{s['settle_s']:.2f}"
            L.append(f"| {_LABELS[k]} | {j} | {s['most_disturbed']} | {s['peak_ratio']:.2e} | "
                     f"{'yes' if s['side_to_side'] else 'no'} | {st} |")
    L += ["", "| controller | RGA number peak | at (s after the step starts) | below 10 % of its peak after (s) | "
          f"stays below {RGA_THRESHOLD:g} after (s) | final |", "|---|---|---|---|---|---|"]
    for k, c in ctl.items():
        L.append(f"| {_LABELS[k]} | {_f(c['rga_number_peak'], '.2e')} | {c['rga_number_peak_time_s']:.3f} | "
                 f"{_f(c['rga_number_to_10pct_of_peak_s'], '.3f')} | {c['rga_number_decay_s']:.3f} | {_f(c['rga_number_final'], '.2e')} |")
    return L


def _sensitivity_lines(res: PaperResult) -> list[str]:
    L = ["| case | what changes | FL | FR | RR | RL |", "|---|---|---|---|---|---|"]
    for r in res.sensitivity:
        if r["tracking_error_mm"] is None:
            L.append(f"| {r['case']} | {r['what']} | unstable: {r['stopped']} | | | |")
        else:
            L.append(f"| {r['case']} | {r['what']} | " + " | ".join(f"{x:.4f}" for x in r["tracking_error_mm"]) + " |")
    return L


# -- the reading of each part, from its numbers ---------------------------------------------------
def _tuning_text(res: PaperResult) -> str:
    lim = res.tuning["limits"]
    lowered = [a for a in ("front", "rear") if lim[f"full_{a}"]["pid_max_stable_kp_ma_per_cm"]
               < 0.8 * lim[f"quarter_{a}"]["pid_max_stable_kp_ma_per_cm"]]
    if lowered:
        t = (f"As the paper found, the full bus lowers the PID's stable K_P ({', '.join(lowered)} "
             "actuators): the quarter bus ignores the body's cross-coupling.")
    else:
        t = ("The paper found PID gains tuned on the quarter bus unstable on the full bus; here the full "
             "bus does not lower the stable K_P by more than 20 % on either axle, so the limit is the "
             "actuator's own loop (its hydraulic mode, docs/model.md), not the body's cross-coupling, "
             "and the quarter bus is a fair tuning model.")
    reasons = sorted({li["nlc_limit_reason"] for li in lim.values()})
    return t + f"  What stops faster NLC poles: {' and '.join(reasons)} (per actuator in the table above)."


def _interaction_text(res: PaperResult) -> str:
    ctl = res.interaction["controllers"]
    out = []
    peaks = {k: c["rga_number_peak"] or 0.0 for k, c in ctl.items()}
    if all(p < RGA_THRESHOLD for p in peaks.values()):
        out.append(f"The RGA number never reaches {RGA_THRESHOLD:g} (peaks " + ", ".join(
            f"{_LABELS[k]} {p:.1e}" for k, p in peaks.items()) + "), so `rga_number_decay_s` is 0.")
    for k, c in ctl.items():
        off = [j for j, st in c["per_step"].items() if not st["side_to_side"]]
        if off:
            kp = c.get("kp_ma_per_cm")
            why = ""
            if kp:
                why = (f"; its rear loops have K_P {kp[3]:g} mA/cm against {kp[0]:g} mA/cm at the front, "
                       "so a load change moves a rear plate more")
            out.append(f"Under {_LABELS[k]} the most disturbed plate is not the side-to-side partner for "
                       "steps on " + ", ".join(f"{j} (→ {c['per_step'][j]['most_disturbed']})" for j in off)
                       + why + ".")
        settle = c["disturbance_settle_s"]
        out.append(f"{_LABELS[k]}: other plates at most {c['strongest_coupling']['peak_ratio']:.1e} of the "
                   "stepped plate's motion; back within 80 µm of rest " + (f"after {settle:.2f} s" if np.isfinite(settle)
                                                         else f"not within the {c['duration_s']:g} s record")
                   + f" (step rise time {c['rise_time_s']:.2f} s).")
        inverse = {j: st["moves_against_step"] for j, st in c["per_step"].items() if st["moves_against_step"]}
        if inverse:
            out.append(f"Inverse response under {_LABELS[k]} (first move against the step): " + "; ".join(
                f"{j} step: {', '.join(v)}" for j, v in inverse.items()) + ".")
    return "  ".join(out)


def _sensitivity_text(res: PaperResult) -> str:
    rows = {r["case"]: r for r in res.sensitivity}
    lab = res.settings["speeds"][-1]
    out = ["Our NLC has the paper's perfect model knowledge and is fed the reference's first three "
           "derivatives from a quintic spline of the drive; the rows above take that away step by step."]
    vel = rows.get("velocity feed-forward only")
    paper = res.paper["tracking_error_mm"].get(lab, {}).get("nlc")
    if vel and vel["tracking_error_mm"] and paper:
        ratio = [p / e for p, e in zip(paper, vel["tracking_error_mm"])]
        out.append(f"With velocity feed-forward only, the paper's NLC errors at {lab} are "
                   f"{min(ratio):.1f}-{max(ratio):.1f} times ours, against "
                   f"{min(p / e for p, e in zip(paper, rows['as shipped']['tracking_error_mm'])):.0f}-"
                   f"{max(p / e for p, e in zip(paper, rows['as shipped']['tracking_error_mm'])):.0f} "
                   "times as shipped: the reference derivatives explain most of the gap (a reading we cannot "
                   "check against the paper's implementation).")
    unstable = [r["case"] for r in res.sensitivity if r["tracking_error_mm"] is None]
    if unstable:
        out.append("Runs that left the rig's envelope: " + ", ".join(unstable) + ".")
    return "  ".join(out)


def write_paper_report(res: PaperResult, out_dir: str | Path, *, command: str = "rpc paper") -> Path:
    """Draw the figures and write ``out_dir/report.md``; returns its path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs: list[str] = []
    L = ["# The paper's inner-loop results on our simulator", "",
         f"Written by `{command}` in {res.wall_time_s:.1f} s.  Every number in our columns was computed by this "
         "run; the paper's columns are quoted from its Tables 1-3 (`data/paper_results.toml`).  Our bus, "
         "actuators and road are our own (docs/model.md, docs/roads.md), so compare directions and ratios, "
         "not digits.", "",
         f"Rig of the interaction and road parts: **{res.settings.get('rig', 'ideal')}**"
         + (" (data/realistic.toml: valve spool, control delay, noisy sensors, DAQ chain, oil warm-up; "
            "the NLC's poles designed for the valve and the delay and its model built from nameplate "
            "values, docs/realistic.md)" if res.settings.get("rig") == "realistic"
            else " (the model as the paper states it)")
         + ".  The tuning part runs the paper's quarter-bus model, the sensitivity part the ideal rig.",
         "", "## Findings", "",
         "| the paper says | on our rig | evidence |", "|---|---|---|"]
    for f in res.findings():
        L.append(f"| {f['claim']} | {'holds' if f['holds'] else '**does not hold**'} | {f['evidence']} |")
    if res.tuning:
        figs += _fig_tuning(res, out)
        L += ["", "## 1. Tuning on the quarter bus (Fig 5)", "",
              "Front and rear quarter buses derived from the full bus (the corner's static share of the body, "
              "half an axle, the corner's own air spring, damper and tyre; plant/_quarter.py) on the rig's "
              "actuator, then the same gains on the full bus with only that actuator stepped.", ""]
        L += _tuning_lines(res)
        L += ["", "![rear step](fig5_step_rear.png)", "", "![front step](fig5_step_front.png)", "",
              _tuning_text(res)]
    if res.interaction:
        figs += _fig_interaction(res, out)
        L += ["", "## 2. Interaction between the loops (Fig 6-7)", "",
              "From rest each actuator's reference is stepped in turn (80 mm, T = 0.05 s) with zero reference on "
              "the others; road-test gains.  Time-domain RGA of Eq 29-32 from integral deviations "
              "(innerloop/interaction.py).", ""]
        L += _interaction_lines(res)
        L += ["", "![interaction](fig6_interaction.png)", "", "![RGA](fig7_rga.png)", "",
              _interaction_text(res)]
    if res.road:
        figs += _fig_road(res, out)
        rd = res.road["road"]
        iri = rd["iri_in_per_mile"]
        L += ["", "## 3. Road tracking (Tables 1-3, Fig 8-9)", "",
              f"Default road: {rd['length_m']:g} m, IRI left {iri.get('left', float('nan')):.1f} / right "
              f"{iri.get('right', float('nan')):.1f} in/mile; road-test gains (data/rig.toml), tuned at 35 mph and "
              "reused at 55 mph; the same wheel inputs drive the bus directly (\"on the road\").", "",
              "**Table 1.** Euclidean load-plate position error (mm, Eq 34), ours beside the paper's.", ""]
        L += _table1(res)
        L += ["", "**Table 2.** rms accelerations (g, Eq 33): sprung mass at the c.g., unsprung masses at the "
              "axle centre.  The paper's 0.0538 (NLC, front unsprung, 55 mph) is printed so; beside 0.54 and "
              "0.52 it reads as 0.538.", ""]
        L += _table2(res)
        L += ["", "**Table 3.** Euclidean error of the sprung-mass acceleration PSD ((g²/Hz)·1e-6): rms over the "
              f"Welch lines 0-{PSD_FMAX_HZ:g} Hz ({PSD_SEGMENT_S:g} s Hann segments, 50 % overlap).", ""]
        L += _table3(res)
        L += ["", "![road trace](fig8_road_trace.png)", "", "![PSD](fig9_psd.png)"]
    if res.sensitivity:
        L += ["", "## Why our NLC tracks far better than the paper's", "",
              f"NLC road tracking (mm) at {res.settings['speeds'][-1]} as our rig's assumptions are taken away one "
              "at a time:", ""]
        L += _sensitivity_lines(res)
        L += ["", _sensitivity_text(res)]
    L += ["", "## Settings", "", "```", *[f"{k}: {v}" for k, v in res.settings.items()], "```", ""]
    path = out / "report.md"
    path.write_text("\n".join(L))
    return path
