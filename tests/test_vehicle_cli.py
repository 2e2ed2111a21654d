"""``rpc vehicle list|show|variant|datasheet`` (issue 24 points 3-4; plant.variants).

The ranges checked are the issue's numbers, written here as literals (not read from
plant.variants, so that a wrong constant there fails): scale errors +-25 %, left/right asymmetry
|L - R| <= 30 % of their mean, bump : rebound 1 : 1.5 to 1 : 4, damper friction <= 10 % of the
damper force at 0.1 m/s, a bending mode at 6-15 Hz, a payload of 0-100 % of the rated one.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from plant.elements import OPTIONAL_SECTIONS
from plant.equilibrium import bus_equilibrium
from plant.parameters import _BUS_SPEC, file_hash, load_bus, pack_bus
from plant.variants import draw_datasheet, draw_variant, rated_payload, static_axle_loads
from plant.vehicles import library_names, vehicle_path
from rpc.cli import main
from cli_checks import assert_one_line

RUNNER = CliRunner()
SEEDS = range(50)
BUS = "bus_12m"


def _rpc(*args):
    return RUNNER.invoke(main, [str(a) for a in args])


def _written(tmp_path: Path, text: str, name: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def variants(tmp_path_factory):
    """(seed, file, loaded, raw TOML, drawn numbers) of the bus's variants for SEEDS."""
    d = tmp_path_factory.mktemp("variants")
    out = []
    for seed in SEEDS:
        v = draw_variant(BUS, seed)
        p = _written(d, v.text, f"v{seed}.toml")
        out.append((seed, p, load_bus(p), tomllib.loads(p.read_text()), v.draws))
    return out


def _rate(c, f):
    """Rate at ride height (N/m): the slope over the breakpoints either side of 0."""
    i = int(np.flatnonzero(c == 0.0)[0])
    return (f[i + 1] - f[i - 1]) / (c[i + 1] - c[i - 1])


def _asym(left: float, right: float) -> float:
    return abs(left - right) / ((left + right) / 2)


# --------------------------------------------------------------------------------------------
# list, show
# --------------------------------------------------------------------------------------------
def test_list_prints_names_with_titles_and_json_the_names():
    res = _rpc("vehicle", "list")
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert len(lines) == len(library_names())
    bus_line = next(ln for ln in lines if ln.startswith(BUS + " "))
    assert load_bus(vehicle_path(BUS)).name in bus_line and "no optional elements" in bus_line
    res = _rpc("vehicle", "list", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout) == library_names()


