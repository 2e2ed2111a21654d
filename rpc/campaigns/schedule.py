"""A durability test schedule (``rpc schedule SPEC.toml``, issue 27): iterated blocks, repeated,
against the unedited road scaled to a test distance.

A schedule file names blocks (a target each, with its iterated drive: a run file of
``rpc iterate``, or a request to iterate it now on the simulated rig), how often each is
repeated, the unedited road data it stands for (the *reference*) and the distance the test must
represent.  :func:`run_schedule` reads it (:func:`read_schedule_spec`), gets each block's run
(:func:`prepare_blocks`: read, or iterated into ``DIR/runs/``), refuses by name a block whose drive
is not converged, not at rest or over a limit, computes the test's duration and pseudo-damage
(:func:`schedule_results`, the results dict) and writes what a lab loads
(:func:`write_schedule`): ``DIR/drives/NN_<block>.drv`` (RPC III, the drive check in the
header), ``DIR/sequence.csv``, ``DIR/sequence.json`` and ``DIR/report.md``.  The folder is built
aside and put in place at the end (:class:`rpc.io._lock.StagedFolder`): a refused or failed
schedule leaves ``DIR`` as it was.

Pseudo-damage (:func:`rpc.fatigue.pseudo_damage`, ``D = sum n S^m`` over rainflow cycles) per
channel: the test's is ``D_test = sum_b repeats_b D_b`` over the blocks, ``D_b`` the damage of the
block's achieved response on its target's span (and, beside it, of its target); the reference's
is scaled to the test distance, ``D_ref x distance_test / distance_ref``; the ratio
``D_test / (D_ref x distance_test / distance_ref)`` per channel is what the schedule reports.  By
default every signal is first band-limited to the control band the drives were iterated in, as
the iteration's records do (``[damage] band = "full"``: the signals as recorded).  See
docs/schedule.md.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from plant.errors import ToolkitError
from plant.parameters import file_hash
from plant.signals import TimeHistory

__all__ = ["ScheduleError", "ScheduleRefusal", "ScheduleSpec", "BlockSpec", "Block", "read_schedule_spec",
           "prepare_blocks", "schedule_results", "write_schedule", "run_schedule", "SPEC_KEYS"]

Progress = Callable[[str], None]

#: The keys of each table of a schedule file (anything else is refused by name).
SPEC_KEYS: dict[str, tuple[str, ...]] = {
    "": ("title", "block", "reference", "test", "damage"),
    "block": ("name", "target", "road", "run", "iterate", "repeats"),
    "road": ("iri", "speed", "length", "seed"),
    "iterate": ("method", "controller", "max_iter", "tol", "accept", "band", "channels"),
    "reference": ("target", "road", "distance_km"),
    "test": ("distance_km",),
    "damage": ("exponent", "band"),
}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,39}$")
#: Repeats of one block at most: a million passes of a 2 s block are 23 days of rig time.
MAX_REPEATS = 1_000_000


class ScheduleError(ToolkitError, ValueError):
    """A schedule file that cannot be run: a bad key or value, a missing file, channels that
    differ between blocks and reference."""


class ScheduleRefusal(ScheduleError):
    """A block whose drive a lab must not load (not converged, not at rest, over a limit)."""


# -- the schedule file ---------------------------------------------------------------------------
@dataclass(frozen=True)
class BlockSpec:
    """One block as the schedule file gives it.

    ``target``: the target file (absolute), or None with ``road`` (the generated road's
    :func:`rpc.targets.make_road_target` keywords: ``iri_m_per_km`` m/km, ``speed_mps`` m/s,
    ``length_m`` m, ``seed``); ``run``: its run file, or None with ``iterate`` (the iteration's
    options: ``method``, ``controller``, ``max_iter``, ``tol_pct`` % or None, ``accept`` (the text
    of ``rpc iterate --accept``) or None, ``band`` Hz, ``channels``);
    ``repeats`` >= 1."""

    name: str
    repeats: int
    target: Path | None = None
    road: dict[str, Any] | None = None
    run: Path | None = None
    iterate: dict[str, Any] | None = None


@dataclass(frozen=True)
class ScheduleSpec:
    """A schedule file read and checked (:func:`read_schedule_spec`).

    ``reference_target`` / ``reference_road``: the unedited road data (one of the two);
    ``reference_distance_km``: its distance when given (else speed x duration from its
    metadata); ``test_distance_km``: the distance the test must represent; ``exponent``: the
    Basquin exponent, one number or per channel; ``band``: ``"control"`` or ``"full"``."""

    path: Path
    blocks: tuple[BlockSpec, ...]
    test_distance_km: float
    reference_target: Path | None = None
    reference_road: dict[str, Any] | None = None
    reference_distance_km: float | None = None
    exponent: float | dict[str, float] | None = None
    band: str = "control"
    title: str = ""


def _unknown(table: Mapping[str, Any], kind: str, where: str) -> None:
    extra = sorted(set(table) - set(SPEC_KEYS[kind]))
    if extra:
        raise ScheduleError(f"{where}: unknown key{'s' if len(extra) > 1 else ''} {', '.join(extra)} "
                            f"(known: {', '.join(SPEC_KEYS[kind])})")


def _positive(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ScheduleError(f"{where} = {v!r}: must be a positive number")
    return float(v)


def _text(v: Any, where: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise ScheduleError(f"{where} = {v!r}: must be a non-empty string")
    return v.strip()


def _file(base: Path, v: Any, where: str) -> Path:
    p = Path(_text(v, where)).expanduser()
    p = p if p.is_absolute() else base / p
    if not p.is_file():
        raise ScheduleError(f"{where} = {v!r}: no such file ({p})")
    return p


def _road(table: Any, where: str) -> dict[str, Any]:
    from plant.units import QuantityError, parse_iri, parse_length, parse_speed

    if not isinstance(table, Mapping):
        raise ScheduleError(f"{where}: must be a table {{iri = ..., speed = ..., length = ..., seed = ...}}")
    _unknown(table, "road", where)
    missing = [k for k in SPEC_KEYS["road"] if k not in table]
    if missing:
        raise ScheduleError(f"{where}: missing {', '.join(missing)} (e.g. road = {{iri = \"170in/mi\", "
                            f"speed = \"55mph\", length = \"300m\", seed = 1}})")
    seed = table["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScheduleError(f"{where}.seed = {seed!r}: must be an integer >= 0")
    try:
        return {"iri_m_per_km": parse_iri(_text(table["iri"], f"{where}.iri")),
                "speed_mps": parse_speed(_text(table["speed"], f"{where}.speed")),
                "length_m": parse_length(_text(table["length"], f"{where}.length")), "seed": int(seed)}
    except QuantityError as exc:
        raise ScheduleError(f"{where}: {exc}") from None


def _iterate_options(table: Any, where: str) -> dict[str, Any]:
    from plant.units import QuantityError, parse_band, parse_tolerance

    if not isinstance(table, Mapping):
        raise ScheduleError(f"{where}: must be a table {{method = ..., controller = ..., max_iter = ..., "
                            f"tol = ...}}")
    _unknown(table, "iterate", where)
    out: dict[str, Any] = {"method": table.get("method", "classic"),
                           "controller": str(table.get("controller", "nlc")).lower()}
    if out["method"] not in ("classic", "improved"):
        raise ScheduleError(f"{where}.method = {out['method']!r}: choose classic or improved")
    if out["controller"] not in ("nlc", "pid"):
        raise ScheduleError(f"{where}.controller = {table.get('controller')!r}: choose nlc or pid")
    mi = table.get("max_iter", 10)
    if isinstance(mi, bool) or not isinstance(mi, int) or mi < 1:
        raise ScheduleError(f"{where}.max_iter = {mi!r}: must be an integer >= 1")
    out["max_iter"] = int(mi)
    try:
        out["tol_pct"] = (parse_tolerance(_text(table["tol"], f"{where}.tol"), f"{where}.tol")
                          if "tol" in table else None)
        out["band"] = parse_band(_text(table.get("band", "0.5-50Hz"), f"{where}.band"))
    except QuantityError as exc:
        raise ScheduleError(f"{where}: {exc}") from None
    out["accept"] = _text(table["accept"], f"{where}.accept") if "accept" in table else None
    ch = table.get("channels")
    if ch is not None and (not isinstance(ch, list) or not ch or not all(isinstance(c, str) and c for c in ch)):
        raise ScheduleError(f"{where}.channels = {ch!r}: must be a list of channel names")
    out["channels"] = None if ch is None else tuple(ch)
    _settings_of(out, where)          # checked now (tolerance, acceptance, channels), before any work
    return out


def _settings_of(o: Mapping[str, Any], where: str = "iterate") -> Any:
    """The :class:`rpc.iteration.IterationSettings` of an ``iterate`` table's options (the taper
    and the rest: ``rpc iterate``'s defaults)."""
    from ..iteration import IterationError, IterationSettings

    try:
        return IterationSettings(method=o["method"], tol_pct=o["tol_pct"], max_iter=o["max_iter"],
                                 band=o["band"], channels=o["channels"], accept=o["accept"])
    except IterationError as exc:
        raise ScheduleError(f"{where}: {exc}") from None


