"""Closed-loop policy: the trials' random numbers, the re-plan, a position sensor helps."""
import math

import numpy as np
import pytest

from puma_uncertainty.peg_in_hole import closed_loop as cl
from puma_uncertainty.peg_in_hole import paper_setting as ps
from puma_uncertainty.peg_in_hole.trials import open_loop_trials

M = ps.PAPER_MODEL
# an executed-optimal plan of the notch (executed.plan_executed, seed 0)
PLAN = np.array([-0.923, -0.737, -2.238, -0.870])


def test_a_policy_that_keeps_the_plan_is_the_open_loop_trials(monkeypatch):
    """With the plan's direction the only candidate, the closed loop (sensor or not) executes the
    plan on the open-loop trials' random numbers: the same trials, exactly."""
    sc = ps.scene("notch")
    monkeypatch.setattr(cl, "OFFSETS", np.zeros(1))
    b = open_loop_trials(sc, M, sc.start, PLAN, 200, 3)
    for sensor in (None, 0.05):
        a = cl.closed_loop_trials(sc, M, sc.start, PLAN, 200, 3, sensor_sigma=sensor, n_inner=20)
        np.testing.assert_array_equal(a.final, b.final)
        np.testing.assert_array_equal(a.success, b.success)


def test_replan_keeps_the_plan_unless_a_candidate_is_clearly_better():
    """On the re-plan's own draws: the chosen direction is the best of the candidates that beat the
    plan's by KEEP_Z paired standard errors, or the plan's when none does."""
    sc = ps.scene("notch")
    means, variances = np.array([[-1.2, 1.5], [0.1, 0.3]]), np.array([0.01, 0.02])
    d, p = cl.replan_next(sc, M, means, variances, PLAN, n_inner=300, seed=5)
    for t in range(2):
        runs = {}
        for off in cl.OFFSETS:
            tail = PLAN.copy()
            tail[0] += off
            runs[off] = open_loop_trials(sc, M, means[t], tail, 300, 5, initial_sigma=math.sqrt(variances[t])).success
        base = runs[0.0].astype(float)
        clear = {}
        for off, ok in runs.items():
            diff = ok - base
            se = math.sqrt(max(diff.var(ddof=1), 1 / 300) / 300)
            if diff.mean() > cl.KEEP_Z * se:
                clear[off] = ok.mean()
        want = max(clear, key=clear.get) if clear else 0.0
        assert d[t] == pytest.approx(PLAN[0] + want) and p[t] == runs[want].mean()
    # right above the hole the plan's first direction (from A) is clearly beaten: it turns down
    assert d[1] < PLAN[0] - 0.25


def test_a_position_sensor_improves_on_the_open_loop_plan():
    """Paired on the same draws: with a 5 cm position sensor the re-planned policy succeeds more
    often than the open-loop plan, by more than 3 standard errors of the paired difference."""
    sc = ps.scene("notch")
    n = 300
    a = cl.closed_loop_trials(sc, M, sc.start, PLAN, n, 11, sensor_sigma=0.05, n_inner=100)
    b = open_loop_trials(sc, M, sc.start, PLAN, n, 11)
    diff = a.success.astype(float) - b.success.astype(float)
    assert diff.mean() > 3 * diff.std(ddof=1) / math.sqrt(n)


def test_bad_inputs():
    sc = ps.scene("notch")
    with pytest.raises(ValueError, match="sensor_sigma"):
        cl.closed_loop_trials(sc, M, sc.start, PLAN, 10, 0, sensor_sigma=0.0)
    with pytest.raises(ValueError, match="directions"):
        cl.closed_loop_trials(sc, M, sc.start, [], 10, 0)
    with pytest.raises(ValueError, match="inside an obstacle"):
        cl.closed_loop_trials(sc, M, (0.0, -1.5), PLAN, 10, 0)