def test_show_text_and_json(tmp_path):
    res = _rpc("vehicle", "show", BUS)
    assert res.exit_code == 0, res.output
    text = res.stdout
    for word in ("masses: total 14900 kg", "static axle loads: 5900 / 9000 kg", file_hash(vehicle_path(BUS)),
                 "FL", "RL", "elements: none", "modes on fixed ground", "bounce"):
        assert word in text, text
    res = _rpc("vehicle", "show", BUS, "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["vehicle"]["name"] == BUS and d["vehicle"]["sha256"] == file_hash(vehicle_path(BUS))
    assert d["masses_kg"]["total"] == pytest.approx(14900.0)
    assert d["masses_kg"]["axle_load_front"] + d["masses_kg"]["axle_load_rear"] == pytest.approx(14900.0)
    assert [c["corner"] for c in d["corners"]] == ["FL", "FR", "RR", "RL"]
    assert d["corners"][0]["spring"]["force_N"][0] == 13315
    assert d["elements"] == [] and np.allclose(d["static"]["deflection_m"], 0.0, atol=1e-6)
    bounce = next(m for m in d["modes"] if m["name"] == "bounce")
    assert 1.0 < bounce["freq_hz"] < 2.0
    # the static tyre loads of the equilibrium agree with the weighbridge's statics
    wf, wr = static_axle_loads(load_bus(vehicle_path(BUS)))
    ft = d["static"]["tyre_load_N"]
    assert (ft[0] + ft[1]) / 9.81 == pytest.approx(wf, rel=1e-6)
    assert (ft[2] + ft[3]) / 9.81 == pytest.approx(wr, rel=1e-6)
    # a variant file: its elements on, its record
    v = _written(tmp_path, draw_variant(BUS, 2).text, "v.toml")
    res = _rpc("vehicle", "show", v, "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["vehicle"]["sha256"] == file_hash(v)
    assert any("bending mode" in e for e in d["elements"]) and any("payload" in e for e in d["elements"])
    assert np.max(np.abs(d["static"]["deflection_m"])) < 1e-5        # levelled, with every element on
    names = [m["name"] for m in d["modes"]]
    assert "bending" in names and {"bounce", "pitch", "roll"} <= set(names), names
    assert [m["name"] for m in d["modes_friction_off"]].count("bending") >= 1
    res = _rpc("vehicle", "show", v)
    assert res.exit_code == 0 and "damper friction" in res.stdout, res.output
    assert "(friction stuck)" in res.stdout and "with the friction sliding" in res.stdout, res.stdout


@pytest.mark.parametrize("name, extra", [("car_midsize", {"engine_bounce", "engine_pitch"}),
                                         ("coach_soft", {"bending"})])
def test_show_lists_the_elements_modes(name, extra):
    """The full model's modes (plant.linear.bus_modes names the engine's and the bending mode's)
    and its static deflections (the library's tables are levelled at its loads: within 0.1 mm)."""
    res = _rpc("vehicle", "show", name, "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    names = {m["name"] for m in d["modes"]}
    assert extra <= names and {"bounce", "pitch", "roll"} <= names, names
    assert np.max(np.abs(d["static"]["deflection_m"])) < 1e-4
    text = _rpc("vehicle", "show", name).stdout
    for n in extra:
        assert f" {n} " in text, text


# --------------------------------------------------------------------------------------------
# variant
# --------------------------------------------------------------------------------------------
def test_variant_is_reproducible_by_seed_and_differs_across_seeds(tmp_path):
    files = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        res = _rpc("vehicle", "variant", BUS, "--seed", seed, "-o", tmp_path / f"{name}.toml")
        assert res.exit_code == 0, res.output
        files[name] = (tmp_path / f"{name}.toml").read_bytes()
    assert files["a"] == files["b"]
    assert files["a"] != files["c"]
    raw = tomllib.loads(files["a"].decode())
    assert raw["meta"]["base"] == BUS and raw["meta"]["seed"] == 3
    assert raw["meta"]["base_sha256"] == file_hash(vehicle_path(BUS))
    # the header lists every change; every value says where it comes from
    head = [ln for ln in files["a"].decode().splitlines() if ln.startswith("#")]
    assert any("[sprung] mass x" in ln for ln in head) and any("[payload]" in ln for ln in head)
    for sec, table in raw.items():
        if sec != "meta":
            for key, entry in table.items():
                assert set(entry) == {"value", "unit", "source"} and entry["source"].strip(), (sec, key)


def test_every_drawn_value_is_inside_its_range(variants):
    base = load_bus(vehicle_path(BUS))
    base_raw = tomllib.loads(vehicle_path(BUS).read_text())
    rated, _ = rated_payload(base_raw, base_raw["sprung"]["mass"]["value"])
    seen = {"progressive": 0, "digressive": 0, "blowoff": 0}
    for seed, path, bus, raw, draws in variants:
        el = bus.elements
        for sec, key in (("sprung", "mass"), ("sprung", "pitch_inertia"), ("sprung", "roll_inertia"),
                         ("unsprung", "front_mass"), ("unsprung", "rear_mass"), ("tyre", "front_stiffness"),
                         ("tyre", "rear_damping"), ("auxiliary", "roll_stiffness_rear")):
            f = raw[sec][key]["value"] / base_raw[sec][key]["value"]
            assert 0.75 <= f <= 1.25, (seed, sec, key, f)
        corners = bus.corner_tables()
        kt, _ = bus.corner_tyres()
        fric = el.damper_friction
        for (left, right) in ((0, 1), (3, 2)):
            rates = [_rate(corners[i][0], corners[i][1]) for i in (left, right)]
            f01 = [np.interp(0.1, corners[i][2], corners[i][3]) for i in (left, right)]
            assert _asym(*rates) <= 0.30 + 1e-6, (seed, rates)
            assert _asym(*f01) <= 0.30 + 1e-6, (seed, f01)
            assert _asym(kt[left], kt[right]) <= 0.30 + 1e-6, (seed, kt)
        axle_rate = _rate(base.spring_c_front, base.spring_f_front)
        assert 0.75 <= _rate(bus.spring_c_front, bus.spring_f_front) / axle_rate <= 1.25
        for i, (sc, sf, dv, df) in enumerate(corners):
            assert np.all(np.diff(sf) > 0) and np.all(np.diff(df) > 0), (seed, i)
            nz = dv != 0
            assert np.all(df[nz] * dv[nz] > 0), (seed, i)                     # dissipating
            pos = dv[dv > 0]
            ratio = np.interp(pos, dv, df) / -np.interp(-pos, dv, df)
            assert np.all((ratio >= 1.5 - 1e-4) & (ratio <= 4.0 + 1e-4)), (seed, i, ratio)
            ref = (np.interp(0.1, dv, df) - np.interp(-0.1, dv, df)) / 2
            assert 0.0 <= fric[i] <= 0.10 * ref * (1 + 1e-5), (seed, i, fric[i], ref)
        assert 0.001 <= el.friction_velocity <= 0.05
        assert 6.0 <= el.bending.frequency <= 15.0, seed
        assert 0.0 <= raw["payload"]["mass"]["value"] <= rated * (1 + 1e-6), seed
        v = raw["damper_FL"]["velocity"]["value"]
        ratio = np.diff(np.interp([0.0, 0.3, 1.0], v, raw["damper_FL"]["force"]["value"]))
        seen["progressive" if ratio[1] / 0.7 > ratio[0] / 0.3 else "digressive"] += 1
        seen["blowoff"] += el.blowoff is not None
    # both shapes and blow-off on and off occur over the seeds
    assert seen["progressive"] > 5 and seen["digressive"] > 5, seen
    assert 5 < seen["blowoff"] < 45, seen


def test_every_variant_sits_at_its_design_ride_height(variants):
    """Levelled as levelling valves set air springs: at the variant's static equilibrium (the
    kernel's, every element on: per-corner springs and tyres, anti-roll bars, bending mode) no
    corner's suspension deflection exceeds 0.01 mm (plant.variants.LEVEL_TOLERANCE), the springs
    carrying the whole sprung weight at ride height, left and right apart.  The moment balance the
    springs are first given (left = right) leaves millimetres (4.7 mm at worst over the 50 seeds)."""
    first = 0.0
    for seed, path, bus, raw, draws in variants:
        deflection = bus_equilibrium(pack_bus(bus)).deflection[:4]
        assert np.max(np.abs(deflection)) < 1e-5, (seed, deflection)
        loads = [np.interp(0.0, c, f) for c, f, _, _ in bus.corner_tables()]
        wf, wr = static_axle_loads(bus)
        # (the springs' rates of 100-300 kN/m times deflections below 0.01 mm: a few N of ~150 kN)
        assert sum(loads) == pytest.approx((wf + wr - bus.front_mass - bus.rear_mass) * 9.81, rel=1e-4), seed
        assert "springs levelled by the kernel's static equilibrium" in path.read_text(), seed
        first = max(first, max(abs(x) for x in draws["levelling"]["first_deflection_mm"]))
    assert first > 1.0, first


def test_a_base_with_its_own_elements_and_rated_payload(tmp_path):
    """A base with an engine, leaf-spring friction, a bending mode and a [meta] rated_payload:
    the payload is drawn against the rated payload, the base's bending shape is kept, the engine
    scaled; the variant loads and packs, and its datasheet weighs the engine with the body."""
    text = vehicle_path(BUS).read_text().replace(
        "[meta]\n", "[meta]\nrated_payload = 2000.0\n", 1) + """
[engine]
mass = { value = 900.0, unit = "kg", source = "test" }
pitch_inertia = { value = 300.0, unit = "kg*m^2", source = "test" }
position = { value = 3.0, unit = "m", source = "test" }
mount_offsets = { value = [-0.4, 0.4], unit = "m", source = "test" }
mount_stiffness = { value = [1.0e6, 1.0e6], unit = "N/m", source = "test" }
mount_damping = { value = [2000.0, 2000.0], unit = "N*s/m", source = "test" }

[interleaf_friction]
force = { value = [500.0, 500.0, 800.0, 800.0], unit = "N", source = "test" }
stiffness = { value = [2.0e6, 2.0e6, 3.0e6, 3.0e6], unit = "N/m", source = "test" }

[bending_mode]
frequency = { value = 9.0, unit = "Hz", source = "test" }
damping_ratio = { value = 0.02, unit = "", source = "test" }
modal_mass = { value = 3000.0, unit = "kg", source = "test" }
shape = { value = [1.0, 1.0, -0.5, -0.5], unit = "", source = "test" }
"""
    base_file = _written(tmp_path, text, "base.toml")
    for seed in range(10):
        v = draw_variant(base_file, seed)
        p = _written(tmp_path, v.text, f"v{seed}.toml")
        bus = load_bus(p)
        pack_bus(bus)
        raw = tomllib.loads(p.read_text())
        assert 0.0 <= raw["payload"]["mass"]["value"] <= 2000.0
        assert raw["meta"]["rated_payload"] == 2000.0
        assert bus.elements.bending.shape == (1.0, 1.0, -0.5, -0.5)
        assert 0.75 * 900 <= bus.elements.engine.mass <= 1.25 * 900
        assert 0.75 * 500 <= bus.elements.interleaf[0][0] <= 1.25 * 500
        # levelled with the engine on its mounts and the bending mode: at ride height at rest, the
        # springs carrying body, payload and engine
        assert np.max(np.abs(bus_equilibrium(pack_bus(bus)).deflection[:4])) < 1e-5, seed
        wf, wr = static_axle_loads(bus)
        loads = [np.interp(0.0, c, f) for c, f, _, _ in bus.corner_tables()]
        assert sum(loads) == pytest.approx((wf + wr - bus.front_mass - bus.rear_mass) * 9.81, rel=1e-4)
        ds = load_bus(_written(tmp_path, draw_datasheet(p, seed).text, f"d{seed}.toml"))
        assert not ds.elements.any
        assert ds.total_mass == pytest.approx(bus.total_mass, rel=0.01)


@pytest.mark.parametrize("name", [n for n in library_names() if n != BUS])
def test_variants_of_every_library_vehicle_load_levelled(tmp_path, name):
    """Each library base's elements (top mounts, engine, leaf springs, bending mode, payload):
    its variants load, pack and sit at their design ride height."""
    for seed in range(5):
        bus = load_bus(_written(tmp_path, draw_variant(name, seed).text, f"v{seed}.toml"))
        assert np.max(np.abs(bus_equilibrium(pack_bus(bus)).deflection[:4])) < 1e-5, (name, seed)


@pytest.mark.parametrize("seed", [5, 27])
def test_a_base_with_top_mounts_gives_variants_the_kernel_can_pack(tmp_path, seed):
    """The car's top mounts in series with a drawn digressive, blow-off damper: the kernel needs
    each mount's time constant (flattest damper slope over mount stiffness) >= 0.2 ms, which the
    drawn blow-off slope ratio (0.181 for seed 5, 0.442 for 27) broke ('the drawn vehicle does not
    load', 16 of 50 seeds).  The ratio is raised to what the mounts allow, the mounts kept."""
    base_raw = tomllib.loads(vehicle_path("car_midsize").read_text())
    out = tmp_path / "car.toml"
    res = _rpc("vehicle", "variant", "car_midsize", "--seed", seed, "-o", out, "--json")
    assert res.exit_code == 0, res.output
    draws = json.loads(res.stdout)["draws"]
    bus = load_bus(out)
    packed = pack_bus(bus)                                   # refuses a mount too stiff for its damper
    raw = tomllib.loads(out.read_text())
    bo = draws["blowoff"]
    assert raw["damper_blowoff"]["slope_ratio"]["value"] == bo["slope_ratio"]
    assert 0.1 <= bo["slope_ratio_drawn"] <= 0.5 and bo["slope_ratio_drawn"] < bo["slope_ratio"] <= 1.0, bo
    assert "raised" in raw["damper_blowoff"]["slope_ratio"]["source"]
    k = np.array(raw["top_mount"]["stiffness"]["value"]) / np.array(base_raw["top_mount"]["stiffness"]["value"])
    assert np.all((0.75 <= k) & (k <= 1.25)) and np.allclose(k, k[0]), k
    assert np.max(np.abs(bus_equilibrium(packed).deflection[:4])) < 1e-5


# --------------------------------------------------------------------------------------------
# datasheet
# --------------------------------------------------------------------------------------------
def test_datasheets_are_plain_symmetric_weighed_and_load_as_a_specimen(variants, tmp_path):
    from rpc.iteration.models.physical import bus_with_scales, fitted_names, load_specimen

    base = load_bus(vehicle_path(BUS))
    worst = {"sprung": 0.0, "lf": 0.0}
    for seed, path, truth, _, _ in variants[:20]:
        p = _written(tmp_path, draw_datasheet(path, seed).text, f"d{seed}.toml")
        raw = tomllib.loads(p.read_text())
        assert set(raw) - {"meta"} == set(_BUS_SPEC), sorted(raw)          # no optional section
        assert not set(raw) & set(OPTIONAL_SECTIONS)
        assert raw["meta"]["base"] == BUS
        ds = load_specimen(str(p))
        assert not ds.elements.any
        # weighed: total, axle loads, sprung mass and centre of gravity right within the weighing
        m_rigid = truth.total_mass - truth.front_mass - truth.rear_mass
        assert ds.total_mass == pytest.approx(truth.total_mass, rel=0.01)
        for w_ds, w in zip(static_axle_loads(ds), static_axle_loads(truth)):
            assert w_ds == pytest.approx(w, rel=0.01)
        worst["sprung"] = max(worst["sprung"], abs(ds.sprung_mass / m_rigid - 1))
        lf_rigid = static_axle_loads(truth)[1] - truth.rear_mass
        worst["lf"] = max(worst["lf"], abs(ds.lf / (truth.wheelbase * lf_rigid / m_rigid) - 1))
        # the library base's shapes: the same breakpoints, each side of each table one factor
        assert np.array_equal(ds.damper_v_front, base.damper_v_front)
        for side in (ds.damper_v_front > 0, ds.damper_v_front < 0):
            k = ds.damper_f_front[side] / base.damper_f_front[side]
            assert np.allclose(k, k[0], rtol=1e-5)
        rate = np.mean([_rate(c[0], c[1]) for c in truth.corner_tables()[:2]])
        assert 0.75 <= _rate(ds.spring_c_front, ds.spring_f_front) / rate <= 1.25
        kt, _ = truth.corner_tyres()
        assert 0.75 <= ds.kt_rear / np.mean(kt[2:]) <= 1.25
        assert bus_equilibrium(pack_bus(ds)).residual < 1e-8
        names = fitted_names(ds)
        assert "elements" not in names
        bus_with_scales(ds, names, np.zeros(len(names)))
    # four weighings of 1 % each: the body's mass within 1.5 %, its centre of gravity within 3 %
    assert worst["sprung"] <= 0.015 and worst["lf"] <= 0.03, worst
    # a library vehicle's datasheet has its own shapes
    d = draw_datasheet(BUS, 1)
    assert tomllib.loads(d.text)["meta"]["base"] == BUS


def test_datasheet_command_writes_a_file_the_specimen_option_reads(tmp_path):
    v = tmp_path / "v.toml"
    assert _rpc("vehicle", "variant", BUS, "--seed", 9, "-o", v).exit_code == 0
    res = _rpc("vehicle", "datasheet", v, "--seed", 2, "-o", tmp_path / "d.toml", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["vehicle"]["sha256"] == file_hash(tmp_path / "d.toml")
    assert out["changes"] and out["draws"]["weighing"]
    res2 = _rpc("vehicle", "datasheet", v, "--seed", 2, "-o", tmp_path / "d2.toml")
    assert res2.exit_code == 0 and (tmp_path / "d2.toml").read_bytes() == (tmp_path / "d.toml").read_bytes()


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, code, text", [
    (("variant", "no_such_vehicle", "--seed", "1"), 1, "no_such_vehicle"),
    (("datasheet", "no_such_vehicle", "--seed", "1"), 1, "no_such_vehicle"),
    (("variant", BUS, "--seed", "-1"), 1, "--seed"),
    (("variant", BUS, "--seed", "x"), 1, "--seed"),
    (("datasheet", BUS, "--seed", "1.5"), 1, "--seed"),
    (("variant", BUS, "--seed", "1"), 3, "exists"),
    (("datasheet", BUS, "--seed", "1"), 3, "exists"),
])
def test_bad_input_gives_one_line_and_leaves_the_output_untouched(tmp_path, args, code, text):
    out = tmp_path / "out.toml"
    out.write_text("# someone's file\n")
    before = hashlib.sha256(out.read_bytes()).hexdigest()
    res = _rpc("vehicle", *args, "-o", out)
    assert_one_line(res, code, text)
    assert hashlib.sha256(out.read_bytes()).hexdigest() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.toml"]      # no temporary left


def test_show_of_an_unknown_vehicle_and_of_the_output_as_input(tmp_path):
    assert_one_line(_rpc("vehicle", "show", "no_such_vehicle"), 1, "no_such_vehicle")
    v = tmp_path / "v.toml"
    assert _rpc("vehicle", "variant", BUS, "--seed", 1, "-o", v).exit_code == 0
    before = v.read_bytes()
    assert_one_line(_rpc("vehicle", "datasheet", v, "--seed", 1, "-o", v, "--force"), 1, "input")
    assert v.read_bytes() == before


def test_a_reader_that_goes_away_ends_the_command_quietly():
    """`rpc vehicle show NAME --json | head -c 10`: stdout closed under the command; exit 141
    (128 + SIGPIPE) with nothing on stderr, not 'rpc: error: Broken pipe'."""
    import os
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)
    try:
        res = subprocess.run([sys.executable, "-c", "from rpc.cli import main; main()", "vehicle", "show",
                              "coach_soft", "--json"], stdout=w, stderr=subprocess.PIPE, timeout=120)
    finally:
        os.close(w)
    assert res.returncode == 141, res.stderr.decode()
    assert res.stderr.decode().strip() == ""
