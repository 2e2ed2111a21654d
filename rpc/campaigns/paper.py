"""The paper's inner-loop results, reproduced on our simulator (``rpc paper``, issue 4).

Three parts, each a function returning JSON-ready figures plus the traces the report plots:

1. :func:`tuning_study` (paper Fig 5): the tanh step of Eq 28 (80 mm, T = 0.05 s) on the front and
   rear quarter buses (:class:`innerloop.quarter.QuarterRig`) with the paper's tuning gains, the
   same gains on the full bus, and the gain limits on both (largest stable PID K_P, fastest NLC
   pole that does not saturate the valve), which is where the paper saw quarter-bus gains fail.
2. :func:`interaction_study` (Fig 6-7): each actuator stepped in turn under the road-test gains,
   the time-domain RGA (Eq 29-32, :func:`innerloop.interaction.time_domain_rga`), the strongest
   coupling and how fast the RGA number decays.
3. :func:`road_study` (Tables 1-3, Fig 8-9): the default IRI 170 in/mile road, 500 m, at each
   speed, played on the rig under both controllers with the road-test gains and driven directly
   under the bus: Euclidean plate error (Eq 34), rms accelerations (Eq 33) and the Euclidean
   error of the sprung-mass acceleration PSD.

:func:`sensitivity_study` asks why our NLC tracks far better than the paper's.  The paper's own
numbers are read from ``data/paper_results.toml``; :mod:`rpc.campaigns._paper_report` writes the report.
See docs/paper.md.
"""

from __future__ import annotations

import dataclasses
import math
import time
import tomllib
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from plant.channels import CORNERS
from plant.units import IN_PER_MILE_PER_M_PER_KM

from .._json import jsonable
from plant.errors import InputError
from plant.imperfections import DEFAULT_RIG, RIG_NAMES

__all__ = ["PaperResult", "run_paper", "tuning_study", "interaction_study", "road_study",
           "sensitivity_study", "paper_values", "improvement_pct", "psd_error", "rms_accelerations",
           "GRAVITY", "STEP_AMPLITUDE", "STEP_T", "PSD_SEGMENT_S", "PSD_FMAX_HZ"]

GRAVITY = 9.80665           # m/s^2 per g
STEP_AMPLITUDE = 0.08       # m, Fig 5-7
STEP_T = 0.05               # s, smoothing of Eq 28
STEP_T0 = 0.25              # s, centre of the step
PSD_SEGMENT_S = 4.0         # Welch segments (0.25 Hz lines), Hann, 50 % overlap
PSD_FMAX_HZ = 50.0          # Table 3 sums the lines 0 .. 50 Hz
RGA_THRESHOLD = 0.1
SIDE_PARTNER = {"FL": "FR", "FR": "FL", "RR": "RL", "RL": "RR"}

Progress = Callable[[str], None]


def paper_values() -> dict[str, Any]:
    """The paper's Tables 1-3 and claims (``data/paper_results.toml``)."""
    from plant.parameters import data_dir

    with open(data_dir() / "paper_results.toml", "rb") as f:
        return tomllib.load(f)


def improvement_pct(pid: float, nlc: float) -> float:
    """Reduction of an error by NLC relative to PID + dp, in % (positive: NLC smaller)."""
    return 100.0 * (pid - nlc) / pid if pid > 0 else float("nan")


# -- part 1: tuning on the quarter bus -------------------------------------------------------------
def _step_run(model: str, controller, corner: int, duration: float):
    """Plate position, reference and valve current (each (n,)) of ``corner`` for the 80 mm step
    (quarter bus: all four quarters stepped, they are independent; full bus: that corner only).
    Returns None when the run left the actuator's envelope (the message instead)."""
    from innerloop import Rig, RigLimitError
    from innerloop.quarter import QuarterRig
    from innerloop.references import step_reference

    rig = QuarterRig(controller) if model == "quarter" else Rig(controller)
    n = int(round(duration * rig.fs))
    ref = step_reference(n, rig.fs, None if model == "quarter" else corner, STEP_AMPLITUDE, STEP_T0, STEP_T)
    try:
        res = rig.simulate(reference=ref)
    except RigLimitError as exc:
        return None, str(exc)
    if model == "quarter":
        x, i = res.channels["plate_pos"][corner], res.channels["valve_current"][corner]
    else:
        c = CORNERS[corner]
        x, i = res.outputs[f"plate_{c}_pos"], res.outputs[f"valve_{c}_current"]
    return {"t": np.arange(n) / rig.fs, "x": x, "xd": ref[corner, 0], "i": i}, ""


