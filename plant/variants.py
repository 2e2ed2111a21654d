"""Vehicles a lab would meet, drawn from a library vehicle, and what a lab's datasheet of one says
(``rpc vehicle variant``, ``rpc vehicle datasheet``; docs/vehicles.md "Variants", "Datasheets").

Both are pure functions of their input file and a seed (``numpy.random.default_rng(seed)``, the
draws in a fixed order): the same seed gives the same bytes.  They return a
:class:`VehicleFile` whose ``text`` is a vehicle file in the library's format (every value
``{ value, unit, source }``, each source saying what was changed and by how much; a header comment
listing every change); the caller writes it (atomically) and loads it back as a check.

**A variant** (:func:`draw_variant`) of a library vehicle, the ranges in the constants below:

* scale errors: every mass, inertia, tyre stiffness and damping, auxiliary stiffness and damping,
  each axle's spring table and damper level times a factor in ``1 +- SCALE_ERROR``;
* the shape of each curve: the air springs levelled (each corner carries its static load at the
  base's ride height, :func:`levelled_spring`: the loads found with the kernel's static
  equilibrium, :func:`_level_springs`), their curve about ride height scaled and more or less
  progressive (:func:`progressive_spring`, ``SPRING_PROGRESSIVITY``); the dampers a new curve
  (:func:`damper_curve`): a knee at ``KNEE_VELOCITY``, beyond it the slope times
  ``DIGRESSIVE_SLOPE`` or ``PROGRESSIVE_SLOPE`` (one or the other at even odds), bump forces
  ``1 : BUMP_REBOUND_RATIO`` of the rebound ones, at the base's energy (:func:`plant.parameters.equivalent_damping`) times its scale error;
  blow-off valves (``[damper_blowoff]``) with probability ``BLOWOFF_PROBABILITY``;
* left/right asymmetry of springs, dampers and tyres: left x (1 + a/2), right x (1 - a/2),
  |a| <= ``ASYMMETRY_MAX`` (so |left - right| <= 30 % of their mean), in per-corner sections;
* damper friction (``[damper_friction]``): up to ``FRICTION_MAX`` of the corner's damper force at
  ``FRICTION_REFERENCE_VELOCITY``, smoothed over ``FRICTION_SMOOTHING`` (log-uniform);
* a body bending mode (``[bending_mode]``) at ``BENDING_FREQUENCY``;
* a payload (``[payload]``) of ``PAYLOAD_FRACTION`` of the rated payload (``[meta]
  rated_payload`` of the base in kg, else ``RATED_PAYLOAD_FRACTION`` of its sprung mass).

Top mounts are not drawn: a base's own ``[top_mount]`` is kept with a scale error (softened, or the
blow-off's slope ratio raised, where the kernel could not integrate it: :func:`_fit_top_mounts`).

**A datasheet** (:func:`draw_datasheet`) of a vehicle file: the plain bus format (no optional
section), symmetric; the masses weighed (axle loads and axle masses within ``WEIGHING_ERROR``, so
the sprung mass and its centre of gravity come out right within it; payload and engine weighed
with the body), the inertias, tyres and auxiliaries the vehicle's (left/right averaged) off by up
to ``SCALE_ERROR``; the spring and damper tables the *shapes* of the vehicle's library base
(``[meta] base`` of a variant, else the vehicle itself) at the vehicle's level off by up to
``SCALE_ERROR`` (springs: the weighed corner load at ride height and the vehicle's rate there;
dampers: the equivalent damping in rebound and in bump apart); no friction, no
blow-off, no mode, no engine.  This is what ``--specimen`` gets.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .elements import CORNER_NAMES, OPTIONAL_SECTIONS, Payload, fold_payload, optional_spec
from .parameters import (_BUS_SPEC, DAMPER_REFERENCE_RMS_VELOCITY, GRAVITY, BusParameters, ParameterError,
                         blended_spring, equivalent_damping, file_hash, load_bus, pack_bus, read_toml)

__all__ = ["VehicleFile", "draw_variant", "draw_datasheet", "damper_curve", "progressive_spring", "levelled_spring",
           "static_axle_loads", "rated_payload", "describe_vehicle", "SCALE_ERROR", "ASYMMETRY_MAX",
           "BUMP_REBOUND_RATIO", "KNEE_VELOCITY", "DIGRESSIVE_SLOPE", "PROGRESSIVE_SLOPE",
           "SPRING_PROGRESSIVITY", "BLOWOFF_PROBABILITY", "BLOWOFF_VELOCITY", "BLOWOFF_SLOPE_RATIO",
           "FRICTION_MAX", "FRICTION_REFERENCE_VELOCITY", "FRICTION_SMOOTHING", "BENDING_FREQUENCY",
           "BENDING_DAMPING", "BENDING_MODAL_MASS", "BENDING_SHAPE", "PAYLOAD_FRACTION",
           "RATED_PAYLOAD_FRACTION", "PAYLOAD_POSITION", "WEIGHING_ERROR", "DAMPER_VELOCITY_STEP",
           "LEVEL_TOLERANCE", "LEVEL_ITERATIONS_MAX", "LEVEL_LOAD_STEP", "MOUNT_MARGIN"]

#: Scale errors: each factor uniform in [1 - SCALE_ERROR, 1 + SCALE_ERROR] (issue 24: +-25 %).
SCALE_ERROR = 0.25
#: Left/right asymmetry a: left x (1 + a/2), right x (1 - a/2), a uniform in +-ASYMMETRY_MAX.
ASYMMETRY_MAX = 0.30
#: Rebound force over bump force at the same speed (bump : rebound = 1 : r), r uniform in it.
BUMP_REBOUND_RATIO = (1.5, 4.0)
#: Damper knee velocity (m/s), uniform (rounded to DAMPER_VELOCITY_STEP): valves open at a few
#: cm/s to a few dm/s.
KNEE_VELOCITY = (0.05, 0.40)
#: Slope beyond the knee over the slope below it: digressive (valve opening) or progressive.
DIGRESSIVE_SLOPE = (0.25, 0.6)
PROGRESSIVE_SLOPE = (1.2, 1.6)
#: lambda of :func:`progressive_spring`: 1 the base's table, < 1 towards its ride-height line
#: (less progressive), > 1 more progressive (bump stop and air-spring stiffening exaggerated).
SPRING_PROGRESSIVITY = (0.5, 1.5)
#: Blow-off valves on at this probability; they open at the corner's force at a velocity drawn in
#: BLOWOFF_VELOCITY (m/s), beyond which the curve's slope is BLOWOFF_SLOPE_RATIO of the table's.
BLOWOFF_PROBABILITY = 0.5
BLOWOFF_VELOCITY = (0.3, 1.0)
BLOWOFF_SLOPE_RATIO = (0.1, 0.5)
#: Damper friction: at most this fraction of the corner's damper force at
#: FRICTION_REFERENCE_VELOCITY (the mean of rebound and bump forces at +-0.1 m/s), uniform.
FRICTION_MAX = 0.10
FRICTION_REFERENCE_VELOCITY = DAMPER_REFERENCE_RMS_VELOCITY
#: The friction's smoothing velocity (m/s), log-uniform: a few mm/s to a few cm/s (DESIGN.md 9).
FRICTION_SMOOTHING = (0.003, 0.03)
#: Body bending: frequency (Hz, uniform; issue 24), modal damping ratio (structural, 1-5 %), modal
#: mass as a fraction of the body's mass (a uniform free-free beam's first mode, normalised to 1 at
#: its ends, has a quarter of the mass), shape at each axle's corners (the larger one 1).
BENDING_FREQUENCY = (6.0, 15.0)
BENDING_DAMPING = (0.01, 0.05)
BENDING_MODAL_MASS = (0.15, 0.35)
BENDING_SHAPE = (0.3, 1.0)
#: Payload as a fraction of the rated payload, uniform (issue 24: 0-100 %).
PAYLOAD_FRACTION = (0.0, 1.0)
#: Rated payload when the base's [meta] gives none: this fraction of its sprung mass (a car's
#: 400-500 kg on 1.2-1.4 t; 60 passengers of 75 kg on the 13 t bus, the low end of a 12 m city
#: bus's 70-100 places).
RATED_PAYLOAD_FRACTION = 0.35
#: The payload's centre of gravity from the body's (+ rearward), uniform in +- this fraction of the
#: wheelbase; its own inertias those of a uniform slab of wheelbase length and track width.
PAYLOAD_POSITION = 0.10
#: A weighbridge's error on each weighed mass (fraction), uniform in +- it.
WEIGHING_ERROR = 0.01
#: Margin on the kernel's shortest top-mount time constant (:func:`_fit_top_mounts`).
MOUNT_MARGIN = 1.1
#: Levelling (:func:`_level_springs`): every corner's static deflection below this (m) at the
#: variant's static equilibrium; a few iterations reach it (the file's six significant digits
#: allow about 1e-6 m).
LEVEL_TOLERANCE = 1.0e-5
LEVEL_ITERATIONS_MAX = 10
#: Levelling's finite-difference step: this fraction of each corner's load.
LEVEL_LOAD_STEP = 0.01
#: The variants' damper velocity grid step (m/s): every breakpoint a multiple of it.
DAMPER_VELOCITY_STEP = 0.01

_LEFT = (0, 3)     # FL, RL
_AXLES = (("front", (0, 1)), ("rear", (2, 3)))


@dataclass(frozen=True)
class VehicleFile:
    """A drawn vehicle file: its TOML ``text``, the ``changes`` its header lists (one line each),
    the drawn numbers ``draws`` (name -> value, SI units; for tests and ``--json``) and
    ``warnings`` (one line each, for stderr)."""

    text: str
    changes: tuple[str, ...]
    draws: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


# --------------------------------------------------------------------------------------------
# Curves
# --------------------------------------------------------------------------------------------
def damper_velocities(vmax: float, knee: float) -> np.ndarray:
    """Velocity breakpoints (m/s) of a drawn damper curve, symmetric about 0 up to ``vmax``: every
    1 cm/s to 0.1 m/s, 5 cm/s to 0.5, 0.1 m/s to 1, 0.25 m/s beyond, and +-``knee``; all multiples of
    :data:`DAMPER_VELOCITY_STEP`, so :func:`plant.parameters.uniform_table` puts them on its grid."""
    k = DAMPER_VELOCITY_STEP
    steps = set(range(1, 11)) | set(range(15, 51, 5)) | set(range(60, 101, 10))
    steps |= set(range(125, int(round(vmax / k)) + 1, 25)) | {int(round(vmax / k)), int(round(knee / k))}
    pos = np.array(sorted(s for s in steps if 0 < s <= round(vmax / k)), float) * k
    return np.concatenate([-pos[::-1], [0.0], pos])


def damper_curve(velocity: np.ndarray, knee: float, slope: float, ratio: float) -> np.ndarray:
    """Damper force (N per unit scale) at ``velocity`` (m/s, + rebound): ``g(v) = v`` up to the
    ``knee`` (m/s) and ``knee + slope (v - knee)`` beyond it in rebound, ``-g(|v|) / ratio`` in bump
    (bump : rebound = 1 : ``ratio`` at every speed).  Increasing and dissipating (F v > 0)."""
    a = np.abs(np.asarray(velocity, float))
    g = np.where(a <= knee, a, knee + slope * (a - knee))
    return np.where(np.asarray(velocity) >= 0, g, -g / ratio)


def progressive_spring(compression: np.ndarray, force: np.ndarray, lam: float) -> np.ndarray:
    """Spring table (N on the same ``compression`` breakpoints, m) of progressivity ``lam``:
    ``lam F + (1 - lam) L`` with ``L`` the table's line at ride height
    (:func:`plant.parameters.blended_spring`, whose factor is ``lam`` in [0, 1]; for ``lam`` in
    (1, 2] the same blend extrapolated, ``2 F - blended_spring(F, 2 - lam)``).  Same force at ride
    height.  Raises :class:`ParameterError` if the force would not increase strictly."""
    f = np.asarray(force, float)
    out = blended_spring(compression, f, lam) if lam <= 1.0 else 2.0 * f - blended_spring(compression, f, 2.0 - lam)
    if np.any(np.diff(out) <= 0):
        raise ParameterError(f"spring progressivity {lam:g}: the force no longer increases")
    return out


def levelled_spring(compression: np.ndarray, force: np.ndarray, lam: float, rate: float,
                    load: float) -> np.ndarray:
    """A spring table (N on the same ``compression`` breakpoints, m) that carries ``load`` (N) at
    ride height: ``load + rate (P(c) - P(0))``, ``P`` the table of progressivity ``lam``
    (:func:`progressive_spring`), its force about ride height times ``rate`` (so the rate at ride
    height is ``rate`` times the table's): how levelling valves set an air spring, and how a steel
    spring built for the vehicle sits."""
    p = progressive_spring(compression, force, lam) if lam != 1.0 else np.asarray(force, float)
    return load + rate * (p - _level(compression, p))


def _level_springs(text_with: Callable[[list[float], str], str], loads: list[float],
                   where: str) -> tuple[list[float], dict[str, Any]]:
    """Level a drawn vehicle's springs with the kernel's own static equilibrium, as levelling
    valves set air springs: find the loads (N at ride height, FL, FR, RR, RL) at which every
    corner's static deflection (:func:`plant.equilibrium.bus_equilibrium` of the packed vehicle
    file ``text_with(loads, note)``, ``note`` saying where the loads come from) is below
    :data:`LEVEL_TOLERANCE`, starting from the first guess ``loads`` (the moment balance).

    Per-corner curves and tyres, the anti-roll bars sharing a left/right difference, the pitch
    stiffness, the engine on its mounts and the bending mode move the loads off the moment
    balance; the kernel's equilibrium holds them all.  Setting each corner's spring to carry the
    force it carries at equilibrium converges only geometrically (ratio ``k_rest / (k_s +
    k_rest)``, ``k_s`` the spring's rate and ``k_rest`` what the rest of the vehicle puts in
    parallel with it: about 0.85 per step on the 12 m bus, whose anti-roll bars are stiff; 6-29
    steps for 0.1 mm), so the step is Newton's: the deflections' sensitivity to the four loads by
    finite differences (:data:`LEVEL_LOAD_STEP` of each load, four equilibria), kept while each
    step at least halves the largest deflection (else measured again).  A load moves its corner's whole levelled curve
    by a constant, so the file of the first guess is read and packed once and its packed spring
    tables shifted for every other load (the file's six significant digits make the difference to
    reading the file of those loads: below 1e-6 m); ``text_with`` is called last with the result.

    Returns the loads (N) and a record: ``iterations`` (Newton steps), ``equilibria`` (solved in
    all), the static deflections (mm, + extension) of the first guess and of the result.
    Raises :class:`ParameterError` when :data:`LEVEL_ITERATIONS_MAX` steps do not level it,
    ``EquilibriumError`` (one line, prefixed by ``where``) when the vehicle has no static
    equilibrium."""
    import tempfile

    from ._physics import T_SPRING
    from .equilibrium import bus_equilibrium

    count = 0

    def solve(packed: Any) -> np.ndarray:
        nonlocal count
        count += 1
        return bus_equilibrium(packed, where=where).deflection[:4].copy()

    def shifted(packed: Any, df: np.ndarray) -> Any:
        """``packed`` with corner i's spring table (plant.parameters.uniform_table: row 1 its
        values) raised by ``df[i]`` N."""
        tabs = packed.tabs.copy()
        for i in range(4):
            tabs[T_SPRING + i, 1, :int(tabs[T_SPRING + i, 0, 2])] += df[i]
        return packed._replace(tabs=tabs)

    def mm(x: np.ndarray) -> list[float]:
        return [round(float(v) * 1e3, 4) for v in x]

    f0 = np.array(loads, float)
    with tempfile.TemporaryDirectory(prefix="rpc-variant-") as folder:
        path = Path(folder) / "variant.toml"
        path.write_text(text_with(loads, "the moment balance, left = right"), encoding="utf-8")
        packed = pack_bus(load_bus(path))
    f, x = f0, solve(packed)
    first = mm(x)
    jac = None
    steps = 0
    while np.max(np.abs(x)) >= LEVEL_TOLERANCE:
        if steps == LEVEL_ITERATIONS_MAX:
            raise ParameterError(f"{where}the springs are not levelled after {steps} Newton steps of the "
                                 f"static equilibrium (static deflections {mm(x)} mm)")
        if jac is None:
            jac = np.empty((4, 4))
            for j in range(4):
                df = np.zeros(4)
                df[j] = LEVEL_LOAD_STEP * f[j]
                jac[:, j] = (solve(shifted(packed, f - f0 + df)) - x) / df[j]
        f_new = f - np.linalg.solve(jac, x)
        x_new = solve(shifted(packed, f_new - f0))
        steps += 1
        if not np.max(np.abs(x_new)) <= 0.5 * np.max(np.abs(x)):
            jac = None
        f, x = f_new, x_new
    if steps:
        text_with([float(v) for v in f], f"levelled by the kernel's static equilibrium in {steps} Newton step(s)")
    return [float(v) for v in f], {"iterations": steps, "equilibria": count, "first_deflection_mm": first,
                                   "deflection_mm": mm(x), "tolerance_mm": LEVEL_TOLERANCE * 1e3}


def _fit_top_mounts(doc: "_Doc", v_grid: tuple[np.ndarray, np.ndarray], tag: str, draws: dict[str, Any]) -> None:
    """Keep a variant's top mounts packable: the kernel needs each mount's time constant (its
    damper curve's flattest slope over the mount's stiffness) at least
    :data:`plant.parameters.MOUNT_TIME_CONSTANT_MIN` (its integration step must resolve it), and a
    drawn digressive, 1 : 4 curve whose blow-off valve cuts its slope to a tenth is flatter than a
    car's mounts allow.  With a margin of :data:`MOUNT_MARGIN`: where the table alone (valves
    closed) is too flat for its mount, the mount is softened to the limit; where the opened valve
    is, the blow-off's slope ratio (one for the vehicle) is raised to the smallest that every corner
    allows.  Sources and header say so; ``draws`` records what was drawn and what was kept.

    ``v_grid``: the front and rear damper velocities (m/s) of the corners' tables in ``doc``.
    Seal friction only steepens the curve (not counted)."""
    from .parameters import MOUNT_TIME_CONSTANT_MIN

    need = MOUNT_TIME_CONSTANT_MIN * MOUNT_MARGIN            # s: slope (N*s/m) per stiffness (N/m)
    k = [float(x) for x in doc.get("top_mount", "stiffness")]
    bo = "damper_blowoff" in doc.sections
    ratio = float(doc.get("damper_blowoff", "slope_ratio")) if bo else 1.0
    k_new, r_new = list(k), ratio
    for i in range(4):
        v = v_grid[0 if i < 2 else 1]
        f = np.asarray(doc.get(f"damper_{CORNER_NAMES[i]}", "force"), float)
        slope = np.diff(f) / np.diff(v)                  # the kernel extends the end segments' slopes
        k_new[i] = min(k[i], float(slope.min()) / need)
        if bo:
            opened = (f[1:] > float(doc.get("damper_blowoff", "rebound_force")[i])) | (
                f[:-1] < -float(doc.get("damper_blowoff", "compression_force")[i]))
            if opened.any():
                r_new = max(r_new, k_new[i] * need / float(slope[opened].min()))
    why = (f"so that each top mount's time constant (its damper's flattest slope over its stiffness) is at "
           f"least {MOUNT_MARGIN:g} x the kernel's {MOUNT_TIME_CONSTANT_MIN * 1e3:g} ms "
           "(plant.parameters.MOUNT_TIME_CONSTANT_MIN)")
    if k_new != k:
        soft = [min(a, _round(b)) for a, b in zip(k, k_new)]
        doc.set("top_mount", "stiffness", soft, doc.sections["top_mount"]["stiffness"][2] + f"; softened to "
                f"{soft} N/m {why}")
        doc.changes.append(f"[top_mount] stiffness softened to {soft} N/m (from {k}) {why}")
        draws["top_mount"] = {"drawn": k, "stiffness": soft}
    if r_new > ratio:
        r_new = math.ceil(r_new * 1000) / 1000
        doc.set("damper_blowoff", "slope_ratio", r_new, f"{tag}: drawn {ratio:g} in {list(BLOWOFF_SLOPE_RATIO)}, "
                f"raised to {r_new:g} {why}")
        doc.changes.append(f"[damper_blowoff] slope ratio raised from {ratio:g} to {r_new:g} {why}")
        draws["blowoff"] = {**draws["blowoff"], "slope_ratio": r_new, "slope_ratio_drawn": ratio}


def _side_damping(velocity: np.ndarray, force: np.ndarray, side: int) -> float:
    """Equivalent damping (N*s/m, :func:`plant.parameters.equivalent_damping`) of one side of a
    damper table (``side`` +1 rebound, -1 bump), the table mirrored odd from that side."""
    v, f = np.asarray(velocity, float), np.asarray(force, float)
    keep = side * v > 0
    xs, fs = side * v[keep], side * f[keep]
    order = np.argsort(xs)
    xs, fs = xs[order], fs[order]
    return equivalent_damping(np.concatenate([-xs[::-1], [0.0], xs]), np.concatenate([-fs[::-1], [0.0], fs]))


def _level(compression: np.ndarray, force: np.ndarray) -> float:
    """A spring table's force at ride height (compression 0), N."""
    return float(np.interp(0.0, compression, force))