def read_schedule_spec(path: str | os.PathLike) -> ScheduleSpec:
    """Read and check a schedule file (TOML; see docs/schedule.md): unknown keys, missing files
    (paths relative to the file), repeats < 1, bad quantities are refused with one line
    (:class:`ScheduleError`).  Channels are checked later, when the files are read."""
    from plant.parameters import read_toml

    p = Path(path)
    raw = read_toml(p, ScheduleError, "no such schedule file")
    base = p.resolve().parent
    where = str(path)
    _unknown(raw, "", where)
    blocks_raw = raw.get("block")
    if not isinstance(blocks_raw, list) or not blocks_raw:
        raise ScheduleError(f"{where}: no [[block]] table (a schedule has at least one block)")
    blocks: list[BlockSpec] = []
    seen: set[str] = set()
    for i, b in enumerate(blocks_raw, 1):
        w = f"{where}: block {i}"
        if not isinstance(b, Mapping):
            raise ScheduleError(f"{w}: must be a table")
        name = b.get("name")
        if isinstance(name, str) and _NAME.match(name):
            w = f"{where}: block {name!r}"
        _unknown(b, "block", w)
        if not isinstance(name, str) or not _NAME.match(name):
            raise ScheduleError(f"{w}: name = {name!r}: give a name of letters, digits, '_' or '-' "
                                f"(at most 40; it names the drive file)")
        if name in seen:
            raise ScheduleError(f"{w}: name {name!r} is used twice")
        seen.add(name)
        w = f"{where}: block {name!r}"
        if ("target" in b) == ("road" in b):
            raise ScheduleError(f"{w}: give target = FILE or road = {{...}} (one of the two)")
        if ("run" in b) == ("iterate" in b):
            raise ScheduleError(f"{w}: give run = RUN.h5 (its iterated drive) or iterate = {{...}} "
                                f"(iterate it now), one of the two")
        rep = b.get("repeats")
        if isinstance(rep, bool) or not isinstance(rep, int) or not 1 <= rep <= MAX_REPEATS:
            raise ScheduleError(f"{w}: repeats = {rep!r}: must be an integer from 1 to {MAX_REPEATS}")
        blocks.append(BlockSpec(
            name=name, repeats=int(rep),
            target=_file(base, b["target"], f"{w}: target") if "target" in b else None,
            road=_road(b["road"], f"{w}: road") if "road" in b else None,
            run=_file(base, b["run"], f"{w}: run") if "run" in b else None,
            iterate=_iterate_options(b["iterate"], f"{w}: iterate") if "iterate" in b else None))
    ref = raw.get("reference")
    if not isinstance(ref, Mapping):
        raise ScheduleError(f"{where}: no [reference] table (the unedited road data: target = FILE "
                            f"or road = {{...}}, optional distance_km)")
    _unknown(ref, "reference", f"{where}: [reference]")
    if ("target" in ref) == ("road" in ref):
        raise ScheduleError(f"{where}: [reference]: give target = FILE or road = {{...}} (one of the two)")
    test = raw.get("test")
    if not isinstance(test, Mapping) or "distance_km" not in test:
        raise ScheduleError(f"{where}: no [test] distance_km (the distance the test must represent)")
    _unknown(test, "test", f"{where}: [test]")
    dmg = raw.get("damage", {})
    if not isinstance(dmg, Mapping):
        raise ScheduleError(f"{where}: [damage] must be a table")
    _unknown(dmg, "damage", f"{where}: [damage]")
    exponent: float | dict[str, float] | None = None
    if "exponent" in dmg:
        e = dmg["exponent"]
        if isinstance(e, Mapping):
            exponent = {str(k): _positive(v, f"{where}: [damage] exponent.{k}") for k, v in e.items()}
        else:
            exponent = _positive(e, f"{where}: [damage] exponent")
    band = dmg.get("band", "control")
    if band not in ("control", "full"):
        raise ScheduleError(f"{where}: [damage] band = {band!r}: choose \"control\" (the band the drives "
                            f"were iterated in) or \"full\"")
    title = raw.get("title", "")
    if not isinstance(title, str):
        raise ScheduleError(f"{where}: title = {title!r}: must be a string")
    return ScheduleSpec(
        path=p, blocks=tuple(blocks), test_distance_km=_positive(test["distance_km"], f"{where}: [test] distance_km"),
        reference_target=_file(base, ref["target"], f"{where}: [reference] target") if "target" in ref else None,
        reference_road=_road(ref["road"], f"{where}: [reference] road") if "road" in ref else None,
        reference_distance_km=(_positive(ref["distance_km"], f"{where}: [reference] distance_km")
                               if "distance_km" in ref else None),
        exponent=exponent, band=band, title=title)


