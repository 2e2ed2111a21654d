"""Best Linear Approximation from random-phase multisines (robust method), truth-model tests.

Same modal truth model as test_ident_estimators.py (tests/lti_truth.py):
a lightly damped discrete (ZOH) state-space system, simulated with scipy.signal, exact
FRF from the discrete system on the unit circle.
"""

import numpy as np
import pytest

from identification import IdentificationError, estimate_bla, multisine
from plant.signals import TimeHistory

from lti_truth import FS, exact_frf, modal_system, simulate  # noqa: E402
N = 1024  # samples per period: line spacing 0.098 Hz, period 10.24 s
BAND = (0.5, 30.0)


def th(data, prefix, unit):
    return TimeHistory(data, FS, tuple(f"{prefix}{k}" for k in range(data.shape[0])), (unit,) * data.shape[0])


def excite(n_in, **kw):
    names = tuple(f"xd_{k}" for k in range(n_in))
    return multisine(N, FS, names, ("m",) * n_in, band=BAND, rms=1.0, **kw)


# -- noise-free linear: leakage-free -------------------------------------------------
def test_linear_noise_free_bla_is_exact_after_transients():
    """A periodic steady state has no leakage: the error is the leftover transient only.

    After n_transient periods of 10.24 s the slowest mode (tau = 1/(zeta omega) = 2.1 s) has
    decayed by exp(-n * 4.8); with 5 periods that is 4e-11 -> error ~1e-10 of the response.
    """
    sysd = modal_system(4, 4)
    errors = {}
    for n_tr in (1, 5):
        ex = excite(4, n_realisations=2, n_periods=2, n_transient=n_tr, seed=3)
        bla = estimate_bla(ex.signal, th(simulate(sysd, ex.signal.data), "acc_", "m/s^2"), ex.design)
        Hx = exact_frf(sysd, bla.freq)
        errors[n_tr] = (np.abs(bla.H - Hx) / np.linalg.norm(Hx, axis=1, keepdims=True)).max()
        np.testing.assert_allclose(bla.freq, ex.design.freq)
    assert errors[5] < 1e-9
    assert errors[1] > 1e3 * errors[5]  # ... and it is the transient that limits it
    assert bla.estimator == "BLA" and bla.n_realisations == 2
    assert bla.noise_var.max() < 1e-18 and bla.distortion_var.max() < 1e-18
    np.testing.assert_allclose(bla.multiple_coherence, 1.0, atol=1e-9)


@pytest.mark.parametrize("scheme", ["auto", "independent"])
def test_non_square_and_dft_scheme_exact(scheme):
    sysd = modal_system(6, 3, seed=4)
    ex = excite(3, n_realisations=2, n_periods=1, n_transient=5, scheme=scheme, seed=5)
    assert ex.design.scheme == ("dft" if scheme == "auto" else "independent")
    bla = estimate_bla(ex.signal, th(simulate(sysd, ex.signal.data), "acc_", "m/s^2"), ex.design)
    assert bla.H.shape == (6, 3, ex.design.n_lines)
    Hx = exact_frf(sysd, bla.freq)
    assert (np.abs(bla.H - Hx) / np.linalg.norm(Hx, axis=1, keepdims=True)).max() < 1e-9
    assert bla.noise_var is None and bla.distortion_var is None  # one period: no noise estimate


def test_records_per_experiment_equal_one_record():
    sysd = modal_system(2, 2)
    ex = excite(2, n_realisations=2, n_periods=2, n_transient=2, seed=6)
    y = th(simulate(sysd, ex.signal.data), "acc_", "m/s^2")
    whole = estimate_bla(ex.signal, y, ex.design)
    L = ex.design.block_length
    cut = lambda s: [TimeHistory(s.data[:, b * L:(b + 1) * L], FS, s.names, s.units)
                     for b in range(ex.design.n_blocks)]
    parts = estimate_bla(cut(ex.signal), cut(y), ex.design)
    np.testing.assert_array_equal(parts.H, whole.H)


# -- linear system with output noise: no distortion ------------------------------------
@pytest.fixture(scope="module")
def linear_run():
    sysd = modal_system(4, 4)
    ex = excite(4, n_realisations=6, n_periods=2, n_transient=3, seed=3)
    v = simulate(sysd, ex.signal.data)
    return sysd, ex, v


def test_linear_with_noise_shows_no_distortion(linear_run):
    sysd, ex, v = linear_run
    sigma = 0.05 * v.std(axis=1, keepdims=True)
    y = v + sigma * np.random.default_rng(9).standard_normal(v.shape)
    bla = estimate_bla(ex.signal, th(y, "acc_", "m/s^2"), ex.design)
    total, noise = bla.meta["total_var"], bla.noise_var
    # Total (over 6 realisations, 10 dof per line) and noise (over periods) estimate the same
    # variance: their band averages agree to sqrt(1/(5 * 1208 pair-lines)) ~ 1 %; allow 5 %.
    assert total.mean() / noise.mean() == pytest.approx(1.0, abs=0.05)
    assert np.median(total / noise) == pytest.approx(1.0, abs=0.1)
    # The clipped difference max(total - noise, 0) only keeps positive scatter: with a
    # 10-dof total and a 12-dof noise estimate E[(chi2_10/10 - chi2_12/12)+] = 0.24 of the
    # noise variance (0.236: the law's expectation, drawn here from the two chi-square laws by
    # Monte Carlo, +-0.001), averaged here over 4832 pair-lines (+-0.01); a real distortion is
    # >> 1 (below).
    rng = np.random.default_rng(0)
    clipped = np.mean(np.maximum(rng.chisquare(10, 10 ** 6) / 10 - rng.chisquare(12, 10 ** 6) / 12, 0.0))
    assert bla.distortion_var.mean() / noise.mean() == pytest.approx(clipped, abs=0.05)
    # the estimate agrees with the truth within its own stated uncertainty: for a complex
    # Gaussian error with E|e|^2 = var the median of |e| / sqrt(var) is sqrt(ln 2) = 0.83
    z = np.abs(bla.H - exact_frf(sysd, bla.freq)) / np.sqrt(total)
    assert np.median(z) == pytest.approx(np.sqrt(np.log(2)), abs=0.08)


