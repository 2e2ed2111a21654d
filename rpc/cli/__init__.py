"""The ``rpc`` command: a thin click group; each command parses options and calls the library.

Conventions (DESIGN.md section 6): a short human summary on stdout, ``--json`` for a
machine-readable one, progress on stderr, one clear error line and a non-zero exit for bad input.
"""

from __future__ import annotations

import json
import sys

import click

from .. import __version__
from ..bench import MAX_REPEATS
from ._common import ToolkitGroup, fail as _fail, rig_option, vehicle_option
from ._data import convert_cmd, validate_cmd
from ._edit import edit_cmd
from plant.units import IN_PER_MILE_PER_M_PER_KM, parse_iri, parse_length, parse_speed

from ._road import iri_cmd
from ._identify import identify_cmd
from ._iterate import iterate_cmd
from ._play import play_cmd
from ._compare import compare_cmd
from ._paper import paper_cmd
from ._study import study_cmd
from ._report import report_cmd
from ._schedule import schedule_cmd
from ._vehicle import vehicle_group

__all__ = ["main"]


@click.group(cls=ToolkitGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="rpc")
def main() -> None:
    """Iterative drive-file generation for a simulated four-post road simulator."""


@main.command("bench")
@click.option("--duration", default=30.0, show_default=True, type=click.FloatRange(min=1.0),
              help="Simulated seconds of the road drive.")
@click.option("--reference-seconds", default=0.2, show_default=True, type=click.FloatRange(min=0.01),
              help="Simulated seconds for the slow solve_ivp reference implementation (at most "
                   "--duration: it runs on the same drive).")
@click.option("--repeats", default=3, show_default=True, type=click.IntRange(min=1, max=MAX_REPEATS),
              help=f"Timings are the best of this many runs (1 to {MAX_REPEATS}).")
@rig_option
@vehicle_option
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON on stdout.")
def bench_cmd(duration: float, reference_seconds: float, repeats: int, rig_name: str, vehicle,
              as_json: bool) -> None:
    """Real-time factor of the rig (NLC, PID + dp, on the road), speed-up, peak memory."""
    from .._guard import check_sim_seconds
    from ..bench import run_bench

    check_sim_seconds(duration, f"--duration {duration:g}", "shorten --duration", factor=2.0)
    res = run_bench(duration, reference_seconds=reference_seconds, repeats=repeats, rig=rig_name,
                    bus=vehicle, progress=lambda m: click.echo(m, err=True))
    if as_json:
        click.echo(json.dumps(res.to_json(), indent=2))
        return
    r, e = res.realtime_factor, res.realtime_factor_end_to_end
    click.echo(f"{res.rig} rig benchmark, vehicle {res.vehicle['name']}, {res.duration_s:g} s road drive at "
               f"{res.control_rate_hz:g} Hz control rate, one core:")
    for key, label in (("nlc", "rig with NLC"), ("pid", "rig with PID + dp"), ("road", "on the road")):
        tail = f" ({e[key]:.0f}x including drive preparation)" if key != "road" else ""
        if r[key] is None:
            click.echo(f"  {label:<18} stopped: {res.extra['stopped'][key]}")
            continue
        click.echo(f"  {label:<18} {r[key]:7.0f}x real time{tail}")
    if res.speedup_vs_reference is not None:
        click.echo(f"  speed-up over the solve_ivp reference: {res.speedup_vs_reference:.0f}x "
                   f"({res.reference_seconds_per_simulated_s:.1f} s vs "
                   f"{res.kernel_seconds_per_simulated_s * 1e3:.2f} ms per simulated second)")
    click.echo(f"  peak memory: {res.peak_memory_mb:.0f} MB")


def _parsed(parser):
    def callback(ctx: click.Context, param: click.Parameter, value: str | None):
        if value is None:
            return None
        try:
            return parser(value)
        except ValueError as exc:
            raise click.BadParameter(f"{value!r}: {exc}", ctx=ctx, param=param) from None
    return callback


@main.command("road")
@click.option("--iri", "iri", default=None, metavar="IRI",
              callback=_parsed(parse_iri),
              help="Roughness of the generated road, e.g. 170in/mi or 2.68m/km (default the "
                   "vehicle's road_iri, else 170in/mi).")
@click.option("--profile", "profile", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="A measured profile (two-column text or ERD) instead of a generated road.")
@click.option("--speed", default=None, metavar="SPEED",
              callback=_parsed(parse_speed),
              help="Vehicle speed: 55mph, 88km/h or 24.6m/s (default the vehicle's road_speed, "
                   "else 55mph).")
