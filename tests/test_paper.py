"""`rpc paper` (issue 4): shortened versions of each part, checking the paper's directions.

A regression in the plant or the controllers shows up here: NLC must track the step and the road
better than PID + dp, the RGA must stay near identity and its number decay, the quarter buses must
carry the full bus's static loads.
"""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from innerloop import NLC, PID
from innerloop.quarter import QuarterRig
from innerloop.references import step_reference
from plant.equilibrium import bus_equilibrium
from plant.parameters import default_bus, pack_bus
from plant._quarter import quarter_masses
from rpc.cli import main
from rpc.campaigns.paper import (improvement_pct, interaction_study, paper_values, psd_error,
                       road_study, tuning_study)


def test_quarter_buses_carry_the_full_bus_static_loads():
    bus = pack_bus(default_bus())
    m = quarter_masses(bus)
    assert m[:, 0].sum() == pytest.approx(bus.Ms)
    assert m[:, 1].sum() == pytest.approx(bus.Muf + bus.Mur)
    q = QuarterRig(NLC.paper_tuning())
    y, cur = q.equilibrium()
    res = q.simulate(step_reference(200, q.fs, None, amplitude=0.0))
    tyre = res.channels["tire_force"][:, 0]
    np.testing.assert_allclose(tyre, m.sum(axis=1) * bus.g, rtol=1e-9)
    np.testing.assert_allclose(tyre, bus_equilibrium(bus).tyre_loads, rtol=1e-9)   # = the full bus's
    assert tyre[0] == tyre[1] and tyre[2] == tyre[3]          # left = right
    assert np.all(np.abs(res.channels["plate_pos"]) < 1e-9)     # at rest, NLC holds zero
    assert np.all(cur > 0)                                      # leakage make-up current


def test_quarter_bus_body_mode_is_the_full_bus_bounce_range():
    # free body motion on a held plate: the sprung mass rings at sqrt(k_air / m_s), ~1-1.5 Hz
    q = QuarterRig(NLC.paper_tuning())
    n = int(4.0 * q.fs)
    ref = step_reference(n, q.fs, None, amplitude=0.01, t0=0.2, T=0.01)
    a = q.simulate(ref).channels["sprung_acc"][3]
    tail = a[int(0.6 * q.fs):]
    f = np.fft.rfftfreq(tail.size, 1 / q.fs)
    spec = np.abs(np.fft.rfft(tail - tail.mean()))
    f_peak = f[np.argmax(spec[f < 5])]
    assert 0.8 < f_peak < 2.0


@pytest.fixture(scope="module")
def tuning():
    return tuning_study(duration=1.0, limit_steps=2)


def test_nlc_tracks_the_step_better_and_neither_saturates(tuning):
    fig = tuning["figures"]
    for axle in ("front", "rear"):
        for model in ("quarter", "full"):
            n, p = fig[f"{model}_{axle}_nlc"], fig[f"{model}_{axle}_pid"]
            assert n["stable"] and p["stable"]
            assert n["peak_error_mm"] < 0.1 * p["peak_error_mm"]
            assert not n["saturated"] and not p["saturated"]
            assert n["peak_current_ma"] < tuning["rated_current_ma"]
    # the tuning gains stay stable on the full bus; the limits found are above the tuning gains
    for key, lim in tuning["limits"].items():
        axle = key.split("_")[1]
        kp = tuning["gains"]["pid_kp_ma_per_cm"][0 if axle == "front" else 3]
        assert lim["pid_max_stable_kp_ma_per_cm"] > kp


def test_a_gain_far_beyond_the_limit_is_reported_unstable():
    from rpc.campaigns.paper import _stable, _step_run

    c = PID.from_lab_units((400.0,) * 4, (0.001,) * 4)
    run, msg = _step_run("quarter", c, 3, 0.3)
    assert not _stable(run)


@pytest.fixture(scope="module")
def interaction():
    return interaction_study(duration=0.8, rig="ideal")     # the paper's model: its claims checked


def test_rga_stays_near_identity_and_its_number_decays(interaction):
    for name, c in interaction["controllers"].items():
        r = interaction["_traces"][name]
        fin = np.isfinite(r.rga_number)
        assert c["rga_number_peak"] < 0.1
        assert c["rga_number_final"] < c["rga_number_peak"]
        assert c["rga_number_decay_s"] <= c["rise_time_s"]
        np.testing.assert_allclose(np.diagonal(r.rga[fin], axis1=1, axis2=2), 1.0, atol=1e-2)
        # the stepped plate follows the step, the others barely move
        for j in range(4):
            assert abs(r.positions[j, j, -1] - 0.08) < 0.005
            assert c["per_step"][["FL", "FR", "RR", "RL"][j]]["peak_ratio"] < 0.02
    # the NLC suppresses interaction better than PID + dp
    assert (interaction["controllers"]["nlc"]["strongest_coupling"]["peak_ratio"]
            < interaction["controllers"]["pid"]["strongest_coupling"]["peak_ratio"])


@pytest.fixture(scope="module")
def road():
    return road_study(["55mph"], length_m=120.0, rig="ideal")


def test_realistic_rig_lands_in_the_papers_order_of_magnitude():
    """Table 1 on the realistic rig: the NLC still beats PID + dp on every actuator, by less, and
    both track within a factor of five of the paper's 0.06-0.9 mm."""
    e = road_study(["55mph"], length_m=120.0, rig="realistic")["tracking_error_mm"]["55mph"]
    for n, p in zip(e["nlc"], e["pid"]):
        assert 0 < improvement_pct(p, n) < 90.0
        assert 0.02 < n < 1.0 and 0.05 < p < 4.5