# -- static nonlinearity after the linear system -------------------------------------
def test_cubic_nonlinearity_distortion_and_bussgang_bla(linear_run):
    """y = v + alpha v^3 with v = L x: G_BLA = (1 + 3 alpha sigma_v^2) L (Bussgang; random-phase
    multisines are asymptotically Gaussian) and the stochastic distortion dominates the noise."""
    sysd, ex, v = linear_run
    d = ex.design
    Hx = exact_frf(sysd, d.freq)
    A = np.abs(d.spectra[0, :, 0, :])  # line amplitudes (n_in, n_lines), same in every experiment
    s2 = np.einsum("oil,il->o", np.abs(Hx) ** 2, A ** 2 / 2)  # steady-state variance of v_o
    np.testing.assert_allclose(s2, d.split(v).var(axis=-1).mean(axis=(0, 1, 2)), rtol=1e-6)
    alpha = 0.1 / s2  # 3 alpha sigma_v^2 = 0.3
    rng = np.random.default_rng(10)
    y = v + alpha[:, None] * v ** 3 + 1e-3 * np.sqrt(s2)[:, None] * rng.standard_normal(v.shape)
    bla = estimate_bla(ex.signal, th(y, "acc_", "m/s^2"), d)
    assert np.median(bla.distortion_var / bla.noise_var) > 1e3
    g_expected = 1.3 * Hx
    z = np.abs(bla.H - g_expected) / np.sqrt(bla.meta["total_var"])
    assert np.median(z) == pytest.approx(np.sqrt(np.log(2)), abs=0.1)
    z_linear = np.abs(bla.H - Hx) / np.sqrt(bla.meta["total_var"])
    assert np.median(z_linear) > 1.3  # the BLA is not the linear part L
    # Gaussian v: the part of alpha v^3 not correlated with v has power 6 alpha^2 sigma^6,
    # the BLA output (1 + 3 alpha sigma^2)^2 sigma^2: ratio 6 (0.1)^2 / 1.3^2 = -14.5 dB.
    # Almost all of it falls inside the band (v is dominated by the 2.5 Hz mode); 2.5 dB
    # covers the share that leaves the band and the difference of its spectral shape.
    level = bla.distortion_db(BAND)
    assert level.shape == (4,)
    np.testing.assert_allclose(level, 10 * np.log10(6 * 0.1 ** 2 / 1.3 ** 2), atol=2.5)
    # per line the db-average sees the broadband distortion where the linear response is small
    assert np.all(bla.distortion_db(BAND, average="db") > level)
    assert bla.distortion_level_db().shape == bla.H.shape


def test_distortion_level_rises_with_amplitude(linear_run):
    sysd, ex, v = linear_run
    s2 = v.var(axis=1)
    levels = []
    for a in (0.02, 0.1):
        y = v + (a / s2)[:, None] * v ** 3
        levels.append(estimate_bla(ex.signal, th(y, "acc_", "m/s^2"), ex.design).distortion_db())
    # distortion power ~ alpha^2: 5x alpha -> about +14 dB (less the BLA gain change)
    assert np.all(levels[1] - levels[0] > 10.0)


# -- argument checking ---------------------------------------------------------------
def test_bla_argument_errors():
    ex = excite(2, n_realisations=2, n_periods=2, n_transient=1, seed=1)
    y = th(np.zeros((1, ex.design.n_samples)), "acc_", "m/s^2")
    with pytest.raises(IdentificationError, match="does not fit the multisine design"):
        estimate_bla(ex.signal, th(np.zeros((1, 100)), "acc_", "m/s^2"), ex.design)
    with pytest.raises(IdentificationError, match="the design drives 2"):
        estimate_bla(y, y, ex.design)
    with pytest.raises(IdentificationError, match="MultisineDesign"):
        estimate_bla(ex.signal, y, "design")
    with pytest.raises(IdentificationError, match="records given"):
        estimate_bla([ex.signal], [y], ex.design)
    with pytest.raises(IdentificationError, match="singular"):
        estimate_bla(th(np.zeros((2, ex.design.n_samples)), "u", "m"), y, ex.design)
    with pytest.raises(IdentificationError, match="fs="):
        estimate_bla(TimeHistory(ex.signal.data, 2 * FS, ex.signal.names, ex.signal.units), y, ex.design)


def test_single_realisation_has_no_distortion_estimate():
    sysd = modal_system(2, 2)
    ex = excite(2, n_realisations=1, n_periods=3, n_transient=3, seed=2)
    bla = estimate_bla(ex.signal, th(simulate(sysd, ex.signal.data), "acc_", "m/s^2"), ex.design)
    assert bla.noise_var is not None and bla.distortion_var is None
    assert bla.multiple_coherence is None  # 2 records for 2 inputs: coherence undefined
    with pytest.raises(IdentificationError, match="no nonlinear-distortion variance"):
        bla.distortion_db()