@click.option("--length", default="500m", show_default=True, metavar="LENGTH",
              callback=_parsed(parse_length),
              help="Length of the generated road (not with --profile: the whole profile is driven).")
@click.option("--seed", default=None, type=click.IntRange(min=0),
              help="Seed of the generated road (default: the toolkit's; not with --profile).")
@click.option("--fs", default=1024, show_default=True, type=click.Choice(["256", "512", "1024", "2048"]),
              help="Sample rate of the target file (Hz).")
@click.option("-o", "--output", default="road_response.h5", show_default=True,
              type=click.Path(dir_okay=False, path_type=str),
              help="Target file to write: HDF5, .h5 or .hdf5 (another suffix is refused; "
                   "'rpc convert' makes an RPC III or CSV copy of its responses).")
@vehicle_option
@click.option("--force", is_flag=True, help="Overwrite the output if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
def road_cmd(iri, profile, speed, length, seed, fs, output, vehicle, force, as_json) -> None:
    """Run the vehicle on a road (no rig) and write the road-response target file.

    Without --iri and --speed the vehicle's own default road target (its file's road_iri and
    road_speed, docs/vehicles.md), else 170 in/mi at 55 mph."""
    import os

    from plant.parameters import default_bus
    from plant.vehicles import vehicle_record

    from ..targets import DEFAULT_SPEED_MPS, check_target_output, make_road_target, \
        road_target_defaults, write_road_target

    if iri is not None and profile is not None:
        _fail("give --iri or --profile, not both")
    if profile is not None:
        src = click.get_current_context().get_parameter_source
        given = [o for o, p in (("--length", "length"), ("--seed", "seed"))
                 if src(p) == click.core.ParameterSource.COMMANDLINE]
        if given:
            _fail(f"{' and '.join(given)} describe{'s' if len(given) == 1 else ''} the generated road; "
                  f"with --profile the whole profile is driven (cut the profile file to change its length)")
    from .._guard import refuse_same_file

    refuse_same_file(output, {"profile": profile})
    check_target_output(output)              # HDF5 only: refused before the road is simulated
    if os.path.exists(output) and not force:
        _fail(f"{output}: file exists; refusing to overwrite (use --force)", 3)
    bus = vehicle or default_bus()
    own = road_target_defaults(bus)           # the vehicle's default road (none for the shipped bus)
    if speed is None:
        speed = own.get("speed_mps", DEFAULT_SPEED_MPS)
    if iri is None and profile is None:
        iri = own.get("iri_m_per_km")
    rec = vehicle_record(bus)
    click.echo(f"rpc road: {rec['name']} on {'profile ' + profile if profile else 'a generated road'} at "
               f"{speed * 3.6:.1f} km/h ...", err=True)
    # toolkit errors (a malformed profile, an impossible rate) become one line in the rpc group
    target = make_road_target(speed_mps=speed, profile_file=profile, iri_m_per_km=iri,
                              length_m=length, seed=seed, fs=float(fs), bus=bus)
    path = write_road_target(output, target, force=force)
    from ..targets import road_target_warnings

    for w in road_target_warnings(target):
        click.echo(f"rpc road: warning: {w}", err=True)
    r = target.responses
    summary = {"output": str(path), "iri_m_per_km": target.iri_m_per_km, "fs_hz": r.fs,
               "duration_s": r.duration, "channels": list(r.names),
               "speed_mps": speed, "road": target.meta["road"],
               "liftoff_time_s": target.meta["liftoff_time_s"], "vehicle": target.meta["vehicle"]}
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    iri_t = target.iri_m_per_km
    click.echo(f"wrote {path}: {r.n_channels} response channels, {r.duration:.2f} s at {r.fs:g} Hz")
    click.echo(f"  road IRI left {iri_t['left']:.3f} m/km ({iri_t['left'] * IN_PER_MILE_PER_M_PER_KM:.1f} in/mi), "
               f"right {iri_t['right']:.3f} m/km ({iri_t['right'] * IN_PER_MILE_PER_M_PER_KM:.1f} in/mi); speed "
               f"{speed * 3.6:.1f} km/h")
    click.echo(f"  vehicle {rec['name']} ({rec['title']}), SHA-256 {rec['sha256'][:12]}...")


main.add_command(iri_cmd)
main.add_command(validate_cmd)
main.add_command(convert_cmd)
main.add_command(edit_cmd)
main.add_command(identify_cmd)
main.add_command(iterate_cmd)
main.add_command(play_cmd)
main.add_command(compare_cmd)
main.add_command(paper_cmd)
main.add_command(study_cmd)
main.add_command(report_cmd)
main.add_command(schedule_cmd)
main.add_command(vehicle_group)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
