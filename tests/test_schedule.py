"""``rpc schedule`` (rpc.campaigns.schedule, issue 27): the files a lab loads, the sequence, the
pseudo-damage against the road, the refusals and the bad schedule files.

Most tests build small run files directly (:func:`rpc.io.write_run`: a 3 s target, its drive
tapered to rest, the response a copy of the target), so they need no rig; one runs an ``iterate``
block on the ideal rig with the session's FRF."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from plant.channels import SPINDLE_CHANNELS, drive_channels
from plant.signals import TimeHistory
from rpc.cli import main
from rpc.fatigue import DEFAULT_BASQUIN_EXPONENT, pseudo_damage
from rpc.io import write_run, write_signals
from rpc.iteration._taper import at_rest, pad_target, taper_window

FS = 1024.0
TAPER = 1.0
PAD = int(TAPER * FS)


def _pink(n: int, rms: float, seed: int, channels: int = 4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X = np.fft.rfft(rng.standard_normal((channels, n)), axis=1)
    f = np.fft.rfftfreq(n, 1 / FS)
    X[:, (f < 0.5) | (f > 40)] = 0
    X[:, f > 0] /= np.sqrt(f[f > 0])
    x = np.fft.irfft(X, n=n, axis=1)
    return x * rms / np.sqrt(np.mean(x ** 2, axis=1, keepdims=True))


def _target(seed: int, seconds: float = 3.0, names=SPINDLE_CHANNELS) -> TimeHistory:
    return TimeHistory(_pink(int(seconds * FS), 2.0, seed, len(names)), FS, tuple(names),
                       ("m/s^2",) * len(names))


def _write_target(path: Path, th: TimeHistory, speed_mps: float | None = 20.0) -> Path:
    meta = {} if speed_mps is None else {"speed_mps": speed_mps}
    return write_signals(path, {"responses": th}, meta=meta, force=True)


def _write_run(path: Path, target: TimeHistory, *, converged: bool = True, rest: bool = True,
               gain: float = 1.05, seed: int = 5) -> Path:
    """A run file as ``rpc iterate`` writes one (the entries the schedule reads): the target, a
    drive over the target's span with 1 s lead-in and lead-out (tapered to rest, or not:
    ``rest``), the response the target padded and tapered times ``gain``."""
    n = target.n_samples
    n_rec = n + 2 * PAD
    w = taper_window(n_rec, PAD)
    raw = _pink(n_rec, 1e-3, seed)
    drive = TimeHistory(raw * w if rest else raw, FS, drive_channels(), ("m",) * 4)
    resp = TimeHistory(gain * pad_target(target.data, PAD, w), FS, target.names, target.units)
    chans = list(target.names)
    settings = {"method": "improved", "controller": "nlc", "channels": chans, "band_hz": [0.5, 50.0],
                "taper_s": TAPER, "error_window_s": [TAPER, TAPER + n / FS], "n_samples": n_rec,
                "fs": FS, "half_stroke_m": 0.125, "limits": None}
    hist = [{"iteration": 1, "error_pct": {c: 1.5 for c in chans}}]
    meta = {"settings": settings, "history": hist, "converged": converged, "limits_ok": True,
            "done": True, "message": "converged in 1 iterations" if converged
            else "not converged after 1 iterations: max rms error 7.00 % > 2 %"}
    return write_run(path, force=True, arrays={}, signals={"target": target, "drive_final": drive,
                                               "response_final": resp}, meta=meta)


@pytest.fixture
def two_blocks(tmp_path):
    """Two blocks (targets a, b with run files), a reference (a 6 s road at 20 m/s: 0.12 km) and
    the schedule file writer ``spec(**changes)``."""
    ta, tb = _target(1), _target(2)
    _write_target(tmp_path / "a.h5", ta)
    _write_target(tmp_path / "b.h5", tb)
    _write_run(tmp_path / "run_a.h5", ta, gain=1.05)
    _write_run(tmp_path / "run_b.h5", tb, gain=0.9)
    _write_target(tmp_path / "road.h5", _target(3, seconds=6.0))

    def spec(text: str | None = None, *, damage: str = "", name: str = "s.toml") -> Path:
        body = text if text is not None else f"""