# -- the blocks: their runs, read or iterated, and checked ---------------------------------------------
@dataclass
class Block:
    """A block ready to schedule: its spec, target file and run file (read), and its checks.

    ``run``: the :class:`rpc.io.RunData` of its run file; ``check``: the final drive's check
    (:func:`rpc.lab.drivefile.drive_check_record`); ``refusal``: why a lab must not load it (None:
    it may)."""

    spec: BlockSpec
    target_path: Path
    run_path: Path
    run: Any
    iterated: bool
    check: dict[str, Any] = field(default_factory=dict)
    refusal: str | None = None

    @property
    def settings(self) -> dict[str, Any]:
        return dict(self.run.meta.get("settings") or {})

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(self.run.signals["target"].names)

    @property
    def drive(self) -> TimeHistory:
        return self.run.signals["drive_final"]


def _target_file(road: dict[str, Any] | None, path: Path | None, say: Progress, what: str,
                 bus: Any = None) -> Path:
    """The target file of a block or the reference: given, or its generated road's driven by
    ``bus`` (default the shipped bus; cached)."""
    if path is not None:
        return path
    from ..targets import cached_road_target, road_target_path

    assert road is not None
    if not road_target_path(**road, bus=bus).exists():
        say(f"{what}: making the road target ({road['length_m']:g} m at {road['speed_mps'] * 3.6:.1f} km/h, "
            f"IRI {road['iri_m_per_km']:.3g} m/km, seed {road['seed']}; cached)")
    return cached_road_target(**road, bus=bus)