def test_nlc_tracks_the_road_better_and_matches_the_road_responses(road):
    e = road["tracking_error_mm"]["55mph"]
    for n, p in zip(e["nlc"], e["pid"]):
        assert improvement_pct(p, n) > 60.0
    assert improvement_pct(road["psd_error"]["55mph"]["pid"], road["psd_error"]["55mph"]["nlc"]) > 50.0
    acc = road["rms_accel_g"]["55mph"]
    for q in ("sprung", "front_unsprung", "rear_unsprung"):
        assert abs(acc["nlc"][q] - acc["road"][q]) < abs(acc["pid"][q] - acc["road"][q]) + 1e-6
        assert 0.001 < acc["road"][q] < 2.0                     # g: plausible on a rough road


def test_psd_error_is_zero_for_identical_signals_and_scales_with_power():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(40_000)
    assert psd_error(x, x, 5000.0) == 0.0
    assert psd_error(2 * x, x, 5000.0) == pytest.approx(3 * psd_error(0 * x, x, 5000.0), rel=1e-9)


def test_paper_values_are_the_paper_tables():
    p = paper_values()
    assert p["tracking_error_mm"]["55mph"]["pid"] == [0.338, 0.362, 0.897, 0.893]
    assert p["psd_error"]["35mph"]["nlc"] == 4.0320
    assert p["rms_accel_g"]["55mph"]["road"]["rear_unsprung"] == 0.6700
    # the paper's own improvement figures: "more than about 60 %" on tracking (its Table 1 gives
    # 55.2 % at FR, 55 mph), > 50 % on the PSD
    t, q = p["tracking_error_mm"], p["psd_error"]
    speeds = ("35mph", "55mph")
    assert min(improvement_pct(a, b) for s in speeds for a, b in zip(t[s]["pid"], t[s]["nlc"])) \
        == pytest.approx(100 * (0.362 - 0.162) / 0.362)
    assert min(improvement_pct(q[s]["pid"], q[s]["nlc"]) for s in speeds) > 50


@pytest.mark.slow
def test_cli_writes_report_and_json_with_the_names_scripts_rely_on(tmp_path):
    out = tmp_path / "paper"
    r = CliRunner().invoke(main, ["paper", "--parts", "road,interaction", "--speed", "35mph,55mph",
                                  "--length", "100m", "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    for lab in ("35mph", "55mph"):
        for k in ("nlc", "pid"):
            assert len(data["tracking_error_mm"][lab][k]) == 4
            assert data["psd_error"][lab][k] >= 0
        assert set(data["rms_accel_g"][lab]) == {"nlc", "pid", "road"}
        assert set(data["rms_accel_g"][lab]["road"]) == {"sprung", "front_unsprung", "rear_unsprung"}
    assert set(data["rga_number_decay_s"]) == {"nlc", "pid"}
    assert (out / "report.md").exists() and (out / "fig9_psd.png").exists()
    text = (out / "report.md").read_text()
    assert "Table 1" in text and "0.338" in text                # the paper's column beside ours
    before = (out / "report.md").read_bytes()
    again = CliRunner().invoke(main, ["paper", "--parts", "road", "--length", "100m", "-o", str(out)])
    assert again.exit_code == 3
    assert (out / "report.md").read_bytes() == before


@pytest.mark.parametrize("args, text", [
    (["--speed", "fast"], "speed"),
    (["--parts", "road,bogus"], "unknown part"),
    (["--length", "-5m"], "length"),
    (["--speed", "500mph"], "outside"),
])
def test_cli_bad_input_is_one_line_and_nonzero(tmp_path, args, text):
    r = CliRunner().invoke(main, ["paper", "-o", str(tmp_path / "p")] + args)
    assert r.exit_code == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("rpc: error")]
    assert len(lines) == 1 and text in lines[0]
    assert not (tmp_path / "p" / "report.md").exists()


def test_report_reading_follows_the_numbers_not_a_fixed_text():
    from rpc.campaigns._paper_report import _interaction_text, _tuning_text
    from rpc.campaigns.paper import PaperResult

    def lim(q, f):
        return {"pid_max_stable_kp_ma_per_cm": q if f is None else f, "nlc_limit_reason": "saturation"}

    tun = {"limits": {"quarter_front": lim(50, None), "full_front": lim(50, 20), "quarter_rear": lim(50, None),
                      "full_rear": lim(50, 50)}}
    res = PaperResult(tun, None, None, None, paper_values(), {"speeds": ["55mph"]})
    assert _tuning_text(res).startswith("As the paper found") and "front" in _tuning_text(res)
    tun["limits"]["full_front"] = lim(50, 49)
    assert "does not lower" in _tuning_text(res)
    step = {"side_to_side": True, "most_disturbed": "FR", "moves_against_step": []}
    c = {"rga_number_peak": 0.5, "per_step": {"FL": dict(step, side_to_side=False, most_disturbed="RR"),
                                              "FR": step, "RR": step, "RL": step},
         "disturbance_settle_s": 0.05, "strongest_coupling": {"peak_ratio": 0.01}, "duration_s": 2.0,
         "rise_time_s": 0.11, "kp_ma_per_cm": None}
    res = PaperResult(None, {"controllers": {"pid": c}}, None, None, paper_values(), {"speeds": ["55mph"]})
    text = _interaction_text(res)
    assert "never reaches" not in text                       # the peak 0.5 is above 0.1
    assert "FL (→ RR)" in text and "after 0.05 s" in text and "Inverse" not in text
