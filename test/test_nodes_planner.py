"""The planner node (velocity-profile part): composition, estimates reaching both servers, main()."""
from __future__ import annotations

import signal
import sys

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.srv import GetPlan  # noqa: E402

from puma_uncertainty.nodes.planner import Planner, sigmas_from_estimate  # noqa: E402
from puma_uncertainty.ros.estimate_message import STATUS_NAME  # noqa: E402
from puma_uncertainty.paths import config_file  # noqa: E402
from puma_uncertainty.ros.qos import LATCHED  # noqa: E402
from ros_helpers import RosSession, run_command, wait_until  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


def estimate(sigma_c, sigma_m, name=STATUS_NAME):
    status = DiagnosticStatus(name=name, values=[KeyValue(key="sigma_c", value=repr(sigma_c)),
                                                 KeyValue(key="sigma_m", value=repr(sigma_m)),
                                                 KeyValue(key="method", value="ml")])
    return DiagnosticArray(status=[status])


def test_sigmas_from_estimate():
    assert sigmas_from_estimate(estimate(1e-3, 2e-3)) == (1e-3, 2e-3)
    assert sigmas_from_estimate(estimate(1e-3, 2e-3, name="other")) == (1e-3, 2e-3)
    assert sigmas_from_estimate(DiagnosticArray()) is None
    bad = estimate(1e-3, 2e-3)
    bad.status[0].values[0].value = "nan"
    assert sigmas_from_estimate(bad) is None


@pytest.fixture(scope="module")
def ros():
    with RosSession("planner_test_peer", threads=1) as session:
        yield session.add(Planner(context=session.context)), session


def test_estimate_reaches_both_servers(ros):
    node, session = ros
    pub = session.node.create_publisher(DiagnosticArray, "uncertainty/estimate", LATCHED)
    pub.publish(estimate(2e-3, 4e-3))
    wait_until(lambda: node.sigmas is not None, 30.0, "the estimate in the planner")
    assert node.sigmas == (2e-3, 4e-3)
    assert node.velocity_profile.sigmas == (2e-3, 4e-3)
    model = node.peg_in_hole.model()
    assert (model.sigma_0, model.sigma_m) == (2e-3, 4e-3)


def test_velocity_profile_service_in_the_node(ros):
    node, session = ros
    req = GetPlan.Request(start=PoseStamped(), goal=PoseStamped())
    req.start.pose.position.z = 0.5
    req.start.pose.orientation.w = 1.0
    req.goal.pose.position.z = 0.4
    answer = session.call(GetPlan, "/planner/plan_velocity_profile", req, timeout=60.0)
    assert answer is not None and len(answer.plan.poses) > 0
    assert node.velocity_profile.last_plan.extras["problem"].model.sigma_m in (0.0, 4e-3)


def test_main_starts_with_the_config_file_and_stops_on_sigint(ros, node_processes):
    node, session = ros
    proc = node_processes.start("planner", ros_args=["--params-file", str(config_file("planner.yaml")),
                                                     "-r", "__ns:=/sub"])
    # SIGINT only once the node serves (before rclpy.init a SIGINT just kills the process)
    cli = session.client(GetPlan, "/sub/planner/plan_velocity_profile")
    wait_until(lambda: cli.service_is_ready(), 60.0, "the planner subprocess's service", [proc])
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0, proc.log_tail(20)


def test_main_refuses_a_bad_parameter():
    done = run_command([sys.executable, "-m", "puma_uncertainty.nodes.planner", "--ros-args", "-p",
                        "velocity_profile.tau_max:=-1.0"], timeout=60)
    assert done.returncode not in (None, 0), done.output[-2000:]
