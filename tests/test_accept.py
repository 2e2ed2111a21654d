"""Acceptance on damage (issue 27, point 2): ``rpc iterate --accept``, ``IterationSettings(accept=)``.

On the linear stand-in of tests/test_iterate.py with the taper off (its periodic problem) and an
FRF 1.5 x the stand-in's, the classic law at gain 0.5 scales the response by
``s_k = 1 - (1/3)^k`` uniformly: the rms error is 33.3, 22.2, 14.8, 9.88, 6.58, 4.39, 2.93,
1.95 % and the pseudo-damage ratio (m = 5) ``s_k^5`` 0.13, 0.29, 0.45, 0.60, 0.71, 0.80, 0.86,
0.91 at drives 1-8: ``rms<=10%`` holds from drive 4, ``damage=0.9-1.1`` from drive 8.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from identification._frf import FrequencyResponse
from plant.channels import SPINDLE_CHANNELS
from plant.signals import TimeHistory
from rpc.iteration import IterationError, IterationSettings, iterate, parse_accept
from rpc.iteration._accept import acceptance_summary
from test_iterate import FS, STAND_IN, LinearRig, _target

SLOW = "rms<=10%,damage=0.9-1.1"        # rms holds from drive 4, damage from drive 8


def _slow_frf(rig: LinearRig) -> FrequencyResponse:
    f = rig.frf()
    return FrequencyResponse(f.freq, 1.5 * f.H, f.input_names, f.input_units, f.output_names,
                             f.output_units, estimator="exact")


def _run(accept=None, **kw):
    rig = LinearRig()
    opts = dict(method="classic", gain=0.5, max_iter=10, taper_s=0)
    opts.update(kw)
    return iterate(_target(rig), frf=_slow_frf(rig), simulate=LinearRig(), accept=accept, **opts, **STAND_IN)


# -- the criteria ------------------------------------------------------------------------------
@pytest.mark.parametrize("spec, text", [
    ("", "no criteria"),
    ("rms<=2", "needs a '%'"),
    ("rms=2%", "given with '<='"),
    ("rms<=30%", "above 20 %"), ("rms<=2%,rms[spindle_FL_acc]<=25%", "25 % is above 20 %"),
    ("damage=0.8", "LOW-HIGH"),
    ("damage=1.25-0.8", "0 < low < high"),
    ("damage(m=0)=0.8-1.25", "exponent"),
    ("damage<=1.2", "given with '='"),
    ("peak<=-1%", "above 0"),
    ("psd<=3%", "unknown criterion 'psd'"),
    ("damage=0.8-1.25,damage=0.9-1.1", "given twice"),
    ("damage[spindle_XX_acc]=0.8-1.25", "unknown channel 'spindle_XX_acc'"),
    ("rms<=2%,,peak<=5%", "empty item"),
])
def test_bad_criteria_refused_in_one_place_naming_the_item(spec, text):
    with pytest.raises(IterationError, match=text) as exc:
        IterationSettings(accept=spec)
    assert "\n" not in str(exc.value) and str(exc.value).startswith("--accept '")
    rig = LinearRig()
    with pytest.raises(IterationError, match=text):
        iterate(_target(rig), frf=rig.frf(), simulate=rig, accept=spec, **STAND_IN)
    assert rig.calls == 0


def test_tolerance_is_the_rms_criterion_and_both_must_agree():
    s = IterationSettings(accept="damage=0.8-1.25", tol_pct=3.0)
    assert s.tol_pct == 3.0 and s.accept["rms"].limit == 3.0
    assert IterationSettings(accept="damage=0.8-1.25").accept.text() == "rms<=2%,damage=0.8-1.25"
    s = IterationSettings(accept="rms<=5%,damage=0.8-1.25")
    assert s.tol_pct == 5.0
    assert IterationSettings(accept="rms<=5%", tol_pct=5.0).tol_pct == 5.0
    with pytest.raises(IterationError, match="differs from the tolerance 2 %"):
        IterationSettings(accept="rms<=5%", tol_pct=2.0)
    assert IterationSettings().tol_pct == 2.0 and IterationSettings().accept is None


def test_per_channel_windows_and_exponents():
    acc = parse_accept("damage=0.8-1.25, damage[spindle_FL_acc]=0.95-1.05, damage(m=3)[spindle_RL_acc]=0.5-2,"
                       "peak<=10%")
    assert acc.names == ("peak", "damage", "damage(m=3)")
    assert acc.text() == ("peak<=10%,damage=0.8-1.25,damage[spindle_FL_acc]=0.95-1.05,"
                          "damage(m=3)[spindle_RL_acc]=0.5-2")
    assert parse_accept(acc.text()) == acc                 # the canonical text reads back
    chans = SPINDLE_CHANNELS
    ratio = {"spindle_FL_acc": 0.9, "spindle_FR_acc": 0.85, "spindle_RR_acc": 1.2, "spindle_RL_acc": 1.0}
    metrics = {"error_pct": dict.fromkeys(chans, 1.0), "peak_error_pct": dict(zip(chans, (1.0, -12.0, 3.0, 2.0))),
               "damage_ratio": {c: {"m3": 0.4 if c == "spindle_RL_acc" else 1.0, "m5": r} for c, r in ratio.items()}}
    got = acc.evaluate(metrics, chans)
    # FL's own window 0.95-1.05 refuses 0.9, which the all-channel window would take
    assert got["damage"] == {"holds": False, "worst": 0.9, "channel": "spindle_FL_acc", "limit": [0.95, 1.05],
                             "unit": "ratio", "m": 5.0}
    assert got["peak"]["holds"] is False and got["peak"]["worst"] == 12.0 and got["peak"]["channel"] == "spindle_FR_acc"
    # m = 3 is checked on RL only (the only channel given a window there)
    assert got["damage(m=3)"]["holds"] is False and got["damage(m=3)"]["channel"] == "spindle_RL_acc"
    metrics["damage_ratio"]["spindle_FL_acc"]["m5"] = 1.0
    assert acc.evaluate(metrics, chans)["damage"]["holds"] is True


# -- the run -------------------------------------------------------------------------------------
def test_rms_met_first_is_not_converged_until_damage_holds():
    plain = _run(tol_pct=10.0)
    assert plain.converged and plain.iterations == 4           # rms alone: converged at drive 4
    res = _run(SLOW)
    assert res.converged and res.iterations == 8, res.message
    acc = [h["acceptance"] for h in res.history]
    assert [a["rms"]["holds"] for a in acc] == [False] * 3 + [True] * 5
    assert [a["damage"]["holds"] for a in acc] == [False] * 7 + [True]
    for h in res.history:       # the worst damage ratio is the record's m5 ratio (one computation)
        worst = min(h["damage_ratio"].values(), key=lambda d: d["m5"])["m5"]
        assert h["acceptance"]["damage"]["worst"] == worst
        assert h["acceptance"]["rms"]["worst"] == h["max_error_pct"]
    s = res.summary()
    assert s["last_to_hold"] == "damage" and s["held_from"] == {"rms": 4, "damage": 8}
    assert s["accept"]["spec"] == SLOW
    assert "damage" in res.message and "within 0.9-1.1" in res.message
    json.dumps(s)
    # a run short of drives names what does not hold, and no criterion as the last to hold
    short = _run(SLOW, max_iter=5)
    assert not short.converged and short.summary()["last_to_hold"] is None
    assert "damage" in short.message and "outside 0.9-1.1" in short.message and "(rms holds)" in short.message


def test_last_to_hold_is_the_criterion_that_held_latest():
    def rec(k, **holds):
        return {"iteration": k, "acceptance": {n: {"holds": v} for n, v in holds.items()}}
    hist = [rec(1, rms=False, peak=True, damage=False), rec(2, rms=True, peak=False, damage=True),
            rec(3, rms=True, peak=True, damage=True), rec(4, rms=True, peak=True, damage=True)]
    assert acceptance_summary(hist) == {"last_to_hold": "peak", "held_from": {"rms": 2, "peak": 3, "damage": 2}}
    # equals: the later in the order rms, peak, damage
    assert acceptance_summary(hist[2:])["last_to_hold"] == "damage"
    assert acceptance_summary(hist[:2])["last_to_hold"] is None


def test_another_exponent_is_computed_where_the_metrics_are():
    res = _run("rms<=10%,damage(m=4)=0.5-2")
    h = res.history[-1]
    # a uniform scale s of the response: every ratio is s^m, so m4 = m5^(4/5) (to 1e-6: the
    # Tikhonov term and rounding make the scale uniform to ~1e-8, not exactly)
    for d in h["damage_ratio"].values():
        assert set(d) == {"m3", "m5", "m8", "m4"}
        assert d["m4"] == pytest.approx(d["m5"] ** 0.8, rel=1e-6)
    assert h["acceptance"]["damage(m=4)"]["m"] == 4.0


def test_without_accept_the_run_is_unchanged():
    plain = _run(tol_pct=10.0)
    same = _run("rms<=10%")             # the same criterion, stated
    assert plain.iterations == same.iterations == 4
    assert plain.history == [{k: v for k, v in h.items() if k != "acceptance"} for h in same.history]
    text = json.dumps({k: v for k, v in plain.summary().items() if k != "run_time_s"})
    assert not any(f'"{k}"' in text for k in ("accept", "acceptance", "last_to_hold", "held_from"))
    assert plain.message == "converged in 4 iterations: max rms error 9.88 % <= 10 %"
    assert [set(h) for h in plain.history] == [set(h) for h in _run(tol_pct=10.0, max_iter=4).history]


def test_run_file_records_acceptance_and_resume_refuses_other_criteria(tmp_path):
    from rpc.io import read_run

    full = _run(SLOW)
    path = tmp_path / "run.h5"
    _run(SLOW, max_iter=5, state_path=path)
    meta = read_run(path).meta
    assert meta["settings"]["accept"]["spec"] == SLOW and meta["last_to_hold"] is None
    assert meta["held_from"] == {"rms": 4, "damage": None}
    assert meta["history"][3]["acceptance"]["rms"]["holds"] is True
    before = path.read_bytes()
    for other, kw in (("rms<=10%,damage=0.8-1.25", {}), (None, dict(tol_pct=10.0))):
        with pytest.raises(IterationError, match="accept") as exc:
            _run(other, state_path=path, resume=True, **kw)
        assert "\n" not in str(exc.value)
    assert path.read_bytes() == before
    rest = _run(SLOW, state_path=path, resume=True)
    assert rest.history == full.history and rest.converged
    assert read_run(path).meta["last_to_hold"] == "damage"
    plain = tmp_path / "plain.h5"           # a run without criteria refuses to go on with them
    _run(tol_pct=10.0, max_iter=2, state_path=plain)
    assert "accept" not in read_run(plain).meta["settings"] and "last_to_hold" not in read_run(plain).meta
    with pytest.raises(IterationError, match="accept"):
        _run(SLOW, state_path=plain, resume=True)


# -- the command -------------------------------------------------------------------------------
def rpc(*args):
    from rpc.cli import main
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize("args, text", [
    (["--accept", "damage=0.8"], "--accept 'damage=0.8': a damage window is LOW-HIGH"),
    (["--accept", "rms<=2%,dmg=0.8-1.2"], "unknown criterion 'dmg'"),
    (["--tol", "3%", "--accept", "rms<=2%"], "differs from the tolerance 3 %"),
])
def test_cli_refuses_bad_criteria_in_one_line(tmp_path, args, text):
    out = tmp_path / "run.h5"
    res = rpc("iterate", *args, "-o", out)
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1 and text in lines[0] and "Traceback" not in res.output
    assert not out.exists()


def test_external_loop_honours_the_criteria_and_prints_them(tmp_path):
    """``rpc iterate --external`` with the stand-in as the lab's rig: drive 4 meets rms, the loop
    goes on until damage holds at drive 8, and the command prints each criterion."""
    from rpc.io import read_timehistory_any, write_frf, write_signals, write_timehistory_any

    rig = LinearRig()
    tpath, fpath, lab, run = tmp_path / "t.h5", tmp_path / "frf.h5", tmp_path / "lab", tmp_path / "run.h5"
    write_signals(tpath, {"responses": _target(rig)})
    write_frf(fpath, _slow_frf(rig))
    args = ["iterate", "--target", tpath, "--frf", fpath, "--external", lab, "--taper", "0",
            "--accept", SLOW, "--max-iter", 10, "-o", run]
    codes = []
    for k in range(1, 11):
        res = rpc(*args)
        codes.append(res.exit_code)
        if res.exit_code != 5:
            break
        d = read_timehistory_any(lab / f"drive_{k:03d}.drv")
        write_timehistory_any(lab / f"response_{k:03d}.h5",
                              TimeHistory(rig.response(d.data), FS, SPINDLE_CHANNELS, ("m/s^2",) * 4))
    assert codes == [5] * 8 + [0], (codes, res.output)
    assert "accept damage" in res.stdout and "holds from drive 8" in res.stdout
    assert "accept rms" in res.stdout and "holds from drive 4" in res.stdout
    assert "last criterion to hold: damage (from drive 8)" in res.stdout
    summary = json.loads(rpc(*args, "--json").stdout)
    assert summary["last_to_hold"] == "damage" and summary["held_from"] == {"rms": 4, "damage": 8}
    assert np.isfinite(summary["history"][-1]["acceptance"]["damage"]["worst"])
