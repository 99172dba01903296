"""puma_sim on other arms (issue 10): it starts with robot:=ur5 and robot:=panda and publishes their
joints; bad robot, link or joint names stop it at start-up with the reason; and a short
control-uncertainty experiment through its topics recovers the injected sigmas on each arm.

The experiment: 16 directions x 1 place (the arm's middle start position) x 4 runs = 64 lines at
0.2 m/s, puma_sim in a process of its own (as deployed: in-process its physics thread would hold the
GIL against this test's subscribers) at 10x real time (bounded: as fast as it goes, this test's
subscriber can fall behind the reliable pose stream's history on a loaded machine and lose
samples), driven by ControlUncertaintyClient; the estimator (puma_uncertainty.estimation) is fed
the cmd_vel and tool_pose streams this test received.  The truth must lie inside the
maximum-likelihood 99.7 % intervals (3 sigma), the project's band for a test that can fail.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import SetBool

from test_sim_ros_harness import harness  # noqa: F401  (fixture)

from puma_uncertainty.estimation.estimator import EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.protocols.control import (ControlUncertaintyProtocol, arm_places,
                                                              effective_sigma_c)
from puma_uncertainty.robot.arms import resolve_arm
from puma_uncertainty.ros.conversions import to_seconds
from puma_uncertainty.ros.qos import COMMANDS, SENSOR_STREAM
from puma_uncertainty.ros.spinning import spin_in_thread

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

SIGMA_C, SIGMA_M = 2.54e-4, 1.4e-3
CMD_VEL_TIMEOUT = 0.5
SEEDS = {"ur5": 5, "panda": 6}
LEVEL = 0.997   # 3 sigma


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_puma_sim_runs_the_arm_and_publishes_its_joints(harness, robot):  # noqa: F811
    spec = resolve_arm(robot)
    h = harness(topics=("joint_states", "ground_truth/joint_states", "wrist_wrench"), robot=robot,
                real_time_factor=5.0)
    h.wait_for(lambda: len(h.received("joint_states")) >= 3 and len(h.received("wrist_wrench")) >= 3, 20.0)
    for topic in ("joint_states", "ground_truth/joint_states"):
        js = h.received(topic)[-1]
        assert tuple(js.name) == spec.joint_names
        assert len(js.position) == len(js.velocity) == len(js.effort) == spec.n_joints
    assert h.received("ground_truth/joint_states")[-1].position.tolist() == pytest.approx(list(spec.home), abs=1e-3)
    wrench = h.received("wrist_wrench")[-1]
    assert wrench.header.frame_id == spec.sensor_link
    # at rest the sensor holds the tool up (0.25 kg), within the wrench noise (0.1 N)
    assert abs(wrench.wrench.force.z + spec.tool_mass * 9.81) < 0.6
    assert h.node.sim.fixture_overlaps() == [] and [f.name for f in h.node.sim.config.fixtures] == [
        "table", "block", "hole"]


def _start_sim(*params: str, capture: bool = True) -> subprocess.Popen:
    args = [x for p in params for x in ("-p", p)]
    out = subprocess.PIPE if capture else subprocess.DEVNULL
    return subprocess.Popen([sys.executable, "-m", "puma_uncertainty.nodes.puma_sim", "--ros-args"] + args,
                            stdout=out, stderr=out, text=True, start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_bad_arms_stop_puma_sim_at_start_up_with_the_reason():
    puma_urdf = str(resolve_arm("puma560").urdf)
    cases = {  # parameters: what stderr must say
        ("robot:=kuka",): "unknown robot 'kuka'",
        ("robot:=/no/such/arm.urdf",): "no/such/arm.urdf",
        (f"robot:={puma_urdf}", "flange_link:=wrist_plate"): "flange_link 'wrist_plate' not found",
        ("robot:=ur5", "tool_link:=gripper_tip"): "tool_link 'gripper_tip' not found",
        ("robot:=panda", "sensor_joint:=wrist_ft"): "sensor_joint 'wrist_ft' not found",
        ("robot:=panda", "table_position:=[0.0, 0.0]"): "fixture 'table' intersects link",
    }
    procs = {params: _start_sim(*params) for params in cases}   # all at once: each start-up takes seconds
    try:
        for params, expected in cases.items():
            proc = procs[params]
            try:
                _, err = proc.communicate(timeout=90)
            except subprocess.TimeoutExpired:
                pytest.fail(f"puma_sim {params} still running: it must refuse to start")
            assert proc.returncode == 1, (params, proc.returncode, err)
            assert expected in err, (params, err)
            assert "Traceback" not in err, err
    finally:
        for proc in procs.values():
            _stop(proc)


class Streams:
    """A node recording cmd_vel and tool_pose (the estimator's inputs), spun on its own thread."""

    def __init__(self, context: rclpy.Context) -> None:
        self.node = rclpy.create_node("arm_experiment", context=context)
        self.lock = threading.Lock()
        self.commands: list[tuple[float, list[float]]] = []
        self.poses: list[tuple[float, list[float]]] = []
        self.node.create_subscription(TwistStamped, "cmd_vel", self._on_cmd, COMMANDS)
        self.node.create_subscription(PoseWithCovarianceStamped, "tool_pose", self._on_pose, SENSOR_STREAM)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = spin_in_thread(self.executor)

    def _on_cmd(self, msg: TwistStamped) -> None:
        v = msg.twist.linear
        with self.lock:
            self.commands.append((to_seconds(msg.header.stamp), [v.x, v.y, v.z]))

    def _on_pose(self, msg: PoseWithCovarianceStamped) -> None:
        p = msg.pose.pose.position
        with self.lock:
            self.poses.append((to_seconds(msg.header.stamp), [p.x, p.y, p.z]))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=10.0)
        self.node.destroy_node()


