"""``rpc iterate``: iterate the rig's drives until its responses match a target (issue 6).

A thin command over :func:`rpc.iteration.iterate`.  Exit codes: 0 converged, 4 not converged
(or stopped at a limit, or a drive refused before it played), 6 a drive left an abort level while
it played (stopped, ramped down to rest; ``--resume`` plays it again), 1 bad input (one line on
stderr, no output file), 2 usage error (click), 3 the output exists and neither ``--force`` nor
``--resume`` was given.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import replace

import click
import numpy as np

from ._common import EXIT_ABORTED, EXIT_NOT_CONVERGED, EXIT_WAITING, fail as _fail, json_printed, parse_seconds, \
    rig_option, vehicle_option
from ._safety import safety_from_options, safety_options

__all__ = ["iterate_cmd", "EXIT_NOT_CONVERGED"]


@click.command("iterate")
@click.option("--target", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Target responses (HDF5 target from 'rpc road', RPC III or CSV); default the "
                   "built-in target (default road, 55 mph; with --vehicle that vehicle's default "
                   "road target, made and cached on first use).  A warning when its vehicle is "
                   "not the one on the rig.")
@click.option("--controller", default="nlc", show_default=True,
              type=click.Choice(["nlc", "pid"], case_sensitive=False), help="Inner loop of the rig.")
@click.option("--frf", "frf_path", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="FRF file from 'rpc identify' (default: identify the rig first, shaped by the "
                   "target); its outputs must be in the target's units; a warning when it was "
                   "identified on another rig or inner loop.")
@click.option("--gain", default=None, type=float,
              help="The classic law's gain in (0, 2), default 0.5: u_next = u + gain * H+ e on "
                   "every in-band line.  Not for the improved law (it takes full steps on its "
                   "model of the rig and halves them when the error grows).")
@click.option("--tol", default=None,
              help="Converged when every channel's rms error is below this, in % (the % is "
                   "required; 0 < tol <= 20: a drive further off is no replication).  Default 2%, "
                   "or the rms limit of --accept.")
@click.option("--accept", "accept", default=None, metavar="SPEC",
              help="Acceptance criteria, all of which must hold to converge, e.g. "
                   "'rms<=2%,damage=0.8-1.25,peak<=10%': rms error %, pseudo-damage ratio "
                   "achieved/target per channel (Basquin m = 5; damage(m=3)=... another exponent; "
                   "damage[CHANNEL]=... one channel's window), |peak error| %.  Without rms the "
                   "rms limit is --tol (both given and different: refused).  See docs/iteration.md.")
@click.option("--max-iter", default=10, show_default=True, type=click.IntRange(min=1),
              help="Drives played at most (the first guess u0 is iteration 1).")
@click.option("--band", default="0.5-50Hz", show_default=True, help="Control band, LOW-HIGH in Hz.")
@click.option("--channels", default=None, help="Comma-separated response channels (default the four spindle_*_acc).")
@click.option("--method", default="classic", show_default=True, type=click.Choice(["classic", "improved"]),
              help="Classic RPC law or the improved one (a model fitted from every played pair, "
                   "full steps, back-off, the predicted error recorded).")
@click.option("--resume", is_flag=True,
              help="Continue the run saved in OUTPUT (refused if its content does not match its "
                   "SHA-256; the rig continues with the oil and noise run where they were).")
@click.option("--external", "external", default=None, type=click.Path(file_okay=False, path_type=str),
              help="Iterate a lab's rig through files in this folder: each call writes the next "
                   "DIR/drive_NNN.drv and exits 5 naming DIR/response_NNN.rsp (.h5/.csv accepted) "
                   "to record; the next call reads it.  Exit 0 converged (DIR/drive_final.drv), 4 "
                   "not converged or stopped at a limit.  The state lives in OUTPUT; the first call "
                   "needs --frf.  Refused: a response with a channel with no signal, in another "
                   "unit than the target's (g is not converted), or (nearly) the same as an "
                   "earlier one while the drives differ (changed by less than 0.1 x the drives' "
                   "change); DIR/drive_final.drv missing or changed after convergence.")
@rig_option
@vehicle_option
@click.option("--taper", "taper", default="1s", show_default=True,
              help="Lead-in and lead-out added to the record, over which every drive and the "
                   "target are tapered to rest (C2 smoothstep: position, velocity and "
                   "acceleration zero at both ends); the error is measured on the target's span.  "
                   "0 turns it off (the periodic drive, not at rest).")
@click.option("--specimen", "specimen", default="default", show_default=True,
              help="The improved law's physical model of the specimen: the bus file its fit starts "
                   "from (TOML like data/vehicles/bus_12m.toml), 'default' (data/bus_12m_nominal.toml, the "
                   "lab's datasheet model of the simulated bus) or 'none' (the grey-box model "
                   "alone).  Used when the responses are bus channels and the record is at most "
                   "128 s; the classic law ignores it.")
@click.option("--drive", "drive_path", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Also write the final drive to FILE (RPC III .drv/.rsp, HDF5 .h5 or CSV by "
                   "suffix), its limits and at-rest check in the file's metadata (never the run "
                   "file, the target or the FRF, also through a link: refused).")
@click.option("--html", "html_path", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Also write the run's report in the browser (one HTML file, as 'rpc report OUTPUT').")
@safety_options
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
@click.option("-o", "--output", default="run.h5", show_default=True, type=click.Path(dir_okay=False, path_type=str),
              help="Run file (HDF5 iteration_run), written after every iteration.")
@click.option("--force", is_flag=True, help="Overwrite the output if it exists.")
def iterate_cmd(target, controller, frf_path, gain, tol, accept, max_iter, band, channels, method, resume,
                external, rig_name, vehicle, taper, specimen, drive_path, abort_level, abort_factor, abort_servo_error,
                preplay_factor, abort_ramp, as_json, output, force, html_path=None) -> None:
    """Iterate the four drives until the rig's responses match the target; write the run file.

    --vehicle is the vehicle on the simulated rig (not with --external: the lab's rig carries
    its own); --specimen is the lab's model of it, a separate file."""
    from plant.units import parse_band, parse_tolerance

    from .._guard import refuse_same_file
    from ..io._lock import acquire_output_lock
    from ..iteration import IterationSettings, iterate, prepare_target
    from ..iteration._lines import check_frf
    from ..iteration._settings import check_band_lines
    from ..targets import default_target, read_target, target_record

    # toolkit errors past the option checks (a malformed file, a target the iteration refuses,
    # an identification that cannot respect the limits) are one line in the rpc group
    if not output.lower().endswith((".h5", ".hdf5")):
        _fail(f"{output}: the run file must be HDF5 (.h5 or .hdf5)")
    if external is not None:
        pass                          # OUTPUT is the external run's state: continued, or --force restarts
    elif os.path.exists(output) and not (force or resume):
        _fail(f"{output}: file exists; refusing to overwrite (use --force)", 3)
    if external is not None and vehicle is not None:
        from ._identify import EXTERNAL_VEHICLE

        _fail(EXTERNAL_VEHICLE.format(cmd="iterate"))
    if resume and external is None and not os.path.exists(output):
        _fail(f"{output}: nothing to resume (no such file)")
    refuse_same_file(output, {"target": target, "FRF": frf_path})
    if drive_path is not None:
        from ..io import format_of
        try:
            format_of(drive_path)
        except ValueError as exc:
            _fail(f"--drive {drive_path}: {exc}")
        if os.path.abspath(drive_path) == os.path.abspath(output):
            _fail(f"--drive {drive_path} is the run file")
        refuse_same_file(drive_path, {"target": target, "FRF": frf_path, "run": output})   # links too
        if os.path.exists(drive_path) and not force:
            _fail(f"{drive_path}: file exists; refusing to overwrite (use --force)", 3)
        if external is not None:
            _fail("--drive is for the simulated rig; the external loop writes DIR/drive_final.drv")
    if gain is not None and method == "improved":
        _fail("--gain is the classic law's step; the improved law takes full steps on its model "
              "and halves them when the error grows (leave --gain out)")
    gain = 0.5 if gain is None else gain
    taper_s = parse_seconds(taper, "--taper")
    tol_pct = None if tol is None else parse_tolerance(tol, "--tol")
    band_hz = parse_band(band)
    chans = None if channels is None else tuple(c.strip() for c in channels.split(",") if c.strip())
    if html_path is not None:
        if external is not None:
            _fail("--html is for a simulated run; for an external run use 'rpc report OUTPUT -o FILE'")
        if os.path.abspath(html_path) == os.path.abspath(output):
            _fail(f"--html {html_path} is the run file")
        if os.path.exists(html_path) and not force:
            _fail(f"{html_path}: file exists; refusing to overwrite (use --force)", 3)
    safety = safety_from_options(abort_level, abort_factor, abort_servo_error, preplay_factor, abort_ramp)
    settings = IterationSettings(method=method, gain=gain, tol_pct=tol_pct, max_iter=max_iter,
                                 band=band_hz, channels=chans, taper_s=taper_s, safety=safety,
                                 specimen=specimen, accept=accept)
    tol_pct = settings.tol_pct
    if target is not None and not os.path.exists(target):
        _fail(f"{target}: no such file")
    if frf_path is not None and not os.path.exists(frf_path):
        _fail(f"{frf_path}: no such file")
    tpath = target or str(default_target(vehicle))
    tg = read_target(tpath)                         # the one read of the target file
    yt = prepare_target(tg.responses, settings.channels, band_hz)   # refuse a bad target before any identification
    yt = yt.with_meta(target=target_record(tg))      # the run file names its target
    check_band_lines(band_hz, np.fft.rfftfreq(yt.n_samples, 1 / yt.fs))
    frf = None
    if frf_path is not None:
        from ..io import read_frf
        frf = read_frf(frf_path)
        check_frf(frf, yt.names, band_hz, yt.units)
    acquire_output_lock(output)      # a second writer of OUTPUT is refused until this command ends
    if external is not None:
        _iterate_external(tg, settings, frf, external, output, as_json, force)
    step = f"gain {gain:g}" if method == "classic" else "full model steps"
    click.echo(f"rpc iterate: {method} law, {controller.lower()}, {step}, tol {tol_pct:g} %, "
               f"band {band_hz[0]:g}-{band_hz[1]:g} Hz, taper {taper_s:g} s, target {tpath}"
               + ("" if settings.accept is None else f", accept {settings.accept.text()}"), err=True)
    frf_rig = getattr(frf, "meta", {}).get("rig") if frf is not None else None
    if frf_rig is not None and frf_rig != rig_name:
        click.echo(f"rpc iterate: warning: the FRF was identified on the {frf_rig} rig, the drives play on "
                   f"the {rig_name} rig (--rig); a model of another rig can make the iteration diverge",
                   err=True)
    from plant.parameters import default_bus
    from ..targets import vehicle_mismatch

    bus = vehicle or default_bus()
    for what, meta, risk in (("the target", tg.meta, "the drives would make this vehicle reproduce "
                              "another's responses"),
                             ("the FRF", getattr(frf, "meta", None) or {}, "a model of another vehicle "
                              "can make the iteration diverge")):
        why = vehicle_mismatch(meta, bus, what)
        if why:
            click.echo(f"rpc iterate: warning: {why}; {risk}", err=True)
    frf_ctrl = str(getattr(frf, "meta", {}).get("controller") or "").lower() if frf is not None else ""
    if frf_ctrl in ("nlc", "pid") and frf_ctrl != controller.lower():
        click.echo(f"rpc iterate: warning: the FRF was identified with the {frf_ctrl} controller, the drives "
                   f"play with {controller.lower()} (--controller); a model of another inner loop can make "
                   "the iteration diverge", err=True)
    # the chosen channels only from here on: a long target's other responses are not kept
    shape = replace(tg, responses=yt) if tg.wheel_inputs is not None else None
    del tg
    res = iterate(yt, settings, controller=controller.lower(), rig=rig_name, frf=frf, state_path=output,
                  resume=resume, identify_target=shape, progress=lambda m: click.echo(m, err=True),
                  bus=vehicle)
    summary = res.summary()
    summary["output"] = output if os.path.exists(output) else None
    summary["rig"] = rig_name
    if drive_path is not None:
        summary["drive_file"] = None
        if res.drive is not None:
            from ..lab.drivefile import drive_check_record, write_drive_file

            # checked against the stroke of the rig that played it (the iteration's own)
            check = drive_check_record(res.drive, res.meta["half_stroke_m"], settings.limits,
                                       iteration=_best_iteration(res),
                                       taper_s=settings.taper_s,
                                       error_window_s=res.meta.get("error_window_s"))
            summary["drive_file"] = str(write_drive_file(drive_path, res.drive, check, force=True))
            summary["drive_check"] = check
    if html_path is not None and summary["output"]:
        from ..campaigns.html_report import write_html_report

        summary["html_file"] = str(write_html_report(output, html_path, force=True))
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        click.echo(("converged" if res.converged else "NOT converged") + f": {res.message}")
        if res.history:
            h = res.history[-1]
            pre = h.get("preplay")
            for ch, e in h["error_pct"].items():
                d = h["damage_ratio"][ch]
                tr = (h.get("trac") or {}).get(ch)
                click.echo(f"  {ch:<18} rms error {e:6.2f} %, PSD error {h['psd_error_pct'][ch]:6.2f} %, "
                           f"peak {h['peak_error_pct'][ch]:+6.2f} %, "
                           + ("TRAC n/a, " if tr is None else f"TRAC {tr:.5f}, ")
                           + f"damage ratio m3/5/8 {d['m3']:.2f}/{d['m5']:.2f}/{d['m8']:.2f}"
                           + ("" if not pre else f", peak predicted/played/target "
                              f"{pre['predicted_peak'][ch]:.3g}/{pre['played_peak'][ch]:.3g}/"
                              f"{pre['target_peak'][ch]:.3g}"))
            win = res.meta.get("error_window_s")
            if win is not None:
                click.echo(f"  error measured on {win[0]:.3f}-{win[1]:.3f} s of the drive played "
                           f"(the target's span; taper {res.meta.get('taper_s', 0):g} s each side)")
        _echo_acceptance(summary)
        if summary.get("drive_file"):
            c = summary["drive_check"]
            click.echo(f"wrote {summary['drive_file']} (limits {'ok' if c['limits_ok'] else 'OVER'}, "
                       f"{'at rest' if c['at_rest'] else 'NOT at rest'} at both ends"
                       + ("" if res.converged else "; NOT converged: the best drive played, not a "
                          "replication of the target") + ")")
        if summary["output"] and not res.message.startswith("nothing left to do"):
            click.echo(f"wrote {output}")
        if summary.get("html_file"):
            click.echo(f"wrote {summary['html_file']}")
    if res.abort:
        sys.exit(EXIT_ABORTED)
    sys.exit(0 if res.converged else EXIT_NOT_CONVERGED)



