"""The vehicle library (data/vehicles/, docs/vehicles.md "The library"): every file loads, every
value carries its unit and source, and each vehicle is plausible by hand formulas computed here
from the file's numbers alone (not through the model): static corner loads by moments about the
axles, the spring's static compression and tangent rate from its table, a two-mass quarter car per
corner for body bounce and wheel hop, the tyres' static deflection."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from plant.parameters import load_bus
from plant.units import parse_iri, parse_speed
from plant.vehicles import library_dir, library_names

G = 9.81
CORNERS = ("FL", "FR", "RR", "RL")
#: The library of issue 24: the shipped bus and the three vehicles added with it.
LIBRARY = ("bus_12m", "car_midsize", "light_truck_leaf", "coach_soft")
ADDED = LIBRARY[1:]


def _raw(name: str) -> dict:
    return tomllib.loads((library_dir() / f"{name}.toml").read_text(encoding="utf-8"))


def _value(raw: dict, section: str, key: str):
    return raw[section][key]["value"]


# --------------------------------------------------------------------------------------------
# Hand formulas (independent of plant.*: only the file's numbers)
# --------------------------------------------------------------------------------------------
def quarter_car(ms: float, mu: float, ks: float, kt: float) -> tuple[float, float]:
    """Natural frequencies (Hz) of the two-mass quarter car: body ``ms`` (kg) on the suspension
    rate ``ks`` (N/m) over the wheel ``mu`` (kg) on the tyre ``kt`` (N/m); (bounce, hop)."""
    k = np.array([[ks, -ks], [-ks, ks + kt]])
    m = np.diag([ms, mu])
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)
    return tuple(float(x) for x in np.sqrt(w2) / (2 * math.pi))


def unsourced(raw: dict) -> list[str]:
    """Entries of a vehicle file (outside ``[meta]``) that are not ``{ value, unit, source }``
    with a string unit and a non-empty source, as ``"[section] key"``."""
    bad = []
    for section, table in raw.items():
        if section == "meta":
            continue
        for key, entry in table.items():
            ok = (isinstance(entry, dict) and set(entry) == {"value", "unit", "source"}
                  and isinstance(entry["unit"], str) and isinstance(entry["source"], str)
                  and entry["source"].strip() != "")
            if not ok:
                bad.append(f"[{section}] {key}")
    return bad


def static_corners(raw: dict) -> list[dict[str, float]]:
    """Per corner (FL, FR, RR, RL): the static sprung load ``F`` (N) by moments about the axles
    (body, payload and engine as point masses on the centre line; positions from the body's centre
    of gravity, + rearward), the spring's static compression ``c`` (m) read back from its table,
    its tangent rate ``ks`` (N/m) there (over +/- 1 mm), the tyre rate ``kt`` (N/m), the corner's share of the
    body ``ms`` = F/g (kg) and of its axle ``mu`` (kg), the tyre's static deflection ``dt`` (m)
    and the table's compression range ``span`` (m)."""
    lf, lr = _value(raw, "sprung", "cg_to_front_axle"), _value(raw, "sprung", "cg_to_rear_axle")
    wb = lf + lr
    masses = [(_value(raw, "sprung", "mass"), 0.0)]
    for section in ("payload", "engine"):
        if section in raw:
            masses.append((_value(raw, section, "mass"), _value(raw, section, "position")))
    front = sum(m * (lr - x) / wb for m, x in masses)
    rear = sum(m * (lf + x) / wb for m, x in masses)
    out = []
    for i, corner in enumerate(CORNERS):
        axle = "front" if i < 2 else "rear"
        sec = raw.get(f"air_spring_{corner}", raw[f"air_spring_{axle}"])
        c_tab, f_tab = np.array(sec["compression"]["value"]), np.array(sec["force"]["value"])
        if "tyre_corners" in raw:
            kt = raw["tyre_corners"]["stiffness"]["value"][i]
        else:
            kt = _value(raw, "tyre", f"{axle}_stiffness")
        load = (front if i < 2 else rear) * G / 2
        c0 = float(np.interp(load, f_tab, c_tab))
        h = 1e-3     # +/- 1 mm: at a breakpoint (a levelled table's ride height) the mean slope
        ks = (np.interp(c0 + h, c_tab, f_tab) - np.interp(c0 - h, c_tab, f_tab)) / (2 * h)
        mu = _value(raw, "unsprung", f"{axle}_mass") / 2
        out.append({"F": load, "c": c0, "ks": float(ks), "kt": kt, "ms": load / G, "mu": mu,
                    "dt": (load + mu * G) / kt, "span": (float(c_tab[0]), float(c_tab[-1]))})
    return out


