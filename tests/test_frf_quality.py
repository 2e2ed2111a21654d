"""rpc.campaigns.frf_quality (issue 16): FRF quality numbers and the ILC contraction predicted from the
played pairs, on a known linear MIMO system (truth-model tests)."""

import numpy as np
import pytest

from rpc.campaigns.frf_quality import PlayedPairs, contraction_prediction, frf_quality, pair_frf

FS = 256.0
N = 2048                      # 8 s records: 0.125 Hz lines
BAND = (1.0, 40.0)


def _system(scale_err: float = 0.0):
    """A 2x2 FRF on the record grid: the rig's true H and the identified Hhat = H (1 + err)."""
    f = np.fft.rfftfreq(N, 1 / FS)
    s = 2j * np.pi * f
    w0 = 2 * np.pi * 10.0
    g = w0 ** 2 / (s ** 2 + 2 * 0.3 * w0 * s + w0 ** 2)
    H = np.zeros((2, 2, f.size), complex)
    H[0, 0], H[1, 1], H[0, 1], H[1, 0] = g, 0.8 * g, 0.2 * g, 0.1 * g
    return f, H, H * (1.0 + scale_err)


def _play(H, X):
    """Responses of the linear system to drive spectra X (i, f), as time records."""
    return np.fft.irfft(np.einsum("oif,if->of", H, X), n=N, axis=-1)


def _classic_run(H, Hhat, beta, n_iter, seed=0):
    """A classic iteration on the linear system: u0 = Hhat+ yt, u += beta Hhat+ e; returns the
    played pairs, the inverse and the band mask."""
    f = np.fft.rfftfreq(N, 1 / FS)
    inb = (f >= BAND[0]) & (f <= BAND[1])
    rng = np.random.default_rng(seed)
    Yt = np.zeros((2, f.size), complex)
    Yt[:, inb] = rng.standard_normal((2, inb.sum())) + 1j * rng.standard_normal((2, inb.sum()))
    Hinv = np.zeros((2, 2, f.size), complex)
    Hinv[:, :, inb] = np.moveaxis(np.linalg.inv(np.moveaxis(Hhat[:, :, inb], -1, 0)), 0, -1)
    U = np.einsum("iof,of->if", Hinv, Yt)
    pairs = PlayedPairs()
    errs = []
    for _ in range(n_iter):
        u = np.fft.irfft(U, n=N, axis=-1)
        y = _play(H, np.fft.rfft(u, axis=-1))
        pairs.add(u, y, FS)
        E = Yt - np.fft.rfft(y, axis=-1)
        E[:, ~inb] = 0
        errs.append(np.sqrt(np.sum(np.abs(E) ** 2, axis=1)).max())
        U = U + beta * np.einsum("iof,of->if", Hinv, E)
    return pairs, Hinv, np.array(errs)


def test_quality_of_a_diagonal_and_a_coupled_frf():
    from identification import FrequencyResponse

    f, H, _ = _system()
    mc = np.full((2, f.size), 0.99)
    mc[1, 100] = 0.5
    frf = FrequencyResponse(freq=f, H=H, input_names=("a", "b"), input_units=("m", "m"),
                            output_names=("y1", "y2"), output_units=("g", "g"), multiple_coherence=mc)
    q = frf_quality(frf, BAND)
    # coupling of [[1, .2], [.1, .8]] g: sqrt(.04 + .01) / sqrt(1 + .64), the same at every line
    assert q["coupling_median"] == pytest.approx(np.sqrt(0.05 / 1.64), rel=1e-9)
    cond = np.linalg.cond(np.array([[1, 0.2], [0.1, 0.8]]))
    assert q["condition_median"] == pytest.approx(cond, rel=1e-9)
    assert q["coherence_min"] == pytest.approx(0.5 if BAND[0] <= f[100] <= BAND[1] else 0.99)
    diag = FrequencyResponse(freq=f, H=H * np.eye(2)[:, :, None], input_names=("a", "b"),
                             input_units=("m", "m"), output_names=("y1", "y2"), output_units=("g", "g"))
    qd = frf_quality(diag, BAND)
    assert qd["coupling_median"] == 0.0 and qd["coherence_min"] is None


@pytest.mark.parametrize("err", [0.3, -0.2])
def test_prediction_matches_theory_on_a_linear_rig(err):
    """With a model off by a scale (Hhat = 1.3 H) the iteration contracts by |1 - beta/1.3| per
    drive; the played pairs recover H (the correction D = H - Hhat) and predict that number."""
    f, H, Hhat = _system(err)
    beta = 0.5
    pairs, Hinv, errs = _classic_run(H, Hhat, beta, 5)
    theory = abs(1 - beta / (1 + err))
    measured = errs[1:] / errs[:-1]
    np.testing.assert_allclose(measured, theory, rtol=1e-6)
    fc, D, blocks = pair_frf(pairs, Hhat, BAND)
    # the correction the pairs find is H - Hhat (the block's mean where it varies over the block)
    true_D = np.stack([(H - Hhat)[:, :, ix].mean(axis=-1) for ix in blocks], axis=-1)
    assert np.linalg.norm(D - true_D) / np.linalg.norm(true_D) < 0.1
    pr = contraction_prediction(pairs, Hinv, Hhat, beta, BAND)
    # the block fit of a correction that varies over the block (the resonance): a few % off
    assert pr["rho_weighted"] == pytest.approx(theory, rel=0.05)
    assert pr["predicted_contraction"] == pytest.approx(theory, rel=0.05)
    assert pr["model_error"] == pytest.approx(abs(err), rel=1e-6)   # |H dU - (1 + err) H dU| / |H dU|
    assert pr["drift"] < 1e-9                                # the rig does not change
    assert pr["pairs"] == 5


def test_drift_sees_a_rig_that_changes():
    """The rig's gain falls 5 % per drive (oil warming, say): the played FRF of the second half of
    the run differs from that of the first; the same run on a rig that stays has no drift."""
    f, H, Hhat = _system(0.3)
    inb = (f >= BAND[0]) & (f <= BAND[1])
    rng = np.random.default_rng(1)
    U = rng.standard_normal((2, f.size)) * inb
    pairs, still = PlayedPairs(), PlayedPairs()
    for k in range(6):
        U = U + 0.3 * (rng.standard_normal((2, f.size)) + 1j * rng.standard_normal((2, f.size))) * inb
        u = np.fft.irfft(U, n=N, axis=-1)
        pairs.add(u, _play((1 - 0.05 * k) * H, np.fft.rfft(u, axis=-1)), FS)
        still.add(u, _play(H, np.fft.rfft(u, axis=-1)), FS)
    Hinv = np.zeros((2, 2, f.size), complex)
    Hinv[:, :, inb] = np.moveaxis(np.linalg.inv(np.moveaxis(Hhat[:, :, inb], -1, 0)), 0, -1)
    moving = contraction_prediction(pairs, Hinv, Hhat, 0.5, BAND)["drift"]
    static = contraction_prediction(still, Hinv, Hhat, 0.5, BAND)["drift"]
    assert static < 0.02          # a block-constant fit of a correction that varies within the block
    assert moving > 0.05          # the gain fell 10-15 % between the halves (|Hhat| = 1.3 |H|)


def test_pair_frf_needs_two_pairs():
    p = PlayedPairs()
    p.add(np.zeros((2, N)), np.zeros((2, N)), FS)
    with pytest.raises(ValueError, match="at least two"):
        pair_frf(p, np.zeros((2, 2, N // 2 + 1)), BAND)
