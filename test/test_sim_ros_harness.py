"""An in-process harness for the puma_sim node (imported by the other ROS tests), and its own
checks: the node starts, its topics carry the right types at their sim-time rates, /clock is
consistent with the stamps."""
from __future__ import annotations

import collections
import threading
import time
import uuid
from typing import Any

import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TwistStamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from puma_uncertainty.nodes.puma_sim import PumaSim
from puma_uncertainty.ros.conversions import to_seconds, to_time
from puma_uncertainty.ros.qos import COMMANDS, SENSOR_STREAM
from puma_uncertainty.ros.spinning import spin_in_thread

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

TOPICS = {
    "joint_states": JointState,
    "wrist_wrench": WrenchStamped,
    "tool_pose": PoseWithCovarianceStamped,
    "ground_truth/joint_states": JointState,
    "ground_truth/tool_pose": PoseStamped,
    "ground_truth/wrist_wrench": WrenchStamped,
}


class SimHarness:
    """puma_sim and a client node in their own rclpy context, spun by one executor thread.

    ``topics``: which of TOPICS (and "/clock") to record; messages are kept by topic in arrival
    order.  Always call :meth:`close` (the fixtures do).
    """

    def __init__(self, topics: tuple[str, ...] = tuple(TOPICS), **params: Any) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.node = PumaSim(context=self.context, parameter_overrides=overrides)
        self.client = rclpy.create_node(f"sim_test_{uuid.uuid4().hex[:8]}", context=self.context)
        self.lock = threading.Lock()
        self.messages: dict[str, list] = collections.defaultdict(list)
        for name in topics:
            kind = Clock if name == "/clock" else TOPICS[name]
            qos = 10 if name == "/clock" else SENSOR_STREAM
            self.client.create_subscription(kind, name, lambda m, n=name: self._record(n, m), qos)
        self.cmd_vel = self.client.create_publisher(TwistStamped, "cmd_vel", COMMANDS)
        self.trajectory = self.client.create_publisher(JointTrajectory, "joint_trajectory", COMMANDS)
        self.reset_client = self.client.create_client(Trigger, "puma_sim/reset")
        self.pause_client = self.client.create_client(SetBool, "puma_sim/set_paused")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.client)
        self.thread = spin_in_thread(self.executor)
        assert self.reset_client.wait_for_service(timeout_sec=10.0)
        assert self.pause_client.wait_for_service(timeout_sec=10.0)
        self.wait_for(lambda: self.cmd_vel.get_subscription_count() > 0, 10.0)

    def _record(self, name: str, msg: Any) -> None:
        with self.lock:
            self.messages[name].append(msg)

    def received(self, name: str) -> list:
        with self.lock:
            return list(self.messages[name])

    def clear(self) -> None:
        with self.lock:
            self.messages.clear()

    @property
    def sim_time(self) -> float:
        return self.node.sim.time

    def wait_for(self, predicate, timeout: float = 20.0) -> None:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise TimeoutError("condition not met in time")
            time.sleep(0.005)

    def wait_sim(self, t: float, timeout: float = 60.0) -> None:
        """Wait until the simulation passed ``t`` and the client received that stamp's messages
        (every recorded topic that has delivered anything: reliable and in order, so all earlier
        ones too; on a loaded machine the client's callbacks can lag the simulation a while)."""
        self.wait_for(lambda: self.sim_time >= t, timeout)
        time.sleep(0.05)
        self.wait_received(lambda name: t, timeout)

    def wait_received(self, due: Any, timeout: float = 60.0) -> None:
        """Until each recorded topic that has delivered anything delivered its message stamped
        ``due(topic)`` [s] (a reliable stream delivers in order: all earlier ones too)."""
        def latest(msg: Any) -> float:
            return to_seconds(msg.clock if isinstance(msg, Clock) else msg.header.stamp)

        def caught_up() -> bool:
            with self.lock:
                return all(latest(msgs[-1]) >= due(name) - 1e-9 for name, msgs in self.messages.items() if msgs)
        self.wait_for(caught_up, timeout)

    def last_published(self, name: str) -> float:
        """The stamp [s] of the last message the (paused) node published on topic ``name``."""
        rate = {"/clock": "clock_rate", "joint_states": "joint_state_rate",
                "ground_truth/joint_states": "joint_state_rate"}.get(name, "publish_rate")
        sim = self.node.sim
        dec = int(round(sim.config.physics_rate / self.node.params[rate]))
        return (sim.step_count // dec) * dec * sim.dt

    def call(self, client, request, timeout: float = 10.0):
        future = client.call_async(request)
        self.wait_for(future.done, timeout)
        return future.result()

    def pause(self, paused: bool) -> None:
        """Pause (then wait for the messages in flight when it paused) or resume."""
        result = self.call(self.pause_client, SetBool.Request(data=paused))
        assert result.success, result.message
        if paused:
            self.wait_received(self.last_published)

    def reset(self) -> None:
        result = self.call(self.reset_client, Trigger.Request())
        assert result.success, result.message

    def send_velocity(self, linear, stamp: float = 0.0, frame: str = "base_link", angular=(0.0, 0.0, 0.0)) -> None:
        msg = TwistStamped()
        msg.header.frame_id = frame
        msg.header.stamp = to_time(stamp)
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(x) for x in linear)
        msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = (float(x) for x in angular)
        self.cmd_vel.publish(msg)

    def close(self) -> None:
        if getattr(self, "_closed", False):
            return
        self._closed = True
        try:
            self.node.close()
            self.executor.shutdown(timeout_sec=5.0)
            self.thread.join(timeout=10.0)
        finally:
            self.client.destroy_node()
            self.node.destroy_node()
            rclpy.shutdown(context=self.context)


