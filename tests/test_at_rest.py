"""Issue 15: drives at rest (taper), TRAC, the drive file as a product, old run files."""

from __future__ import annotations

import numpy as np
import pytest

from plant.channels import SPINDLE_CHANNELS, drive_channels
from plant.signals import TimeHistory
from rpc.iteration import IterationError, IterationSettings, check_drive, iterate
from rpc.iteration._metrics import trac
from rpc.iteration._taper import at_rest, smoothstep, taper_window

from test_iterate import FS, STAND_IN, LinearRig, _target


# -- TRAC ----------------------------------------------------------------------------------------
def test_trac_known_signals():
    t = np.arange(4096) / FS
    x = np.sin(2 * np.pi * 3 * t)
    assert trac(x, x)[0] == pytest.approx(1.0)
    assert trac(x, 2.5 * x)[0] == pytest.approx(1.0)
    assert trac(x, -0.1 * x)[0] == pytest.approx(1.0)
    assert trac(x, np.cos(2 * np.pi * 3 * t))[0] == pytest.approx(0.0, abs=1e-12)
    assert trac(x, np.zeros_like(x))[0] == 0.0
    two = trac(np.vstack([x, x]), np.vstack([x, x + np.cos(2 * np.pi * 3 * t)]))
    assert two[0] == pytest.approx(1.0) and two[1] == pytest.approx(0.5)


# -- the window ----------------------------------------------------------------------------------
def test_smoothstep_value_and_two_derivatives_vanish_at_the_ends():
    h = 1e-4
    for t0, v in ((0.0, 0.0), (1.0, 1.0)):
        assert smoothstep(t0) == v
    d1 = (smoothstep(h) - smoothstep(0.0)) / h
    d2 = (smoothstep(2 * h) - 2 * smoothstep(h) + smoothstep(0.0)) / h ** 2
    assert abs(d1) < 1e-6 and abs(d2) < 1e-2
    w = taper_window(100, 10)
    assert w[0] == 0 and w[-1] == 0 and np.all(w[10:90] == 1) and np.all(np.diff(w[:11]) > 0)


def test_taper_setting_validated():
    assert IterationSettings().taper_s == 1.0
    assert IterationSettings(taper_s=0).taper_s == 0.0
    for bad in (-0.5, 11.0, float("nan"), "x"):
        with pytest.raises(IterationError, match="taper"):
            IterationSettings(taper_s=bad)


def test_check_drive_reports_and_refuses_a_drive_not_at_rest():
    t = np.arange(2048) / FS
    u = np.array([1e-3 * np.cos(2 * np.pi * 2 * t)] * 4)        # starts at 1 mm
    chk = check_drive(u, FS, 0.125)
    assert not chk["ok"] and not chk["at_rest"]["ok"] and chk["over"][0].startswith("not at rest")
    assert check_drive(u, FS, 0.125, require_rest=False)["ok"]
    rested = u * taper_window(u.shape[1], 512)
    assert check_drive(rested, FS, 0.125)["ok"] and check_drive(rested, FS, 0.125)["at_rest"]["ok"]


# -- every drive played is at rest (simulated loop) ------------------------------------------------
@pytest.mark.parametrize("taper_s", [1.0, 0.5, 0.0])
def test_every_drive_played_starts_and_ends_at_rest(taper_s):
    rig = LinearRig()
    res = iterate(_target(rig), frf=rig.frf(), simulate=rig, method="improved", tol_pct=1e-9,
                  max_iter=4, taper_s=taper_s, **STAND_IN)
    assert rig.drives and res.limits_ok
    rests = [at_rest(d, FS) for d in rig.drives]
    if taper_s > 0:          # this fails when the taper is switched off (the case below)
        assert all(r["ok"] for r in rests), [r["over"] for r in rests]
        assert all(d.shape[1] == 4 * int(FS) + 2 * int(taper_s * FS) for d in rig.drives)
        assert res.meta["error_window_s"] == [taper_s, taper_s + 4.0]
        assert at_rest(res.drive.data, FS)["ok"] and res.test_part(res.drive).n_samples == 4 * int(FS)
    else:                    # the periodic inverse: the drive wraps around, not at rest
        assert not any(r["ok"] for r in rests)
    assert all(0.0 <= v <= 1.0 + 1e-12 for h in res.history for v in h["trac"].values())


