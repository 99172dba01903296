"""ros.draining: one callback takes the burst waiting behind its message, in order, within its limit."""
from __future__ import annotations

import itertools

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.duration import Duration  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from std_msgs.msg import Int64  # noqa: E402

from puma_uncertainty.ros.draining import create_draining_subscription  # noqa: E402
from puma_uncertainty.ros.matching import wait_for_subscribers  # noqa: E402
from ros_helpers import RosSession, wait_until  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes

BURST = 300
QOS = QoSProfile(depth=BURST, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture()
def ros():
    with RosSession("draining_test", threads=1, spin=False) as session:  # the test spins
        yield session.node, session.executor


def _burst(node, executor, raw: bool, limit: int, after=None) -> tuple[list, list[int]]:
    got, calls = [], []

    def on_message(message) -> None:
        got.append(deserialize_message(message, Int64).data if raw else message.data)

    sub = create_draining_subscription(node, Int64, "/draining_burst", on_message, QOS, raw=raw, limit=limit,
                                       after=None if after is None else lambda: after(len(got)))
    pub = node.create_publisher(Int64, "/draining_burst", QOS)
    wait_for_subscribers(node, (pub,))
    for i in range(BURST):   # all in the reader's queue before the executor looks
        pub.publish(Int64(data=i))
    assert pub.wait_for_all_acked(Duration(seconds=30))

    def taken() -> bool:
        before = len(got)
        executor.spin_once(timeout_sec=0.5)
        if len(got) > before:
            calls.append(len(got) - before)
        return len(got) >= BURST
    wait_until(taken, 30.0, f"the burst of {BURST}")
    node.destroy_subscription(sub)
    node.destroy_publisher(pub)
    return got, calls


@pytest.mark.parametrize("raw", [False, True])
def test_one_callback_takes_the_waiting_burst_in_order(ros, raw):
    got, calls = _burst(*ros, raw=raw, limit=1000)
    assert got == list(range(BURST))        # nothing lost, nothing twice, in order
    assert calls[0] > BURST // 2            # the first callback took (most of) the burst


def test_the_limit_bounds_one_callback_and_after_runs_once_after_each_burst(ros):
    ends: list[int] = []
    got, calls = _burst(*ros, raw=False, limit=50, after=ends.append)
    assert got == list(range(BURST)) and max(calls) <= 50 and len(calls) >= BURST // 50
    assert ends == list(itertools.accumulate(calls))  # once per callback, after its whole burst


def test_a_limit_below_one_is_refused(ros):
    node, _ = ros
    with pytest.raises(ValueError, match="limit"):
        create_draining_subscription(node, Int64, "/draining_bad", lambda m: None, QOS, limit=0)
