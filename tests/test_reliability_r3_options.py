"""Issue 25, "False success": options and inputs that ended in a success (exit 0, "converged",
"ok", a report) with nothing behind it.  Each must now end in one ``rpc: error:`` line naming
the value and a non-zero exit with nothing written, or in a plain warning.

Targets without usable signal or without energy in the band, a tolerance no lab calls
converged, an identification band of one line, a ``--speeds`` label the target was not driven
at, a factor of 0 that switched a safety check off, and the smaller ones: a road the tyres leave,
an empty ``--parts``, a reference longer than the bench drive, ``--length`` beside ``--profile``.
The refusals come before any simulation: each CLI case here runs in seconds (a synthetic FRF
is given so that the commands, before the fixes, did not identify the rig first).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from cli_checks import run_in, snapshot  # noqa: E402


# -- fixtures -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def files(tmp_path_factory, short_road_target) -> dict[str, Path]:
    """The short road target (100 m at 20 m/s, conftest.py) and targets made from it: all zeros,
    DC only, 1e-14 m/s^2, one dead channel, nothing above 8 Hz; a synthetic FRF; a profile."""
    from scipy.signal import butter, sosfiltfilt

    from identification import FrequencyResponse
    from plant.channels import SPINDLE_CHANNELS, drive_channels
    from plant.road import paper_road
    from plant.signals import TimeHistory
    from rpc.io import write_frf, write_signals
    from rpc.targets import write_road_target

    d = tmp_path_factory.mktemp("r3opt")
    out = {"dir": d, "target": d / "target.h5"}
    tg = short_road_target
    write_road_target(out["target"], tg)
    r = tg.responses

    def variant(name: str, data: np.ndarray) -> None:
        out[name] = d / f"{name}.h5"
        write_signals(out[name], {"responses": TimeHistory(data, r.fs, r.names, r.units),
                                  "wheel_inputs": tg.wheel_inputs}, meta=tg.meta)

    variant("zeros", np.zeros_like(r.data))
    variant("dc", np.full_like(r.data, 3.0))
    variant("tiny", r.data * (1e-14 / np.std(r.data, axis=1, keepdims=True)))
    dead = r.data.copy()
    dead[1] = 0.0
    variant("dead_fr", dead)
    variant("low8", sosfiltfilt(butter(8, 8.0, fs=r.fs, output="sos"), r.data, axis=1))
    w = tg.wheel_inputs
    out["wheels_tiny"] = d / "wheels_tiny.h5"               # a road of nanometres: no road
    write_signals(out["wheels_tiny"], {"responses": r, "wheel_inputs": TimeHistory(
        w.data * 1e-9, w.fs, w.names, w.units)}, meta=tg.meta)
    f = np.arange(0.25, 60.01, 0.25)
    H = np.broadcast_to(np.eye(4)[:, :, None] * 50.0, (4, 4, f.size)).astype(complex)
    out["frf"] = d / "frf.h5"
    write_frf(out["frf"], FrequencyResponse(f, H, drive_channels(), input_units=("m",) * 4,
                                            output_names=SPINDLE_CHANNELS,
                                            output_units=("m/s^2",) * 4))
    prof = paper_road(length_m=120)
    out["profile"] = d / "profile.txt"
    out["profile"].write_text("\n".join(f"{x:.4f} {h:.6f}" for x, h in zip(prof.distance, prof.left))
                              + "\n")
    return out


def _assert_refused(res, *texts: str, code: int = 1) -> str:
    """Exit ``code``, no traceback, exactly one ``rpc: error:`` line holding every text."""
    out = res.output + (res.stderr or "")
    assert res.exit_code == code, out
    assert "Traceback" not in out, out
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("rpc: error:")]
    assert len(lines) == 1, out
    for t in texts:
        assert t in lines[0], lines[0]
    return lines[0]


# -- 1. targets without usable signal, bands without target energy --------------------------------
@pytest.mark.parametrize("name, channels", [
    ("zeros", ["spindle_FL_acc", "spindle_FR_acc", "spindle_RR_acc", "spindle_RL_acc"]),
    ("dc", ["spindle_FL_acc", "spindle_RL_acc"]),
    ("tiny", ["spindle_FL_acc", "0.0015 m/s^2"]),
    ("dead_fr", ["spindle_FR_acc"]),
])
def test_target_without_signal_refused_by_name(files, name, channels):
    from rpc.iteration import IterationError, prepare_target
    from rpc.targets import read_target

    with pytest.raises(IterationError, match="no usable signal") as exc:
        prepare_target(read_target(files[name]).responses)
    for c in channels:
        assert c in str(exc.value)
    if name == "dead_fr":                    # only the dead channel is named
        assert "spindle_FL_acc" not in str(exc.value)


def test_iterate_refuses_a_zero_target_before_any_work(files, tmp_path):
    res = run_in(["iterate", "--target", files["zeros"], "--frf", files["frf"], "--rig", "ideal",
                "--max-iter", "1", "-o", "run.h5"], tmp_path)
    _assert_refused(res, "no usable signal", "spindle_FL_acc")
    assert not (tmp_path / "run.h5").exists()


def test_compare_refuses_a_zero_target(files, tmp_path):
    res = run_in(["compare", "--target", files["zeros"], "--rig", "ideal", "--controllers", "nlc",
                "--methods", "classic", "--max-iter", "1", "--jobs", "1", "-o", "cmp"], tmp_path)
    _assert_refused(res, "no usable signal")
    assert not (tmp_path / "cmp" / "report.md").exists()


def test_band_without_target_energy_refused_by_name(files, tmp_path):
    from rpc.iteration import IterationError, prepare_target
    from rpc.targets import read_target

    low8 = read_target(files["low8"]).responses
    with pytest.raises(IterationError, match="no energy in the band 30-50 Hz") as exc:
        prepare_target(low8, band=(30.0, 50.0))
    assert "spindle_RR_acc" in str(exc.value)
    prepare_target(low8, band=(0.5, 50.0))              # the band that holds its energy: accepted
    res = run_in(["iterate", "--target", files["low8"], "--frf", files["frf"], "--rig", "ideal",
                "--band", "30-50Hz", "--max-iter", "1", "-o", "run.h5"], tmp_path)
    _assert_refused(res, "no energy in the band 30-50 Hz", "spindle_FL_acc", "--band")
    assert not (tmp_path / "run.h5").exists()


def test_road_target_bands_with_energy_are_accepted(files):
    """No false refusal: the road target in the default band and in 30-50 Hz, every channel."""
    from rpc.iteration import prepare_target
    from rpc.targets import read_target

    r = read_target(files["target"]).responses
    prepare_target(r, band=(0.5, 50.0))
    prepare_target(r, band=(30.0, 50.0))
    prepare_target(r, r.names, band=(0.5, 50.0))


def test_identify_refuses_a_target_without_a_road(files, tmp_path):
    """identify --target uses the target's wheel inputs: the same rule refuses them by name."""
    res = run_in(["identify", "--controller", "nlc", "--rig", "ideal", "--target", files["wheels_tiny"],
                "--realisations", "2", "--no-plots", "-o", "frf.h5"], tmp_path)
    _assert_refused(res, "no usable signal", "road_FL", "5e-06 m")
    assert sorted(os.listdir(tmp_path)) == []


