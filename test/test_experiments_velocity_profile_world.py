"""One world for the planner and the simulator: whichever side the user overrides, both plan and
draw the table from the same environment uncertainty, or the suite refuses before the trials."""
from __future__ import annotations

import pytest

from puma_uncertainty.paths import node_params_file, read_params_file
from puma_uncertainty.suite.steps.velocity_profile import VP, VelocityProfileStep, one_world

FILE = {VP + "sigma_w0": 0.01, VP + "sigma_w": 0.0}


def test_the_step_gives_puma_sim_the_planner_files_world():
    file_values = read_params_file(node_params_file("planner"), "planner")
    sim = VelocityProfileStep().node_parameters({"seed": 1})["puma_sim"]
    assert sim["sigma_w0"] == file_values[VP + "sigma_w0"] and sim["sigma_w"] == file_values[VP + "sigma_w"]


def test_nothing_overridden_nothing_to_set():
    planner, sim = {**FILE}, {"sigma_w0": 0.01, "sigma_w": 0.0}
    assert one_world(FILE, planner, sim) == ({}, {})


def test_a_planner_override_moves_the_simulator():
    planner, sim = {**FILE, VP + "sigma_w0": 0.04}, {"sigma_w0": 0.01, "sigma_w": 0.0}
    assert one_world(FILE, planner, sim) == ({"sigma_w0": 0.04}, {})


def test_a_simulator_override_moves_the_planner():
    planner, sim = {**FILE}, {"sigma_w0": 0.02, "sigma_w": 0.05}
    assert one_world(FILE, planner, sim) == ({}, {VP + "sigma_w0": 0.02, VP + "sigma_w": 0.05})


def test_both_overridden_alike_is_one_world():
    planner, sim = {**FILE, VP + "sigma_w0": 0.03}, {"sigma_w0": 0.03, "sigma_w": 0.0}
    assert one_world(FILE, planner, sim) == ({}, {})


def test_both_overridden_differently_is_refused():
    planner, sim = {**FILE, VP + "sigma_w0": 0.03}, {"sigma_w0": 0.02, "sigma_w": 0.0}
    with pytest.raises(ValueError, match=r"planner:velocity_profile.sigma_w0=0.03 and -p puma_sim:sigma_w0=0.02"):
        one_world(FILE, planner, sim)


def test_a_slope_the_planner_cannot_model_is_refused():
    with pytest.raises(ValueError, match="sigma_w_slope"):
        one_world(FILE, {**FILE}, {"sigma_w0": 0.01, "sigma_w_slope": 0.1})


def test_the_runs_setting_is_one_where_the_planners_can_disagree():
    """The step's limits over config/planner.yaml put the two methods' Psi{S} between 0.4 and 0.9
    (where 1,000 trials resolve +-0.03) and the best constant speed far below them; with the
    estimate's sigmas of seed 1992 (2.0e-4 m, 3.0e-3 m^(1/2)) and 0.10 m from home to the table."""
    from puma_uncertainty.ros.velocity_profile_server import PARAMS, planning_problem
    from puma_uncertainty.suite.steps.velocity_profile import SETTING
    from puma_uncertainty.velocity_profile.optimiser import plan_optimised
    from puma_uncertainty.velocity_profile.planner import best_constant_velocity, plan_step_by_step

    step = VelocityProfileStep().node_parameters({"seed": 1})
    assert step["planner"] == SETTING
    values = {**{r.name: r.default for r in PARAMS}, **read_params_file(node_params_file("planner"), "planner"),
              **SETTING}
    problem = planning_problem(values, 0.10, 2.0e-4, 3.0e-3)
    optimised, step_by_step = plan_optimised(problem).success, plan_step_by_step(problem).success
    constant = best_constant_velocity(problem).success
    assert 0.4 < step_by_step <= optimised < 0.9
    assert constant < step_by_step - 0.3