def by_stamp(messages: list) -> dict[float, Any]:
    return {round(to_seconds(m.header.stamp), 6): m for m in messages}


@pytest.fixture
def harness():
    made: list[SimHarness] = []

    def make(**kwargs: Any) -> SimHarness:
        h = SimHarness(**kwargs)
        made.append(h)
        return h
    yield make
    for h in made:
        h.close()


def test_topics_types_and_rates(harness):
    h = harness(topics=tuple(TOPICS) + ("/clock",), real_time_factor=1.0, start_paused=True,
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
        inside = [s for s in stamps if t0 + 0.1 <= s <= t0 + 0.9]
        # every stamp lies on the sim-time grid of the rate; (nearly) all of them arrived
        # (this test's own client may lose a few under load: that is not the node's rate)
        steps = [round((b - a) * rate, 6) for a, b in zip(inside, inside[1:])]
        assert all(x == int(x) and x >= 1 for x in steps), topic
        assert 0.95 * (0.8 * rate + 1) <= len(inside) <= 0.8 * rate + 1, topic
        assert min(steps) == 1.0, topic
    clock = [to_seconds(m.clock) for m in h.received("/clock")]
    assert clock == sorted(clock) and clock[-1] >= t0 + 1.0
    pose = h.received("tool_pose")[-1]
    assert pose.header.frame_id == "base_link"
    assert pose.pose.covariance[0] == pytest.approx(2e-4**2) and pose.pose.covariance[35] == 0.0
    assert h.received("wrist_wrench")[-1].header.frame_id == "ft_sensor"
    js = h.received("joint_states")[-1]
    assert list(js.name) == [f"joint_{i}" for i in range(1, 7)] and len(js.effort) == 6


def test_status_gives_the_state_as_data(harness):
    """~/status (latched): paused, the queue while paused, each reset's time, the guard's trip."""
    from diagnostic_msgs.msg import DiagnosticArray

    from puma_uncertainty.protocols.simulator import SimStatus
    from puma_uncertainty.ros.qos import LATCHED
    from puma_uncertainty.ros.status import key_values

    h = harness(topics=("wrist_wrench",), real_time_factor=5.0, start_paused=True)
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
