"""The planner node (velocity-profile part): composition, estimates reaching both servers, main()."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.srv import GetPlan  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from puma_uncertainty.nodes.planner import Planner, sigmas_from_estimate  # noqa: E402
from puma_uncertainty.ros.estimate_message import STATUS_NAME  # noqa: E402
from puma_uncertainty.paths import config_file  # noqa: E402
from puma_uncertainty.ros.qos import LATCHED  # noqa: E402
from puma_uncertainty.ros.spinning import spin_in_thread  # noqa: E402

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
    rclpy.init()
    node = Planner()
    other = rclpy.create_node("planner_test_peer")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    ex.add_node(other)
    thread = spin_in_thread(ex)
    try:
        yield node, other
    finally:
        ex.shutdown()
        thread.join(timeout=5)
        node.destroy_node()
        other.destroy_node()
        rclpy.try_shutdown()


def test_estimate_reaches_both_servers(ros):
    node, other = ros
    pub = other.create_publisher(DiagnosticArray, "uncertainty/estimate", LATCHED)
    pub.publish(estimate(2e-3, 4e-3))
    deadline = time.monotonic() + 10
    while node.sigmas is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert node.sigmas == (2e-3, 4e-3)
    assert node.velocity_profile.sigmas == (2e-3, 4e-3)
    model = node.peg_in_hole.model()
    assert (model.sigma_0, model.sigma_m) == (2e-3, 4e-3)


def test_velocity_profile_service_in_the_node(ros):
    node, other = ros
    cli = other.create_client(GetPlan, "/planner/plan_velocity_profile")
    assert cli.wait_for_service(timeout_sec=10)
    req = GetPlan.Request(start=PoseStamped(), goal=PoseStamped())
    req.start.pose.position.z = 0.5
    req.start.pose.orientation.w = 1.0
    req.goal.pose.position.z = 0.4
    fut = cli.call_async(req)
    deadline = time.monotonic() + 30
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert fut.done() and len(fut.result().plan.poses) > 0
    assert node.velocity_profile.last_plan.extras["problem"].model.sigma_m in (0.0, 4e-3)


def test_main_starts_with_the_config_file_and_stops_on_sigint(ros):
    node, other = ros
    env = dict(os.environ)
    cmd = [sys.executable, "-m", "puma_uncertainty.nodes.planner", "--ros-args", "--params-file",
           str(config_file("planner.yaml")), "-r", "__ns:=/sub"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # SIGINT only once the node serves (before rclpy.init a SIGINT just kills the process)
        cli = other.create_client(GetPlan, "/sub/planner/plan_velocity_profile")
        assert cli.wait_for_service(timeout_sec=60), "the planner subprocess never offered its service"
        other.destroy_client(cli)
        assert proc.poll() is None, proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_main_refuses_a_bad_parameter():
    cmd = [sys.executable, "-m", "puma_uncertainty.nodes.planner", "--ros-args", "-p", "velocity_profile.tau_max:=-1.0"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
