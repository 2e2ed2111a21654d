"""``rpc edit`` and :mod:`rpc.editing`: fatigue-sensitive editing of a target.

A 40 s generated road (made once for the module) and synthetic records with known bursts; the
figures checked are computed here from :mod:`rpc.fatigue`, not read from the record alone."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from plant.signals import TimeHistory
from rpc.editing import EditError, crossfade_weight, edit_target, splice, write_edited_target
from rpc.fatigue import pseudo_damage
from rpc.targets import Target, read_target, write_road_target

from cli_checks import assert_one_line, run_in

SPINDLES = [f"spindle_{c}_acc" for c in ("FL", "FR", "RR", "RL")]
#: The edited wheel inputs' (and responses') first, second and third differences within a
#: crossfade of a join may exceed the road's own largest by at most this factor: a crossfade of
#: two stretches of road is as smooth as the road.  Measured on this road: at most 1.0 x (the
#: road's own largest slope lies in a kept segment near a join); butt joins (no crossfade) give
#: 36 x, 140 x and 430 x on the wheel inputs (a step of the road's height difference).
SMOOTH_FACTOR = 1.25


@pytest.fixture(scope="module")
def road(tmp_path_factory):
    """A 40 s generated road (800 m at 20 m/s, 1024 Hz, seed 3) and its file."""
    from rpc.targets import make_road_target

    tg = make_road_target(length_m=800.0, speed_mps=20.0, fs=1024.0, seed=3)
    path = tmp_path_factory.mktemp("edit") / "road.h5"
    write_road_target(path, tg)
    return read_target(path), path


def _mapping(segments_s, fs, n_fade):
    """Edited sample -> original sample for the samples away from the joins (farther than half
    the crossfade), from the kept segments (s of the original)."""
    h = n_fade // 2
    ed, orig, joins = [], [], []
    pos = 0
    segs = [(int(round(a * fs)), int(round(b * fs))) for a, b in segments_s]
    for k, (s, e) in enumerate(segs):
        lo = s + (h if k else 0)
        hi = e - (h if k < len(segs) - 1 else 0)
        ed.append(np.arange(pos + (lo - s), pos + (hi - s)))
        orig.append(np.arange(lo, hi))
        pos += e - s
        if k < len(segs) - 1:
            joins.append(pos)
    return np.concatenate(ed), np.concatenate(orig), joins


def _join_ratio(edited: np.ndarray, original: np.ndarray, joins, half: int) -> float:
    """The largest ratio, over channels and difference orders 1-3, of the edited record's
    largest |difference| within ``half`` samples of a join to the original's largest."""
    worst = 0.0
    for k in (1, 2, 3):
        own = np.max(np.abs(np.diff(original, k, axis=1)), axis=1)
        de = np.abs(np.diff(edited, k, axis=1))
        for j in joins:
            near = de[:, max(0, j - half):j + half]
            worst = max(worst, float(np.max(near.max(axis=1) / own)))
    return worst


def test_damage_kept_on_every_counted_channel(road) -> None:
    tg, _ = road
    edited, rec = edit_target(tg, keep_damage=0.9)
    assert rec["compression"] < 0.97                   # something was cut
    assert edited.responses.n_samples == int(round(rec["duration_s"] * tg.responses.fs))
    for name in tg.responses.names:                     # every response channel counted
        d0 = pseudo_damage(tg.responses.data[tg.responses.names.index(name)], 5.0)
        d1 = pseudo_damage(edited.responses.data[edited.responses.names.index(name)], 5.0)
        assert d1 / d0 >= 0.9, name
        assert rec["damage_kept"][name] == pytest.approx(d1 / d0)
    assert rec["worst_damage_kept"] == min(rec["damage_kept"].values())


def test_the_same_cuts_on_every_channel_wheel_inputs_included(road) -> None:
    tg, _ = road
    edited, rec = edit_target(tg, keep_damage=0.9, channels=SPINDLES)
    n_fade = int(round(rec["crossfade_s"] * tg.responses.fs))
    ed, orig, joins = _mapping(rec["segments_s"], tg.responses.fs, n_fade)
    assert len(joins) >= 2
    assert edited.wheel_inputs is not None
    np.testing.assert_array_equal(edited.responses.data[:, ed], tg.responses.data[:, orig])
    np.testing.assert_array_equal(edited.wheel_inputs.data[:, ed], tg.wheel_inputs.data[:, orig])
    # what the spindles did not count is cut alike: a body channel's damage is not asked for
    assert set(rec["channels"]) == set(SPINDLES)
    # it starts and ends as the original does (what rpc iterate holds over its lead-in and -out)
    assert rec["segments_s"][0][0] == 0.0 and rec["segments_s"][-1][1] == tg.responses.duration
    np.testing.assert_array_equal(edited.responses.data[:, [0, -1]], tg.responses.data[:, [0, -1]])