# -- every drive played is at rest (external loop) -------------------------------------------------
@pytest.mark.parametrize("taper_s", [1.0, 0.0])
def test_external_drives_and_identification_drive_at_rest(tmp_path, taper_s):
    from rpc.lab import iterate_external, write_identification_drive
    from rpc.io import read_timehistory_any, write_timehistory_any

    rig = LinearRig()
    tg = _target(rig)
    lab, run = tmp_path / "lab", tmp_path / "run.h5"
    cfg = IterationSettings(tol_pct=1e-9, max_iter=3, taper_s=taper_s)
    step = iterate_external(tg, cfg, directory=lab, state_path=run, frf=rig.frf())
    for k in (1, 2):
        assert step.status == "waiting"
        d = read_timehistory_any(lab / f"drive_{k:03d}.drv")
        assert d.n_samples == tg.n_samples + 2 * int(round(taper_s * FS))
        assert at_rest(d.data, d.fs)["ok"] is (taper_s > 0)
        y = rig.response(d.data)
        write_timehistory_any(lab / f"response_{k:03d}.rsp",
                              TimeHistory(y, FS, SPINDLE_CHANNELS, ("m/s^2",) * 4))
        step = iterate_external(tg, cfg, directory=lab, state_path=run)
    assert step.result.history[0]["trac"] and step.result.meta["taper_s"] == taper_s
    p, _ = write_identification_drive(tmp_path / "ident", duration=4.0, n_realisations=1)
    ex = read_timehistory_any(p)
    assert at_rest(ex.data, ex.fs)["ok"]


# -- the drive file --------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".drv", ".rsp", ".h5", ".csv"])
def test_drive_file_round_trip_with_its_check(tmp_path, suffix):
    from rpc.lab.drivefile import drive_check_record, read_drive_check, write_drive_file
    from rpc.io import read_timehistory_any

    t = np.arange(4096) / FS
    u = np.array([2e-3 * np.sin(2 * np.pi * f * t) for f in (1.0, 1.5, 2.0, 2.5)]) * taper_window(4096, 1024)
    d = TimeHistory(u, FS, drive_channels(), ("m",) * 4)
    chk = drive_check_record(d, 0.125, taper_s=1.0, error_window_s=[1.0, 3.0])
    assert chk["ok"] and chk["limits_ok"] and chk["at_rest"]
    p = write_drive_file(tmp_path / f"d{suffix}", d, chk)
    back = read_timehistory_any(p)
    assert back.names == d.names and back.n_samples == d.n_samples and back.fs == FS
    assert np.allclose(back.data, u, atol=1e-6)
    got = read_drive_check(p)
    assert got["limits_ok"] is True and got["at_rest"] is True
    assert np.allclose(got["peak_position_m"], chk["peak_position_m"], rtol=1e-5)
    assert np.allclose(got["end_velocity_mps"], chk["end_velocity_mps"], rtol=1e-5, atol=1e-12)
    assert got["taper_s"] == 1.0 and np.allclose(got["error_window_s"], [1.0, 3.0])


@pytest.mark.slow
@pytest.mark.rig
def test_iterate_cli_drive_option(tmp_path):
    from click.testing import CliRunner

    from rpc.cli import main
    from rpc.lab.drivefile import read_drive_check
    from rpc.identify import identify_rig, write_identification
    from rpc.io import read_timehistory_any
    from rpc.targets import make_road_target, write_road_target

    road = tmp_path / "road.h5"
    write_road_target(road, make_road_target(length_m=200.0))
    frf = tmp_path / "frf.h5"
    write_identification(identify_rig("nlc", rig="ideal", target=str(road), n_realisations=2), frf, plots=False)
    res = CliRunner().invoke(main, ["iterate", "--target", str(road), "--frf", str(frf), "--drive",
                                    str(tmp_path / "d.drv"), "-o", str(tmp_path / "run.h5"), "--tol", "5%",
                                    "--rig", "ideal"])       # the rig the FRF was identified on
    assert res.exit_code == 0, res.output
    assert "TRAC" in res.output and "error measured on 1.000-" in res.output and "at rest" in res.output
    for ch in SPINDLE_CHANNELS:                      # the summary has a line per channel
        assert sum(line.startswith(f"  {ch} ") for line in res.output.splitlines()) == 1, ch
    d = read_timehistory_any(tmp_path / "d.drv")
    assert at_rest(d.data, d.fs)["ok"]
    chk = read_drive_check(tmp_path / "d.drv")
    assert chk["limits_ok"] and chk["at_rest"] and chk["taper_s"] == 1.0
    again = CliRunner().invoke(main, ["iterate", "--target", str(road), "--frf", str(frf), "--drive",
                                      str(tmp_path / "d.drv"), "-o", str(tmp_path / "run2.h5"), "--rig", "ideal"])
    assert again.exit_code == 3                      # the drive file exists