title = "two blocks"
[[block]]
name = "alpha"
target = "a.h5"
run = "run_a.h5"
repeats = 3

[[block]]
name = "beta"
target = "b.h5"
run = "run_b.h5"
repeats = 2

[reference]
target = "road.h5"

[test]
distance_km = 0.6
{damage}
"""
        p = tmp_path / name
        p.write_text(body)
        return p

    return tmp_path, spec


def _invoke(*args: str):
    return CliRunner().invoke(main, list(args))


def test_outputs_are_valid_at_rest_and_in_sequence(two_blocks):
    tmp, spec = two_blocks
    out = tmp / "sched"
    r = _invoke("schedule", str(spec()), "-o", str(out))
    assert r.exit_code == 0, r.output
    drives = sorted((out / "drives").iterdir())
    assert [p.name for p in drives] == ["01_alpha.drv", "02_beta.drv"]
    from rpc.io import read_timehistory_any
    from rpc.lab.drivefile import read_drive_check

    for p in drives:
        v = _invoke("validate", str(p))
        assert v.exit_code == 0 and "valid (RPC III" in v.output, v.output
        th = read_timehistory_any(p)
        assert at_rest(th.data, th.fs)["ok"]                     # as written, 16-bit
        hdr = read_drive_check(p)
        assert hdr["at_rest"] is True and hdr["limits_ok"] is True and hdr["taper_s"] == TAPER
    rows = list(csv.DictReader((out / "sequence.csv").open()))
    seq = json.loads((out / "sequence.json").read_text())
    assert [r["block"] for r in rows] == ["alpha", "beta"] == [b["block"] for b in seq["blocks"]]
    dur = (3 * FS + 2 * PAD) / FS                                # one pass: the span and both tapers
    ends = np.cumsum([3 * dur, 2 * dur])
    for row, js, end, reps, p in zip(rows, seq["blocks"], ends, (3, 2), drives):
        sha = hashlib.sha256(p.read_bytes()).hexdigest()
        assert row["sha256"] == js["sha256"] == sha
        assert row["drive_file"] == js["drive_file"] == f"drives/{p.name}"
        assert int(row["repeats"]) == js["repeats"] == reps
        assert float(row["duration_s"]) == pytest.approx(dur, abs=1e-6)
        assert float(row["cumulative_s"]) == pytest.approx(end, abs=1e-5) and js["cumulative_s"] == pytest.approx(end)
    assert seq["total_duration_s"] == pytest.approx(ends[-1])
    assert "Refused: none" in (out / "report.md").read_text()


def test_damage_ratio_is_the_hand_sum(two_blocks):
    """band = "full": the test's pseudo-damage is repeats x the damage of each run's response on
    its target's span, the road's is scaled by 0.6 km / (20 m/s x 6 s); m = 3 on one channel."""
    tmp, spec = two_blocks
    out = tmp / "sched"
    r = _invoke("schedule", str(spec(damage='[damage]\nband = "full"\nexponent = { spindle_FL_acc = 3 }')),
                "-o", str(out), "--json")
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    from rpc.io import read_run, read_signals

    road = read_signals(tmp / "road.h5")["responses"]
    scale = 0.6 / (20.0 * 6.0 / 1e3)
    for j, c in enumerate(SPINDLE_CHANNELS):
        m = 3.0 if c == "spindle_FL_acc" else DEFAULT_BASQUIN_EXPONENT
        d_test = 0.0
        for run, reps in (("run_a.h5", 3), ("run_b.h5", 2)):
            y = read_run(tmp / run).signals["response_final"].data[j, PAD:PAD + int(3 * FS)]
            d_test += reps * pseudo_damage(y, m)
        hand = d_test / (pseudo_damage(road.data[j], m) * scale)
        assert res["exponent"][c] == m
        assert res["ratio"][c] == pytest.approx(hand, rel=1e-12)
    # a response gain g multiplies the range of every cycle by g: the ratio to the target is g^m
    assert res["blocks"][0]["ratio_to_target"]["spindle_FR_acc"] == pytest.approx(1.05 ** 5, rel=1e-9)
    assert res["blocks"][1]["ratio_to_target"]["spindle_FL_acc"] == pytest.approx(0.9 ** 3, rel=1e-9)


def _one_line_error(r, *words: str) -> None:
    assert r.exit_code == 1, r.output
    err = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(err) == 1 and "Traceback" not in r.output, r.output
    for w in words:
        assert w in err[0], err[0]


def test_a_block_not_converged_is_refused_by_name(two_blocks):
    tmp, spec = two_blocks
    _write_run(tmp / "run_b.h5", _target(2), converged=False)
    out = tmp / "sched"
    r = _invoke("schedule", str(spec()), "-o", str(out))
    _one_line_error(r, "block 'beta' refused", "not converged", "nothing written")
    assert "alpha" not in r.output
    assert not out.exists()


def test_a_drive_not_at_rest_is_refused_by_name(two_blocks):
    tmp, spec = two_blocks
    _write_run(tmp / "run_a.h5", _target(1), rest=False)
    out = tmp / "sched"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    r = _invoke("schedule", str(spec()), "-o", str(out), "--force")
    _one_line_error(r, "block 'alpha' refused", "its drive is not at rest at both ends")
    assert "beta" not in r.output
    assert [p.name for p in out.iterdir()] == ["keep.txt"]           # --force, refused: untouched


def test_a_run_file_of_another_target_is_refused(two_blocks):
    tmp, spec = two_blocks
    text = spec().read_text().replace('run = "run_b.h5"', 'run = "run_a.h5"')
    r = _invoke("schedule", str(spec(text)), "-o", str(tmp / "sched"))
    _one_line_error(r, "block 'beta' refused", "iterated on another target")


@pytest.mark.parametrize("edit, words", [
    (lambda s: s.replace("repeats = 2", "repeats = 2\nspeed = 3"), ("block 'beta'", "unknown key speed")),
    (lambda s: s.replace("[test]", "[tests]"), ("unknown key", "tests")),
    (lambda s: s.replace('"b.h5"', '"missing.h5"'), ("block 'beta'", "no such file", "missing.h5")),
    (lambda s: s.replace("repeats = 2", "repeats = 0"), ("block 'beta'", "repeats = 0")),
    (lambda s: s.replace('name = "beta"', 'name = "alpha"'), ("used twice",)),
    (lambda s: s.replace("[test]", "[damage]\nexponent = { spindle_XX_acc = 3 }\n[test]"),
     ("exponent", "no channel spindle_XX_acc")),
    (lambda s: s.replace("[test]", "[damage]\nexponent = -1\n[test]"), ("exponent = -1", "positive")),
    (lambda s: s.replace("distance_km = 0.6", ""), ("no [test] distance_km",)),
    (lambda s: s.replace('run = "run_b.h5"', 'iterate = { accept = "damage=1.3-0.8" }'),
     ("block 'beta': iterate", "--accept")),
    (lambda s: s.replace('run = "run_b.h5"', 'iterate = { method = "improved" }\nrun = "run_b.h5"'),
     ("block 'beta'", "one of the two")),
])
def test_bad_schedule_files_are_one_line(two_blocks, edit, words):
    tmp, spec = two_blocks
    out = tmp / "sched"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    r = _invoke("schedule", str(spec(edit(spec().read_text()))), "-o", str(out), "--force")
    _one_line_error(r, *words)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_blocks_on_other_channels_are_refused(two_blocks):
    tmp, spec = two_blocks
    body = _target(2, names=("spindle_FL_acc", "spindle_FR_acc", "body_FL_acc", "body_FR_acc"))
    _write_target(tmp / "b.h5", body)
    _write_run(tmp / "run_b.h5", body)
    r = _invoke("schedule", str(spec()), "-o", str(tmp / "sched"))
    _one_line_error(r, "block 'beta' is on the channels", "same channels")


def test_an_iterate_block_whose_target_cannot_be_iterated_is_named(two_blocks):
    """Checked before any rig is built: a 1 s target is shorter than the iteration's 2 s."""
    tmp, spec = two_blocks
    _write_target(tmp / "b.h5", _target(2, seconds=1.0))
    text = spec().read_text().replace('run = "run_b.h5"', 'iterate = { max_iter = 2 }')
    r = _invoke("schedule", str(spec(text)), "-o", str(tmp / "sched"))
    _one_line_error(r, "block 'beta': its target", "cannot be iterated")
    assert not (tmp / "sched").exists()


