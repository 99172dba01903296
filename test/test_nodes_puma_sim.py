"""puma_sim node: bad input is rejected (node alive, arm still, warning), parameters validated,
~/reset and ~/set_paused, the same seed gives identical messages."""
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.parameter import Parameter
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ros_helpers import by_stamp

from puma_uncertainty.nodes.puma_sim import parameter_table
from puma_uncertainty.paths import config_file
from puma_uncertainty.ros.conversions import to_seconds

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


def position(msg):
    p = msg.pose.position
    return np.array([p.x, p.y, p.z])


def still_since(h, t_from):
    """Largest ground-truth tool displacement [m] after sim time t_from."""
    poses = [position(m) for m in h.received("ground_truth/tool_pose") if to_seconds(m.header.stamp) >= t_from]
    assert len(poses) > 5
    return float(np.max(np.linalg.norm(np.array(poses) - poses[0], axis=1)))


def trajectory(names, positions, seconds=1.0):
    msg = JointTrajectory()
    msg.joint_names = list(names)
    point = JointTrajectoryPoint()
    point.positions = [float(x) for x in positions]
    point.time_from_start = Duration(sec=int(seconds), nanosec=int((seconds % 1) * 1e9))
    msg.points = [point]
    return msg


@pytest.mark.parametrize("case", ["nan", "inf", "frame", "names", "lengths", "limits"])
def test_bad_input_is_rejected_and_the_arm_holds_still(sim_harness, case, capfd):
    h = sim_harness(topics=("ground_truth/tool_pose",), real_time_factor=5.0)
    t0 = h.sim_time
    if case == "nan":
        h.send_velocity([math.nan, 0.0, 0.0])
    elif case == "inf":
        h.send_velocity([0.0, 0.0, 0.0], angular=(0.0, math.inf, 0.0))
    elif case == "frame":
        h.send_velocity([0.05, 0.0, 0.0], frame="tool0")
    elif case == "names":
        h.trajectory.publish(trajectory(["joint_1", "wrist"], [0.1, 0.2]))
    elif case == "lengths":
        h.trajectory.publish(trajectory(["joint_1", "joint_2"], [0.1]))
    else:
        h.trajectory.publish(trajectory(["joint_1"], [10.0]))
    h.wait_for(lambda: len(h.node.rejections) > 0, 10.0)
    h.wait_sim(h.sim_time + 0.5)
    assert still_since(h, t0) < 1e-5
    reason = h.node.rejections[-1]
    expected = {"nan": "non-finite", "inf": "non-finite", "frame": "frame_id", "names": "unknown joint names",
                "lengths": "positions for 2 joint names", "limits": "joint limits"}[case]
    assert expected in reason, reason
    # alive: services answer and a good command still moves the arm
    h.reset()
    t1 = h.sim_time
    h.send_velocity([0.05, 0.0, 0.0])
    h.wait_sim(t1 + 0.5)
    assert still_since(h, t1) > 0.01
    assert expected in capfd.readouterr().err


def test_too_fast_is_clamped_to_the_limit_with_a_warning(sim_harness):
    h = sim_harness(topics=("ground_truth/tool_pose",), real_time_factor=5.0, start_paused=True, sigma_m=0.0,
                max_tool_speed=0.1)
    t = round(h.sim_time, 3) + 0.1
    h.send_velocity([3.0, 0.0, 0.0], stamp=t)
    h.wait_for(lambda: h.node.sim.pending_commands == 1, 10.0)
    h.pause(False)
    h.wait_sim(t + 0.45)
    poses = by_stamp(h.received("ground_truth/tool_pose"))
    moved = position(poses[round(t + 0.4, 6)]) - position(poses[round(t + 0.2, 6)])
    assert moved[0] == pytest.approx(0.1 * 0.2, rel=1e-3)
    assert any("clamped" in r for r in h.node.rejections)


