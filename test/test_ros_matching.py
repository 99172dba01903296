"""ros.matching: a publisher waits until it has matched the subscribers the graph shows."""
from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.context import Context  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from puma_uncertainty.ros.matching import wait_for_subscribers  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


@pytest.fixture
def nodes():
    context = Context()
    rclpy.init(context=context)
    made = [rclpy.create_node(name, context=context) for name in ("matching_pub", "matching_sub")]
    try:
        yield made
    finally:
        for node in made:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_returns_once_every_subscriber_is_matched(nodes):
    pub_node, sub_node = nodes
    pub = pub_node.create_publisher(String, "/matching", QoSProfile(depth=10))
    assert wait_for_subscribers(pub_node, [pub], timeout=1.0)  # no subscriber: nothing to wait for
    sub_node.create_subscription(String, "/matching", lambda m: None, QoSProfile(depth=10))
    deadline = time.monotonic() + 30.0
    while pub_node.count_subscribers("/matching") == 0:  # the graph shows it first
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert wait_for_subscribers(pub_node, [pub], timeout=30.0)
    assert pub.get_subscription_count() == 1


def test_an_incompatible_subscriber_costs_the_timeout_and_says_so(nodes):
    pub_node, sub_node = nodes
    pub = pub_node.create_publisher(String, "/matching_latched", QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
    # a transient-local reader never matches a volatile writer
    sub_node.create_subscription(String, "/matching_latched", lambda m: None, QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    deadline = time.monotonic() + 30.0
    while pub_node.count_subscribers("/matching_latched") == 0:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    start = time.monotonic()
    assert not wait_for_subscribers(pub_node, [pub], timeout=0.5)
    assert time.monotonic() - start >= 0.5
