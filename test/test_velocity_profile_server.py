"""VelocityProfileServer in-process: the plan service, latched outputs, parameters, bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.srv import GetPlan  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from puma_uncertainty.ros.conversions import to_seconds  # noqa: E402
from puma_uncertainty.ros.qos import LATCHED  # noqa: E402
from puma_uncertainty.ros.velocity_profile_server import VelocityProfileServer  # noqa: E402
from puma_uncertainty.velocity_profile.success_map import parse_frame_id  # noqa: E402
from ros_helpers import RosSession, wait_until  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

NODE = "vp_server_test"


@pytest.fixture(scope="module")
def ros():
    # The paper's setting (bench/bench_velocity_profile.py's problem): a noise-free impact model
    # whose safe speed is 5 cm/s, not the node's calibrated default.
    with RosSession("vp_client_test", threads=1) as session:
        node = session.create_node(NODE, parameter_overrides=[
            Parameter("velocity_profile.sigma_w0", value=0.02), Parameter("velocity_profile.sigma_w", value=0.05),
            Parameter("velocity_profile.sensed_distance", value=0.5), Parameter("velocity_profile.f_max", value=22.0),
            Parameter("velocity_profile.impact_gain", value=400.0), Parameter("velocity_profile.impact_offset", value=2.0),
            Parameter("velocity_profile.impact_noise_slope", value=0.0),
            Parameter("velocity_profile.map_columns", value=80), Parameter("velocity_profile.map_rows", value=40)])
        server = VelocityProfileServer(node)
        client = session.node
        got = {}
        for topic, typ in (("/velocity_profile", MultiDOFJointTrajectory), (f"/{NODE}/success_probability", Float64),
                           (f"/{NODE}/success_map", Image)):
            client.create_subscription(typ, topic, lambda m, t=topic: got.__setitem__(t, m), LATCHED)
        yield node, server, session, got


def pose(xyz, frame="base_link", quat=(0.0, 1.0, 0.0, 0.0)):
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, xyz)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = map(float, quat)
    return msg


def call(session, start, goal):
    answer = session.call(GetPlan, f"/{NODE}/plan_velocity_profile", GetPlan.Request(start=start, goal=goal),
                          timeout=60.0)
    assert answer is not None, "plan_velocity_profile did not answer"
    return answer


def test_plan_along_the_line_with_times_and_latched_outputs(ros):
    node, server, session, got = ros
    start, goal = np.array([0.6, -0.15, 1.5]), np.array([0.6, -0.15, 0.5])   # 1 m straight down
    res = call(session, pose(start), pose(goal))
    poses = res.plan.poses
    plan = server.last_plan
    assert len(poses) == plan.profile.v.size
    pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in poses])
    np.testing.assert_allclose(pts[0], start)
    np.testing.assert_allclose(pts[:, :2], np.broadcast_to(start[:2], (len(pts), 2)))
    assert pts[-1, 2] < goal[2]                      # runs past the nominal contact point
    t = np.array([to_seconds(p.header.stamp) for p in poses])
    np.testing.assert_allclose(t, plan.profile.t, atol=2e-9)
    assert plan.success > 0.5 and server.last_reason == ""
    wait_until(lambda: len(got) == 3, 30.0, "the three latched outputs")
    traj = got["/velocity_profile"]
    assert traj.joint_names == ["tool0"] and len(traj.points) == len(poses)
    vz = np.array([p.velocities[0].linear.z for p in traj.points])
    np.testing.assert_allclose(-vz, plan.profile.v, atol=1e-12)   # along the approach: down
    assert got[f"/{NODE}/success_probability"].data == pytest.approx(plan.success)
    img = got[f"/{NODE}/success_map"]
    assert (img.height, img.width, img.encoding) == (40, 80, "32FC1")
    values = np.frombuffer(bytes(img.data), dtype="<f4").reshape(40, 80)
    np.testing.assert_allclose(values, server.last_map.values, atol=1e-6)
    (s0, s1), (v0, v1) = parse_frame_id(img.header.frame_id)
    assert s1 == pytest.approx(plan.profile.length) and v1 == pytest.approx(0.25)


@pytest.mark.parametrize("start,goal,why", [
    (pose([0, 0, 1]), pose([0, 0, 1]), "start == goal"),
    (pose([math.nan, 0, 1]), pose([0, 0, 0.5]), "not finite"),
    (pose([0, 0, 1], frame="map"), pose([0, 0, 0.5]), "frame"),
    (pose([0, 0, 1]), pose([0, 0, 0.5], frame="tool0"), "frame"),
    (pose([0, 0, 1], quat=(0, 0, 0, 0)), pose([0, 0, 0.5]), "quaternion"),
])
def test_bad_requests_give_an_empty_plan_and_a_reason(ros, start, goal, why):
    node, server, session, got = ros
    res = call(session, start, goal)
    assert len(res.plan.poses) == 0
    assert why in server.last_reason
    # still serving
    assert len(call(session, pose([0, 0, 1]), pose([0, 0, 0.7])).plan.poses) > 0


def test_tau_max_too_short_reports_psi_zero_and_why(ros):
    node, server, session, got = ros
    assert node.set_parameters([Parameter("velocity_profile.tau_max", value=0.5)])[0].successful
    try:
        res = call(session, pose([0, 0, 1.5]), pose([0, 0, 0.5]))
        assert len(res.plan.poses) > 0
        assert server.last_plan.success < 1e-3
        assert "tau_max" in server.last_reason and "too short" in server.last_reason
        wait_until(lambda: got[f"/{NODE}/success_probability"].data < 1e-3, 30.0, "Psi{S} of the new plan")
    finally:
        node.set_parameters([Parameter("velocity_profile.tau_max", value=6.0)])


@pytest.mark.parametrize("name,value", [("velocity_profile.tau_max", 0.0), ("velocity_profile.f_max", -1.0),
                                        ("velocity_profile.tau_max", math.nan), ("velocity_profile.method", "x"),
                                        ("velocity_profile.method", "dp"),
                                        ("velocity_profile.resolution", 0.0)])
def test_bad_parameters_are_refused(ros, name, value):
    node, server, session, got = ros
    old = node.get_parameter(name).value
    assert not node.set_parameters([Parameter(name, value=value)])[0].successful
    assert node.get_parameter(name).value == old


def test_target_force_above_f_max_is_a_bad_plan(ros):
    node, server, session, got = ros
    assert node.set_parameters([Parameter("velocity_profile.target_force", value=30.0)])[0].successful
    try:
        res = call(session, pose([0, 0, 1]), pose([0, 0, 0.5]))
        assert len(res.plan.poses) == 0 and "target_force" in server.last_reason
    finally:
        node.set_parameters([Parameter("velocity_profile.target_force", value=5.0)])


def test_update_sigmas_changes_the_plan(ros):
    node, server, session, got = ros
    call(session, pose([0, 0, 1]), pose([0, 0, 0.5]))
    base = server.last_plan.extras["problem"].contact.std
    server.update_sigmas(0.01, 0.05)
    try:
        call(session, pose([0, 0, 1]), pose([0, 0, 0.5]))
        wider = server.last_plan.extras["problem"].contact.std
        assert wider**2 == pytest.approx(base**2 + 0.01**2 + 0.05**2 * 0.5)
        server.update_sigmas(math.nan, 0.1)   # refused
        assert server.sigmas == (0.01, 0.05)
    finally:
        server.update_sigmas(0.0, 0.0)


def test_the_optimiser_is_the_default_and_step_by_step_selectable(ros):
    node, server, session, got = ros
    assert node.get_parameter("velocity_profile.method").value == "optimised"
    call(session, pose([0, 0, 1]), pose([0, 0, 0.5]))
    optimised = server.last_plan
    assert optimised.method == "optimised" and optimised.upper_bound >= optimised.success
    assert node.set_parameters([Parameter("velocity_profile.method", value="step_by_step")])[0].successful
    try:
        call(session, pose([0, 0, 1]), pose([0, 0, 0.5]))
        assert server.last_plan.method == "step_by_step"
        assert optimised.success >= server.last_plan.success - 1e-4
    finally:
        node.set_parameters([Parameter("velocity_profile.method", value="optimised")])
