"""``rpc report RUN.h5|DIR -o report.html``: a run's report in the browser (issue 27).

One self-contained HTML file (no network; its script, style and data inline) of a run file, or
of every run file in a folder (``rpc compare -o DIR``, with its ``results.json``); see
docs/report.md.  Exit codes: 0 written, 1 bad input (one line on stderr), 3 the output exists and
``--force`` was not given.
"""

from __future__ import annotations

import json
import os

import click

__all__ = ["report_cmd"]


@click.command("report")
@click.argument("source", type=click.Path(path_type=str))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="The HTML file to write.")
@click.option("--title", default=None, help="The page's title (default: the run file's or folder's name).")
@click.option("--force", is_flag=True, help="Overwrite an existing report.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON on stdout.")
def report_cmd(source, output, title, force, as_json) -> None:
    """Write the report of a run file, or of every run file in a folder, as one HTML file that
    works offline: per channel and drive the target against the response (zoomable), PSDs,
    damage, the error per drive for every criterion, the drive at rest at both ends, the
    prediction beside the measurement."""
    from ..campaigns.html_report import report_inputs, write_html_report

    runs, results = report_inputs(source)
    path = write_html_report(source, output, force=force, title=title)
    size = os.path.getsize(path)
    if as_json:
        click.echo(json.dumps({"output": str(path), "bytes": size, "runs": [str(p) for p in runs],
                               "results": None if results is None else str(results)}, indent=2))
        return
    click.echo(f"wrote {path} ({size / 1e6:.2f} MB, {len(runs)} run file{'s' if len(runs) != 1 else ''})")
