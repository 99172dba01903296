"""puma_sim in-process (ros_helpers.SimHarness): the node starts, its topics carry the right types
at their sim-time rates, /clock is consistent with the stamps, ~/status gives the state as data."""
from __future__ import annotations

import math

import pytest

from puma_uncertainty.ros.conversions import to_seconds
from ros_helpers import SIM_TOPICS, by_stamp

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


def test_topics_types_and_rates(sim_harness):
    h = sim_harness(topics=tuple(SIM_TOPICS) + ("/clock",), real_time_factor=1.0, start_paused=True,
                    joint_state_rate=200.0)
    t0 = h.sim_time
    h.pause(False)
    h.wait_sim(t0 + 1.0)
    h.pause(True)
    names = dict(h.client.get_topic_names_and_types())
    expected = {"/joint_states": "sensor_msgs/msg/JointState", "/wrist_wrench": "geometry_msgs/msg/WrenchStamped",
                "/tool_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
                "/ground_truth/joint_states": "sensor_msgs/msg/JointState",
                "/ground_truth/tool_pose": "geometry_msgs/msg/PoseStamped",
                "/ground_truth/wrist_wrench": "geometry_msgs/msg/WrenchStamped", "/clock": "rosgraph_msgs/msg/Clock",
                "/cmd_vel": "geometry_msgs/msg/TwistStamped",
                "/joint_trajectory": "trajectory_msgs/msg/JointTrajectory"}
    for topic, kind in expected.items():
        assert names.get(topic) == [kind], topic
    rates = {"tool_pose": 100.0, "ground_truth/tool_pose": 100.0, "wrist_wrench": 100.0,
             "ground_truth/wrist_wrench": 100.0, "joint_states": 200.0, "ground_truth/joint_states": 200.0}
    for topic, rate in rates.items():
        stamps = sorted(by_stamp(h.received(topic)))
        inside = [s for s in stamps if t0 + 0.1 - 1e-9 <= s <= t0 + 0.9 + 1e-9]
        # every stamp of the rate's sim-time grid arrived, once (a reliable stream, matched first)
        on_grid = math.floor((t0 + 0.9) * rate + 1e-6) - math.ceil((t0 + 0.1) * rate - 1e-6) + 1
        steps = [round((b - a) * rate, 6) for a, b in zip(inside, inside[1:])]
        assert steps == [1.0] * len(steps) and len(inside) == on_grid, (topic, len(inside), on_grid)
    clock = [to_seconds(m.clock) for m in h.received("/clock")]
    assert clock == sorted(clock) and clock[-1] >= t0 + 1.0
    pose = h.received("tool_pose")[-1]
    assert pose.header.frame_id == "base_link"
    assert pose.pose.covariance[0] == pytest.approx(2e-4**2) and pose.pose.covariance[35] == 0.0
    assert h.received("wrist_wrench")[-1].header.frame_id == "ft_sensor"
    js = h.received("joint_states")[-1]
    assert list(js.name) == [f"joint_{i}" for i in range(1, 7)] and len(js.effort) == 6


def test_status_gives_the_state_as_data(sim_harness):
    """~/status (latched): paused, the queue while paused, each reset's time, the guard's trip."""
    from diagnostic_msgs.msg import DiagnosticArray

    from puma_uncertainty.protocols.simulator import SimStatus
    from puma_uncertainty.ros.qos import LATCHED
    from puma_uncertainty.ros.status import key_values

    h = sim_harness(topics=("wrist_wrench",), real_time_factor=5.0, start_paused=True)
    seen: list[SimStatus] = []
    h.client.create_subscription(DiagnosticArray, "puma_sim/status",
                                 lambda m: seen.append(SimStatus.from_key_values(key_values(m))), LATCHED)
    h.wait_for(lambda: bool(seen), 10.0)
    assert seen[-1].paused and seen[-1].queued == 0 and seen[-1].resets == 0
    for k in range(3):
        h.send_velocity([0.0, 0.0, 0.01], stamp=0.2 + 0.1 * k)
    h.wait_for(lambda: seen[-1].queued == 3, 10.0)   # published as the commands arrive, paused
    h.pause(False)
    h.wait_for(lambda: not seen[-1].paused, 10.0)
    h.wait_sim(0.3)
    h.reset()
    h.wait_for(lambda: seen[-1].resets == 1, 10.0)
    status = seen[-1]
    assert status.reset_time == status.sim_time and status.queued == 0 and not status.guard_tripped
    assert status.reset_time == pytest.approx(h.sim_time, abs=0.2) and status.requests >= 2
