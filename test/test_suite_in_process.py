"""The main job's in-process trials (puma_uncertainty.suite.in_process): a campaign of given plans on
Dask gives the trials of those plans, trial by trial; the world check names what differs; the
peg-in-hole adapter's executed-optimal plan is the protocol's."""
from __future__ import annotations

import numpy as np
import pytest

from puma_uncertainty.campaigns.experiment import Prepared
from puma_uncertainty.campaigns.runner import connect, run_campaign
from puma_uncertainty.campaigns.simulators import base_parameters
from puma_uncertainty.campaigns.spec import SpecError, trial_seeds
from puma_uncertainty.suite.in_process import matched, plans_campaign, result_rows, world_differences
from puma_uncertainty.velocity_profile.model import VelocityProfile


def _constant(v: float) -> VelocityProfile:
    return VelocityProfile(0.01, np.full(21, v))   # 0.2 m, past any table of the 0.10 m approach


def test_given_plans_run_as_given_trial_by_trial():
    # core-level trials: the plans are constant speeds no planner would choose, so a campaign that
    # planned for itself could not give these outcomes
    spec = plans_campaign("velocity_profile", 3, 40, {"tau_max": 10.0, "f_max": 12.0, "sigma_m": 1e-3},
                          "planner", ["optimised", "constant"])
    given = [Prepared({"success": 0.5}, {}, _constant(0.014)), Prepared({"success": 0.25}, {}, _constant(0.006))]
    with connect(workers=1) as client:
        result = run_campaign(spec, client, progress=False, plans=given)
        with pytest.raises(SpecError, match="1 given for 2 cells"):
            run_campaign(spec, client, progress=False, plans=given[:1])
    assert result.tasks == len(spec.chunks()) * 2   # no planning task
    for cell, prepared in zip(result.cells, given):
        want = spec.adapter.trials(cell.settings, prepared, trial_seeds(spec.seed, 0, spec.trials))
        np.testing.assert_array_equal(cell.outcomes["success"], [o["success"] for o in want])
        assert cell.prepared.predicted == prepared.predicted
    rates = [c.outcomes["success"].mean() for c in result.cells]
    assert rates[0] > 0.5 and rates[1] == 0.0   # 14 mm/s: ~10.5 N in ~7 s; 6 mm/s: too late
    rows = result_rows(result, ["fast", "slow"])
    assert [r["name"] for r in rows] == ["fast", "slow"]
    assert [r["successes"] for r in rows] == [int(c.outcomes["success"].sum()) for c in result.cells]
    assert rows[1]["predicted"] == 0.25
    hits = result.cells[0].outcomes["success"]
    assert matched(result, 0, hits[:10]) == 10
    assert matched(result, 0, ~hits[:10]) == 0


def test_the_world_check_names_what_the_node_was_started_with():
    vp = plans_campaign("velocity_profile", 1, 2, {"simulator": "pybullet", "sigma_m": 3e-3, "sigma_w0": 0.01},
                        "planner", ["optimised"])
    node = {**base_parameters(), "compliant": True, "sigma_m": 3e-3, "sigma_w0": 0.01, "seed": 5,
            "real_time_factor": 1.0}
    assert world_differences(node, vp) == {}   # the seed and the pace differ by design
    assert world_differences({**node, "sigma_m": 2e-3}, vp) == {"sigma_m": (2e-3, 3e-3)}
    assert world_differences({**node, "admittance": 2e-3}, vp) == {"admittance": (2e-3, base_parameters()["admittance"])}
    peg = plans_campaign("peg_in_hole", 1, 2, {"simulator": "pybullet"}, "plan", ["straight"])
    # the peg-in-hole trial sets its fixture, noise and friction itself: only the rest must agree
    assert world_differences(node, peg, trial_sets_cell=True) == {}
    assert "sigma_m" in world_differences(node, peg)
    assert world_differences({**node, "table_height": 0.2}, peg, trial_sets_cell=True) == {}
    assert "admittance" in world_differences({**node, "admittance": 2e-3}, peg, trial_sets_cell=True)


def test_the_executed_plan_kind_is_the_protocols_executed_optimal_plan():
    from puma_uncertainty.campaigns import peg_in_hole as adapter
    from puma_uncertainty.peg_in_hole import paper_setting as ps
    from puma_uncertainty.protocols.peg_in_hole import plans

    sizes = {"n_samples": 300, "executed_samples": 200, "n_grid": 24, "max_steps": 4, "n_predict": 2000}
    cell = {**adapter.DEFAULTS, **sizes, "plan": "executed", "plan_seed": 3}
    adapter.check(cell)
    scene = ps.scene("notch")
    eq8, exe = plans(scene, adapter.model(cell), scene.start, n_samples=300, plan_seed=3, max_steps=4, n_grid=24,
                     executed_samples=200)
    np.testing.assert_array_equal(adapter.prepare(cell).payload, exe.directions)
    np.testing.assert_array_equal(adapter.prepare({**cell, "plan": "optimised"}).payload, eq8.directions)
    with pytest.raises(ValueError, match="plan_seed"):
        adapter.check({**cell, "plan_seed": -1})
