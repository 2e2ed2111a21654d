"""The improved law (rpc.iteration.ImprovedLaw, its model in rpc.iteration.models): the model
fitted from the played pairs, the prediction it records, back-off when the error grows, resume,
and that it beats classic RPC on the nonlinear rig."""

from __future__ import annotations

import json

import numpy as np
import pytest

from plant.signals import TimeHistory
from rpc.iteration import IterationError, iterate
from rpc.iteration.models import pool_lines

from test_iterate import STAND_IN, LinearRig, _target


def test_pool_lines_sums_the_neighbours():
    x = np.arange(10.0) + 1j
    p = pool_lines(x, 1)
    assert p[3] == pytest.approx(x[2] + x[3] + x[4])
    assert p[0] == pytest.approx(x[0] + x[1])          # beyond the ends counts as zero
    np.testing.assert_array_equal(pool_lines(x, 0), x)


def _grey_case(seed=0, n=2048, fs=1024.0):
    """A known grey-box rig: y = c (H0 u) + g B|v(y)| (solved by fixed point; g small)."""
    from rpc.iteration.models import RecordGrid as GreyBox, even_feature

    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1 / fs)
    grid = GreyBox(n, fs, (f >= 20.0) & (f <= 200.0))
    nf = grid.band_lines.size
    H0 = rng.standard_normal((3, 2, nf)) + 1j * rng.standard_normal((3, 2, nf))
    H0[:, :, ~grid.band_lines] = 0                          # as the iteration's FRF on its grid
    c = np.array([1.2, 0.8 * np.exp(0.5j), np.exp(-1j)])[:, None] * np.ones(nf)
    # 1/s: |g|/omega <= 80/(2 pi 20 Hz) = 0.64, so that the rig's own fixed point contracts
    g = np.array([80.0, -60.0j, 40.0])[:, None] * np.ones(nf)

    def rig(U):
        lin = c * np.einsum("oif,if->of", H0, U)
        lin[:, ~grid.band_lines] = 0
        Y = lin
        for _ in range(80):
            Y = lin + g * even_feature(Y, grid)
        assert np.linalg.norm(Y - lin - g * even_feature(Y, grid)) < 1e-9 * np.linalg.norm(Y)
        return Y

    U = np.fft.rfft(rng.standard_normal((2, n)), axis=1)
    return grid, H0, c, g, rig, U


def test_grey_box_fit_recovers_a_known_rig():
    from rpc.iteration.models import fit_grey_box

    grid, H0, c_true, g_true, rig, U = _grey_case()
    c, g = fit_grey_box(H0, grid.cut(U)[None], grid.cut(rig(U))[None], grid)
    inner = np.flatnonzero(grid.band_lines)[10:-10]       # not the pooled window's halved ends
    # shrinkage towards c = 1, g = 0 by 1 % of the band's mean pooled energy: c within 5 %;
    # g within 10 % on the lines where the even term has energy (|v| falls as 1/f: 20-60 Hz)
    np.testing.assert_allclose(c[:, inner], c_true[:, inner], rtol=0.05)
    low = inner[grid.iw[inner].imag < 2 * np.pi * 60]
    np.testing.assert_allclose(g[:, low], g_true[:, low], rtol=0.1)
    assert np.all(c[:, ~grid.band_lines] == 1) and np.all(g[:, ~grid.band_lines] == 0)


def test_kept_pair_features_give_the_same_fit():
    """The law keeps each pair's even feature (made once); the fit with them is the fit that
    makes them again."""
    from rpc.iteration.models import fit_grey_box, pair_features

    grid, H0, c_true, g_true, rig, U = _grey_case(2)
    Us = np.array([grid.cut(U), grid.cut(1.2 * U)])
    Ys = np.array([grid.cut(rig(U)), grid.cut(rig(1.2 * U))])
    F = np.concatenate([pair_features(Ys[:1], grid), pair_features(Ys[1:], grid)])
    for a, b in zip(fit_grey_box(H0, Us, Ys, grid), fit_grey_box(H0, Us, Ys, grid, F)):
        np.testing.assert_array_equal(a, b)


