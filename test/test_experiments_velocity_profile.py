"""Predicted Psi{S} against core-level simulated trials (obstacle re-drawn every trial)."""
import math

import numpy as np
import pytest

from puma_uncertainty.protocols.velocity_profile import TrialProtocol, simulate_trials, summarize
from puma_uncertainty.velocity_profile.impact import ImpactModel
from puma_uncertainty.velocity_profile.model import ApproachModel
from puma_uncertainty.velocity_profile.optimiser import plan_optimised
from puma_uncertainty.velocity_profile.planner import PlanningProblem, best_constant_velocity, plan_step_by_step

TRIALS = 800


def paper_problem(noise=0.0):
    m = ApproachModel(1.0, sigma_w0=0.02, sigma_w=0.05, sensed_distance=0.5, sigma_c=1e-3, sigma_m=3e-3)
    return PlanningProblem(m, ImpactModel(400.0, 2.0, noise), tau_max=6.0, f_max=22.0, v_max=0.25, a_max=1.0)


def run(pb, plan, seed):
    return simulate_trials(pb.model, plan.profile, pb.impact, pb.tau_max, pb.f_max, TRIALS,
                           np.random.default_rng(seed))


@pytest.mark.parametrize("noise", [0.0, 2.0])
@pytest.mark.parametrize("planner", [plan_optimised, plan_step_by_step, best_constant_velocity])
def test_predicted_success_matches_trials(planner, noise):
    pb = paper_problem(noise)
    plan = planner(pb)
    summary = summarize(run(pb, plan, 11), plan.success)
    assert summary.trials == TRIALS
    assert summary.agrees, (summary, plan.success)


def test_dp_clearly_better_than_constant_in_trials():
    pb = paper_problem()
    dp, const = plan_optimised(pb), best_constant_velocity(pb)
    a = summarize(run(pb, dp, 5), dp.success)
    b = summarize(run(pb, const, 6), const.success)
    pooled = (a.successes + b.successes) / (2 * TRIALS)
    se = math.sqrt(2 * pooled * (1 - pooled) / TRIALS)
    assert (a.rate - b.rate) / se > 3.0


def test_a_wrong_prediction_is_detected():
    pb = paper_problem()
    dp = plan_optimised(pb)
    summary = summarize(run(pb, dp, 7), dp.success - 0.1)
    assert not summary.agrees


def test_records_and_protocol():
    pb = paper_problem()
    dp = plan_optimised(pb)
    recs = run(pb, dp, 3)
    for r in recs[:50]:
        if r.contact:
            assert r.contact_time >= 0 and r.peak_force > 0
            assert r.success == (r.contact_time <= pb.tau_max and r.peak_force <= pb.f_max)
    with pytest.raises(ValueError):
        TrialProtocol(target_force=30.0, f_max=20.0)
    with pytest.raises(ValueError):
        summarize([], 0.5)