def test_a_reference_without_the_channels_is_refused(two_blocks):
    tmp, spec = two_blocks
    _write_target(tmp / "road.h5", _target(3, 6.0, names=("body_FL_acc", "spindle_FR_acc",
                                                          "spindle_RR_acc", "spindle_RL_acc")))
    r = _invoke("schedule", str(spec()), "-o", str(tmp / "sched"))
    _one_line_error(r, "reference", "no channel spindle_FL_acc")


def test_a_reference_without_speed_needs_its_distance(two_blocks):
    tmp, spec = two_blocks
    _write_target(tmp / "road.h5", _target(3, seconds=6.0), speed_mps=None)
    r = _invoke("schedule", str(spec()), "-o", str(tmp / "sched"))
    _one_line_error(r, "records no speed", "distance_km")
    text = spec().read_text().replace('target = "road.h5"', 'target = "road.h5"\ndistance_km = 0.3')
    r = _invoke("schedule", str(spec(text)), "-o", str(tmp / "sched"), "--json")
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert res["reference"]["distance_km"] == 0.3 and res["reference"]["scale"] == pytest.approx(2.0)


def test_an_existing_folder_is_left_alone_without_force(two_blocks):
    tmp, spec = two_blocks
    out = tmp / "sched"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    r = _invoke("schedule", str(spec()), "-o", str(out))
    assert r.exit_code == 3, r.output
    assert "--force" in r.output and (out / "keep.txt").read_text() == "old"
    r = _invoke("schedule", str(spec()), "-o", str(out), "--force")
    assert r.exit_code == 0, r.output
    assert not (out / "keep.txt").exists() and (out / "sequence.csv").is_file()


