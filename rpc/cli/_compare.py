"""``rpc compare``: identification and iteration for every inner controller and law, one report
(issue 6).

Exit codes: 0 the report was written, 1 bad input (one line on stderr), 2 usage error (click),
3 ``DIR/report.md`` exists and ``--force`` was not given.
"""

from __future__ import annotations

import json
import os
import sys

from pathlib import Path

import click

from ._common import fail as _fail, rig_option, vehicle_option

__all__ = ["compare_cmd"]


def _relocate(obj, old: str, new: str):
    """Replace the staging folder ``old`` by the final folder ``new`` in every string of ``obj``
    (lists and dicts changed in place)."""
    if isinstance(obj, str):
        return new + obj[len(old):] if obj.startswith(old) else obj
    if isinstance(obj, list):
        obj[:] = [_relocate(v, old, new) for v in obj]
    elif isinstance(obj, dict):
        for k in list(obj):
            obj[k] = _relocate(obj[k], old, new)
    return obj


def _list(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


@click.command("compare")
@click.option("--target", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Target file (default: the built-in default road at each --speeds).")
@click.option("--controllers", default="nlc,pid", show_default=True, help="Inner loops, comma-separated.")
@click.option("--methods", default="classic,improved", show_default=True, help="Laws, comma-separated.")
@click.option("--speeds", default=None, help="Speeds of the default road, comma-separated (default "
              "55mph, or the vehicle's road_speed).")
@click.option("--max-iter", default=10, show_default=True, type=click.IntRange(min=1),
              help="Drives played at most per run.")
@click.option("--floor-tol", default="0.5%", show_default=True,
              help="Each run stops below this (it continues past 2 % to find the error floor; "
                   "at most 20 %).")
@click.option("--jobs", default=2, show_default=True, type=click.IntRange(min=1),
              help="Worker processes (one task per controller and speed).")
@click.option("-o", "--output", "out_dir", default="compare_out", show_default=True,
              type=click.Path(file_okay=False, path_type=str), help="Report folder.")
@rig_option
@vehicle_option
@click.option("--force", is_flag=True, help="Overwrite an existing report.")
@click.option("--json", "as_json", is_flag=True, help="Print the results as JSON on stdout.")
def compare_cmd(target, controllers, methods, speeds, max_iter, floor_tol, jobs, out_dir, rig_name,
                vehicle, force, as_json) -> None:
    """Identify and iterate each inner controller with each law; write DIR/report.md and
    DIR/report.html (the runs in the browser, as 'rpc report DIR').

    --vehicle: the vehicle on every rig; without --target its default road is driven by it
    (its file's road_iri and, without --speeds, its road_speed)."""
    import shlex

    from plant.units import parse_tolerance

    from ..campaigns._compare_report import half_verdict, write_compare_report
    from .._guard import refuse_inside
    from ..campaigns.compare import run_compare, write_compare_results
    from ..io._lock import StagedFolder, acquire_output_lock

    sp = _list(speeds) if speeds is not None else None
    if target is not None and sp is not None and len(sp) > 1:
        _fail("--target is one road at one speed; give --speeds only without --target")
    if target is not None and not os.path.exists(target):
        _fail(f"{target}: no such file")
    ftol = parse_tolerance(floor_tol, "--floor-tol")
    report = os.path.join(out_dir, "report.md")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        _fail(f"{out_dir}: exists and is not a folder")
    if os.path.exists(report) and not force:
        _fail(f"{report}: report exists; refusing to overwrite (use --force)", 3)
    if os.path.isdir(out_dir) and os.listdir(out_dir) and not force:
        _fail(f"{out_dir}: folder exists and is not empty; refusing to replace it (use --force)", 3)
    refuse_inside(out_dir, {"target": target})
    acquire_output_lock(out_dir)      # a second writer of DIR is refused until this command ends
    say = lambda m: click.echo(f"rpc compare: {m}", err=True)  # noqa: E731
    # the report is built in a sibling folder and put in place at the end: an interrupted or
    # failed run leaves DIR as it was.  A toolkit error (bad target, options, a rig that leaves
    # its envelope) becomes one line in the rpc group (rpc.cli._common.ToolkitGroup)
    default_speed = "55mph"
    if vehicle is not None:
        from plant.vehicles import road_defaults

        default_speed = road_defaults(vehicle).get("road_speed", default_speed)
    with StagedFolder(out_dir, progress=say) as stage:
        res = run_compare(controllers=_list(controllers), methods=_list(methods),
                          speeds=sp if sp is not None else ([] if target else [default_speed]),
                          target=target, out_dir=stage.path, max_iter=max_iter, floor_tol=ftol,
                          jobs=jobs, rig=rig_name, bus=vehicle, progress=say)
        _relocate(res.tasks, str(stage.path), out_dir.rstrip(os.sep) or out_dir)
        command = "rpc compare" + "".join(" " + shlex.quote(a) for a in sys.argv[2:]) \
            if len(sys.argv) > 1 and sys.argv[1] == "compare" else "rpc compare"
        write_compare_report(res, stage.path, command=command)
        rel_report = os.path.join(out_dir, "report.md")
        write_compare_results(res, os.path.join(stage.path, "results.json"), rel_report)
        from ..campaigns.html_report import write_html_report

        write_html_report(stage.path, os.path.join(stage.path, "report.html"),
                          title=f"rpc compare: {os.path.basename(os.path.normpath(out_dir))}")
        stage.commit()
    rpath = Path(rel_report)
    jpath = Path(out_dir) / "results.json"
    if as_json:
        click.echo(json.dumps(json.loads(jpath.read_text()), indent=2))
        return
    click.echo(f"rpc compare: {len(res.results)} runs in {res.wall_time_s:.1f} s")
    click.echo(f"  {'controller':<10} {'speed':<8} {'method':<9} {'to 5%':>6} {'to 2%':>6} "
               f"{'final %':>8} {'contraction':>11}")
    for r in res.results:
        n5 = "-" if r["iterations_to_5pct"] is None else r["iterations_to_5pct"]
        n2 = "-" if r["iterations_to_2pct"] is None else r["iterations_to_2pct"]
        c = "-" if r["contraction"] is None else f"{r['contraction']:.3f}"
        fe = "-" if r["final_error_pct"] is None else f"{r['final_error_pct']:.2f}"
        click.echo(f"  {r['controller']:<10} {r['speed']:<8} {r['method']:<9} {n5!s:>6} {n2!s:>6} {fe:>8} {c:>11}")
    for r in res.results:
        dv = r["drive_vs_road"]
        if dv:
            click.echo(f"  drive vs road {r['controller']} {r['method']} {r['speed']}: "
                       + ", ".join(f"{c} {dv['rms_diff_mm'][c]:.2f} mm ({dv['rms_diff_pct'][c]:.1f} %)"
                                   for c in dv["rms_diff_mm"]))
    g = res.goals()
    click.echo(f"  improved <= classic / 2: {half_verdict(g['improved_half_holds'])}")
    click.echo(f"wrote {rpath}, {Path(out_dir) / 'report.html'} and {jpath}")
