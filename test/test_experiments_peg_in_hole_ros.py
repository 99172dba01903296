"""Peg-in-hole in pybullet through ROS: the plan's predicted success vs 15 trials in puma_sim.

puma_sim runs as a subprocess (as fast as possible, real_time_factor 0), the planner in-process;
the client (clients/peg_in_hole.py) maps the paper's notch onto the fixture, executes
the planner's plan open loop with future-stamped commands and judges each trial from
ground_truth/tool_pose.  Agreement: the exact binomial test of the successes against the
predicted Psi at the 3-standard-error level (two-sided p > 0.0027).  The statistics proper are
300 trials in process (test_experiments_peg_in_hole_sim.py) and the same trial's outcome on both
transports (test_experiments_transports.py): here, the ROS path end to end.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from puma_uncertainty.clients import peg_in_hole as pc
from puma_uncertainty.nodes.planner import Planner
from puma_uncertainty.peg_in_hole import paper_setting as ps
from ros_helpers import RosSession

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

N_TRIALS = 15
# sigma_w0: the suite's velocity-profile world (its fixtures scattered by 1 cm at each reset), which
# the peg client must switch off: the 2-D model plans for fixtures where they are drawn
SIM_ARGS = {"real_time_factor": 0.0, "publish_rate": 50.0, "joint_state_rate": 10.0, "clock_rate": 10.0,
            "seed": 5, "sigma_w0": 0.01}


@pytest.fixture
def ros_nodes(node_processes):
    sim = node_processes.start("puma_sim", SIM_ARGS)
    with RosSession("peg_in_hole_ros_test") as session:
        # a smaller planning sample than the node's default: the test is the trials against the plan's prediction
        session.add(Planner(context=session.context, parameter_overrides=[
            Parameter("peg_in_hole.n_samples", value=2000), Parameter("peg_in_hole.executed_samples", value=500)]))
        yield session.node, sim


def test_pybullet_trials_agree_with_the_predicted_success(ros_nodes):
    node, sim = ros_nodes
    scene, model = ps.scene("notch"), ps.PAPER_MODEL
    t = time.monotonic()
    result = pc.run_sim_trials(node, scene, model, n_trials=N_TRIALS, seed=11, n_predict=20_000)
    wall = time.monotonic() - t
    assert sim.alive(), sim.log_text()
    records = result.records
    assert result.trials == len(records) == N_TRIALS
    print(f"\npuma_sim: {result.successes}/{result.trials} = {result.rate:.3f}, predicted "
          f"{result.predicted:.3f} +- {result.predicted_se:.3f}, binomial p = {result.p_value:.3f}, "
          f"{sum(r.stuck for r in records)} ended stuck, {wall:.0f} s wall; directions {np.degrees(result.directions).round(1).tolist()}")
    # the plan is the planner's, for the paper's notch: it ends stuck on the goal edge nominally
    assert len(result.directions) >= 1 and scene.on_goal(np.array(result.waypoints[-1:]), 1e-6)[0]
    # the starts are the client's draws from N(A, sigma_0^2 I), and the tool was there (checked per trial)
    starts = np.array([r.start for r in records])
    assert np.all(np.abs(starts - scene.start) < 5 * model.sigma_0)
    # every success ended stuck on the mapped goal edge, judged from the ground truth
    for r in records:
        if r.success:
            assert r.stuck and scene.on_goal(np.array([r.final]), 0.05)[0]
    assert result.agrees, result.as_dict()