def _rate(compression: np.ndarray, force: np.ndarray) -> float:
    """A spring table's rate at ride height (N/m): the slope over the breakpoints about 0."""
    c, f = np.asarray(compression, float), np.asarray(force, float)
    i = int(np.clip(np.searchsorted(c, 0.0), 1, c.size - 1))
    lo, hi = (i - 1, i + 1) if c[i] == 0.0 and i + 1 < c.size else (i - 1, i)
    return float((f[hi] - f[lo]) / (c[hi] - c[lo]))


# --------------------------------------------------------------------------------------------
# The vehicle as numbers
# --------------------------------------------------------------------------------------------
def _rigid_body(bus: BusParameters) -> tuple[float, float, float, float, float]:
    """Body, payload and engine as one rigid body: (mass kg, pitch and roll inertia kg*m^2, lf, lr
    m); the payload is folded at loading, the engine here (:func:`plant.elements.fold_payload`)."""
    m, ip, ir, lf, lr = bus.sprung_mass, bus.pitch_inertia, bus.roll_inertia, bus.lf, bus.lr
    e = bus.elements.engine
    if e is not None:
        m, ip, ir, lf, lr, _ = fold_payload(m, ip, ir, lf, lr, Payload(e.mass, e.position, e.pitch_inertia, 0.0))
    return m, ip, ir, lf, lr


