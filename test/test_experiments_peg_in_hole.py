"""The ROS-free protocol: the eq. 8 plan, the executed-optimal plan and the closed-loop policy side
by side in 2-D trials, each prediction against its trials; the served plan beats heading straight."""
import json

import numpy as np

from puma_uncertainty.protocols import peg_in_hole as ex
from puma_uncertainty.peg_in_hole import paper_setting as ps

PLANNERS = ["eq8", "executed", "closed loop", "closed loop, sensor", "straight"]


def test_protocol_side_by_side(tmp_path):
    results = ex.run_all(n_trials=10_000, n_predict=20_000, n_closed=50, seed=3, out_dir=tmp_path)
    assert [r.name for r in results] == ["notch", "pocket"]
    for r in results:
        assert [row.planner for row in r.rows] == PLANNERS
        for row in r.rows:  # independent seeds: each prediction within 3 standard errors of its trials
            assert abs(row.agreement_z) <= 3.0, (r.name, row.as_dict())
        assert r.planner == "executed" and r.plan is r.executed and r.served is r.row("executed")
        assert r.improvement_z > 5.0
        assert r.plan.rest_on_goal
        np.testing.assert_array_equal(r.row("closed loop").directions, r.executed.directions)
    # the paper's notch (issue 15): the executed-optimal plan beats eq. 8's by more than 3 standard
    # errors in 10^4 trials each
    assert results[0].executed_over_eq8_z > 3.0, results[0].as_dict()["rows"]
    data = json.loads((tmp_path / "peg_in_hole.json").read_text())
    assert data[0]["eq8"]["waypoints"][0] == data[0]["executed"]["waypoints"][0] == ps.NOTCH["start"]
    assert [row["planner"] for row in data[0]["rows"]] == PLANNERS


def test_the_served_plan_is_the_planner_settings_choice():
    import pytest

    scene = ps.scene("notch")
    small = {"n_trials": 500, "n_predict": 2000, "n_closed": 20, "n_samples": 2000, "executed_samples": 200,
             "n_grid": 36}
    r = ex.run(scene, ps.PAPER_MODEL, planner="eq8", **small)
    assert r.plan is r.eq8 and r.served is r.row("eq8")
    with pytest.raises(ValueError, match="planner='best'"):
        ex.run(scene, ps.PAPER_MODEL, planner="best", **small)


def test_plane_map_of_the_sim_client():
    import math

    import numpy as np
    import pytest

    from puma_uncertainty.clients.peg_in_hole import PlaneMap

    pm = PlaneMap(origin=(0.6, 0.25), scale=0.05, tool_radius=0.005)
    q = np.array([[-1.2, 1.5], [0.0, -1.0]])
    np.testing.assert_allclose(pm.to_plan(pm.to_sim(q)), q)
    m = pm.sim_model(ps.PAPER_MODEL)
    assert m["sigma_0"] == pytest.approx(0.005) and m["v"] == pytest.approx(0.05)
    # variance per metre: (sqrt(s) sigma_m)^2 * (s L) = s^2 sigma_m^2 L, lengths scale by s
    assert m["sigma_m"] ** 2 * 0.05 == pytest.approx(0.05 ** 2 * 0.03)
    poly = np.array(pm.fixture_polygon(ps.scene("notch"))).reshape(-1, 2)
    assert len(poly) == 8 and math.isclose(poly[:, 1].max(), 0.05 * 0.0 - 0.005, abs_tol=1e-9)
    # the 2-D model's world is exact: whatever environment noise puma_sim had is switched off
    params = pm.sim_parameters(ps.scene("notch"), ps.PAPER_MODEL)
    assert params["sigma_w0"] == params["sigma_w"] == params["sigma_w_slope"] == 0.0
    with pytest.raises(ValueError):
        PlaneMap(scale=0.0)