def test_newton_step_on_the_model_reaches_a_target_the_linear_step_misses():
    from rpc.iteration._lines import tikhonov_inverse
    from rpc.iteration.models import fit_grey_box, newton_step

    grid, H0, c_true, g_true, rig, U = _grey_case(1)
    U0 = U
    Y0 = rig(U0)
    c, g = fit_grey_box(H0, grid.cut(U0)[None], grid.cut(Y0)[None], grid)
    H = H0 * c[:, None, :]
    Hinv = tikhonov_inverse(H, 1e-6, np.ones(3))
    Yt = rig(1.3 * U0)                                     # a target the rig can make
    E = Yt - Y0
    lin = rig(U0 + np.einsum("ijf,jf->if", Hinv, E))
    new = rig(U0 + newton_step(H, Hinv, g, E, Y0, grid))
    r = lambda X: np.linalg.norm(X[:, grid.band_lines])  # noqa: E731
    assert r(Yt - new) < 0.2 * r(Yt - lin) and r(Yt - new) < 0.05 * r(E)


def test_prediction_is_recorded_and_exact_on_an_exact_linear_model(tmp_path):
    # exact FRF, a periodic problem (taper off): the model's prediction is the measurement
    rig = LinearRig()
    state = tmp_path / "run.h5"
    res = iterate(_target(rig), frf=rig.frf(), simulate=rig, method="improved", tol_pct=1e-9,
                  max_iter=3, taper_s=0, state_path=state, **STAND_IN)
    for h in res.history:
        assert set(h["predicted_error_pct"]) == set(h["error_pct"])
    h0 = res.history[0]
    for c in h0["error_pct"]:
        assert h0["predicted_error_pct"][c] == pytest.approx(h0["error_pct"][c], rel=1e-6, abs=1e-9)
    s = json.loads(json.dumps(res.summary()))
    assert "predicted_error_pct" in s["history"][1]
    # the pre-play check uses the same model: the FRF for u0, the law's own model after it
    assert h0["preplay"]["basis"] == "frf"
    assert all(h["preplay"]["basis"] == "played + law model step" for h in res.history[1:])
    from rpc.io import read_run
    arr = read_run(state).arrays["predicted_error_pct"]
    assert arr.shape == (len(res.history), 4) and len(res.history) >= 2
    np.testing.assert_allclose(arr[0], list(h0["predicted_error_pct"].values()))


def test_classic_records_no_prediction():
    rig = LinearRig()
    res = iterate(_target(rig), frf=rig.frf(), simulate=rig, method="classic", max_iter=2, **STAND_IN)
    assert all("predicted_error_pct" not in h for h in res.history)


class GlitchRig(LinearRig):
    """The linear stand-in whose response to drive number ``at`` (only) is ``jump`` x too large
    (a disturbed run)."""

    def __init__(self, at: int = 3, jump: float = 1.8) -> None:
        super().__init__()
        self.at, self.jump = at, jump

    def __call__(self, drive: TimeHistory) -> TimeHistory:
        out = super().__call__(drive)
        g = self.jump if self.calls == self.at else 1.0
        return TimeHistory(out.data * g, out.fs, out.names, out.units)


def test_backs_off_when_the_error_grows_and_returns_the_best_drive():
    base = LinearRig()
    tg = _target(base)
    rig = GlitchRig()
    res = iterate(tg, frf=base.frf(phase_error_deg=20.0), simulate=rig, method="improved",
                  tol_pct=1e-9, max_iter=6, taper_s=0, **STAND_IN)
    h = res.history
    e = [r["max_error_pct"] for r in h]
    assert h[0]["accepted"] and h[1]["accepted"]
    assert not h[2]["accepted"] and e[2] > e[1]          # the jump: the error grew
    assert h[2]["step_next"] == pytest.approx(0.5)        # the step halved
    k_best = int(np.argmin(e))
    assert h[k_best]["accepted"]
    np.testing.assert_array_equal(res.drive.data, rig.drives[k_best])    # never a rejected drive
    # the next drive starts from the best one (with the model refitted to every pair, the
    # rejected one too): it does better than the rejected drive, and the run goes on
    assert e[3] < 0.1 * e[2] and h[3]["step"] == pytest.approx(0.5)