# --------------------------------------------------------------------------------------------
# The library
# --------------------------------------------------------------------------------------------
def test_library_lists_the_vehicles():
    assert set(LIBRARY) <= set(library_names())


@pytest.mark.parametrize("name", LIBRARY)
def test_loads(name):
    bus = load_bus(library_dir() / f"{name}.toml")
    assert bus.name == _raw(name)["meta"]["name"]
    assert Path(bus.source_file).stem == name


@pytest.mark.parametrize("name", LIBRARY)
def test_every_value_has_unit_and_source(name):
    assert unsourced(_raw(name)) == []


def test_unsourced_finds_a_missing_source():
    raw = _raw("car_midsize")
    raw["tyre"]["front_damping"] = {"value": 150.0, "unit": "N*s/m", "source": "  "}
    raw["engine"]["mass"] = 180.0
    assert unsourced(raw) == ["[tyre] front_damping", "[engine] mass"]


@pytest.mark.parametrize("name", ADDED)
def test_meta(name):
    meta = _raw(name)["meta"]
    assert isinstance(meta["name"], str) and meta["name"].strip()
    assert isinstance(meta["description"], str) and meta["description"].strip()
    assert 0.5 < parse_iri(meta["road_iri"]) < 6.0           # m/km: smooth motorway to poor road
    assert 10.0 < parse_speed(meta["road_speed"]) < 40.0       # m/s
    rated = meta["rated_payload"]
    assert isinstance(rated, (int, float)) and not isinstance(rated, bool) and rated > 0


def test_quarter_car_against_its_closed_form():
    """The quadratic ms mu w^4 - (ks mu + (ks + kt) ms) w^2 + ks kt = 0 (a bus front corner)."""
    ms, mu, ks, kt = 2600.0, 350.0, 194e3, 900e3
    b = ks * mu + (ks + kt) * ms
    disc = math.sqrt(b * b - 4 * ms * mu * ks * kt)
    w2 = sorted(((b - disc) / (2 * ms * mu), (b + disc) / (2 * ms * mu)))
    assert quarter_car(ms, mu, ks, kt) == pytest.approx([math.sqrt(x) / (2 * math.pi) for x in w2],
                                                        rel=1e-12)


@pytest.mark.parametrize("name", LIBRARY)
def test_static_loads_agree_with_the_loaded_vehicle(name):
    """The hand formula's axle loads against load_bus (which folds the payload into the body)."""
    raw, bus = _raw(name), load_bus(library_dir() / f"{name}.toml")
    corners = static_corners(raw)
    engine = bus.elements.engine
    front = bus.sprung_mass * bus.lr / bus.wheelbase
    if engine is not None:
        front += engine.mass * (bus.lr - engine.position) / bus.wheelbase
    assert 2 * corners[0]["F"] / G == pytest.approx(front, rel=1e-12)
    assert 2 * (corners[0]["F"] + corners[2]["F"]) / G + bus.front_mass + bus.rear_mass == \
        pytest.approx(bus.total_mass, rel=1e-12)


@pytest.mark.parametrize("name", LIBRARY)
def test_static_deflections_plausible(name):
    for corner, c in zip(CORNERS, static_corners(_raw(name))):
        assert c["F"] > 0, corner                                   # the spring pushes
        lo, hi = c["span"]
        assert lo < c["c"] < hi, corner                             # static load inside the table
        assert abs(c["c"]) <= 0.03, (corner, c["c"])                # within 30 mm of ride height
        assert 0.010 <= c["dt"] <= 0.060, (corner, c["dt"])         # tyre: 10-60 mm
        assert c["ks"] > 0, corner


