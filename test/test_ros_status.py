"""ros.status: counts on ~/status, published only when they change, and read back."""
from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402

from puma_uncertainty.ros.status import CountsStatus, status_counts  # noqa: E402
from ros_helpers import RosSession  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 nodes


def test_publishes_on_change_only_and_reads_back():
    with RosSession("status_test", spin=False) as session:
        node = session.node
        status = CountsStatus(node, "status_test: counts")
        sent = []
        status.publisher.publish = sent.append  # what goes out, without a subscriber
        status.publish({"/a": 1, "/b": 0}, "1 message")
        status.publish({"/a": 1, "/b": 0}, "1 message")       # unchanged: nothing
        status.publish({"/a": 2, "/b": 0}, "2 messages", {"/c": "not recorded: no type"})
        assert len(sent) == 2
        assert status_counts(sent[0]) == {"/a": 1, "/b": 0}
        assert status_counts(sent[1]) == {"/a": 2, "/b": 0}   # the problem is no count
        assert sent[0].status[0].level == DiagnosticStatus.OK and sent[1].status[0].level == DiagnosticStatus.WARN
        assert status.publisher.topic_name == "/status_test/status"
        assert status_counts(None) == {}

