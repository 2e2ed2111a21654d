"""``report.md`` of ``rpc schedule`` (text only; the numbers come from
:func:`rpc.campaigns.schedule.schedule_results`)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

__all__ = ["write_schedule_report", "hms"]


def hms(seconds: float) -> str:
    """``3723.4`` -> ``"1 h 02 min 03 s"`` (a test's duration as a lab reads it)."""
    s = int(round(float(seconds)))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h} h {m:02d} min {sec:02d} s" if h else f"{m} min {sec:02d} s"


def _g(v: Any, spec: str = ".3g") -> str:
    return "–" if v is None else format(v, spec)


def _short(ch: str) -> str:
    return ch.replace("_acc", "")


def report_text(res: Mapping[str, Any], *, command: str = "rpc schedule") -> str:
    """The Markdown report of a schedule's results dict (with its files written)."""
    ch = res["channels"]
    blocks = res["blocks"]
    ref, test = res["reference"], res["test"]
    band = (f"in the control band {res['band_hz'][0]:g}-{res['band_hz'][1]:g} Hz (as the iteration's "
            f"records)" if res["band"] == "control" else "over the whole band of the files")
    L: list[str] = [f"# Test schedule{': ' + res['title'] if res.get('title') else ''}", ""]
    veh = res.get("vehicle") or {}
    L += [f"`{command}` on `{res['spec']}`" + (f", iterated blocks on the {res['rig']} rig" if res.get("rig") else "")
          + (f", vehicle {veh['name']} (SHA-256 {veh['sha256'][:12]}...)" if veh.get("name") else "")
          + (f"; {res['wall_time_s']:.0f} s" if res.get("wall_time_s") is not None else "") + ".", ""]
    worst = min((r for r in res["ratio"].values() if r is not None), default=None)
    L += [f"**{len(blocks)} blocks, {sum(b['repeats'] for b in blocks)} passes, "
          f"{hms(test['duration_s'])} ({test['duration_s']:.1f} s) of rig time** standing for "
          f"{test['distance_km']:g} km of the reference road; pseudo-damage ratio test / road "
          f"{_g(worst, '.3f')} on the worst channel.", ""]
    L += ["## Sequence (what the lab loads)", "",
          "| # | block | drive file | SHA-256 | repeats | one pass s | total s | cumulative s |",
          "|---|---|---|---|---|---|---|---|"]
    for b in blocks:
        L.append(f"| {b['order']} | {b['name']} | `{b.get('drive_file', '–')}` | `{str(b.get('sha256', ''))[:16]}…` | "
                 f"{b['repeats']} | {b['duration_s']:.3f} | {b['total_s']:.1f} | {b['end_s']:.1f} |")
    L += ["", "The same in `sequence.csv` and `sequence.json` (full SHA-256). One pass is the whole "
          "drive, its lead-in and lead-out to rest included.", ""]
    L += ["## Blocks", "",
          "| block | target | run file | law, inner loop | drives | final rms error % | converged | "
          "at rest | limits | road km a pass |", "|---|---|---|---|---|---|---|---|---|---|"]
    for b in blocks:
        c = b["check"]
        L.append(f"| {b['name']} | `{os.path.basename(b['target'])}` | `{b['run']}`"
                 f"{' (iterated now)' if b['iterated'] else ''} | {b.get('method')}, {b.get('controller')} | "
                 f"{b['iterations']} | {_g(b['final_error_pct'], '.2f')} | {'yes' if b['converged'] else 'NO'} | "
                 f"{'yes' if c.get('at_rest') else 'NO'} | {'ok' if c.get('limits_ok') else 'OVER'} | "
                 f"{_g(b.get('road_km'), '.3f')} |")
    L += ["", "## Pseudo-damage per channel", "",
          f"Rainflow pseudo-damage D = Σ n S^m ({band}; `rpc.fatigue.pseudo_damage`). Test: Σ repeats × D "
          f"of each block's achieved response on its target's span. Reference: "
          f"`{os.path.basename(str(ref['file']))}`, {ref['distance_km']:.4g} km ({ref['distance_from']}), "
          f"scaled to {test['distance_km']:g} km (× {ref['scale']:.4g}).", "",
          "| channel | m | D reference (scaled) | D test (achieved) | ratio | D test (targets) | ratio of the targets |",
          "|---|---|---|---|---|---|---|"]
    for c in ch:
        L.append(f"| {c} | {res['exponent'][c]:g} | {ref['damage_scaled'][c]:.4g} | {test['damage'][c]:.4g} | "
                 f"**{_g(res['ratio'][c], '.3f')}** | {test['target_damage'][c]:.4g} | "
                 f"{_g(res['target_ratio'][c], '.3f')} |")
    L += ["", "Per block (one pass): achieved / target pseudo-damage, and the block's share of the "
          "test's damage.", "",
          "| block | " + " | ".join(f"{_short(c)} ach./target" for c in ch) + " | "
          + " | ".join(f"{_short(c)} share %" for c in ch) + " |",
          "|---|" + "---|" * (2 * len(ch))]
    for b in blocks:
        share = [100 * b["repeats"] * b["damage"][c] / test["damage"][c] if test["damage"][c] > 0 else None
                 for c in ch]
        L.append(f"| {b['name']} | " + " | ".join(_g(b["ratio_to_target"][c], ".3f") for c in ch) + " | "
                 + " | ".join(_g(s, ".1f") for s in share) + " |")
    sug = res.get("repeats_for_ratio_1")
    if sug:
        L += ["", "## Repeats for a ratio of 1", "",
              f"Every block's repeats × {sug['factor']:.4g} (rounded up) brings the worst channel to a "
              f"ratio of 1: " + ", ".join(f"{k} {v}" for k, v in sug["repeats"].items())
              + f"; {hms(sug['duration_s'])} of rig time; ratios "
              + ", ".join(f"{_short(c)} {_g(r, '.3f')}" for c, r in sug["ratio"].items()) + "."]
    from ..iteration._taper import AT_REST

    L += ["", "## Checks and refusals", "",
          "Every block's final drive was checked before anything was written: converged (its run file "
          f"says so), at rest at both ends (|x| ≤ {AT_REST['position_m'] * 1e6:g} µm, "
          f"|x'| ≤ {AT_REST['velocity_mps'] * 1e3:g} mm/s, |x''| ≤ {AT_REST['acceleration_mps2']:g} m/s² "
          "at the first and last sample), within the drive limits, and its run iterated on the block's target; a "
          "block that fails any is refused by name and nothing is written. Each drive file was read "
          "back and checked at rest as written.", ""]
    refused = res.get("refused") or []
    L.append("Refused: " + ("; ".join(refused) if refused else "none.") )
    L += ["", "| drive file | read back | at rest as written | samples | Hz |", "|---|---|---|---|---|"]
    for b in blocks:
        fc = b.get("file_check") or {}
        L.append(f"| `{b.get('drive_file', '–')}` | {'yes' if fc.get('read') else '–'} | "
                 f"{'yes' if fc.get('at_rest') else 'NO'} | {fc.get('samples', '–')} | {_g(fc.get('fs_hz'), 'g')} |")
    L.append("")
    return "\n".join(L)


def write_schedule_report(res: Mapping[str, Any], path: str | os.PathLike, *, command: str = "rpc schedule") -> Path:
    """Write :func:`report_text` to ``path`` (a staged folder's file)."""
    p = Path(path)
    p.write_text(report_text(res, command=command))
    return p
