"""Executed-optimal plans: the CRN objective is the trials, the plan beats eq. 8, predictions hold."""
import math

import numpy as np
import pytest

from puma_uncertainty.peg_in_hole import executed as ex
from puma_uncertainty.peg_in_hole import optimiser as op
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.trials import open_loop_trials

M = ps.PAPER_MODEL


@pytest.fixture(scope="module")
def notch_plans():
    sc = ps.scene("notch")
    eq8 = op.plan_path(sc, M, sc.start, n_samples=10_000, seed=0)
    exe = ex.plan_executed(sc, M, sc.start, n_samples=2000, seed=0, reference=eq8)
    return sc, eq8, exe


def test_objective_is_the_trials_with_common_random_numbers():
    sc = ps.scene("notch")
    obj = ex.ExecutedObjective(sc, M, sc.start, 0.1, horizon=3, n=500, seed=4)
    seqs = np.array([[-0.8, -0.8, -1.2], [-0.9, -0.7, -1.0], [-1.0, -1.0, -1.0]])
    psi, se = obj.evaluate(seqs)
    for d, p, s in zip(seqs, psi, se):
        r = open_loop_trials(sc, M, sc.start, d, 500, 4, initial_sigma=0.1)
        assert p == r.rate and s == pytest.approx(r.se)
    with pytest.raises(ValueError, match="directions shape"):
        obj.evaluate(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="horizon"):
        ex.ExecutedObjective(sc, M, sc.start, 0.1, horizon=0)
    with pytest.raises(ValueError, match="inside an obstacle"):
        ex.ExecutedObjective(sc, M, (0.0, -1.5), 0.1, horizon=1)


def test_plan_is_a_coordinate_optimum_on_its_sample(notch_plans):
    """No single direction of the plan, moved anywhere on the grid, does better on the
    objective's own draws, and the plan does at least as well as its starting points."""
    sc, eq8, exe = notch_plans
    obj = ex.ExecutedObjective(sc, M, sc.start, M.sigma_0, len(exe.directions), n=2000, seed=1)
    assert obj.evaluate(exe.directions)[0][0] == exe.psi
    padded = np.concatenate([eq8.directions, [eq8.directions[-1]]])[:len(exe.directions)]
    assert exe.psi >= obj.evaluate(padded)[0][0]
    for k in range(len(exe.directions)):
        cand = np.repeat(exe.directions[None], 72, axis=0)
        cand[:, k] = op.grid(72)
        assert obj.evaluate(cand)[0].max() <= exe.psi
    assert exe.rest_on_goal and len(exe.waypoints) == len(exe.directions) + 1
    np.testing.assert_allclose(exe.waypoints[0], sc.start)


def test_executed_plan_beats_eq8_and_its_prediction_holds(notch_plans):
    """The acceptance: 10^4 independent 2-D trials each on the paper's notch setting."""
    sc, eq8, exe = notch_plans
    a = open_loop_trials(sc, M, sc.start, exe.directions, 10_000, 777)
    b = open_loop_trials(sc, M, sc.start, eq8.directions, 10_000, 778)
    assert (a.rate - b.rate) / math.hypot(a.se, b.se) > 3
    pred = op.predict_plan_success(sc, M, exe, n=20_000)
    assert abs(pred.rate - a.rate) <= 3 * math.hypot(pred.se, a.se)


def test_nominal_path_holds_the_last_direction_to_rest():
    sc = ps.scene("notch")
    wp, on_goal = ex.nominal_path(sc, M, (0.0, 0.5), np.array([-math.pi / 2]))
    np.testing.assert_allclose(wp, [[0.0, 0.5], [0.0, -1.0]], atol=1e-12)
    assert on_goal
    wp, on_goal = ex.nominal_path(sc, M, (-1.2, 1.5), np.array([-math.pi / 2, 0.0]))
    assert not on_goal and wp[1] == pytest.approx([-1.2, 0.5])