@pytest.mark.parametrize("name", LIBRARY)
def test_body_bounce_and_wheel_hop_in_sanity_ranges(name):
    for corner, c in zip(CORNERS, static_corners(_raw(name))):
        bounce, hop = quarter_car(c["ms"], c["mu"], c["ks"], c["kt"])
        assert 1.0 <= bounce <= 2.0, (corner, bounce)      # DESIGN.md section 9: body 1-2 Hz
        assert 8.0 <= hop <= 15.0, (corner, hop)           # wheel hop 8-15 Hz


# --------------------------------------------------------------------------------------------
# Each added vehicle: the elements it is in the library for
# --------------------------------------------------------------------------------------------
def test_car():
    raw, bus = _raw("car_midsize"), load_bus(library_dir() / "car_midsize.toml")
    el = bus.elements
    assert 1400 <= bus.total_mass <= 1600
    assert el.top_mount is not None and el.engine is not None
    assert all(c["ms"] > 0 for c in static_corners(raw))
    for c in static_corners(raw):                      # DESIGN.md: cars 1-1.5 Hz, hop 10-15 Hz
        bounce, hop = quarter_car(c["ms"], c["mu"], c["ks"], c["kt"])
        assert 1.1 <= bounce <= 1.5 and 10.0 <= hop <= 14.0
        assert 200e3 <= c["kt"] <= 250e3
    # independent wheels as the paper's axle: I_u = M_u b^2 and springs at the wheels (d = b)
    for axle in ("front", "rear"):
        b = getattr(bus, f"b_{axle}")
        assert getattr(bus, f"{axle}_roll_inertia") == pytest.approx(getattr(bus, f"{axle}_mass") * b * b,
                                                                     rel=2e-3)
        assert getattr(bus, f"d_{axle}") == b
    # digressive dampers with a bump/rebound ratio: slope above the knee below the slope under it
    for axle in ("front", "rear"):
        v, f = getattr(bus, f"damper_v_{axle}"), getattr(bus, f"damper_f_{axle}")
        slope = lambda a, b: (np.interp(b, v, f) - np.interp(a, v, f)) / (b - a)  # noqa: E731
        assert slope(0.1, 0.5) < 0.5 * slope(0.0, 0.1)                          # rebound
        assert slope(-0.5, -0.1) < 0.7 * slope(-0.1, 0.0)                       # bump
        assert 2.0 <= np.interp(0.1, v, f) / -np.interp(-0.1, v, f) <= 4.0      # 1:2 to 1:4
    e = el.engine    # powertrain bounce on its two mount lines: DESIGN.md 8-15 Hz
    assert 8.0 <= math.sqrt(sum(e.mount_stiffness) / e.mass) / (2 * math.pi) <= 15.0


def test_light_truck():
    raw, bus = _raw("light_truck_leaf"), load_bus(library_dir() / "light_truck_leaf.toml")
    el = bus.elements
    assert 2500 <= bus.total_mass <= 3500
    assert el.damper_friction is not None and el.interleaf is not None
    force, stiffness = el.interleaf
    for i, c in enumerate(static_corners(raw)):
        assert 100.0 <= force[i] <= 1000.0                       # a few hundred N to ~1 kN
        assert 0.02 <= force[i] / c["F"] <= 0.12                 # a few to ~10 % of the static load
        assert 1.0 <= stiffness[i] / c["ks"] <= 5.0              # of the order of the leaf rate
        assert force[i] / stiffness[i] <= 0.005                  # locks within a few mm
    assert force[2] > force[0]                                   # multi-leaf rear, parabolic front


def test_coach():
    raw, bus = _raw("coach_soft"), load_bus(library_dir() / "coach_soft.toml")
    el = bus.elements
    assert el.bending is not None and el.payload is not None
    assert 6.0 <= el.bending.frequency <= 10.0
    assert 0.0 < el.bending.damping_ratio < 0.1
    # the modal mass of a beam-like body with its shape normalised to 1 at an end: 1/8 to 1/2 of it
    assert 0.125 * bus.sprung_mass <= el.bending.modal_mass <= 0.5 * bus.sprung_mass
    assert max(abs(s) for s in el.bending.shape) <= 1.0
    assert el.bending.shape[0] == el.bending.shape[1] and el.bending.shape[2] == el.bending.shape[3]
    assert 0 < el.payload.mass <= raw["meta"]["rated_payload"]
    assert bus.sprung_mass == pytest.approx(raw["sprung"]["mass"]["value"] + el.payload.mass)


