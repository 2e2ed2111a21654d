"""Drive iteration (rpc.iteration, ``rpc iterate``): the laws on a linear stand-in, the limits,
back-off, resume, bad targets, and one short NLC run on the nonlinear rig."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from scipy import signal

from identification._frf import FrequencyResponse
from plant.channels import SPINDLE_CHANNELS, drive_channels
from rpc.iteration import IterationError, PlaySafety, iterate
from plant.signals import TimeHistory

FS = 1024.0
OMEGA = 2 * np.pi * np.array([1.5, 1.7, 2.0, 2.3])        # "wheel" poles of the stand-in (rad/s)
ZETA = 0.3
COUPLING = np.eye(4) + 0.15 * (np.ones((4, 4)) - np.eye(4))


class LinearRig:
    """A 4x4 discrete LTI stand-in: y = M diag(G_i) u, G_i(s) = s^2 w^2 / (s^2 + 2 z w s + w^2)
    (drive in m -> acceleration in m/s^2), bilinear at 1024 Hz, simulated in periodic steady
    state (the drive is repeated three times, the last period kept) so that its FFT relation is
    exact.  ``calls`` counts the drives played."""

    def __init__(self) -> None:
        self.tf = []
        for w in OMEGA:
            b, a = signal.bilinear([w ** 2, 0.0, 0.0], [1.0, 2 * ZETA * w, w ** 2], fs=FS)
            self.tf.append((b, a))
        self.calls = 0
        self.drives: list[np.ndarray] = []

    def response(self, u: np.ndarray) -> np.ndarray:
        n = u.shape[1]
        g = np.array([signal.lfilter(b, a, np.tile(row, 3))[-n:] for (b, a), row in zip(self.tf, u)])
        return COUPLING @ g

    def __call__(self, drive: TimeHistory) -> TimeHistory:
        self.calls += 1
        self.drives.append(drive.data.copy())
        return TimeHistory(self.response(drive.data), drive.fs, SPINDLE_CHANNELS, ("m/s^2",) * 4)

    def frf(self, phase_error_deg: float = 0.0) -> FrequencyResponse:
        f = np.arange(0.25, 60.0, 0.25)
        G = np.array([signal.freqz(b, a, worN=f, fs=FS)[1] for b, a in self.tf])   # (4, nf)
        H = COUPLING[:, :, None] * G[None, :, :] * np.exp(-1j * np.deg2rad(phase_error_deg))
        return FrequencyResponse(f, H, drive_channels(), ("m",) * 4, SPINDLE_CHANNELS, ("m/s^2",) * 4,
                                 estimator="exact")


# the stand-in's actuator, for the limits (a custom simulate must say what it is)
STAND_IN = dict(half_stroke=0.125, rated_current=9e-3)


def _drive(seconds: float = 4.0, rms: float = 1e-3, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    X = np.fft.rfft(rng.standard_normal((4, n)), axis=1)
    f = np.fft.rfftfreq(n, 1 / FS)
    X[:, (f < 0.5) | (f > 30)] = 0
    X[:, f > 0] /= np.sqrt(f[f > 0])        # pinkish, like a road
    x = np.fft.irfft(X, n=n, axis=1)
    return x * rms / np.sqrt(np.mean(x ** 2, axis=1, keepdims=True))


def _target(rig: LinearRig, scale: float = 1.0) -> TimeHistory:
    return TimeHistory(rig.response(scale * _drive()), FS, SPINDLE_CHANNELS, ("m/s^2",) * 4)


def test_classic_converges_at_one_minus_beta_on_a_linear_rig():
    rig = LinearRig()
    # the stand-in plays in periodic steady state and its target is periodic, not at rest: the
    # exact 1 - beta contraction is a property of the periodic problem (taper off)
    res = iterate(_target(rig), frf=rig.frf(), simulate=rig, method="classic", gain=0.5,
                  tol_pct=1e-9, max_iter=6, taper_s=0, **STAND_IN)
    err = np.array([h["max_error_pct"] for h in res.history])
    assert res.iterations == 6 and rig.calls == 6 and res.limits_ok
    ratio = err[2:] / err[1:-1]
    assert np.allclose(ratio, 0.5, atol=0.02), ratio
    # and the first guess is already good (exact FRF, tiny regularisation)
    assert err[0] < 1.0


def test_more_responses_than_drives_least_squares():
    rig = LinearRig()
    base = _target(rig)
    extra = TimeHistory(np.vstack([base.data, base.data[:2] * 0.5]), FS,
                        SPINDLE_CHANNELS + ("body_FL_acc", "body_FR_acc"), ("m/s^2",) * 6)
    H = rig.frf()
    H6 = FrequencyResponse(H.freq, np.concatenate([H.H, 0.5 * H.H[:2]]), H.input_names, H.input_units,
                           extra.names, extra.units, estimator="exact")

    def sim6(drive):
        y = rig.response(drive.data)
        return TimeHistory(np.vstack([y, 0.5 * y[:2]]), FS, extra.names, extra.units)

    res = iterate(extra, channels=extra.names, frf=H6, simulate=sim6, gain=0.5, tol_pct=0.5, max_iter=6,
                  taper_s=0, **STAND_IN)
    assert res.converged and set(res.history[-1]["error_pct"]) == set(extra.names)


def test_drive_over_a_limit_is_never_played():
    rig = LinearRig()
    big = _target(rig, scale=200.0)           # needs ~0.2 m rms of drive
    res = iterate(big, frf=rig.frf(), simulate=rig, max_iter=3, **STAND_IN)
    assert not res.limits_ok and not res.converged
    assert rig.calls == 0 and res.iterations == 0 and res.drive is None
    assert "not played" in res.message and "position" in res.message


def test_every_played_drive_is_within_the_limits():
    rig = LinearRig()
    iterate(_target(rig), frf=rig.frf(), simulate=rig, method="improved", max_iter=4, tol_pct=1e-9, **STAND_IN)
    for u in rig.drives:
        assert np.max(np.abs(u)) <= 0.1
        assert np.max(np.abs(np.diff(u, axis=1))) * FS <= 0.8


def test_improved_recovers_where_classic_diverges():
    rig = LinearRig()
    tg = _target(rig)
    bad = rig.frf(phase_error_deg=60.0)
    off = PlaySafety(preplay_factor=None, abort_factor=None)    # let it diverge: no refusal, no abort
    classic = iterate(tg, frf=bad, simulate=LinearRig(), method="classic", gain=1.9, tol_pct=1e-9,
                      max_iter=6, safety=off, **STAND_IN)
    e_c = [h["max_error_pct"] for h in classic.history]
    assert e_c[-1] > e_c[0]                    # the classic law diverges
    res = iterate(tg, frf=bad, simulate=rig, method="improved", gain=1.9, tol_pct=1e-9, max_iter=8,
                  safety=off, **STAND_IN)
    e = [h["max_error_pct"] for h in res.history]
    # the first pair moves the model to the rig: the 60 deg are one factor per line, which one
    # noise-free pair of a linear rig determines, so the second drive is the exact model's first
    # drive (its error is the taper's floor on this periodic stand-in, ~6 %), up to the law's
    # regularisation and smoothing: 10 % allowed
    exact = iterate(tg, frf=rig.frf(), simulate=LinearRig(), method="improved", max_iter=1, **STAND_IN)
    assert e[1] < 1.1 * exact.history[0]["max_error_pct"] and min(e) < 0.1 * e_c[-1]
    # the back-off (a rig that changes under the law) is tested in test_improved_law.py


def test_improved_needs_fewer_iterations_than_classic_on_linear():
    rig = LinearRig()
    tg = _target(rig)
    frf = rig.frf(phase_error_deg=20.0)       # an imperfect model
    c = iterate(tg, frf=frf, simulate=LinearRig(), method="classic", tol_pct=0.5, max_iter=12, taper_s=0,
                **STAND_IN)
    i = iterate(tg, frf=frf, simulate=LinearRig(), method="improved", tol_pct=0.5, max_iter=12, taper_s=0,
                **STAND_IN)
    assert i.converged and i.iterations < (c.iterations if c.converged else 13)


@pytest.mark.parametrize("method", ["classic", "improved"])
def test_resume_gives_identical_results(tmp_path, method):
    tg = _target(LinearRig())
    frf = LinearRig().frf(phase_error_deg=30.0)
    full = iterate(tg, frf=frf, simulate=LinearRig(), method=method, tol_pct=1e-9, max_iter=5, **STAND_IN)
    state = tmp_path / "state.h5"
    part = iterate(tg, frf=frf, simulate=LinearRig(), method=method, tol_pct=1e-9, max_iter=3,
                   state_path=state, **STAND_IN)
    assert part.iterations == 3 and state.exists()
    rest = iterate(tg, frf=None, simulate=LinearRig(), method=method, tol_pct=1e-9, max_iter=5,
                   state_path=state, resume=True, **STAND_IN)
    assert rest.iterations == 5
    for a, b in zip(full.history, rest.history):
        assert a["error_pct"] == b["error_pct"]
    np.testing.assert_array_equal(full.drive.data, rest.drive.data)


def _bad(th_fn):
    rig = LinearRig()
    return th_fn(_target(rig)), rig


@pytest.mark.parametrize("make, text", [
    (lambda t: TimeHistory(np.where(np.arange(t.n_samples) == 5, np.nan, t.data), t.fs, t.names, t.units), "NaN"),
    (lambda t: TimeHistory(t.data[:, ::8], t.fs / 8, t.names, t.units), "sample rate"),
    (lambda t: TimeHistory(t.data[:, :1000], t.fs, t.names, t.units), "at least"),
    (lambda t: TimeHistory(t.data, t.fs, t.names, ("g",) * 4), "m/s^2"),
])
def test_bad_targets_refused(make, text):
    tg, rig = _bad(make)
    with pytest.raises(IterationError, match=text.replace("^", r"\^")):
        iterate(tg, frf=rig.frf(), simulate=rig, **STAND_IN)
    assert rig.calls == 0
    with pytest.raises(IterationError, match="unknown channel"):
        iterate(_target(rig), channels=["spindle_XX_acc"], frf=rig.frf(), simulate=rig, **STAND_IN)


def test_target_at_other_rate_is_resampled():
    rig = LinearRig()
    t = _target(rig)
    from plant.signals import resample_history
    t2 = resample_history(t, 2048.0)
    res = iterate(t2, frf=rig.frf(), simulate=rig, tol_pct=1.0, max_iter=3, taper_s=0, **STAND_IN)
    assert res.converged and res.drive.fs == FS


# -- the command -----------------------------------------------------------------------------
def _write_target(path, th):
    from rpc.io import write_signals
    write_signals(path, {"responses": th})


@pytest.mark.parametrize("make, text", [
    (lambda t: TimeHistory(np.where(np.arange(t.n_samples) == 5, np.nan, t.data), t.fs, t.names, t.units), None),
    (lambda t: TimeHistory(t.data[:, :1000], t.fs, t.names, t.units), "at least"),
    (lambda t: TimeHistory(t.data, t.fs, t.names, ("g",) * 4), "m/s^2"),
])
def test_cli_bad_target_exit_1_no_output(tmp_path, make, text):
    from rpc.cli import main

    tg = _target(LinearRig())
    bad = make(tg)
    if np.all(np.isfinite(bad.data)):
        src = tmp_path / "t.h5"
        _write_target(src, bad)
    else:
        # the writers refuse NaN: write a valid CSV and put a NaN in its text
        from rpc.io import write_csv
        src = tmp_path / "t.csv"
        write_csv(src, tg)
        lines = src.read_text().splitlines()
        k = next(i for i, ln in enumerate(lines) if ln[:1].isdigit() or ln[:1] == "-") + 5
        cells = lines[k].split(",")
        cells[1] = "nan"
        lines[k] = ",".join(cells)
        src.write_text("\n".join(lines) + "\n")
    out = tmp_path / "run.h5"
    r = CliRunner().invoke(main, ["iterate", "--target", str(src), "-o", str(out)])
    assert r.exit_code == 1, r.output
    assert "Traceback" not in r.output and not out.exists()
    if text:
        assert text in r.output
    r = CliRunner().invoke(main, ["iterate", "--target", str(src), "--channels", "nope", "-o", str(out)])
    assert r.exit_code == 1 and not out.exists()


def test_cli_output_exists_exit_3(tmp_path):
    from rpc.cli import main

    out = tmp_path / "run.h5"
    out.write_text("x")
    r = CliRunner().invoke(main, ["iterate", "-o", str(out)])
    assert r.exit_code == 3


# -- the nonlinear rig ---------------------------------------------------------------------------
# short_road_target: the session's shared 100 m target (tests/conftest.py)
@pytest.mark.rig
def test_nlc_converged_drive_matches_target(short_road_target):
    from rpc.identify import identify_rig
    from innerloop import Rig, controller_from_name
    from plant.signals import resample_history

    tg = short_road_target.responses
    frf = identify_rig("nlc", rig="ideal", band=(0.5, 50.0), seed=0, n_realisations=2).frf
    res = iterate(tg, frf=frf, controller="nlc", rig="ideal", method="improved", tol_pct=5.0, max_iter=6)
    assert res.converged and res.limits_ok, res.message
    # play the final drive again, independently: the responses match the target in band
    out = resample_history(Rig(controller_from_name("nlc")).simulate(res.drive).outputs, FS)
    n, pad = tg.n_samples, res.meta["pad_samples"]         # the drive has a lead-in and lead-out
    # each as long as the default taper: 1 s at the target's 1024 Hz
    assert res.drive.n_samples == n + 2 * pad and pad == round(1.0 * FS)
    f = np.fft.rfftfreq(n, 1 / FS)
    keep = (f >= 0.5) & (f <= 50.0)
    for ch in SPINDLE_CHANNELS:
        Y = np.fft.rfft(out[ch][pad:pad + n]) * keep
        T = np.fft.rfft(tg[ch]) * keep
        e = np.fft.irfft(Y - T, n=n)
        assert 100 * np.sqrt(np.mean(e ** 2)) / np.sqrt(np.mean(np.fft.irfft(T, n=n) ** 2)) <= 5.0
    h = res.history[-1]
    assert all(0.7 < d["m3"] < 1.3 for d in h["damage_ratio"].values())
    json.dumps(res.summary())


# -- the parts: settings, records, the FRF type, the physical values ----------------------------
@pytest.mark.parametrize("kw, text", [
    (dict(gain=2.0), r"gain 2 must be in \(0, 2\)"),
    (dict(tol_pct=0.0), "> 0 and < 100"), (dict(tol_pct=150.0), "< 100"),
    (dict(max_iter=0), "max_iter must be >= 1"),
    (dict(band=(5.0, 1.0)), "0 < low < high"),
    (dict(method="newton"), "unknown method"),
    (dict(limits={"speed": 1.0}), "unknown limit"),
    (dict(weights=[1.0, -1.0, 1.0, 1.0]), "positive and finite"),
    (dict(weights=[1.0, 1.0]), "2 weights for 4 channels"),
])
def test_settings_are_checked_in_one_place(kw, text):
    from rpc.iteration import IterationSettings
    with pytest.raises(IterationError, match=text):
        IterationSettings(**kw)
    rig = LinearRig()
    with pytest.raises(IterationError, match=text):
        iterate(_target(rig), frf=rig.frf(), simulate=rig, **kw, **STAND_IN)
    assert rig.calls == 0


def test_settings_object_gives_the_same_run_and_records_round_trip():
    from rpc.iteration import IterationRecord, IterationSettings
    rig = LinearRig()
    tg = _target(rig)
    a = iterate(tg, frf=rig.frf(20.0), simulate=LinearRig(), method="improved", max_iter=3, **STAND_IN)
    s = IterationSettings(method="improved", max_iter=3)
    b = iterate(tg, s, frf=rig.frf(20.0), simulate=LinearRig(), **STAND_IN)
    assert a.history == b.history and all(isinstance(r, IterationRecord) for r in b.records)
    assert [IterationRecord.from_dict(h) for h in b.history] == list(b.records)
    assert list(b.history[0]) == ["iteration", "error_pct", "psd_error_pct", "peak_error_pct",
                                  "trac", "damage_ratio", "max_error_pct", "mean_error_pct", "step",
                                  "accepted", "limits", "max_current_a", "current_saturated",
                                  "step_next", "preplay", "predicted_error_pct", "line_gain_next",
                                  "model_next"]
    with pytest.raises(IterationError, match="not both"):
        iterate(tg, s, gain=0.3, frf=rig.frf(), simulate=rig, **STAND_IN)


def test_custom_simulate_needs_the_actuator_values():
    rig = LinearRig()
    with pytest.raises(IterationError, match="half_stroke"):
        iterate(_target(rig), frf=rig.frf(), simulate=rig)
    assert rig.calls == 0


def test_frf_must_be_a_frequency_response(tmp_path):
    from rpc.io import read_frf, write_frf
    rig = LinearRig()
    path = write_frf(tmp_path / "h.h5", rig.frf())
    with pytest.raises(IterationError, match="FrequencyResponse"):
        iterate(_target(rig), frf=str(path), simulate=rig, **STAND_IN)
    back = read_frf(path)
    assert isinstance(back, FrequencyResponse) and back.estimator == "exact"
    a = iterate(_target(rig), frf=rig.frf(), simulate=LinearRig(), max_iter=2, **STAND_IN)
    b = iterate(_target(rig), frf=back, simulate=LinearRig(), max_iter=2, **STAND_IN)
    assert a.history == b.history


def test_rig_limit_error_stops_the_run_other_errors_propagate():
    from innerloop import RigLimitError
    rig = LinearRig()

    def stops(drive):
        raise RigLimitError("stroke exceeded at FL")

    res = iterate(_target(rig), frf=rig.frf(), simulate=stops, **STAND_IN)
    assert not res.limits_ok and "left its envelope" in res.message and res.iterations == 0

    def breaks(drive):
        raise RuntimeError("not a limit")

    with pytest.raises(RuntimeError, match="not a limit"):
        iterate(_target(rig), frf=rig.frf(), simulate=breaks, **STAND_IN)