def _read_run(path: Path, name: str) -> Any:
    from ..io import FileFormatError, read_run
    from ..iteration._state import is_played

    try:
        run = read_run(path, skip_arrays=is_played)   # not every drive played: the final one is a signal
    except (FileFormatError, OSError, ValueError) as exc:
        raise ScheduleError(f"block {name!r}: run file {path}: {exc}") from None
    missing = [s for s in ("target", "drive_final", "response_final") if s not in run.signals]
    if missing:
        raise ScheduleError(f"block {name!r}: run file {path} has no {', '.join(missing)} (no drive "
                            f"was played?)")
    st = run.meta.get("settings") or {}
    need = [k for k in ("channels", "band_hz", "taper_s", "half_stroke_m") if k not in st]
    if need:
        raise ScheduleError(f"block {name!r}: run file {path} records no {', '.join(need)} in its "
                            f"settings (not a run file of rpc iterate?)")
    return run


def _check_block(block: Block) -> None:
    """The final drive's check and why the block is refused (not converged, over a limit, not at
    rest; the run's target not the block's)."""
    from ..lab.drivefile import drive_check_record

    st, meta = block.settings, block.run.meta
    drive = block.drive
    block.check = drive_check_record(drive, float(st["half_stroke_m"]), st.get("limits"),
                                     taper_s=st.get("taper_s"), error_window_s=st.get("error_window_s"))
    why = []
    if not meta.get("converged"):
        msg = str(meta.get("message") or "").strip()
        why.append("its drive is not converged" + (f" ({msg})" if msg else ""))
    if not block.check["at_rest"]:
        over = [m for m in block.check["over"] if m.startswith("not at rest")]
        why.append("its drive is not at rest at both ends (" + "; ".join(over[:2])
                   + ("; ..." if len(over) > 2 else "") + ")")
    if not block.check["limits_ok"] or not meta.get("limits_ok", True):
        over = [m for m in block.check["over"] if not m.startswith("not at rest")]
        why.append("its drive is over a limit" + (f" ({'; '.join(over[:2])})" if over else ""))
    block.refusal = "; ".join(why) or None


def _same_target(block: Block) -> str | None:
    """Why the run file was not iterated on the block's target (None: it was)."""
    from ..iteration import IterationError, prepare_target
    from ..targets import read_target

    st = block.settings
    rt = block.run.signals["target"]
    try:
        yt = prepare_target(read_target(block.target_path).responses, st["channels"], tuple(st["band_hz"]))
    except IterationError as exc:
        return f"its target {block.target_path} cannot be the run's: {exc}"
    if yt.names != rt.names or yt.data.shape != rt.data.shape or not np.array_equal(yt.data, rt.data):
        return (f"its run file {block.run_path} was iterated on another target than "
                f"{block.target_path} ({rt.n_channels} ch x {rt.n_samples} samples at {rt.fs:g} Hz; the "
                f"target gives {yt.n_channels} x {yt.n_samples})")
    return None


def _iterate_block(spec: BlockSpec, target_path: Path, run_path: Path, rig: str, say: Progress,
                   iterate_with: Mapping[str, Any] | None, bus: Any = None) -> None:
    """Iterate the block's target on the simulated rig (as ``rpc iterate`` does), writing its run
    file ``run_path``."""
    from ..iteration import iterate, prepare_target
    from ..iteration._settings import check_band_lines
    from ..targets import read_target

    o = spec.iterate or {}
    settings = _settings_of(o, f"block {spec.name!r}: iterate")
    tg = read_target(target_path)
    try:
        yt = prepare_target(tg.responses, settings.channels, settings.band)
        check_band_lines(settings.band, np.fft.rfftfreq(yt.n_samples, 1 / yt.fs))
    except ToolkitError as exc:
        raise ScheduleError(f"block {spec.name!r}: its target {target_path} cannot be iterated: {exc}") from None
    shape = replace(tg, responses=yt) if tg.wheel_inputs is not None else None
    acc = "" if settings.accept is None else f", accept {settings.accept.text()}"
    say(f"block {spec.name!r}: iterating {target_path.name} ({o['method']} law, {o['controller']}, "
        f"tol {settings.tol_pct:g} %{acc}, at most {o['max_iter']} drives, {rig} rig)")
    kw = dict(iterate_with or {})
    if "simulate" not in kw:
        kw["rig"] = rig
        kw["bus"] = bus
    try:
        iterate(yt, settings, controller=o["controller"], state_path=run_path, identify_target=shape,
                progress=lambda m: say(f"block {spec.name!r}: {m}"), **kw)
    except ToolkitError as exc:         # e.g. an identification that cannot respect the limits
        raise ScheduleError(f"block {spec.name!r}: the iteration failed: {exc}; nothing written") from None


def _planned_channels(spec: BlockSpec) -> tuple[str, ...]:
    from ..iteration._settings import response_channels

    return tuple(response_channels((spec.iterate or {}).get("channels")))


