"""The map study's axes and outputs (issue 16): blocks, specimen nonlinearity, measured profiles,
imperfection levels, pole scales, the new per-point columns and the findings."""

from __future__ import annotations

import numpy as np
import pytest

from plant.imperfections import default_imperfections
from rpc.campaigns.study._findings import drives, findings, pairs
from rpc.campaigns.study._levels import HIGH, apply_levels
from rpc.campaigns.study import StudyError, build_rig, load_study, parse_study, run_study_point

BASE = {"study": {"max_iter": 3, "road_length": "100m", "ident_realisations": 2, "ident_period_s": 2.0}}


def test_shipped_map_studies_have_234_points_and_every_axis():
    sp = load_study("data/studies/inner_outer.toml")
    # the union of the four blocks' product grids, the count docs/inner_outer.md quotes: a
    # change of the grid must change the docs too
    assert len(sp.points) == 234
    # the improved law's map is the same grid with another law (data/studies/inner_outer_improved.toml)
    improved = load_study("data/studies/inner_outer_improved.toml")
    assert [p["label"] for p in improved.points] == [p["label"] for p in sp.points]
    assert sp.name == "inner_outer"                 # not a loop variable's value
    vehicles = {tuple(sorted(p["vehicle"].items())) for p in sp.points}
    assert len(vehicles) >= 6
    assert any(p["road"].get("profile") for p in sp.points)
    assert {p["speed_label"] for p in sp.points} >= {"20mph", "70mph"}
    levels = {lv for p in sp.points for lv in (p.get("imperfections") or {}).values()}
    assert levels == {"zero", "high"}
    assert len(set(sp.keys)) == len(sp.points)


def test_blocks_union_and_shared_points_run_once():
    raw = dict(BASE, controller=[{"type": "pid"}], block=[
        {"name": "a", "speeds": ["40mph", "55mph"]},
        {"name": "b", "vehicle": [{}, {"damper_nonlinearity": 0.0}]}])
    sp = parse_study(raw)
    assert len(sp.points) == 3                      # 2 + 2, the 55 mph shipped bus in both
    shared = [p for p in sp.points if len(p["blocks"]) == 2]
    assert len(shared) == 1 and shared[0]["blocks"] == ["a", "b"]
    # the block names do not change a point's key: the same point without blocks has it
    alone = parse_study(dict(BASE, controller=[{"type": "pid"}]))
    assert alone.keys[0] == shared[0]["key"]


def test_levels_and_nlc_only_levels():
    raw = dict(BASE, controller=[{"type": "pid"}, {"type": "nlc"}],
               imperfections=[{}, {"nlc_model": "high"}, {"delay": "high", "nlc_model": "zero"}])
    sp = parse_study(raw)
    pid = [p for p in sp.points if p["controller"]["type"] == "pid"]
    nlc = [p for p in sp.points if p["controller"]["type"] == "nlc"]
    assert len(nlc) == 3 and len(pid) == 2          # the PID has no model: its levels stripped, once
    assert [p.get("imperfections") for p in pid] == [None, {"delay": "high"}]
    imp = default_imperfections()
    hi = apply_levels(imp, {"delay": "high", "valve": "high", "sensor_noise": "zero", "oil": "high",
                            "nlc_model": "high"})
    assert hi.delay_samples == HIGH["delay_samples"] and hi.spool_natural_frequency == 70.0
    assert hi.noise_scale == 0.0 and hi.warmup_rate == HIGH["warmup_rate"]
    assert dict(hi.nlc_model_errors)["bulk_modulus"] == pytest.approx(2.5 * dict(imp.nlc_model_errors)["bulk_modulus"])
    off = apply_levels(imp, {"valve": "zero", "delay": "zero", "oil": "zero", "nlc_model": "zero"})
    assert not (off.spool or off.delay or off.oil or off.nlc_model)
    rig = build_rig(next(p for p in nlc if (p.get("imperfections") or {}).get("delay") == "high"))
    assert rig.imperfections.delay_samples == 3 and rig.nlc_model is None    # nlc_model zero: perfect model


