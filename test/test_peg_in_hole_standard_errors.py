"""Every Psi estimator's standard error is honest: (estimate - truth) / SE has rms in [0.8, 1.25].

Over beliefs x directions x seeds; the truth of eq. 8 is a 400 000-pair ring estimate (its own
SE below 1 % of the smallest estimator SE tested), that of the whole-plan criteria a large
common-seed trial run.  Eq. 13's z-scores are heavy-tailed (E z^4 ~ 14 at N = 200): about 1000
independent draws put the rms's 3-sigma band inside [0.8, 1.25], hence the seed counts.
"""
import numpy as np
import pytest

from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.executed import ExecutedObjective
from puma_uncertainty.peg_in_hole.success import GuardedEstimator, PaperEstimator, RingEstimator, SamplingEstimator
from puma_uncertainty.peg_in_hole.trials import open_loop_trials

M = ps.PAPER_MODEL
BELIEFS = [("notch", (0.0, 0.6), 0.2), ("notch", (-0.5, 0.8), 0.17), ("notch", (0.2, 0.3), 0.1),
           ("notch", (-0.51, 0.78), 0.2), ("pocket", (-1.4, 0.8), 0.2)]
PHIS = np.radians([-110.0, -90.0, -70.0, -50.0, -30.0])
LOW = 0.02   # directions whose true Psi is below this are left out (SE and error both ~0)


@pytest.fixture(scope="module")
def truths():
    return [RingEstimator(ps.scene(name), M, q, s, n=400_000, seed=999).evaluate(PHIS)[0]
            for name, q, s in BELIEFS]


def rms_z(make, truths, seeds):
    z = []
    for (name, q, s), truth in zip(BELIEFS, truths):
        sc = ps.scene(name)
        keep = truth > LOW
        for seed in seeds:
            psi, se = make(sc, q, s, seed).evaluate(PHIS[keep])
            z.extend((psi - truth[keep]) / se)
    return float(np.sqrt(np.mean(np.square(z)))), len(z)


@pytest.mark.parametrize("n", [200, 1000])
def test_eq13_standard_error(truths, n):
    rms, count = rms_z(lambda sc, q, s, seed: PaperEstimator(sc, M, q, s, n=n, seed=seed, se_samples=10_000),
                       truths, range(60 if n == 200 else 25))
    assert count >= 450
    assert 0.8 <= rms <= 1.25, rms


@pytest.mark.parametrize("kind", ["ring", "sampling"])
def test_sampling_estimators_standard_error(truths, kind):
    cls, n = (RingEstimator, 2000) if kind == "ring" else (SamplingEstimator, 500)
    rms, count = rms_z(lambda sc, q, s, seed: cls(sc, M, q, s, n=n, seed=seed), truths, range(15))
    assert count >= 270
    assert 0.8 <= rms <= 1.25, rms


def test_whole_plan_estimators_standard_error():
    """The guarded-move criterion and the executed objective: Bernoulli means of trials."""
    sc = ps.scene("notch")
    seqs = np.array([[-0.8, -0.8, -1.2], [-0.92, -0.74, -2.24], [-1.0, -1.0, -1.0], [-0.6, -1.3, -1.6]])
    truth = [open_loop_trials(sc, M, sc.start, d, 200_000, 12345).rate for d in seqs]
    g_truth = open_loop_trials(sc, M, (0.0, 0.6), [-1.2], 200_000, 12345, hold_moves=12, initial_sigma=0.2).rate
    z = []
    for seed in range(40):
        psi, se = ExecutedObjective(sc, M, sc.start, M.sigma_0, 3, n=400, seed=seed).evaluate(seqs)
        z.extend((psi - truth) / se)
        psi, se = GuardedEstimator(sc, M, (0.0, 0.6), 0.2, n=400, seed=seed).evaluate(np.array([-1.2]))
        z.extend((psi - g_truth) / se)
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.8 <= rms <= 1.25, rms


def test_eq13_variance_formula_matches_replications():
    """PairMoments' variance (exact formula, moments from 400 000 auxiliary draws) against the
    variance of 600 independent eq. 13 estimates at N = 200: their ratio's 3-sigma band is
    +-3 sqrt((E z^4 - 1) / 600) ~ +-0.44 for E z^4 ~ 14."""
    sc, q, s, phi = ps.scene("notch"), (0.0, 0.6), 0.2, np.array([-1.2])
    predicted = PaperEstimator(sc, M, q, s, n=200, seed=1, se_samples=400_000).evaluate(phi)[1][0] ** 2
    vals = [PaperEstimator(sc, M, q, s, n=200, seed=1000 + k, se_samples=2).evaluate(phi)[0][0] for k in range(600)]
    assert abs(np.var(vals, ddof=1) / predicted - 1) < 0.44