def _stable(run) -> bool:
    """A step run is stable when it stayed in the envelope and its current ripple decays: the rms
    of the current's sample-to-sample change over the last 0.25 s is below that over 0.25 s just
    after the step has settled, or negligible (< 1 uA)."""
    if run is None:
        return False
    di = np.abs(np.diff(run["i"]))
    t = run["t"][1:]
    late = di[t > t[-1] - 0.25]
    mid = di[(t > STEP_T0 + 6 * STEP_T) & (t < STEP_T0 + 6 * STEP_T + 0.25)]
    r_late, r_mid = float(np.sqrt(np.mean(late ** 2))), float(np.sqrt(np.mean(mid ** 2)))
    return r_late < 1e-6 or r_late <= r_mid


def _step_figures(run, i_max: float) -> dict[str, Any]:
    e = run["xd"] - run["x"]
    return {"peak_error_mm": float(np.max(np.abs(e)) * 1e3),
            "final_error_mm": float(e[-1] * 1e3),
            "peak_current_ma": float(np.max(np.abs(run["i"])) * 1e3),
            "saturated": bool(np.max(np.abs(run["i"])) >= i_max * (1 - 1e-9))}


def _bisect(ok: Callable[[float], bool], lo: float, hi: float, steps: int) -> tuple[float, bool]:
    """Largest value in [lo, hi] (log scale) with ``ok``; (value, bracketed?).  Assumes ok(lo)."""
    if not ok(lo):
        return lo, False
    if ok(hi):
        return hi, False
    for _ in range(steps):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo, True


def tuning_study(*, duration: float = 1.0, limit_steps: int = 8, progress: Progress | None = None
                 ) -> dict[str, Any]:
    """Part 1 (Fig 5).  ``duration`` s per step run; ``limit_steps`` bisection steps per limit."""
    from innerloop import NLC, PID
    from plant.parameters import MA_PER_CM, MA_PER_MPA, default_actuator

    if duration < 1.0:
        raise InputError(f"step runs of {duration:g} s are too short to judge stability (>= 1 s)")
    say = progress or (lambda m: None)
    i_max = default_actuator().rated_current
    ctrls = {"nlc": NLC.paper_tuning(), "pid": PID.paper_tuning()}
    runs: dict[str, Any] = {}
    figures: dict[str, Any] = {}
    say("tuning: tanh steps on the quarter and full bus ...")
    for axle, corner in (("front", 0), ("rear", 3)):
        for name, c in ctrls.items():
            for model in ("quarter", "full"):
                run, msg = _step_run(model, c, corner, duration)
                key = f"{model}_{axle}_{name}"
                runs[key] = run
                figures[key] = ({**_step_figures(run, i_max), "stable": _stable(run), "stopped": ""}
                                if run is not None else {"stable": False, "stopped": msg})
    say("tuning: gain limits on the quarter and full bus ...")
    kdp = PID.paper_tuning().kdp
    limits: dict[str, Any] = {}
    for axle, corner in (("front", 0), ("rear", 3)):
        for model in ("quarter", "full"):
            def pid_ok(kp_ma_cm: float) -> bool:
                c = PID(kp=(kp_ma_cm * MA_PER_CM,) * 4, kdp=kdp)
                return _stable(_step_run(model, c, corner, duration)[0])

            def nlc_ok(p: float) -> bool:
                run = _step_run(model, NLC((-p,) * 4), corner, duration)[0]
                return run is not None and _stable(run) and not _step_figures(run, i_max)["saturated"]

            kp, kp_b = _bisect(pid_ok, 1.0, 400.0, limit_steps)
            pole, pole_b = _bisect(nlc_ok, 50.0, 5000.0, limit_steps)
            beyond = _step_run(model, NLC((-pole * 1.05,) * 4), corner, duration)[0]
            reason = "instability" if beyond is None or not _stable(beyond) else "saturation"
            limits[f"{model}_{axle}"] = {"pid_max_stable_kp_ma_per_cm": kp, "pid_limit_bracketed": kp_b,
                                         "nlc_fastest_unsaturated_pole_rad_s": -pole,
                                         "nlc_limit_bracketed": pole_b,
                                         "nlc_limit_reason": reason}
    gains = {"nlc_poles_rad_s": list(ctrls["nlc"].poles),
             "pid_kp_ma_per_cm": [v / MA_PER_CM for v in ctrls["pid"].kp],
             "pid_kdp_ma_per_mpa": [v / MA_PER_MPA for v in kdp],
             "pid_ki": 0.0, "pid_kd": 0.0, "pid_limit_kdp_ma_per_mpa": kdp[0] / MA_PER_MPA}
    return {"figures": figures, "limits": limits, "gains": gains, "rated_current_ma": i_max * 1e3,
            "step": {"amplitude_mm": STEP_AMPLITUDE * 1e3, "T_s": STEP_T, "t0_s": STEP_T0,
                     "duration_s": duration}, "_runs": runs}