def static_axle_loads(bus: BusParameters) -> tuple[float, float]:
    """What a weighbridge reads under each axle at rest (kg, front and rear): the axle's own mass
    plus its share of the body, payload and engine by the moment balance about the other axle,
    ``W_f = m_uf + M l_r / L``, ``W_r = m_ur + M l_f / L`` (M and l_f, l_r of the rigid body)."""
    m, _, _, lf, lr = _rigid_body(bus)
    L = lf + lr
    return bus.front_mass + m * lr / L, bus.rear_mass + m * lf / L


def rated_payload(raw: dict[str, Any], sprung_mass: float) -> tuple[float, str]:
    """The rated payload (kg) and where it comes from: ``[meta] rated_payload`` (kg, a number or
    ``{ value, unit = "kg", source }``) of a vehicle file's table ``raw``, else
    :data:`RATED_PAYLOAD_FRACTION` of ``sprung_mass`` (kg)."""
    v = raw.get("meta", {}).get("rated_payload")
    if isinstance(v, dict):
        if v.get("unit") != "kg":
            raise ParameterError(f"[meta] rated_payload has unit {v.get('unit')!r}, expected 'kg'")
        v = v.get("value")
    if v is None:
        return RATED_PAYLOAD_FRACTION * sprung_mass, (f"{RATED_PAYLOAD_FRACTION:g} x the sprung mass "
                                                       f"{sprung_mass:g} kg (no [meta] rated_payload)")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0 or not math.isfinite(v):
        raise ParameterError(f"[meta] rated_payload = {v!r} must be a mass >= 0 in kg")
    return float(v), "[meta] rated_payload"


