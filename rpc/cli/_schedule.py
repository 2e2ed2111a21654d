"""``rpc schedule SPEC.toml -o DIR``: a durability test schedule of iterated blocks (issue 27).

A thin command over :func:`rpc.campaigns.schedule.run_schedule`.  Exit codes: 0 the schedule was
written, 1 a bad schedule file or a refused block (one line on stderr, ``DIR`` untouched), 2 usage
error (click), 3 ``DIR`` exists and is not empty and ``--force`` was not given.
"""

from __future__ import annotations

import json
import os
import shlex
import sys

import click

from ._common import fail as _fail, rig_option, vehicle_option

__all__ = ["schedule_cmd"]


@click.command("schedule")
@click.argument("spec", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", "out_dir", default="schedule_out", show_default=True,
              type=click.Path(file_okay=False, path_type=str),
              help="Folder to write: drives/NN_<block>.drv (RPC III), sequence.csv, sequence.json, "
                   "report.md, results.json, runs/ (the blocks iterated now).")
@rig_option
@vehicle_option
@click.option("--force", is_flag=True, help="Replace DIR if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print the results as JSON on stdout.")
def schedule_cmd(spec: str, out_dir: str, rig_name: str, vehicle, force: bool, as_json: bool) -> None:
    """Blocks (targets with their iterated drives, or iterated now on the simulated rig, each
    repeated) against the unedited road scaled to a test distance: the test's duration and
    pseudo-damage per channel, and the drive files in sequence (docs/schedule.md).

    A block whose drive is not converged, not at rest or over a limit is refused by name and
    nothing is written.  --rig: the rig the iterate blocks play on; --vehicle: the vehicle that
    drives the generated roads and that the iterate blocks' rig carries."""
    from .._json import jsonable
    from ..campaigns._schedule_report import hms
    from ..campaigns.schedule import run_schedule

    if not os.path.exists(spec):
        _fail(f"{spec}: no such schedule file")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        _fail(f"{out_dir}: exists and is not a folder")
    if os.path.isdir(out_dir) and os.listdir(out_dir) and not force:
        _fail(f"{out_dir}: folder exists and is not empty; refusing to replace it (use --force)", 3)
    say = lambda m: click.echo(f"rpc schedule: {m}", err=True)  # noqa: E731
    command = "rpc schedule" + "".join(" " + shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 1 and sys.argv[1] == "schedule" else "rpc schedule"
    res = run_schedule(spec, out_dir, force=force, rig=rig_name, progress=say, command=command,
                       bus=vehicle)
    if as_json:
        click.echo(json.dumps(jsonable({**res, "output": out_dir}), indent=2))
        return
    t = res["test"]
    click.echo(f"rpc schedule: {len(res['blocks'])} blocks, {hms(t['duration_s'])} ({t['duration_s']:.1f} s) "
               f"for {t['distance_km']:g} km")
    for b in res["blocks"]:
        click.echo(f"  {b['order']:>2} {b['name']:<16} x{b['repeats']:<6} {b['duration_s']:8.3f} s a pass, "
                   f"ends at {b['end_s']:10.1f} s  {b['drive_file']}")
    click.echo("  pseudo-damage test / road (m): " + ", ".join(
        f"{c} {r:.3f} ({res['exponent'][c]:g})" if r is not None else f"{c} -" for c, r in res["ratio"].items()))
    click.echo(f"wrote {os.path.join(out_dir, 'report.md')}, sequence.csv, sequence.json and "
               f"{len(res['blocks'])} drive files")