@pytest.mark.parametrize("split", [2, 4])
@pytest.mark.parametrize("coherence", [None, 0.6])
def test_resume_is_identical_to_an_uninterrupted_run(tmp_path, split, coherence):
    # with a coherence the line gain moves from the identification's after drive 2: the run
    # file keeps both
    from dataclasses import replace

    tg = _target(LinearRig())
    frf = LinearRig().frf(phase_error_deg=45.0)
    if coherence is not None:
        frf = replace(frf, multiple_coherence=np.full((4, frf.freq.size), coherence))
    full = iterate(tg, frf=frf, simulate=LinearRig(), method="improved", tol_pct=1e-9, max_iter=6,
                   **STAND_IN)
    state = tmp_path / "state.h5"
    iterate(tg, frf=frf, simulate=LinearRig(), method="improved", tol_pct=1e-9, max_iter=split,
            state_path=state, **STAND_IN)
    rest = iterate(tg, frf=None, simulate=LinearRig(), method="improved", tol_pct=1e-9, max_iter=6,
                   state_path=state, resume=True, **STAND_IN)
    assert rest.history == full.history                   # errors, predictions, steps
    np.testing.assert_array_equal(full.drive.data, rest.drive.data)


def test_a_run_file_of_the_earlier_improved_law_is_refused(tmp_path):
    from rpc.io import read_run, write_run
    tg = _target(LinearRig())
    state = tmp_path / "state.h5"
    iterate(tg, frf=LinearRig().frf(), simulate=LinearRig(), method="improved", tol_pct=1e-9,
            max_iter=2, state_path=state, **STAND_IN)
    run = read_run(state)
    arrays = {k: v for k, v in run.arrays.items() if k not in ("U_pairs", "Y_pairs", "H_op", "grey_g")}
    meta = dict(run.meta, scalars={k: v for k, v in run.meta["scalars"].items() if k != "n_record"})
    write_run(state, arrays=arrays, signals=run.signals, meta=meta, force=True)
    before = state.read_bytes()
    with pytest.raises(IterationError, match="earlier improved law"):
        iterate(tg, simulate=LinearRig(), method="improved", tol_pct=1e-9, max_iter=4,
                state_path=state, resume=True, **STAND_IN)
    assert state.read_bytes() == before


def test_cli_refuses_a_gain_for_the_improved_law(tmp_path):
    from click.testing import CliRunner
    from rpc.cli import main

    out = tmp_path / "run.h5"
    r = CliRunner().invoke(main, ["iterate", "--method", "improved", "--gain", "0.7", "-o", str(out)])
    assert r.exit_code == 1 and "--gain is the classic law's step" in r.output
    assert len(r.output.strip().splitlines()) == 1 and not out.exists()


# -- the nonlinear rig -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_case(short_road_target, ideal_nlc_rig, ideal_nlc_frf):
    # the session's shared target, ideal NLC rig and its FRF (tests/conftest.py): the numbers
    # depend on the rig, which is the ideal one explicitly
    return short_road_target, ideal_nlc_rig, ideal_nlc_frf


@pytest.mark.rig
def test_improved_beats_classic_on_the_nonlinear_rig(short_case):
    tg, rig, frf = short_case
    runs = {m: iterate(tg.responses, frf=frf, controller=rig, method=m, tol_pct=2.0, max_iter=6)
            for m in ("classic", "improved")}
    c, i = runs["classic"], runs["improved"]
    assert i.converged and i.limits_ok, i.message
    assert i.iterations < (c.iterations if c.converged else 7)
    # the model explains part of the error: its prediction of the second drive is below the
    # first drive's measured error (what an unchanged drive would give)
    h = i.history
    assert max(h[1]["predicted_error_pct"].values()) < h[0]["max_error_pct"]