@pytest.mark.parametrize("raw, match", [
    (dict(BASE, controller=[{"type": "pid"}], vehicle=[{"damper_nonlinearity": 3.0}]), "damper nonlinearity=3"),
    (dict(BASE, controller=[{"type": "pid"}], imperfections=[{"delay": "huge"}]), r"delay = 'huge': choose zero"),
    (dict(BASE, controller=[{"type": "pid"}], imperfections=[{"noise": "high"}]), r"unknown key\(s\) \['noise'\]"),
    ({"study": dict(BASE["study"], rig="ideal"), "controller": [{"type": "pid"}],
      "imperfections": [{"delay": "high"}]}, "need rig = \"realistic\""),
    (dict(BASE, controller=[{"type": "pid"}], road=[{"profile": "no_such_road.txt"}]), "no such profile file"),
    (dict(BASE, controller=[{"type": "pid"}], road=[{"profile": "sorel_iri_profile_1.txt", "iri": "170in/mi"}]),
     "not both"),
    (dict(BASE, controller=[{"type": "pid"}], road=[{"profile": "sorel_iri_profile_1.txt", "start": "500m"}]),
     "no 100 m from 500 m"),
    (dict(BASE, controller=[{"type": "nlc", "poles": [-500.0], "pole_scale": [1.0]}]), "not both"),
    (dict(BASE, controller=[{"type": "pid"}], block=[{"name": "x", "speed": ["40mph"]}]),
     r"\[block 1\] unknown key\(s\) \['speed'\]"),
])
def test_bad_map_axes_refused_with_one_line(raw, match):
    with pytest.raises(StudyError, match=match):
        parse_study(raw)


@pytest.mark.rig
def test_profile_road_and_pole_scale_points():
    raw = dict(BASE, controller=[{"type": "nlc", "pole_scale": [0.5]}],
               road=[{"profile": "sorel_iri_profile_1.txt", "start": "100m"}])
    sp = parse_study(raw)
    p = sp.points[0]
    from innerloop import rig_controller

    assert p["controller"]["poles"] == [0.5 * x for x in rig_controller("nlc", "realistic").poles]
    assert p["road"]["profile_sha256"] and 1.0 < p["road"]["iri_m_per_km"] < 10.0
    row = run_study_point(p)
    assert row["status"] == "ok", row["message"]
    for k in ("coherence_min", "condition_median", "coupling_median", "rho_weighted", "predicted_contraction",
              "model_error", "drive_vs_road_inner_pct", "first_error_pct"):
        assert row[k] is not None and np.isfinite(row[k]), k
    assert row["feasibility"] in ("converged", "slow")
    assert 0 < row["rho_weighted"] < 2


def _row(ctrl, d2, first, specimen=(1.0, 1.0), status="ok", **extra):
    """A synthetic result row (the fields the findings read)."""
    from innerloop import rig_controller

    c = {"type": "pid", "kp_scale": 1.0, "kdp_scale": 1.0} if ctrl == "pid" else \
        {"type": "nlc", "poles": list(rig_controller("nlc", "realistic").poles)}
    veh = {"mass": 1.0, "damping": 1.0}
    if specimen != (1.0, 1.0):
        veh.update(damper_nonlinearity=specimen[0], spring_nonlinearity=specimen[1])
    point = {"controller": c, "vehicle": veh, "road": {"iri_m_per_km": 2.68, "seed": None, "length_m": 100.0},
             "speed_mps": 24.6, "speed_label": "55mph", "mismatch": {"spool_dynamics": False, "nlc_model": {}},
             "settings": {"rig": "realistic", "max_iter": 8}}
    row = {"label": f"{ctrl}, x", "controller": ctrl, "point": point, "status": status,
           "iterations_to_2pct": d2, "first_error_pct": first, "feasibility": "converged" if d2 else "slow"}
    row.update(extra)
    return row


def test_findings_follow_the_numbers():
    """The hypothesis holds for rows where the NLC saves drives only on the linear specimen, and
    does not hold when the saving is reversed; every number comes from the rows."""
    rows = [_row("pid", 5, 25.0), _row("nlc", 5, 24.0),
            _row("pid", 5, 7.8, (0.0, 0.0)), _row("nlc", 2, 0.9, (0.0, 0.0))]
    assert len(pairs(rows)) == 2 and drives(rows[0]) == 5
    hyp = next(f for f in findings(rows) if f["statement"].startswith("Hypothesis"))
    assert hyp["holds"] and "saves 3.00 drives" in hyp["statement"]
    rows[3]["iterations_to_2pct"] = 6
    rows[1]["iterations_to_2pct"] = 3
    hyp = next(f for f in findings(rows) if f["statement"].startswith("Hypothesis"))
    assert not hyp["holds"] and "does not hold" in hyp["statement"]
    nvp = next(f for f in findings(rows) if f["statement"].startswith("The NLC needs fewer"))
    assert nvp["evidence"]["nlc_fewer"] == 1 and nvp["evidence"]["nlc_more"] == 1
    # a point that ran but never reached 2 % counts as max_iter + 1
    assert drives(_row("pid", None, 30.0)) == 9
    assert drives(_row("pid", None, 30.0, status="stopped")) is None


