"""``rpc study``: a grid of inner-loop settings, vehicles, roads, speeds and model mismatch, each
point identified and iterated, on a Dask cluster (issue 7).

Exit codes: 0 every point is in the table and the report was written, 1 bad input (one line on
stderr), 2 usage error (click), 4 the study finished with lost points (run it again to finish
them; the report covers the points done).
"""

from __future__ import annotations

import json
import os
import shlex
import sys

import click

from ._common import fail as _fail

__all__ = ["study_cmd"]


def _report_aside(write_report, res, out_dir: str, command: str):
    """Write the report in a temporary folder inside DIR, then move each file into place (the
    results table, DIR's resume state, is written by the study itself, atomically)."""
    import shutil
    import tempfile
    from pathlib import Path

    stage = Path(tempfile.mkdtemp(prefix=".report.", suffix=".tmp", dir=out_dir))
    try:
        made = write_report(res, stage, command=command)
        for item in sorted(stage.iterdir()):
            os.replace(item, Path(out_dir) / item.name)
        return Path(out_dir) / Path(made).name
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@click.command("study")
@click.argument("spec", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", "out_dir", default="study_out", show_default=True,
              type=click.Path(file_okay=False, path_type=str),
              help="Folder of the results table (results.h5) and the report; a rerun resumes it.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="An existing Dask scheduler (tcp://HOST:PORT, or tls://HOST:PORT with the "
                   "client's certificate in Dask's configuration: docs/study.md); default a "
                   "local cluster on 127.0.0.1 with no HTTP server and TLS with a certificate "
                   "made for the run.")
@click.option("--workers", default=None, type=click.IntRange(min=1),
              help="Worker processes of the local cluster (default: this machine's cores).")
@click.option("--force", is_flag=True, help="Discard the existing results table and run every point.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON on stdout.")
def study_cmd(spec, out_dir, scheduler, workers, force, as_json) -> None:
    """Run the grid of SPEC (TOML) on Dask; results in DIR/results.h5, report in DIR/report.md."""
    from ..campaigns.study._report import write_study_report
    from ..campaigns.study import load_study, run_study

    if scheduler is not None and workers is not None:
        _fail("--workers sizes the local cluster; it cannot be used with --scheduler")
    if scheduler is not None:
        from ..campaigns.study._cluster import check_scheduler_address

        scheduler = check_scheduler_address(scheduler)   # before DIR is made
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        _fail(f"{out_dir}: exists and is not a folder")
    from .._guard import check_writable_folder
    from ..io._lock import acquire_output_lock

    say = lambda m: click.echo(f"rpc study: {m}", err=True)  # noqa: E731
    # toolkit errors (a malformed study file, an impossible value) are one line in the group
    sp = load_study(spec)
    made = not os.path.exists(out_dir)
    check_writable_folder(out_dir)     # before any point is run
    acquire_output_lock(out_dir)       # a second writer of DIR is refused until this command ends
    say(f"{sp.name}: {len(sp.points)} grid point(s)")
    try:
        res = run_study(sp, out_dir, scheduler=scheduler, n_workers=workers, force=force, progress=say)
    except BaseException:
        if made:     # a run that failed before its first point (an unreachable scheduler) leaves
            try:     # no empty DIR behind (rmdir removes only an empty folder)
                os.rmdir(out_dir)
            except OSError:
                pass
        raise
    command = "rpc study" + "".join(" " + shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 1 and sys.argv[1] == "study" else "rpc study"
    rpath = _report_aside(write_study_report, res, out_dir, command)
    if as_json:
        click.echo(json.dumps(res.to_json(str(rpath)), indent=2))
    else:
        click.echo(f"rpc study {sp.name}: {len(res.rows)} of {len(sp.points)} point(s) "
                   f"({len(res.executed)} run, {len(res.skipped)} from the table) in {res.wall_time_s:.1f} s")
        click.echo(f"  {'point':<52} {'track mm':>9} {'dist dB':>8} {'to 5%':>6} {'to 2%':>6} {'floor %':>8}")
        for r in res.rows:
            def f(v, s):
                return "-" if v is None else format(v, s)
            click.echo(f"  {r['label'][:52]:<52} {f(r['tracking_error_max_mm'], '.3g'):>9} "
                       f"{f(r['distortion_db_max'], '.1f'):>8} {f(r['iterations_to_5pct'], 'd'):>6} "
                       f"{f(r['iterations_to_2pct'], 'd'):>6} {f(r['floor_pct'], '.2f'):>8}"
                       + ("" if r["status"] == "ok" else f"  {r['status']}"))
        for fd in res.findings():
            click.echo(f"{'holds' if fd['holds'] else 'does not hold'}: {fd['statement']}")
        click.echo(f"wrote {res.results_file} and {rpath}")
    if res.lost:
        click.echo(f"rpc study: {len(res.lost)} point(s) lost; run the same command again to finish them",
                   err=True)
        sys.exit(4)