# -- old run files (no trac, no taper) -------------------------------------------------------------
def test_old_run_file_without_trac_resumes(tmp_path):
    from rpc.io import read_run, write_run

    rig = LinearRig()
    tg = _target(rig)
    path = tmp_path / "run.h5"
    kw = dict(frf=rig.frf(), simulate=rig, tol_pct=1e-9, taper_s=0, **STAND_IN)
    iterate(tg, max_iter=2, state_path=path, **kw)
    old = read_run(path)            # make it a run file of before issue 15
    meta = dict(old.meta)
    meta["history"] = [{k: v for k, v in h.items() if k != "trac"} for h in meta["history"]]
    meta["settings"] = {k: v for k, v in meta["settings"].items() if k not in ("taper_s", "error_window_s")}
    write_run(path, arrays=old.arrays, signals=old.signals, meta=meta, force=True)
    with pytest.raises(IterationError, match="taper"):
        iterate(tg, max_iter=3, state_path=path, resume=True, **{**kw, "taper_s": 1.0})
    res = iterate(tg, max_iter=3, state_path=path, resume=True, **kw)
    assert res.iterations == 3 and res.records[0].trac is None and res.records[2].trac is not None
    assert "trac" not in res.history[0] and set(res.history[2]["trac"]) == set(SPINDLE_CHANNELS)


# -- a record length with a large prime factor: rest added up to a fast FFT length ------------
def test_record_length_pads_a_slow_or_long_record_only(monkeypatch):
    from scipy.fft import next_fast_len

    from rpc.iteration._taper import FFT_MAX_WORK, LONG_RECORD, largest_prime_factor, record_length

    assert [largest_prime_factor(n) for n in (1, 2, 12, 6054, 3688119)] == [1, 2, 3, 1009, 5939]
    assert FFT_MAX_WORK == 1e9 and LONG_RECORD == 2 ** 17
    assert record_length(23122, 1024) == 23122                     # the default road: 2 11 1051
    assert record_length(618684, 1024) == 622080                   # 10 min: longer than LONG_RECORD
    assert record_length(560377, 1024) == 562500                   # 499 x 1123: 472 -> 32 ms an FFT
    assert record_length(2 ** 17 + 1, 1024) == next_fast_len(2 ** 17 + 1, real=True)
    assert record_length(65041, 1024) == 65041                     # the profile at 20 mph: short
    assert record_length(3688119, 1024) == 3732480                 # 60 min: 4.8 s -> 0.7 s an FFT
    assert record_length(3688119, 0) == 3688119                     # taper off: the periodic record
    monkeypatch.setattr("rpc.iteration._taper.FFT_MAX_WORK", 1e6)
    assert record_length(6054, 1024) == 6075 and largest_prime_factor(6075) <= 5


def test_padded_record_rests_after_the_lead_out(monkeypatch):
    """A span of 6054 = 6 x 1009 samples gets 21 samples of rest: every drive played is 6075
    samples long, at rest at both ends and zero after the lead-out; the metrics are on the
    target's span and follow the unpadded record's (the periodic stand-in with a tapered
    target: errors within 1.5 % of each other, measured; 5 % allowed)."""
    from test_iterate import _drive

    monkeypatch.setattr("rpc.iteration._taper.FFT_MAX_WORK", 1e6)    # 6054 x 1009 = 6.1e6 above it
    rig = LinearRig()
    n_t = 6054 - 2048
    yt = TimeHistory(rig.response(_drive(seconds=n_t / FS)), FS, SPINDLE_CHANNELS, ("m/s^2",) * 4)
    assert yt.n_samples == n_t
    res = iterate(yt, frf=rig.frf(), simulate=rig, method="improved", tol_pct=1e-9, max_iter=4,
                  taper_s=1.0, **STAND_IN)
    assert rig.drives and res.limits_ok
    assert all(d.shape[1] == 6075 for d in rig.drives)
    assert all(at_rest(d, FS)["ok"] and not np.any(d[:, 6054:]) for d in rig.drives)
    assert res.meta["error_window_s"] == [1.0, 1.0 + n_t / FS]
    assert res.test_part(res.drive).n_samples == n_t and res.test_part(res.responses).n_samples == n_t
    err = np.array([h["max_error_pct"] for h in res.history])
    monkeypatch.setattr("rpc.iteration._taper.FFT_MAX_WORK", 1e12)       # the record unpadded
    rig2 = LinearRig()
    ref = iterate(yt, frf=rig2.frf(), simulate=rig2, method="improved", tol_pct=1e-9, max_iter=4,
                  taper_s=1.0, **STAND_IN)
    assert all(d.shape[1] == 6054 for d in rig2.drives)
    ref_err = np.array([h["max_error_pct"] for h in ref.history])
    assert np.max(np.abs(err - ref_err) / ref_err) < 0.05