def test_invalid_parameters_are_refused_with_a_reason(sim_harness):
    h = sim_harness(topics=())
    node = h.node
    for name, value, why in [("sigma_c", -1.0, "range"), ("noise_model", "gaussian", "expected one of"),
                             ("publish_rate", 300.0, "divide"), ("home", [0.0] * 5, "6 joint"),
                             ("hole_polygon", [0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0], "cross"),
                             ("admittance", 0.5, "unstable"), ("sigma_m", math.nan, "range")]:
        if name == "admittance":
            node.set_parameters([Parameter("compliant", value=True)])
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and why in result.reason, (name, result.reason)
    assert node.set_parameters([Parameter("sigma_c", value=1e-3)])[0].successful
    h.wait_for(lambda: node.sim.config.sigma_c == 1e-3, 5.0)


def test_reset_redraws_fixtures_and_pause_stops_time(sim_harness):
    h = sim_harness(topics=("ground_truth/tool_pose",), real_time_factor=5.0, sigma_w0=0.005)
    before = h.node.sim.fixture("table").offset.copy()
    # home from a pose read before the move (a lagging client's queue may drop the first poses)
    home = position(h.wait_for(lambda: h.received("ground_truth/tool_pose"), 30.0, "a tool pose")[0])
    h.send_velocity([0.05, 0.0, 0.0])
    h.wait_sim(h.sim_time + 0.4)
    h.reset()
    after = h.node.sim.fixture("table").offset
    assert not np.array_equal(before, after)
    h.wait_sim(h.sim_time + 0.1)
    assert np.linalg.norm(position(h.received("ground_truth/tool_pose")[-1]) - home) < 1e-5
    h.pause(True)
    t = h.sim_time
    # the simulation thread runs on while paused: it takes up commands (stamped far ahead here), one
    # after the other, and the time stays
    for k in (1, 2, 3):
        h.send_velocity([0.0, 0.0, 0.01], stamp=t + 100.0 + k)
        h.wait_for(lambda: h.node.sim.pending_commands == k, 10.0, f"command {k} queued while paused")
        assert h.sim_time == t
    h.pause(False)
    h.wait_sim(t + 0.05)


def _seeded_run(sim_harness, seed):
    h = sim_harness(topics=("tool_pose", "ground_truth/tool_pose", "joint_states", "wrist_wrench"),
                    real_time_factor=5.0, start_paused=True, seed=seed, sigma_w0=0.002)
    t = 0.05
    for k in range(4):
        h.send_velocity([0.1 * math.cos(k), 0.1 * math.sin(k), 0.02], stamp=t + 0.2 * k)
    h.wait_for(lambda: h.node.sim.pending_commands == 4, 10.0)
    h.pause(False)
    h.wait_sim(1.0)
    h.pause(True)
    out = {}
    for topic in ("tool_pose", "ground_truth/tool_pose", "joint_states", "wrist_wrench"):
        out[topic] = {s: m for s, m in by_stamp(h.received(topic)).items() if s <= 1.0}
    h.close()
    return out


def test_same_seed_gives_identical_messages(sim_harness):
    a, b = _seeded_run(sim_harness, 3), _seeded_run(sim_harness, 3)
    c = _seeded_run(sim_harness, 4)
    for topic in a:
        common = sorted(set(a[topic]) & set(b[topic]))
        assert len(common) >= 95, topic
        for s in common:
            assert a[topic][s] == b[topic][s], (topic, s)
    s = sorted(set(a["tool_pose"]) & set(c["tool_pose"]))[-1]
    assert a["tool_pose"][s] != c["tool_pose"][s]


def test_params_file_matches_the_declared_defaults():
    import yaml
    data = yaml.safe_load(config_file("puma_sim.yaml").read_text())["puma_sim"]["ros__parameters"]
    table = {p.name: p.default for p in parameter_table()}
    assert set(data) == set(table)
    for name, default in table.items():
        assert data[name] == pytest.approx(default) if isinstance(default, (float, list)) else data[name] == default
