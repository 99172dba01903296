"""The two estimators of eq. 8 agree within their standard errors; the SEs are honest."""
import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.success import PaperEstimator, RingEstimator, SamplingEstimator, make_estimator

M = ps.PAPER_MODEL
CASES = [("notch", (0.0, 0.6), 0.2), ("notch", (-0.5, 0.8), 0.17), ("pocket", (-1.4, 0.8), 0.2)]
PHIS = np.radians([-90.0, -70.0, -50.0, -30.0])


@pytest.mark.parametrize("name, q, sigma", CASES)
def test_paper_and_sampling_estimators_agree(name, q, sigma):
    sc = ps.scene(name)
    a, sa = SamplingEstimator(sc, M, q, sigma, n=20_000, seed=11).evaluate(PHIS)
    b, sb = PaperEstimator(sc, M, q, sigma, n=2500, seed=12).evaluate(PHIS)
    c, sc_ = RingEstimator(sc, M, q, sigma, n=20_000, seed=13).evaluate(PHIS)
    assert np.all(a > 0)
    # four directions jointly: each |z| within the Bonferroni-corrected 99.73 % band
    band = stats.norm.ppf(1 - 0.0027 / 2 / len(PHIS))
    for other, se in ((b, sb), (c, sc_)):
        z = (a - other) / np.hypot(sa, se)
        assert np.all(np.abs(z) < band), z


def test_ring_estimator_analytic_derivatives():
    est = RingEstimator(ps.scene("notch"), M, (0.0, 0.6), 0.2, n=3000, seed=2)
    phi, h = -1.3, 1e-5
    f, d1, d2 = est.derivatives(phi)
    fm, f0, fp = est.evaluate(np.array([phi - h, phi, phi + h]))[0]
    assert f == pytest.approx(f0)
    assert d1 == pytest.approx((fp - fm) / (2 * h), rel=1e-5, abs=1e-10)
    assert d2 == pytest.approx((fp - 2 * f0 + fm) / h ** 2, rel=1e-3, abs=1e-6)


def test_sampling_se_matches_replications():
    sc = ps.scene("notch")
    vals, ses = [], []
    for seed in range(40):
        p, s = SamplingEstimator(sc, M, (0.0, 0.6), 0.2, n=500, seed=seed).evaluate(np.array([-1.2]))
        vals.append(p[0])
        ses.append(s[0])
    var = np.var(vals, ddof=1)
    # sample variance / true variance ~ chi2(39)/39
    ratio = var / np.mean(ses) ** 2
    assert stats.chi2.ppf(0.001, 39) / 39 < ratio < stats.chi2.ppf(0.999, 39) / 39


def test_paper_se_matches_replications():
    sc = ps.scene("notch")
    vals, ses = [], []
    for seed in range(25):
        p, s = PaperEstimator(sc, M, (0.0, 0.6), 0.2, n=1000, seed=100 + seed).evaluate(np.array([-1.2]))
        vals.append(p[0])
        ses.append(s[0])
    ratio = np.var(vals, ddof=1) / np.mean(np.square(ses))
    # heavy-tailed weights: a loose chi-square band (factor ~2.3 either way at 99.8 %)
    assert stats.chi2.ppf(0.001, 24) / 24 / 1.5 < ratio < stats.chi2.ppf(0.999, 24) / 24 * 1.5


def test_paper_estimator_analytic_derivatives_and_pruning():
    sc = ps.scene("notch")
    est = PaperEstimator(sc, M, (0.0, 0.6), 0.2, n=400, seed=3)
    full = PaperEstimator(sc, M, (0.0, 0.6), 0.2, n=400, seed=3, prune=False)
    np.testing.assert_allclose(est.evaluate(PHIS)[0], full.evaluate(PHIS)[0], rtol=1e-9, atol=1e-15)
    phi, h = -1.1, 1e-5
    f, d1, d2 = est.derivatives(phi)
    fm, f0, fp = est.evaluate(np.array([phi - h, phi, phi + h]))[0]
    assert f == pytest.approx(f0)
    assert d1 == pytest.approx((fp - fm) / (2 * h), rel=1e-5, abs=1e-12)
    assert d2 == pytest.approx((fp - 2 * f0 + fm) / h ** 2, rel=1e-3, abs=1e-8)


def test_common_random_numbers_make_psi_move_smoothly():
    sc = ps.scene("notch")
    est = SamplingEstimator(sc, M, (0.0, 0.6), 0.2, n=4000, seed=5)
    phis = np.linspace(-2.0, -1.0, 101)
    psi, se = est.evaluate(phis)
    # neighbouring directions share samples: their differences are far below those of
    # independent estimates (rms sqrt(2) se)
    rms = math.sqrt(np.mean(np.diff(psi) ** 2))
    assert rms < 0.5 * math.sqrt(2) * np.median(se)


def test_bad_estimator_inputs():
    sc = ps.scene("notch")
    with pytest.raises(ValueError, match="estimator"):
        make_estimator("bogus", sc, M, (0, 1), 0.1, 100)
    with pytest.raises(ValueError, match="sigma_t"):
        SamplingEstimator(sc, M, (0, 1), 0.0)
    with pytest.raises(ValueError, match="q="):
        SamplingEstimator(sc, M, (math.nan, 1), 0.1)
