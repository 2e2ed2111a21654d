"""``rpc paper``: the paper's tuning, interaction and road-tracking results on our simulator
(issue 4).

Exit codes: 0 the report was written, 1 bad input (one line on stderr), 2 usage error (click),
3 ``DIR/report.md`` exists and ``--force`` was not given.
"""

from __future__ import annotations

import json
import os
import sys

import click

from ._common import fail as _fail, rig_option

__all__ = ["paper_cmd"]


@click.command("paper")
@click.option("--speed", "speeds", multiple=True, metavar="SPEED",
              help="Road speed (repeatable, or comma-separated); default 35mph and 55mph.")
@click.option("--length", default="500m", show_default=True, metavar="LENGTH",
              help="Length of the default road (the paper's 500 m).")
@click.option("--parts", default="tuning,interaction,road,sensitivity", show_default=True,
              help="Parts to run, comma-separated (at least one of tuning, interaction, road, "
                   "sensitivity).")
@click.option("-o", "--output", "out_dir", default="paper_out", show_default=True,
              type=click.Path(file_okay=False, path_type=str), help="Report folder.")
@rig_option
@click.option("--force", is_flag=True, help="Overwrite an existing report.")
@click.option("--json", "as_json", is_flag=True, help="Print the results as JSON on stdout.")
def paper_cmd(speeds, length, parts, out_dir, rig_name, force, as_json) -> None:
    """Reproduce the paper: quarter-bus tuning (Fig 5), loop interaction and the time-domain RGA
    (Fig 6-7), road tracking (Tables 1-3, Fig 8-9); write DIR/report.md and DIR/results.json."""
    import shlex

    from plant.units import parse_length

    from ..campaigns.paper import run_paper

    sp = [s.strip() for text in speeds for s in text.split(",") if s.strip()] or ["35mph", "55mph"]
    if len(set(sp)) != len(sp):
        _fail(f"--speed {','.join(sp)}: speeds repeat")
    try:
        length_m = parse_length(length)
    except ValueError as exc:
        _fail(f"--length {length!r}: {exc}")
    from ..campaigns.paper import check_parts

    part_list = check_parts([p.strip() for p in parts.split(",") if p.strip()])  # before any folder
    report = os.path.join(out_dir, "report.md")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        _fail(f"{out_dir}: exists and is not a folder")
    if os.path.exists(report) and not force:
        _fail(f"{report}: report exists; refusing to overwrite (use --force)", 3)
    if os.path.isdir(out_dir) and os.listdir(out_dir) and not force:
        _fail(f"{out_dir}: folder exists and is not empty; refusing to replace it (use --force)", 3)
    from .._guard import check_sim_seconds
    from ..io._lock import StagedFolder, acquire_output_lock
    from plant.units import parse_speed

    for s_text in sp:
        try:
            v = parse_speed(s_text)
        except ValueError as exc:
            _fail(f"--speed {s_text!r}: {exc}")
        check_sim_seconds(length_m / v, f"--length {length} at {s_text}", "shorten the road (--length)",
                          factor=3.0)
    acquire_output_lock(out_dir)      # a second writer of DIR is refused until this command ends
    say = lambda m: click.echo(f"rpc paper: {m}", err=True)  # noqa: E731
    # built in a sibling folder (created now: an unwritable place fails before any work) and put
    # in place at the end; an interrupted or failed run leaves DIR as it was
    with StagedFolder(out_dir, progress=say) as stage:
        res = run_paper(speeds=sp, length_m=length_m, rig=rig_name, parts=part_list,
                        progress=say)
        from ..campaigns._paper_report import write_paper_report

        command = "rpc paper" + "".join(" " + shlex.quote(a) for a in sys.argv[2:]) \
            if len(sys.argv) > 1 and sys.argv[1] == "paper" else "rpc paper"
        write_paper_report(res, stage.path, command=command)
        rpath = os.path.join(out_dir, "report.md")
        data = res.to_json(str(rpath))
        with open(os.path.join(stage.path, "results.json"), "w") as f:
            json.dump(data, f, indent=2)
        stage.commit()
    jpath = os.path.join(out_dir, "results.json")
    if as_json:
        click.echo(json.dumps(data, indent=2))
        return
    click.echo(f"rpc paper: {res.wall_time_s:.1f} s")
    for lab, v in data["tracking_error_mm"].items():
        for k in ("pid", "nlc"):
            click.echo(f"  tracking error {lab} {k:<3} (mm, FL FR RR RL): " + " ".join(f"{x:.4f}" for x in v[k]))
    for lab, v in data["psd_error"].items():
        click.echo(f"  sprung PSD error {lab} ((g^2/Hz)e-6): PID {v['pid']:.3f}, NLC {v['nlc']:.4f}")
    for k, s in data["rga_number_decay_s"].items():
        click.echo(f"  RGA number below 0.1 after {s:.3f} s ({k})")
    for f in data["findings"]:
        click.echo(f"  [{'holds' if f['holds'] else 'does not hold'}] {f['claim']}: {f['evidence']}")
    click.echo(f"wrote {rpath} and {jpath}")
