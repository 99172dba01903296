"""A node's ``~/status``: counts as a latched DiagnosticArray when they change, and read back.

The recorder (messages per topic) and the estimator (samples held) publish one; a client that
must not move before a node has seen its first messages waits on it (the suite).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from puma_uncertainty.ros.qos import LATCHED


class CountsStatus:
    """``~/status`` of ``node``: one DiagnosticStatus named ``name``, a key per count."""

    def __init__(self, node: Node, name: str) -> None:
        self._node, self._name = node, name
        self.publisher = node.create_publisher(DiagnosticArray, "~/status", LATCHED)
        self._last: tuple | None = None

    def publish(self, counts: Mapping[str, int], message: str, problems: Mapping[str, str] | None = None) -> None:
        """Publish ``counts`` (and ``problems``: key -> reason, level WARN) unless unchanged since the last."""
        problems = dict(problems or {})
        state = (tuple(counts.items()), tuple(problems.items()))
        if state == self._last:
            return
        self._last = state
        values = [KeyValue(key=k, value=str(n)) for k, n in counts.items()]
        values += [KeyValue(key=k, value=why) for k, why in problems.items()]
        status = DiagnosticStatus(level=DiagnosticStatus.WARN if problems else DiagnosticStatus.OK,
                                  name=self._name, message=message, values=values)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self.publisher.publish(msg)


def status_counts(message: Any) -> dict[str, int]:
    """The integer values of a ``~/status`` DiagnosticArray (counts per key); {} for None."""
    if message is None:
        return {}
    return {kv.key: int(kv.value) for st in message.status for kv in st.values if kv.value.isdigit()}


def key_values(message: Any) -> dict[str, str]:
    """Every key and value of a DiagnosticArray (a typed ``~/status``, e.g. puma_sim's, reads them)."""
    return {kv.key: kv.value for st in message.status for kv in st.values}
