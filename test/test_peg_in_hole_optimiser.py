"""Direction decisions: grid + Newton finds the global maximum; plans reach the goal (Fig 8)."""
import math

import numpy as np
import pytest

from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.success import PaperEstimator
from puma_uncertainty.peg_in_hole.trials import open_loop_trials


class Bimodal:
    """Psi with a local maximum at 1.0 and the global one at -2.0 (Newton from 0.9 is trapped)."""

    def f(self, phi):
        phi = np.asarray(phi, dtype=float)
        return 0.3 * np.exp(-(phi - 1.0) ** 2 / 0.1) + 0.5 * np.exp(-(phi + 2.0) ** 2 / 0.05)

    def evaluate(self, phi):
        phi = np.atleast_1d(phi)
        return self.f(phi), np.zeros(len(phi))

    def derivatives(self, phi):
        h = 1e-4
        a, b, c = self.f([phi - h, phi, phi + h])
        return b, (c - a) / (2 * h), (c - 2 * b + a) / h ** 2


def test_grid_then_newton_finds_global_maximum():
    d = op.best_direction(Bimodal(), n_grid=36, newton_iters=20)
    assert d.phi == pytest.approx(-2.0, abs=1e-3)
    assert len(d.newton) > 1


def test_newton_on_the_paper_estimator_converges_to_a_stationary_point():
    sc = ps.scene("notch")
    est = PaperEstimator(sc, ps.PAPER_MODEL, (0.0, 0.6), 0.2, n=1500, seed=4)
    d = op.best_direction(est, n_grid=72, newton_iters=30)
    _, d1, d2 = est.derivatives(d.phi)
    assert d2 < 0 and abs(d1) < 1e-3 * max(1.0, abs(d2))
    assert d.psi >= d.grid_psi.max() - 1e-12


def test_paper_setting_plan_reaches_the_goal_as_in_fig8():
    sc = ps.scene("notch")
    plan = op.plan_path(sc, ps.PAPER_MODEL, sc.start, n_samples=10_000, seed=0)
    assert plan.rest_on_goal
    assert 2 <= len(plan.directions) <= 4            # A -> B -> C (-> D) as in Fig 8
    np.testing.assert_allclose(plan.sigmas, np.sqrt(0.01 + 0.03 * np.arange(len(plan.sigmas))))
    assert np.all(np.diff(plan.waypoints[:, 1]) < 0)  # always descending towards the hole


@pytest.mark.parametrize("name", ["notch", "pocket"])
def test_planned_beats_straight_to_goal(name):
    sc = ps.scene(name)
    plan = op.plan_path(sc, ps.PAPER_MODEL, sc.start, n_samples=10_000, seed=1, n_grid=48)
    a = open_loop_trials(sc, ps.PAPER_MODEL, sc.start, plan.directions, 1000, 31)
    b = open_loop_trials(sc, ps.PAPER_MODEL, sc.start, op.straight_directions(sc, sc.start), 1000, 32)
    z = (a.rate - b.rate) / math.hypot(a.se, b.se)
    assert z > 5 and a.rate > b.rate + 0.2


def test_bad_start_refused():
    sc = ps.scene("notch")
    with pytest.raises(ValueError, match="inside an obstacle"):
        op.plan_path(sc, ps.PAPER_MODEL, (0.0, -1.5))
    with pytest.raises(ValueError, match="finite"):
        op.plan_path(sc, ps.PAPER_MODEL, (math.nan, 1.0))


def test_decide_falls_back_far_from_everything():
    sc = ps.scene("notch")
    d = op.decide(sc, ps.PAPER_MODEL, (-2.9, 2.4), 0.1, n_samples=500, n_grid=24, max_horizon=1)
    assert d.fallback
    to_goal = sc.goal_midpoint - np.array([-2.9, 2.4])
    assert d.phi == pytest.approx(math.atan2(to_goal[1], to_goal[0]))