def test_joins_are_as_smooth_as_the_road(road) -> None:
    tg, _ = road
    fs = tg.wheel_inputs.fs
    for fade, smooth in ((0.25, True), (0.0, False)):
        edited, rec = edit_target(tg, keep_damage=0.9, channels=SPINDLES, crossfade_s=fade)
        _, _, joins = _mapping(rec["segments_s"], fs, int(round(fade * fs)))
        half = max(int(round(fade * fs)), 4)
        for new, old in ((edited.wheel_inputs, tg.wheel_inputs), (edited.responses, tg.responses)):
            ratio = _join_ratio(new.data, old.data, joins, half)
            if smooth:
                assert ratio <= SMOOTH_FACTOR, (new.names, ratio)
            else:                                       # the check sees a butt join's step
                assert ratio > 10 * SMOOTH_FACTOR, (new.names, ratio)


def test_crossfade_weight_is_c2_and_splice_keeps_the_length() -> None:
    w = crossfade_weight(256)
    assert w[0] < 1e-5 and w[-1] > 1 - 1e-5
    np.testing.assert_allclose(w + w[::-1], 1.0)
    assert np.all(np.diff(w) > 0)
    d = np.arange(100.0)[None, :]
    out = splice(d, [(0, 30), (50, 80)], 10)
    assert out.shape == (1, 60)
    np.testing.assert_array_equal(out[0, :25], d[0, :25])
    np.testing.assert_array_equal(out[0, 35:], d[0, 55:80])


def _burst_target(fs=512.0, seconds=30.0, bursts=((5.0, 7.0, 0), (20.0, 21.5, 1))):
    """Two channels of quiet noise (0.05 m/s^2 rms), each with a burst of 50 x the level."""
    rng = np.random.default_rng(1)
    n = int(seconds * fs)
    x = 0.05 * rng.standard_normal((2, n))
    for a, b, ch in bursts:
        x[ch, int(a * fs):int(b * fs)] *= 50
    r = TimeHistory(x, fs, ("spindle_FL_acc", "spindle_FR_acc"), ("m/s^2", "m/s^2"))
    return Target(r, None, {}, None)


def test_a_burst_is_kept_and_the_quiet_parts_cut() -> None:
    tg = _burst_target()
    edited, rec = edit_target(tg)
    assert edited.wheel_inputs is None
    segs = rec["segments_s"]
    for a, b in ((5.0, 7.0), (20.0, 21.5)):             # each channel's burst, on both channels
        assert any(s <= a + 0.01 and e >= b - 0.01 for s, e in segs), (a, b, segs)
    assert rec["compression"] < 0.25                    # the 26.5 s of quiet noise mostly cut
    assert all(v >= 0.95 for v in rec["damage_kept"].values())
    assert rec["rms_change_pct"]["spindle_FL_acc"] > 50  # the damaging part concentrated


def test_length_option_reaches_the_length(road) -> None:
    tg, _ = road
    edited, rec = edit_target(tg, length=0.5 * tg.responses.duration, channels=SPINDLES)
    assert edited.responses.duration <= 0.5 * tg.responses.duration
    assert edited.responses.duration > 0.4 * tg.responses.duration
    assert rec["keep_damage"] is None and rec["length_s"] == pytest.approx(0.5 * tg.responses.duration)
    assert all(v > 0.5 for k, v in rec["damage_kept"].items() if k in SPINDLES)


def test_exponents_per_channel() -> None:
    tg = _burst_target()
    _, rec = edit_target(tg, exponents={"spindle_FL_acc": 8, "*": 3})
    assert rec["exponents"] == {"spindle_FL_acc": 8.0, "spindle_FR_acc": 3.0}
    x0, x1 = tg.responses.data[0], None
    edited, _ = edit_target(tg, exponents=8.0)
    x1 = edited.responses.data[0]
    assert pseudo_damage(x1, 8.0) / pseudo_damage(x0, 8.0) >= 0.95


@pytest.mark.parametrize("kw, match", [
    ({"keep_damage": 0.0}, r"must be in \(0, 100\]"),
    ({"keep_damage": 1.2}, r"must be in \(0, 100\]"),
    ({"length": 30.0}, "not shorter than the record"),
    ({"length": 0.5}, "shorter than the minimum segment"),
    ({"channels": ["nope_acc"]}, "unknown channel.*nope_acc.*the target has spindle_FL_acc"),
    ({"exponents": {"nope": 5}}, "exponent for unknown channel"),
    ({"exponents": -1.0}, "must be > 0"),
    ({"min_segment_s": 40.0}, "no longer than the minimum segment"),
    ({"crossfade_s": 2.0}, "longer than the minimum segment"),
])
def test_bad_input_is_one_clear_error(kw, match) -> None:
    with pytest.raises(EditError, match=match):
        edit_target(_burst_target(), **kw)


