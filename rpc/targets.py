"""Road-response targets: the bus driven on a road ("on the road" mode), written as the file the
outer loop iterates towards.

A target file (HDF5 schema v1, docs/file-formats.md) holds two signal groups:

- ``responses``: the four spindle vertical accelerations, the body accelerations at the four
  suspension points and the body bounce/pitch/roll accelerations, at a lab file rate (default
  1024 Hz), anti-alias filtered from the 5 kHz simulation;
- ``wheel_inputs``: the four road heights under the tyres at the same rate (for tracking metrics;
  the iteration does not use them);

and metadata naming the road (generated: ISO 8608 seed and IRI; or the measured profile file and
its hash), the per-track IRI, the speed, and the vehicle (``vehicle``: its record,
:func:`plant.vehicles.vehicle_record`; and, as before, ``vehicle_file`` and ``vehicle_sha256``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from plant.channels import CORNERS, ROAD_CHANNELS, ROAD_UNITS
from plant.on_road import SEGMENT_S, simulate_road_segments
from plant.parameters import BusParameters, default_bus, file_hash
from plant.vehicles import vehicle_record
from plant.road import IN_PER_MILE_PER_M_PER_KM, RoadProfile, paper_road, wheel_inputs

from plant.signals import StreamResampler, TimeHistory

from .io.profile import read_profile

__all__ = ["Target", "RoadTarget", "TARGET_CHANNELS", "read_target", "make_road_target",
           "signal_floor", "signal_problems", "TRANSDUCER_RESOLUTION", "BAND_MIN_FRACTION", "NO_SIGNAL_RELATIVE",
           "LIFTOFF_WARN_FRACTION", "road_target_warnings",
           "write_road_target", "check_target_output", "default_target_path", "default_target",
           "cache_dir", "road_target_path", "cached_road_target",
           "target_vehicle_sha256", "vehicle_mismatch", "road_target_defaults", "target_record"]

TARGET_CHANNELS = (tuple(f"spindle_{c}_acc" for c in CORNERS) + tuple(f"body_{c}_acc" for c in CORNERS)
                   + ("body_bounce_acc", "body_pitch_acc", "body_roll_acc"))
SIM_INPUT_RATE = 2048.0     # Hz: wheel inputs handed to the 5 kHz on-the-road simulation
DEFAULT_SPEED_MPS = 55 * 0.44704


@dataclass(frozen=True)
class Target:
    """What the outer loop iterates towards, read once: responses, wheel inputs, description.

    Made by :func:`read_target` (a file) or :func:`make_road_target` (the bus driven over a
    road); frozen.

    Attributes
    ----------
    responses : TimeHistory, shape (n_channels, n_samples)
        The responses to reproduce on the rig (a road target: spindle and body accelerations).
    wheel_inputs : TimeHistory (4, n_samples) or None
        The road heights under the tyres (m) that produced them, when the file has them: they
        shape the identification drive and measure how close a drive comes to the road.
    meta : dict
        The file's metadata (road, IRI, speed, vehicle file and hash for an ``rpc road`` target).
    path : Path or None
        The file it was read from (None for a target made in memory).
    iri_m_per_km : dict[str, float]
        The road's IRI per wheel track (``"left"``, ``"right"``), m/km, from ``meta``
        (a ``KeyError`` for a target whose metadata has none).
    speed_mps : float or None
        The road speed (m/s) from ``meta``, None when the file does not say.
    name : str
        How reports name it: the file name, else ``"target"``.

    Examples
    --------
    >>> from rpc import read_target
    >>> target = read_target("road_response.h5")        # doctest: +SKIP
    >>> target.responses.names[:2], target.wheel_inputs is not None   # doctest: +SKIP
    (('spindle_FL_acc', 'spindle_FR_acc'), True)
    """

    responses: TimeHistory
    wheel_inputs: TimeHistory | None
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def iri_m_per_km(self) -> dict[str, float]:
        return dict(self.meta["iri_m_per_km"])

    @property
    def speed_mps(self) -> float | None:
        """The road speed (m/s) from the metadata, None when the file does not say."""
        v = self.meta.get("speed_mps")
        return float(v) if isinstance(v, (int, float)) else None

    @property
    def name(self) -> str:
        """How reports name it: the file name, else ``"target"``."""
        return self.path.name if self.path is not None else "target"


#: The name :func:`make_road_target` has always returned under.
RoadTarget = Target


def target_record(target: Target) -> dict[str, Any]:
    """What a run file records of the target it iterated (the metadata ``target`` of its
    ``target`` signal; reports name the target by it): the file it was read from (``source``,
    None for a target made in memory), its ``kind`` and road speed (``speed_kmh``) when its
    metadata says."""
    out: dict[str, Any] = {"source": None if target.path is None else str(target.path)}
    for key in ("kind", "speed_kmh"):
        if isinstance(target.meta.get(key), (str, int, float)):
            out[key] = target.meta[key]
    return out


def read_target(path: str | os.PathLike, *, check_length: bool = True) -> Target:
    """Read a target file once: its responses, its wheel inputs if any, its metadata.

    An HDF5 file's ``responses`` group (an ``rpc road`` target), or its only signal group, are
    the responses and ``wheel_inputs`` the road under the tyres; any other supported file (RPC
    III, CSV, HDF5 with one time history) is responses only.

    Parameters
    ----------
    path : str or os.PathLike
        The target file: HDF5 (``.h5``, ``.hdf5``), RPC III or CSV, chosen by its suffix.
    check_length : bool, keyword-only
        Refuse a target too long to iterate (:func:`rpc._guard.check_target_seconds`, the
        refusal ``prepare_target`` makes on the record) from the file's header, before its data
        is read (default True; False for a reader that does not iterate it).

    Returns
    -------
    Target
        The responses, the wheel inputs (None unless an HDF5 file holds a ``wheel_inputs``
        group), the file's metadata (empty for a file other than such an HDF5 file) and ``path``.

    Raises
    ------
    rpc.io.FileFormatError
        A file that cannot be read, with the file named (a :class:`~plant.errors.ToolkitError`);
        among them :class:`rpc.io.SchemaError` for wheel inputs that are not road heights in m.
    plant.errors.InputError
        With ``check_length``: a target too long to iterate in this machine's memory.

    Examples
    --------
    >>> from rpc import read_target
    >>> target = read_target("road_response.h5")      # doctest: +SKIP
    >>> target.name, target.wheel_inputs is None         # doctest: +SKIP
    ('road_response.h5', False)
    """
    from ._guard import check_target_seconds
    from .io import FORMAT_BY_EXTENSION, read_timehistory_any, record_extent
    from .io.hdf5 import read_signal_file

    p = Path(path)
    extent = record_extent(p) if check_length and p.suffix.lower() in FORMAT_BY_EXTENSION else None
    if extent is not None:                 # a target too long to iterate: refused from its header
        check_target_seconds(extent[1] / extent[2])
    if p.suffix.lower() in (".h5", ".hdf5"):
        try:
            groups, meta = read_signal_file(p)
        except ValueError:
            groups, meta = {}, {}
        if groups:
            responses = groups.get("responses")
            if responses is None and len(groups) == 1:
                responses = next(iter(groups.values()))
            if responses is not None:
                wheels = groups.get("wheel_inputs")
                if wheels is not None:
                    check_wheel_inputs(wheels, p)
                return Target(responses, wheels, meta, p)
    return Target(read_timehistory_any(p), None, {}, p)


#: A road under a tyre: heights beyond this (m) are not a road (a profile in mm labelled m).
MAX_WHEEL_INPUT_M = 1.0


def check_wheel_inputs(wheels: TimeHistory, path: str | os.PathLike = "") -> None:
    """Refuse wheel inputs that are not road heights in metres: another unit, non-finite values,
    or a peak above :data:`MAX_WHEEL_INPUT_M` (with the likely mistake, mm read as m)."""
    from .io.errors import SchemaError

    for name, unit in zip(wheels.names, wheels.units):
        if unit.strip() != "m":
            raise SchemaError(path, f"wheel input {name} is in {unit!r}; road heights must be in m",
                              "/wheel_inputs")
    data = np.asarray(wheels.data, float)
    if not np.all(np.isfinite(data)):
        raise SchemaError(path, "wheel inputs have NaN or infinite samples", "/wheel_inputs")
    peak = float(np.max(np.abs(data - data.mean(axis=1, keepdims=True)))) if data.size else 0.0
    if peak > MAX_WHEEL_INPUT_M:
        hint = "; heights in mm read as m?" if peak / 1000 <= MAX_WHEEL_INPUT_M else ""
        raise SchemaError(path, f"wheel inputs reach {peak:.4g} m from their mean; a road under a "
                                f"tyre stays within {MAX_WHEEL_INPUT_M:g} m{hint}", "/wheel_inputs")


#: A channel's rms in a band below this fraction of its whole rms (mean removed; 0.1 %, -60 dB in
#: power) holds no energy there: the band is leakage and rounding, not the channel's signal.
BAND_MIN_FRACTION = 1e-3
#: A channel whose rms about its mean is at most this fraction of its peak |value| is a constant
#: (DC only, or its rounding): no signal, whatever its unit.
NO_SIGNAL_RELATIVE = 1e-12


TRANSDUCER_RESOLUTION: dict[str, float] = {
    "m/s^2": 1.5e-3,    # ICP accelerometer, +/-50 g class (PCB 352C33): 0.00015 g rms broadband
    "m": 5.0e-6,        # DC-LVDT of 250 mm range with its conditioner: 0.002 % FS rms
    "Pa": 7.0e3,        # strain-gauge pressure transducer 0-35 MPa: 0.02 % FS rms
}
"""The broadband resolution (rms) of a lab's transducers by the unit they measure in, from their
datasheets: what a lab knows of its sensors (the simulated rig models the same classes)."""

_UNIT_SPELLINGS = {"m/s2": "m/s^2", "m/s**2": "m/s^2", "rad/s^2": "m/s^2", "rad/s2": "m/s^2",
                   "rad/s**2": "m/s^2"}


def signal_floor(unit: str) -> float | None:
    """The smallest rms a channel in ``unit`` can be measured with, or None for a unit without one.

    The resolution of the lab's transducers (:data:`TRANSDUCER_RESOLUTION`, datasheet values): the
    accelerometers' broadband noise (m/s^2; rad/s^2 per metre of lever arm, the bus's body
    accelerometers being metres apart), the position transducers' (m) and the pressure
    transducers' (Pa).  A target channel below it cannot be told from the sensor's noise.  The
    simulator's imperfections file is not read: the check is the lab's, on what it knows."""
    u = str(unit).replace(" ", "")
    return TRANSDUCER_RESOLUTION.get(_UNIT_SPELLINGS.get(u, u))


def signal_problems(history: TimeHistory, band: tuple[float, float] | None = None) -> tuple[list[str], list[str]]:
    """The channels of ``history`` without usable signal, and those without energy in ``band``.

    A channel has **no signal** when its rms about its mean is below its unit's
    :func:`signal_floor` (the transducer's resolution), or at most :data:`NO_SIGNAL_RELATIVE` of
    its peak |value| (a constant: all zeros, DC only).  It has **no energy in the band** when its
    rms inside ``band`` (the share of its Hann-windowed spectrum there, mean removed) is below
    :data:`BAND_MIN_FRACTION` of its whole rms or below the floor.  A band holding no line of
    the record's spectrum is left to the band's own check (too few lines).

    Returns two lists of one phrase per channel, naming it and its figures (empty: all hold).
    """
    no_signal: list[str] = []
    no_band: list[str] = []
    noted: set[str] = set()
    data = np.asarray(history.data, float)
    n = data.shape[1] if data.ndim == 2 else 0
    window = np.hanning(n) if n > 1 else np.ones(max(n, 1))
    f = np.fft.rfftfreq(n, 1.0 / history.fs) if n else np.zeros(0)
    in_band = None if band is None else (f >= band[0]) & (f <= band[1])
    for name, unit, row in zip(history.names, history.units, data):
        x = row - row.mean() if n else row
        rms = float(np.sqrt(np.mean(x * x))) if n else 0.0
        peak = float(np.max(np.abs(row))) if n else 0.0
        floor = signal_floor(unit)
        if rms == 0.0 or rms <= NO_SIGNAL_RELATIVE * peak or (floor is not None and rms < floor):
            below = floor is not None and rms > NO_SIGNAL_RELATIVE * peak and unit not in noted
            if below:
                noted.add(unit)         # the resolution said once per unit
            no_signal.append(f"{name} {rms:.3g} {unit} rms about its mean"
                             + (f" (a transducer resolves {floor:.2g} {unit})" if below else ""))
            continue
        if in_band is None or not in_band.any():
            continue
        p = np.abs(np.fft.rfft(x * window)) ** 2
        total = float(p.sum())
        frac = float(np.sqrt(p[in_band].sum() / total)) if total > 0 else 0.0
        band_rms = frac * rms
        if frac < BAND_MIN_FRACTION or (floor is not None and band_rms < floor):
            no_band.append(f"{name} {band_rms:.3g} {unit} rms there ({100 * frac:.3g} % of its rms)")
    return no_signal, no_band


def make_road_target(*, speed_mps: float = DEFAULT_SPEED_MPS, profile: RoadProfile | None = None,
                     profile_file: str | os.PathLike | None = None, iri_m_per_km: float | None = None,
                     length_m: float = 500.0, seed: int | None = None, fs: float = 1024.0,
                     bus: BusParameters | None = None, segment_s: float = SEGMENT_S) -> Target:
    """Drive the bus over a road and return the target responses.

    The bus is simulated in segments of ``segment_s`` simulated seconds (state carried across;
    :func:`plant.on_road.simulate_road_segments`), only the target channels are kept and each
    segment is resampled to ``fs`` as it comes (:class:`plant.signals.StreamResampler`), so the
    memory is the file-rate target plus one segment, not the 5 kHz record: a road up to one
    segment long (the default 500 m at 55 mph) gives the one-shot simulation's target bit for
    bit, a longer one equals it up to rounding.

    Parameters
    ----------
    speed_mps : float
        Vehicle speed (m/s); default 55 mph.
    profile, profile_file : RoadProfile, path, optional
        A measured or prepared road (a single-track profile is used for both wheel tracks);
        ``profile_file`` is read with :func:`rpc.io.read_profile` and wins over ``profile``.
        Without either, the default road: an ISO 8608 profile of ``length_m`` scaled to
        ``iri_m_per_km`` (default 170 in/mile, the paper's "mediocre" road), seeded.
    iri_m_per_km : float, optional
        The default road's IRI (m/km); refused unless positive and plausible for a road
        (:func:`plant.units.check_road_iri`).
    length_m : float
        The default road's length (m); not used with a given profile.
    seed : int, optional
        The default road's seed (default the paper road's).
    fs : float
        Sample rate of the target file (Hz), e.g. 512 or 1024.
    bus : BusParameters, optional
        The vehicle (default :func:`plant.parameters.default_bus`; :func:`plant.vehicles.load_vehicle`
        loads one by name or file).  Its file's road defaults (:func:`plant.vehicles.road_defaults`)
        are not read here: the caller passes them (``rpc road`` does).
    segment_s : float
        Simulated seconds per segment of the road simulation.

    Returns
    -------
    Target
        The target channels (:data:`TARGET_CHANNELS`) and the wheel inputs at ``fs``, both cut
        to the shorter of the two, with the road, IRI per track, speed, the vehicle's record
        (``vehicle``) and its file and hash, simulation rate and tyre lift-off times in ``meta``; ``path`` None.

    Raises
    ------
    plant.units.QuantityError, plant.errors.InputError
        An IRI no road has (the requested one or a profile's), or a road longer than the memory allows
        (:func:`rpc._guard.check_road_target_seconds`).
    plant.on_road.RoadSimulationError
        The bus leaves its envelope on the road.

    Examples
    --------
    >>> from rpc import make_road_target
    >>> target = make_road_target(speed_mps=20.0, length_m=200.0, seed=1)   # doctest: +SKIP
    >>> target.meta["kind"], target.responses.fs                            # doctest: +SKIP
    ('road response target', 1024.0)
    """
    from plant.units import check_road_iri

    from ._guard import check_road_target_seconds

    bus = bus or default_bus()
    source: dict[str, Any]
    if iri_m_per_km is not None:
        check_road_iri(iri_m_per_km, "the requested IRI")
    if profile_file is not None:
        profile = read_profile(profile_file)
        source = {"kind": "measured profile", "file": str(profile_file),
                  "sha256": file_hash(profile_file), "tracks": profile.n_tracks}
    elif profile is not None:
        source = {"kind": "profile", "tracks": profile.n_tracks}
    else:
        check_road_target_seconds(float(length_m) / float(speed_mps),
                          f"a {float(length_m):g} m road at {float(speed_mps) * 3.6:.1f} km/h",
                          "shorten the road (--length)")
        kwargs: dict[str, Any] = {"length_m": float(length_m)}
        if iri_m_per_km is not None:
            kwargs["iri_m_per_km"] = float(iri_m_per_km)
        if seed is not None:
            kwargs["seed"] = int(seed)
        profile = paper_road(**kwargs)
        source = {"kind": "ISO 8608 random profile scaled to IRI",
                  **{k: v for k, v in profile.meta.items() if isinstance(v, (int, float, str))}}
    if profile_file is not None or source["kind"] == "profile":
        check_road_target_seconds(float(profile.length_m) / float(speed_mps),
                          f"the {float(profile.length_m):g} m profile at {float(speed_mps) * 3.6:.1f} km/h",
                          "cut the profile shorter")
    tracks = profile.iri_tracks()
    iri = {"left": float(tracks["left"]), "right": float(tracks["right"])}
    name = f"profile {profile_file}" if profile_file is not None else "the road"
    for side, v in iri.items():
        check_road_iri(v, f"{name}: IRI ({side} track)")
    sim_in = wheel_inputs(profile, speed_mps, bus.wheelbase, fs=SIM_INPUT_RATE)
    responses, liftoff_time, fs_sim = _simulate_target(sim_in, bus, fs, segment_s)
    del sim_in
    inputs = wheel_inputs(profile, speed_mps, bus.wheelbase, fs=fs)
    n = min(responses.n_samples, inputs.n_samples)
    responses = TimeHistory(responses.data[:, :n], fs, responses.names, responses.units)
    inputs = TimeHistory(inputs.data[:, :n], fs, inputs.names, inputs.units)
    meta = {
        "kind": "road response target",
        "road": source,
        "iri_m_per_km": iri,
        "iri_in_per_mile": {k: v * IN_PER_MILE_PER_M_PER_KM for k, v in iri.items()},
        "speed_mps": float(speed_mps),
        "speed_kmh": float(speed_mps) * 3.6,
        "profile_length_m": float(profile.length_m),
        "vehicle": vehicle_record(bus),
        "vehicle_file": bus.source_file,
        "vehicle_sha256": bus.source_hash,
        "simulation_rate_hz": fs_sim,
        "liftoff_time_s": [float(x) for x in liftoff_time],
        "anti_alias": "scipy resample_poly, Kaiser window beta 8, from the simulation rate",
    }
    return Target(responses, inputs, meta)


#: A tyre off the road more than this share of the drive (5 %) makes the target a bus jumping
#: over the road, not riding on it: a road test no lab would drive, and a target whose every
#: landing is an impact the tyre model and the rig's plates (which cannot pull a tyre down)
#: reproduce poorly.  ``rpc road`` warns above it (the file is still written).
LIFTOFF_WARN_FRACTION = 0.05


def road_target_warnings(target: Target) -> list[str]:
    """What is doubtful about a road target made by :func:`make_road_target`: each tyre that
    lost contact with the road more than :data:`LIFTOFF_WARN_FRACTION` of the time (from
    ``meta["liftoff_time_s"]``), in one phrase with the road's IRI.  Empty when nothing is."""
    meta = target.meta
    lift = meta.get("liftoff_time_s")
    length, speed = meta.get("profile_length_m"), meta.get("speed_mps")
    if not lift or not length or not speed:
        return []
    drive_s = float(length) / float(speed)
    frac = [float(t) / drive_s for t in lift]
    bad = [f"{c} {100 * f:.0f} %" for c, f in zip(CORNERS, frac) if f > LIFTOFF_WARN_FRACTION]
    if not bad:
        return []
    iri = meta.get("iri_in_per_mile") or {}
    road = (f" (IRI {max(iri.values()):.0f} in/mi)" if iri else "")
    return [f"the tyres leave the road{road}: off the ground {', '.join(bad)} of the time (more than "
            f"{100 * LIFTOFF_WARN_FRACTION:g} %): the target is the bus jumping over the road, "
            f"not riding on it (a smoother road or a lower speed?)"]


def _simulate_target(sim_in: TimeHistory, bus: BusParameters, fs: float,
                     segment_s: float) -> tuple[TimeHistory, np.ndarray, float]:
    """The target channels of the bus on ``sim_in``, at ``fs``: segment by segment."""
    from plant.parameters import default_rig_settings

    fs_sim = float(default_rig_settings().control_rate)
    units = dict(zip(ROAD_CHANNELS, ROAD_UNITS))
    rs = StreamResampler(fs_sim, fs, len(TARGET_CHANNELS))
    gen = simulate_road_segments(sim_in, bus=bus, channels=TARGET_CHANNELS, fs_sim=fs_sim,
                                 segment_s=segment_s)
    while True:
        try:
            _, block = next(gen)
        except StopIteration as stop:
            liftoff = stop.value
            break
        rs.feed(block)
        del block
    responses = TimeHistory(rs.finish(), fs, TARGET_CHANNELS,
                            tuple(units[c] for c in TARGET_CHANNELS),
                            meta={"mode": "on the road", "bus_file": bus.source_file,
                                  "bus_sha256": bus.source_hash, "simulation_rate_hz": fs_sim,
                                  "resampled_from_hz": fs_sim})
    return responses, liftoff, fs_sim


def check_target_output(path: str | os.PathLike) -> None:
    """Refuse (:class:`plant.errors.InputError`, one line) a target file name whose suffix is not
    HDF5's (``.h5``, ``.hdf5``): a road target holds the responses, the wheel inputs and the
    road's metadata, which only HDF5 keeps; ``rpc convert`` makes an RPC III or CSV copy of its
    responses."""
    from plant.errors import InputError

    p = os.fspath(path)
    if Path(p).suffix.lower() not in (".h5", ".hdf5"):
        raise InputError(f"{p}: a road target is written as HDF5 (.h5 or .hdf5: the responses, the "
                         f"wheel inputs and the road); for an RPC III or CSV copy of its responses "
                         f"write TARGET.h5, then run 'rpc convert TARGET.h5 {Path(p).name}'")


def write_road_target(path: str | os.PathLike, target: Target, *, force: bool = False) -> Path:
    """Write ``target`` to an HDF5 file (atomically; refuses to overwrite unless ``force``; a name
    that is not ``.h5``/``.hdf5`` is refused, :func:`check_target_output`)."""
    from .io import write_signals

    check_target_output(path)
    return write_signals(path, {"responses": target.responses, "wheel_inputs": target.wheel_inputs},
                         meta=target.meta, force=force)


def default_target_path(bus: BusParameters | None = None) -> Path:
    """Where the built-in default target lives: ``$RPC_CACHE_DIR`` or ``~/.cache/rpc-toolkit``.

    ``bus``: another vehicle than the shipped bus has its own default target there, named by
    its file's stem and the first 12 hex digits of its SHA-256 (an edited file: a new target)."""
    base = cache_dir()
    if _is_shipped(bus):
        return Path(base) / "default_road_response_55mph.h5"
    return Path(base) / f"default_road_response_{_vehicle_tag(bus)}.h5"


def _vehicle_tag(bus: BusParameters) -> str:
    """A vehicle in a cached target's name: its file's stem and the first 12 hex digits of its
    SHA-256 (an edited file: a new name)."""
    rec = vehicle_record(bus)
    return f"{rec['name']}_{rec['sha256'][:12]}"


def cache_dir() -> Path:
    """The folder of the generated targets the toolkit keeps: ``$RPC_CACHE_DIR``, else
    ``~/.cache/rpc-toolkit``."""
    return Path(os.environ.get("RPC_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache",
                                                                 "rpc-toolkit"))


def road_target_path(*, iri_m_per_km: float, speed_mps: float, length_m: float, seed: int,
                     fs: float = 1024.0, bus: BusParameters | None = None) -> Path:
    """Where :func:`cached_road_target` keeps a vehicle's target of a generated road: in
    :func:`cache_dir`, named by the road (IRI in m/km, speed in m/s, length in m, seed, rate in Hz)
    and, for another vehicle than the shipped bus, by its file's stem and the first 12 hex digits
    of its SHA-256 (as :func:`default_target_path`)."""
    tag = "" if _is_shipped(bus) else f"_{_vehicle_tag(bus)}"
    return cache_dir() / (f"road_response_iri{iri_m_per_km:.6g}_v{speed_mps:.6g}_L{length_m:.6g}"
                          f"_seed{int(seed)}_fs{fs:g}{tag}.h5")


def cached_road_target(*, iri_m_per_km: float, speed_mps: float, length_m: float, seed: int,
                       fs: float = 1024.0, bus: BusParameters | None = None) -> Path:
    """The target file of ``bus`` (default the shipped bus) on a generated road
    (:func:`make_road_target`: ISO 8608 profile of ``length_m`` m scaled to ``iri_m_per_km`` m/km,
    seeded, at ``speed_mps`` m/s, ``fs`` Hz), made on first use and cached like the default target
    (:func:`road_target_path`)."""
    path = road_target_path(iri_m_per_km=iri_m_per_km, speed_mps=speed_mps, length_m=length_m,
                            seed=seed, fs=fs, bus=bus)
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        write_road_target(path, make_road_target(iri_m_per_km=iri_m_per_km, speed_mps=speed_mps,
                                                 length_m=length_m, seed=seed, fs=fs, bus=bus))
    return path


def _is_shipped(bus: BusParameters | None) -> bool:
    """``bus`` is the shipped bus (None, or loaded from a file of the same name and bytes)."""
    if bus is None:
        return True
    ref = default_bus()
    return bus is ref or (bus.source_hash == ref.source_hash and bus.name == ref.name)


def default_target(bus: BusParameters | None = None) -> Path:
    """The built-in default target, generated on first use: the default road (IRI 170 in/mile,
    500 m) at 55 mph, 1024 Hz, driven by the shipped bus; or, for another vehicle ``bus``, its
    own default road target (its file's ``road_iri`` and ``road_speed`` where it gives them,
    :func:`plant.vehicles.road_defaults`), cached beside it (:func:`default_target_path`)."""
    path = default_target_path(bus)
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        if _is_shipped(bus):
            write_road_target(path, make_road_target())
        else:
            write_road_target(path, make_road_target(bus=bus, **road_target_defaults(bus)))
    return path


def road_target_defaults(bus: BusParameters) -> dict[str, float]:
    """:func:`make_road_target`'s keywords for ``bus``'s default road: ``speed_mps`` and
    ``iri_m_per_km`` from its file's ``road_speed`` and ``road_iri``
    (:func:`plant.vehicles.road_defaults`), each only when the file gives it."""
    from plant.units import parse_iri, parse_speed
    from plant.vehicles import road_defaults

    d = road_defaults(bus)
    out: dict[str, float] = {}
    if "road_speed" in d:
        out["speed_mps"] = parse_speed(d["road_speed"])
    if "road_iri" in d:
        out["iri_m_per_km"] = parse_iri(d["road_iri"])
    return out


def target_vehicle_sha256(meta: dict[str, Any]) -> str | None:
    """The SHA-256 of the vehicle file a target was made with, from its metadata: its
    ``vehicle`` record, else the older ``vehicle_sha256`` key; None when it records neither (a
    target written before either, or not by ``rpc road``: RPC III, CSV)."""
    rec = meta.get("vehicle")
    sha = rec.get("sha256") if isinstance(rec, dict) else None
    if not sha:
        sha = meta.get("vehicle_sha256")
    return str(sha) if isinstance(sha, str) and sha else None


def vehicle_mismatch(meta: dict[str, Any], bus: BusParameters, what: str = "the target") -> str | None:
    """One phrase when the metadata ``meta`` (of a target, or an FRF) records another vehicle
    (by SHA-256, :func:`target_vehicle_sha256`) than ``bus``; None when it is the same or when
    ``meta`` records none."""
    sha = target_vehicle_sha256(meta)
    if sha is None or sha == bus.source_hash:
        return None
    rec = meta.get("vehicle") if isinstance(meta.get("vehicle"), dict) else {}
    theirs = rec.get("name") or Path(str(meta.get("vehicle_file") or "?")).stem
    mine = vehicle_record(bus)
    return (f"{what} was made with the vehicle {theirs} (SHA-256 {sha[:12]}...), the rig carries "
            f"{mine['name']} (SHA-256 {mine['sha256'][:12]}...; --vehicle)")
