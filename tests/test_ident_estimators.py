"""Welch H1 / H2 / Hv estimators: conventions, truth-model accuracy, noise bias.

Truth model: a lightly damped modal state-space system (python-control), discretised
with a zero-order hold at FS and simulated with scipy.signal.  Its exact FRF is the
discrete system evaluated on the unit circle, z = exp(j 2 pi f / FS).
"""

import numpy as np
import pytest
import scipy.signal

from identification import IdentificationError, cross_spectra, default_nperseg, estimate_frf, random_noise
from plant.signals import TimeHistory

from lti_truth import FS, exact_frf, modal_system, simulate  # noqa: E402
BAND = (0.5, 30.0)  # excitation band, Hz
CHECK = (0.6, 29.5)  # lines compared with the truth: inside the band, off its edge bins


def drives(n_in, n, seed):
    names = tuple(f"xd_{k}" for k in range(n_in))
    return random_noise(n, FS, names, ("m",) * n_in, band=BAND, rms=1.0, fade=1.0, seed=seed).signal


def responses(y):
    return TimeHistory(y, FS, tuple(f"acc_{k}" for k in range(y.shape[0])), ("m/s^2",) * y.shape[0])


def rel_error(H, Hx):
    """|H - Hx| relative to the output's row norm ||Hx[o, :, k]|| at each line."""
    return np.abs(H - Hx) / np.linalg.norm(Hx, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def run4x4():
    sysd = modal_system(4, 4)
    x = drives(4, 2 ** 16, seed=1)
    return sysd, x, responses(simulate(sysd, x.data))


@pytest.fixture(scope="module")
def run6x4():
    sysd = modal_system(6, 4, seed=3)
    x = drives(4, 2 ** 16, seed=2)
    return sysd, x, responses(simulate(sysd, x.data))


# -- the simulation helper itself ----------------------------------------------
def test_lfilter_simulation_equals_dlsim():
    sysd = modal_system(3, 2)
    u = np.random.default_rng(0).standard_normal((2, 3000))
    _, y_ref, _ = scipy.signal.dlsim((sysd.A, sysd.B, sysd.C, sysd.D, 1.0 / FS), u.T)
    y = simulate(sysd, u)
    assert np.abs(y - y_ref.T).max() < 1e-10 * np.abs(y_ref).max()


# -- conventions ---------------------------------------------------------------
def test_cross_spectra_match_scipy_csd_convention():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((2, 8192))
    y = np.vstack([scipy.signal.lfilter([0.5, 0.3], [1.0, -0.6], x[0]) + x[1], np.roll(x[1], 3)])
    cs = cross_spectra(x, y, fs=FS, nperseg=512)
    for o in range(2):
        for i in range(2):
            f, p = scipy.signal.csd(x[i], y[o], fs=FS, nperseg=512)  # E[conj(X_i) Y_o]
            np.testing.assert_allclose(cs.Gyx[o, i], p, rtol=1e-10, atol=1e-14)
        _, pyy = scipy.signal.welch(y[o], fs=FS, nperseg=512)
        np.testing.assert_allclose(cs.Gyy[o, o].real, pyy, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(cs.freq, f)
    _, pxy = scipy.signal.csd(x[0], x[1], fs=FS, nperseg=512)
    np.testing.assert_allclose(cs.Gxx[1, 0], pxy, rtol=1e-10, atol=1e-14)  # Gxx[i,j] = E[X_i conj X_j]
    assert cs.n_averages == 31 and cs.noverlap == 256


def test_cross_spectra_chunking_does_not_change_the_result(monkeypatch):
    import identification._estimators as est

    rng = np.random.default_rng(2)
    x, y = rng.standard_normal((2, 5000)), rng.standard_normal((3, 5000))
    whole = cross_spectra(x, y, fs=FS, nperseg=256)
    monkeypatch.setattr(est, "_CHUNK_SAMPLES", 5 * 256 * 3)  # 3 segments per block
    parts = cross_spectra(x, y, fs=FS, nperseg=256)
    assert parts.n_averages == whole.n_averages == 38
    np.testing.assert_allclose(parts.Gyx, whole.Gyx, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(parts.Gyy, whole.Gyy, rtol=1e-12, atol=1e-15)


def test_pure_delay_has_negative_phase_slope():
    """y(t) = x(t - d): H = exp(-j 2 pi f d), phase -360 f d degrees (a lag)."""
    d = 3  # samples
    x = drives(1, 2 ** 14, seed=4)
    y = np.zeros_like(x.data)
    y[:, d:] = x.data[:, :-d]
    frf = estimate_frf(x, responses(y), nperseg=1024).band(*CHECK)
    expected = np.exp(-2j * np.pi * frf.freq * d / FS)
    # residual error: leakage of the d-sample shift within 1024-sample segments, ~ d/nperseg
    assert np.abs(frf.H[0, 0] - expected).max() < 0.01
    assert np.all(np.angle(frf.H[0, 0] / expected) ** 2 < 1e-4)


def test_default_segment_length_gives_enough_averages():
    for n in (1000, 2 ** 14, 100_000):
        L = default_nperseg(n)
        assert (n - L) // (L // 2) + 1 >= 32
        assert L & (L - 1) == 0
        assert (n - 2 * L) // L + 1 < 32  # the next power of two would give too few


# -- truth model: noise-free --------------------------------------------------------
@pytest.mark.parametrize("estimator", ["H1", "H2", "Hv"])
def test_square_system_matches_exact_frf(run4x4, estimator):
    sysd, x, y = run4x4
    frf = estimate_frf(x, y, estimator=estimator, nperseg=4096)
    assert frf.H.shape == (4, 4, 2049) and frf.estimator == estimator
    assert frf.meta["n_averages"] == 31
    frf = frf.band(*CHECK)
    Hx = exact_frf(sysd, frf.freq)
    err = rel_error(frf.H, Hx).max(axis=(0, 1))
    # Away from the lightly damped 2.5 Hz mode (zeta = 0.03, half-power bandwidth 0.15 Hz)
    # the error is < 2.5 % of the output's response (Hann leakage of the segment edges).
    # Near it the window leakage of the ~2 s decay acts as noise (multiple coherence
    # 0.96-0.98) and the random error of 31 averages reaches 6-7.5 % (H2 2.5x more: it
    # divides by the output spectra, which are nearly rank one at that mode).
    near = np.abs(frf.freq - 2.5) < 0.5
    assert err[~near].max() < (0.03 if estimator == "H2" else 0.025)
    assert err[near].max() < (0.2 if estimator == "H2" else 0.1)
    assert np.median(err) < 2e-3
    # phase right (sign convention): median phase error below 0.1 degree
    assert np.degrees(np.median(np.abs(np.angle(frf.H / Hx)))) < 0.1


def test_square_system_coherence_near_one(run4x4):
    _, x, y = run4x4
    frf = estimate_frf(x, y, nperseg=4096).band(*CHECK)
    assert frf.multiple_coherence.shape == (4, frf.n_freq)
    assert frf.coherence.shape == (4, 4, frf.n_freq)
    away = np.abs(frf.freq - 2.5) > 0.5
    assert frf.multiple_coherence[:, away].min() > 0.98
    assert np.all(frf.multiple_coherence_min(CHECK) > 0.9)
    # an input alone never explains more than all inputs together (exact for the estimates)
    assert np.all(frf.coherence <= frf.multiple_coherence[:, None, :] + 1e-9)
    assert np.all((frf.coherence >= 0) & (frf.coherence <= 1))


@pytest.mark.parametrize("estimator", ["H1", "H2", "Hv"])
def test_non_square_system_matches_exact_frf(run6x4, estimator):
    sysd, x, y = run6x4
    frf = estimate_frf(x, y, estimator=estimator, nperseg=4096).band(*CHECK)
    assert frf.H.shape[:2] == (6, 4)
    Hx = exact_frf(sysd, frf.freq)
    err = rel_error(frf.H, Hx).max(axis=(0, 1))
    near = np.abs(frf.freq - 2.5) < 0.5
    # same reasoning as the square case; H2 suffers most from the near-rank-one output
    # spectra of the dominant mode with 6 outputs and only 3 modes
    assert err[~near].max() < (0.15 if estimator == "H2" else 0.05)
    assert np.median(err) < 2e-3
    assert np.degrees(np.median(np.abs(np.angle(frf.H / Hx)))) < 0.1


def test_h2_refuses_fewer_outputs_than_inputs(run6x4):
    _, x, y = run6x4
    with pytest.raises(IdentificationError, match="H2 needs at least as many outputs"):
        estimate_frf(x, y.select(["acc_0", "acc_1"]), estimator="H2")


# -- truth model with noise: coherence and bias --------------------------------------
@pytest.fixture(scope="module")
def siso():
    sysd = modal_system(1, 1, modes=((4.0, 0.05), (12.0, 0.05)), seed=3)
    x = drives(1, 2 ** 16, seed=2)
    return sysd, x, simulate(sysd, x.data)


def test_output_noise_coherence_and_bias(siso):
    """Output noise n: gamma^2 = SNR/(1+SNR); H1 unbiased; H2 = H / gamma^2 (biased high)."""
    sysd, x, y = siso
    sigma = 0.5 * y.std()
    yn = y + sigma * np.random.default_rng(5).standard_normal(y.shape)
    L = 2048
    res = {e: estimate_frf(x, responses(yn), estimator=e, nperseg=L).band(1.0, 29.0)
           for e in ("H1", "H2", "Hv")}
    f = res["H1"].freq
    Hx = exact_frf(sysd, f)[0, 0]
    cs = cross_spectra(x, responses(yn), nperseg=L)
    gxx = cs.Gxx[0, 0].real[(cs.freq >= 1.0) & (cs.freq <= 29.0)]  # measured input PSD, m^2/Hz
    gnn = 2.0 * sigma ** 2 / FS  # one-sided PSD of white noise, unit^2/Hz
    snr = np.abs(Hx) ** 2 * gxx / gnn
    g_expected = snr / (1.0 + snr)
    g = res["H1"].multiple_coherence[0]
    assert g_expected.min() < 0.05 and g_expected.max() > 0.95  # the test spans the whole range
    # estimator bias of gamma^2 is about (1 - gamma^2)/n_avg (63 averages), random error
    # about sqrt(2/n_avg) (1 - gamma^2): 0.02 on the median, 0.01 on the mean
    assert np.median(np.abs(g - g_expected)) < 0.02
    assert abs(np.mean(g - g_expected)) < 0.01
    assert np.all(res["H1"].coherence[0, 0] == pytest.approx(g, abs=1e-12))  # SISO: ordinary = multiple
    mid = (g_expected > 0.3) & (g_expected < 0.95)  # where the bias is large and the scatter small
    assert mid.sum() > 100
    r1 = np.abs(res["H1"].H[0, 0]) / np.abs(Hx)
    r2 = np.abs(res["H2"].H[0, 0]) / np.abs(Hx)
    rv = np.abs(res["Hv"].H[0, 0]) / np.abs(Hx)
    assert np.median(r1[mid]) == pytest.approx(1.0, abs=0.03)  # unbiased by output noise
    assert np.median((r2 * g_expected)[mid]) == pytest.approx(1.0, abs=0.05)  # |H2| = |H| / gamma^2
    assert np.median(r2[mid]) > 1.2
    assert np.all((rv[mid] >= r1[mid] - 1e-9) & (rv[mid] <= r2[mid] + 1e-9))  # Hv between H1 and H2
    # the phase is not biased by output noise
    assert np.degrees(np.median(np.abs(np.angle(res["H2"].H[0, 0][mid] / Hx[mid])))) < 3.0


def test_input_noise_biases_h1_low_and_leaves_h2(siso):
    """Noise m on the measured input: H1 = H Gxx / (Gxx + Gmm), H2 unbiased."""
    sysd, x, y = siso
    sigma_m = 0.5
    xm = TimeHistory(x.data + sigma_m * np.random.default_rng(6).standard_normal(x.data.shape),
                     FS, x.names, x.units)
    L = 2048
    h1 = estimate_frf(xm, responses(y), estimator="H1", nperseg=L).band(1.0, 29.0)
    h2 = estimate_frf(xm, responses(y), estimator="H2", nperseg=L).band(1.0, 29.0)
    Hx = exact_frf(sysd, h1.freq)[0, 0]
    gxx = 1.0 / (BAND[1] - BAND[0])  # nominal input PSD in band, m^2/Hz (rms 1 m)
    gmm = 2.0 * sigma_m ** 2 / FS
    expected = gxx / (gxx + gmm)  # 0.87
    assert np.median(np.abs(h1.H[0, 0]) / np.abs(Hx)) == pytest.approx(expected, abs=0.02)
    assert np.median(np.abs(h2.H[0, 0]) / np.abs(Hx)) == pytest.approx(1.0, abs=0.02)


def test_mimo_output_noise_multiple_coherence(run4x4):
    """Multiple coherence of output o = SNR_o / (1 + SNR_o), SNR_o = (H Gxx H^H)_oo / Gnn."""
    sysd, x, y = run4x4
    sigma = 0.4 * y.data.std(axis=1, keepdims=True)
    yn = responses(y.data + sigma * np.random.default_rng(7).standard_normal(y.data.shape))
    L = 2048
    frf = estimate_frf(x, yn, nperseg=L)
    cs = cross_spectra(x, yn, nperseg=L)
    m = (frf.freq >= 1.0) & (frf.freq <= 29.0)
    Hx = exact_frf(sysd, frf.freq[m])
    gxx = np.moveaxis(cs.Gxx[..., m], -1, 0)
    Hf = np.moveaxis(Hx, -1, 0)
    signal = np.real(np.einsum("koi,kij,koj->ok", Hf, gxx, np.conj(Hf)))
    snr = signal / (2.0 * sigma ** 2 / FS)
    gamma2 = snr / (1.0 + snr)
    g = frf.multiple_coherence[:, m]
    assert gamma2.min() < 0.05 and gamma2.max() > 0.95
    # the estimate is biased up: E[g] ~ gamma^2 + (1 - gamma^2) n_in / n_avg (Carter 1973;
    # pure-noise value n_in / n_avg = 4/63); its scatter is ~0.05 at low coherence
    n_avg = frf.meta["n_averages"]
    g_expected = gamma2 + (1.0 - gamma2) * 4 / n_avg
    assert np.median(np.abs(g - g_expected)) < 0.03
    assert abs(np.mean(g - g_expected)) < 0.01
    assert np.mean(g - gamma2) > 0.02  # the bias is real: the uncorrected formula is off
    # H1 stays unbiased; its random error follows sqrt((1 - gamma^2) / (2 n_avg gamma^2))
    good = np.broadcast_to((gamma2 > 0.8)[:, None, :], Hx.shape)
    err = rel_error(frf.H[..., m], Hx)[good]
    bound = np.broadcast_to(np.sqrt((1 - gamma2) / (2 * n_avg * gamma2))[:, None, :], Hx.shape)[good]
    assert np.median(err / bound) < 1.5
    ratio = (frf.H[..., m] / Hx)[good]
    assert abs(np.median(ratio.real) - 1.0) < 0.01


# -- argument checking ---------------------------------------------------------------
def test_estimator_argument_errors(run4x4):
    _, x, y = run4x4
    short = TimeHistory(y.data[:, :-1], FS, y.names, y.units)
    with pytest.raises(IdentificationError, match="samples but y has"):
        estimate_frf(x, short)
    with pytest.raises(IdentificationError, match="inconsistent sample rates"):
        estimate_frf(x, TimeHistory(y.data, 2 * FS, y.names, y.units))
    with pytest.raises(IdentificationError, match="overlap"):
        estimate_frf(x, y, overlap=1.0)
    with pytest.raises(IdentificationError, match="nperseg"):
        estimate_frf(x, y, nperseg=10 ** 7)
    with pytest.raises(IdentificationError, match="estimator='H3'"):
        estimate_frf(x, y, estimator="H3")
    with pytest.raises(IdentificationError, match="TimeHistory"):
        estimate_frf(x.data, y.data)
    with pytest.raises(IdentificationError, match="fs is required"):
        cross_spectra(x.data, y.data)
    bad = np.array(x.data)
    bad[0, 5] = np.nan
    with pytest.raises(IdentificationError, match="finite"):
        cross_spectra(bad, y.data, fs=FS)