# --------------------------------------------------------------------------------------------
# The model against the hand formulas (rigid part: every optional element off, the engine rigid
# on the body, so that the static loads are the file's)
# --------------------------------------------------------------------------------------------
def _rigid(name: str):
    from plant.elements import Payload, VehicleElements, fold_payload

    bus = load_bus(library_dir() / f"{name}.toml")
    e = bus.elements.engine
    if e is not None:
        m, ip, ir, lf, lr, _ = fold_payload(bus.sprung_mass, bus.pitch_inertia, bus.roll_inertia,
                                            bus.lf, bus.lr, Payload(e.mass, e.position, e.pitch_inertia, 0.0))
        bus = bus.replace(sprung_mass=m, pitch_inertia=ip, roll_inertia=ir, lf=lf, lr=lr)
    return bus.replace(elements=VehicleElements())


@pytest.mark.parametrize("name", LIBRARY)
def test_rigid_model_agrees_with_the_hand_formulas(name):
    from plant.equilibrium import bus_equilibrium
    from plant.linear import bus_modes
    from plant.parameters import pack_bus

    packed = pack_bus(_rigid(name))
    corners = static_corners(_raw(name))
    eq = bus_equilibrium(packed)
    for i, c in enumerate(corners):
        assert -eq.deflection[i] == pytest.approx(c["c"], abs=1e-4), CORNERS[i]     # 0.1 mm
        assert eq.tyre_loads[i] == pytest.approx(c["F"] + c["mu"] * G, rel=1e-3), CORNERS[i]
    modes = {m.name: m.freq_hz for m in bus_modes(packed)}
    hand = [quarter_car(c["ms"], c["mu"], c["ks"], c["kt"]) for c in corners]
    # wheel hop: the quarter car's within 10 % (the body's motion couples in a few %)
    assert modes["front_hop"] == pytest.approx(hand[0][1], rel=0.10)
    assert modes["rear_hop"] == pytest.approx(hand[2][1], rel=0.10)
    # bounce: the corners' quarter cars mass-weighted, f^2 = sum m_i f_i^2 / sum m_i, within 10 %
    # (bounce and pitch couple unless the load split and the dynamic index make them independent)
    ms = np.array([c["ms"] for c in corners])
    f2 = np.array([h[0] for h in hand]) ** 2
    assert modes["bounce"] == pytest.approx(math.sqrt(ms @ f2 / ms.sum()), rel=0.10)


# --------------------------------------------------------------------------------------------
# The full model (every element as the file has it) against the hand formulas
# --------------------------------------------------------------------------------------------
def _vehicle(name: str):
    return load_bus(library_dir() / f"{name}.toml")


def _slipped(bus):
    """``bus`` with its friction slipped: no ``[damper_friction]``, no ``[interleaf_friction]``.

    Linearised at rest, friction is stuck: the smooth Coulomb friction's slope at zero velocity
    (F_c / v_s: 20-30 kN*s/m per corner on the car and the truck) locks the damper, and the Dahl
    state's pre-slip stiffness sits in parallel with the leaf.  On a road that breaks it free
    neither is there; the rest of the model is."""
    from dataclasses import replace

    return bus.replace(elements=replace(bus.elements, damper_friction=None, interleaf=None))


def _hand_bounce(corners: list[dict[str, float]], extra=(0.0, 0.0, 0.0, 0.0)) -> float:
    """Body bounce (Hz) by hand: the corners' quarter cars (suspension rate ``ks`` plus ``extra``,
    N/m), mass-weighted, f^2 = sum m_i f_i^2 / sum m_i."""
    ms = np.array([c["ms"] for c in corners])
    f = np.array([quarter_car(c["ms"], c["mu"], c["ks"] + k, c["kt"])[0] for c, k in zip(corners, extra)])
    return math.sqrt(ms @ f ** 2 / ms.sum())


