"""``rpc vehicle list|show|variant|datasheet``: the vehicle library, one vehicle, the vehicles a lab
would meet and what its datasheet of one says (issue 24; docs/vehicles.md).

Thin commands over :mod:`plant.vehicles` and :mod:`plant.variants`.  Exit codes: 0 success, 1 bad
input (one line on stderr: an unknown vehicle, a malformed file, a bad seed; nothing written), 2
usage error (click), 3 the output exists and ``--force`` was not given (the file untouched).
"""

from __future__ import annotations

import json
from typing import Any

import click

from ._common import fail as _fail

__all__ = ["vehicle_group"]


@click.group("vehicle")
def vehicle_group() -> None:
    """The vehicle library (data/vehicles/), one vehicle, variants and datasheets."""


@vehicle_group.command("list")
@click.option("--json", "as_json", is_flag=True, help="Print the library's names as a JSON list.")
def list_cmd(as_json: bool) -> None:
    """The library's vehicles: name, title and the optional elements on."""
    from plant.parameters import load_bus
    from plant.vehicles import library_names, vehicle_path

    names = library_names()
    if as_json:
        click.echo(json.dumps(names))
        return
    rows = []
    for name in names:
        bus = load_bus(vehicle_path(name))
        rows.append((name, bus.name, "; ".join(bus.elements.summary()) or "no optional elements"))
    width = max((len(r[0]) for r in rows), default=0)
    for name, title, summary in rows:
        click.echo(f"{name:<{width}}  {title} ({summary})")


def _seed(ctx: click.Context, param: click.Parameter, value: str) -> int:
    """``--seed``: an integer >= 0 (one error line otherwise, not click's usage text)."""
    text = str(value).strip()
    try:
        seed = int(text)
    except ValueError:
        seed = -1
    if seed < 0 or seed >= 2 ** 63:
        _fail(f"--seed {value!r}: must be an integer from 0 to 2**63 - 1")
    return seed


def _fmt(x: float, unit: str = "", digits: int = 4) -> str:
    return f"{x:.{digits}g} {unit}".rstrip()


@vehicle_group.command("show")
@click.argument("vehicle", metavar="NAME|FILE")
@click.option("--json", "as_json", is_flag=True, help="Print the vehicle as a JSON object.")
def show_cmd(vehicle: str, as_json: bool) -> None:
    """One vehicle: masses, geometry, each corner's curves, the elements on, static deflections,
    the modes on fixed ground, and its record (name, SHA-256)."""
    import numpy as np

    from plant.variants import describe_vehicle
    from plant.vehicles import load_vehicle

    from .._json import jsonable

    d = describe_vehicle(load_vehicle(vehicle))
    if as_json:
        click.echo(json.dumps(jsonable(d), indent=2))
        return
    rec, m, i, g = d["vehicle"], d["masses_kg"], d["inertias_kg_m2"], d["geometry_m"]
    click.echo(f"{rec['name']}: {rec['title']}")
    click.echo(f"  file {rec['file']}, SHA-256 {rec['sha256']}")
    extra = "".join(f", {k} {m[k]:.0f} kg" for k in ("payload", "engine") if m[k])
    axles = m["axle_load_front"] + m["axle_load_rear"]
    click.echo(f"  masses: total {m['total']:.0f} kg; body {m['sprung']:.0f} kg (with its payload){extra}; "
               f"axles {m['unsprung_front']:.0f} + {m['unsprung_rear']:.0f} kg")
    click.echo(f"  static axle loads: {m['axle_load_front']:.0f} / {m['axle_load_rear']:.0f} kg "
               f"({100 * m['axle_load_front'] / axles:.0f} / {100 * m['axle_load_rear'] / axles:.0f} %)")
    click.echo(f"  inertias: body pitch {_fmt(i['pitch'], 'kg*m^2')}, roll {_fmt(i['roll'], 'kg*m^2')}; "
               f"axles' roll {_fmt(i['unsprung_roll_front'])} / {_fmt(i['unsprung_roll_rear'], 'kg*m^2')}")
    click.echo(f"  geometry: wheelbase {g['wheelbase']:.3f} m, centre of gravity {g['cg_to_front_axle']:.3f} m "
               f"behind the front axle; spring half spacing {g['spring_half_spacing_front']:g} / "
               f"{g['spring_half_spacing_rear']:g} m; tyre half track {g['tyre_half_track_front']:g} / "
               f"{g['tyre_half_track_rear']:g} m")
    click.echo("  corner  spring at ride height        damper at +0.1 / -0.1 m/s    tyre")
    for c in d["corners"]:
        s, dm, t = c["spring"], c["damper"], c["tyre"]
        f01 = np.interp([0.1, -0.1], dm["velocity_m_per_s"], dm["force_N"])
        click.echo(f"  {c['corner']:<6}  {s['ride_height_force_N'] / 1e3:6.2f} kN, {s['rate_N_per_m'] / 1e3:6.1f} kN/m"
                   f"      {f01[0]:7.0f} / {f01[1]:7.0f} N          {t['stiffness_N_per_m'] / 1e3:.0f} kN/m, "
                   f"{t['damping_N_s_per_m']:.0f} N*s/m")
    click.echo("  (full tables: --json)")
    click.echo("  elements: " + ("; ".join(d["elements"]) or "none (the paper's model)"))
    st = d.get("static")
    if st is None:
        click.echo(f"  static equilibrium: none ({d.get('static_error')})")
        return
    click.echo("  static suspension deflection (+ extension): " + ", ".join(
        f"{n} {x * 1e3:+.1f} mm" for n, x in zip(("FL", "FR", "RR", "RL"), st["deflection_m"]))
        + "; tyre loads " + " / ".join(f"{x / 1e3:.1f}" for x in st["tyre_load_N"]) + " kN")
    if "modes" in d:
        def listed(modes: list[dict[str, Any]]) -> str:
            return ", ".join(f"{mo['name']} {mo['freq_hz']:.2f} Hz ({mo['damping_ratio'] * 100:.0f} %)" for mo in modes)

        stuck = "modes_friction_off" in d
        click.echo("  modes on fixed ground, linearised at rest" + (" (friction stuck)" if stuck else "") + ": "
                   + listed(d["modes"]))
        if stuck:
            click.echo("  modes on fixed ground with the friction sliding (seal and interleaf friction off): "
                       + listed(d["modes_friction_off"]))
    else:
        click.echo(f"  modes: not computed ({d.get('modes_error')})")


