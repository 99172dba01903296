"""Trials: the variance model, CRN, and the plan's predicted success against measured trials."""
import math

import numpy as np
import pytest
from scipy import stats

from puma_uncertainty.peg_in_hole import compliance as cp
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.geometry import Scene
from puma_uncertainty.peg_in_hole.trials import PegModel, open_loop_trials

FAR = Scene.from_config({"bounds": [-50, 50, -50, 50], "obstacles": [[[40, 40], [41, 40], [41, 41], [40, 41]]],
                         "goal": [[40, 40], [41, 40]]})


def test_free_space_variance_grows_as_the_model_says():
    m = PegModel(sigma_0=0.1, sigma_m=math.sqrt(0.03), v=1.0, dt=1.0, mu=0.5)
    r = open_loop_trials(FAR, m, np.zeros(2), np.zeros(3), 4000, 1, hold_moves=0)
    assert np.all(r.mode == cp.TIME_FREE)
    n = len(r.final)
    sigma_3 = math.sqrt(m.sigma_0 ** 2 + 3 * m.move_variance)   # the std after 3 moves
    for axis, mean in ((0, 3.0), (1, 0.0)):
        x = r.final[:, axis]
        assert abs(x.mean() - mean) < 3 * math.sqrt(sigma_3 ** 2 / n)
        ratio = x.var(ddof=1) / sigma_3 ** 2   # 0.01 + 3 * 0.03
        assert stats.chi2.ppf(0.001, n - 1) / (n - 1) < ratio < stats.chi2.ppf(0.999, n - 1) / (n - 1)


def test_common_random_numbers_and_validation():
    sc = ps.scene("notch")
    a = open_loop_trials(sc, ps.PAPER_MODEL, sc.start, [-1.0], 300, 7)
    b = open_loop_trials(sc, ps.PAPER_MODEL, sc.start, [-1.0], 300, 7)
    np.testing.assert_array_equal(a.final, b.final)
    per = open_loop_trials(sc, ps.PAPER_MODEL, sc.start, np.full((300, 1), -1.0), 300, 7)
    np.testing.assert_array_equal(a.final, per.final)
    with pytest.raises(ValueError, match="directions"):
        open_loop_trials(sc, ps.PAPER_MODEL, sc.start, [], 10, 0)
    for bad in ({"v": 0.0}, {"dt": -1.0}, {"mu": -0.1}, {"sigma_m": math.nan}):
        with pytest.raises(ValueError):
            PegModel(**bad)


def test_stuck_trials_end_stuck_and_success_means_on_goal():
    sc = ps.scene("notch")
    r = open_loop_trials(sc, ps.PAPER_MODEL, (0.0, 0.5), [-math.pi / 2], 500, 3)
    assert np.all(sc.on_goal(r.final[r.success]))
    assert np.all(r.mode[r.success] == cp.STUCK)
    assert r.rate > 0.9  # straight down the middle of the hole


@pytest.mark.parametrize("name", ["notch", "pocket"])
def test_predicted_plan_success_matches_1000_trials(name):
    sc = ps.scene(name)
    plan = op.plan_path(sc, ps.PAPER_MODEL, sc.start, n_samples=10_000, seed=0, n_grid=48)
    pred = op.predict_plan_success(sc, ps.PAPER_MODEL, plan, n=10_000, seed=101)
    meas = open_loop_trials(sc, ps.PAPER_MODEL, sc.start, plan.directions, 1500, 202)
    assert abs(pred.rate - meas.rate) <= 3 * math.hypot(pred.se, meas.se)