def describe_vehicle(bus: BusParameters, *, modes: bool = True) -> dict[str, Any]:
    """The vehicle as a JSON object (``rpc vehicle show --json``): its record, masses (kg),
    inertias (kg*m^2), geometry (m), each corner's spring (compression m, force N), damper
    (velocity m/s, force N) and tyre (N/m, N*s/m), the optional elements on, the static
    equilibrium (suspension deflection m, + extension; tyre loads N) and the linear modes on fixed
    ground (:func:`plant.linear.bus_modes` of the full model, its elements' modes among them:
    ``bending``, ``engine_bounce``, ``engine_pitch``; ``modes_error`` instead when they cannot be
    computed).  Linearised at rest, seal and interleaf friction stick (their slope at zero velocity
    is large): with either on, ``modes_friction_off`` gives the modes with both off as well (what
    motion large enough to slide them sees)."""
    from .equilibrium import bus_equilibrium
    from .errors import ToolkitError
    from .vehicles import vehicle_record

    el = bus.elements
    wf, wr = static_axle_loads(bus)
    kt, ct = bus.corner_tyres()
    corners = []
    for name, (sc, sf, dv, df), k, c in zip(CORNER_NAMES, bus.corner_tables(), kt, ct):
        corners.append({"corner": name,
                        "spring": {"compression_m": sc.tolist(), "force_N": sf.tolist(),
                                   "ride_height_force_N": _level(sc, sf), "rate_N_per_m": _rate(sc, sf)},
                        "damper": {"velocity_m_per_s": dv.tolist(), "force_N": df.tolist()},
                        "tyre": {"stiffness_N_per_m": float(k), "damping_N_s_per_m": float(c)}})
    out: dict[str, Any] = {
        "vehicle": vehicle_record(bus),
        "masses_kg": {"total": bus.total_mass, "sprung": bus.sprung_mass,
                      "engine": el.engine.mass if el.engine is not None else 0.0,
                      "payload": el.payload.mass if el.payload is not None else 0.0,
                      "unsprung_front": bus.front_mass, "unsprung_rear": bus.rear_mass,
                      "axle_load_front": wf, "axle_load_rear": wr},
        "inertias_kg_m2": {"pitch": bus.pitch_inertia, "roll": bus.roll_inertia,
                           "unsprung_roll_front": bus.front_roll_inertia,
                           "unsprung_roll_rear": bus.rear_roll_inertia},
        "geometry_m": {"wheelbase": bus.wheelbase, "cg_to_front_axle": bus.lf, "cg_to_rear_axle": bus.lr,
                       "spring_half_spacing_front": bus.d_front, "spring_half_spacing_rear": bus.d_rear,
                       "tyre_half_track_front": bus.b_front, "tyre_half_track_rear": bus.b_rear},
        "corners": corners,
        "elements": el.summary(),
    }
    try:
        packed = pack_bus(bus)
        eq = bus_equilibrium(packed)
        out["static"] = {"deflection_m": [float(x) for x in eq.deflection[:4]],
                         "tyre_load_N": [float(x) for x in eq.tyre_loads[:4]]}
    except (ToolkitError, ImportError) as exc:
        out["static"] = None
        out["static_error"] = str(exc) or type(exc).__name__
        return out
    if modes:
        from dataclasses import replace

        from .linear import bus_modes

        def listed(p: Any) -> list[dict[str, Any]]:
            return [{"name": m.name, "freq_hz": float(m.freq_hz), "damping_ratio": float(m.damping)}
                    for m in bus_modes(p)]

        try:
            out["modes"] = listed(packed)
            if el.damper_friction is not None or el.interleaf is not None:
                out["modes_friction_off"] = listed(pack_bus(replace(bus, elements=replace(
                    el, damper_friction=None, interleaf=None))))
        except (ToolkitError, ValueError, ArithmeticError, np.linalg.LinAlgError, ImportError) as exc:
            out["modes_error"] = str(exc) or type(exc).__name__
    return out


# --------------------------------------------------------------------------------------------
# The file being written
# --------------------------------------------------------------------------------------------
def _units() -> dict[str, dict[str, str]]:
    spec = {**_BUS_SPEC, **optional_spec()}
    return {s: {k: u for k, (u, _) in keys.items()} for s, keys in spec.items()}


def _round(x: float) -> float:
    """Six significant digits: what the written file holds (and every check reads)."""
    return float(f"{float(x):.6g}")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    raise TypeError(f"cannot write {v!r} to a vehicle file")


