"""Pre-play checks and abort levels (issue 15): the ramp to rest, the kernel's abort (right channel,
right time, the rig at rest, one line), the prediction against what was played, the refusal
before play, aborts through the iteration and the command line.

Every rig here is built explicitly as the ideal or the realistic rig, so the numbers do not depend
on which rig is the default."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from innerloop import NLC, PID, AbortLevels, Rig, RigAbortError, RigLimitError, make_rig
from innerloop.abort import parse_abort_level, rig_channel
from plant.channels import CORNERS, PLATE_CHANNELS, SPINDLE_CHANNELS, drive_channels
from plant.drive import ramp_to_rest
from plant.signals import TimeHistory
from rpc.iteration import IterationError, PlaySafety, iterate

from test_iterate import STAND_IN, LinearRig, _target

FS = 1024.0


def _drive(seconds: float = 3.0, amp: float = 0.02, f0: float = 2.0) -> TimeHistory:
    """Four sines (m), 90 degrees apart, faded in and out over 0.5 s (at rest at both ends)."""
    t = np.arange(int(seconds * FS)) / FS
    fade = np.clip(np.minimum(t, t[-1] - t) / 0.5, 0, 1)
    fade = fade ** 3 * (10 - 15 * fade + 6 * fade ** 2)
    data = np.array([amp * np.sin(2 * np.pi * f0 * t + j * np.pi / 2) * fade for j in range(4)])
    return TimeHistory(data, FS, drive_channels(), ("m",) * 4)


# -- the ramp to rest ------------------------------------------------------------------------------
def test_ramp_to_rest_starts_at_the_state_and_ends_at_rest():
    from rpc.iteration._taper import smoothstep

    rate, T = 5000.0, 0.2
    start = np.array([[0.01, 0.4, 15.0], [-0.02, 0.0, 0.0], [0.0, -0.3, 0.0], [0.0, 0.0, -20.0]])
    r = ramp_to_rest(start, T, rate, int(0.5 * rate))
    np.testing.assert_allclose(r[0, :, :3], start, atol=1e-12)
    assert np.all(r[int(T * rate):, :, :3] == 0.0)                 # at rest from T on
    # the derivatives are the position's (central differences, O(h^2): 1e-4 relative)
    for order in (1, 2):
        d = np.gradient(r[:, :, order - 1], 1 / rate, axis=0)[5:int(T * rate) - 5]
        np.testing.assert_allclose(d, r[5:int(T * rate) - 5, :, order], atol=1e-3 * np.abs(r[:, :, order]).max())
    # displaced at rest: the taper's smoothstep, reversed
    tau = np.arange(int(T * rate)) / (T * rate)
    np.testing.assert_allclose(r[:int(T * rate), 1, 0], -0.02 * (1 - smoothstep(tau)), atol=1e-12)


# -- the kernel's abort ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def nlc_rig():
    return Rig(NLC.paper_road())                 # the ideal rig, explicitly


@pytest.fixture(scope="module")
def full_run(nlc_rig):
    return nlc_rig.simulate(_drive())


def test_abort_at_the_right_channel_and_time_and_the_rig_ends_at_rest(nlc_rig, full_run):
    acc = full_run.outputs["spindle_RR_acc"]
    level = 0.5 * float(np.max(np.abs(acc)))
    k0 = int(np.flatnonzero(np.abs(acc) > level)[0])            # the first sample over, unchecked run
    other = {c: 10 * float(np.max(np.abs(full_run.outputs[c]))) for c in SPINDLE_CHANNELS if c != "spindle_RR_acc"}
    with pytest.raises(RigAbortError) as ei:
        nlc_rig.simulate(_drive(), abort=AbortLevels({"spindle_RR_acc": level, **other}, ramp_s=0.2, hold_s=0.5))
    e = ei.value
    assert isinstance(e, RigLimitError) and e.channel == "spindle_RR_acc" and e.corner == "RR"
    assert e.time == pytest.approx(k0 / nlc_rig.fs, abs=1e-12)
    assert abs(e.value) > level == e.level
    msg = str(e)
    assert "\n" not in msg and "spindle_RR_acc" in msg and f"t = {k0 / nlc_rig.fs:.4f} s" in msg
    assert f"{level:.4g} m/s^2" in msg and "ramped down to rest in 0.2 s" in msg
    p = e.partial
    # the record up to the abort is the unchecked run's, bit for bit; then 0.2 s ramp + 0.5 s hold
    np.testing.assert_array_equal(p.outputs.data[:, :k0 + 1], full_run.outputs.data[:, :k0 + 1])
    assert p.outputs.n_samples == k0 + 1 + int(round(0.7 * nlc_rig.fs)) + 1
    assert p.meta["abort"]["sample"] == k0
    # the command ends at rest, the plates follow it (NLC tracks to microns)
    assert np.all(p.reference.data[:, -int(0.5 * nlc_rig.fs):] == 0.0)
    for c in CORNERS:
        assert abs(p.outputs[f"plate_{c}_pos"][-1]) < 1e-5 and abs(p.outputs[f"plate_{c}_vel"][-1]) < 1e-4
    # the command is continuous through the abort: no step in position or velocity
    x = p.reference.data[:, k0 - 2:k0 + 3]
    assert np.max(np.abs(np.diff(x, axis=1))) < 2 * np.max(np.abs(np.diff(full_run.reference.data, axis=1)))


def test_levels_never_reached_change_nothing(nlc_rig, full_run):
    big = AbortLevels({c: 1e3 for c in SPINDLE_CHANNELS}, servo_error=0.1)
    res = nlc_rig.simulate(_drive(), abort=big)
    np.testing.assert_array_equal(res.outputs.data, full_run.outputs.data)
    np.testing.assert_array_equal(res.final_state, full_run.final_state)


def test_servo_error_abort_names_the_actuator():
    rig = Rig(PID.paper_road())                     # ideal; PID lags its command by ~mm at 2 Hz
    full = rig.simulate(_drive())
    se = np.array([np.abs(full.reference.data[j] - full.outputs[f"plate_{c}_pos"]) for j, c in enumerate(CORNERS)])
    level = 0.5 * se.max()
    first = [int(np.flatnonzero(row > level)[0]) if np.any(row > level) else 10 ** 9 for row in se]
    j0 = int(np.argmin(first))
    with pytest.raises(RigAbortError) as ei:
        rig.simulate(_drive(), abort=AbortLevels(servo_error=level))
    e = ei.value
    assert e.channel == f"servo_error_{CORNERS[j0]}" and e.time == pytest.approx(first[j0] / rig.fs)
    assert f"servo error |x_d - x_p| of actuator {CORNERS[j0]}" in str(e) and "mm" in str(e)


@pytest.mark.slow
def test_realistic_rig_aborts_and_ramps_down():
    rig = make_rig(PID.paper_road(), "realistic", seed=3)
    with pytest.raises(RigAbortError) as ei:
        rig.simulate(_drive(), abort=AbortLevels({"spindle_FL_acc": 0.5}))
    p = ei.value.partial
    assert ei.value.channel == "spindle_FL_acc" and p.meta["rig"] == "realistic"
    assert np.all(p.reference.data[:, -10:] == 0.0)
    assert max(abs(p.outputs[c][-1]) for c in PLATE_CHANNELS) < 5e-4   # PID at rest, sensor noise


@pytest.mark.parametrize("kw, text", [
    (dict(responses={"spindle_XX_acc": 1.0}), "unknown channel"),
    (dict(responses={"spindle_FL_acc": -1.0}), "positive and finite"),
    (dict(servo_error=[1e-3, 1e-3]), "one level or four"),
    (dict(servo_error=0.0), "positive"),
    (dict(ramp_s=0.0), "ramp_s"),
])
def test_abort_levels_are_checked(kw, text):
    from plant.parameters import ParameterError
    with pytest.raises(ParameterError, match=text):
        AbortLevels(**kw)


def test_abort_level_text():
    assert parse_abort_level("fl_spindle_acc=40m/s^2") == ("spindle_FL_acc", 40.0)
    assert parse_abort_level("chamber_RR_pt=20MPa") == ("chamber_RR_pt", 2e7)
    assert parse_abort_level("SPINDLE_rl_ACC=2g")[1] == pytest.approx(19.6133)
    assert rig_channel("rr_plate_pos") == "plate_RR_pos"
    for bad, text in (("spindle_FL_acc", "CHANNEL=LEVEL"), ("spindle_FL_acc=3mm", "unknown unit"),
                      ("nothing=3g", "unknown channel")):
        with pytest.raises(ValueError, match=text):
            parse_abort_level(bad)


# -- through the iteration (linear stand-in: no rig checks in the loop) ----------------------------
def test_predicted_peaks_agree_with_played_on_a_linear_rig():
    rig = LinearRig()
    res = iterate(_target(rig), frf=rig.frf(), simulate=rig, max_iter=4, tol_pct=1e-6, **STAND_IN)
    first, later = res.history[0]["preplay"], res.history[1:]
    assert first["basis"] == "frf" and all(h["preplay"]["basis"] == "played + frf step" for h in later)
    # the exact FRF, interpolated linearly from its 0.25 Hz grid onto the record's: within 3 %
    for c in SPINDLE_CHANNELS:
        assert first["predicted_peak"][c] == pytest.approx(first["played_peak"][c], rel=0.03)
        for h in later:    # the step from a played drive: the interpolation error only on the step
            p = h["preplay"]
            assert p["predicted_peak"][c] == pytest.approx(p["played_peak"][c], rel=0.005)
            assert p["predicted_rms"][c] == pytest.approx(p["played_rms"][c], rel=0.005)


def test_preplay_refusal_happens_without_playing():
    rig = LinearRig()
    tg = _target(rig)
    low = 0.8 * float(np.max(np.abs(tg["spindle_RL_acc"])))
    res = iterate(tg, frf=rig.frf(), simulate=rig, safety=PlaySafety(abort_levels={"spindle_RL_acc": low}),
                  **STAND_IN)
    assert rig.calls == 0 and res.iterations == 0 and not res.limits_ok
    assert "drive not played, predicted response over the limit: spindle_RL_acc predicted peak" in res.message
    assert f"> abort level {low:.4g} m/s^2" in res.message and "\n" not in res.message


def test_preplay_factor_refuses_a_drive_the_model_says_is_too_big():
    rig = LinearRig()
    # the model says the rig is half as sensitive as it is: u0 is twice the drive and its
    # response twice the target; a small step (gain 0.1) leaves the second drive at 1.8 x, which
    # the prediction from the played first (2 yt + H_model du = 1.9 yt) refuses by the factor 1.5
    bad = rig.frf()
    bad = type(bad)(bad.freq, 0.5 * bad.H, bad.input_names, bad.input_units, bad.output_names,
                    bad.output_units, estimator="exact")
    res = iterate(_target(rig), frf=bad, simulate=rig, gain=0.1, safety=PlaySafety(abort_factor=None),
                  **STAND_IN)
    assert rig.calls == 1 and res.iterations == 1
    assert "predicted peak" in res.message and "> 1.5 x target peak" in res.message


class _Growing(LinearRig):
    """The stand-in, but its response to the ``at``-th drive is ``gain`` times larger."""

    def __init__(self, at: int, gain: float) -> None:
        super().__init__()
        self.at, self.gain = at, gain

    def __call__(self, drive):
        out = super().__call__(drive)
        return out if self.calls != self.at else TimeHistory(out.data * self.gain, out.fs, out.names, out.units)


def test_recorded_response_over_a_level_stops_and_keeps_what_was_written(tmp_path):
    from rpc.io import read_run
    rig = _Growing(at=2, gain=3.0)
    path = tmp_path / "run.h5"
    tg = _target(rig)
    res = iterate(tg, frf=rig.frf(), simulate=rig, state_path=path, max_iter=4, tol_pct=1e-6, **STAND_IN)
    ab = res.abort
    assert res.iterations == 1 and not res.limits_ok and ab["iteration"] == 2
    assert ab["channel"] in SPINDLE_CHANNELS and abs(ab["value"]) > ab["level"]
    level = 2.0 * float(np.max(np.abs(tg[ab["channel"]])))             # the default: 2 x target peak
    assert ab["level"] == pytest.approx(level)
    assert res.message.startswith("iteration 2: abort at t = ") and "iterations 1-1 kept" in res.message
    run = read_run(path)
    assert len(run.meta["history"]) == 1 and run.meta["aborted"]["iteration"] == 2
    assert "response_aborted" in run.signals and "drive_final" in run.signals
    # resume plays the aborted drive again (the levels are not part of what must match)
    rig.at = 0
    again = iterate(tg, frf=rig.frf(), simulate=rig, state_path=path, resume=True, max_iter=4,
                    tol_pct=1e-6, **STAND_IN)
    assert again.iterations == 4 and not again.abort
    assert again.history[0] == res.history[0]


def test_play_safety_is_checked():
    for kw, text in ((dict(preplay_factor=0.9), "preplay_factor"), (dict(abort_factor=1.0), "abort_factor"),
                     (dict(abort_levels={"x": 1.0}), "unknown channel"), (dict(servo_error_m=-1.0), "positive")):
        with pytest.raises(IterationError, match=text):
            PlaySafety(**kw)


# -- the rig in the loop and the command line ------------------------------------------------------
@pytest.fixture(scope="module")
def short_target(tmp_path_factory, short_road_target):
    from rpc.targets import write_road_target
    tg = short_road_target                      # the session's shared 100 m target (conftest.py)
    path = tmp_path_factory.mktemp("abort") / "road.h5"
    write_road_target(path, tg)
    return tg, path


@pytest.fixture(scope="module")
def linear_frf(tmp_path_factory):
    from identification._rig_linear import linearise_rig
    from rpc.io import write_frf
    frf = linearise_rig(Rig(NLC.paper_road())).frf(np.arange(0.25, 60.0, 0.25), SPINDLE_CHANNELS)
    path = tmp_path_factory.mktemp("frf") / "frf.h5"
    write_frf(path, frf)
    return frf, path


@pytest.mark.rig
def test_the_rig_in_the_loop_aborts_on_servo_error_and_ramps_down(short_target, linear_frf, tmp_path):
    from rpc.io import read_run
    path = tmp_path / "run.h5"
    res = iterate(short_target[0].responses, controller=Rig(NLC.paper_road()), frf=linear_frf[0],
                  max_iter=3, state_path=path, safety=PlaySafety(servo_error_m=2e-6))
    ab = res.abort
    assert res.iterations == 0 and ab["iteration"] == 1 and ab["channel"].startswith("servo_error_")
    assert max(abs(v) for v in ab["final_plate_pos_m"]) < 1e-5           # ramped down to rest
    assert "\n" not in res.message and "servo error |x_d - x_p| of actuator" in res.message
    run = read_run(path)
    resp = run.signals["response_aborted"]
    assert set(PLATE_CHANNELS) <= set(resp.names)
    assert resp.duration == pytest.approx(ab["time_s"] + 0.2 + 0.5, abs=0.01)   # up to it, ramp, hold


@pytest.mark.rig
def test_cli_abort_exit_6_one_line(short_target, linear_frf, tmp_path):
    from rpc.cli import main
    out = tmp_path / "run.h5"
    r = CliRunner().invoke(main, ["iterate", "--target", str(short_target[1]), "--frf", str(linear_frf[1]),
                                  "--rig", "ideal", "--abort-servo-error", "0.002mm", "--max-iter", "2",
                                  "--json", "-o", str(out)])
    assert r.exit_code == 6, r.output
    s = json.loads(r.stdout)
    assert s["aborted"]["channel"].startswith("servo_error_") and s["iterations"] == 0
    assert out.exists()
    bad = CliRunner().invoke(main, ["iterate", "--target", str(short_target[1]), "--frf", str(linear_frf[1]),
                                    "--abort-level", "spindle_FL_acc=3mm", "-o", str(tmp_path / "b.h5")])
    assert bad.exit_code == 1 and "unknown unit 'mm'" in bad.output and not (tmp_path / "b.h5").exists()
    assert len(bad.output.strip().splitlines()) == 1


@pytest.mark.rig
def test_no_abort_with_the_default_levels(short_target, linear_frf):
    for ctrl in (NLC.paper_road(), PID.paper_road()):
        res = iterate(short_target[0].responses, controller=Rig(ctrl), frf=linear_frf[0] if
                      isinstance(ctrl, NLC) else None, identify_target=short_target[0], max_iter=3)
        assert not res.abort and res.limits_ok, res.message


def test_cli_play_predicts_and_aborts(linear_frf, tmp_path):
    from rpc.cli import main
    from rpc.io import read_timehistory_any, write_timehistory_any
    drv = tmp_path / "d.drv"
    write_timehistory_any(drv, _drive(amp=0.005))
    r = CliRunner().invoke(main, ["play", str(drv), "-o", str(tmp_path / "r.h5"), "--rig", "ideal",
                                  "--frf", str(linear_frf[1]), "--json"])
    assert r.exit_code == 0, r.output
    p = json.loads(r.stdout)["preplay"]
    # the rig linearised at rest takes the asymmetric dampers' mean slope: at this 2 Hz, 5 mm
    # drive it predicts the peaks 20-25 % low (0.74 vs 0.94 m/s^2 at FL); the bound says "the same
    # response", the accuracy of the prediction is tested on the linear stand-in above
    for c in SPINDLE_CHANNELS:
        assert 0.5 < p["predicted_peak"][c] / p["played_peak"][c] < 1.5
        assert 0.5 < p["predicted_rms"][c] / p["played_rms"][c] < 1.5
    out = tmp_path / "a.h5"
    r = CliRunner().invoke(main, ["play", str(drv), "-o", str(out), "--rig", "ideal",
                                  "--abort-level", "fl_spindle_acc=0.05m/s^2"])
    assert r.exit_code == 6 and "abort at t = " in r.output and "spindle_FL_acc" in r.output
    rec = read_timehistory_any(out)                 # the record up to the abort and the ramp-down
    assert rec.duration < _drive().duration