def _warn_other_vehicles(spec: ScheduleSpec, targets: Sequence[Path], ref_path: Path, reference: Any,
                         bus: Any, say: Progress) -> None:
    """One warning line for each block target or the reference made with another vehicle than
    ``bus`` (default the shipped bus): their damage would be another vehicle's.  (A run block's
    run file is checked against its target by :func:`_same_target`.)"""
    from plant.parameters import default_bus

    from ..targets import read_target, vehicle_mismatch

    bus = bus or default_bus()
    why = vehicle_mismatch(reference.meta, bus, f"the reference {ref_path.name}")
    if why:
        say(f"warning: {why}")
    for b, tpath in zip(spec.blocks, targets):
        if b.target is not None:
            why = vehicle_mismatch(read_target(tpath, check_length=False).meta, bus,
                                   f"block {b.name!r}'s target {tpath.name}")
            if why:
                say(f"warning: {why}")


def prepare_blocks(spec: ScheduleSpec, run_dir: str | os.PathLike, *, rig: str | None = None,
                   progress: Progress | None = None,
                   iterate_with: Mapping[str, Any] | None = None,
                   bus: Any = None) -> tuple[list[Block], Any]:
    """Every block's run (its run file read, or its target iterated now into
    ``run_dir/NN_<name>.h5``) checked, and the reference target read.

    Parameters
    ----------
    spec : ScheduleSpec
    run_dir : path
        Where the iterated blocks' run files go (created when one is needed).
    rig : "realistic" or "ideal", optional
        The simulated rig the ``iterate`` blocks play on (default the realistic rig, as every
        command).
    progress : callable, optional
        One line per event.
    iterate_with : mapping, optional
        Further keywords of :func:`rpc.iteration.iterate` for the ``iterate`` blocks (e.g. a
        linear stand-in ``simulate`` with ``frf``, ``half_stroke`` and ``rated_current``).
    bus : plant.BusParameters, optional
        The vehicle (``--vehicle``, :func:`plant.vehicles.load_vehicle`) that drives the generated
        roads and that the ``iterate`` blocks' rig carries; default the shipped bus.  A warning
        (``progress``) for a block target or the reference made with another vehicle.

    Returns
    -------
    (blocks, reference)
        The blocks in the file's order and the reference :class:`rpc.targets.Target`.

    Raises
    ------
    ScheduleError
        Channels that differ between blocks, or that the reference lacks; a run file that is not
        one.
    ScheduleRefusal
        One line naming each refused block and why (the run blocks are checked before any block
        is iterated; an iterated block that is refused stops the schedule).
    """
    from plant.imperfections import DEFAULT_RIG

    from ..targets import read_target

    say = progress or (lambda m: None)
    rig = rig or DEFAULT_RIG
    targets = [_target_file(b.road, b.target, say, f"block {b.name!r}", bus) for b in spec.blocks]
    ref_path = _target_file(spec.reference_road, spec.reference_target, say, "reference", bus)
    reference = read_target(ref_path, check_length=False)
    _warn_other_vehicles(spec, targets, ref_path, reference, bus, say)
    # the channels every block iterates, the same for all and in the reference
    blocks: list[Block | None] = []
    chans: list[tuple[str, tuple[str, ...]]] = []
    for b, tpath in zip(spec.blocks, targets):
        if b.run is not None:
            run = _read_run(b.run, b.name)
            blk = Block(b, tpath, b.run, run, iterated=False)
            blocks.append(blk)
            chans.append((b.name, blk.channels))
        else:
            blocks.append(None)
            chans.append((b.name, _planned_channels(b)))
    first_name, first = chans[0]
    for name, ch in chans[1:]:
        if ch != first:
            raise ScheduleError(f"block {name!r} is on the channels {', '.join(ch)}, block {first_name!r} on "
                                f"{', '.join(first)}: every block of a schedule must be on the same channels")
    lacking = [c for c in first if c not in reference.responses.names]
    if lacking:
        raise ScheduleError(f"the reference {ref_path} has no channel {', '.join(lacking)} (the blocks are "
                            f"on {', '.join(first)})")
    _exponents(spec, first)                      # the schedule's own checks, before any iteration
    _reference_distance_km(spec, reference)
    if spec.band == "control":
        bands = {(b.name, tuple(float(x) for x in (blk.settings["band_hz"] if blk is not None
                                                   else b.iterate["band"])))
                 for b, blk in zip(spec.blocks, blocks)}
        if len({bd for _, bd in bands}) > 1:
            raise ScheduleError("the blocks are iterated in different control bands ("
                                + ", ".join(f"{n} {bd[0]:g}-{bd[1]:g} Hz" for n, bd in sorted(bands))
                                + "); give [damage] band = \"full\", or iterate them in one band")
    for b, tpath in zip(spec.blocks, targets):
        names = read_target(tpath, check_length=False).responses.names
        missing = [c for c in first if c not in names]
        if missing:
            raise ScheduleError(f"block {b.name!r}: its target {tpath} has no channel {', '.join(missing)}")
    refused = []
    for blk in blocks:
        if blk is None:
            continue
        _check_block(blk)
        other = _same_target(blk)
        if other:
            blk.refusal = f"{other}; {blk.refusal}" if blk.refusal else other
        if blk.refusal:
            refused.append(f"block {blk.spec.name!r} refused: {blk.refusal}")
    if refused:
        raise ScheduleRefusal("; ".join(refused) + "; nothing written")
    out: list[Block] = []
    for k, (b, tpath, blk) in enumerate(zip(spec.blocks, targets, blocks), 1):
        if blk is None:
            Path(run_dir).mkdir(parents=True, exist_ok=True)
            rpath = Path(run_dir) / f"{k:02d}_{b.name}.h5"
            _iterate_block(b, tpath, rpath, rig, say, iterate_with, bus)
            blk = Block(b, tpath, rpath, _read_run(rpath, b.name), iterated=True)
            _check_block(blk)
            if blk.refusal:
                raise ScheduleRefusal(f"block {b.name!r} refused: {blk.refusal}; nothing written")
        out.append(blk)
    return out, reference


