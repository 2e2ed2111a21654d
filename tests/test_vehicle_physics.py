"""The physics a datasheet leaves out (plant.elements, plant._physics): checked against what does
not come from the kernel.

- every element off gives the samples the toolkit computed before the elements existed, bit for
  bit (a reference recorded by tests/data/make_shipped_bus_samples.py), and an element switched on
  at zero strength is off bit for bit;
- each element, switched on alone, changes the response (none is silently ignored);
- the bending mode's frequency read from a simulated free response agrees with the eigenvalue of
  a linear model assembled here by hand (not plant.linear's Jacobian);
- the energy the road puts in, less the energy stored (kinetic, gravity, springs, tyres, mounts),
  is what the friction elements' force-displacement loops enclose (plus the small viscous loss
  left in the test vehicle); and it never goes negative, for every element alone and for all of
  them, on a random drive;
- a vehicle too heavy for its springs is refused with one line.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from plant import _physics as ph
from plant.equilibrium import EquilibriumError, bus_equilibrium
from plant.on_road import sample_wheel_inputs
from plant.parameters import BusParameters, default_bus, load_bus, pack_bus

DATA = Path(__file__).parent / "data"
ALL = DATA / "vehicle_all_elements.toml"
BUS_TEXT = (Path(__file__).parents[1] / "data" / "vehicles" / "bus_12m.toml").read_text()
H = 2e-4                   # the road kernel's step (s)
FS_SIM = 1.0 / H


def _sections(path: Path) -> dict[str, str]:
    """The optional sections of the all-elements test vehicle, as TOML text by section name."""
    text = path.read_text().split("# ---- every optional element on")[1]
    out: dict[str, str] = {}
    for block in text.split("\n[")[1:]:
        name = block.split("]", 1)[0]
        out[name] = "[" + block.rstrip() + "\n"
    return out


SECTIONS = _sections(ALL)


def vehicle(tmp_path: Path, *sections: str, extra: str = "", base: str = BUS_TEXT) -> BusParameters:
    """The shipped bus with some of the test vehicle's optional sections (and ``extra`` TOML)."""
    path = tmp_path / ("v_" + "_".join(sections or ("base",)) + ".toml")
    path.write_text(base + "\n" + "".join(SECTIONS[s] for s in sections) + extra)
    return load_bus(path)


# ----------------------------------------------------------------------------------------------
# A step-by-step harness around the road kernel: the full state at every step
# ----------------------------------------------------------------------------------------------
def road_states(bus: BusParameters, heights: np.ndarray, fs_in: float, y0: np.ndarray | None = None):
    """Run ``bus`` on wheel inputs ``heights`` (4, n) m sampled at ``fs_in``; returns the state
    before each step (k, 14 + nx), the road channels at each step (k, 23) and the wheel-input
    velocities (k, 4), stepping :func:`plant._physics.run_road` one 0.2 ms step at a time."""
    packed = pack_bus(bus)
    inp = sample_wheel_inputs(np.ascontiguousarray(heights), fs_in, FS_SIM)
    eq = bus_equilibrium(packed, inp.w[:4])
    y = eq.state.copy() if y0 is None else y0.copy()
    defl0 = np.ascontiguousarray(eq.deflection)
    n = inp.n
    states = np.empty((n, y.size))
    rows = np.empty((n, 23))
    out = np.empty((1, 23))
    info = np.zeros(3)
    lift = np.zeros(4)
    for k in range(n):
        states[k] = y
        status = ph.run_road(y, inp.w[8 * k: 8 * k + 12], inp.wd[8 * k: 8 * k + 12], H, packed, defl0, out,
                             info, lift)
        assert status == ph.STATUS_OK
        rows[k] = out[0]
    wd = inp.wd.reshape(-1, 4)[: 2 * n: 2]
    return states, rows, wd, packed