@pytest.mark.parametrize("name", LIBRARY)
def test_full_model_static_equilibrium(name):
    """plant.equilibrium.bus_equilibrium of the vehicle as it is (engine on its mounts, body mode,
    top mounts, friction): the tyres carry the total mass; each corner's deflection and tyre load
    are the hand formula's; the elements rest where the statics put them: top mounts unloaded,
    interleaf friction at zero, the bending coordinate at sum phi_i F_i / (M_q omega^2) (F_i the
    corner's spring push; gravity does no work on a free-free mode), the engine's mounts
    sharing its weight by its lever arms."""
    from plant.equilibrium import bus_equilibrium
    from plant.parameters import pack_bus

    bus = _vehicle(name)
    packed = pack_bus(bus)
    eq = bus_equilibrium(packed)
    corners = static_corners(_raw(name))
    assert eq.tyre_loads.sum() == pytest.approx(bus.total_mass * G, rel=1e-9)
    for i, c in enumerate(corners):
        assert -eq.deflection[i] == pytest.approx(c["c"], abs=1e-4), CORNERS[i]     # 0.1 mm
        assert eq.tyre_loads[i] == pytest.approx(c["F"] + c["mu"] * G, rel=1e-3), CORNERS[i]
    el, x = bus.elements, eq.elements
    assert x.shape == (packed.nx,)
    if el.top_mount is not None:
        assert np.all(x[packed.x_mount:packed.x_mount + 4] == 0.0)
    if el.interleaf is not None:
        assert np.all(x[packed.x_dahl:packed.x_dahl + 4] == 0.0)
    if el.bending is not None:
        b = el.bending
        q = sum(p * c["F"] for p, c in zip(b.shape, corners)) / (b.modal_mass * (2 * math.pi * b.frequency) ** 2)
        assert x[packed.x_bend] == pytest.approx(q, rel=1e-3)
        assert x[packed.x_bend + 1] == 0.0
    if el.engine is not None:
        e = el.engine
        (a_f, a_r), (k_f, k_r) = e.mount_offsets, e.mount_stiffness
        share = (a_r / (a_r - a_f), -a_f / (a_r - a_f))           # moments about the engine's cg
        z_e, th_e = x[packed.x_eng], x[packed.x_eng + 1]
        z_s, th = eq.q[0], eq.q[1]                                  # body: z_s + x theta at x (+ rearward)
        for a, k, s in zip((a_f, a_r), (k_f, k_r), share):
            d = z_e + a * th_e - (z_s + (e.position + a) * th)     # engine point above body point
            assert d == pytest.approx(-s * e.mass * G / k, rel=1e-3)