def test_miss_line_gain_is_one_over_one_plus_the_relative_miss():
    """Where the model predicted the played step's change exactly the next step is a full one;
    where it missed by as much as the change (sigma^2 = 1) it is halved; no gain off the band."""
    from rpc.iteration.laws import miss_line_gain
    from rpc.iteration.models import RecordGrid as GreyBox

    rng = np.random.default_rng(3)
    n, fs = 65536, 1024.0
    f = np.fft.rfftfreq(n, 1 / fs)
    grid = GreyBox(n, fs, (f >= 5.0) & (f <= 45.0))
    cplx = lambda: rng.standard_normal((4, f.size)) + 1j * rng.standard_normal((4, f.size))  # noqa: E731
    Y_ref, change, miss = cplx(), cplx(), cplx()
    sigma = np.where(f < 20.0, 0.0, 1.0)                  # exact below 20 Hz, sigma^2 = 1 above
    Y_pred = Y_ref + change
    Y = Y_pred + sigma * miss
    beta = miss_line_gain(Y, Y_pred, Y_ref, grid, 0.05)   # LawSettings.shipped().miss_rel_width
    assert beta.shape == f.shape
    np.testing.assert_allclose(beta[(f >= 5.0) & (f < 18.0)], 1.0)
    # pooled over +-5 % of the frequency (at least 147 lines x 4 channels): within 15 % of 1/2
    np.testing.assert_allclose(beta[(f > 23.0) & (f <= 45.0)], 0.5, rtol=0.15)
    assert np.all(beta[~grid.band_lines] == 0)


def test_the_line_gain_grows_from_the_identifications_where_the_model_predicts_the_rig():
    """An identification that says coherence 0.5 everywhere gives the first step half the
    error's correction.  The rig is the exact linear stand-in behind a 20 degree phase error of
    the FRF: after its first pair the model predicts the rig, the measured line gain goes to ~1
    and the next drives contract much faster than a half step would (x0.5 a drive)."""
    from dataclasses import replace

    rig = LinearRig()
    frf = rig.frf(phase_error_deg=20.0)
    frf = replace(frf, multiple_coherence=np.full((4, frf.freq.size), 0.5))
    res = iterate(_target(rig), frf=frf, simulate=rig, method="improved", tol_pct=1e-9, max_iter=4,
                  taper_s=0, **STAND_IN)
    e = [h["max_error_pct"] for h in res.history]
    assert e[1] == pytest.approx(0.5 * e[0], rel=0.2)          # the identification's half step
    assert e[2] < 0.1 * e[1] and e[3] < e[2]
    # each record says the gain of the step made after it, weighted by the error it corrects
    g = [h["line_gain_next"] for h in res.history]
    assert g[0] == pytest.approx(0.5) and g[1] > 0.9 and all(0.5 - 1e-12 <= x <= 1.0 for x in g)


def test_local_mean_window_follows_the_frequency():
    from rpc.iteration._lines import local_mean

    f = np.arange(0.0, 50.25, 0.25)
    x = np.arange(f.size, dtype=float)
    m = local_mean(f, x, 0.03)
    k40 = int(np.searchsorted(f, 40.0))                 # +-1.2 Hz: 4 lines each side
    assert m[k40] == pytest.approx(x[k40 - 4:k40 + 5].mean())
    k5 = int(np.searchsorted(f, 5.0))                   # +-0.15 Hz: the line alone
    assert m[k5] == x[k5] and m[0] == x[0]


def test_smooth_frf_draws_a_scattered_estimate_to_the_truth_and_keeps_a_clean_one():
    """A smooth rig FRF estimated with 50 % scatter at the band's top (the BLA's variance says
    so): the smoothed estimate is several times closer to the truth there; where the variance
    is small the estimate is nearly untouched; without a variance it is returned as it is."""
    from rpc.iteration._lines import smooth_frf

    rng = np.random.default_rng(1)
    f = np.arange(0.5, 50.01, 0.25)
    wn = 2 * np.pi * 9.0
    s = 2j * np.pi * f
    true = (s ** 2 * wn ** 2 / (s ** 2 + 2 * 0.3 * wn * s + wn ** 2))[None, None] * np.ones((2, 2, 1))
    rel_std = np.where(f > 35.0, 0.5, 0.01)
    var = (rel_std * np.abs(true)) ** 2 / 2                  # per element; the row sums 2 of them
    noise = (rng.standard_normal(true.shape) + 1j * rng.standard_normal(true.shape)) / np.sqrt(2)
    est = true + noise * np.sqrt(var)
    sm = smooth_frf(f, est, var, 0.03, 0.1)   # the improved law's LawSettings values
    top, low = f > 38.0, f < 30.0
    err = lambda h, m: np.sqrt(np.mean(np.abs(h - true)[..., m] ** 2 / np.abs(true[..., m]) ** 2))
    assert err(sm, top) < 0.4 * err(est, top)
    assert np.max(np.abs(sm - est)[..., low] / np.abs(true[..., low])) < 0.01
    assert smooth_frf(f, est, None, 0.03, 0.1) is est


