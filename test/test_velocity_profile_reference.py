"""The planners answer a sweep of requests no shipped spec uses as they did before the faster
evaluation and search (commit 8c1fb6d: velocity_profile_reference.json, made by
velocity_profile_reference.py): Psi{S} to 1e-6, the same upper bound, the same family and profile.

The profile's tolerance: 1e-9 m/s at every node where the plan's Psi{S} is not ~0 (>= NEGLIGIBLE).
The brake profiles, and the Lagrangian ones where their targets are the fastest speed, are now
made in closed form instead of by the projection's scans, which rounds differently (up to
~1e-13 m/s; test_velocity_profile_planner checks 1e-12 against the projection).  Below
NEGLIGIBLE every profile is as good as another (the planner says why Psi{S} is ~0): there the
Psi{S} and the reason are checked.
"""
import json

import numpy as np
import pytest

from puma_uncertainty.velocity_profile.optimiser import plan_optimised
from puma_uncertainty.velocity_profile.planner import NEGLIGIBLE, plan_step_by_step
from velocity_profile_reference import FILE, checksums, problem, profile

ROWS = json.loads(FILE.read_text())
PROFILE_TOLERANCE = 1e-9   # [m/s]


def _label(row):
    r = row["request"]
    return f"{r['impact']}-{r['distance']}m-{r['resolution'] * 1e3:g}mm-tau{r['tau_max']}-f{r['f_max']}"


def test_the_sweep_covers_what_it_should():
    impacts = {row["request"]["impact"] for row in ROWS}
    assert len(ROWS) >= 20 and len(impacts) == 5
    assert {row["family"] for row in ROWS} == {"brake", "lagrangian"}
    assert sum(row["success"] >= NEGLIGIBLE for row in ROWS) >= 18
    assert len({row["request"]["resolution"] for row in ROWS}) >= 3


@pytest.mark.parametrize("row", ROWS, ids=[_label(row) for row in ROWS])
def test_optimised_plan_as_before(row):
    pb = problem(row["request"])
    plan = plan_optimised(pb)
    assert abs(plan.success - row["success"]) <= 1e-6
    assert plan.upper_bound == pytest.approx(row["upper_bound"], abs=1e-12)
    if row["success"] < NEGLIGIBLE:
        assert plan.reason
        return
    before = profile(pb, row["family"], row["params"])
    # The profile made again from the answer's parameters is the answer (its checksums).
    np.testing.assert_allclose(checksums(before), row["checksums"], rtol=1e-10, atol=1e-12)
    assert plan.extras["family"] == row["family"]
    assert plan.profile.v.shape == before.shape
    assert np.max(np.abs(plan.profile.v - before)) <= PROFILE_TOLERANCE


@pytest.mark.parametrize("row", ROWS[::4], ids=[_label(row) for row in ROWS[::4]])
def test_step_by_step_plan_as_before(row):
    plan = plan_step_by_step(problem(row["request"]))
    assert abs(plan.success - row["step_by_step"]) <= 1e-6
    np.testing.assert_allclose(checksums(plan.profile.v), row["step_by_step_checksums"], rtol=1e-12, atol=1e-12)
