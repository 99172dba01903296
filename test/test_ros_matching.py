"""ros.matching: a publisher waits until it has matched the subscribers the graph shows."""
from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from puma_uncertainty.ros.matching import wait_for_subscribers  # noqa: E402
from ros_helpers import RosSession, wait_until  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


@pytest.fixture
def nodes():
    with RosSession("matching_pub", spin=False) as session:  # (nothing to spin: the counts are the middleware's)
        yield session.node, session.create_node("matching_sub")


def test_returns_once_every_subscriber_is_matched(nodes):
    pub_node, sub_node = nodes
    pub = pub_node.create_publisher(String, "/matching", QoSProfile(depth=10))
    assert wait_for_subscribers(pub_node, [pub], timeout=1.0)  # no subscriber: nothing to wait for
    sub_node.create_subscription(String, "/matching", lambda m: None, QoSProfile(depth=10))
    wait_until(lambda: pub_node.count_subscribers("/matching"), 30.0, "the subscriber in the graph")  # it shows first
    assert wait_for_subscribers(pub_node, [pub], timeout=30.0)
    assert pub.get_subscription_count() == 1


def test_an_incompatible_subscriber_costs_the_timeout_and_says_so(nodes):
    pub_node, sub_node = nodes
    pub = pub_node.create_publisher(String, "/matching_latched", QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
    # a transient-local reader never matches a volatile writer
    sub_node.create_subscription(String, "/matching_latched", lambda m: None, QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    wait_until(lambda: pub_node.count_subscribers("/matching_latched"), 30.0, "the subscriber in the graph")
    start = time.monotonic()
    assert not wait_for_subscribers(pub_node, [pub], timeout=0.5)
    assert time.monotonic() - start >= 0.5
