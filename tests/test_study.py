"""``rpc study`` (issue 7): grid parsing, one point, a study on a two-worker Dask cluster against
the points run one by one, resume, a worker killed mid-study, the CLI's error line."""

from __future__ import annotations

import logging
import os
import signal
import time

import numpy as np
import pytest
from click.testing import CliRunner

from innerloop import NLC, Rig
from plant.channels import drive_channels
from plant.parameters import ParameterError, default_actuator, default_bus, scaled_actuator, scaled_bus
from rpc.cli import main
from rpc.io import validate
from plant.signals import TimeHistory
from rpc.campaigns.study import StudyError, parse_study, read_results, run_study_point, run_study, warm_kernels

# tiny points: 100 m road (4 s at 55 mph), 2 multisine realisations of 2 s, 3 iterations
TINY = {"study": {"rig": "ideal", "max_iter": 3, "road_length": "100m", "ident_realisations": 2,
                  "ident_period_s": 2.0},
        "controller": [{"type": "pid"}, {"type": "nlc", "poles": [-400.0, -1000.0]}],
        "mismatch": [{}, {"nlc_model": {"bulk_modulus": 0.8}}]}
FIGURES = ("tracking_error_mm", "tracking_error_max_mm", "distortion_db", "distortion_db_max",
           "iterations_to_5pct", "iterations_to_2pct", "contraction", "floor_pct", "worst_error_pct",
           "final_error_pct", "status")


@pytest.fixture(scope="module")
def spec():
    return parse_study(TINY, source="tiny")


@pytest.fixture(scope="module")
def one_by_one(spec):
    """Every point run in this process, one after the other (the reference numbers)."""
    return {p["key"]: run_study_point(p) for p in spec.points}


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    warm_kernels()      # workers load the cache, never compile concurrently
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _same(a, b):
    """Same figures; floats to 1e-9 relative (the runs are deterministic; the tolerance only
    absorbs summation order if numpy picks different kernels in another process)."""
    for k in FIGURES:
        x, y = a[k], b[k]
        if isinstance(x, dict):
            assert x.keys() == y.keys(), k
            np.testing.assert_allclose([x[i] for i in x], [y[i] for i in x], rtol=1e-9, err_msg=k)
        elif isinstance(x, (list, float)):
            np.testing.assert_allclose(x, y, rtol=1e-9, err_msg=k)
        else:
            assert x == y, k


# -- the grid ---------------------------------------------------------------------------------
def test_grid_expands_product_and_skips_model_errors_for_pid(spec):
    labels = [p["label"] for p in spec.points]
    assert len(spec.points) == 5                    # PID x1 (model errors skipped) + NLC 2 x 2
    assert sum(lab.startswith("PID") for lab in labels) == 1
    assert len(set(spec.keys)) == 5
    # keys are stable: the same file gives the same keys, a changed setting changes all of them
    assert parse_study(TINY).keys == spec.keys
    other = dict(TINY, study=dict(TINY["study"], max_iter=4))
    assert not set(parse_study(other).keys) & set(spec.keys)


@pytest.mark.parametrize("raw, match", [
    ({"study": {"max_iters": 3}, "controller": [{"type": "pid"}]}, r"\[study\] unknown key\(s\) \['max_iters'\]"),
    ({"controller": [{"type": "pid", "kp": [1.0]}]}, r"\[controller pid\] unknown key\(s\) \['kp'\]"),
    ({"controller": [{"type": "lqr"}]}, "choose 'nlc' or 'pid'"),
    ({"controller": [{"type": "nlc", "poles": [400.0]}]}, r"poles in \[-5000, 0\)"),
    ({"controller": [{"type": "pid"}], "vehicle": [{"mass": 0.0}]}, r"mass=0.0 must be a number in"),
    ({"controller": [{"type": "pid"}], "mismatch": [{"nlc_model": {"beta": 0.8}}]}, r"unknown key\(s\) \['beta'\]"),
    ({"controller": [{"type": "pid"}], "road": [{"iri": "170"}]}, r"\[road\]"),
    ({"controller": [{"type": "pid"}], "study": {"gain": 2.5}}, r"gain = 2.5"),
    ({"controller": [{"type": "pid"}], "study": {"road_length": "60m", "speeds": ["70mph"]}}, "at least 2.5 s"),
    ({"controller": [{"type": "pid"}], "grid": {}}, r"unknown section\(s\) \['grid'\]"),
    ({}, r"no \[\[controller\]\]"),
    ({"controller": [{"type": "pid", "kp_scale": [1.0, 1.0]}]}, "values repeat"),
])
def test_bad_study_refused(raw, match):
    with pytest.raises(StudyError, match=match):
        parse_study(raw)