class _Doc:
    """Sections of a vehicle file being drawn: section -> key -> [value, unit, source]."""

    def __init__(self, raw: dict[str, Any], origin: str) -> None:
        self.units = _units()
        self.sections: dict[str, dict[str, list]] = {}
        for sec, table in raw.items():
            if sec == "meta":
                continue
            self.sections[sec] = {k: [e["value"], e["unit"], f"{origin}: {e['source']}"] for k, e in table.items()}
        self.changes: list[str] = []

    def get(self, sec: str, key: str) -> Any:
        return self.sections[sec][key][0]

    def set(self, sec: str, key: str, value: Any, source: str) -> None:
        if isinstance(value, np.ndarray):
            value = value.tolist()
        value = [_round(x) for x in value] if isinstance(value, (list, tuple)) else _round(value)
        self.sections.setdefault(sec, {})[key] = [value, self.units[sec][key], source]

    def text(self, header: list[str], meta: dict[str, Any]) -> str:
        lines = ["# " + h if h else "#" for h in header] + ["", "[meta]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in meta.items()]
        order = list(_BUS_SPEC) + list(OPTIONAL_SECTIONS)
        for sec in sorted(self.sections, key=order.index):
            lines += ["", f"[{sec}]"]
            keys = list(self.units[sec])
            for key in sorted(self.sections[sec], key=keys.index):
                v, unit, src = self.sections[sec][key]
                lines.append(f"{key} = {{ value = {_toml_value(v)}, unit = {json.dumps(unit)}, "
                             f"source = {json.dumps(src)} }}")
        return "\n".join(lines) + "\n"


def _factor(rng: np.random.Generator) -> float:
    """A scale error, rounded to three decimals (as the header prints it)."""
    return round(float(rng.uniform(1.0 - SCALE_ERROR, 1.0 + SCALE_ERROR)), 3)


def _sides(a: float) -> tuple[float, ...]:
    """Per-corner factors (FL, FR, RR, RL) of an axle's asymmetry ``a``: left 1 + a/2, right 1 - a/2."""
    return tuple(1.0 + a / 2.0 if i in _LEFT else 1.0 - a / 2.0 for i in range(4))


def _resolve(spec: str | os.PathLike) -> tuple[Path, str]:
    from .vehicles import library_dir, vehicle_path

    path = vehicle_path(spec)
    lib = path.parent.resolve() == library_dir().resolve()
    return path, (path.stem if lib else str(spec))


# --------------------------------------------------------------------------------------------
# Variants
# --------------------------------------------------------------------------------------------
def draw_variant(spec: str | os.PathLike, seed: int) -> VehicleFile:
    """A plausible vehicle drawn from the vehicle ``spec`` (a library name or file,
    :func:`plant.vehicles.vehicle_path`) with ``numpy.random.default_rng(seed)`` (see the module's
    doc for what is drawn and the ranges).

    Parameters
    ----------
    spec : str or os.PathLike
        The base vehicle.
    seed : int
        Seed (>= 0); the same seed gives the same text.

    Returns
    -------
    VehicleFile
        The variant's file text, its changes, the drawn numbers (``draws``).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed={seed!r} must be an integer >= 0")
    path, base_name = _resolve(spec)
    raw = read_toml(path, ParameterError, "no such vehicle file")
    base = load_bus(path)
    rng = np.random.default_rng(int(seed))
    doc = _Doc(raw, base_name)
    tag = f"variant of {base_name} (seed {seed})"
    draws: dict[str, Any] = {}
    ch = doc.changes

    def scale(sec: str, key: str, what: str) -> float:
        f = _factor(rng)
        if sec in doc.sections:
            v = doc.get(sec, key)
            if isinstance(v, list):
                doc.set(sec, key, [x * f for x in v], f"{tag}: {base_name}'s {v} x {f:.3f} ({what})")
            elif v != 0:
                doc.set(sec, key, v * f, f"{tag}: {base_name}'s {v:g} x {f:.3f} ({what})")
            else:
                return 1.0
            ch.append(f"[{sec}] {key} x {f:.3f} ({what})")
        draws[f"{sec}.{key}"] = f
        return f

    # 1. masses and inertias, tyres, auxiliaries: scale errors
    for key in ("mass", "pitch_inertia", "roll_inertia"):
        scale("sprung", key, "scale error")
    for key in ("front_mass", "rear_mass", "front_roll_inertia", "rear_roll_inertia"):
        scale("unsprung", key, "scale error")
    tyre = {key: _factor(rng) for key in ("front_stiffness", "rear_stiffness", "front_damping", "rear_damping")}
    for key in _BUS_SPEC["auxiliary"]:
        scale("auxiliary", key, "scale error")

    # 2. springs and dampers: scale and shape per axle
    axle: dict[str, dict[str, Any]] = {}
    for name, _ in _AXLES:
        a: dict[str, Any] = {"spring_scale": _factor(rng),
                             "progressivity": round(float(rng.uniform(*SPRING_PROGRESSIVITY)), 3),
                             "damper_scale": _factor(rng)}
        a["progressive"] = bool(rng.random() < 0.5)
        a["knee"] = round(float(rng.uniform(*KNEE_VELOCITY)) / DAMPER_VELOCITY_STEP) * DAMPER_VELOCITY_STEP
        a["slope"] = round(float(rng.uniform(*(PROGRESSIVE_SLOPE if a["progressive"] else DIGRESSIVE_SLOPE))), 3)
        a["ratio"] = round(float(rng.uniform(*BUMP_REBOUND_RATIO)), 3)
        axle[name] = a
    blowoff = bool(rng.random() < BLOWOFF_PROBABILITY)
    bo_velocity = {name: round(float(rng.uniform(*BLOWOFF_VELOCITY)), 2) for name, _ in _AXLES}
    bo_ratio = round(float(rng.uniform(*BLOWOFF_SLOPE_RATIO)), 3)
    # 3. left/right asymmetry
    asym = {f"{part}_{name}": round(float(rng.uniform(-ASYMMETRY_MAX, ASYMMETRY_MAX)), 3)
            for part in ("spring", "damper", "tyre") for name, _ in _AXLES}
    # 4. friction, 5. bending, 6. payload
    fric_fraction = [round(float(rng.uniform(0.0, FRICTION_MAX)), 4) for _ in range(4)]
    fric_velocity = _round(math.exp(rng.uniform(*np.log(FRICTION_SMOOTHING))))
    bend = {"frequency": round(float(rng.uniform(*BENDING_FREQUENCY)), 2),
            "damping_ratio": round(float(rng.uniform(*BENDING_DAMPING)), 4),
            "modal_mass_fraction": round(float(rng.uniform(*BENDING_MODAL_MASS)), 3),
            "shape": (float(rng.uniform(*BENDING_SHAPE)), float(rng.uniform(*BENDING_SHAPE)))}
    payload_fraction = round(float(rng.uniform(*PAYLOAD_FRACTION)), 3)
    payload_position = round(float(rng.uniform(-PAYLOAD_POSITION, PAYLOAD_POSITION)), 3)

    base_corners = base.corner_tables()
    # dampers: a new curve per axle at the base's energy x scale, per corner x asymmetry
    corner_dampers: list[np.ndarray] = [np.empty(0)] * 4
    for name, idx in _AXLES:
        a = axle[name]
        dv, df = getattr(base, f"damper_v_{name}"), getattr(base, f"damper_f_{name}")
        step = DAMPER_VELOCITY_STEP
        vmax = round(max(-dv[0], dv[-1]) / step) * step
        knee = min(a["knee"], math.floor(vmax / 2 / step) * step)
        v = damper_velocities(vmax, knee)
        g = damper_curve(v, knee, a["slope"], a["ratio"])
        unit = 1.0 / equivalent_damping(v, g)
        kind = "progressive" if a["progressive"] else "digressive"
        shape = (f"{kind}: knee {knee:.2f} m/s, slope beyond it x {a['slope']:g}, bump : rebound = 1 : "
                 f"{a['ratio']:g}")
        c_axle = equivalent_damping(dv, df) * a["damper_scale"]
        doc.set(f"damper_{name}", "velocity", v, f"{tag}: breakpoints every {DAMPER_VELOCITY_STEP:g} m/s "
                                                 "or a multiple of it")
        doc.set(f"damper_{name}", "force", g * unit * c_axle,
                f"{tag}: a new curve, {shape}, at {base_name}'s equivalent damping "
                f"{equivalent_damping(dv, df):.4g} N*s/m x {a['damper_scale']:.3f} (scale error); the "
                "axle's curve without asymmetry, the corner sections override it")
        ch.append(f"[damper_{name}] {shape}, energy x {a['damper_scale']:.3f} (scale error)")
        for i in idx:
            fac = _sides(asym[f"damper_{name}"])[i]
            c_i = equivalent_damping(base_corners[i][2], base_corners[i][3]) * a["damper_scale"] * fac
            corner_dampers[i] = g * unit * c_i
            sec = f"damper_{CORNER_NAMES[i]}"
            doc.set(sec, "velocity", v, f"{tag}: as [damper_{name}]")
            doc.set(sec, "force", corner_dampers[i],
                    f"{tag}: the {name} curve at the corner's base energy x {a['damper_scale']:.3f} x "
                    f"{fac:.4f} (left/right asymmetry {asym[f'damper_{name}']:+.3f})")
        ch.append(f"dampers {name}: left/right asymmetry {asym[f'damper_{name}']:+.3f}")
        draws[f"damper_{name}"] = {"scale": a["damper_scale"], "progressive": a["progressive"], "knee": knee,
                                   "slope": a["slope"], "ratio": a["ratio"], "asymmetry": asym[f"damper_{name}"]}
    v_grid = np.asarray(doc.get("damper_front", "velocity"), float), np.asarray(doc.get("damper_rear", "velocity"), float)

    def corner_force(i: int, vel: float) -> float:
        return float(np.interp(vel, v_grid[0 if i < 2 else 1], np.asarray(doc.get(f"damper_{CORNER_NAMES[i]}", "force"))))

    # tyres: the [tyre] section scaled, per corner with asymmetry
    kt, ct = base.corner_tyres()
    for key, f in tyre.items():
        v0 = doc.get("tyre", key)
        if v0 != 0:
            doc.set("tyre", key, v0 * f, f"{tag}: {base_name}'s {v0:g} x {f:.3f} (scale error)")
            ch.append(f"[tyre] {key} x {f:.3f} (scale error)")
        draws[f"tyre.{key}"] = f
    kt_v = [kt[i] * tyre[f"{'front' if i < 2 else 'rear'}_stiffness"] * _sides(asym[f"tyre_{'front' if i < 2 else 'rear'}"])[i]
            for i in range(4)]
    ct_v = [ct[i] * tyre[f"{'front' if i < 2 else 'rear'}_damping"] * _sides(asym[f"tyre_{'front' if i < 2 else 'rear'}"])[i]
            for i in range(4)]
    src = (f"{tag}: {base_name}'s per-corner values x the axle's scale error x left/right asymmetry "
           f"{asym['tyre_front']:+.3f} front, {asym['tyre_rear']:+.3f} rear")
    doc.set("tyre_corners", "stiffness", kt_v, src)
    doc.set("tyre_corners", "damping", ct_v, src)
    ch.append(f"tyres: left/right asymmetry {asym['tyre_front']:+.3f} front, {asym['tyre_rear']:+.3f} rear")
    draws["tyre_asymmetry"] = (asym["tyre_front"], asym["tyre_rear"])

    # blow-off valves
    draws["blowoff"] = None
    if blowoff:
        reb = [corner_force(i, bo_velocity["front" if i < 2 else "rear"]) for i in range(4)]
        com = [-corner_force(i, -bo_velocity["front" if i < 2 else "rear"]) for i in range(4)]
        src = (f"{tag}: the corner's force at {bo_velocity['front']:g} m/s front, {bo_velocity['rear']:g} m/s "
               "rear (drawn)")
        doc.set("damper_blowoff", "rebound_force", reb, src)
        doc.set("damper_blowoff", "compression_force", com, src)
        doc.set("damper_blowoff", "slope_ratio", bo_ratio, f"{tag}: drawn in {list(BLOWOFF_SLOPE_RATIO)}")
        ch.append(f"[damper_blowoff] opening at {bo_velocity['front']:g} m/s front, {bo_velocity['rear']:g} "
                  f"m/s rear, slope beyond x {bo_ratio:g}")
        draws["blowoff"] = {"velocity": bo_velocity, "slope_ratio": bo_ratio}

    # friction
    ref = [(corner_force(i, FRICTION_REFERENCE_VELOCITY) - corner_force(i, -FRICTION_REFERENCE_VELOCITY)) / 2
           for i in range(4)]
    fric = [p * r for p, r in zip(fric_fraction, ref)]
    doc.set("damper_friction", "force", fric,
            f"{tag}: " + ", ".join(f"{p * 100:.2f} %" for p in fric_fraction) + " of each corner's damper "
            f"force at +-{FRICTION_REFERENCE_VELOCITY:g} m/s (mean of rebound and bump)")
    doc.set("damper_friction", "smoothing_velocity", fric_velocity,
            f"{tag}: drawn log-uniform in {list(FRICTION_SMOOTHING)} m/s")
    ch.append("[damper_friction] " + "/".join(f"{f:.0f}" for f in fric) + " N (" + "/".join(
        f"{p * 100:.1f}" for p in fric_fraction) + f" % of the damper force at {FRICTION_REFERENCE_VELOCITY:g} "
        f"m/s), smoothing {fric_velocity * 1e3:.3g} mm/s")
    draws["friction"] = {"fraction": fric_fraction, "reference_force": ref, "force": fric,
                         "smoothing_velocity": fric_velocity}

    # bending mode
    body = float(doc.get("sprung", "mass"))
    if base.elements.bending is not None:
        shape = list(base.elements.bending.shape)
        shape_src = f"{base_name}'s shape"
    else:
        sf_, sr_ = bend["shape"]
        top = max(sf_, sr_)
        shape = [round(sf_ / top, 3)] * 2 + [round(sr_ / top, 3)] * 2
        shape_src = (f"{tag}: drawn, {list(BENDING_SHAPE)} at each axle's corners, the larger 1 (both "
                     "axles between the nodes of a free-free beam's first mode)")
    doc.set("bending_mode", "frequency", bend["frequency"], f"{tag}: drawn in {list(BENDING_FREQUENCY)} Hz")
    doc.set("bending_mode", "damping_ratio", bend["damping_ratio"], f"{tag}: drawn in {list(BENDING_DAMPING)}")
    doc.set("bending_mode", "modal_mass", bend["modal_mass_fraction"] * body,
            f"{tag}: {bend['modal_mass_fraction']:g} of the body's mass {body:g} kg (drawn in "
            f"{list(BENDING_MODAL_MASS)})")
    doc.set("bending_mode", "shape", shape, shape_src)
    ch.append(f"[bending_mode] {bend['frequency']:g} Hz, damping {bend['damping_ratio']:g}, modal mass "
              f"{bend['modal_mass_fraction']:g} of the body, shape {shape}")
    draws["bending"] = {**bend, "shape": shape}

    # payload
    rated, rated_src = rated_payload(raw, float(raw["sprung"]["mass"]["value"]))
    wb, width = base.wheelbase, base.b_front + base.b_rear
    m = payload_fraction * rated
    doc.set("payload", "mass", m, f"{tag}: {payload_fraction:g} of the rated payload {rated:g} kg ({rated_src})")
    doc.set("payload", "position", payload_position * wb,
            f"{tag}: {payload_position:+g} x the wheelbase {wb:g} m from the body's centre of gravity")
    doc.set("payload", "pitch_inertia", m * wb ** 2 / 12, f"{tag}: a uniform slab of the wheelbase's length")
    doc.set("payload", "roll_inertia", m * width ** 2 / 12, f"{tag}: a uniform slab of the mean track's width")
    ch.append(f"[payload] {m:.0f} kg ({payload_fraction * 100:.1f} % of the rated {rated:.0f} kg) at "
              f"{payload_position * wb:+.2f} m")
    draws["payload"] = {"fraction": payload_fraction, "rated": rated, "mass": m, "position": payload_position * wb}

    # the base's own elements that the variant does not draw: scale errors
    for sec, keys in (("engine", ("mass", "pitch_inertia", "mount_stiffness", "mount_damping")),
                      ("interleaf_friction", ("force", "stiffness")), ("top_mount", ("stiffness",))):
        if sec in doc.sections:
            for key in keys:
                scale(sec, key, "scale error")
    if "top_mount" in doc.sections:
        _fit_top_mounts(doc, v_grid, tag, draws)

    # springs, levelled at ride height (as levelling valves set air springs): each corner's curve
    # about ride height (the base corner's x scale x progressivity x asymmetry) lifted to carry the
    # load that corner carries at the variant's static equilibrium; first guess the moment balance
    # (left = right), then the kernel's equilibrium (:func:`_level_springs`)
    m_body, ip_, ir_, lf_, lr_ = (float(doc.get("sprung", k)) for k in ("mass", "pitch_inertia", "roll_inertia",
                                                                         "cg_to_front_axle", "cg_to_rear_axle"))
    shift = 0.0         # positions in the file are from the body's own centre of gravity
    if m > 0:
        m_body, ip_, ir_, lf_, lr_, shift = fold_payload(m_body, ip_, ir_, lf_, lr_, Payload(
            m, float(doc.get("payload", "position")), 0.0, 0.0))
    if "engine" in doc.sections:
        m_body, ip_, ir_, lf_, lr_, _ = fold_payload(m_body, ip_, ir_, lf_, lr_, Payload(
            float(doc.get("engine", "mass")), float(doc.get("engine", "position")) - shift, 0.0, 0.0))
    balance = (m_body * GRAVITY * lr_ / (lf_ + lr_) / 2, m_body * GRAVITY * lf_ / (lf_ + lr_) / 2)
    shapes: dict[str, tuple[float, str]] = {}
    for name, idx in _AXLES:
        lam = axle[name]["progressivity"]
        try:
            for i in idx:
                progressive_spring(base_corners[i][0], base_corners[i][1], lam)
            sc, sf = getattr(base, f"spring_c_{name}"), getattr(base, f"spring_f_{name}")
            progressive_spring(sc, sf, lam)
            shapes[name] = lam, f"progressivity {lam:g}"
        except ParameterError:
            shapes[name] = 1.0, ("shape kept (the table admits no progressivity change: no breakpoint at 0, "
                                 "or the force would not increase)")

    def set_springs(loads: list[float], note: str) -> None:
        """The spring sections carrying ``loads`` (N, FL, FR, RR, RL) at ride height; the axle's
        section (no asymmetry, overridden by the corners') at the mean of its corners' loads."""
        for name, idx in _AXLES:
            lam, shape_note = shapes[name]
            s = axle[name]["spring_scale"]
            sc, sf = getattr(base, f"spring_c_{name}"), getattr(base, f"spring_f_{name}")
            mean = sum(loads[i] for i in idx) / 2
            doc.set(f"air_spring_{name}", "compression", sc, f"{base_name}'s breakpoints")
            doc.set(f"air_spring_{name}", "force", levelled_spring(sc, sf, lam, s, mean),
                    f"{tag}: levelled: the mean {mean:.6g} N of its corners' loads at ride height, plus "
                    f"{base_name}'s curve about ride height x {s:.3f} (scale error), {shape_note}; the "
                    "axle's curve without asymmetry, the corner sections override it")
            for i in idx:
                fac = _sides(asym[f"spring_{name}"])[i]
                sec = f"air_spring_{CORNER_NAMES[i]}"
                doc.set(sec, "compression", base_corners[i][0], f"{base_name}'s breakpoints")
                c, f = base_corners[i][0], base_corners[i][1]
                doc.set(sec, "force", levelled_spring(c, f, lam, s * fac, loads[i]),
                        f"{tag}: levelled: {loads[i]:.6g} N at ride height ({note}), plus {base_name}'s "
                        f"curve about ride height x {s:.3f} (scale error) x {fac:.4f} (left/right asymmetry "
                        f"{asym[f'spring_{name}']:+.3f}), {shape_note}")

    meta = {"name": f"{base.name}: variant {seed}", "base": base_name, "base_sha256": base.source_hash,
            "seed": int(seed)}
    if "rated_payload" in raw.get("meta", {}):
        meta["rated_payload"] = rated
    for key in ("road_iri", "road_speed"):      # the base's default road target is the variant's
        if key in raw.get("meta", {}):
            meta[key] = raw["meta"][key]
    meta["description"] = (f"A vehicle a lab would meet, drawn from {base_name} by `rpc vehicle variant` "
                           "(plant.variants; docs/vehicles.md, Variants).")

    def text_with(loads: list[float], note: str) -> str:
        set_springs(loads, note)
        return doc.text([], meta)

    loads, levelling = _level_springs(text_with, [balance[0], balance[0], balance[1], balance[1]], f"{tag}: ")
    for name, idx in _AXLES:
        lam, shape_note = shapes[name]
        s = axle[name]["spring_scale"]
        ch.append(f"[air_spring_{name}] levelled at " + " / ".join(f"{loads[i]:.0f}" for i in idx)
                  + f" N ({CORNER_NAMES[idx[0]]} / {CORNER_NAMES[idx[1]]}), rate x {s:.3f} (scale error), "
                  f"{shape_note}")
        ch.append(f"air springs {name}: left/right asymmetry {asym[f'spring_{name}']:+.3f}")
        draws[f"spring_{name}"] = {"scale": s, "progressivity": lam, "asymmetry": asym[f"spring_{name}"],
                                   "corner_loads": [loads[i] for i in idx]}
    ch.append(f"springs levelled by the kernel's static equilibrium in {levelling['iterations']} Newton step(s): "
              f"static deflections {levelling['deflection_mm']} mm (FL, FR, RR, RL; the moment balance, left = "
              f"right, left {levelling['first_deflection_mm']} mm)")
    draws["levelling"] = levelling
    header = [f"Variant of {base_name} (SHA-256 {base.source_hash}), drawn by",
              f"`rpc vehicle variant {base_name} --seed {seed}` (plant.variants, numpy.random.default_rng({seed});",
              "ranges: docs/vehicles.md, Variants).  Every value { value, unit, source }; what changed:"]
    header += ["  " + c for c in ch] + [
        "Sections without a change keep the base's values and sources; top mounts are not drawn (a base's own",
        "are scaled)."]
    return VehicleFile(doc.text(header, meta), tuple(ch), draws)


# --------------------------------------------------------------------------------------------
# Datasheets
# --------------------------------------------------------------------------------------------
def draw_datasheet(spec: str | os.PathLike, seed: int) -> VehicleFile:
    """What a lab's datasheet of the vehicle ``spec`` (a library name or a vehicle file, a variant
    among them) would say, drawn with ``numpy.random.default_rng(seed)`` (see the module's doc).

    Parameters
    ----------
    spec : str or os.PathLike
        The vehicle.
    seed : int
        Seed (>= 0); the same seed gives the same text.

    Returns
    -------
    VehicleFile
        The datasheet's text (the plain bus format), its factors, ``draws``, and ``warnings``
        (the base's file changed since the variant was drawn).
    """
    from .vehicles import vehicle_record

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed={seed!r} must be an integer >= 0")
    path, name = _resolve(spec)
    raw = read_toml(path, ParameterError, "no such vehicle file")
    truth = load_bus(path)
    meta = raw.get("meta", {})
    warnings: list[str] = []
    if meta.get("base"):
        try:
            base_path, base_name = _resolve(str(meta["base"]))
        except ParameterError:
            raise ParameterError(f"{path}: its [meta] base {meta['base']!r} (whose curve shapes a datasheet "
                                 "gives) is neither a library vehicle nor a file") from None
        if meta.get("base_sha256") and file_hash(base_path) != meta["base_sha256"]:
            warnings.append(f"{base_path} changed since {path} was drawn from it (SHA-256 differs); its "
                            "present curves are the datasheet's shapes")
    else:
        base_path, base_name = path, name
    base = truth if base_path == path else load_bus(base_path)
    rng = np.random.default_rng(int(seed))
    doc = _Doc({s: t for s, t in raw.items() if s in _BUS_SPEC}, name)
    tag = f"datasheet (seed {seed})"
    ch = doc.changes
    draws: dict[str, Any] = {}

    # weighed: axle loads and axle masses
    m, ip, ir, lf, lr = _rigid_body(truth)
    L = lf + lr
    wf, wr = static_axle_loads(truth)
    e = {k: round(float(rng.uniform(-WEIGHING_ERROR, WEIGHING_ERROR)), 4)
         for k in ("axle_load_front", "axle_load_rear", "front_mass", "rear_mass")}
    wf_, wr_ = wf * (1 + e["axle_load_front"]), wr * (1 + e["axle_load_rear"])
    muf, mur = truth.front_mass * (1 + e["front_mass"]), truth.rear_mass * (1 + e["rear_mass"])
    ms = wf_ + wr_ - muf - mur
    lf_ = L * (wr_ - mur) / ms
    weighed = (f"weighed: axle loads {wf_:.0f} / {wr_:.0f} kg (the vehicle's {wf:.0f} / {wr:.0f} x "
               f"{1 + e['axle_load_front']:.4f} / {1 + e['axle_load_rear']:.4f})")
    doc.set("sprung", "mass", ms, f"{tag}: {weighed} less the axles' weighed masses")
    doc.set("sprung", "cg_to_front_axle", lf_, f"{tag}: from the weighed rear axle load less its axle, "
                                                f"times the wheelbase {L:g} m over the body's mass")
    doc.set("sprung", "cg_to_rear_axle", L - lf_, f"{tag}: the wheelbase {L:g} m less cg_to_front_axle")
    doc.set("unsprung", "front_mass", muf, f"{tag}: weighed, the vehicle's {truth.front_mass:g} kg x "
                                           f"{1 + e['front_mass']:.4f}")
    doc.set("unsprung", "rear_mass", mur, f"{tag}: weighed, the vehicle's {truth.rear_mass:g} kg x "
                                          f"{1 + e['rear_mass']:.4f}")
    ch.append(f"{weighed}; axle masses x {1 + e['front_mass']:.4f} / {1 + e['rear_mass']:.4f}: body "
              f"{ms:.0f} kg (the vehicle's {m:.0f} kg with payload and engine), its centre of gravity "
              f"{lf_:.3f} m behind the front axle (the vehicle's {lf:.3f} m)")
    draws["weighing"] = {**e, "sprung_mass": ms, "true_sprung_mass": m, "lf": lf_, "true_lf": lf}

    def estimate(sec: str, key: str, value: float, what: str) -> None:
        f = _factor(rng)
        if value == 0:
            doc.set(sec, key, 0.0, f"{tag}: the vehicle's {what} 0")
        else:
            doc.set(sec, key, value * f, f"{tag}: the vehicle's {what} {value:.6g} x {f:.3f} (+-"
                                         f"{SCALE_ERROR * 100:g} %)")
            ch.append(f"[{sec}] {key} x {f:.3f}")
        draws[f"{sec}.{key}"] = f

    estimate("sprung", "pitch_inertia", ip, "pitch inertia (body, payload, engine)")
    estimate("sprung", "roll_inertia", ir, "roll inertia (body, payload)")
    estimate("unsprung", "front_roll_inertia", truth.front_roll_inertia, "front axle's roll inertia")
    estimate("unsprung", "rear_roll_inertia", truth.rear_roll_inertia, "rear axle's roll inertia")
    kt, ct = truth.corner_tyres()
    for axle_name, idx in _AXLES:
        estimate("tyre", f"{axle_name}_stiffness", float(np.mean([kt[i] for i in idx])), "left/right mean")
    for axle_name, idx in _AXLES:
        estimate("tyre", f"{axle_name}_damping", float(np.mean([ct[i] for i in idx])), "left/right mean")
    aux_fields = {"roll_stiffness_front": "k_roll_front", "roll_stiffness_rear": "k_roll_rear",
                  "roll_damping_front": "c_roll_front", "roll_damping_rear": "c_roll_rear",
                  "pitch_stiffness": "k_pitch", "pitch_damping": "c_pitch"}
    for key, fld in aux_fields.items():
        estimate("auxiliary", key, float(getattr(truth, fld)), key.replace("_", " "))

    # curves: the base's shapes at the vehicle's level (left/right mean) x a scale error
    corners = truth.corner_tables()
    loads = {"front": (wf_ - muf) * GRAVITY / 2, "rear": (wr_ - mur) * GRAVITY / 2}
    for axle_name, idx in _AXLES:
        sc, sf = getattr(base, f"spring_c_{axle_name}"), getattr(base, f"spring_f_{axle_name}")
        rate = float(np.mean([_rate(corners[i][0], corners[i][1]) for i in idx]))
        f = _factor(rng)
        k = rate / _rate(sc, sf) * f
        doc.set(f"air_spring_{axle_name}", "compression", sc, f"{base_name}'s breakpoints")
        doc.set(f"air_spring_{axle_name}", "force", levelled_spring(sc, sf, 1.0, k, loads[axle_name]),
                f"{tag}: the weighed corner load {loads[axle_name]:.6g} N at ride height plus {base_name}'s "
                f"[air_spring_{axle_name}] about ride height x {k:.4f}: the vehicle's rate at ride height "
                f"{rate:.6g} N/m (left/right mean) x {f:.3f} (+-{SCALE_ERROR * 100:g} %)")
        ch.append(f"[air_spring_{axle_name}] {base_name}'s shape at the weighed load, the vehicle's rate x {f:.3f}")
        draws[f"air_spring_{axle_name}"] = f
    for axle_name, idx in _AXLES:
        dv, df = getattr(base, f"damper_v_{axle_name}"), getattr(base, f"damper_f_{axle_name}")
        out = np.array(df, float)
        notes = []
        for side, label in ((1, "rebound"), (-1, "bump")):
            level = float(np.mean([_side_damping(corners[i][2], corners[i][3], side) for i in idx]))
            f = _factor(rng)
            k = level / _side_damping(dv, df, side) * f
            sel = dv > 0 if side > 0 else dv < 0
            out[sel] *= k
            notes.append(f"{label} x {k:.4f} (the vehicle's {label} damping {level:.5g} N*s/m x {f:.3f})")
            draws[f"damper_{axle_name}.{label}"] = f
        doc.set(f"damper_{axle_name}", "velocity", dv, f"{base_name}'s breakpoints")
        doc.set(f"damper_{axle_name}", "force", out, f"{tag}: {base_name}'s [damper_{axle_name}], " + ", ".join(notes))
        ch.append(f"[damper_{axle_name}] {base_name}'s shape, " + ", ".join(notes))

    rec = vehicle_record(truth)
    meta_out = {"name": f"{truth.name}: datasheet (seed {seed})", "vehicle": rec["name"],
                "vehicle_sha256": rec["sha256"], "base": base_name, "seed": int(seed),
                "description": (f"What a lab's datasheet of {rec['name']} says, by `rpc vehicle datasheet` "
                                "(plant.variants; docs/vehicles.md, Datasheets): for --specimen.")}
    header = [f"Datasheet of {rec['name']} (SHA-256 {rec['sha256']}), drawn by",
              f"`rpc vehicle datasheet {spec} --seed {seed}` (plant.variants, numpy.random.default_rng({seed});",
              "docs/vehicles.md, Datasheets): the lab's model, symmetric, no friction, no blow-off, no mode,",
              f"no engine (weighed with the body); the curves are {base_name}'s shapes.  Geometry kept (a lab",
              "measures it).  Every factor:"]
    header += ["  " + c for c in ch]
    return VehicleFile(doc.text(header, meta_out), tuple(ch), draws, tuple(warnings))

