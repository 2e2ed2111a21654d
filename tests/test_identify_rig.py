"""``rpc identify``: rig identification against the closed-loop linearisation, limits, CLI.

The truth-model, noise and leakage tests of the estimators are in tests/test_ident_*.py; here
the system is the simulated rig.  Records are short (multisine periods of 2 s, 2 realisations)
to keep the file at a few seconds of simulation.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from click.testing import CliRunner

from identification import IdentificationError
from identification._rig_linear import linearise_rig
from rpc.identify import (check_drive_limits, format_linearity_table,
                                               identify_rig, linearity_table, parse_band,
                                               plan_excitation, write_identification)
from plant.channels import SPINDLE_CHANNELS
from rpc.cli import main
from rpc.io import read_frf, validate

BAND = (0.5, 50.0)


@pytest.fixture(scope="module", params=["nlc", "pid"])
def ident(request):
    """A BLA of the rig (6 realisations, 2 s periods) and the linearised model at its lines."""
    from innerloop import Rig, controller_from_name

    res = identify_rig(request.param, rig="ideal", excitation="multisine", duration=2.0, n_realisations=6,
                       n_periods=2, n_transient=2, level=1e-3, seed=3)
    lin = linearise_rig(Rig(controller_from_name(request.param))).frf(res.frf.freq, SPINDLE_CHANNELS)
    return res, lin


# relative-error tolerances (median, 90th percentile) of |G_BLA - G_lin| / row norm, see below
TOL = {"nlc": (0.02, 0.08), "pid": (0.05, 0.25)}


@pytest.mark.rig
def test_bla_agrees_with_linearised_rig(ident):
    """The BLA (1 mm rms, 6 realisations) agrees with the closed-loop linearisation at the
    static equilibrium where the multiple coherence exceeds 0.9.

    Error measure: |G_BLA - G_lin| relative to the output's row norm ||G_lin[o, :]|| per line.
    Why these tolerances: the rig distorts by about -18 dB re BLA (mostly the asymmetric
    dampers, piecewise linear, so the distortion does not shrink with amplitude); its BLA under
    Gaussian-like excitation is the mean slope, the value the central-difference linearisation
    takes, so the distortion appears as scatter of the estimate (std sigma_tot over M = 6
    realisations, about 1-3 % of the row norm), not as bias.  With NLC (perfect model
    knowledge: friction, valve and tyre forces cancelled) that is all: median 1 %, p90 5 %,
    tolerance 2 % / 8 %, and the error normalised by the stated std has a median near
    sqrt(ln 2) = 0.83 (accepted < 1.5).  PID + dp does not cancel the Coulomb friction
    (whose smoothed slope at rest, the linearisation's, is not what the plate sees in motion)
    nor the valve's pressure-flow curve, so its BLA at 1 mm is biased from the small-signal
    model by a few % above 5 Hz: measured median 2 %, p90 up to 20 % (35-50 Hz, small
    cross terms); tolerance 5 % / 25 %.
    """
    res, lin = ident
    f = res.frf
    m = (f.freq >= BAND[0]) & (f.freq <= BAND[1]) & (f.multiple_coherence.min(axis=0) > 0.9)
    assert m.sum() > 50
    err = np.abs(f.H[:, :, m] - lin.H[:, :, m])
    rel = err / np.linalg.norm(lin.H[:, :, m], axis=1, keepdims=True)
    med, p90 = TOL[res.controller]
    assert np.median(rel) < med, np.median(rel)
    assert np.percentile(rel, 90) < p90, np.percentile(rel, 90)
    if res.controller == "nlc":
        z = err / np.sqrt(f.meta["total_var"])[:, :, m]
        assert np.median(z) < 1.5, np.median(z)


@pytest.mark.rig
def test_report_figures(ident):
    res, _ = ident
    s = res.summary(output="x.h5")
    assert s["controller"] in ("nlc", "pid")
    assert s["band_hz"] == [0.5, 50.0]
    assert set(s["multiple_coherence_min"]) == set(SPINDLE_CHANNELS)
    for ch in SPINDLE_CHANNELS:
        assert 0.8 < s["multiple_coherence_min"][ch] <= 1.0
        # the rig is visibly nonlinear but the BLA dominates; the noise floor is far below
        assert -35.0 < s["distortion_db"][ch] < -8.0
        assert s["noise_db"][ch] < s["distortion_db"][ch] - 20
        assert abs(s["rest_check"][ch]["mean"]) < 1e-6 and s["rest_check"][ch]["rms"] < 1e-6
    assert max(s["max_current_mA"].values()) < 0.95 * 9.0
    json.dumps(s)


@pytest.mark.rig
def test_h1_random_agrees_with_linearised_rig():
    """H1 from 30 s of random noise: median error below 10 % of the row norm where the multiple
    coherence exceeds 0.9 (random error sqrt((1-g2)/(2 K g2)) ~ 6 % at K = 29, g2 = 0.9, plus
    the nonlinear part that the coherence counts as noise)."""
    from innerloop import NLC, Rig

    res = identify_rig("nlc", rig="ideal", excitation="random", duration=30.0, level=1e-3, seed=1)
    f = res.frf
    assert f.estimator == "H1" and f.distortion_var is None
    assert res.distortion_db() == {ch: None for ch in SPINDLE_CHANNELS}
    lin = linearise_rig(Rig(NLC.paper_road())).frf(f.freq, SPINDLE_CHANNELS)
    m = f.multiple_coherence.min(axis=0) > 0.9
    assert m.sum() > 20
    rel = np.abs(f.H - lin.H)[:, :, m] / np.linalg.norm(lin.H[:, :, m], axis=1, keepdims=True)
    assert np.median(rel) < 0.10


@pytest.mark.rig
def test_linearity_table_runs():
    rows = linearity_table(duration=2.0, n_realisations=2, level=5e-4, rig="ideal")
    assert {r["controller"] for r in rows} == {"nlc", "pid"} and len(rows) == 8
    text = format_linearity_table(rows)
    assert "NLC NL dB" in text and "PID NL dB" in text and "spindle_RL_acc" in text
    assert all(r["distortion_db"] is not None and np.isfinite(r["distortion_db"]) for r in rows)


@pytest.mark.rig
def test_limits_scale_the_drive_down():
    # 20 mm rms pink: the velocity limit (0.5 m/s) forces a scale well below 1
    res = identify_rig("nlc", rig="ideal", excitation="multisine", duration=2.0, n_realisations=2, level=0.02)
    assert res.meta["scale"] < 0.5
    assert res.scale_history and "limit" in res.scale_history[0]["reason"]
    lim = res.limits
    assert max(lim["peak_velocity_mps"]) <= lim["velocity_limit_mps"] * (1 + 1e-9)
    assert max(lim["peak_position_m"]) <= lim["position_limit_m"]


def test_check_drive_limits_figures():
    from plant.signals import TimeHistory

    t = np.arange(2048) / 1024
    x = np.vstack([0.2 * np.sin(2 * np.pi * 0.5 * t)] * 4)       # 200 mm: beyond the stroke
    lim = check_drive_limits(TimeHistory(x, 1024, ("a", "b", "c", "d"), ("m",) * 4), 0.125)
    assert lim["scale"] == pytest.approx(0.1 / 0.2, rel=1e-3)


def test_plan_from_target(tmp_path):
    """With a target the level is the wheel inputs' in-band rms and the shape their PSD."""
    from rpc.io import write_signals
    from plant.signals import TimeHistory

    rng = np.random.default_rng(0)
    fs = 1024
    w = np.cumsum(rng.standard_normal((4, 40 * fs)), axis=1) * 1e-4   # brown, like a road
    w -= w.mean(axis=1, keepdims=True)
    names = tuple(f"road_{c}" for c in ("FL", "FR", "RR", "RL"))
    th = TimeHistory(w, fs, names, ("m",) * 4)
    p = tmp_path / "t.h5"
    write_signals(p, {"responses": TimeHistory(w[:1], fs, ("spindle_FL_acc",), ("m/s^2",)),
                      "wheel_inputs": th})
    plan = plan_excitation(BAND, "auto", target=p)
    # reference: brick-wall band of the whole record's FFT (Welch's 4 s Hann segments leak a
    # little of the steep low-frequency power into the band's first lines)
    W = np.fft.rfft(w, axis=1)
    fk = np.fft.rfftfreq(w.shape[1], 1 / fs)
    inb = (fk >= BAND[0]) & (fk <= BAND[1])
    ref = np.sqrt(2 * np.sum(np.abs(W[:, inb]) ** 2, axis=1)) / w.shape[1]
    np.testing.assert_allclose(plan.rms, ref, rtol=0.2)
    tab = plan.spectrum
    assert tab.shape[1] == 5 and tab[0, 1] > 10 * tab[-1, 1]     # falls with frequency
    with pytest.raises(IdentificationError, match="wheel_inputs"):
        q = tmp_path / "r.h5"
        write_signals(q, {"responses": th})
        plan_excitation(BAND, "auto", target=q)


def test_parse_band():
    assert parse_band("0.5-50Hz") == (0.5, 50.0)
    assert parse_band("1-20") == (1.0, 20.0)
    for bad in ("50-5Hz", "abc", "1-2-3", "0-10"):
        with pytest.raises(ValueError, match="band"):
            parse_band(bad)


@pytest.mark.slow
@pytest.mark.rig
def test_write_file_plots_and_control(tmp_path):
    res = identify_rig("pid", rig="ideal", excitation="multisine", duration=2.0, n_realisations=2, level=5e-4,
                       responses=SPINDLE_CHANNELS + ("body_FL_acc",))
    out = tmp_path / "frf_pid.h5"
    path, plots = write_identification(res, out)
    assert validate(path) == []
    d = read_frf(path)
    assert d.output_names[-1] == "body_FL_acc" and d.H.shape == (5, 4, res.frf.n_freq)
    assert {"coherence", "multiple_coherence", "noise_var", "distortion_var"} <= set(d.extras)
    assert d.meta["controller"] == "pid"
    assert sorted(os.path.basename(p) for p in plots) == \
        ["frf_pid_coherence.png", "frf_pid_distortion.png", "frf_pid_frf.png"]
    sys = res.frf.to_control()
    np.testing.assert_allclose(sys.omega, 2 * np.pi * res.frf.freq)
    from rpc.io import OutputExistsError
    with pytest.raises(OutputExistsError):
        write_identification(res, out)


@pytest.mark.rig
def test_cli(tmp_path):
    r = CliRunner(mix_stderr=False) if "mix_stderr" in CliRunner.__init__.__code__.co_varnames else CliRunner()
    out = tmp_path / "frf_nlc.h5"
    args = ["identify", "--controller", "nlc", "--duration", "2", "--realisations", "2",
            "--level", "0.0005", "--no-plots", "--json", "-o", str(out)]
    res = r.invoke(main, args)
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["output"] == str(out) and s["controller"] == "nlc" and s["band_hz"] == [0.5, 50.0]
    assert set(s["multiple_coherence_min"]) == set(SPINDLE_CHANNELS)
    assert all(isinstance(v, float) for v in s["distortion_db"].values())
    # refuse to overwrite: exit 3
    res = r.invoke(main, args)
    assert res.exit_code == 3 and "exists" in res.stderr
    # bad input: one line, exit 1, no file, no traceback
    for bad in (["--band", "50-5Hz"], ["--level", "lots"], ["--responses", "nope_acc"],
                ["--target", str(tmp_path / "missing.h5")]):
        bad_out = tmp_path / "bad.h5"
        res = r.invoke(main, ["identify", "--controller", "nlc", "-o", str(bad_out), *bad])
        assert res.exit_code == 1, (bad, res.output)
        assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
        assert not bad_out.exists()


@pytest.mark.rig
def test_random_excitation_coherent_across_the_band():
    """Random noise excites an octave beyond the band's low edge and the Welch segments give four
    lines per low edge, so the band edge is not starved (it read 0.2-0.5 before)."""
    res = identify_rig("nlc", rig="ideal", excitation="random", duration=60.0, seed=0)
    assert min(res.frf.multiple_coherence_min(res.band)) > 0.85
    assert res.meta["df_hz"] <= res.band[0] / 4


@pytest.mark.slow
@pytest.mark.rig
def test_cli_both_controllers_side_by_side(tmp_path):
    out = tmp_path / "frf.h5"
    res = CliRunner().invoke(main, ["identify", "--controller", "both", "--duration", "2",
                                    "--realisations", "2", "--level", "0.0005", "--no-plots",
                                    "--json", "-o", str(out)])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert [r["controller"] for r in s["results"]] == ["nlc", "pid"]
    assert (tmp_path / "frf_nlc.h5").exists() and (tmp_path / "frf_pid.h5").exists()
    assert {(r["controller"], r["channel"]) for r in s["linearity"]} == \
        {(c, ch) for c in ("nlc", "pid") for ch in SPINDLE_CHANNELS}
    text = CliRunner().invoke(main, ["identify", "--controller", "both", "--duration", "2",
                                     "--realisations", "2", "--level", "0.0005", "--no-plots",
                                     "--force", "-o", str(out)])
    assert text.exit_code == 0 and "how linear does the rig look" in text.stdout


def test_the_emphasis_never_costs_the_identification_its_level():
    """The steepest emphasis whose drive needs no more scaling than the plain one (within 2 %):
    a rough road whose plain drive is already scaled down gets a milder emphasis or none."""
    from rpc.identify import HF_EMPHASIS, _emphasised_within_limits

    def builder(scales):
        tried = []

        def build(emphasis):
            slope = 0.0 if emphasis is None else emphasis[1]
            tried.append(slope)
            return ("plan", slope), "ex", {"scale": scales[slope]}
        return build, tried

    assert HF_EMPHASIS[1] == 1.5
    cases = [({0.0: 1.0, 0.5: 1.0, 1.0: 1.0, 1.5: 1.0}, 1.5),      # within the limits: the full one
             ({0.0: 1.0, 0.5: 1.0, 1.0: 1.0, 1.5: 0.83}, 1.0),     # the default road at 55 mph
             ({0.0: 0.84, 0.5: 0.72, 1.0: 0.59, 1.5: 0.47}, 0.0),  # IRI 300: none
             ({0.0: 0.60, 0.5: 0.59, 1.0: 0.50, 1.5: 0.40}, 0.5)]
    for scales, want in cases:
        build, tried = builder(scales)
        (_, slope), _, _ = _emphasised_within_limits(build, True)
        assert slope == want, (scales, tried)
    build, tried = builder({0.0: 0.5, 1.5: 0.1})
    assert _emphasised_within_limits(build, False)[0][1] == 0.0 and tried == [0.0]   # pink: none
