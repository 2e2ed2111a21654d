"""``rpc play``: play a drive file on the simulated rig and write the measured responses (issue 13).

The stand-in for a lab's rig controller in the file-exchange workflow (docs/lab.md), and a check
of a drive before a lab run.  Exit codes: 0 played, 1 bad input (a drive over the limits, wrong
channels; one line, nothing written), 3 the output exists and ``--force`` was not given.
"""

from __future__ import annotations

import json
import os

import click

from ._cli_common import fail as _fail, rig_option

__all__ = ["play_cmd"]


@click.command("play")
@click.argument("drive", type=click.Path(dir_okay=False, path_type=str))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="Response file to write; the suffix picks the format (.rsp/.drv/.tim RPC III, "
                   ".h5 HDF5, .csv).")
@click.option("--controller", default="nlc", show_default=True,
              type=click.Choice(["nlc", "pid"], case_sensitive=False), help="Inner loop of the rig.")
@rig_option
@click.option("--seed", default=None, type=click.IntRange(min=0),
              help="Seed of the rig's randomness; recorded in the output (the ideal rig is deterministic).")
@click.option("--force", is_flag=True, help="Overwrite the output if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
def play_cmd(drive, output, controller, rig_name, seed, force, as_json) -> None:
    """Play DRIVE (RPC III, HDF5 or CSV; the four drive_*_pos channels in m) on the simulated rig
    and write every measured response channel (the road target's names and units) to OUTPUT."""
    rig = rig_name
    from plant.parameters import file_hash

    from .external import play_drive
    from .io import format_of, read_timehistory_any, write_timehistory_any

    fmt = format_of(output)                    # an unknown suffix: one line, before playing
    if os.path.exists(output) and not force:
        _fail(f"{output}: file exists; refusing to overwrite (use --force)", 3)
    if not os.path.exists(drive):
        _fail(f"{drive}: no such file")
    d = read_timehistory_any(drive)
    click.echo(f"rpc play: {drive} ({d.duration:.2f} s at {d.fs:g} Hz) on the {rig} rig with "
               f"{controller.lower()} ...", err=True)
    out, info = play_drive(d, controller=controller.lower(), rig=rig, seed=seed)
    if fmt == "hdf5":
        from .io import write_signals
        meta = {"kind": "rig response", "drive_file": os.path.basename(drive),
                "drive_sha256": file_hash(drive), "rig": rig, "controller": info["controller"],
                "controller_description": info["controller_description"], "seed": seed}
        path = write_signals(output, {"responses": out}, meta=meta, force=force)
    elif fmt == "rpc3":
        hdr = {"RPCTK_PLAYED": os.path.basename(drive)[:96], "RPCTK_RIG": f"{rig} {info['controller']}",
               "RPCTK_SEED": "none" if seed is None else str(seed)}
        path = write_timehistory_any(output, out, force=force, extra_header=hdr)
    else:
        path = write_timehistory_any(output, out, force=force)
    info.update(output=str(path), drive=drive, drive_sha256=file_hash(drive),
                output_sha256=file_hash(path), channels=list(out.names))
    if as_json:
        click.echo(json.dumps(info, indent=2))
        return
    click.echo(f"wrote {path}: {out.n_channels} response channels, {out.n_samples} samples at {out.fs:g} Hz")
    click.echo(f"  peak drive {max(info['peak_position_m']) * 1e3:.2f} mm, "
               f"{max(info['peak_velocity_mps']):.3f} m/s, {max(info['peak_acceleration_mps2']):.1f} m/s^2; "
               f"max valve current {max(info['max_current_mA'].values()):.2f} mA of "
               f"{info['rated_current_mA']:g} mA")