# -- part 2: interaction ---------------------------------------------------------------------------
def _first_move(x: np.ndarray) -> float:
    """Sign (+1/-1) of a plate's first excursion beyond 10 % of its peak deviation (0: none);
    the stepped reference goes up, so -1 is an inverse response."""
    big = np.where(np.abs(x) >= 0.1 * np.max(np.abs(x)))[0]
    return float(np.sign(x[big[0]])) if big.size and np.max(np.abs(x)) > 0 else 0.0


SETTLE_FRACTION = 1e-3     # a disturbed plate has settled within 0.1 % of the step (80 um)


def interaction_study(*, duration: float = 2.0, rig: str = DEFAULT_RIG,
                      progress: Progress | None = None) -> dict[str, Any]:
    """Part 2 (Fig 6-7) with the road-test tuning of ``rig`` (data/rig.toml; the realistic rig's
    NLC poles and K_dp reading from data/realistic.toml)."""
    from innerloop import PID, make_rig
    from innerloop.interaction import settle_time, time_domain_rga
    from plant.parameters import MA_PER_CM

    say = progress or (lambda m: None)
    out: dict[str, Any] = {"controllers": {}, "_traces": {}}
    rig_name = rig
    for name in ("nlc", "pid"):
        say(f"interaction: stepping each actuator in turn ({name}, {rig_name} rig) ...")
        rig = make_rig(name, rig_name)
        c = rig.controller
        res = time_domain_rga(c, amplitude=STEP_AMPLITUDE, T=STEP_T, t0=STEP_T0, duration=duration, rig=rig)
        peak = np.abs(res.positions).max(axis=2)           # (stepped j, plate i)
        per_step = {}
        start = res.step_start
        settled = SETTLE_FRACTION * STEP_AMPLITUDE
        for j, cj in enumerate(CORNERS):
            ratios = {CORNERS[i]: float(peak[j, i] / peak[j, j]) for i in range(4) if i != j}
            worst = max(ratios, key=ratios.get)
            per_step[cj] = {"most_disturbed": worst, "peak_ratio": ratios[worst], "ratios": ratios,
                            "side_to_side": worst == SIDE_PARTNER[cj],
                            "moves_against_step": [CORNERS[i] for i in range(4)
                                                   if i != j and _first_move(res.positions[j, i]) < 0],
                            "settle_s": settle_time(res.time, res.positions[j, CORNERS.index(worst)], settled, start)}
        stepped, other, ratio = res.strongest_coupling()
        settle = max(settle_time(res.time, res.positions[j, i], settled, start)
                     for j in range(4) for i in range(4) if i != j)
        decay = res.rga_decay_time(RGA_THRESHOLD)
        fin = np.isfinite(res.rga_number)
        num = np.where(fin, res.rga_number, 0.0)
        k_peak = int(np.argmax(num))
        rel = settle_time(res.time, num, 0.1 * num[k_peak], start)
        out["controllers"][name] = {
            "strongest_coupling": {"stepped": stepped, "disturbed": other, "peak_ratio": ratio,
                                   "side_to_side": other == SIDE_PARTNER[stepped]},
            "per_step": per_step,
            "rga_number_decay_s": decay,
            "rga_number_peak": float(np.nanmax(res.rga_number)) if fin.any() else None,
            "rga_number_final": float(res.rga_number[fin][-1]) if fin.any() else None,
            "rga_number_peak_time_s": float(res.time[k_peak] - start),
            "rga_number_to_10pct_of_peak_s": rel,
            "step_start_s": start, "duration_s": duration,
            "rise_time_s": res.rise_time,
            "decays_within_rise_time": bool(decay <= res.rise_time),
            "disturbance_settle_s": settle,
            "disturbance_settles_within_rise_time": bool(settle <= res.rise_time),
            "controller": c.describe(),
            "kp_ma_per_cm": [v / MA_PER_CM for v in c.kp] if isinstance(c, PID) else None,
        }
        out["_traces"][name] = res
    return out


