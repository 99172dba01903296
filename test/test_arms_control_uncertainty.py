"""puma_sim on other arms (issue 10): it starts with robot:=ur5 and robot:=panda and publishes their
joints; bad robot, link or joint names stop it at start-up with the reason; and (-m slow) a short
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

import re
import threading

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistStamped

from puma_uncertainty.estimation.estimator import EstimatorConfig, UncertaintyEstimator
from puma_uncertainty.protocols.control import (ControlUncertaintyProtocol, arm_places,
                                                              effective_sigma_c)
from puma_uncertainty.robot.arms import resolve_arm
from puma_uncertainty.ros.conversions import to_seconds
from puma_uncertainty.ros.qos import COMMANDS, SENSOR_STREAM
from ros_helpers import RosSession, idle, last_stamp, set_sim_paused, wait_until

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

SIGMA_C, SIGMA_M = 2.54e-4, 1.4e-3
CMD_VEL_TIMEOUT = 0.5
SEEDS = {"ur5": 5, "panda": 6}
LEVEL = 0.997   # 3 sigma


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_puma_sim_runs_the_arm_and_publishes_its_joints(sim_harness, robot):
    spec = resolve_arm(robot)
    h = sim_harness(topics=("joint_states", "ground_truth/joint_states", "wrist_wrench"), robot=robot,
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


BAD_ARMS = {  # puma_sim parameters: the reason it must give
    (("robot", "/no/such/arm.urdf"),): "no/such/arm.urdf",
    (("robot", str(resolve_arm("puma560").urdf)), ("flange_link", "wrist_plate")): "flange_link 'wrist_plate' not found",
    (("robot", "ur5"), ("tool_link", "gripper_tip")): "tool_link 'gripper_tip' not found",
    (("robot", "panda"), ("sensor_joint", "wrist_ft")): "sensor_joint 'wrist_ft' not found",
    (("robot", "panda"), ("table_position", (0.0, 0.0))): "fixture 'table' intersects link",
}


def test_bad_arms_stop_puma_sim_at_start_up_with_the_reason(node_processes):
    """The process: exit code 1 with the reason and no traceback (ros.node_main.run_node turns the
    node's refusal into that); the other refusals' reasons from the node itself, in process (a
    process start costs seconds each)."""
    from rclpy.parameter import Parameter

    from puma_uncertainty.nodes.puma_sim import PumaSim

    proc = node_processes.start("puma_sim", {"robot": "kuka"})
    code = proc.wait(timeout=90)
    assert code is not None, "puma_sim robot:=kuka still running: it must refuse to start"
    log = proc.log_text()
    assert code == 1 and "unknown robot 'kuka'" in log and "Traceback" not in log, (code, log)
    for params, expected in BAD_ARMS.items():
        with RosSession(spin=False) as session:
            with pytest.raises((ValueError, FileNotFoundError, KeyError), match=re.escape(expected)):
                PumaSim(context=session.context, parameter_overrides=[Parameter(k, value=list(v) if isinstance(
                    v, tuple) else v) for k, v in params])


class Streams:
    """cmd_vel and tool_pose (the estimator's inputs) as a node of ``session`` receives them."""

    def __init__(self, session: RosSession) -> None:
        self.lock = threading.Lock()
        self.commands: list[tuple[float, list[float]]] = []
        self.poses: list[tuple[float, list[float]]] = []
        self.node = session.create_node("arm_experiment")
        self.node.create_subscription(TwistStamped, "cmd_vel", self._on_cmd, COMMANDS)
        self.node.create_subscription(PoseWithCovarianceStamped, "tool_pose", self._on_pose, SENSOR_STREAM)

    def _on_cmd(self, msg: TwistStamped) -> None:
        v = msg.twist.linear
        with self.lock:
            self.commands.append((to_seconds(msg.header.stamp), [v.x, v.y, v.z]))

    def _on_pose(self, msg: PoseWithCovarianceStamped) -> None:
        p = msg.pose.pose.position
        with self.lock:
            self.poses.append((to_seconds(msg.header.stamp), [p.x, p.y, p.z]))

    def last_pose_time(self) -> float:
        with self.lock:
            return max((t for t, _ in self.poses), default=-np.inf)


# -m slow: in CI the PUMA's experiment through puma_sim recovers the sigmas
# (test_nodes_uncertainty_estimator.py), the other arms track the lines in pybullet
# (test_sim_simulation.py::test_other_arms_track_lines_and_weigh_the_tool) and run in puma_sim (above),
# and eq. 1's noise is the set-point generator's whatever the arm.
@pytest.mark.slow
@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_short_control_uncertainty_experiment_recovers_the_sigmas(robot, node_processes):
    from puma_uncertainty.clients.control import ControlUncertaintyClient

    spec = resolve_arm(robot)
    middle = tuple(p for p in arm_places(spec) if p[0] == "middle")
    protocol = ControlUncertaintyProtocol.for_arm(spec, n_runs=4, speed=0.2, move_time=0.5, settle=0.2, hold=0.55,
                                                  places=middle)
    lines = protocol.lines()
    assert len(lines) == 64 and lines[0].q_start.shape == (spec.n_joints,)
    sim = node_processes.start("puma_sim", {
        "robot": robot, "seed": SEEDS[robot], "sigma_c": SIGMA_C, "sigma_m": SIGMA_M, "real_time_factor": 10.0,
        "publish_rate": 50.0, "start_paused": True, "cmd_vel_timeout": CMD_VEL_TIMEOUT,
        # the line's speed reached within one control period, as in the suite's control step:
        # at the default 5 m/s^2 the arm travels v^2/2a less than commanded (0.2 m/s: 4 mm),
        # which biases sigma_c low and sigma_m high (docs/ARCHITECTURE.md)
        "max_tool_acceleration": 50.0})
    with RosSession("arm_experiment_client") as session:
        streams = Streams(session)
        client = ControlUncertaintyClient(session.node, spin=idle)
        wait_until(lambda: client.cmd_vel.get_subscription_count() >= 2, 60.0, "puma_sim's cmd_vel subscription",
                   [sim])
        wait_until(lambda: streams.node.count_publishers("tool_pose") >= 1, 60.0, "puma_sim's tool_pose")
        set_sim_paused(session, False)
        commanded = client.run(protocol, lines=lines)
        # the poses in flight: up to the last one puma_sim published (50 Hz grid) before it paused
        last = last_stamp(set_sim_paused(session, True), 50.0)
        # a bound, not a timing claim: on a loaded machine this client lags puma_sim by tens of
        # seconds of sim time (2000 poses, seen) and takes a minute and more to catch up
        wait_until(lambda: streams.last_pose_time() >= last, 300.0, f"the poses up to t = {last:.3f} s")
        assert len(commanded) == len(lines)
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