def test_workers_of_another_version_are_refused():
    from rpc import __version__
    from rpc.campaigns.study import check_worker_versions

    class FakeClient:                      # the one method used: Client.run(f) -> {worker: f()}
        def __init__(self, versions):
            self.versions = versions

        def run(self, f):
            if isinstance(self.versions, Exception):
                raise self.versions
            return dict(self.versions)

    assert check_worker_versions(FakeClient({"tcp://a": __version__, "tcp://b": __version__})) == __version__
    with pytest.raises(StudyError, match=r"1 Dask worker\(s\) run rpc-toolkit \['0.0.1'\]"):
        check_worker_versions(FakeClient({"tcp://a": __version__, "tcp://b": "0.0.1"}))
    with pytest.raises(StudyError, match="cannot run the toolkit"):
        check_worker_versions(FakeClient(ModuleNotFoundError("No module named 'rpc'")))


def test_report_puts_the_findings_first_and_draws_the_map(tmp_path):
    """write_study_report on rows spanning severity x speed and specimen x tuning: the findings (with
    their numbers) open the report, and the map's figures are written."""
    from rpc.campaigns.study._report import write_study_report
    from rpc.campaigns.study import StudyResult, StudySpec

    rows = []
    for ctrl in ("pid", "nlc"):
        for iri in (1.0, 2.68):
            for v, lab in ((15.0, "34mph"), (24.6, "55mph")):
                for sp in ((1.0, 1.0), (0.0, 0.0)):
                    d2 = (5 if sp == (1.0, 1.0) else (4 if ctrl == "pid" else 2))
                    r = _row(ctrl, d2, 25.0 if sp == (1.0, 1.0) else (12.0 if ctrl == "pid" else 2.0), sp,
                             tracking_error_max_mm=0.5 if ctrl == "pid" else 0.05, distortion_db_max=-10.0 - d2,
                             coherence_min=0.9 - 0.01 * d2, condition_median=2.0 + d2, coupling_median=0.2,
                             rho_weighted=0.5 + 0.01 * d2, contraction=0.5 + 0.012 * d2,
                             contraction_per_iteration=[0.45], floor_pct=1.5, final_error_pct=1.5,
                             run_time_s=1.0, iterations_to_5pct=d2 - 1, model_error=0.3, drift=0.4)
                    r["point"]["road"]["iri_m_per_km"] = iri
                    r["point"]["speed_mps"], r["point"]["speed_label"] = v, lab
                    r["label"] = f"{ctrl}, {iri} {lab} {sp}"
                    rows.append(r)
    spec = StudySpec(name="synthetic", settings={"rig": "realistic", "method": "classic", "gain": 0.5,
                                                 "max_iter": 8, "floor_tol_pct": 2.0, "band_hz": [0.5, 50.0],
                                                 "ident_realisations": 2, "ident_period_s": 2.0, "ident_seed": 0},
                     points=[], source="synthetic")
    res = StudyResult(spec=spec, rows=rows, executed=[], skipped=[], lost=[], results_file=str(tmp_path / "r.h5"),
                      wall_time_s=0.0)
    text = write_study_report(res, tmp_path).read_text()
    head = text.split("![", 1)[0]
    assert "## Findings" in head and "saves 2.00 drives" in head     # linear: 4 - 2; shipped: 5 - 5
    assert "**holds**: Hypothesis" in head
    for kind in ("severity", "predictor", "contraction"):
        assert (tmp_path / f"study_{kind}.png").exists(), kind
    js = res.to_json()
    assert [f["statement"] for f in js["findings"]] == [f["statement"] for f in res.findings()]


@pytest.mark.rig
def test_keeping_the_played_pairs_changes_no_number():
    """rpc.campaigns.pipeline.run_point(keep_pairs=True) plays through a recording wrapper of the rig: the
    iteration's history is the same, bit for bit, as without it (abort levels checked alike)."""
    from rpc.iteration import IterationSettings
    from rpc.campaigns.pipeline import run_point as run_pipeline
    from rpc.targets import make_road_target

    p = parse_study(dict(BASE, controller=[{"type": "pid"}])).points[0]
    histories = []
    for keep in (False, True):
        rig = build_rig(p)
        target = make_road_target(speed_mps=p["speed_mps"], iri_m_per_km=p["road"]["iri_m_per_km"],
                                  length_m=p["road"]["length_m"], bus=rig.bus)
        pt = run_pipeline(target, rig, IterationSettings(max_iter=3, tol_pct=0.5),
                          identification={"duration": 2.0, "n_realisations": 2}, keep_pairs=keep)
        histories.append([h["max_error_pct"] for h in pt.runs[0].result.history])
        assert (pt.runs[0].pairs is not None) == keep
    assert histories[0] == histories[1]
    assert len(pt.runs[0].pairs) == len(histories[1])
