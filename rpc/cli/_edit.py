"""``rpc edit``: fatigue-sensitive editing of a target (:mod:`rpc.editing`, docs/editing.md).

A thin command: it parses the options, checks the files before any work, calls
:func:`rpc.editing.edit_target` and :func:`rpc.editing.write_edited_target`, and prints the
figures (``--json``: the ``edit`` record).  Exit status: 0 written; 1 bad input (one line on
stderr, nothing written); 2 usage error (click); 3 an output exists and ``--force`` was not given.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

import click

from ._common import EXIT_EXISTS, fail as _fail, parse_seconds

__all__ = ["edit_cmd"]


def _percent(text: str, option: str, *, whole: bool = True,
             expected: str = "a percentage, e.g. 95%", what: str = "") -> float:
    """``95%`` or ``95`` -> 0.95: in (0, 1] (``whole``), else in (0, 1)."""
    t = str(text).strip()
    t = t[:-1].strip() if t.endswith("%") else t
    try:
        v = float(t)
    except ValueError:
        _fail(f"{option} {text!r}: expected {expected}")
    if not (math.isfinite(v) and 0 < v and (v <= 100 if whole else v < 100)):
        _fail(f"{option} {text!r}: {what}must be in (0, 100{']' if whole else ')'} %")
    return v / 100


def _length(text: str, duration: float) -> float:
    """``--length``: ``50%`` of the record, or seconds (``300s``, ``300``)."""
    if str(text).strip().endswith("%"):
        return duration * _percent(text, "--length", whole=False, what="a percentage of the record ",
                                   expected="a percentage of the record (50%) or seconds (300s)")
    return parse_seconds(text, "--length", zero=False)


def _exponents(text: str | None) -> float | dict[str, float] | None:
    """``--exponent``: ``5`` for every channel, or ``NAME=M,...`` per channel (a bare number among
    them is the others')."""
    if text is None:
        return None
    out: dict[str, float] = {}
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        name, sep, val = item.rpartition("=")
        key = name.strip() if sep else "*"
        if sep and not key:
            _fail(f"--exponent {item!r}: expected NAME=M or M")
        try:
            m = float(val)
        except ValueError:
            _fail(f"--exponent {item!r}: {val.strip()!r} is not a number")
        if key in out:
            _fail(f"--exponent: {key if key != '*' else 'the default exponent'} given twice")
        out[key] = m
    if not out:
        _fail(f"--exponent {text!r}: expected M or NAME=M,...")
    return out["*"] if list(out) == ["*"] else out


@click.command("edit")
@click.argument("target", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="The edited target: HDF5 (.h5, .hdf5: responses, wheel inputs, metadata with "
                   "the edit record) or RPC III / CSV (responses only), by its suffix.")
@click.option("--keep-damage", "keep_damage", default=None, metavar="PCT",
              help="Pseudo-damage to keep on every counted channel, in (0, 100] %  [default: 95%]. "
                   "Not with --length.")
@click.option("--length", "length", default=None, metavar="PCT|SECONDS",
              help="The length to reach instead: a percentage of the record (50%) or seconds "
                   "(300s); the damage kept is then reported.")
@click.option("--exponent", "exponent", default=None, metavar="M|NAME=M,...",
              help="Basquin exponent of the pseudo-damage: one for every channel (6), or per "
                   "channel (spindle_FL_acc=6,body_FL_acc=4; a bare number among them is the "
                   "others')  [default: 5, rpc.fatigue.DEFAULT_BASQUIN_EXPONENT].")
@click.option("--min-segment", "min_segment", default="1s", show_default=True, metavar="SECONDS",
              help="The shortest segment kept.")
@click.option("--crossfade", "crossfade", default="0.25s", show_default=True, metavar="SECONDS",
              help="Each join crossfaded over this (quintic smoothstep: no step in position, "
                   "velocity or acceleration); 0 for butt joins (a step at each).")
@click.option("--channels", "channels", default=None, metavar="NAMES",
              help="Comma-separated channels whose damage counts (default every response "
                   "channel); every channel is cut alike.")
@click.option("--plot", "plot", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="PNG of what was cut: the first counted channel with the cut parts shaded, "
                   "its cumulative damage, the damage kept per channel.")
@click.option("--force", is_flag=True, help="Overwrite the output (and the plot) if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print the edit record as JSON on stdout.")
def edit_cmd(target: str, output: str, keep_damage: str | None, length: str | None, exponent: str | None,
             min_segment: str, crossfade: str, channels: str | None, plot: str | None, force: bool,
             as_json: bool) -> None:
    """Cut from TARGET what does no fatigue damage, the same cuts on every channel; write OUTPUT.

    Rainflow pseudo-damage per window on every counted channel; the windows holding the damage
    kept on all of them, segments of at least --min-segment, the joins crossfaded
    (docs/editing.md).  Prints the compression, the damage kept and the rms and PSD change per
    channel; an HDF5 output records them in its metadata ("edit")."""
    from .._guard import refuse_same_file
    from ..editing import edit_target, write_edit_plot, write_edited_target
    from ..io import format_of
    from ..targets import read_target

    if keep_damage is not None and length is not None:
        _fail("give --keep-damage or --length, not both")
    keep = _percent(keep_damage, "--keep-damage") if keep_damage is not None else None
    min_seg = parse_seconds(min_segment, "--min-segment", zero=False)
    fade = parse_seconds(crossfade, "--crossfade")
    exps = _exponents(exponent)
    chans = None if channels is None else [c.strip() for c in channels.split(",") if c.strip()]
    if chans is not None and not chans:
        _fail(f"--channels {channels!r}: no channel named")
    out_fmt = format_of(output)               # an unknown suffix: one line, before any work
    refuse_same_file(output, {"target": target})
    if plot is not None:
        if not plot.lower().endswith(".png"):
            _fail(f"--plot {plot}: the figure is written as PNG (.png)")
        refuse_same_file(plot, {"target": target, "output": output})
    for path in (output, plot):
        if path is not None and os.path.exists(path) and not force:
            _fail(f"{path}: file exists; refusing to overwrite (use --force)", EXIT_EXISTS)
    tg = read_target(target, check_length=False)
    length_s = None if length is None else _length(length, tg.responses.duration)
    click.echo(f"rpc edit: {tg.name}, {tg.responses.n_channels} response channels, "
               f"{tg.responses.duration:.2f} s at {tg.responses.fs:g} Hz ...", err=True)
    kw: dict[str, Any] = {"length": length_s, "exponents": exps, "min_segment_s": min_seg,
                          "channels": chans, "crossfade_s": fade}
    if keep is not None:
        kw["keep_damage"] = keep
    edited, rec = edit_target(tg, **kw)
    if out_fmt != "hdf5" and tg.wheel_inputs is not None:
        click.echo(f"rpc edit: note: {output} holds the edited responses only (an RPC III or CSV "
                   f"file has no wheel inputs or metadata); write .h5 to keep them and the record",
                   err=True)
    path = write_edited_target(output, edited, force=force)
    rec_out = {"output": str(path), **rec}
    if plot is not None:
        rec_out["plot"] = str(write_edit_plot(plot, tg, rec, force=force))
    if as_json:
        click.echo(json.dumps(rec_out, indent=2))
        return
    _print(rec_out)


def _print(rec: dict[str, Any]) -> None:
    src = rec["source"]
    asked = (f"keep {100 * rec['keep_damage']:g} % of the damage on every counted channel"
             if rec["keep_damage"] is not None else f"reach {rec['length_s']:.6g} s")
    click.echo(f"wrote {rec['output']}: {rec['duration_s']:.2f} s of {src['duration_s']:.2f} s "
               f"({100 * rec['compression']:.1f} % of the length) in {rec['n_segments']} segments; "
               f"asked: {asked}")
    click.echo(f"  min segment {rec['min_segment_s']:g} s, crossfade {rec['crossfade_s']:g} s "
               f"({rec['crossfade']}), windows of {rec['window_s']:g} s"
               + ("; wheel inputs cut alike" if rec["wheel_inputs"] else ""))
    click.echo(f"  {'channel':<18} {'m':>4} {'damage kept':>12} {'rms change':>11} {'PSD change':>11}")
    for name, kept in rec["damage_kept"].items():
        counted = name in rec["channels"]
        m = rec["exponents"].get(name)
        ks = "-" if kept is None else f"{100 * kept:.1f} %"
        click.echo(f"  {name:<18} {m if m is not None else '':>4} {ks:>12} "
                   f"{rec['rms_change_pct'][name]:>+9.1f} % {rec['psd_change_pct'][name]:>9.1f} %"
                   + ("" if counted else "  (not counted)"))
    if rec.get("worst_channel"):
        click.echo(f"  least damage kept: {rec['worst_channel']} {100 * rec['worst_damage_kept']:.1f} %")
    if rec.get("plot"):
        click.echo(f"  plot: {rec['plot']}")