def test_variants_validated_and_nlc_model_defaults_to_perfect_knowledge():
    with pytest.raises(ParameterError, match="unknown model factor"):
        scaled_actuator(default_actuator(), beta=0.8)
    with pytest.raises(ParameterError, match=r"damping=-1 must be"):
        scaled_bus(default_bus(), damping=-1)
    heavy = scaled_bus(default_bus(), mass=1.2, damping=0.8)
    assert heavy.sprung_mass == pytest.approx(1.2 * default_bus().sprung_mass)
    assert heavy.damper_f_rear[-1] == pytest.approx(0.8 * default_bus().damper_f_rear[-1])
    assert scaled_bus(default_bus()) is default_bus()
    # an NLC model equal to the plant's is the perfect-knowledge NLC, bit for bit; an error differs
    t = np.arange(2048) / 1024.0
    d = TimeHistory(np.tile(5e-3 * np.sin(2 * np.pi * 3 * t), (4, 1)), 1024.0, drive_channels(), ("m",) * 4)
    a = Rig(NLC.paper_road()).simulate(d).outputs.data
    b = Rig(NLC.paper_road(), nlc_model=default_actuator()).simulate(d).outputs.data
    c = Rig(NLC.paper_road(), nlc_model=scaled_actuator(default_actuator(), bulk_modulus=0.5)).simulate(d)
    assert np.array_equal(a, b)
    assert np.max(np.abs(c.outputs.data[:4] - a[:4])) > 1e-7


@pytest.mark.rig
def test_realistic_study_points_run_the_realistic_rig():
    """The study's default rig is the realistic one: an NLC without poles takes the poles designed
    for it, PID its K_dp reading, and both points run."""
    from innerloop import rig_controller
    from plant.imperfections import DEFAULT_RIG
    from rpc.campaigns.study import build_rig

    raw = {"study": {k: v for k, v in TINY["study"].items() if k != "rig"},
           "controller": [{"type": "pid"}, {"type": "nlc"}]}
    sp = parse_study(raw, source="tiny-realistic")
    assert sp.settings["rig"] == DEFAULT_RIG == "realistic"
    nlc = next(p for p in sp.points if p["controller"]["type"] == "nlc")
    assert tuple(nlc["controller"]["poles"]) == rig_controller("nlc", "realistic").poles
    for p in sp.points:
        rig = build_rig(p)
        assert rig.rig_name == "realistic"
        if p["controller"]["type"] == "pid":
            assert rig.controller == rig_controller("pid", "realistic")
        row = run_study_point(p)
        assert row["status"] == "ok", row
    with pytest.raises(StudyError, match="rig"):
        parse_study({**raw, "study": {**raw["study"], "rig": "lab"}})


# -- cluster against one by one --------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.rig
def test_two_worker_study_matches_points_one_by_one(spec, one_by_one, client, tmp_path):
    res = run_study(spec, tmp_path, client=client)
    assert res.complete and len(res.executed) == 5 and not res.skipped
    pids = {r["worker_pid"] for r in res.rows}
    assert os.getpid() not in pids                  # the points really ran on the workers
    for r in res.rows:
        _same(r, one_by_one[r["key"]])
    assert all(r["status"] == "ok" for r in res.rows)
    assert all(r["tracking_error_max_mm"] > 0 and r["distortion_db_max"] < 0 for r in res.rows)
    # the table: schema-valid, one row per point
    assert validate(tmp_path / "results.h5") == []
    assert sorted(read_results(tmp_path / "results.h5")) == sorted(spec.keys)
    # better inner loop: NLC -1000 tracks the road better than NLC -400, which beats PID
    by = {r["label"].split(",")[0] + (" model" if "model" in r["label"] else ""): r for r in res.rows}
    assert by["NLC -1000"]["tracking_error_max_mm"] < by["NLC -400"]["tracking_error_max_mm"] \
        < by["PID Kp x1"]["tracking_error_max_mm"]
    from rpc.campaigns.study._report import write_study_report

    rep = write_study_report(res, tmp_path)
    assert (tmp_path / "study.png").stat().st_size > 1000
    assert rep.read_text().count("| NLC") == 4