def test_an_input_inside_the_output_folder_is_refused(two_blocks):
    """--force replaces DIR at the end: a run file inside it would be lost."""
    tmp, spec = two_blocks
    out = tmp / "sched"
    out.mkdir()
    (tmp / "run_b.h5").rename(out / "run_b.h5")
    text = spec().read_text().replace('run = "run_b.h5"', 'run = "sched/run_b.h5"')
    r = _invoke("schedule", str(spec(text)), "-o", str(out), "--force")
    _one_line_error(r, "the output folder holds the block 'beta' run file")
    assert [p.name for p in out.iterdir()] == ["run_b.h5"]


def test_the_example_schedule_reads():
    """data/schedules/example.toml: three blocks, each a generated road iterated now."""
    from plant.parameters import data_dir
    from rpc.campaigns.schedule import read_schedule_spec

    spec = read_schedule_spec(Path(data_dir()) / "schedules" / "example.toml")
    assert [b.name for b in spec.blocks] == ["section1", "section2", "section3"]
    assert all(b.road is not None and b.iterate is not None for b in spec.blocks)
    assert spec.reference_road is not None and spec.test_distance_km == 50


@pytest.mark.rig
def test_an_iterate_block_on_the_ideal_rig(tmp_path, short_road_target, ideal_nlc_frf):
    """An ``iterate`` block runs the iteration into DIR/runs/ (the session's FRF: no
    identification); in the control band its achieved / target pseudo-damage is the run's own
    record's damage ratio (m = 5), the one definition."""
    from rpc.campaigns.schedule import run_schedule
    from rpc.io import read_run
    from rpc.targets import write_road_target

    write_road_target(tmp_path / "t.h5", short_road_target)
    (tmp_path / "s.toml").write_text("""
[[block]]
name = "road"
target = "t.h5"
iterate = { method = "improved", controller = "nlc", max_iter = 4, accept = "rms<=2%,damage=0.8-1.25" }
repeats = 4
[reference]
target = "t.h5"
distance_km = 0.1
[test]
distance_km = 0.4
""")
    res = run_schedule(tmp_path / "s.toml", tmp_path / "out", rig="ideal",
                       iterate_with={"frf": ideal_nlc_frf})
    b = res["blocks"][0]
    assert b["iterated"] and b["run"] == "runs/01_road.h5" and b["converged"]
    run = read_run(tmp_path / "out" / b["run"])
    assert "damage" in run.meta["history"][-1]["acceptance"]          # the block's --accept
    rec = run.meta["history"][-1]["damage_ratio"]
    for c in SPINDLE_CHANNELS:
        assert b["ratio_to_target"][c] == pytest.approx(rec[c]["m5"], rel=1e-9)
    # 4 passes of the 100 m road for 0.4 km of it: the targets' damage ratio is 1 exactly
    assert all(v == pytest.approx(1.0, rel=1e-9) for v in res["target_ratio"].values())
    v = CliRunner().invoke(main, ["validate", str(tmp_path / "out" / b["run"])])
    assert v.exit_code == 0, v.output