# -- the figures ---------------------------------------------------------------------------------
def _exponents(spec: ScheduleSpec, channels: Sequence[str]) -> dict[str, float]:
    from ..fatigue import DEFAULT_BASQUIN_EXPONENT

    e = spec.exponent
    if isinstance(e, dict):
        unknown = [c for c in e if c not in channels]
        if unknown:
            raise ScheduleError(f"[damage] exponent: no channel {', '.join(unknown)} in the schedule "
                                f"(its channels: {', '.join(channels)})")
        return {c: float(e.get(c, DEFAULT_BASQUIN_EXPONENT)) for c in channels}
    return {c: float(DEFAULT_BASQUIN_EXPONENT if e is None else e) for c in channels}


def _band_of(blocks: Sequence[Block]) -> tuple[float, float]:
    bands = {tuple(float(x) for x in b.settings["band_hz"]) for b in blocks}
    if len(bands) > 1:
        raise ScheduleError("the blocks were iterated in different control bands ("
                            + ", ".join(f"{b.spec.name} {b.settings['band_hz'][0]:g}-{b.settings['band_hz'][1]:g} Hz"
                                        for b in blocks)
                            + "); give [damage] band = \"full\", or iterate them in one band")
    return bands.pop()


def _span_limited(x: np.ndarray, fs: float, band: tuple[float, float] | None, pad: int) -> np.ndarray:
    """``x`` (o, n) band-limited as the iteration limits its target: held at its edges over
    ``pad`` samples each side, tapered, brick-wall limited to ``band`` on the record's FFT
    (:func:`rpc.iteration._taper.band_record`, the iteration's own), its own span cut back out;
    ``band`` None: ``x``."""
    if band is None:
        return np.asarray(x, float)
    from ..iteration._taper import band_record

    return band_record(np.asarray(x, float), fs, band, pad).y[:, pad:pad + x.shape[1]]


def _block_signals(block: Block, band: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray]:
    """The block's target and achieved response (o, n_target) on the target's span, band-limited
    as the iteration's records are (``band`` None: as recorded)."""
    from ..iteration import FS
    from .pipeline import band_limit

    st = block.settings
    tg, resp = block.run.signals["target"], block.run.signals["response_final"]
    fs = float(tg.fs)
    if abs(fs - FS) > 1e-9 or abs(float(resp.fs) - fs) > 1e-9:
        raise ScheduleError(f"block {block.spec.name!r}: run file {block.run_path} is at {fs:g} Hz, "
                            f"not the iteration's {FS:g} Hz")
    pad = int(round(float(st.get("taper_s") or 0.0) * fs))
    win = st.get("error_window_s")
    i0 = int(round(float(win[0]) * fs)) if win else pad
    n = tg.n_samples
    y = resp.select(tg.names).data
    if y.shape[1] < i0 + n:
        raise ScheduleError(f"block {block.spec.name!r}: run file {block.run_path}: response_final "
                            f"({y.shape[1]} samples) does not hold the target's span ({i0}+{n})")
    if band is not None:
        y = band_limit(y, fs, band)
    return _span_limited(tg.data, fs, band, pad), y[:, i0:i0 + n]


def _reference_distance_km(spec: ScheduleSpec, reference: Any) -> tuple[float, str]:
    if spec.reference_distance_km is not None:
        return spec.reference_distance_km, "given (distance_km)"
    v = reference.speed_mps
    if v is None or v <= 0:
        raise ScheduleError(f"the reference {reference.path} records no speed: give [reference] distance_km")
    dur = reference.responses.duration
    return v * dur / 1e3, f"speed {v:.4g} m/s x duration {dur:.4g} s (its metadata)"


def _road_km(target_path: Path) -> float | None:
    """The road distance a target stands for (speed x duration from its metadata), km."""
    from ..targets import read_target

    tg = read_target(target_path, check_length=False)
    v = tg.speed_mps
    return None if v is None or v <= 0 else v * tg.responses.duration / 1e3