def test_the_target_shaped_excitation_is_emphasised_above_20_hz(tmp_path):
    from plant.signals import TimeHistory
    from rpc.identify import HF_EMPHASIS, plan_excitation
    from rpc.io import write_signals

    rng = np.random.default_rng(0)
    fs = 1024
    w = np.cumsum(rng.standard_normal((4, 40 * fs)), axis=1) * 1e-4
    names = tuple(f"road_{c}" for c in ("FL", "FR", "RR", "RL"))
    p = tmp_path / "t.h5"
    write_signals(p, {"responses": TimeHistory(w[:1], fs, ("spindle_FL_acc",), ("m/s^2",)),
                      "wheel_inputs": TimeHistory(w, fs, names, ("m",) * 4)})
    plain = plan_excitation((0.5, 50.0), "auto", target=p, hf_emphasis=None)
    emph = plan_excitation((0.5, 50.0), "auto", target=p)
    f0, slope = HF_EMPHASIS
    ratio = emph.spectrum[:, 1:] / plain.spectrum[:, 1:]
    expect = np.maximum(1.0, emph.spectrum[:, 0] / f0) ** slope
    np.testing.assert_allclose(ratio, expect[:, None] * np.ones((1, 4)), rtol=1e-12)
    assert expect[-1] > 3.5                                  # x4 at 50 Hz
    np.testing.assert_array_equal(emph.rms, plain.rms)       # the level is still the road's
    assert "above 20 Hz" in emph.source and "above" not in plain.source


def test_the_emphasis_lifts_a_road_with_nothing_at_the_top_of_the_band(tmp_path):
    """A measured profile at low speed has nothing above ~18 Hz: above 20 Hz the emphasised
    shape is held at least at its 20 Hz value, so the identification still excites those lines."""
    from scipy import signal as sps

    from plant.signals import TimeHistory
    from rpc.identify import HF_EMPHASIS, plan_excitation
    from rpc.io import write_signals

    rng = np.random.default_rng(2)
    fs = 1024
    w = np.cumsum(rng.standard_normal((4, 40 * fs)), axis=1) * 1e-4
    w = sps.sosfiltfilt(sps.butter(8, 18.0, fs=fs, output="sos"), w, axis=1)    # nothing above 18 Hz
    names = tuple(f"road_{c}" for c in ("FL", "FR", "RR", "RL"))
    p = tmp_path / "t.h5"
    write_signals(p, {"responses": TimeHistory(w[:1], fs, ("spindle_FL_acc",), ("m/s^2",)),
                      "wheel_inputs": TimeHistory(w, fs, names, ("m",) * 4)})
    plain = plan_excitation((0.5, 50.0), "auto", target=p, hf_emphasis=None).spectrum
    emph = plan_excitation((0.5, 50.0), "auto", target=p).spectrum
    f = emph[:, 0]
    at20 = np.array([np.interp(HF_EMPHASIS[0], f, a) for a in plain[:, 1:].T])   # the road shape at 20 Hz
    top = f > 30.0
    assert np.all(plain[top, 1:] < 1e-3 * at20)                 # the road's shape: nothing there
    np.testing.assert_allclose(emph[top, 1:], np.ones((top.sum(), 1)) * at20[None, :], rtol=1e-12)
    low = f <= HF_EMPHASIS[0]
    np.testing.assert_array_equal(emph[low, 1:], plain[low, 1:])