def _wait(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def _set_paused(node, paused: bool) -> None:
    client = node.create_client(SetBool, "/puma_sim/set_paused")
    assert client.wait_for_service(timeout_sec=30.0)
    future = client.call_async(SetBool.Request(data=paused))
    _wait(future.done, 30.0, "set_paused")
    assert future.result().success, future.result().message
    node.destroy_client(client)


@pytest.mark.parametrize("robot", ["ur5", pytest.param("panda", marks=pytest.mark.slow)])  # one arm in CI
def test_short_control_uncertainty_experiment_recovers_the_sigmas(robot):
    from puma_uncertainty.clients.control import ControlUncertaintyClient

    spec = resolve_arm(robot)
    middle = tuple(p for p in arm_places(spec) if p[0] == "middle")
    protocol = ControlUncertaintyProtocol.for_arm(spec, n_runs=4, speed=0.2, move_time=0.5, settle=0.2, hold=0.55,
                                                  places=middle)
    lines = protocol.lines()
    assert len(lines) == 64 and lines[0].q_start.shape == (spec.n_joints,)
    sim = _start_sim(f"robot:={robot}", f"seed:={SEEDS[robot]}", f"sigma_c:={SIGMA_C}", f"sigma_m:={SIGMA_M}",
                     "real_time_factor:=10.0", "publish_rate:=50.0", "start_paused:=true",
                     f"cmd_vel_timeout:={CMD_VEL_TIMEOUT}",
                     # the line's speed reached within one control period, as in the suite's control step:
                     # at the default 5 m/s^2 the arm travels v^2/2a less than commanded (0.2 m/s: 4 mm),
                     # which biases sigma_c low and sigma_m high (docs/ARCHITECTURE.md)
                     "max_tool_acceleration:=50.0", capture=False)
    context = rclpy.Context()
    rclpy.init(context=context)
    streams = Streams(context)
    client_node = rclpy.create_node("arm_experiment_client", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    spinner = spin_in_thread(executor)
    try:
        client = ControlUncertaintyClient(client_node, spin=time.sleep)
        _wait(lambda: client.cmd_vel.get_subscription_count() >= 2, 60.0, "puma_sim's cmd_vel subscription")
        _wait(lambda: streams.node.count_publishers("tool_pose") >= 1, 60.0, "puma_sim's tool_pose")
        _set_paused(client_node, False)
        commanded = client.run(protocol, lines=lines)
        _set_paused(client_node, True)
        time.sleep(0.5)   # the messages in flight arrive
        assert len(commanded) == len(lines)
    finally:
        _stop(sim)
        executor.shutdown(timeout_sec=5.0)
        spinner.join(timeout=10.0)
        client_node.destroy_node()
        streams.close()
        rclpy.shutdown(context=context)
    est = UncertaintyEstimator(EstimatorConfig(command_timeout=CMD_VEL_TIMEOUT, interval_level=LEVEL))
    with streams.lock:
        for t, v in streams.commands:
            est.add_command(t, v)
        for t, p in sorted(streams.poses):
            est.add_pose(t, p)
    estimate = est.fit()
    print(f"\n{robot}: {estimate.summary()}")
    assert estimate.n_runs == len(lines), [r.reason for r in est.runs().rejected[:3]]
    assert estimate.ml.covers(effective_sigma_c(SIGMA_C), SIGMA_M) == (True, True), estimate.summary()