# -- 2. a tolerance no lab calls converged ---------------------------------------------------------
def test_tolerance_above_the_lab_bound_refused(files, tmp_path):
    from rpc.iteration import IterationError, IterationSettings

    res = run_in(["iterate", "--target", files["target"], "--frf", files["frf"], "--rig", "ideal",
                "--tol", "99.9%", "--max-iter", "1", "--drive", "d.drv", "-o", "run.h5"], tmp_path)
    _assert_refused(res, "99.9 %", "above 20 %", "no replication")
    assert sorted(os.listdir(tmp_path)) == []
    res = run_in(["compare", "--target", files["target"], "--floor-tol", "30%", "-o", "cmp"], tmp_path)
    _assert_refused(res, "above 20 %")
    IterationSettings(tol_pct=20.0)                        # the bound itself is accepted
    with pytest.raises(IterationError, match="above 20 %"):
        IterationSettings(tol_pct=20.5)
    help_text = run_in(["iterate", "--help"], tmp_path).output
    assert "tol <= 20" in " ".join(help_text.split())


# -- 3. an identification band of one line ---------------------------------------------------------
def test_identify_band_needs_a_minimum_of_lines(tmp_path):
    for extra in ([], ["--excitation", "random"]):
        res = run_in(["identify", "--controller", "nlc", "--rig", "ideal", "--band", "10-10.001Hz",
                    "--realisations", "2", "--no-plots", "-o", "frf.h5", *extra], tmp_path)
        _assert_refused(res, "10-10.001 Hz", "at least 8")
        assert sorted(os.listdir(tmp_path)) == []
    help_text = " ".join(run_in(["identify", "--help"], tmp_path).output.split())
    assert "at least 8 frequency lines" in help_text
    from identification import IdentificationError
    from rpc.identify import MIN_FRF_LINES, check_frf_lines

    assert MIN_FRF_LINES == 8
    check_frf_lines((0.5, 2.25), 0.25)                    # 8 lines: accepted
    with pytest.raises(IdentificationError, match="7 frequency line"):
        check_frf_lines((0.5, 2.0), 0.25)