def test_vehicle_names_the_results_and_warns_on_targets_of_another(two_blocks):
    """``--vehicle``: the schedule's results and report name it; a block target or the reference
    made with another vehicle (here the shipped bus's record) gets a warning line."""
    from plant.parameters import default_bus
    from plant.vehicles import vehicle_record

    tmp, spec = two_blocks
    bus_meta = {"speed_mps": 20.0, "vehicle": vehicle_record(default_bus())}
    write_signals(tmp / "a.h5", {"responses": _target(1)}, meta=bus_meta, force=True)
    out = tmp / "sched"
    r = _invoke("schedule", str(spec()), "-o", str(out), "--vehicle", "car_midsize")
    assert r.exit_code == 0, r.output
    warn = [ln for ln in r.output.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "block 'alpha'" in warn[0] and "bus_12m" in warn[0] and "car_midsize" in warn[0]
    res = json.loads((out / "results.json").read_text())
    assert res["vehicle"]["name"] == "car_midsize"
    assert "vehicle car_midsize" in (out / "report.md").read_text()
    r = _invoke("schedule", str(spec()), "-o", str(tmp / "sched2"))          # the shipped bus: no warning
    assert r.exit_code == 0 and "warning" not in r.output, r.output


def test_generated_roads_are_cached_per_vehicle(tmp_path, monkeypatch):
    """A generated road block is driven by the schedule's vehicle: its cached target names the
    vehicle and records it, apart from the shipped bus's target of the same road."""
    from plant.vehicles import load_vehicle
    from rpc.targets import cached_road_target, read_target, road_target_path

    monkeypatch.setenv("RPC_CACHE_DIR", str(tmp_path))
    car = load_vehicle("car_midsize")
    road = dict(iri_m_per_km=2.68, speed_mps=20.0, length_m=80.0, seed=3)
    p = cached_road_target(**road, bus=car)
    assert p == road_target_path(**road, bus=car) != road_target_path(**road)
    assert "car_midsize" in p.name and read_target(p).meta["vehicle"]["name"] == "car_midsize"
    stamp = p.stat().st_mtime_ns
    assert cached_road_target(**road, bus=car) == p and p.stat().st_mtime_ns == stamp   # made once