@pytest.mark.parametrize("name", LIBRARY)
def test_full_model_modes_agree_with_the_hand_formulas(name):
    """plant.linear.bus_modes of the vehicle with its friction slipped (:func:`_slipped`; the stuck
    values: test_stuck_friction_stiffens_the_small_amplitude_bounce): body bounce 1-2 Hz and
    wheel hop 8-15 Hz, within 10 % of the quarter cars' (measured: bounce within 8 %, the
    truck's; hop within 8.4 %, the car's, whose top mounts stiffen the damper path at wheel-hop
    frequencies).  The elements' own modes: the engine's bounce and pitch against a 4-DOF model
    of the engine on its mounts on the free body (the body's suspension at 1-2 Hz far below),
    the bending mode against its free-free frequency raised by the springs at its corners,
    omega^2 = omega_0^2 + sum phi_i^2 k_i / M_q, within 0.1 % (measured 0.03 %; the free-free
    frequency alone is 0.3 % off)."""
    from plant.linear import bus_modes
    from plant.parameters import pack_bus

    bus = _slipped(_vehicle(name))
    modes = {m.name: m.freq_hz for m in bus_modes(pack_bus(bus))}
    corners = static_corners(_raw(name))
    hand = [quarter_car(c["ms"], c["mu"], c["ks"], c["kt"]) for c in corners]
    assert 1.0 <= modes["bounce"] <= 2.0
    assert modes["bounce"] == pytest.approx(_hand_bounce(corners), rel=0.10)
    for axle, i in (("front", 0), ("rear", 2)):
        assert 8.0 <= modes[f"{axle}_hop"] <= 15.0
        assert modes[f"{axle}_hop"] == pytest.approx(hand[i][1], rel=0.10)
    el = bus.elements
    extra = {m for m in modes if m not in ("bounce", "pitch", "roll", "front_hop", "rear_hop",
                                           "front_tramp", "rear_tramp")}
    expected = ({"engine_bounce", "engine_pitch"} if el.engine is not None else set()) | \
        ({"bending"} if el.bending is not None else set())
    assert extra == expected
    if el.engine is not None:
        e = el.engine
        # coordinates z_e, theta_e, z_s, theta; mount m's deflection g_m . x
        K = np.zeros((4, 4))
        for a, k in zip(e.mount_offsets, e.mount_stiffness):
            g = np.array([1.0, a, -1.0, -(e.position + a)])
            K += k * np.outer(g, g)
        M = np.diag([e.mass, e.pitch_inertia, bus.sprung_mass, bus.pitch_inertia])
        w2 = np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real)[2:]   # two rigid-body zeros
        f_hand = sorted(np.sqrt(w2) / (2 * math.pi))
        assert sorted([modes["engine_bounce"], modes["engine_pitch"]]) == pytest.approx(f_hand, rel=0.02)
        assert all(8.0 <= f <= 15.0 for f in f_hand)          # DESIGN.md: powertrain 8-15 Hz
    if el.bending is not None:
        b = el.bending
        w2 = (2 * math.pi * b.frequency) ** 2 + sum(p * p * c["ks"] for p, c in zip(b.shape, corners)) / b.modal_mass
        assert modes["bending"] == pytest.approx(math.sqrt(w2) / (2 * math.pi), rel=1e-3)


def test_stuck_friction_stiffens_the_small_amplitude_bounce():
    """At rest the linear model has the friction stuck.  The truck's leaves locked by interleaf
    friction (its damper friction slipped) ride on the leaf plus the Dahl pre-slip stiffness: the
    quarter cars on ks + sigma give 2.4 Hz mass-weighted, the model 2.17 Hz (within 15 %; the
    front/rear corners at 2.1 / 2.8 Hz couple bounce and pitch), against 1.45 Hz slipped.  With
    the dampers' seal friction stuck as well (the vehicles as in their files) the suspension is
    locked: bounce 3.3 Hz on the truck, 3.2 Hz on the car (whose top mounts then carry the body),
    the body and axles on the tyres."""
    from dataclasses import replace

    from plant.linear import bus_modes
    from plant.parameters import pack_bus

    def bounce(bus):
        return {m.name: m.freq_hz for m in bus_modes(pack_bus(bus))}["bounce"]

    truck = _vehicle("light_truck_leaf")
    slipped = bounce(_slipped(truck))
    leaves_stuck = bounce(truck.replace(elements=replace(truck.elements, damper_friction=None)))
    corners = static_corners(_raw("light_truck_leaf"))
    assert leaves_stuck == pytest.approx(_hand_bounce(corners, truck.elements.interleaf[1]), rel=0.15)
    assert leaves_stuck > 1.3 * slipped
    assert bounce(truck) > 2.0 * slipped
    car = _vehicle("car_midsize")
    assert bounce(car) > 2.0 * bounce(_slipped(car))


@pytest.mark.parametrize("name", LIBRARY)
def test_default_road(name):
    """Each vehicle on its default road target (its file's road_iri and road_speed, 500 m):
    finite responses, every tyre on the road throughout, no warning."""
    from rpc.targets import make_road_target, road_target_defaults, road_target_warnings

    bus = _vehicle(name)
    target = make_road_target(bus=bus, **road_target_defaults(bus))
    data = target.responses.data
    assert data.shape[0] == 11 and data.shape[1] > 10 * 1024
    assert np.all(np.isfinite(data))
    assert target.meta["liftoff_time_s"] == [0.0] * 4
    assert road_target_warnings(target) == []
    body = [k for k, n in enumerate(target.responses.names) if n.startswith("body_")]
    assert 0.1 < np.max(np.abs(data[body])) < G            # the body's rides: felt, below 1 g