@pytest.mark.slow
@pytest.mark.rig
def test_interrupted_study_resumes_and_skips_finished_points(spec, one_by_one, client, tmp_path):
    def stop(row):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(spec, tmp_path, client=client, on_row=stop)
    done = read_results(tmp_path / "results.h5")
    assert len(done) == 1
    res = run_study(spec, tmp_path, client=client)
    assert res.skipped == list(done) and len(res.executed) == 4 and res.complete
    assert sorted(read_results(tmp_path / "results.h5")) == sorted(spec.keys)
    for r in res.rows:
        _same(r, one_by_one[r["key"]])
    again = run_study(spec, tmp_path, client=client)
    assert again.executed == [] and len(again.skipped) == 5


@pytest.mark.slow
@pytest.mark.rig
def test_killed_worker_loses_no_point(spec, one_by_one, client, tmp_path):
    """Kill a worker process that is running a point (SIGKILL) once the first point is written:
    the nanny restarts it, the scheduler reruns its task, the study completes, no row twice."""
    client.wait_for_workers(2, timeout=60)
    killed: list[int] = []

    def kill(row):
        if killed:
            return
        pids = client.run(os.getpid)
        for _ in range(200):
            busy = [w for w, ks in client.processing().items() if ks]
            if busy:
                break
            time.sleep(0.02)
        assert busy, "no worker was running a point"
        os.kill(pids[busy[0]], signal.SIGKILL)
        killed.append(pids[busy[0]])

    res = run_study(spec, tmp_path, client=client, on_row=kill, retries=2)
    assert killed
    assert res.complete and not res.lost
    keys = [r["key"] for r in read_results(tmp_path / "results.h5").values()]
    assert sorted(keys) == sorted(spec.keys) and len(keys) == len(set(keys))
    for r in res.rows:
        _same(r, one_by_one[r["key"]])


# -- the command line ------------------------------------------------------------------------
def test_cli_refuses_bad_study_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nmax_iters = 3\n[[controller]]\ntype = "pid"\n')
    r = CliRunner().invoke(main, ["study", str(bad), "-o", str(tmp_path / "out")])
    assert r.exit_code == 1
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rpc: error: ") and "max_iters" in lines[0]
    assert not (tmp_path / "out").exists()
    r = CliRunner().invoke(main, ["study", str(tmp_path / "missing.toml")])
    assert r.exit_code == 1 and "no such study file" in r.output


@pytest.mark.slow
@pytest.mark.rig
def test_cli_runs_on_an_existing_scheduler_and_resumes(client, one_by_one, tmp_path):
    """``rpc study SPEC --scheduler ADDRESS --json`` against a running cluster (the test's local
    one, reached by its address like a remote one), then the same command again: all skipped."""
    import json

    spec_file = tmp_path / "tiny.toml"
    spec_file.write_text(
        '[study]\nrig = "ideal"\nmax_iter = 3\nroad_length = "100m"\nident_realisations = 2\nident_period_s = 2.0\n'
        '[[controller]]\ntype = "pid"\n[[controller]]\ntype = "nlc"\npoles = [-400.0, -1000.0]\n'
        '[[mismatch]]\n[[mismatch]]\nnlc_model = { bulk_modulus = 0.8 }\n')
    out = tmp_path / "out"
    address = client.scheduler.address
    r = CliRunner().invoke(main, ["study", str(spec_file), "--scheduler", address, "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    rows = {row["key"]: row for row in read_results(out / "results.h5").values()}
    assert sorted(rows) == sorted(one_by_one)           # the same grid as the TOML-free spec
    for key, row in rows.items():
        _same(row, one_by_one[key])
    assert (out / "report.md").exists() and (out / "study.png").exists()
    assert isinstance(data, dict) and data
    again = CliRunner().invoke(main, ["study", str(spec_file), "--scheduler", address, "-o", str(out)])
    assert again.exit_code == 0 and "0 run, 5 from the table" in again.stdout