def corner_kinematics(y: np.ndarray, bus) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Suspension extension and its rate, wheel-centre height and velocity per corner, (k, 4) each,
    from states (k, 14 + nx): the paper's Eq 25-26 written again here, with the bending shape."""
    zs, th, phi, zuf, puf, zur, pur = (y[:, j] for j in range(7))
    v = [y[:, 7 + j] for j in range(7)]
    x = np.array([-bus.lf, -bus.lf, bus.lr, bus.lr])
    s = np.array([bus.d_f, -bus.d_f, -bus.d_r, bus.d_r])
    zb = zs[:, None] + x * th[:, None] + s * phi[:, None]
    vb = v[0][:, None] + x * v[1][:, None] + s * v[2][:, None]
    if bus.has_bend:
        q = y[:, ph.N_BUS + bus.x_bend]
        qd = y[:, ph.N_BUS + bus.x_bend + 1]
        zb = zb + bus.par[ph.P_SHAPE] * q[:, None]
        vb = vb + bus.par[ph.P_SHAPE] * qd[:, None]
    zu = np.stack([zuf + bus.b_f * puf, zuf - bus.b_f * puf, zur - bus.b_r * pur, zur + bus.b_r * pur], 1)
    vu = np.stack([v[3] + bus.b_f * v[4], v[3] - bus.b_f * v[4], v[5] - bus.b_r * v[6], v[5] + bus.b_r * v[6]], 1)
    return zb - zu, vb - vu, zu, vu


def spring_energy(c: np.ndarray, x: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Integral from 0 to compression ``c`` (m) of the piecewise-linear spring table (x, f),
    extended with its end slopes (as the kernel reads it): exact for each piece."""
    xs = np.concatenate([[x[0] - 10.0], x, [x[-1] + 10.0]])
    fs = np.concatenate([[f[0] - 10.0 * (f[1] - f[0]) / (x[1] - x[0])], f,
                         [f[-1] + 10.0 * (f[-1] - f[-2]) / (x[-1] - x[-2])]])
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (fs[1:] + fs[:-1]) * np.diff(xs))])

    def primitive(u: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(xs, u) - 1, 0, xs.size - 2)
        du = u - xs[k]
        slope = (fs[k + 1] - fs[k]) / (xs[k + 1] - xs[k])
        return cum[k] + fs[k] * du + 0.5 * slope * du * du

    return primitive(c) - primitive(np.zeros_like(c))


def stored_energy(bus_p: BusParameters, packed, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Kinetic, gravitational and elastic energy (J) of the vehicle in states ``y`` (k, 14 + nx)
    on contact heights ``w`` (k, 4): everything that stores energy in the model, each term from
    its own textbook formula and the vehicle file's numbers."""
    b = packed
    v = y[:, 7:14]
    m = np.array([b.Ms, b.Ip, b.Ir, b.Muf, b.Iuf, b.Mur, b.Iur])
    e = 0.5 * (v * v) @ m + b.g * (b.Ms * y[:, 0] + b.Muf * y[:, 3] + b.Mur * y[:, 5])
    e += 0.5 * b.kar_f * (y[:, 4] - y[:, 2]) ** 2 + 0.5 * b.kar_r * (y[:, 6] - y[:, 2]) ** 2 \
        + 0.5 * b.kap * y[:, 1] ** 2
    defl, _, zu, _ = corner_kinematics(y, b)
    for i, (sc, sf, _, _) in enumerate(bus_p.corner_tables()):
        e += spring_energy(-defl[:, i], sc, sf)
    kt = np.array(bus_p.corner_tyres()[0])
    e += 0.5 * (np.clip(w - zu, 0.0, None) ** 2) @ kt
    xb = ph.N_BUS
    if b.has_mount:
        u = y[:, xb + b.x_mount: xb + b.x_mount + 4]
        e += 0.5 * (u * u) @ b.par[ph.P_MOUNT_K]
    if b.has_dahl:
        f = y[:, xb + b.x_dahl: xb + b.x_dahl + 4]
        e += 0.5 * (f * f) @ (1.0 / b.par[ph.P_DAHL_S])
    if b.has_bend:
        q, qd = y[:, xb + b.x_bend], y[:, xb + b.x_bend + 1]
        e += 0.5 / b.inv_Mq * (qd * qd + b.bend_w2 * q * q)
    if b.has_eng:
        ze, te, zed, ted = (y[:, xb + b.x_eng + j] for j in range(4))
        me, ie = 1.0 / b.inv_Me, 1.0 / b.inv_Ie
        e += 0.5 * me * zed ** 2 + 0.5 * ie * ted ** 2 + b.g * me * ze
        for mnt in range(2):
            a = b.par[ph.P_ENG_A, mnt]
            d = ze + a * te - (y[:, 0] + (b.eng_x + a) * y[:, 1])
            e += 0.5 * b.par[ph.P_ENG_K, mnt] * d * d
    return e


def road_work(rows: np.ndarray, wd: np.ndarray) -> np.ndarray:
    """Work (J) the road does on the tyres up to each step: trapezoid of sum_i F_t,i * dw_i/dt."""
    p = np.sum(rows[:, 4:8] * wd, axis=1)
    return np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * H)])