def test_cli_writes_a_valid_target_with_its_record(road, tmp_path) -> None:
    from rpc.iteration._target import prepare_target

    tg, src = road
    out, png = tmp_path / "edited.h5", tmp_path / "cut.png"
    res = run_in(["edit", src, "-o", out, "--keep-damage", "90%", "--channels", ",".join(SPINDLES),
                  "--plot", png, "--json"], tmp_path)
    assert res.exit_code == 0, res.output + (res.stderr or "")
    rec = json.loads(res.stdout)
    assert rec["keep_damage"] == 0.9 and rec["output"] == str(out)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert run_in(["validate", out], tmp_path).exit_code == 0
    ed = read_target(out)
    assert ed.wheel_inputs is not None and ed.wheel_inputs.n_samples == ed.responses.n_samples
    assert ed.meta["vehicle"] == tg.meta["vehicle"] and ed.meta["road"] == tg.meta["road"]
    assert ed.meta["edit"]["segments_s"] == rec["segments_s"]
    assert ed.meta["edit"]["source"]["sha256"] == rec["source"]["sha256"] is not None
    prepare_target(ed.responses)                     # what rpc iterate --target reads it with
    text = run_in(["edit", src, "-o", tmp_path / "e2.h5", "--length", "50%", "--channels",
                   ",".join(SPINDLES)], tmp_path)
    assert text.exit_code == 0, text.output
    assert "% of the length" in text.stdout and "damage kept" in text.stdout


def test_cli_rpc3_and_csv_in_and_out(tmp_path) -> None:
    from rpc.io import read_timehistory_any, write_timehistory_any

    tg = _burst_target()
    src = tmp_path / "bursts.rsp"
    write_timehistory_any(src, tg.responses)
    res = run_in(["edit", src, "-o", tmp_path / "ed.csv"], tmp_path)
    assert res.exit_code == 0, res.output + (res.stderr or "")
    ed = read_timehistory_any(tmp_path / "ed.csv")
    assert ed.names == tg.responses.names and ed.duration < 0.25 * tg.responses.duration
    res = run_in(["edit", tmp_path / "ed.csv", "-o", tmp_path / "ed.h5", "--keep-damage", "99%"], tmp_path)
    assert res.exit_code == 0, res.output + (res.stderr or "")
    assert read_target(tmp_path / "ed.h5").meta["edit"]["keep_damage"] == 0.99


@pytest.mark.parametrize("args, code, texts", [
    (["--keep-damage", "0%"], 1, ["--keep-damage", "(0, 100]"]),
    (["--keep-damage", "101%"], 1, ["--keep-damage", "(0, 100]"]),
    (["--length", "150%"], 1, ["--length", "(0, 100)"]),
    (["--length", "100s"], 1, ["not shorter than the record"]),
    (["--keep-damage", "90%", "--length", "50%"], 1, ["not both"]),
    (["--channels", "nope_acc"], 1, ["unknown channel", "nope_acc"]),
    (["--min-segment", "100s"], 1, ["no longer than the minimum segment"]),
    (["--exponent", "spindle_FL_acc=x"], 1, ["--exponent", "not a number"]),
    (["--plot", "cut.pdf"], 1, ["--plot", "png"]),
])
def test_cli_bad_input_one_line_nothing_written(tmp_path, args, code, texts) -> None:
    src = tmp_path / "bursts.h5"
    write_edited_target(src, _burst_target())
    before = sorted(os.listdir(tmp_path))
    res = run_in(["edit", src, "-o", tmp_path / "ed.h5", *args], tmp_path)
    assert_one_line(res, code, *texts)
    assert sorted(os.listdir(tmp_path)) == before


def test_cli_refuses_to_overwrite_and_the_input(tmp_path) -> None:
    src = tmp_path / "bursts.h5"
    write_edited_target(src, _burst_target())
    out = tmp_path / "ed.h5"
    out.write_bytes(b"keep me")
    assert_one_line(run_in(["edit", src, "-o", out], tmp_path), 3, "exists", "--force")
    assert out.read_bytes() == b"keep me"
    data = src.read_bytes()
    assert_one_line(run_in(["edit", src, "-o", src, "--force"], tmp_path), 1, "the output is the target")
    assert src.read_bytes() == data
