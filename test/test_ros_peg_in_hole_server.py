"""PegInHoleServer in-process: parameters, the plan service, closed-loop commands, bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped  # noqa: E402
from nav_msgs.srv import GetPlan  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from puma_uncertainty.peg_in_hole import executed as ex  # noqa: E402
from puma_uncertainty.peg_in_hole import optimiser as op  # noqa: E402
from puma_uncertainty.peg_in_hole import paper_setting as ps  # noqa: E402
from puma_uncertainty.ros.peg_in_hole_server import PegInHoleServer  # noqa: E402
from puma_uncertainty.ros.qos import COMMANDS, LATCHED  # noqa: E402
from ros_helpers import RosSession, wait_until  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


@pytest.fixture(scope="module")
def ros():
    with RosSession("peg_client_test", threads=1) as session:
        node = session.create_node("peg_server_test", parameter_overrides=[
            Parameter("peg_in_hole.n_samples", value=2000), Parameter("peg_in_hole.n_grid", value=36),
            Parameter("peg_in_hole.executed_samples", value=500)])
        yield node, PegInHoleServer(node), session


def call(session, start, goal, frame="map"):
    req = GetPlan.Request()
    req.start = PoseStamped()
    req.start.header.frame_id = frame
    req.start.pose.position.x, req.start.pose.position.y = float(start[0]), float(start[1])
    req.goal = PoseStamped()
    req.goal.pose.position.x, req.goal.pose.position.y = float(goal[0]), float(goal[1])
    answer = session.call(GetPlan, "/peg_server_test/plan_peg_in_hole", req, timeout=60.0)
    assert answer is not None, "plan_peg_in_hole did not answer"
    return answer


def set_param(node, name, value):
    return node.set_parameters([Parameter(name, value=value)])[0]


def test_plan_service_waypoints_and_yaws(ros):
    node, server, session = ros
    res = call(session, ps.NOTCH["start"], [0.0, -1.0])
    poses = res.plan.poses
    assert len(poses) >= 3
    pts = np.array([[p.pose.position.x, p.pose.position.y] for p in poses])
    np.testing.assert_allclose(pts[0], ps.NOTCH["start"])
    assert server.scene.on_goal(pts[-1:])[0]  # the nominal rest point lies on the goal edge (Fig 8)
    directions = server.plan(np.array(ps.NOTCH["start"])).directions
    free = 0
    for k, (a, b, p) in enumerate(zip(pts[:-1], pts[1:], poses[:-1])):
        q = p.pose.orientation
        yaw = 2 * math.atan2(q.z, q.w)
        assert abs(math.remainder(yaw - directions[k], 2 * math.pi)) < 1e-6
        step = b - a
        if abs(np.linalg.norm(step) - 1.0) < 1e-9:   # a nominal free move (v dt = 1): along its yaw
            free += 1
            assert abs(math.remainder(yaw - math.atan2(step[1], step[0]), 2 * math.pi)) < 1e-6
    assert free >= 2


def test_planner_choice_executed_by_default_eq8_selectable(ros):
    node, server, session = ros
    start = np.array(ps.NOTCH["start"])
    eq8 = op.plan_path(server.scene, server.model(), start, n_samples=2000, seed=0, n_grid=36)
    want = ex.plan_executed(server.scene, server.model(), start, n_samples=500, seed=0, n_grid=36, reference=eq8)
    assert node.get_parameter("peg_in_hole.planner").value == "executed"
    np.testing.assert_array_equal(server.plan(start).directions, want.directions)
    assert set_param(node, "peg_in_hole.planner", "eq8").successful
    try:
        np.testing.assert_array_equal(server.plan(start).directions, eq8.directions)
    finally:
        assert set_param(node, "peg_in_hole.planner", "executed").successful
    result = set_param(node, "peg_in_hole.planner", "bogus")
    assert not result.successful and node.get_parameter("peg_in_hole.planner").value == "executed"


@pytest.mark.parametrize("start, goal, why", [
    ([0.0, -1.5], [0.0, -1.0], "inside an obstacle"),
    ([float("nan"), 1.0], [0.0, -1.0], "finite"),
    ([-1.2, 1.5], [2.0, 0.0], "not on the goal edge"),
])
def test_bad_requests_give_empty_plans(ros, start, goal, why):
    node, server, session = ros
    assert len(call(session, start, goal).plan.poses) == 0
    with pytest.raises(ValueError, match=why):
        server.plan(np.array(start), np.array(goal))


BAD_PARAMETERS = [  # name, value, the reason's words
    ("peg_in_hole.mu", -0.5, "out of range"),
    ("peg_in_hole.v", 0.0, "out of range"),
    ("peg_in_hole.dt", -1.0, "out of range"),
    ("peg_in_hole.geometry", "{obstacles: [[[0, 0], [1, 1], [1, 0], [0, 1]]], goal: [[0, 0], [1, 1]]}",
     "self-intersecting"),
    ("peg_in_hole.geometry", "{obstacles: [[[0, 0], [1, 0], [1, 1], [0, 1]]], goal: [[0, -1], [1, -1]]}",
     "does not lie on an edge"),
    ("peg_in_hole.geometry", "/nonexistent/geometry.yaml", "not found"),
]


def test_bad_parameters_refused_and_old_value_kept(ros):
    node, server, session = ros
    for name, value, why in BAD_PARAMETERS:
        before = node.get_parameter(name).value
        result = set_param(node, name, value)
        assert not result.successful and why in result.reason, (name, value, result.reason)
        assert node.get_parameter(name).value == before, (name, value)
    assert len(call(session, ps.NOTCH["start"], [0.0, -1.0]).plan.poses) > 0  # still serving, as before


def test_geometry_switch_and_update_sigmas(ros):
    node, server, session = ros
    assert set_param(node, "peg_in_hole.geometry", "pocket").successful
    try:
        res = call(session, ps.POCKET["start"], [1.0, 0.4])
        assert len(res.plan.poses) >= 2
        server.update_sigmas(float("nan"), 0.1)   # refused, logged
        assert server.model().sigma_0 == pytest.approx(0.1)
        server.update_sigmas(0.05, 0.2)
        assert server.model().sigma_0 == 0.05 and server.model().sigma_m == 0.2
    finally:
        server.update_sigmas(0.1, math.sqrt(0.03))
        assert set_param(node, "peg_in_hole.geometry", "notch").successful


def test_belief_to_command(ros):
    node, server, session = ros
    client_node = session.node
    got: dict[str, list] = {"cmd": [], "psi": []}
    s1 = client_node.create_subscription(TwistStamped, "peg_in_hole/cmd_vel", got["cmd"].append, COMMANDS)
    s2 = client_node.create_subscription(Float64, "peg_in_hole/success_probability", got["psi"].append, LATCHED)
    pub = client_node.create_publisher(PoseWithCovarianceStamped, "peg_in_hole/belief", 10)
    try:
        RosSession.wait_matched(pub)

        def send(x, y, var):
            msg = PoseWithCovarianceStamped()
            msg.header.frame_id = "map"
            msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
            cov = np.zeros(36)
            cov[0] = cov[7] = var
            msg.pose.covariance = cov.tolist()
            pub.publish(msg)

        send(float("nan"), 0.0, 0.01)       # ignored, no command
        send(0.0, 0.5, 0.04)                # right above the hole: straight down-ish
        wait_until(lambda: got["cmd"] and got["psi"], 30.0, "a command and its success probability")
        assert len(got["cmd"]) == 1 and len(got["psi"]) >= 1
        t = got["cmd"][0].twist.linear
        assert math.hypot(t.x, t.y) == pytest.approx(1.0)
        phi = math.atan2(t.y, t.x)
        assert abs(phi + math.pi / 2) < math.radians(35)
        assert 0.0 < got["psi"][-1].data <= 1.0
    finally:
        client_node.destroy_subscription(s1)
        client_node.destroy_subscription(s2)
        client_node.destroy_publisher(pub)