def _echo_acceptance(summary) -> None:
    """One line per acceptance criterion of the last drive (where it holds from), and the one
    that held last; nothing for a run without ``--accept``."""
    from ..iteration._accept import accept_line

    if "accept" not in summary or not summary["history"]:
        return
    held = summary.get("held_from") or {}
    for name, a in (summary["history"][-1].get("acceptance") or {}).items():
        since = f"holds from drive {held[name]}" if held.get(name) is not None else \
            ("holds" if a["holds"] else "does NOT hold")
        click.echo(f"  accept {accept_line(name, a)}: {since}")
    if summary.get("last_to_hold"):
        click.echo(f"  last criterion to hold: {summary['last_to_hold']} (from drive "
                   f"{held[summary['last_to_hold']]})")


def _best_iteration(res) -> int | None:
    """The iteration whose drive is the result (:func:`rpc.iteration._step.result_iteration`)."""
    from ..iteration._step import result_iteration

    return result_iteration(res.records, res.method) if res.records else None


def _iterate_external(tg, settings, frf, directory, output, as_json, force) -> None:
    from ..lab.iterate import iterate_external

    step = iterate_external(tg.responses, settings, directory=directory, state_path=output, frf=frf, restart=force,
                            progress=lambda m: click.echo(m, err=True))
    summary = step.summary()
    summary["output"] = output if os.path.exists(output) else None
    code = {"waiting": EXIT_WAITING, "converged": 0, "aborted": EXIT_ABORTED}.get(step.status,
                                                                              EXIT_NOT_CONVERGED)
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        json_printed()                # the one JSON document of the call (exit 5 included)
        if step.status == "waiting":
            click.echo(step.message, err=True)
        sys.exit(code)
    if step.status == "waiting":
        click.echo(step.message)
        sys.exit(code)
    click.echo(("converged" if step.status == "converged" else "NOT converged") + f": {step.message}")
    _echo_acceptance(summary)
    if step.final_drive is not None:
        click.echo(f"  final drive {step.final_drive}")
    for f in step.files:
        click.echo(f"  {f.get('iteration', '-'):>3} {f['role']:<11} {f['file']}  sha256 {f['sha256']}")
    click.echo(f"wrote {output}")
    sys.exit(code)