def schedule_results(spec: ScheduleSpec, blocks: Sequence[Block], reference: Any) -> dict[str, Any]:
    """The schedule's figures (JSON-able; no file is written or hashed here).

    Returns a dict: ``channels``; ``exponent`` per channel; ``band`` (``"control"`` with
    ``band_hz``, or ``"full"``); ``blocks`` (per block, in order: ``name``, ``repeats``,
    ``duration_s`` of one pass of its drive, taper included; ``total_s`` = repeats x duration,
    ``start_s``/``end_s`` in the test; ``road_km`` of one pass when its target records a speed;
    ``iterations``, ``final_error_pct`` (worst channel of the last drive's record), the drive
    ``check``; per channel ``damage`` and ``target_damage`` of one pass, ``ratio_to_target``);
    ``test``: ``duration_s``, ``distance_km``, per channel ``damage`` (sum of repeats x block
    damage, achieved) and ``target_damage``; ``reference``: ``file``, ``distance_km`` and how it
    was found, ``damage`` per channel, ``damage_scaled`` (x distance_test / distance_ref);
    ``ratio`` and ``target_ratio`` per channel (test / scaled reference); ``repeats_for_ratio_1``
    (every block's repeats times the one factor that brings the smallest ratio to 1, rounded up)
    with the ``ratio`` they give.
    """
    from ..fatigue import pseudo_damage
    from ..iteration import FS, prepare_target
    from ..iteration._settings import IterationSettings

    channels = blocks[0].channels
    exps = _exponents(spec, channels)
    band = _band_of(blocks) if spec.band == "control" else None
    out_blocks: list[dict[str, Any]] = []
    t = 0.0
    test_d = dict.fromkeys(channels, 0.0)
    test_td = dict.fromkeys(channels, 0.0)
    per_pass: list[np.ndarray] = []
    for k, b in enumerate(blocks, 1):
        xt, y = _block_signals(b, band)
        d = np.array([pseudo_damage(y[j], exps[c]) for j, c in enumerate(channels)])
        td = np.array([pseudo_damage(xt[j], exps[c]) for j, c in enumerate(channels)])
        per_pass.append(d)
        dur = float(b.drive.duration)
        total = b.spec.repeats * dur
        hist = b.run.meta.get("history") or []
        last = hist[-1] if hist else {}
        km = _road_km(b.target_path)
        out_blocks.append({
            "order": k, "name": b.spec.name, "repeats": b.spec.repeats,
            "target": str(b.target_path), "run": str(b.run_path), "iterated": b.iterated,
            "drive_fs_hz": float(b.drive.fs), "drive_samples": int(b.drive.n_samples),
            "duration_s": dur, "taper_s": float(b.settings.get("taper_s") or 0.0),
            "target_duration_s": float(b.run.signals["target"].duration),
            "total_s": total, "start_s": t, "end_s": t + total,
            "road_km": km, "total_road_km": None if km is None else km * b.spec.repeats,
            "method": b.settings.get("method"), "controller": b.settings.get("controller"),
            "iterations": len(hist), "converged": bool(b.run.meta.get("converged")),
            "final_error_pct": (max(last["error_pct"].values()) if last.get("error_pct") else None),
            "check": b.check,
            "damage": {c: float(v) for c, v in zip(channels, d)},
            "target_damage": {c: float(v) for c, v in zip(channels, td)},
            "ratio_to_target": {c: float(a / v) if v > 0 else None for c, a, v in zip(channels, d, td)}})
        t += total
        for j, c in enumerate(channels):
            test_d[c] += b.spec.repeats * float(d[j])
            test_td[c] += b.spec.repeats * float(td[j])
    ref = reference.responses
    missing = [c for c in channels if c not in ref.names]
    if missing:
        raise ScheduleError(f"the reference has no channel {', '.join(missing)}")
    ref_y = prepare_target(ref, channels)          # at the iteration's rate, as the blocks' targets
    pad = int(round(IterationSettings().taper_s * FS))
    ry = _span_limited(ref_y.data, ref_y.fs, band, pad)
    ref_d = {c: float(pseudo_damage(ry[j], exps[c])) for j, c in enumerate(channels)}
    ref_km, how = _reference_distance_km(spec, reference)
    scale = spec.test_distance_km / ref_km
    scaled = {c: ref_d[c] * scale for c in channels}
    ratio = {c: (test_d[c] / scaled[c] if scaled[c] > 0 else None) for c in channels}
    tratio = {c: (test_td[c] / scaled[c] if scaled[c] > 0 else None) for c in channels}
    known = [r for r in ratio.values() if r]
    suggest = None
    if known:
        factor = 1.0 / min(known)
        reps = [max(1, math.ceil(b.spec.repeats * factor - 1e-9)) for b in blocks]
        d_new = {c: sum(r * float(p[j]) for r, p in zip(reps, per_pass)) for j, c in enumerate(channels)}
        suggest = {"factor": factor, "repeats": dict(zip((b.spec.name for b in blocks), reps)),
                   "duration_s": sum(r * ob["duration_s"] for r, ob in zip(reps, out_blocks)),
                   "ratio": {c: (d_new[c] / scaled[c] if scaled[c] > 0 else None) for c in channels}}
    return {
        "format": "rpc-toolkit schedule", "version": 1, "spec": str(spec.path), "title": spec.title,
        "channels": list(channels), "exponent": exps, "band": spec.band,
        "band_hz": None if band is None else list(band),
        "blocks": out_blocks,
        "test": {"duration_s": t, "distance_km": spec.test_distance_km, "damage": test_d,
                 "target_damage": test_td},
        "reference": {"file": str(reference.path), "distance_km": ref_km, "distance_from": how,
                      "duration_s": float(ref.duration), "damage": ref_d, "damage_scaled": scaled,
                      "scale": scale},
        "ratio": ratio, "target_ratio": tratio, "repeats_for_ratio_1": suggest,
        "refused": [],
    }