def random_road(seed: int, seconds: float, rms: float = 0.006, fs: float = 1024.0) -> np.ndarray:
    """Four independent band-limited (0.5-15 Hz) random wheel-input heights (4, n) m, faded in."""
    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    spec = np.fft.rfft(rng.standard_normal((4, n)), axis=1)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    spec[:, (f < 0.5) | (f > 15.0)] = 0.0
    x = np.fft.irfft(spec, n, axis=1)
    x *= rms / x.std(axis=1, keepdims=True)
    fade = np.clip(np.arange(n) / (0.3 * fs), 0.0, 1.0) ** 2
    return x * fade


# ----------------------------------------------------------------------------------------------
# Off is off
# ----------------------------------------------------------------------------------------------
def test_the_shipped_bus_gives_the_samples_of_before_the_elements_bit_for_bit():
    sys.path.insert(0, str(DATA))
    try:
        import make_shipped_bus_samples as ref
    finally:
        sys.path.remove(str(DATA))
    recorded = json.loads((DATA / "shipped_bus_samples.json").read_text())
    now = {k: ref.digest(v) for k, v in ref.samples().items()}
    assert now == recorded["sha256"], (
        f"the shipped bus's samples differ from those of commit {recorded['commit']} "
        "(the kernel before the vehicle elements)")


def _road_samples(bus: BusParameters, seconds: float = 0.4) -> np.ndarray:
    from plant.on_road import simulate_road
    from plant.road import paper_road, parse_speed, wheel_inputs

    wi = wheel_inputs(paper_road(), parse_speed("55mph"), 6.0, fs=1024.0)
    return simulate_road(wi.data[:, : int(seconds * 1024)], fs=wi.fs, bus=bus).outputs.data


def test_elements_at_zero_strength_are_off_bit_for_bit(tmp_path):
    """Sections that are on but change nothing: the axle's own tables per corner, the axle's tyres,
    zero seal friction, blow-off beyond any force, an empty payload."""
    import tomllib

    raw = tomllib.loads(BUS_TEXT)
    sp, dm, ty = raw["air_spring_front"], raw["damper_rear"], raw["tyre"]

    def arr(v):
        return "[" + ", ".join(repr(float(x)) for x in v["value"]) + "]"
    kf, kr = ty["front_stiffness"]["value"], ty["rear_stiffness"]["value"]
    cf, cr = ty["front_damping"]["value"], ty["rear_damping"]["value"]
    extra = f"""
[air_spring_FL]
compression = {{ value = {arr(sp['compression'])}, unit = "m", source = "test" }}
force = {{ value = {arr(sp['force'])}, unit = "N", source = "test" }}
[damper_RR]
velocity = {{ value = {arr(dm['velocity'])}, unit = "m/s", source = "test" }}
force = {{ value = {arr(dm['force'])}, unit = "N", source = "test" }}
[tyre_corners]
stiffness = {{ value = [{kf}, {kf}, {kr}, {kr}], unit = "N/m", source = "test" }}
damping = {{ value = [{cf}, {cf}, {cr}, {cr}], unit = "N*s/m", source = "test" }}
[damper_friction]
force = {{ value = [0.0, 0.0, 0.0, 0.0], unit = "N", source = "test" }}
smoothing_velocity = {{ value = 0.01, unit = "m/s", source = "test" }}
[damper_blowoff]
rebound_force = {{ value = [1e12, 1e12, 1e12, 1e12], unit = "N", source = "test" }}
compression_force = {{ value = [1e12, 1e12, 1e12, 1e12], unit = "N", source = "test" }}
slope_ratio = {{ value = 0.5, unit = "", source = "test" }}
[payload]
mass = {{ value = 0.0, unit = "kg", source = "test" }}
position = {{ value = 1.0, unit = "m", source = "test" }}
pitch_inertia = {{ value = 0.0, unit = "kg*m^2", source = "test" }}
roll_inertia = {{ value = 0.0, unit = "kg*m^2", source = "test" }}
"""
    zero = vehicle(tmp_path, extra=extra)
    assert zero.elements.any
    assert np.array_equal(_road_samples(zero), _road_samples(default_bus()))