# -- part 3: road tracking -------------------------------------------------------------------------
def rms_accelerations(outputs) -> dict[str, float]:
    """rms (Eq 33, g) of the sprung-mass (body bounce at the c.g.) and of the front and rear
    unsprung-mass (axle centre: mean of the two spindles) vertical accelerations."""
    bounce = outputs["body_bounce_acc"]
    front = 0.5 * (outputs["spindle_FL_acc"] + outputs["spindle_FR_acc"])
    rear = 0.5 * (outputs["spindle_RR_acc"] + outputs["spindle_RL_acc"])
    rms = lambda x: float(np.sqrt(np.mean(x ** 2)) / GRAVITY)  # noqa: E731
    return {"sprung": rms(bounce), "front_unsprung": rms(front), "rear_unsprung": rms(rear)}


def sprung_psd(acc: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD (g^2/Hz) of a sprung-mass acceleration (m/s^2), lines up to 50 Hz."""
    from scipy.signal import welch

    f, p = welch(acc / GRAVITY, fs=fs, nperseg=int(round(PSD_SEGMENT_S * fs)), window="hann")
    keep = f <= PSD_FMAX_HZ
    return f[keep], p[keep]


def psd_error(rig_acc: np.ndarray, road_acc: np.ndarray, fs: float) -> float:
    """Euclidean error (rms over the frequency lines) between two PSDs, in (g^2/Hz) x 1e-6."""
    n = min(rig_acc.size, road_acc.size)
    _, a = sprung_psd(rig_acc[:n], fs)
    _, b = sprung_psd(road_acc[:n], fs)
    return float(np.sqrt(np.mean((a - b) ** 2)) * 1e6)


def _road_inputs(speed_mps: float, length_m: float):
    from plant.parameters import default_bus, default_rig_settings
    from plant.road import paper_road, wheel_inputs

    bus = default_bus()
    prof = paper_road(length_m=length_m)
    return prof, wheel_inputs(prof, speed_mps, bus.wheelbase, fs=default_rig_settings().control_rate)


def road_study(speeds: Sequence[str] = ("35mph", "55mph"), *, length_m: float = 500.0,
               rig: str = DEFAULT_RIG, progress: Progress | None = None) -> dict[str, Any]:
    """Part 3 (Tables 1-3, Fig 8-9): the default road at each speed, on ``rig`` and on the road."""
    from innerloop import make_rig
    from plant.on_road import simulate_road
    from plant.units import parse_speed

    from .compare import speed_label

    say = progress or (lambda m: None)
    out: dict[str, Any] = {"tracking_error_mm": {}, "psd_error": {}, "rms_accel_g": {}, "speeds": {},
                           "_traces": {}}
    iri = None
    for s in speeds:
        lab = speed_label(s)
        v = parse_speed(s)
        say(f"road: {length_m:g} m at {s} on the road and on the rig ...")
        prof, w = _road_inputs(v, length_m)
        iri = prof.iri_tracks()
        road = simulate_road(w).outputs
        rows = {"road": road}
        for name in ("nlc", "pid"):
            rows[name] = make_rig(name, rig).simulate(w)
        out["tracking_error_mm"][lab] = {k: [float(e * 1e3) for e in rows[k].tracking_error()]
                                         for k in ("nlc", "pid")}
        out["rms_accel_g"][lab] = {k: rms_accelerations(rows[k] if k == "road" else rows[k].outputs)
                                   for k in ("nlc", "pid", "road")}
        out["psd_error"][lab] = {k: psd_error(rows[k].outputs["body_bounce_acc"], road["body_bounce_acc"],
                                              road.fs) for k in ("nlc", "pid")}
        out["speeds"][lab] = {"speed_mps": v, "duration_s": w.duration,
                              "liftoff_s": {k: [float(x) for x in rows[k].liftoff_time] for k in ("nlc", "pid")}}
        out["_traces"][lab] = {"road": road, "nlc": rows["nlc"], "pid": rows["pid"], "inputs": w}
    out["road"] = {"length_m": length_m, "iri_m_per_km": iri,
                   "iri_in_per_mile": {k: x * IN_PER_MILE_PER_M_PER_KM for k, x in (iri or {}).items()}}
    return out


# -- why our NLC is better than the paper's --------------------------------------------------------
def sensitivity_study(speed: str = "55mph", *, length_m: float = 500.0, wheel_inputs=None,
                      progress: Progress | None = None) -> list[dict[str, Any]]:
    """NLC road tracking (mm, FL FR RR RL) as the assumptions of our rig are taken away one by one:
    the reference's feed-forward derivatives, the control rate, the valve's own dynamics.
    ``wheel_inputs``: the road's at the control rate if already made (:func:`road_study`)."""
    from innerloop import NLC, PID, Rig, RigLimitError
    from innerloop.references import reference_from_drive
    from plant.parameters import default_actuator, default_rig_settings
    from plant.units import parse_speed

    say = progress or (lambda m: None)
    say(f"sensitivity: NLC road tracking at {speed} under changed assumptions ...")
    w = wheel_inputs if wheel_inputs is not None else _road_inputs(parse_speed(speed), length_m)[1]
    st = default_rig_settings()
    rows: list[dict[str, Any]] = []

    def record(label: str, what: str, make: Callable[[], Any]) -> None:
        try:
            err = [float(e * 1e3) for e in make().tracking_error()]
            rows.append({"case": label, "what": what, "tracking_error_mm": err, "stopped": ""})
        except RigLimitError as exc:
            rows.append({"case": label, "what": what, "tracking_error_mm": None, "stopped": str(exc)})

    rig = Rig(NLC.paper_road())
    ref = reference_from_drive(w.data, w.fs, rig.fs)
    for keep, label, what in ((4, "as shipped", "x_d and its first three derivatives fed forward, 5 kHz"),
                              (3, "no jerk feed-forward", "x_d''' = 0 in Eq 19"),
                              (2, "velocity feed-forward only", "x_d'' = x_d''' = 0"),
                              (1, "no feed-forward", "x_d only: v = -k1 e - k2 v_p - k3 a_p")):
        r = ref.copy()
        r[:, keep:, :] = 0.0
        record(label, what, lambda r=r: rig.simulate(reference=r))
    for rate, sub in ((2000.0, 3), (1000.0, 5)):
        s2 = dataclasses.replace(st, control_rate=rate, substeps=sub)
        record(f"control rate {rate / 1e3:g} kHz", f"controller sampled at {rate:g} Hz ({sub} RK3 sub-steps)",
               lambda s2=s2: Rig(NLC.paper_road(), settings=s2).simulate(w))
    act = default_actuator().replace(spool_dynamics=True)
    record("unmodelled valve dynamics", f"spool {act.spool_natural_frequency:g} Hz, "
           f"zeta {act.spool_damping_ratio:g}, not in the NLC's model",
           lambda: Rig(NLC.paper_road(), actuator=act).simulate(w))
    record("PID + dp, unmodelled valve dynamics", "for comparison",
           lambda: Rig(PID.paper_road(), actuator=act).simulate(w))
    return rows


# -- all parts ------------------------------------------------------------------------------------
@dataclass
class PaperResult:
    """The three parts, the sensitivity rows and the paper's values."""

    tuning: dict[str, Any] | None
    interaction: dict[str, Any] | None
    road: dict[str, Any] | None
    sensitivity: list[dict[str, Any]] | None
    paper: dict[str, Any]
    settings: dict[str, Any]
    wall_time_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def findings(self) -> list[dict[str, Any]]:
        """The paper's findings, each checked on our numbers: claim, holds?, evidence."""
        out: list[dict[str, Any]] = []
        claims = self.paper["claims"]
        if self.road:
            imp = {lab: [improvement_pct(p, n) for p, n in zip(v["pid"], v["nlc"])]
                   for lab, v in self.road["tracking_error_mm"].items()}
            worst = min(min(x) for x in imp.values())
            tp = self.paper["tracking_error_mm"]
            theirs = min((improvement_pct(a, b) for lab in imp if lab in tp
                          for a, b in zip(tp[lab]["pid"], tp[lab]["nlc"])), default=None)
            out.append({"claim": f"NLC improves load-plate tracking by more than "
                                 f"{claims['tracking_improvement_pct']:g} % on every actuator at every speed",
                        "holds": bool(worst > claims["tracking_improvement_pct"]),
                        "evidence": f"smallest improvement {worst:.1f} %" + (
                            "" if theirs is None else f" (the paper's own Table 1: smallest {theirs:.1f} %)")})
            pimp = {lab: improvement_pct(v["pid"], v["nlc"]) for lab, v in self.road["psd_error"].items()}
            w2 = min(pimp.values())
            out.append({"claim": f"NLC reduces the sprung-mass PSD error by more than "
                                 f"{claims['psd_improvement_pct']:g} %",
                        "holds": bool(w2 > claims["psd_improvement_pct"]),
                        "evidence": ", ".join(f"{k} {v:.1f} %" for k, v in pimp.items())})
        if self.interaction:
            ctl = self.interaction["controllers"]
            out.append({"claim": "interactions die away within the step's rise time (RGA number)",
                        "holds": all(c["decays_within_rise_time"] for c in ctl.values()),
                        "evidence": "; ".join(f"{k}: RGA number peaks at {c['rga_number_peak']:.1e}, below "
                                              f"{RGA_THRESHOLD:g} after {c['rga_number_decay_s'] * 1e3:.0f} ms "
                                              f"(rise time {c['rise_time_s'] * 1e3:.0f} ms)" for k, c in ctl.items())})
            out.append({"claim": "the disturbed plates come back within the step's rise time",
                        "holds": all(c["disturbance_settles_within_rise_time"] for c in ctl.values()),
                        "evidence": "; ".join(f"{k}: every plate within {SETTLE_FRACTION * STEP_AMPLITUDE * 1e6:.0f} um "
                                              "of rest " + (f"after {c['disturbance_settle_s']:.2f} s"
                                                            if math.isfinite(c["disturbance_settle_s"]) else
                                                            f"not within the {c['duration_s']:g} s record")
                                              for k, c in ctl.items())})
            out.append({"claim": "the strongest interaction is side to side",
                        "holds": all(c["strongest_coupling"]["side_to_side"] for c in ctl.values()),
                        "evidence": "; ".join(
                            f"{k}: strongest {c['strongest_coupling']['stepped']} -> {c['strongest_coupling']['disturbed']} "
                            f"({c['strongest_coupling']['peak_ratio'] * 100:.2g} % of the stepped plate's motion); "
                            "most disturbed per step " + ", ".join(f"{j}->{v['most_disturbed']}" for j, v in c["per_step"].items())
                            for k, c in ctl.items())})
        if self.tuning:
            lim = self.tuning["limits"]
            parts = []
            lower = []
            for axle in ("front", "rear"):
                q, f = lim[f"quarter_{axle}"], lim[f"full_{axle}"]
                parts.append(f"{axle}: K_P limit {q['pid_max_stable_kp_ma_per_cm']:.0f} (quarter) vs "
                             f"{f['pid_max_stable_kp_ma_per_cm']:.0f} mA/cm (full)")
                lower.append(f["pid_max_stable_kp_ma_per_cm"] < 0.8 * q["pid_max_stable_kp_ma_per_cm"])
            out.append({"claim": "PID gains tuned on the quarter bus go unstable on the full bus",
                        "holds": bool(any(lower)), "evidence": "; ".join(parts)})
            fig = self.tuning["figures"]
            ok = [fig[f"quarter_{a}_nlc"].get("peak_error_mm", np.inf) < fig[f"quarter_{a}_pid"].get("peak_error_mm", 0)
                  for a in ("front", "rear")]
            out.append({"claim": "NLC shows smaller peak tracking errors than PID + dp on the step",
                        "holds": bool(all(ok)),
                        "evidence": ", ".join(
                            f"{a} quarter bus {fig[f'quarter_{a}_nlc'].get('peak_error_mm', float('nan')):.3g} vs "
                            f"{fig[f'quarter_{a}_pid'].get('peak_error_mm', float('nan')):.3g} mm" for a in ("front", "rear"))})
        return out

    def to_json(self, report: str | None = None) -> dict[str, Any]:
        """JSON summary; the names issue 4 fixes sit at the top level."""
        road = self.road or {}
        inter = self.interaction or {"controllers": {}}
        return jsonable({
            "tracking_error_mm": road.get("tracking_error_mm", {}),
            "psd_error": road.get("psd_error", {}),
            "rms_accel_g": road.get("rms_accel_g", {}),
            "rga_number_decay_s": {k: c["rga_number_decay_s"] for k, c in inter["controllers"].items()},
            "findings": self.findings(),
            "tuning": self.tuning, "interaction": self.interaction,
            "road": {k: v for k, v in road.items() if k not in ("tracking_error_mm", "psd_error", "rms_accel_g")},
            "sensitivity": self.sensitivity, "paper": self.paper, "settings": self.settings,
            "report": report, "wall_time_s": self.wall_time_s,
        }, drop_private=True)


PARTS = ("tuning", "interaction", "road", "sensitivity")


def check_parts(parts: Sequence[str]) -> list[str]:
    """The parts to run: known and at least one (an empty list would write an empty report)."""
    parts = list(parts)
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise InputError(f"unknown part(s) {sorted(unknown)}; choose {', '.join(PARTS)}")
    if not parts:
        raise InputError(f"no part given (--parts); choose at least one of {', '.join(PARTS)}")
    return parts


def run_paper(*, speeds: Sequence[str] = ("35mph", "55mph"), length_m: float = 500.0,
              parts: Sequence[str] = ("tuning", "interaction", "road", "sensitivity"),
              step_duration: float = 1.0, limit_steps: int = 8, rig: str = DEFAULT_RIG,
              progress: Progress | None = None) -> PaperResult:
    """Run the chosen parts (see the module doc); shorter roads and runs for quick checks.

    ``rig``: the simulated rig of the interaction and road parts (``"realistic"`` or
    ``"ideal"``); the tuning part runs the paper's quarter-bus model and the sensitivity part the
    ideal rig, whose assumptions it takes away one by one."""
    from plant.units import parse_speed

    t0 = time.perf_counter()
    check_parts(parts)
    if not speeds and ("road" in parts or "sensitivity" in parts):
        raise InputError("need at least one speed")
    for s in speeds:
        v = parse_speed(s)          # ValueError with the reason
        if not 1.0 <= v <= 60.0:
            raise InputError(f"speed {s!r}: {v * 3.6:.0f} km/h is outside 3.6-216 km/h")
    if not 50.0 <= length_m <= 5000.0:
        raise InputError(f"road length {length_m:g} m must be within 50-5000 m")
    if rig not in RIG_NAMES:
        raise InputError(f"unknown rig {rig!r}; choose {' or '.join(RIG_NAMES)}")
    tuning = tuning_study(duration=step_duration, limit_steps=limit_steps, progress=progress) \
        if "tuning" in parts else None
    inter = interaction_study(rig=rig, progress=progress) if "interaction" in parts else None
    road = road_study(speeds, length_m=length_m, rig=rig, progress=progress) if "road" in parts else None
    if "sensitivity" in parts:
        from .compare import speed_label

        made = (road or {}).get("_traces", {}).get(speed_label(speeds[-1]), {}).get("inputs")
        sens = sensitivity_study(speeds[-1], length_m=length_m, wheel_inputs=made, progress=progress)
    else:
        sens = None
    settings = {"rig": rig, "speeds": list(speeds), "length_m": length_m, "parts": list(parts),
                "step_duration_s": step_duration, "limit_bisection_steps": limit_steps,
                "psd": {"welch_segment_s": PSD_SEGMENT_S, "window": "hann", "overlap": 0.5,
                        "f_max_hz": PSD_FMAX_HZ}, "rga_threshold": RGA_THRESHOLD}
    return PaperResult(tuning, inter, road, sens, paper_values(), settings, time.perf_counter() - t0)