def _write(vf: Any, output: str, force: bool, inputs: dict[str, str]) -> dict[str, Any]:
    """Write the drawn file atomically (refused when it exists without ``force``), after loading it
    back as a vehicle file, packing it for the kernel and finding its static equilibrium; returns
    the written file's record."""
    from plant.equilibrium import bus_equilibrium
    from plant.errors import ToolkitError
    from plant.parameters import ParameterError, load_bus, pack_bus
    from plant.vehicles import vehicle_record

    from .._guard import refuse_same_file
    from ..io._atomic import atomic_output

    refuse_same_file(output, inputs)
    with atomic_output(output, force=force) as tmp:
        tmp.write_text(vf.text, encoding="utf-8")
        try:
            bus_equilibrium(pack_bus(load_bus(tmp)))
        except ToolkitError as exc:          # a drawing bug: the file is not left behind
            raise ParameterError(f"the drawn vehicle does not load ({exc}); nothing written") from None
    return vehicle_record(load_bus(output))


def _draw_cmd(kind: str, vehicle: str, seed: int, output: str, force: bool, as_json: bool) -> None:
    from plant.variants import draw_datasheet, draw_variant
    from plant.vehicles import vehicle_path

    from .._json import jsonable

    vf = (draw_variant if kind == "variant" else draw_datasheet)(vehicle, seed)
    for w in vf.warnings:
        click.echo(f"rpc vehicle {kind}: warning: {w}", err=True)
    rec = _write(vf, output, force, {"vehicle": str(vehicle_path(vehicle))})
    if as_json:
        click.echo(json.dumps(jsonable({"output": output, "vehicle": rec, "from": vehicle, "seed": seed,
                                        "changes": list(vf.changes), "draws": vf.draws}), indent=2))
        return
    click.echo(f"wrote {output}: {kind} of {vehicle} (seed {seed}), SHA-256 {rec['sha256']}")
    for c in vf.changes:
        click.echo("  " + c)


_SEED = click.option("--seed", required=True, callback=_seed, metavar="N",
                     help="Seed of the draw (integer >= 0): the same seed gives the same file.")
_OUTPUT = click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=str),
                       help="Vehicle file to write (TOML).")
_FORCE = click.option("--force", is_flag=True, help="Overwrite the output if it exists.")
_JSON = click.option("--json", "as_json", is_flag=True,
                     help="Print the written file's record, its changes and the drawn numbers as JSON.")


@vehicle_group.command("variant")
@click.argument("vehicle", metavar="NAME|FILE")
@_SEED
@_OUTPUT
@_FORCE
@_JSON
def variant_cmd(vehicle: str, seed: int, output: str, force: bool, as_json: bool) -> None:
    """Draw a plausible vehicle from a library one and write it as a vehicle file: scale errors,
    other curve shapes, blow-off, left/right asymmetry, damper friction, a bending mode, a payload
    (docs/vehicles.md, Variants).  Its header lists every change."""
    _draw_cmd("variant", vehicle, seed, output, force, as_json)


@vehicle_group.command("datasheet")
@click.argument("vehicle", metavar="FILE|NAME")
@_SEED
@_OUTPUT
@_FORCE
@_JSON
def datasheet_cmd(vehicle: str, seed: int, output: str, force: bool, as_json: bool) -> None:
    """Write what a lab's datasheet of a vehicle says (for --specimen): weighed masses, the
    library base's curve shapes off in scale by up to 25 %, symmetric, no friction, no mode
    (docs/vehicles.md, Datasheets)."""
    _draw_cmd("datasheet", vehicle, seed, output, force, as_json)