# -- 4. a --speeds label the target was not driven at ---------------------------------------------
def test_compare_refuses_a_speed_label_the_target_was_not_driven_at(files, tmp_path):
    res = run_in(["compare", "--target", files["target"], "--speeds", "35mph", "--rig", "ideal",
                "--controllers", "nlc", "--methods", "classic", "--max-iter", "1", "--jobs", "1",
                "-o", "cmp"], tmp_path)
    _assert_refused(res, "--speeds 35mph", "72.0 km/h")
    assert not (tmp_path / "cmp" / "report.md").exists()


def test_speed_label_is_the_driven_speed():
    from rpc.campaigns.compare import CompareError, target_speed_label

    said: list[str] = []
    assert target_speed_label("t.h5", 20.0, None) == "72kmh"          # the recorded speed
    assert target_speed_label("t.h5", 20.0, "45mph") == "45mph"       # 72.4 km/h: the same, rounded
    assert target_speed_label("t.csv", None, None) == "target"
    assert target_speed_label("t.csv", None, "35mph", said.append) == "35mph"
    assert said and "records no speed" in said[0] and "unchecked" in said[0]
    with pytest.raises(CompareError, match="driven at 88.5 km/h"):
        target_speed_label("t.h5", 55 * 0.44704, "35mph")


# -- 5. a factor of 0 switched a safety check off --------------------------------------------------
@pytest.mark.parametrize("option", ["--abort-factor", "--preplay-factor"])
@pytest.mark.parametrize("value", ["0", "0.0", "-3", "none"])
def test_zero_factor_refused_like_zero_point_zero(files, tmp_path, option, value):
    res = run_in(["iterate", "--target", files["target"], "--frf", files["frf"], "--rig", "ideal",
                option, value, "--max-iter", "1", "-o", "run.h5"], tmp_path)
    _assert_refused(res, f"{option} '{value}'", "> 1", "'off'")      # 0.0 and -3 held before
    assert sorted(os.listdir(tmp_path)) == []


def test_off_is_the_way_to_switch_a_factor_off():
    from rpc.cli._safety import safety_from_options

    s = safety_from_options((), "off", None, "off", "0.2s")
    assert s.abort_factor is None and s.preplay_factor is None
    s = safety_from_options((), "2", None, "1.5", "0.2s")
    assert s.abort_factor == 2.0 and s.preplay_factor == 1.5


# -- 6. the smaller ones ---------------------------------------------------------------------------
def test_road_warns_when_the_tyres_leave_the_road(short_road_target):
    from dataclasses import replace

    from rpc.targets import road_target_warnings

    assert road_target_warnings(short_road_target) == []          # the paper's road: on the ground
    meta = dict(short_road_target.meta)
    drive_s = meta["profile_length_m"] / meta["speed_mps"]
    meta["liftoff_time_s"] = [0.2 * drive_s, 0.01 * drive_s, 0.3 * drive_s, 0.0]
    (w,) = road_target_warnings(replace(short_road_target, meta=meta))
    assert "FL 20 %" in w and "RR 30 %" in w and "FR" not in w and "more than 5 %" in w


def test_road_cli_prints_the_liftoff_warning(monkeypatch, short_road_target, tmp_path):
    """``rpc road`` on a road the tyres leave (its target stubbed: the 3000 in/mi road's lift-off
    times, about 20 % of the drive per tyre) writes it with one warning line."""
    from dataclasses import replace

    import rpc.targets as targets

    meta = dict(short_road_target.meta)
    drive_s = meta["profile_length_m"] / meta["speed_mps"]
    meta["liftoff_time_s"] = [0.21 * drive_s, 0.19 * drive_s, 0.21 * drive_s, 0.17 * drive_s]
    monkeypatch.setattr(targets, "make_road_target", lambda **kw: replace(short_road_target, meta=meta))
    res = run_in(["road", "--iri", "3000in/mi", "-o", "rough.h5"], tmp_path)
    assert res.exit_code == 0, res.output
    warn = [ln for ln in res.stderr.splitlines() if ln.startswith("rpc road: warning:")]
    assert len(warn) == 1 and "tyres leave the road" in warn[0], res.stderr
    assert (tmp_path / "rough.h5").exists()


