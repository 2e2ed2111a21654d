"""``rpc iri``: International Roughness Index of a profile file.

A thin command: it parses options, calls :func:`rpc.io.read_profile` and
:meth:`plant.road.RoadProfile.iri`, and prints.  Exit codes: 0 success,
1 unreadable or invalid profile (one line on stderr), 2 usage error (click).
"""

from __future__ import annotations

import json
import sys

import click

from plant.road import IN_PER_MILE_PER_M_PER_KM, RoadError
from plant.units import check_road_iri, parse_length

from ..io.profile import read_profile

__all__ = ["iri_cmd"]

EXIT_BAD_INPUT = 1


def _length(ctx: click.Context, param: click.Parameter, value: str | None) -> float | None:
    if value is None:
        return None
    try:
        return parse_length(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc), ctx=ctx, param=param) from None


def _summary(profile, segment_m: float | None) -> dict:
    tracks = ["left"] if profile.n_tracks == 1 else ["left", "right"]
    res = {t: profile.iri(t, segment_length_m=segment_m) for t in tracks}
    first = res[tracks[0]]
    whole = sum(r.iri_m_per_km for r in res.values()) / len(res)
    seg_iri = sum(r.segment_iri_m_per_km for r in res.values()) / len(res)
    segments = [{"start_m": float(a), "end_m": float(b), "iri_m_per_km": float(v),
                 "iri_in_per_mile": float(v * IN_PER_MILE_PER_M_PER_KM)}
                for a, b, v in zip(first.segment_start_m, first.segment_end_m, seg_iri)]
    out = {
        "file": str(profile.meta.get("source", "")),
        "format": profile.meta.get("format", ""),
        "n_tracks": profile.n_tracks,
        "dx_m": profile.dx,
        "n_samples": profile.n_samples,
        "start_m": profile.start_m,
        "end_m": float(profile.distance[-1]),
        "length_m": profile.length_m,
        "iri_m_per_km": whole,
        "iri_in_per_mile": whole * IN_PER_MILE_PER_M_PER_KM,
        "segment_length_m": segment_m,
        "segments": segments,
        "method": "ASTM E1926 golden car, 80 km/h, 250 mm moving average when dx < 0.25 m, "
                  "initial slope over first 11 m, one run over the whole profile",
    }
    if len(tracks) == 2:
        out["aggregate"] = "mean of left and right tracks (MRI)"
        out["tracks"] = {t: {"iri_m_per_km": r.iri_m_per_km,
                             "iri_in_per_mile": r.iri_in_per_mile,
                             "segments": r.segments()} for t, r in res.items()}
    return out


@click.command("iri")
@click.argument("profile", type=click.Path(dir_okay=False, path_type=str))
@click.option("--segment", "segment_m", callback=_length, default=None, metavar="LENGTH",
              help="Segment length with unit, e.g. 100m or 0.1km: a whole number of profile "
                   "samples, at least 4 (segments start at the first sample; a trailing "
                   "partial segment is not reported).")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
def iri_cmd(profile: str, segment_m: float | None, as_json: bool) -> None:
    """Print the IRI (ASTM E1926) of PROFILE, a column-text or ERD v2 file.

    Whole length and, with --segment, per segment, in m/km and in/mile.  For a
    two-track file the figures are the mean of both tracks (MRI); --json also
    lists each track.
    """
    try:
        prof = read_profile(profile)
        summary = _summary(prof, segment_m)
        # a NaN or absurd figure is an error, not a result (heights in mm read as m)
        check_road_iri(summary["iri_m_per_km"], "IRI")
    except (RoadError, ValueError, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if profile not in msg:
            msg = f"{profile}: {msg}"
        ctx = click.get_current_context(silent=True)
        if ctx is not None:
            ctx.meta["rpc.error"] = msg
        click.echo(f"error: {msg}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    s = summary
    kind = "mean of 2 tracks (MRI)" if s["n_tracks"] == 2 else "single track"
    click.echo(f"{s['file']}: {s['n_samples']} samples, dx = {s['dx_m']:g} m, "
               f"{s['start_m']:g}-{s['end_m']:g} m ({s['length_m']:g} m), {kind}")
    click.echo(f"IRI whole length: {s['iri_m_per_km']:.4f} m/km = {s['iri_in_per_mile']:.1f} in/mile")
    if "tracks" in s:
        for t, r in s["tracks"].items():
            click.echo(f"  {t:<5s}: {r['iri_m_per_km']:.4f} m/km = {r['iri_in_per_mile']:.1f} in/mile")
    if s["segments"]:
        click.echo(f"{'start_m':>10s} {'end_m':>10s} {'m/km':>8s} {'in/mile':>8s}")
        for g in s["segments"]:
            click.echo(f"{g['start_m']:10.2f} {g['end_m']:10.2f} {g['iri_m_per_km']:8.4f} "
                       f"{g['iri_in_per_mile']:8.1f}")