@pytest.mark.parametrize("section", sorted(SECTIONS))
def test_each_element_alone_changes_the_response(tmp_path, section):
    if section == "damper_blowoff":      # valves the first 0.6 s of the road opens
        one = vehicle(tmp_path, extra=SECTIONS[section].replace("6000.0, 6000.0, 8000.0, 8000.0", "300.0, 300.0, 400.0, 400.0")
                      .replace("3000.0, 3000.0, 4000.0, 4000.0", "200.0, 200.0, 300.0, 300.0"))
    else:
        one = vehicle(tmp_path, section)
    a, b = _road_samples(one, 0.6), _road_samples(default_bus(), 0.6)
    body = slice(12, 16)                 # body accelerations at the corners (m/s^2)
    assert np.max(np.abs(a[body] - b[body])) > 1e-3 * np.max(np.abs(b[body])), section


# ----------------------------------------------------------------------------------------------
# The bending mode
# ----------------------------------------------------------------------------------------------
def _hand_linear_model(bus_p: BusParameters, packed, eq) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M, C, K (8 x 8) of the bus with its bending mode about the static equilibrium ``eq``,
    coordinates (z_s, theta, phi, z_uf, phi_uf, z_ur, phi_ur, q), assembled by hand from the
    vehicle file: springs by their tangent at the static compression, dampers by their mean
    slope about zero, tyres and anti-roll bars as they are."""
    b = packed
    shape = np.array(bus_p.elements.bending.shape)
    x = np.array([-b.lf, -b.lf, b.lr, b.lr])
    s = np.array([b.d_f, -b.d_f, -b.d_r, b.d_r])
    B = np.zeros((4, 8))
    U = np.zeros((4, 8))
    for i in range(4):
        B[i, :3] = (1.0, x[i], s[i])
        B[i, 7] = shape[i]
    U[0, 3:5] = U[1, 3:5] = 1.0, 0.0
    U[0, 4], U[1, 4] = b.b_f, -b.b_f
    U[2, 5], U[3, 5] = 1.0, 1.0
    U[2, 6], U[3, 6] = -b.b_r, b.b_r
    ks, cs = [], []
    for i, (sc, sf, dv, df) in enumerate(bus_p.corner_tables()):
        c0 = -eq.deflection[i]
        ks.append((np.interp(c0 + 1e-5, sc, sf) - np.interp(c0 - 1e-5, sc, sf)) / 2e-5)
        cs.append((np.interp(1e-4, dv, df) - np.interp(-1e-4, dv, df)) / 2e-4)
    kt, ct = (np.array(t) for t in bus_p.corner_tyres())
    R = B - U
    K = R.T @ np.diag(ks) @ R + U.T @ np.diag(kt) @ U
    C = R.T @ np.diag(cs) @ R + U.T @ np.diag(ct) @ U
    for arr_, kf, kr, kp in ((K, b.kar_f, b.kar_r, b.kap), (C, b.car_f, b.car_r, b.cap)):
        for k_, j in ((kf, 4), (kr, 6)):           # anti-roll: k (phi_u - phi)^2 / 2
            g = np.zeros(8)
            g[j], g[2] = 1.0, -1.0
            arr_ += k_ * np.outer(g, g)
        arr_[1, 1] += kp
    mode = bus_p.elements.bending
    K[7, 7] += mode.modal_mass * (2 * math.pi * mode.frequency) ** 2
    C[7, 7] += 2 * mode.damping_ratio * mode.modal_mass * 2 * math.pi * mode.frequency
    M = np.diag([b.Ms, b.Ip, b.Ir, b.Muf, b.Iuf, b.Mur, b.Iur, mode.modal_mass])
    return M, C, K


def test_the_bending_frequency_read_from_a_free_response_is_the_analytic_one(tmp_path):
    bus_p = vehicle(tmp_path, "bending_mode")
    packed = pack_bus(bus_p)
    eq = bus_equilibrium(packed)
    M, C, K = _hand_linear_model(bus_p, packed, eq)
    n = 8
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    lam, vec = np.linalg.eig(A)
    energy = np.abs(vec[:n]) ** 2 * np.diag(M)[:, None]
    k = max((j for j in range(2 * n) if lam[j].imag > 0), key=lambda j: energy[7, j] / energy[:, j].sum())
    f_analytic = lam[k].imag / (2 * math.pi)
    # free response: the body released 2 mm out of its bent static shape, on a flat road
    y0 = eq.state.copy()
    y0[ph.N_BUS + packed.x_bend] += 2e-3
    states, _, _, _ = road_states(bus_p, np.zeros((4, 4 * 1024)), 1024.0, y0=y0)
    q = states[:, ph.N_BUS + packed.x_bend] - eq.elements[packed.x_bend]
    win = np.hanning(q.size)
    nfft = 16 * q.size
    spec = np.abs(np.fft.rfft(q * win, nfft))
    f = np.fft.rfftfreq(nfft, H)
    band = (f > 0.7 * f_analytic) & (f < 1.3 * f_analytic)
    f_read = f[band][np.argmax(spec[band])]
    # coupled to the suspension the mode moves off its free-free 8 Hz; the simulated body
    # rings where the hand-built model says
    assert abs(f_analytic - 8.0) > 0.05
    assert abs(f_read - f_analytic) < 0.01 * f_analytic, (f_read, f_analytic)


# ----------------------------------------------------------------------------------------------
# Energy
# ----------------------------------------------------------------------------------------------
LOSSLESS = "".join(f"""
[damper_{c}]
velocity = {{ value = [-1.0, 0.0, 1.0], unit = "m/s", source = "test: almost no damping" }}
force = {{ value = [-20.0, 0.0, 20.0], unit = "N", source = "test" }}""" for c in ("FL", "FR", "RR", "RL")) + """
[tyre_corners]
stiffness = { value = [9.0e5, 9.0e5, 1.8e6, 1.8e6], unit = "N/m", source = "test" }
damping = { value = [0.0, 0.0, 0.0, 0.0], unit = "N*s/m", source = "test: no tyre loss" }
"""


def _lossless_base() -> str:
    """The shipped bus with no roll or pitch damping (its other losses are set per test)."""
    text = BUS_TEXT
    for key in ("roll_damping_front", "roll_damping_rear", "pitch_damping"):
        head, rest = text.split(key + " = { value = ", 1)
        text = head + key + " = { value = 0.0" + rest[rest.index(","):]
    return text


@pytest.mark.parametrize("element", ["damper_friction", "interleaf_friction"])
def test_friction_dissipates_what_its_force_displacement_loop_encloses(tmp_path, element):
    """A vehicle whose only losses are the friction element and 20 N*s/m dampers, on a 1.5 Hz
    sinusoidal road: the energy balance (road work less stored energy) over whole cycles equals
    the area of the friction's force-displacement loops at the four corners plus the dampers'."""
    extra = SECTIONS[element].replace("[1.0e6, 1.0e6, 1.5e6, 1.5e6]", "[3.0e5, 3.0e5, 4.5e5, 4.5e5]")
    text = _lossless_base() + LOSSLESS + extra
    path = tmp_path / "friction.toml"
    path.write_text(text)
    bus_p = load_bus(path)
    fs_in, f0, cycles = 1024.0, 1.5, 6
    t = np.arange(int(cycles / f0 * fs_in) + 1) / fs_in
    phase = np.array([0.0, 0.7, 1.9, 3.1])[:, None]
    heights = 0.015 * np.sin(2 * math.pi * f0 * t[None, :] + phase) * np.clip(t / 1.0, 0, 1) ** 2
    states, rows, wd, packed = road_states(bus_p, heights, fs_in)
    w = rows[:, :4]
    defl, defld, _, _ = corner_kinematics(states, packed)
    if element == "damper_friction":
        u = defld * packed.inv_v_fric
        force = packed.par[ph.P_FRIC] * u / np.sqrt(1.0 + u * u)
    else:
        force = states[:, ph.N_BUS + packed.x_dahl: ph.N_BUS + packed.x_dahl + 4]
    damper = 20.0 * defld
    # over the last three cycles (steady state): loop areas, by the trapezoid over the closed path
    per = int(round(FS_SIM / f0))
    a, b = states.shape[0] - 1 - 3 * per, states.shape[0] - 1
    sl = slice(a, b + 1)
    loops = sum(np.trapezoid(force[sl, i], defl[sl, i]) for i in range(4))
    viscous = sum(np.trapezoid(damper[sl, i], defl[sl, i]) for i in range(4))
    e = stored_energy(bus_p, packed, states, w)
    work = road_work(rows, wd)
    dissipated = (work[b] - work[a]) - (e[b] - e[a])
    assert loops > 10.0 * viscous > 0            # the friction's loss dominates the balance
    assert abs(dissipated - (loops + viscous)) < 0.01 * (loops + viscous), (dissipated, loops, viscous)


def dissipated_power(packed, states: np.ndarray, rows: np.ndarray, wd: np.ndarray) -> np.ndarray:
    """Power (W) each lossy part of the model takes out, summed, at every step, from the
    constitutive laws of docs/vehicles.md: dampers (their curve with valves and seal friction, or
    through a top mount ``F * D^-1(F)``), interleaf friction ``|v| F^2 / F_s``, tyres
    ``(F_t - k_t c) dc/dt``, the anti-roll and pitch dampers, the modal damping, the engine mounts'
    dampers.  Each term is >= 0 by its law; the test sums them."""
    b = packed
    xb = ph.N_BUS
    defl, v, zu, vu = corner_kinematics(states, b)
    p = np.zeros(states.shape[0])
    grid = np.linspace(-3.0, 3.0, 60001)
    for i in range(4):
        curve = ph.damper_curve(b, i, grid)
        if b.has_mount:
            f = b.par[ph.P_MOUNT_K, i] * states[:, xb + b.x_mount + i]
            p += f * np.interp(f, curve, grid)
        else:
            p += np.interp(v[:, i], grid, curve) * v[:, i]
        if b.has_dahl:
            fr = states[:, xb + b.x_dahl + i]
            p += np.abs(v[:, i]) * fr * fr / b.par[ph.P_DAHL_F, i]
        c, cd = rows[:, i] - zu[:, i], wd[:, i] - vu[:, i]
        p += np.where(c > 0, (rows[:, 4 + i] - b.par[ph.P_KT, i] * c) * cd, 0.0)
    yd = states[:, 7:14]
    p += b.car_f * (yd[:, 4] - yd[:, 2]) ** 2 + b.car_r * (yd[:, 6] - yd[:, 2]) ** 2 + b.cap * yd[:, 1] ** 2
    if b.has_bend:
        p += b.bend_2zw / b.inv_Mq * states[:, xb + b.x_bend + 1] ** 2
    if b.has_eng:
        e = xb + b.x_eng
        for m in range(2):
            a = b.par[ph.P_ENG_A, m]
            dd = states[:, e + 2] + a * states[:, e + 3] - (yd[:, 0] + (b.eng_x + a) * yd[:, 1])
            p += b.par[ph.P_ENG_C, m] * dd * dd
    return p


@pytest.mark.parametrize("sections", [(s,) for s in sorted(SECTIONS)] + [tuple(sorted(SECTIONS))],
                         ids=lambda s: s[0] if len(s) == 1 else "all")
def test_no_element_creates_energy_on_a_random_drive(tmp_path, sections):
    """The energy balance closes: the road's work less the stored energy is what the lossy parts
    take out by their own laws (each >= 0), within 1 %, at every instant of a random drive; so no
    element is a source of energy (a sign or a coupling wrong would open the balance)."""
    bus_p = vehicle(tmp_path, *sections)
    heights = random_road(11, 2.0, rms=0.003)
    states, rows, wd, packed = road_states(bus_p, heights, 1024.0)
    assert np.all(rows[:, 4:8] > 0)              # the tyres stay on the road (no lift-off kink)
    e = stored_energy(bus_p, packed, states, rows[:, :4])
    net = road_work(rows, wd) - (e - e[0])       # energy the vehicle has dissipated so far (J)
    loss = dissipated_power(packed, states, rows, wd)
    assert np.min(loss) > -1e-6 * np.max(loss)
    lost = np.concatenate([[0.0], np.cumsum(0.5 * (loss[1:] + loss[:-1]) * H)])
    assert lost[-1] > 0.05 * np.max(np.abs(e - e[0]))
    assert np.max(np.abs(net - lost)) < 0.01 * lost[-1], (np.max(np.abs(net - lost)), lost[-1])


# ----------------------------------------------------------------------------------------------
# Static equilibrium
# ----------------------------------------------------------------------------------------------
def test_the_tyres_carry_the_whole_vehicle_with_every_element_on():
    bus_p = load_bus(ALL)
    eq = bus_equilibrium(pack_bus(bus_p))
    assert eq.tyre_loads.sum() == pytest.approx(bus_p.total_mass * 9.81, rel=1e-9)
    assert bus_p.total_mass == pytest.approx(13000 + 2000 + 1200 + 700 + 1200)


def test_a_vehicle_too_heavy_for_its_springs_is_refused_with_one_line(tmp_path):
    text = BUS_TEXT.replace("mass = { value = 13000.0,", "mass = { value = 60000.0,", 1)
    path = tmp_path / "heavy.toml"
    path.write_text(text)
    with pytest.raises(EquilibriumError) as info:
        bus_equilibrium(pack_bus(load_bus(path)), where=f"{path}: ")
    msg = str(info.value)
    assert "\n" not in msg and "too heavy for its springs" in msg and "heavy.toml" in msg


def test_a_top_mount_too_stiff_for_its_damper_is_refused_with_one_line(tmp_path):
    from plant.parameters import ParameterError

    extra = SECTIONS["top_mount"].replace("[1.0e6, 1.0e6, 1.5e6, 1.5e6]", "[1.0e9, 1.0e6, 1.5e6, 1.5e6]")
    with pytest.raises(ParameterError, match=r"^[^\n]*\[top_mount\] stiffness 1e\+09 N/m at corner FL"):
        pack_bus(vehicle(tmp_path, extra=extra))


def test_the_rig_carries_every_element_like_the_reference_integrator():
    """The compiled rig kernel (fixed 0.2 ms step) against solve_ivp on the all-elements vehicle."""
    from innerloop import NLC, Rig, step_reference
    from innerloop.reference import simulate_reference

    rig = Rig(NLC.paper_road(), bus=load_bus(ALL))
    ref = step_reference(int(0.12 * rig.fs), rig.fs, 3, t0=0.06, T=0.02, amplitude=0.02)
    fast = rig.simulate(reference=ref).outputs
    slow = simulate_reference(rig, ref).outputs
    # as tests/test_kernel.py for the paper's bus: plates to 0.05 um on a 20 mm step
    assert np.abs(fast.data[:4] - slow.data[:4]).max() < 5e-8
    body = slice(28, 32)                 # body accelerations at the corners
    rng = np.ptp(slow.data[body])
    assert np.abs(fast.data[body] - slow.data[body]).max() < 2e-3 * rng


def test_the_quarter_buses_take_a_vehicle_with_elements():
    from innerloop import NLC
    from innerloop.quarter import QuarterRig

    bus_p = load_bus(ALL)
    rigid = bus_p.rigid()
    assert rigid.elements.engine is None and rigid.elements.top_mount is None
    assert rigid.total_mass == pytest.approx(bus_p.total_mass)
    y, i0 = QuarterRig(NLC.paper_road(), bus=bus_p).equilibrium()
    assert np.all(np.isfinite(y)) and np.all(np.isfinite(i0))


def test_payload_folds_into_the_body_by_the_parallel_axis_theorem():
    base, full = default_bus(), load_bus(ALL)
    p = full.elements.payload
    m = base.sprung_mass + p.mass
    xc = p.mass * p.position / m
    assert full.sprung_mass == pytest.approx(m)
    assert full.lf - base.lf == pytest.approx(xc) and base.lr - full.lr == pytest.approx(xc)
    assert full.pitch_inertia == pytest.approx(
        base.pitch_inertia + base.sprung_mass * xc ** 2 + p.pitch_inertia + p.mass * (p.position - xc) ** 2)
    # the engine keeps its place on the body: its position is now counted from the new centre
    assert full.elements.engine.position == pytest.approx(3.0 - xc)


def test_replace_keeps_the_elements():
    full = load_bus(ALL)
    assert replace(full, name="x").elements == full.elements
    assert hashlib.sha256(ALL.read_bytes()).hexdigest() == full.source_hash


def test_rpc_road_on_a_vehicle_too_heavy_for_its_springs_says_so_in_one_line(tmp_path):
    sys.path.insert(0, str(Path(__file__).parent))
    try:
        from cli_checks import assert_one_line, run_in, snapshot
    finally:
        sys.path.remove(str(Path(__file__).parent))
    (tmp_path / "heavy.toml").write_text(BUS_TEXT.replace("mass = { value = 13000.0,", "mass = { value = 60000.0,", 1))
    (tmp_path / "t.h5").write_bytes(b"an earlier target")
    before = snapshot(tmp_path)
    res = run_in(["road", "--vehicle", "heavy.toml", "--length", "50m", "-o", "t.h5", "--force"], tmp_path)
    assert_one_line(res, 1, "heavy.toml", "no static equilibrium", "too heavy for its springs")
    assert snapshot(tmp_path) == before