# -- the files a lab loads -------------------------------------------------------------------------
SEQUENCE_COLUMNS = ("order", "block", "drive_file", "sha256", "repeats", "duration_s", "total_s",
                    "start_s", "cumulative_s")


def write_schedule(results: dict[str, Any], blocks: Sequence[Block], out_dir: str | os.PathLike, *,
                   command: str = "rpc schedule") -> dict[str, Any]:
    """Write the drive files, the sequence (CSV and JSON) and the report into ``out_dir`` (a
    fresh folder: the caller stages it) and add to ``results`` each block's ``drive_file``
    (relative to ``out_dir``), its ``sha256`` and the check of the file as read back
    (``file_check``: read, at rest); returns ``results``."""
    from ..io import read_timehistory_any
    from ..iteration._taper import at_rest
    from ..lab.drivefile import write_drive_file
    from ._schedule_report import write_schedule_report

    out = Path(out_dir)
    (out / "drives").mkdir(parents=True, exist_ok=True)
    rows = []
    for ob, b in zip(results["blocks"], blocks):
        rel = f"drives/{ob['order']:02d}_{ob['name']}.drv"
        path = write_drive_file(out / rel, b.drive, b.check)
        back = read_timehistory_any(path)
        rest = at_rest(back.data, back.fs)
        ob["drive_file"] = rel
        ob["sha256"] = file_hash(path)
        ob["file_check"] = {"read": True, "at_rest": bool(rest["ok"]), "over": rest["over"],
                            "samples": int(back.n_samples), "fs_hz": float(back.fs)}
        if not rest["ok"]:
            raise ScheduleRefusal(f"block {ob['name']!r} refused: its drive file is not at rest as "
                                  f"written ({'; '.join(rest['over'][:2])}); nothing written")
        rows.append({"order": ob["order"], "block": ob["name"], "drive_file": rel, "sha256": ob["sha256"],
                     "repeats": ob["repeats"], "duration_s": ob["duration_s"], "total_s": ob["total_s"],
                     "start_s": ob["start_s"], "cumulative_s": ob["end_s"]})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SEQUENCE_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in r.items()})
    (out / "sequence.csv").write_text(buf.getvalue())
    seq = {"format": "rpc-toolkit schedule sequence", "version": 1, "spec": results["spec"],
           "total_duration_s": results["test"]["duration_s"], "blocks": rows}
    (out / "sequence.json").write_text(json.dumps(seq, indent=2) + "\n")
    results["files"] = {"sequence_csv": "sequence.csv", "sequence_json": "sequence.json",
                        "report": "report.md", "results": "results.json"}
    write_schedule_report(results, out / "report.md", command=command)
    from .._json import jsonable

    (out / "results.json").write_text(json.dumps(jsonable(results), indent=2) + "\n")
    return results


def run_schedule(spec_path: str | os.PathLike, out_dir: str | os.PathLike, *, force: bool = False,
                 rig: str | None = None, progress: Progress | None = None, command: str = "rpc schedule",
                 iterate_with: Mapping[str, Any] | None = None, bus: Any = None) -> dict[str, Any]:
    """Read the schedule file ``spec_path``, prepare and check its blocks, compute its figures and
    write its folder ``out_dir`` (built aside, put in place at the end); returns the results dict
    (:func:`schedule_results`, with the files written: paths relative to ``out_dir``).

    Raises :class:`rpc.io.OutputExistsError` when ``out_dir`` exists and is not empty (unless
    ``force``), :class:`ScheduleError` for a bad schedule, :class:`ScheduleRefusal` naming a
    refused block; in each case ``out_dir`` is left as it was.  ``rig``, ``iterate_with``, ``bus``:
    see :func:`prepare_blocks`."""
    from ..io import OutputExistsError
    from ..io._lock import OutputLock, StagedFolder

    t0 = time.perf_counter()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ScheduleError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise OutputExistsError(out)
    spec = read_schedule_spec(spec_path)
    from .._guard import refuse_inside

    inputs: dict[str, Any] = {"schedule": spec.path, "reference target": spec.reference_target}
    for b in spec.blocks:
        inputs.update({f"block {b.name!r} target": b.target, f"block {b.name!r} run": b.run})
    refuse_inside(out, inputs)          # DIR is replaced at the end: it may not hold an input
    say = progress or (lambda m: None)
    with OutputLock(out), StagedFolder(out, progress=say) as stage:
        blocks, reference = prepare_blocks(spec, stage.path / "runs", rig=rig, progress=say,
                                           iterate_with=iterate_with, bus=bus)
        for b in blocks:            # the run files as the folder will hold them
            if b.iterated:
                b.run_path = out / b.run_path.relative_to(stage.path)
        res = schedule_results(spec, blocks, reference)
        res["rig"] = rig if any(b.iterated for b in blocks) else None
        from plant.parameters import default_bus
        from plant.vehicles import vehicle_record

        res["vehicle"] = vehicle_record(bus or default_bus())
        res["wall_time_s"] = time.perf_counter() - t0
        for ob, b in zip(res["blocks"], blocks):
            if b.iterated:
                ob["run"] = os.path.relpath(b.run_path, out)
        write_schedule(res, blocks, stage.path, command=command)
        stage.commit()
    return res