def test_paper_refuses_empty_parts(tmp_path):
    for parts in (",", "", " , "):
        res = run_in(["paper", "--parts", parts, "-o", "paper_out"], tmp_path)
        _assert_refused(res, "no part given")
        assert sorted(os.listdir(tmp_path)) == []


def test_bench_refuses_a_reference_longer_than_its_drive(tmp_path):
    res = run_in(["bench", "--duration", "1", "--repeats", "1", "--rig", "ideal",
                "--reference-seconds", "1e9"], tmp_path)
    _assert_refused(res, "1e+09", "1 s bench drive")


def test_road_refuses_length_or_seed_beside_profile(files, tmp_path):
    before = snapshot(files["dir"])
    for extra, text in ((["--length", "50m"], "--length describes"),
                        (["--seed", "3"], "--seed describes"),
                        (["--length", "500m", "--seed", "3"], "--length and --seed")):
        res = run_in(["road", "--profile", files["profile"], "--speed", "20m/s", *extra,
                    "-o", "prof.h5"], tmp_path)
        _assert_refused(res, text, "whole profile")
        assert sorted(os.listdir(tmp_path)) == []
    assert snapshot(files["dir"]) == before


@pytest.mark.parametrize("value", ["none", "0mm", "0"])
def test_servo_error_off_is_the_one_way_to_switch_it_off(value):
    """As for the factors: ``off`` switches the servo-error check off, ``none`` or a zero is
    refused in one line that names the option and the way."""
    from rpc.cli._safety import safety_from_options
    from rpc.iteration import IterationError

    with pytest.raises(IterationError, match=r"--abort-servo-error .*'off'"):
        safety_from_options((), "2", value, "1.5", "0.2s")
    assert safety_from_options((), "2", "off", "1.5", "0.2s").servo_error_m is None


def test_compare_of_one_law_makes_no_claim_about_the_other():
    """``rpc compare --methods classic`` printed "improved <= classic / 2: does not hold" about a
    law that never ran: with no controller run under both laws the verdict is "not measured"
    (JSON null), and with both it is still measured."""
    from rpc.campaigns._compare_report import half_verdict
    from rpc.campaigns.compare import CompareResult

    def run(method, n2):
        return {"controller": "nlc", "speed": "55mph", "method": method,
                "iterations_to_5pct": n2, "iterations_to_2pct": n2}
    task = {"distortion_db": None, "identify_time_s": 0.0}
    one = CompareResult([{**task, "runs": [run("classic", 5)]}], {}, 0.0).goals()
    assert one["improved_half_holds"] is None and one["improved_half_of_classic"] == []
    assert half_verdict(one["improved_half_holds"]) == "not measured (run both laws)"
    for improved, holds in ((2, True), (4, False)):
        both = CompareResult([{**task, "runs": [run("classic", 5), run("improved", improved)]}], {},
                             0.0).goals()
        assert both["improved_half_holds"] is holds
    assert half_verdict(True) == "holds" and half_verdict(False) == "does not hold"


def test_identify_narrow_band_with_a_target_blames_the_band(tmp_path, files):
    """With ``--target`` the narrow band was reported as the target's fault ("record too short");
    the line names the band and what to do."""
    res = run_in(["identify", "--controller", "nlc", "--rig", "ideal", "--band", "10-10.001Hz",
                  "--target", files["target"], "--realisations", "2", "--no-plots", "-o", "frf.h5"],
                 tmp_path)
    line = _assert_refused(res, "10-10.001 Hz", "widen the band")
    assert "too short" not in line and files["target"].name not in line


def test_signal_floor_is_the_labs_datasheet_not_the_simulator():
    """The no-signal rule uses the transducers' datasheet resolution, which the simulated rig
    models with the same classes: the two agree, and the rule does not read the simulator's
    imperfections file (a lab has its sensors' datasheets, not the simulator's)."""
    import inspect

    import rpc.targets as targets
    from plant.imperfections import default_imperfections

    imp = default_imperfections()
    assert targets.signal_floor("m/s^2") == imp.accelerometer_noise_rms
    assert targets.signal_floor("rad/s2") == imp.accelerometer_noise_rms
    assert targets.signal_floor("m") == imp.lvdt_noise_rms
    assert targets.signal_floor("Pa") == imp.pressure_noise_rms
    assert targets.signal_floor("N") is None
    assert "imperfections" not in inspect.getsource(targets.signal_floor).split('"""')[-1]
